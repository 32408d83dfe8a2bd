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
//!    the feasibility module). With that check in place `T` and the head-on test add no safety
//!    and only refuse: on a busy map every area of a robot's route meets someone's, so `T`
//!    covers the whole route and the robot may wait nowhere but at a free place, often none
//!    (S3, counted with an instrumented build: `T` refused 70 % of the steps robots stood for
//!    an area nobody held, the head-on test 24 %; docs/BENCHMARKS.md). They are off by default
//!    ([`ClaimParams::trap_filters`]; `--claim-ahead far` keeps them, as before issue 11).
//! 4. **A progress fallback.** If after Algorithm 1 no robot can move and not all are done,
//!    robots in priority order are offered a single-step claim (outside the `T`/head-on filters),
//!    again only into a state that still has a schedule. The instance's feasibility is checked
//!    before the run, every grant keeps it, and the first move of any schedule is such a single
//!    step: so some robot always gets one. This is what makes the progress requirement hold for
//!    every interleaving, not only for most.
//! 5. **A robot that has waited asks** ([`nudge`], [`crate::asking`]). A robot that has stood at
//!    the closed exit of what it holds for a control period asks for more with the full
//!    search, through to the nearest place to wait: the partial claims' small budget often
//!    cannot show a claim safe that the full search can, and a robot is evaluated again only
//!    when a crossing touches its route. Granted on the fallback's terms (claimable, a schedule
//!    with it), so it keeps safety and progress; the verifier's adversary may make any robot
//!    that holds nothing ahead ask at any moment ([`ClaimParams::ask_when_waiting`]). One-shot
//!    fleets of more than [`crate::asking::ASK_MAX_ROBOTS`] do not ask ([`ClaimParams::asks`]):
//!    a request searches the whole fleet's schedule, which a hundred robots cannot afford.

use claimnav_map::{AreaId, SemanticMap};
use serde::Serialize;

use crate::feasibility::{self, Feasibility};
use crate::fleet::{Coverage, RouteTable};

mod blocked;
mod eval;
mod groups;
mod paper;
mod state;
mod steps;

use eval::{Eval, Scope};
use paper::paper_claim_conflict_areas;
use steps::{claim_conflict_areas, claim_nconf};

pub use groups::{groups, groups_at};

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
    /// Same-direction following ([`Claims::can_follow`]): a robot may follow another into an
    /// area that allows it. Off: every area is held by one robot at a time (the paper's rule).
    pub sharing: bool,
    /// Claim conflict areas only as far as the nearest waiting place that keeps a schedule
    /// (else through to `k_free`), instead of through to `k_free` first.
    pub short_claims: bool,
    /// A robot claims contested areas only once it holds at most this many areas ahead of the
    /// one it is in (`None`: whenever it is evaluated).
    pub claim_lead: Option<usize>,
    /// Filter partial claims by the paper's `T` (the approach to an in-conflict goal) and the
    /// head-on test before the schedule check. Off (the default): the schedule check alone
    /// decides, which refuses every trap they refuse and lets robots into the many places they
    /// refuse needlessly (on a busy map `T` covers a robot's whole route).
    pub trap_filters: bool,
    /// A robot that has stood at the closed exit of what it holds for
    /// [`crate::asking::NUDGE_AFTER_S`] asks for more with the full search ([`nudge`]), in the
    /// one-shot closed loop and coordinator as in lifelong operation; the verifier's adversary
    /// may make any robot that holds nothing ahead ask at any moment. Off with
    /// `--claim-ahead far` (the policy before issue 11), and in one-shot fleets of more than
    /// [`crate::asking::ASK_MAX_ROBOTS`] ([`ClaimParams::asks`]). Lifelong fleets always ask.
    pub ask_when_waiting: bool,
}

