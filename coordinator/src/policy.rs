//! The claim policy (paper, "Coordination Strategy", Algorithm 1) and coordinating groups.
//!
//! # State
//! Robot `i` has a route `p_i` (a list of areas), a current index `k_t` ([`Claims::k`]) and
//! holds the contiguous run `p_i[k_t..=h_i]` ([`Claims::held_to`]): `R_i` is that run, each area
//! widened to its [exclusive set](claimnav_map::SemanticMap::exclusive_set) (`vp`, plus the whole
//! of a single-robot zone). A robot may cross into `p_i[k_t + 1]` only if it holds it; crossing
//! releases `p_i[k_t]`; the caller then runs [`update`] again ("claims are recomputed whenever an
//! agent crosses an interface").
//!
//! # Our reading of the paper's symbols
//! Written with the small cases that decided each; `n` is the last index of `p_i`.
//! - **`C_ij`** = `vp(p_i[k_t..]) ∩ vp(p_j[k_t..])`, each robot from its own current index. An
//!   area *meets* `C_ij` iff it meets robot `j`'s remaining route, so "meets no `C_ij`" is one
//!   per-area count ([`crate::fleet::Coverage`]) instead of `n²` sets.
//! - **`k_free`** = the smallest `κ > k_t` such that `p_i[κ]` meets no `C_ij` (a place to wait
//!   without blocking anyone). When no later area qualifies, the paper sets `κ = |p_i| + 1`,
//!   past the route's end; since `k_claim` never exceeds the last index, the through-claim
//!   branch then cannot fire and the robot falls to `k_nblock`. We represent that case as
//!   `None`. The goal counts as a waiting place only if it meets no `C_ij` itself, and in the
//!   claimnav policy `p_i[κ]` must also allow waiting (`wait = true`: no parking in a junction).
//! - **`k_claim`** = the largest `κ ≥ k_t` such that every `p_i[k_t..=κ]` is free of every
//!   other robot's claims.
//! - **`T`**: the formula as printed (`vp_i^(n-k) ∩ vp_j^(m-k) ≠ ∅` for all `k ≤ κ`) is empty
//!   whenever goals are distinct (it fails already at `k = 0`), which contradicts the sentence
//!   that defines `T` as "in-conflict goal areas". We read it as the *approach to an in-conflict
//!   goal*: if `p_i[n]` meets some `C_ij`, `T` is `p_i[n]` together with the run of areas right
//!   before it that all meet some `C_ij`; otherwise `T = ∅`. Case: robot 1's goal is the end of
//!   a dead end that robot 2 must first leave; waiting anywhere in that dead end blocks robot 2.
//! - **`k_nblock`** = the largest `κ` with `k_t < κ ≤ min(k_claim, k_free)`, `p_i[κ] ∉ T` and
//!   no head-on set-up: for every other robot `j` and index `q > k_j` with
//!   `p_j[q] ∈ barvp(p_i[κ])`, `vp(p_i[κ+1]) ∩ vp(p_j[q-1]) = ∅` (robot `j` does not come into
//!   the waiting area from where robot `i` goes next). `q > k_j` because robot `j` never again
//!   comes from behind its current index.
//! - **`k_nconf`** = the largest `κ ≤ k_t + N_ch` (the printed `κ ≤ N_ch` read relative to
//!   `k_t`, since an absolute bound would stop claiming at index `N_ch` of every route) such that
//!   every `p_i[k]`, `k_t ≤ k ≤ κ`, meets no `C_ij` or is already held.
//! - **Priority order**: groups in ascending order of their smallest robot id; robots of a group
//!   in ascending id. Fixed and documented so that runs are reproducible.
//!
//! **Incremental evaluation.** After the first update, steps 2 and 3 are re-run only for the
//! robots a crossing can affect (the crossing robot and those whose routes touch the area it
//! left, counting sub-/super-areas): nothing else changes what they may claim, except the
//! schedule check of a partial claim, which only adds concurrency; progress comes from the
//! fallback, which always considers every robot.
//!
//! # Where claimnav departs from Algorithm 1 as written (and why)
//! The verifier (`claimnav verify --policy paper`) shows each of these on small instances; the
//! instances are kept as regression tests in `coordinator/tests/`.
//! 1. **Sticky claims.** The paper rebuilds `R` from scratch on every update, so a robot can lose
//!    an area it was granted and is driving towards; in the network (SPEC: "an area is free again
//!    only when its holder reports it has left") and physically (a robot cannot always stop
//!    before an interface) a grant is a promise. Claimnav never revokes: `R_i` only shrinks by
//!    crossing out of an area.
//! 2. **Conflicts against every robot, not only the group.** Algorithm 1 runs per coordinating
//!    group, so a "free" waiting area judged inside the group can lie on the route of a robot
//!    outside it; parking there (often: the goal) blocks that robot forever. `k_free`, `T` and
//!    `k_nconf` are evaluated against all robots; groups still set the processing order and the
//!    `|F|` metric.
//! 3. **Partial claims only into states that still have a schedule.** The `k_nblock` branch
//!    lets a robot advance into contested areas; `T` and the head-on test rule out the obvious
//!    traps but not all (three robots can set up a cycle that no pairwise test sees). Claimnav
//!    grants a partial claim only if a schedule still exists from the state where every robot
//!    has reached the end of its claims ([`crate::feasibility::schedule_exists`]), shown within
//!    a small search budget (`partial_budget_states`; not shown in time means not granted). Claims to
//!    `k_free` and `k_nconf` need no check: they end in areas nobody else needs (see the proof in
//!    the feasibility module).
//! 4. **A progress fallback.** If after Algorithm 1 no robot can move and not all are done,
//!    robots in priority order are offered a single-step claim (outside the `T`/head-on filters),
//!    again only into a state that still has a schedule. The instance's feasibility is checked
//!    before the run, every grant keeps it, and the first move of any schedule is such a single
//!    step: so some robot always gets one. This is what makes the progress requirement hold for
//!    every interleaving, not only for most.

