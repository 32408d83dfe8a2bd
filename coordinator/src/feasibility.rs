//! Does a feasible area schedule exist? (the paper's third assumption)
//!
//! The discrete model: every robot sits in one area of its route; a move advances one robot by
//! one index into an area that conflicts (counting sub-/super-areas and single-robot zones) with
//! no other robot's current area; a robot at its goal stays there. A *schedule* is a sequence of
//! moves that brings every robot to its goal. The model is exclusive even where robots may
//! share an area (a follower behind its leader, several robots in an area with room for them):
//! a state may start with two robots in one area, but no move puts a robot where another is.
//! Every schedule of the model is then one the fleet can drive, sharing or not; a schedule that
//! needs two robots to pass inside an area is not found, so the policy may refuse a claim it
//! could have granted, never grant one that traps a robot.
//!
//! **Free moves never hurt.** Let area `p_x[f]` meet no other robot's remaining route, and every
//! area of `p_x` between the current one and it be unoccupied. Moving `x` straight to `p_x[f]`
//! keeps every existing schedule valid: drop `x`'s moves up to its arrival at `f` from the
//! schedule; nobody else ever enters the area `x` now occupies, and the areas it left or no
//! longer passes through only got freer. So [`schedule_exists`] first applies all such moves (the order does not matter: each
//! only shrinks what others are blocked by), and searches (depth-first, memoised) only over the
//! remaining moves into contested areas.
//!
//! **Dead states are not expanded.** Call a set `P` of robots *stuck* when each robot in it is
//! at its goal or waits for its next area on a robot in `P`. No robot of `P` ever moves again:
//! the first to move would need its next area free, but the robot of `P` it waits on has not
//! moved. So a state where `P` (the largest such set) holds a robot short of its goal, or where
//! a robot at its goal sits on an area another robot has still to enter, has no schedule
//! ([`dead`]). This only holds while no two robots occupy overlapping areas (true of every state
//! a move leads to, and checked), so a state with shared holds is searched without it. Nor can
//! the fleet get home when two of its robots cannot even alone ([`PairMemo`]).
//!
//! **Three passes.** A search within [`QUICK_STATES`] (a partial claim's) is depth-first alone,
//! refuting nothing, as it always was. Otherwise a quick depth-first pass of [`QUICK_STATES`]
//! refuting dead states decides most searches. A
//! search with a large budget it leaves open takes [`WALKS`] walks (each move the first one, in
//! an order set by the state alone, that is not refuted), then a depth-first search that also
//! refutes states by pairs. The search has a state budget; past it the answer is
//! [`Feasibility::Unknown`], which every caller treats as "not shown feasible".

use std::collections::HashSet;

use claimnav_map::SemanticMap;

use crate::fleet::{Coverage, RouteTable};

/// Outcome of a schedule search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Feasibility {
    Feasible,
    /// The search was exhaustive: no schedule exists.
    Infeasible,
    /// The state budget ran out before an answer.
    Unknown,
}

/// Default number of search states before giving up.
pub const DEFAULT_BUDGET_STATES: usize = 20_000;

/// Which robot occupies each area bit (of the exclusive sets of current areas).
fn occupancy(map: &SemanticMap, table: &RouteTable, pos: &[usize]) -> Vec<Option<u32>> {
    occupancy_checked(map, table, pos).0
}

/// [`occupancy`], and whether two robots' areas overlap (shared holds): then a bit shows only
/// one of them.
fn occupancy_checked(
    map: &SemanticMap,
    table: &RouteTable,
    pos: &[usize],
) -> (Vec<Option<u32>>, bool) {
    let mut occ = vec![None; table.n_areas()];
    let mut overlap = false;
    for (j, &k) in pos.iter().enumerate() {
        for a in map.exclusive_areas(table.route(j)[k]).iter().copied() {
            overlap |= occ[a.index()].is_some();
            occ[a.index()] = Some(j as u32);
        }
    }
    (occ, overlap)
}