impl ClaimParams {
    /// Whether the robots of a one-shot fleet of `n_robots` ask when they have waited
    /// ([`ClaimParams::ask_when_waiting`], in fleets of up to [`crate::asking::ASK_MAX_ROBOTS`];
    /// only claimnav's policy asks). The closed loops and the verifier's adversary follow it.
    pub fn asks(&self, n_robots: usize) -> bool {
        self.ask_when_waiting
            && self.variant == PolicyVariant::Claimnav
            && n_robots <= crate::asking::ASK_MAX_ROBOTS
    }
}

impl Default for ClaimParams {
    fn default() -> Self {
        Self {
            n_h: 4,
            n_ch: 4,
            variant: PolicyVariant::Claimnav,
            budget_states: feasibility::DEFAULT_BUDGET_STATES,
            partial_budget_states: 8,
            sharing: true,
            short_claims: true,
            claim_lead: Some(0),
            trap_filters: false,
            ask_when_waiting: true,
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

    /// How many robots may hold area bit `a` at once: the map's `capacity` with sharing on in
    /// claimnav's policy, else 1 (the paper's rule). Above 1 only on an area whose holding
    /// excludes nothing else (the loader's rule), so its bit is held through it alone.
    #[inline]
    pub fn capacity(&self, a: AreaId) -> u32 {
        if self.params.sharing && self.params.variant == PolicyVariant::Claimnav {
            self.map.area(a).capacity
        } else {
            1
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
    /// A second holder of an area bit: a robot following the owner through it
    /// ([`Claims::can_follow`]). Only ever set where the owner is set.
    follower: Vec<Option<u32>>,
    /// The holders of areas with room for more than one robot ([`Ctx::capacity`]), as (area,
    /// robot) pairs: such an area's bit has no owner or follower. Empty on most maps.
    guests: Vec<(u32, u32)>,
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

/// Two robots holding an area they may not both hold ([`Claims::safety_violation`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SafetyViolation {
    pub robots: [usize; 2],
    pub area: AreaId,
    pub why: &'static str,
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
    /// Schedule searches with the full budget ([`ClaimParams::budget_states`]: the fallback's
    /// and a long-waiting robot's) that ran out of it: a step the policy could not show safe in
    /// time and so did not grant. Progress then rests on another robot's step; a state where
    /// none is left is a deadlock, which the verifier finds and reports as one.
    pub undecided_checks: usize,
}

impl UpdateReport {
    pub fn largest_group(&self) -> usize {
        self.groups.iter().map(Vec::len).max().unwrap_or(0)
    }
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
            // A grant can let robots behind the grantee follow it (it now holds its next area):
            // they are marked again and evaluated in another pass. Holdings only grow, so this
            // ends; the bound is a guard.
            for _ in 0..=c.n_robots() {
                for g in &groups {
                    let todo: Vec<usize> = g.iter().copied().filter(|&i| c.dirty[i]).collect();
                    for &i in &todo {
                        c.dirty[i] = false;
                    }
                    for &i in &todo {
                        claim_conflict_areas(&eval, c, i, &mut report);
                    }
                    for &i in &todo {
                        claim_nconf(&eval, c, &Scope::All, i, &mut report);
                    }
                }
                if !c.dirty.iter().any(|&d| d) {
                    break;
                }
            }
            let stuck = (0..c.n_robots()).all(|i| !c.can_move(i));
            if stuck && !c.all_done(ctx) {
                for i in 0..c.n_robots() {
                    if c.is_done(ctx, i) {
                        continue;
                    }
                    if c.claimable_at(ctx, i, c.k[i] + 1)
                        && eval.schedule_ok(c, i, c.k[i] + 1, true, &mut report)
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

/// Offers robot `i`, which holds nothing ahead of the area it is in and has waited there, more
/// with the full schedule-search budget, as the progress fallback does when nobody can move:
/// through to the nearest place to wait after its claims if every area up to it is free of
/// others' claims (or may be followed into) and a schedule still exists with it, else the one
/// area after its claims on the same terms. A robot that has waited long asks this way: in a
/// fleet that never drains (lifelong operation) some robot's moving on keeps the fallback from
/// ever reaching it, and in any fleet the partial claims' small search ([`Eval::schedule_ok`])
/// often cannot show a safe claim that the full one finds (on S3 it halves the waits for an
/// area nobody holds: docs/BENCHMARKS.md). `true` when granted (and the policy has run on).
/// The grant is made on the fallback's terms, so it keeps what every grant keeps: nothing held
/// by more robots than it allows, and a schedule for every robot (the verifiers' adversary may
/// make any such robot ask at any moment).
pub fn nudge(ctx: &Ctx<'_>, c: &mut Claims, i: usize) -> bool {
    nudge_counted(ctx, c, i, &mut UpdateReport::default())
}

/// [`nudge`], counting its schedule searches (and the updates after a grant) into `report`.
pub fn nudge_counted(ctx: &Ctx<'_>, c: &mut Claims, i: usize, report: &mut UpdateReport) -> bool {
    if ctx.params.variant != PolicyVariant::Claimnav || i >= c.n_robots() {
        return false;
    }
    let e = c.held_to[i];
    if e >= ctx.table.last(i) {
        return false;
    }
    let eval = Eval { ctx };
    let route = ctx.table.route(i);
    // The nearest place to wait, if everything up to it can be had: one search.
    let k_claim = eval.k_claim(c, i);
    let wait_at = (e + 1..=k_claim).find(|&t| ctx.map.area(route[t]).wait_allowed);
    let to = match wait_at {
        Some(w) if eval.schedule_ok(c, i, w, true, report) => w,
        Some(w) if w == e + 1 => return false,
        _ if c.claimable_at(ctx, i, e + 1) && eval.schedule_ok(c, i, e + 1, true, report) => e + 1,
        _ => return false,
    };
    c.grant(ctx, i, to, report);
    let after = update(ctx, c);
    report.schedule_checks += after.schedule_checks;
    report.undecided_checks += after.undecided_checks;
    true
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
    fn robots_ask_in_fleets_up_to_the_measured_size_and_only_under_claimnavs_policy() {
        let p = ClaimParams::default();
        let max = crate::asking::ASK_MAX_ROBOTS;
        assert!(p.asks(1) && p.asks(max));
        assert!(
            !p.asks(max + 1),
            "a larger fleet drives on the claims alone"
        );
        let paper = ClaimParams {
            variant: PolicyVariant::Paper,
            ..p
        };
        assert!(!paper.asks(3), "Algorithm 1 as printed has no requests");
        let off = ClaimParams {
            ask_when_waiting: false,
            ..p
        };
        assert!(!off.asks(3));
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
        // Robot 0 holds N0 and both halves of junction J0 (it turns south into the aisle);
        // robot 1 (at P0) must pass J0's south half; robot 3 must reach P0, where robot 1
        // waits; robot 2 works elsewhere.
        let c = Claims::restore(&ctx, &[0, 0, 0, 0], &[2, 0, 0, 0]).unwrap();
        assert_eq!(
            c.blocked_by(&ctx, &[0]),
            vec![Blocked::No, Blocked::Directly, Blocked::No, Blocked::Behind]
        );
        assert_eq!(c.blocked_by(&ctx, &[]), vec![Blocked::No; 4]);
        // Stuck robot 2 is in nobody's way.
        assert_eq!(c.blocked_by(&ctx, &[2]), vec![Blocked::No; 4]);
    }

    /// Two robots merging into a cell with room for two hold it at once; a third may not join
    /// them, nor a robot that would pass one of them head-on while there is room; counted
    /// against the capacity, two holders are safe, three or a head-on pair a violation; with
    /// sharing off the cell is held by one robot at a time.
    #[test]
    fn an_area_with_room_for_two_is_held_by_two_merging_never_by_three_nor_head_on() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/maps/capacity.toml");
        let m = SemanticMap::load(path).unwrap();
        let l1 = m.area_by_name("L1").unwrap();
        // Robots 0 and 2 east from the hall, robot 1 east from the pocket north of L1, robot 3
        // from the pocket south of L2 west to the hall (through L1 the other way).
        let ctx = ctx_for(&m, &[("W", "E"), ("PN", "E"), ("W", "E"), ("PS", "W")]);
        let at = |name: &str, i: usize| {
            let a = m.area_by_name(name).unwrap();
            ctx.table.route(i).iter().position(|&b| b == a).unwrap()
        };
        // Robot 0 in L0 holding L1; robot 1 in PN holding L1 (merging into it, both on east).
        let two = Claims::restore(
            &ctx,
            &[at("L0", 0), 0, 0, 0],
            &[at("L1", 0), at("L1", 1), 0, 0],
        )
        .unwrap();
        assert_eq!(two.holders(&ctx, l1).collect::<Vec<_>>(), vec![0, 1]);
        assert_eq!(two.co_holders(&ctx, 0), vec![1]);
        assert_eq!(two.shared_areas(), 1);
        assert!(two.safety_violation(&ctx).is_none());
        assert!(!two.claimable(&ctx, 2, l1), "no room for a third");
        let one = Claims::restore(
            &ctx,
            &[at("L0", 0), 0, 0, 0],
            &[at("L1", 0), 0, 0, at("L2", 3)],
        )
        .unwrap();
        assert!(one.claimable(&ctx, 1, l1), "room for one more, merging");
        assert!(
            !one.claimable(&ctx, 3, l1),
            "room, but head-on with robot 0"
        );
        let head_on = Claims::restore(
            &ctx,
            &[at("L0", 0), 0, 0, 0],
            &[at("L1", 0), 0, 0, at("L1", 3)],
        );
        assert!(
            matches!(head_on, Err(RestoreError::Overlap { .. })),
            "{head_on:?}"
        );
        let three = Claims::restore(
            &ctx,
            &[at("L0", 0), 0, 0, 0],
            &[at("L1", 0), at("L1", 1), at("L1", 2), 0],
        );
        assert!(
            matches!(three, Err(RestoreError::Overlap { .. })),
            "{three:?}"
        );
        let off_params = ClaimParams {
            sharing: false,
            ..ClaimParams::default()
        };
        let off = Ctx::new(
            &m,
            (0..2).map(|i| ctx.table.route(i).to_vec()).collect(),
            off_params,
        );
        assert!(Claims::restore(&off, &[at("L0", 0), 0], &[at("L1", 0), at("L1", 1)]).is_err());
    }

    /// A restarted coordinator rebuilds the holdings robots report, exactly; and refuses
    /// holdings that overlap or do not fit the routes.
    #[test]
    fn a_robot_that_asks_is_granted_through_a_junction_to_the_nearest_place_to_wait() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/s1.toml");
        let m = SemanticMap::load(path).unwrap();
        // Robot 0 from W1 east through the junction J (no waiting there) to E2; robot 1 from S1
        // to the station S3, away from it.
        let ctx = ctx_for(&m, &[("W1", "E2"), ("S1", "S3")]);
        let mut c = Claims::new(&ctx);
        assert_eq!(
            c.held_to(0),
            0,
            "holds only where it stands before any grant"
        );
        assert!(nudge(&ctx, &mut c, 0));
        let held: Vec<&str> = c
            .held(&ctx, 0)
            .iter()
            .map(|a| m.area(*a).name.as_str())
            .collect();
        // Through J, at least to E1, the first place after it to wait: never left in J alone.
        assert!(held.starts_with(&["W1", "J", "E1"]), "{held:?}");
        // A robot may not be granted what another holds: robot 1, from S1 to W1 through J,
        // asks once robot 0 holds J and is refused, and nothing changes.
        let ctx = ctx_for(&m, &[("W1", "E2"), ("S1", "W1")]);
        let mut c = Claims::new(&ctx);
        assert!(nudge(&ctx, &mut c, 0));
        let key = c.key();
        assert!(!nudge(&ctx, &mut c, 1), "{key:?}");
        assert_eq!(c.key(), key);
    }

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