use claimnav_map::{AreaId, SemanticMap};
use serde::Serialize;

use crate::feasibility::{self, Feasibility};
use crate::fleet::{Coverage, RouteTable};

/// Which reading of Algorithm 1 to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyVariant {
    /// Claimnav's policy: Algorithm 1 with the four departures of the module doc.
    Claimnav,
    /// Algorithm 1 as printed (with our reading of its symbols): claims rebuilt each update,
    /// conflict sets per coordinating group, no schedule check. For comparison only.
    Paper,
}

/// Parameters of the claim policy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ClaimParams {
    /// Semantic horizon `N_h` for coordinating groups (paper Table I: 4).
    pub n_h: usize,
    /// Claim horizon `N_ch` for non-conflict areas ahead (not given in the paper; we use 4).
    pub n_ch: usize,
    pub variant: PolicyVariant,
    /// State budget of the schedule search for the progress fallback (and the verifier's
    /// feasibility check).
    pub budget_states: usize,
    /// State budget of the schedule search guarding optional partial claims. Small: a partial
    /// claim only adds concurrency, so one that cannot be shown safe quickly is not granted
    /// (the fallback, with the full budget, keeps progress).
    pub partial_budget_states: usize,
}

impl Default for ClaimParams {
    fn default() -> Self {
        Self {
            n_h: 4,
            n_ch: 4,
            variant: PolicyVariant::Claimnav,
            budget_states: feasibility::DEFAULT_BUDGET_STATES,
            partial_budget_states: 64,
        }
    }
}

/// The static context of one instance: map, routes, parameters.
#[derive(Debug, Clone)]
pub struct Ctx<'m> {
    pub map: &'m SemanticMap,
    pub table: RouteTable,
    pub params: ClaimParams,
}

impl<'m> Ctx<'m> {
    pub fn new(map: &'m SemanticMap, routes: Vec<Vec<AreaId>>, params: ClaimParams) -> Self {
        Self {
            map,
            table: RouteTable::new(map, routes),
            params,
        }
    }
}

/// The dynamic claim state: positions and holdings of every robot. Cheap to clone (the verifier
/// clones it per explored state).
#[derive(Debug, Clone)]
pub struct Claims {
    k: Vec<usize>,
    held_to: Vec<usize>,
    /// Holder of each area bit (of the exclusive sets of held areas).
    owner: Vec<Option<u32>>,
    /// Coverage of the actual remaining routes `p_j[k_j..]`.
    cov: Coverage,
    /// Robots whose step 2/3 outcome may have changed since the last update: the crossing robot
    /// and every robot whose route touches the area it left. All false after an update, so a
    /// state after [`update`] is fully described by [`Claims::key`].
    dirty: Vec<bool>,
}

