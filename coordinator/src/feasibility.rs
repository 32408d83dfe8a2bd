//! Does a feasible area schedule exist? (the paper's third assumption)
//!
//! The discrete model: every robot sits in one area of its route; a move advances one robot by
//! one index into an area that conflicts (counting sub-/super-areas and single-robot zones) with
//! no other robot's current area; a robot at its goal stays there. A *schedule* is a sequence of
//! moves that brings every robot to its goal.
//!
//! **Free moves never hurt.** Let area `p_x[f]` meet no other robot's remaining route, and every
//! area of `p_x` between the current one and it be unoccupied. Moving `x` straight to `p_x[f]`
//! keeps every existing schedule valid: drop `x`'s moves up to its arrival at `f` from the
//! schedule; nobody else ever enters the area `x` now occupies, and the areas it left or no
//! longer passes through only got freer. So [`schedule_exists`] first applies all such moves (the order does not matter: each
//! only shrinks what others are blocked by), and searches (depth-first, memoised) only over the
//! remaining moves into contested areas. The search has a state budget; past it the answer is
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
    let mut occ = vec![None; table.n_areas()];
    for (j, &k) in pos.iter().enumerate() {
        for a in map.exclusive_areas(table.route(j)[k]).iter().copied() {
            occ[a.index()] = Some(j as u32);
        }
    }
    occ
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
    let mut occ = occupancy(map, table, pos);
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
        for a in map.exclusive_areas(route[from]).iter().copied() {
            occ[a.index()] = None;
        }
        for a in map.exclusive_areas(route[to]).iter().copied() {
            occ[a.index()] = Some(j as u32);
        }
        // What j no longer needs (its old area and everything before `to`): wake who touches it.
        let (old, new) = (table.remaining(j, from), table.remaining(j, to));
        cov.advance(table, j, from, to);
        pos[j] = to;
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

/// Whether, from `positions` (one route index per robot), every robot can reach its goal.
pub fn schedule_exists(
    map: &SemanticMap,
    table: &RouteTable,
    positions: &[usize],
    budget_states: usize,
) -> Feasibility {
    let done = |p: &[usize]| p.iter().enumerate().all(|(j, &k)| k == table.last(j));
    let mut start = positions.to_vec();
    free_closure(map, table, &mut start);
    if done(&start) {
        return Feasibility::Feasible;
    }
    let key = |p: &[usize]| p.iter().map(|&k| k as u32).collect::<Vec<u32>>();
    let mut visited: HashSet<Vec<u32>> = HashSet::new();
    visited.insert(key(&start));
    let mut stack = vec![start];
    while let Some(s) = stack.pop() {
        let occ = occupancy(map, table, &s);
        for j in 0..s.len() {
            if s[j] == table.last(j) {
                continue;
            }
            let next = table.route(j)[s[j] + 1];
            if !free_of_others(map, &occ, j, next) {
                continue;
            }
            let mut t = s.clone();
            t[j] += 1;
            free_closure(map, table, &mut t);
            if done(&t) {
                return Feasibility::Feasible;
            }
            if visited.insert(key(&t)) {
                if visited.len() > budget_states {
                    return Feasibility::Unknown;
                }
                stack.push(t);
            }
        }
    }
    Feasibility::Infeasible
}