/// Whether the state `pos` (with occupancy `occ`, no two robots overlapping) provably has no
/// schedule: some robots wait on each other for good (module doc), and one of them is short
/// of its goal or sits at its goal on an area another robot has still to enter.
fn dead(map: &SemanticMap, table: &RouteTable, pos: &[usize], occ: &[Option<u32>]) -> bool {
    let n = pos.len();
    let at_goal = |j: usize| pos[j] == table.last(j);
    // The robots that robot j (short of its goal) waits on: the occupants of its next area.
    let waits_on = |j: usize| {
        map.exclusive_areas(table.route(j)[pos[j] + 1])
            .iter()
            .filter_map(move |a| occ[a.index()].filter(|&o| o as usize != j))
    };
    // The largest stuck set: start from every robot that cannot move now, drop those that wait
    // on nobody in the set, until none is dropped.
    let mut stuck: Vec<bool> = (0..n)
        .map(|j| at_goal(j) || waits_on(j).next().is_some())
        .collect();
    if !stuck.iter().any(|&x| x) {
        return false;
    }
    loop {
        let mut dropped = false;
        for j in 0..n {
            if stuck[j] && !at_goal(j) && !waits_on(j).any(|l| stuck[l as usize]) {
                stuck[j] = false;
                dropped = true;
            }
        }
        if !dropped {
            break;
        }
    }
    if (0..n).any(|j| stuck[j] && !at_goal(j)) {
        return true;
    }
    // A robot at its goal stays: whoever has still to enter an area meeting its own never can.
    (0..n).filter(|&j| at_goal(j)).any(|j| {
        let here = map.exclusive_set(table.route(j)[pos[j]]);
        (0..n).any(|l| {
            l != j
                && !at_goal(l)
                && table
                    .remaining(l, pos[l] + 1)
                    .is_some_and(|ahead| ahead.intersects(here))
        })
    })
}

fn free_of_others(
    map: &SemanticMap,
    occ: &[Option<u32>],
    j: usize,
    area: claimnav_map::AreaId,
) -> bool {
    map.exclusive_set(area)
        .iter()
        .all(|a| occ[a.index()].is_none_or(|o| o as usize == j))
}

/// Applies every free move until none is left (see the module doc): a robot drives through
/// unoccupied areas to the first area of its route that meets no other robot's remaining route.
/// A worklist: after a robot moves, only robots whose routes touch what it freed are retried.
fn free_closure(map: &SemanticMap, table: &RouteTable, pos: &mut [usize]) {
    let mut cov = Coverage::build(map, table, pos);
    // With two robots in one area (a robot and its follower, or several in an area with room
    // for them) a bit shows one of them: the one leaving must not clear it for the other, so
    // the occupancy is then rebuilt after each move.
    let (mut occ, overlap) = occupancy_checked(map, table, pos);
    let mut queue: std::collections::VecDeque<usize> = (0..pos.len()).collect();
    let mut queued = vec![true; pos.len()];
    while let Some(j) = queue.pop_front() {
        queued[j] = false;
        let route = table.route(j);
        let from = pos[j];
        let mut to = from;
        let mut t = from + 1;
        while t < route.len() && free_of_others(map, &occ, j, route[t]) {
            if !cov.meets_others(map, table, j, to, route[t]) {
                to = t;
            }
            t += 1;
        }
        if to == from {
            continue;
        }
        if !overlap {
            for a in map.exclusive_areas(route[from]).iter().copied() {
                occ[a.index()] = None;
            }
            for a in map.exclusive_areas(route[to]).iter().copied() {
                occ[a.index()] = Some(j as u32);
            }
        }
        // What j no longer needs (its old area and everything before `to`): wake who touches it.
        let (old, new) = (table.remaining(j, from), table.remaining(j, to));
        cov.advance(table, j, from, to);
        pos[j] = to;
        if overlap {
            occ = occupancy(map, table, pos);
        }
        if let Some(old) = old {
            for b in old.iter().filter(|b| !new.is_some_and(|n| n.contains(*b))) {
                for &l in table.touching(b) {
                    let l = l as usize;
                    if l != j && !queued[l] {
                        queued[l] = true;
                        queue.push_back(l);
                    }
                }
            }
        }
        if to < table.last(j) && !queued[j] {
            queued[j] = true;
            queue.push_back(j);
        }
    }
}

/// Pairs of robots, each at a route index, already searched alone: whether they can both
/// reach their goals (the same pair at the same indices recurs across the search's states).
#[derive(Default)]
struct PairMemo(std::collections::HashMap<(u32, u32, u32, u32), bool>);

impl PairMemo {
    /// Whether robot `x` and some other robot, alone from `pos`, cannot both reach their
    /// goals: then neither can the fleet (a schedule of all robots, the others' moves left
    /// out, is one of the two; fewer robots are only fewer obstacles). Only sound when no two
    /// robots overlap at `pos`.
    fn refutes(&mut self, map: &SemanticMap, table: &RouteTable, pos: &[usize], x: usize) -> bool {
        let Some(rx) = table.remaining(x, pos[x]) else {
            return false;
        };
        (0..pos.len()).any(|y| {
            if y == x
                || !table
                    .remaining(y, pos[y])
                    .is_some_and(|ry| ry.intersects(rx))
            {
                return false;
            }
            let ((a, ka), (b, kb)) = if x < y {
                ((x, pos[x]), (y, pos[y]))
            } else {
                ((y, pos[y]), (x, pos[x]))
            };
            let key = (a as u32, ka as u32, b as u32, kb as u32);
            !*self
                .0
                .entry(key)
                .or_insert_with(|| pair_feasible(map, table, (a, ka), (b, kb)))
        })
    }
}