/// Whether a robot can finish while some robots stay where they are ([`Claims::blocked_by`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Blocked {
    No,
    /// Its route ahead needs an area a stuck robot holds.
    Directly,
    /// Its route ahead needs an area a blocked robot holds.
    Behind,
}

/// Why reported holdings could not be restored.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RestoreError {
    #[error("{got} robots reported, the instance has {expected}")]
    Count { expected: usize, got: usize },
    #[error("robot {robot} reports area index {k} holding to {held_to}: not on its route")]
    OffRoute {
        robot: usize,
        k: usize,
        held_to: usize,
    },
    #[error("robots {a} and {b} both report holding \"{area}\"")]
    Overlap { a: usize, b: usize, area: String },
}

/// Why a crossing was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CrossError {
    #[error("robot {0} is at its goal")]
    AtGoal(usize),
    #[error("robot {0} does not hold its next area")]
    NotHeld(usize),
    #[error("robot {0} is not part of this instance")]
    UnknownRobot(usize),
}

/// What one update did.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct UpdateReport {
    /// Coordinating groups (robot indices, ascending), in processing order.
    pub groups: Vec<Vec<usize>>,
    /// Areas newly granted, summed over robots.
    pub areas_granted: usize,
    /// Schedule searches run to guard partial claims.
    pub schedule_checks: usize,
    /// Whether the progress fallback granted a step.
    pub fallback_used: bool,
}

impl UpdateReport {
    pub fn largest_group(&self) -> usize {
        self.groups.iter().map(Vec::len).max().unwrap_or(0)
    }
}

impl Claims {
    /// Every robot at the start of its route, holding only its start area. Start areas must be
    /// pairwise non-conflicting (the feasibility check guarantees it).
    pub fn new(ctx: &Ctx<'_>) -> Self {
        let n = ctx.table.len();
        let mut c = Self {
            k: vec![0; n],
            held_to: vec![0; n],
            owner: vec![None; ctx.map.areas.len()],
            cov: Coverage::build(ctx.map, &ctx.table, &vec![0; n]),
            dirty: vec![true; n],
        };
        for i in 0..n {
            c.take(ctx, i, ctx.table.route(i)[0]);
        }
        c
    }

    /// Rebuilds the claim state from what every robot reports it is in (`k[i]`) and holds
    /// (`route[k[i]..=held_to[i]]`): how a restarted coordinator starts, before it grants
    /// anything. Refused, naming the robots and the area, when two reported holdings overlap
    /// (sub-/super-areas and single-robot zones included) or a report does not fit its route.
    pub fn restore(ctx: &Ctx<'_>, k: &[usize], held_to: &[usize]) -> Result<Self, RestoreError> {
        let n = ctx.table.len();
        if k.len() != n || held_to.len() != n {
            return Err(RestoreError::Count {
                expected: n,
                got: k.len().min(held_to.len()),
            });
        }
        for i in 0..n {
            if k[i] > held_to[i] || held_to[i] > ctx.table.last(i) {
                return Err(RestoreError::OffRoute {
                    robot: i,
                    k: k[i],
                    held_to: held_to[i],
                });
            }
        }
        let mut c = Self {
            k: k.to_vec(),
            held_to: held_to.to_vec(),
            owner: vec![None; ctx.map.areas.len()],
            cov: Coverage::build(ctx.map, &ctx.table, k),
            dirty: vec![true; n],
        };
        for i in 0..n {
            for &a in &ctx.table.route(i)[k[i]..=held_to[i]] {
                if let Some(j) = ctx
                    .map
                    .exclusive_set(a)
                    .iter()
                    .find_map(|b| c.owner[b.index()].filter(|&o| o as usize != i))
                {
                    return Err(RestoreError::Overlap {
                        a: j as usize,
                        b: i,
                        area: ctx.map.area(a).name.clone(),
                    });
                }
                c.take(ctx, i, a);
            }
        }
        Ok(c)
    }

    pub fn k(&self, i: usize) -> usize {
        self.k[i]
    }

    pub fn held_to(&self, i: usize) -> usize {
        self.held_to[i]
    }

    pub fn n_robots(&self) -> usize {
        self.k.len()
    }

    /// Areas held by robot `i` (paper `R_i`, before widening), in route order.
    pub fn held<'a>(&self, ctx: &'a Ctx<'_>, i: usize) -> &'a [AreaId] {
        &ctx.table.route(i)[self.k[i]..=self.held_to[i]]
    }

    /// What robot `i` excludes the others from now: the exclusive sets of what it holds.
    pub fn held_set(&self, ctx: &Ctx<'_>, i: usize) -> claimnav_map::AreaSet {
        ctx.map.exclusive_union(self.held(ctx, i))
    }

    /// Which robots cannot finish while the robots in `stuck` stay where they are (a robot whose
    /// agent is gone): a robot whose route ahead needs what a stuck robot holds is
    /// [`Blocked::Directly`]; one whose route ahead needs what such a robot holds is
    /// [`Blocked::Behind`] (transitively). Robots in `stuck` and robots at their goal are
    /// [`Blocked::No`].
    pub fn blocked_by(&self, ctx: &Ctx<'_>, stuck: &[usize]) -> Vec<Blocked> {
        let n = self.n_robots();
        let mut out = vec![Blocked::No; n];
        let needs = |i: usize, j: usize| {
            ctx.table
                .remaining(i, self.k[i])
                .is_some_and(|r| r.intersects(&self.held_set(ctx, j)))
        };
        let free = |i: usize, out: &[Blocked]| {
            !stuck.contains(&i) && !self.is_done(ctx, i) && out[i] == Blocked::No
        };
        let mut front: Vec<usize> = stuck.iter().copied().filter(|&j| j < n).collect();
        let mut level = Blocked::Directly;
        while !front.is_empty() {
            let next: Vec<usize> = (0..n)
                .filter(|&i| free(i, &out) && front.iter().any(|&j| j != i && needs(i, j)))
                .collect();
            for &i in &next {
                out[i] = level;
            }
            front = next;
            level = Blocked::Behind;
        }
        out
    }

    pub fn is_done(&self, ctx: &Ctx<'_>, i: usize) -> bool {
        self.k[i] == ctx.table.last(i)
    }

    pub fn all_done(&self, ctx: &Ctx<'_>) -> bool {
        (0..self.n_robots()).all(|i| self.is_done(ctx, i))
    }

    /// Whether robot `i` may cross into its next area now.
    pub fn can_move(&self, i: usize) -> bool {
        self.held_to[i] > self.k[i]
    }

    /// A compact key of the state (positions and holdings).
    pub fn key(&self) -> Vec<(u32, u32)> {
        self.k
            .iter()
            .zip(&self.held_to)
            .map(|(&k, &h)| (k as u32, h as u32))
            .collect()
    }

    fn take(&mut self, ctx: &Ctx<'_>, i: usize, area: AreaId) {
        for a in ctx.map.exclusive_areas(area).iter().copied() {
            self.owner[a.index()] = Some(i as u32);
        }
    }

    fn claimable(&self, ctx: &Ctx<'_>, i: usize, area: AreaId) -> bool {
        ctx.map
            .exclusive_set(area)
            .iter()
            .all(|a| self.owner[a.index()].is_none_or(|o| o as usize == i))
    }

    fn grant(&mut self, ctx: &Ctx<'_>, i: usize, to: usize, report: &mut UpdateReport) {
        for t in self.held_to[i] + 1..=to {
            self.take(ctx, i, ctx.table.route(i)[t]);
        }
        report.areas_granted += to.saturating_sub(self.held_to[i]);
        self.held_to[i] = self.held_to[i].max(to);
    }

    /// Gives back everything but the current area (the paper's from-scratch rebuild).
    fn reset_to_current(&mut self, ctx: &Ctx<'_>, i: usize) {
        for t in self.k[i] + 1..=self.held_to[i] {
            for a in ctx
                .map
                .exclusive_areas(ctx.table.route(i)[t])
                .iter()
                .copied()
            {
                self.owner[a.index()] = None;
            }
        }
        self.held_to[i] = self.k[i];
        self.take(ctx, i, ctx.table.route(i)[self.k[i]]);
    }