/// Breadth-first over the two robots' joint positions, with the move rule of the search.
fn pair_feasible(
    map: &SemanticMap,
    table: &RouteTable,
    (j, kj): (usize, usize),
    (l, kl): (usize, usize),
) -> bool {
    let (rj, rl) = (&table.route(j)[kj..], &table.route(l)[kl..]);
    let width = rl.len();
    let mut seen = vec![false; rj.len() * width];
    seen[0] = true;
    let mut stack = vec![(0usize, 0usize)];
    while let Some((a, b)) = stack.pop() {
        if a + 1 == rj.len() && b + 1 == width {
            return true;
        }
        let forward = [
            (a + 1 < rj.len() && !map.conflicts(rj[a + 1], rl[b])).then_some((a + 1, b)),
            (b + 1 < width && !map.conflicts(rl[b + 1], rj[a])).then_some((a, b + 1)),
        ];
        for (a, b) in forward.into_iter().flatten() {
            if !std::mem::replace(&mut seen[a * width + b], true) {
                stack.push((a, b));
            }
        }
    }
    false
}

/// Whether every robot stands at its goal.
fn all_home(table: &RouteTable, p: &[usize]) -> bool {
    p.iter().enumerate().all(|(j, &k)| k == table.last(j))
}

/// Robots that may move from `s` (not at their goals, next area free of others).
fn movable(map: &SemanticMap, table: &RouteTable, s: &[usize], occ: &[Option<u32>]) -> Vec<usize> {
    (0..s.len())
        .filter(|&j| s[j] < table.last(j) && free_of_others(map, occ, j, table.route(j)[s[j] + 1]))
        .collect()
}

/// Whether state `t` is shown to have no schedule: [`dead`], or (with `pairs`) a pair with a
/// robot that moved since `parent` (every pair without one: the others stand where they stood
/// there). Never for a state with shared holds.
fn refuted(
    map: &SemanticMap,
    table: &RouteTable,
    pairs: Option<&mut PairMemo>,
    parent: Option<&[usize]>,
    t: &[usize],
    (occ, overlap): (&[Option<u32>], bool),
) -> bool {
    if overlap {
        return false;
    }
    if dead(map, table, t, occ) {
        return true;
    }
    let Some(pairs) = pairs else {
        return false;
    };
    (0..t.len())
        .filter(|&x| parent.is_none_or(|p| p[x] != t[x]))
        .any(|x| pairs.refutes(map, table, t, x))
}