    /// Robot `i` crosses the interface into its next area, releasing the area it leaves.
    pub fn cross(&mut self, ctx: &Ctx<'_>, i: usize) -> Result<(), CrossError> {
        if i >= self.n_robots() {
            return Err(CrossError::UnknownRobot(i));
        }
        if self.is_done(ctx, i) {
            return Err(CrossError::AtGoal(i));
        }
        if !self.can_move(i) {
            return Err(CrossError::NotHeld(i));
        }
        let route = ctx.table.route(i);
        let left = route[self.k[i]];
        self.cov.advance(&ctx.table, i, self.k[i], self.k[i] + 1);
        self.k[i] += 1;
        for a in ctx.map.exclusive_areas(left).iter().copied() {
            self.owner[a.index()] = None;
        }
        // Re-assert what is still held (an exclusive set shared with a held area stays held).
        for &a in &route[self.k[i]..=self.held_to[i]] {
            self.take(ctx, i, a);
        }
        self.dirty[i] = true;
        for b in ctx.map.exclusive_areas(left).iter().copied() {
            for &j in ctx.table.touching(b) {
                self.dirty[j as usize] = true;
            }
        }
        Ok(())
    }

    /// Two robots and an area they both hold (counting sub-/super-areas and single-robot zones),
    /// if any: an independent check of requirement 1 over all pairs, for tests and the verifier
    /// (the policy itself never grants such a claim).
    pub fn safety_violation(&self, ctx: &Ctx<'_>) -> Option<(usize, usize, AreaId)> {
        let n = self.n_robots();
        let sets: Vec<claimnav_map::AreaSet> = (0..n).map(|i| self.held_set(ctx, i)).collect();
        for i in 0..n {
            for j in i + 1..n {
                if let Some(a) = sets[i].intersection(&sets[j]).iter().next() {
                    return Some((i, j, a));
                }
            }
        }
        None
    }
}

/// Which robots count when asking "does this area meet another robot's remaining route?".
enum Scope<'g> {
    All,
    Group(&'g [usize]),
}

struct Eval<'a, 'm> {
    ctx: &'a Ctx<'m>,
}

impl Eval<'_, '_> {
    fn meets(&self, c: &Claims, scope: &Scope<'_>, i: usize, area: AreaId) -> bool {
        let ctx = self.ctx;
        match scope {
            Scope::All => c.cov.meets_others(ctx.map, &ctx.table, i, c.k[i], area),
            Scope::Group(g) => g.iter().any(|&j| {
                j != i
                    && ctx
                        .table
                        .remaining(j, c.k[j])
                        .is_some_and(|r| r.intersects(ctx.map.exclusive_set(area)))
            }),
        }
    }

    /// `k_free`, or `None` when no later area is a free waiting place.
    fn k_free(&self, c: &Claims, scope: &Scope<'_>, i: usize, need_wait: bool) -> Option<usize> {
        let route = self.ctx.table.route(i);
        (c.k[i] + 1..route.len()).find(|&t| {
            (!need_wait || self.ctx.map.area(route[t]).wait_allowed)
                && !self.meets(c, scope, i, route[t])
        })
    }

    /// `k_claim`: the largest index such that everything from `k_t` to it is claimable.
    fn k_claim(&self, c: &Claims, i: usize) -> usize {
        let route = self.ctx.table.route(i);
        let mut t = c.k[i];
        while t < route.len() - 1 && c.claimable(self.ctx, i, route[t + 1]) {
            t += 1;
        }
        t
    }

    /// First index of `T` (the in-conflict approach to the goal), or `route.len()` when empty.
    fn t_start(&self, c: &Claims, scope: &Scope<'_>, i: usize) -> usize {
        let route = self.ctx.table.route(i);
        let mut s = route.len();
        while s > c.k[i] + 1 && self.meets(c, scope, i, route[s - 1]) {
            s -= 1;
        }
        s
    }

    /// The head-on test of `k_nblock` for waiting at index `kappa`: no other robot `j` enters
    /// `barvp(p_i[κ])` at an index `q > k_j` coming from an area that meets `p_i[κ+1]`.
    fn head_on_ok(&self, c: &Claims, i: usize, kappa: usize) -> bool {
        let (map, table) = (self.ctx.map, &self.ctx.table);
        let route = table.route(i);
        let Some(&next) = route.get(kappa + 1) else {
            return true;
        };
        let next_ex = map.exclusive_set(next);
        map.barvp(route[kappa]).iter().all(|w| {
            table.visits(w).iter().all(|&(j, q)| {
                let (j, q) = (j as usize, q as usize);
                j == i
                    || q <= c.k[j]
                    || !next_ex.intersects(map.exclusive_set(table.route(j)[q - 1]))
            })
        })
    }

    /// Whether a schedule still exists once robot `i` holds up to `kappa` (and everyone has
    /// reached the end of their claims), within `budget_states`.
    fn schedule_ok(
        &self,
        c: &Claims,
        i: usize,
        kappa: usize,
        budget_states: usize,
        report: &mut UpdateReport,
    ) -> bool {
        report.schedule_checks += 1;
        let mut proj = c.held_to.clone();
        proj[i] = kappa;
        feasibility::schedule_exists(self.ctx.map, &self.ctx.table, &proj, budget_states)
            == Feasibility::Feasible
    }
}

/// Coordinating groups (paper, "Coordinating agent selection"): horizon
/// `vp(p_i[k_t..=k_h])` with `k_h = max(k_free, k_t + N_h)` (clamped to the route), robots
/// paired when horizons overlap, groups the connected components. Sorted by smallest member.
pub fn groups(ctx: &Ctx<'_>, c: &Claims) -> Vec<Vec<usize>> {
    let n = c.n_robots();
    let eval = Eval { ctx };
    let mut uf: Vec<usize> = (0..n).collect();
    fn find(uf: &mut [usize], mut x: usize) -> usize {
        while uf[x] != x {
            uf[x] = uf[uf[x]];
            x = uf[x];
        }
        x
    }
    let mut first_at: Vec<Option<usize>> = vec![None; ctx.map.areas.len()];
    for i in 0..n {
        let last = ctx.table.last(i);
        let kf = eval.k_free(c, &Scope::All, i, false).unwrap_or(last);
        let kh = kf.max(c.k[i] + ctx.params.n_h).min(last);
        for &a in &ctx.table.route(i)[c.k[i]..=kh] {
            for b in ctx.map.exclusive_areas(a).iter().copied() {
                match first_at[b.index()] {
                    None => first_at[b.index()] = Some(i),
                    Some(j) => {
                        let (ri, rj) = (find(&mut uf, i), find(&mut uf, j));
                        if ri != rj {
                            uf[ri.max(rj)] = ri.min(rj);
                        }
                    }
                }
            }
        }
    }
    let mut by_root: Vec<Vec<usize>> = vec![Vec::new(); n];
    for i in 0..n {
        let r = find(&mut uf, i);
        by_root[r].push(i);
    }
    by_root.into_iter().filter(|g| !g.is_empty()).collect()
}

/// The coordinating groups of robots standing at route indices `positions`, without claims:
/// the grouping the `joint` baseline (one MPC per group) uses, where robots move by their own
/// plan and the area index just follows each robot.
pub fn groups_at(ctx: &Ctx<'_>, positions: &[usize]) -> Vec<Vec<usize>> {
    let k: Vec<usize> = positions
        .iter()
        .enumerate()
        .map(|(i, &k)| k.min(ctx.table.last(i)))
        .collect();
    let c = Claims {
        cov: Coverage::build(ctx.map, &ctx.table, &k),
        held_to: k.clone(),
        owner: vec![None; ctx.map.areas.len()],
        dirty: vec![false; k.len()],
        k,
    };
    groups(ctx, &c)
}

/// Algorithm 1 over all groups; call after every crossing (and once at the start).
pub fn update(ctx: &Ctx<'_>, c: &mut Claims) -> UpdateReport {
    let mut report = UpdateReport {
        groups: groups(ctx, c),
        ..Default::default()
    };
    let eval = Eval { ctx };
    let groups = std::mem::take(&mut report.groups);
    match ctx.params.variant {
        PolicyVariant::Claimnav => {
            for g in &groups {
                let todo: Vec<usize> = g.iter().copied().filter(|&i| c.dirty[i]).collect();
                for &i in &todo {
                    claim_conflict_areas(&eval, c, i, &mut report);
                }
                for &i in &todo {
                    claim_nconf(&eval, c, &Scope::All, i, &mut report);
                }
            }
            let stuck = (0..c.n_robots()).all(|i| !c.can_move(i));
            if stuck && !c.all_done(ctx) {
                for i in 0..c.n_robots() {
                    if c.is_done(ctx, i) {
                        continue;
                    }
                    let next = ctx.table.route(i)[c.k[i] + 1];
                    if c.claimable(ctx, i, next)
                        && eval.schedule_ok(c, i, c.k[i] + 1, ctx.params.budget_states, &mut report)
                    {
                        c.grant(ctx, i, c.k[i] + 1, &mut report);
                        report.fallback_used = true;
                        break;
                    }
                }
            }
        }
        PolicyVariant::Paper => {
            for g in &groups {
                for &i in g {
                    c.reset_to_current(ctx, i);
                }
                let scope = Scope::Group(g);
                for &i in g {
                    paper_claim_conflict_areas(&eval, c, &scope, i, &mut report);
                }
                for &i in g {
                    claim_nconf(&eval, c, &scope, i, &mut report);
                }
            }
        }
    }
    c.dirty.iter_mut().for_each(|d| *d = false);
    report.groups = groups;
    report
}