/// A number for state `s` and walk `w`: which moves walk `w` tries first from `s`.
fn state_hash(s: &[usize], w: u64) -> u64 {
    s.iter().fold(0xcbf2_9ce4_8422_2325 ^ w, |h, &k| {
        (h ^ k as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Walk `w` from `start`: in each state, tries the moves in an order that depends on the state
/// and `w` alone and takes the first that is not refuted, until every robot is at its goal
/// (`Ok(steps)`) or no move is left or `max_steps` moves were tried (`Err(steps)`). Every state
/// it stands in is reached by the search's own moves, so a walk that arrives is a schedule.
///
/// Because a walk's next move depends only on the state it stands in, a walk that arrives from
/// `s` arrives, in fewer steps, from every state on its way: when `s` is shown feasible, so is
/// the state its first move leads to, and the policy's progress fallback (which grants a single
/// step into a state shown feasible) finds that step.
fn walk(
    map: &SemanticMap,
    table: &RouteTable,
    pairs: &mut PairMemo,
    start: &[usize],
    w: u64,
    max_steps: usize,
) -> Result<usize, usize> {
    let mut s = start.to_vec();
    let mut steps = 0;
    'step: while steps < max_steps {
        let mut order = movable(map, table, &s, &occupancy(map, table, &s));
        let h = state_hash(&s, w);
        order.sort_by_key(|&j| (h ^ j as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
        for j in order {
            let mut t = s.clone();
            t[j] += 1;
            free_closure(map, table, &mut t);
            steps += 1;
            if all_home(table, &t) {
                return Ok(steps);
            }
            let (occ, overlap) = occupancy_checked(map, table, &t);
            if !refuted(map, table, Some(pairs), Some(&s), &t, (&occ, overlap)) {
                s = t;
                continue 'step;
            }
        }
        break;
    }
    Err(steps)
}

/// Searches with at least this budget that the quick pass leaves undecided take [`WALKS`]
/// walks, each of at most `budget / (2 · WALKS)` moves tried (counted against the budget), before
/// the full depth-first search: the depth-first order fixes which robot moves first and can
/// spend any budget on the orders of robots a conflict does not involve, where a walk that
/// avoids refuted states mostly arrives at once (30 robots on xl: 245 of 256 searches that ran
/// out of 20 000 states arrive by a walk). Each walk has its own share, so a walk that arrives
/// from a state arrives from the states on its way (see [`walk`]).
const WALK_AFTER_BUDGET: usize = 1024;
const WALKS: u64 = 8;

/// Whether, from `positions` (one route index per robot), every robot can reach its goal.
pub fn schedule_exists(
    map: &SemanticMap,
    table: &RouteTable,
    positions: &[usize],
    budget_states: usize,
) -> Feasibility {
    let mut start = positions.to_vec();
    free_closure(map, table, &mut start);
    if all_home(table, &start) {
        return Feasibility::Feasible;
    }
    // A search with a small budget (a partial claim's) is depth-first alone, as before:
    // refuting dead states there acts as a larger partial budget, and a larger one slowed S3
    // in issue 11's measurement (docs/BENCHMARKS.md).
    if budget_states <= QUICK_STATES {
        return depth_first(map, table, &start, budget_states, Refute::Nothing);
    }
    // Most searches end within a few hundred states: those never pay for pairs or walks.
    let quick = depth_first(map, table, &start, QUICK_STATES, Refute::Dead);
    if quick != Feasibility::Unknown {
        return quick;
    }
    let mut pairs = PairMemo::default();
    let mut spent = QUICK_STATES;
    if budget_states >= WALK_AFTER_BUDGET {
        let share = budget_states / (2 * WALKS as usize);
        for w in 0..WALKS {
            match walk(map, table, &mut pairs, &start, w, share) {
                Ok(_) => return Feasibility::Feasible,
                Err(steps) => spent += steps,
            }
        }
    }
    depth_first(
        map,
        table,
        &start,
        budget_states.saturating_sub(spent),
        Refute::DeadAndPairs(&mut pairs),
    )
}

/// Which states a depth-first pass does not expand.
enum Refute<'p> {
    Nothing,
    Dead,
    DeadAndPairs(&'p mut PairMemo),
}

/// States the first, cheap depth-first pass may visit (refuting dead states only).
const QUICK_STATES: usize = 256;

/// Depth-first from `start` (after its free moves), memoised, not expanding refuted states
/// (with `pairs`, also those a pair refutes), within `budget_states`.
fn depth_first(
    map: &SemanticMap,
    table: &RouteTable,
    start: &[usize],
    budget_states: usize,
    mut refute: Refute<'_>,
) -> Feasibility {
    let mut refuted_here = |parent: Option<&[usize]>, t: &[usize], occ: &[Option<u32>], overlap| {
        let pairs = match &mut refute {
            Refute::Nothing => return false,
            Refute::Dead => None,
            Refute::DeadAndPairs(p) => Some(&mut **p),
        };
        refuted(map, table, pairs, parent, t, (occ, overlap))
    };
    let key = |p: &[usize]| p.iter().map(|&k| k as u32).collect::<Vec<u32>>();
    let mut visited: HashSet<Vec<u32>> = HashSet::new();
    visited.insert(key(start));
    let (occ, overlap) = occupancy_checked(map, table, start);
    if refuted_here(None, start, &occ, overlap) {
        return Feasibility::Infeasible;
    }
    // Each state with its occupancy (worked out once, for the refutation and the moves).
    let mut stack = vec![(start.to_vec(), occ)];
    while let Some((s, occ)) = stack.pop() {
        for j in movable(map, table, &s, &occ) {
            let mut t = s.clone();
            t[j] += 1;
            free_closure(map, table, &mut t);
            if all_home(table, &t) {
                return Feasibility::Feasible;
            }
            if visited.insert(key(&t)) {
                if visited.len() > budget_states {
                    return Feasibility::Unknown;
                }
                let (occ, overlap) = occupancy_checked(map, table, &t);
                if !refuted_here(Some(&s), &t, &occ, overlap) {
                    stack.push((t, occ));
                }
            }
        }
    }
    Feasibility::Infeasible
}