/// Claimnav step 2: through to `k_free` if claimable, else a guarded partial claim.
fn claim_conflict_areas(eval: &Eval<'_, '_>, c: &mut Claims, i: usize, report: &mut UpdateReport) {
    let ctx = eval.ctx;
    if c.is_done(ctx, i) {
        return;
    }
    let scope = Scope::All;
    let e = c.held_to[i];
    let k_free = eval.k_free(c, &scope, i, true);
    if k_free.is_some_and(|kf| e >= kf) {
        return; // already holds through a free waiting place
    }
    let k_claim = eval.k_claim(c, i);
    if let Some(kf) = k_free
        && k_claim >= kf
    {
        c.grant(ctx, i, kf, report);
        return;
    }
    let upper = k_free.map_or(k_claim, |kf| k_claim.min(kf - 1));
    let t_start = eval.t_start(c, &scope, i);
    let route = ctx.table.route(i);
    for kappa in (e + 1..=upper).rev() {
        if kappa >= t_start
            || !ctx.map.area(route[kappa]).wait_allowed
            || !eval.head_on_ok(c, i, kappa)
        {
            continue;
        }
        if eval.schedule_ok(c, i, kappa, ctx.params.partial_budget_states, report) {
            c.grant(ctx, i, kappa, report);
            return;
        }
    }
}

/// Algorithm 1 lines 9–18 as printed (our reading), for comparison.
fn paper_claim_conflict_areas(
    eval: &Eval<'_, '_>,
    c: &mut Claims,
    scope: &Scope<'_>,
    i: usize,
    report: &mut UpdateReport,
) {
    let ctx = eval.ctx;
    if c.is_done(ctx, i) {
        return;
    }
    let last = ctx.table.last(i);
    let k_free = eval.k_free(c, scope, i, false).unwrap_or(last + 1); // past the end
    let k_claim = eval.k_claim(c, i);
    if k_claim >= k_free {
        c.grant(ctx, i, k_free.min(last), report);
        return;
    }
    let t_start = eval.t_start(c, scope, i);
    let upper = k_claim.min(k_free);
    if let Some(kappa) = (c.k[i] + 1..=upper)
        .rev()
        .find(|&kappa| kappa < t_start && eval.head_on_ok(c, i, kappa))
    {
        c.grant(ctx, i, kappa, report);
    }
}

/// Step 3: claim contiguous non-conflict areas ahead, up to `k_t + N_ch`.
fn claim_nconf(
    eval: &Eval<'_, '_>,
    c: &mut Claims,
    scope: &Scope<'_>,
    i: usize,
    report: &mut UpdateReport,
) {
    let ctx = eval.ctx;
    let route = ctx.table.route(i);
    let bound = (c.k[i] + ctx.params.n_ch).min(route.len() - 1);
    let mut t = c.held_to[i];
    while t < bound && !eval.meets(c, scope, i, route[t + 1]) {
        // The printed k_nconf does not test claimability; with N_ch ≤ N_h a non-conflict area of a
        // group cannot be held outside it. The claimnav variant also checks, at no cost.
        if ctx.params.variant == PolicyVariant::Claimnav && !c.claimable(ctx, i, route[t + 1]) {
            break;
        }
        t += 1;
    }
    if t > c.held_to[i] {
        c.grant(ctx, i, t, report);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map() -> SemanticMap {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/s2.toml");
        SemanticMap::load(path).unwrap()
    }

    fn ctx_for<'m>(m: &'m SemanticMap, pairs: &[(&str, &str)]) -> Ctx<'m> {
        let id = |n: &str| m.area_by_name(n).unwrap();
        let routes = pairs
            .iter()
            .map(|(s, g)| m.route(id(s), id(g)).unwrap().areas)
            .collect();
        Ctx::new(m, routes, ClaimParams::default())
    }

    #[test]
    fn robots_with_overlapping_horizons_form_one_group_and_distant_ones_do_not() {
        let m = map();
        // Robots 0 and 1 both head through junction J0 within N_h = 4 areas; robot 2 works at
        // the far end of the warehouse.
        let ctx = ctx_for(&m, &[("N0", "A03"), ("P0", "N1"), ("A33", "P3")]);
        let c = Claims::new(&ctx);
        assert_eq!(groups(&ctx, &c), vec![vec![0, 1], vec![2]]);
    }

    #[test]
    fn claims_are_recomputed_on_crossing_and_released_behind() {
        let m = map();
        let ctx = ctx_for(&m, &[("A03", "N3")]);
        let mut c = Claims::new(&ctx);
        update(&ctx, &mut c);
        let before = c.held_to(0);
        assert!(before > 0, "a lone robot claims ahead");
        assert!(
            c.held_to(0) <= ctx.params.n_ch,
            "but not past the claim horizon N_ch"
        );
        c.cross(&ctx, 0).unwrap();
        assert_eq!(
            c.held(&ctx, 0)[0],
            ctx.table.route(0)[1],
            "the area left behind is released"
        );
        update(&ctx, &mut c);
        assert!(c.held_to(0) >= before, "claims are never revoked");
    }

    /// A robot left where it stopped blocks the robots whose route ahead needs what it holds,
    /// and through them the robots behind; the others are free to finish.
    #[test]
    fn a_stuck_robot_blocks_those_that_need_its_areas_and_those_behind_them() {
        let m = map();
        let ctx = ctx_for(
            &m,
            &[("N0", "A03"), ("P0", "N1"), ("A33", "P3"), ("A03", "P0")],
        );
        // Robot 0 holds N0 and J0; robot 1 (at P0) must pass J0; robot 3 must reach P0, where
        // robot 1 waits; robot 2 works elsewhere.
        let c = Claims::restore(&ctx, &[0, 0, 0, 0], &[1, 0, 0, 0]).unwrap();
        assert_eq!(
            c.blocked_by(&ctx, &[0]),
            vec![Blocked::No, Blocked::Directly, Blocked::No, Blocked::Behind]
        );
        assert_eq!(c.blocked_by(&ctx, &[]), vec![Blocked::No; 4]);
        // Stuck robot 2 is in nobody's way.
        assert_eq!(c.blocked_by(&ctx, &[2]), vec![Blocked::No; 4]);
    }

    /// A restarted coordinator rebuilds the holdings robots report, exactly; and refuses
    /// holdings that overlap or do not fit the routes.
    #[test]
    fn restore_rebuilds_reported_holdings_and_refuses_overlaps() {
        let m = map();
        let ctx = ctx_for(&m, &[("N0", "A03"), ("A33", "P3")]);
        let mut live = Claims::new(&ctx);
        update(&ctx, &mut live);
        live.cross(&ctx, 0).unwrap();
        update(&ctx, &mut live);
        let (k, held): (Vec<usize>, Vec<usize>) =
            (0..2).map(|i| (live.k(i), live.held_to(i))).unzip();
        let restored = Claims::restore(&ctx, &k, &held).unwrap();
        assert_eq!(restored.key(), live.key());
        assert_eq!(restored.owner, live.owner, "the same areas are held");
        // Robot 1 claiming robot 0's current area.
        let ctx2 = ctx_for(&m, &[("N0", "A03"), ("N0", "A03")]);
        let err = Claims::restore(&ctx2, &[0, 0], &[0, 0]).unwrap_err();
        assert!(
            matches!(err, RestoreError::Overlap { a: 0, b: 1, .. }),
            "{err}"
        );
        assert!(matches!(
            Claims::restore(&ctx, &[2, 0], &[1, 0]),
            Err(RestoreError::OffRoute { robot: 0, .. })
        ));
        assert!(matches!(
            Claims::restore(&ctx, &[0], &[0]),
            Err(RestoreError::Count { .. })
        ));
    }
}
