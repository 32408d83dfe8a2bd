//! Lifelong operation: a fleet whose routes change as robots take task after task.
//!
//! [`Fleet`] is the claim state of [`crate::policy`] under changing routes. A robot at the end
//! of its route is *idle*; [`Fleet::assign`] gives it a new route (to the next station of a
//! task), and moves idle robots that stand in the way out to a parking place first. A route is
//! adopted only if a schedule still exists from the state where every robot has reached the end
//! of its claims ([`crate::feasibility::schedule_exists`]): the invariant every grant of the
//! policy keeps, so the policy's safety and progress arguments carry over unchanged from one
//! route to the next. Claims already granted stay valid: a robot keeps what it holds, and only
//! the part of a route beyond its claims is ever replaced ([`Fleet::reroute`]).
//!
//! [`Dispatcher`] is the task queue over a [`Fleet`]: tasks (stations to visit in order, a
//! dwell at each, an optional robot, a priority, an earliest start, or a patrol that repeats),
//! assigned to the nearest free robot by route length, their status kept with times. Pure: the
//! caller passes the time and tells which robots have physically arrived.

use std::collections::BTreeMap;

use claimnav_map::{AreaId, AreaSet, InterfaceId, SemanticMap};
use serde::Serialize;

use crate::feasibility::{self, Feasibility};
use crate::instance;
use crate::policy::{self, ClaimParams, Claims, CrossError, Ctx, UpdateReport, update};

mod dispatch;
pub mod file;
pub mod source;
pub mod verify;

pub use dispatch::{Change, Dispatcher, Task, TaskRejection, TaskSpec, TaskState, TickReport};

/// How long a robot waits at the end of its claims before it asks ([`Fleet::nudge`]).
pub use crate::asking::NUDGE_AFTER_S;

/// The claim horizon for non-conflict areas of a lifelong fleet: [`ClaimParams::n_ch`] is
/// capped at this ([`Fleet::new`]). A non-conflict area is one no other robot's route *known
/// now* needs; in a lifelong fleet routes keep coming, and a robot given a new task after the
/// grant can find such an area held by a robot that reaches it only later (the "early" waits
/// of the wait breakdown). With 2 instead of 4, S4's lifelong fleet does more tasks and waits
/// less (docs/BENCHMARKS.md, "Lifelong operation"). As safe and live as 4: a robot that claims
/// fewer free areas ends its claims in an area no other route needs, from which the areas it no
/// longer claims are free moves ([`crate::feasibility`]), so every schedule of the longer claim
/// is still there; the lifelong verifier runs with the cap, as every lifelong run does.
pub const LIFELONG_N_CH: usize = 2;

/// No crossing and no task change for this long while tasks are open is a stall, s.
pub const STALL_AFTER_S: f64 = 30.0;

/// Why a route was not adopted now. Every refusal leaves the fleet as it was.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, thiserror::Error)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum Refusal {
    #[error("robot {robot} is not part of the fleet")]
    UnknownRobot { robot: usize },
    #[error("robot {robot} is still on its way (only an idle robot takes a new route)")]
    Busy { robot: usize },
    #[error("area \"{area}\" does not allow waiting")]
    NoWait { area: String },
    #[error("robot {by} is bound for \"{area}\" (or stays there)")]
    GoalTaken { area: String, by: usize },
    #[error("no route from \"{from}\" to \"{to}\"")]
    Unreachable { from: String, to: String },
    #[error("robot {robot} stands in the way and no parking place is free of every route")]
    NoParking { robot: usize },
    #[error("no schedule brings every robot to the end of its route with this route adopted")]
    NoSchedule,
    #[error("no schedule found within {budget_states} states with this route adopted")]
    Undecided { budget_states: usize },
}

impl Refusal {
    /// A short, stable name for counting refusals by reason.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::UnknownRobot { .. } => "unknown_robot",
            Self::Busy { .. } => "busy",
            Self::NoWait { .. } => "no_wait",
            Self::GoalTaken { .. } => "goal_taken",
            Self::Unreachable { .. } => "unreachable",
            Self::NoParking { .. } => "no_parking",
            Self::NoSchedule => "no_schedule",
            Self::Undecided { .. } => "undecided",
        }
    }
}

/// What an adopted assignment changed.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Adopted {
    /// Idle robots sent out of the way first, each with its parking area.
    pub moved_out: Vec<(usize, AreaId)>,
    /// The robot itself was sent to this parking place instead: the robots in its way could
    /// not get out past it. Its new route is not under way; it is asked again from there.
    pub stepped_aside: Option<AreaId>,
}

/// A robot's new route: its areas, the interfaces between them, and the index in it of the
/// area the robot is in.
type NewRoute = (Vec<AreaId>, Vec<InterfaceId>, usize);

/// What [`Fleet::retire`] did to the other robots.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Retired {
    /// Rerouted round the gone robot's areas.
    pub rerouted: Vec<usize>,
    /// No way round: their route now ends with what they hold (their task cannot be done).
    pub stopped_short: Vec<usize>,
    /// Robots that cannot move again either (following it into its areas, or with no way
    /// round and unable to stop short): retired with it, their areas closed too.
    pub out_of_service: Vec<usize>,
}

/// The claim state of a fleet whose routes change (module doc).
#[derive(Debug, Clone)]
pub struct Fleet<'m> {
    map: &'m SemanticMap,
    ctx: Ctx<'m>,
    claims: Claims,
    interfaces: Vec<Vec<InterfaceId>>,
    /// Where idle robots may be parked out of the way.
    parking: Vec<AreaId>,
    /// Areas closed by an operator: no new route passes them.
    closed: AreaSet,
    /// Stations that open tasks are bound for: a robot is parked there only when no other
    /// station will do.
    reserved: AreaSet,
    /// Bumped on every change of routes, claims, closed or reserved areas: an assignment
    /// refused at one version is refused again at the same one.
    version: u64,
    /// Per robot, the version at which its last request ([`Fleet::nudge`]) was refused: the
    /// same request in the same state is refused again without a search.
    nudge_refused: Vec<Option<u64>>,
}

impl<'m> Fleet<'m> {
    /// Every robot idle in its start area. Start areas must not conflict pairwise. The claim
    /// horizon `params.n_ch` is capped at [`LIFELONG_N_CH`].
    pub fn new(
        map: &'m SemanticMap,
        starts: &[AreaId],
        params: ClaimParams,
    ) -> Result<Self, instance::Rejection> {
        if let Some((a, b)) = (0..starts.len())
            .flat_map(|a| (a + 1..starts.len()).map(move |b| (a, b)))
            .find(|&(a, b)| map.conflicts(starts[a], starts[b]))
        {
            return Err(instance::Rejection::SharedStart {
                a,
                b,
                area_a: map.area(starts[a]).name.clone(),
                area_b: map.area(starts[b]).name.clone(),
            });
        }
        let params = ClaimParams {
            n_ch: params.n_ch.min(LIFELONG_N_CH),
            ..params
        };
        let ctx = Ctx::new(map, starts.iter().map(|&s| vec![s]).collect(), params);
        let claims = Claims::new(&ctx);
        // Parking places are the stations (every area a robot can wait in, on a map that marks
        // none): a robot parked in a one-way lane would have to turn round in the junction
        // after it when its next route goes back, which is nothing a fleet should ask of it.
        let parking = instance::candidate_areas(map);
        Ok(Self {
            map,
            ctx,
            claims,
            interfaces: vec![Vec::new(); starts.len()],
            parking,
            closed: AreaSet::with_capacity(map.areas.len()),
            reserved: AreaSet::with_capacity(map.areas.len()),
            version: 0,
            nudge_refused: vec![None; starts.len()],
        })
    }

    pub fn ctx(&self) -> &Ctx<'m> {
        &self.ctx
    }

    pub fn claims(&self) -> &Claims {
        &self.claims
    }

    pub fn n_robots(&self) -> usize {
        self.claims.n_robots()
    }

    /// Robot `i`'s route: its areas and the interfaces between them.
    pub fn route(&self, i: usize) -> (&[AreaId], &[InterfaceId]) {
        (self.ctx.table.route(i), &self.interfaces[i])
    }

    /// The area robot `i` is in.
    pub fn area(&self, i: usize) -> AreaId {
        self.ctx.table.route(i)[self.claims.k(i)]
    }

    /// Where robot `i`'s route ends.
    pub fn goal(&self, i: usize) -> AreaId {
        self.ctx.table.route(i)[self.ctx.table.last(i)]
    }

    /// At the end of its route: free to take a new one.
    pub fn is_idle(&self, i: usize) -> bool {
        self.claims.is_done(&self.ctx, i)
    }

    /// Whether robot `i` is on its way but holds nothing beyond the area it is in, so cannot
    /// move on until it is granted more. The coordinator process nudges ([`Fleet::nudge`]) a
    /// robot stuck for [`NUDGE_AFTER_S`] wherever it stands, and the lifelong verifier's
    /// adversary may nudge any stuck robot; the in-process runner nudges only a stuck robot
    /// that has stood that long at the exit it may not cross (docs/tasks.md).
    pub fn stuck(&self, i: usize) -> bool {
        !self.is_idle(i) && !self.claims.can_move(i)
    }

    /// Robot `i` crossed into its next area: release the one it left and let the policy grant
    /// again.
    pub fn cross(&mut self, i: usize) -> Result<UpdateReport, CrossError> {
        self.claims.cross(&self.ctx, i)?;
        self.version += 1;
        Ok(update(&self.ctx, &mut self.claims))
    }

    /// Offers robot `i`, which has waited long, the area after its claims ([`policy::nudge`]).
    pub fn nudge(&mut self, i: usize) -> bool {
        if i >= self.n_robots() || self.nudge_refused[i] == Some(self.version) {
            return false;
        }
        let granted = policy::nudge(&self.ctx, &mut self.claims, i);
        if granted {
            self.version += 1;
        } else {
            self.nudge_refused[i] = Some(self.version);
        }
        granted
    }

    /// Changes with every change of the fleet's state (routes, claims, closed or reserved
    /// areas): what was refused at one version is refused again at the same one.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// The route length from robot `i`'s area to `goal`, metres (`None`: unreachable).
    pub fn distance_m(&self, i: usize, goal: AreaId) -> Option<f64> {
        self.route_avoiding_closed(self.area(i), goal)
            .map(|r| r.length_m)
    }

    fn route_avoiding_closed(&self, from: AreaId, to: AreaId) -> Option<claimnav_map::Route> {
        self.map.route_avoiding(from, to, &self.closed).ok()
    }

    /// Closes (`true`) or reopens an area: no route adopted from now on passes it. Routes
    /// already under way keep it until they are rerouted ([`Fleet::reroute`]).
    pub fn set_closed(&mut self, area: AreaId, closed: bool) {
        self.version += 1;
        if closed {
            self.closed.insert(area);
        } else {
            self.closed.remove(area);
        }
    }

    /// The stations open tasks will want: parking places are chosen elsewhere.
    pub fn set_reserved(&mut self, areas: impl IntoIterator<Item = AreaId>) {
        let mut reserved = AreaSet::with_capacity(self.map.areas.len());
        for a in areas {
            reserved.insert(a);
        }
        if reserved != self.reserved {
            self.reserved = reserved;
            self.version += 1;
        }
    }

    /// Whether any area is closed.
    pub fn has_closed(&self) -> bool {
        !self.closed.is_empty()
    }

    pub fn is_closed(&self, area: AreaId) -> bool {
        self.closed.contains(area)
    }

    /// The state as numbers, for the verifier's memo: every robot's route, area index and
    /// last area held.
    pub fn key(&self) -> Vec<u32> {
        let mut out = Vec::new();
        for i in 0..self.n_robots() {
            let route = self.ctx.table.route(i);
            out.push(route.len() as u32);
            out.extend(route.iter().map(|a| a.0));
            out.push(self.claims.k(i) as u32);
            out.push(self.claims.held_to(i) as u32);
        }
        out
    }

    /// Whether `area` meets what robot `j` holds or still needs.
    fn needed_by(&self, j: usize, area: AreaId) -> bool {
        self.ctx
            .table
            .remaining(j, self.claims.k(j))
            .is_some_and(|s| s.intersects(self.map.exclusive_set(area)))
    }

    /// Gives idle robot `i` a new route to `goal`. Idle robots for which `movable` is true and
    /// that stand in the way (on the new route, or on a move-out route before them) are first
    /// sent to the nearest parking place that no robot's route needs. Adopted only if a
    /// schedule still exists for every robot (module doc); otherwise nothing changes.
    pub fn assign(
        &mut self,
        i: usize,
        goal: AreaId,
        movable: impl Fn(usize) -> bool,
    ) -> Result<Adopted, Refusal> {
        let n = self.n_robots();
        if i >= n {
            return Err(Refusal::UnknownRobot { robot: i });
        }
        if !self.is_idle(i) {
            return Err(Refusal::Busy { robot: i });
        }
        let name = |a: AreaId| self.map.area(a).name.clone();
        if !self.map.area(goal).wait_allowed {
            return Err(Refusal::NoWait { area: name(goal) });
        }
        // Nobody else is bound for the goal (or stays at it: an idle robot that may not be
        // moved). A robot that is leaving it, or passes it on the way, is the schedule
        // check's to order.
        if let Some(by) = (0..n).find(|&j| {
            j != i && !(self.is_idle(j) && movable(j)) && self.map.conflicts(self.goal(j), goal)
        }) {
            return Err(Refusal::GoalTaken {
                area: name(goal),
                by,
            });
        }
        let from = self.area(i);
        let route = self
            .route_avoiding_closed(from, goal)
            .ok_or_else(|| Refusal::Unreachable {
                from: name(from),
                to: name(goal),
            })?;
        let mut new_routes: BTreeMap<usize, claimnav_map::Route> = BTreeMap::new();
        new_routes.insert(i, route);
        let mut adopted = Adopted::default();
        // Move idle robots out of every new route's way, until no new route meets one.
        loop {
            // Idle robots that cannot be moved stay: the schedule check below refuses if one
            // is truly in the way.
            let in_way = (0..n).find(|&j| {
                !new_routes.contains_key(&j)
                    && self.is_idle(j)
                    && movable(j)
                    && new_routes
                        .values()
                        .any(|r| r.areas.iter().any(|a| self.map.conflicts(*a, self.area(j))))
            });
            let Some(j) = in_way else { break };
            let park = self
                .parking_for(j, &new_routes)
                .ok_or(Refusal::NoParking { robot: j })?;
            adopted
                .moved_out
                .push((j, park.areas[park.areas.len() - 1]));
            new_routes.insert(j, park);
        }
        match self.adopt(new_routes) {
            Err(Refusal::NoSchedule) if !adopted.moved_out.is_empty() => {
                // The robots in the way cannot get out past this one (a dead end it stands
                // at the mouth of): it steps aside to a parking place first and tries again
                // from there.
                let park = self
                    .parking_for(i, &BTreeMap::new())
                    .ok_or(Refusal::NoParking { robot: i })?;
                let to = park.areas[park.areas.len() - 1];
                self.adopt(BTreeMap::from([(i, park)]))?;
                Ok(Adopted {
                    moved_out: Vec::new(),
                    stepped_aside: Some(to),
                })
            }
            Err(e) => Err(e),
            Ok(()) => Ok(adopted),
        }
    }

    /// The nearest parking place for idle robot `j` that meets no robot's held areas or
    /// remaining route (with `new_routes` in place of the ones they replace), nor another
    /// robot's goal.
    fn parking_for(
        &self,
        j: usize,
        new_routes: &BTreeMap<usize, claimnav_map::Route>,
    ) -> Option<claimnav_map::Route> {
        let here = self.area(j);
        let free = |p: AreaId| {
            !self.closed.contains(p)
                && (0..self.n_robots())
                    .filter(|&l| l != j)
                    .all(|l| match new_routes.get(&l) {
                        Some(r) => !r.areas.iter().any(|a| self.map.conflicts(*a, p)),
                        None => !self.needed_by(l, p) && !self.map.conflicts(self.area(l), p),
                    })
        };
        // A station no open task wants first, then the nearest.
        let reserved = |p: AreaId| self.reserved.intersects(self.map.exclusive_set(p));
        self.parking
            .iter()
            .filter(|&&p| p != here && free(p))
            .filter_map(|&p| Some((reserved(p), self.route_avoiding_closed(here, p)?)))
            .min_by(|(ra, a), (rb, b)| ra.cmp(rb).then(a.length_m.total_cmp(&b.length_m)))
            .map(|(_, r)| r)
    }

    /// Replaces the part of robot `i`'s route beyond what it holds with the shortest way to
    /// the same goal that avoids the closed areas and `avoid`: claims granted stay as they
    /// are. `Ok(false)`: the route needs no change.
    pub fn reroute(&mut self, i: usize, avoid: &AreaSet) -> Result<bool, Refusal> {
        if i >= self.n_robots() {
            return Err(Refusal::UnknownRobot { robot: i });
        }
        let mut blocked = self.closed.clone();
        blocked.union_with(avoid);
        match self.way_round(i, &blocked)? {
            None => Ok(false),
            Some(r) => {
                self.adopt_routes(BTreeMap::from([(i, r)]))?;
                Ok(true)
            }
        }
    }

    /// Robot `i`'s route with the part beyond what it holds replaced by the shortest way to
    /// the same goal round `blocked` (`None`: it does not meet them).
    fn way_round(&self, i: usize, blocked: &AreaSet) -> Result<Option<NewRoute>, Refusal> {
        let route = self.ctx.table.route(i);
        let held_to = self.claims.held_to(i);
        if !route[held_to + 1..]
            .iter()
            .any(|a| blocked.intersects(self.map.exclusive_set(*a)))
        {
            return Ok(None);
        }
        let (end, goal) = (route[held_to], self.goal(i));
        let name = |a: AreaId| self.map.area(a).name.clone();
        let tail =
            self.map
                .route_avoiding(end, goal, blocked)
                .map_err(|_| Refusal::Unreachable {
                    from: name(end),
                    to: name(goal),
                })?;
        let mut areas = route[..=held_to].to_vec();
        areas.extend_from_slice(&tail.areas[1..]);
        let mut interfaces = self.interfaces[i][..held_to].to_vec();
        interfaces.extend_from_slice(&tail.interfaces);
        Ok(Some((areas, interfaces, self.claims.k(i))))
    }

    /// Robot `i` will not move again (its agent is gone). What it holds stays held (it is
    /// there) and its route ends there; no new route passes those areas. A robot following it
    /// into one of them (it holds one too) cannot move on either and is taken out of service
    /// the same way. Every other robot whose route ahead passes them is rerouted round them
    /// where the map allows; one that cannot go round has its route end with what it holds
    /// (it stops short, free for another task); one that cannot even do that is taken out of
    /// service too, and the others are then routed round it as well.
    ///
    /// Cutting a robot that will not move again is adopted without the schedule check: no
    /// schedule can have it move, and its holdings do not change, so safety is untouched. The
    /// fleet regains the invariant that every adopted route keeps once every such robot is cut
    /// and no remaining route meets them; from then on every route is checked as always.
    pub fn retire(&mut self, i: usize) -> Result<Retired, Refusal> {
        if i >= self.n_robots() {
            return Err(Refusal::UnknownRobot { robot: i });
        }
        let mut out = Retired::default();
        let mut stuck = vec![i];
        let mut retired = vec![false; self.n_robots()];
        loop {
            while let Some(x) = stuck.pop() {
                if retired[x] {
                    continue;
                }
                retired[x] = true;
                if x != i {
                    out.out_of_service.push(x);
                }
                let (k, held_to) = (self.claims.k(x), self.claims.held_to(x));
                // The areas themselves: an area conflicts with them when its exclusive set
                // meets them (a super-area, not the other lane beside them).
                let mut areas = AreaSet::with_capacity(self.map.areas.len());
                for &a in &self.ctx.table.route(x)[k..=held_to] {
                    areas.insert(a);
                }
                self.closed.union_with(&areas);
                self.version += 1;
                self.cut_short(x);
                // Its followers hold one of its areas: they cannot move on either.
                stuck.extend(
                    (0..self.n_robots()).filter(|&j| !retired[j] && self.holds_any(j, &areas)),
                );
            }
            // Every robot whose way ahead meets the closed areas at once (one robot's new
            // route is feasible only with the others' changed too): round them where the
            // map allows, else stopping short with what it holds.
            let closed = self.closed.clone();
            let meets = |f: &Self, j: usize| {
                f.ctx.table.route(j)[f.claims.k(j)..]
                    .iter()
                    .any(|a| closed.intersects(f.map.exclusive_set(*a)))
            };
            let blocked: Vec<usize> = (0..self.n_robots())
                .filter(|&j| !retired[j] && meets(self, j))
                .collect();
            if blocked.is_empty() {
                break;
            }
            let short = |f: &Self, j: usize| {
                let (kj, hj) = (f.claims.k(j), f.claims.held_to(j));
                (
                    f.ctx.table.route(j)[..=hj].to_vec(),
                    f.interfaces[j][..hj].to_vec(),
                    kj,
                )
            };
            let mut plan = BTreeMap::new();
            let mut round = Vec::new();
            for &j in &blocked {
                match self.way_round(j, &closed) {
                    Ok(Some(r))
                        if !r.0[r.2..]
                            .iter()
                            .any(|a| closed.intersects(self.map.exclusive_set(*a))) =>
                    {
                        round.push(j);
                        plan.insert(j, r);
                    }
                    _ => {
                        plan.insert(j, short(self, j));
                    }
                }
            }
            let all_short: BTreeMap<_, _> = blocked.iter().map(|&j| (j, short(self, j))).collect();
            if self.adopt_routes(plan).is_ok() {
                out.rerouted.extend(&round);
                out.stopped_short
                    .extend(blocked.iter().filter(|j| !round.contains(j)));
            } else if self.adopt_routes(all_short).is_ok() {
                out.stopped_short.extend(&blocked);
            } else {
                // Not even stopping short leaves a schedule: they cannot be counted on to
                // move again either.
                stuck.extend(&blocked);
                continue;
            }
            // A robot that stopped short may still hold a closed area's neighbour it needs
            // no more; one still meeting them (holding one) is taken out below.
            stuck.extend(blocked.iter().filter(|&&j| meets(self, j)));
            if stuck.is_empty() {
                break;
            }
        }
        out.rerouted.retain(|j| !out.out_of_service.contains(j));
        out.stopped_short
            .retain(|j| !out.out_of_service.contains(j));
        Ok(out)
    }

    /// Whether robot `j` holds any of `areas` (or an area conflicting with one).
    fn holds_any(&self, j: usize, areas: &AreaSet) -> bool {
        let (k, h) = (self.claims.k(j), self.claims.held_to(j));
        self.ctx.table.route(j)[k..=h]
            .iter()
            .any(|a| areas.intersects(self.map.exclusive_set(*a)))
    }

    /// Robot `x`'s route ends with what it holds, its holdings unchanged: no schedule check
    /// (for a robot that will not move again; see [`Fleet::retire`]).
    fn cut_short(&mut self, x: usize) {
        let held_to = self.claims.held_to(x);
        let route = self.ctx.table.route(x)[..=held_to].to_vec();
        // The same holdings on routes that contain them: this cannot fail; if it did, the
        // fleet stays as it was.
        if let Ok((ctx, claims)) = self.claims.with_route(&self.ctx, x, &route) {
            self.interfaces[x].truncate(held_to);
            self.ctx = ctx;
            self.claims = claims;
            self.version += 1;
        }
    }

    /// Adopts routes that start in each robot's current area.
    fn adopt(&mut self, new_routes: BTreeMap<usize, claimnav_map::Route>) -> Result<(), Refusal> {
        self.adopt_routes(
            new_routes
                .into_iter()
                .map(|(j, r)| (j, (r.areas, r.interfaces, 0)))
                .collect(),
        )
    }

    /// Adopts `(areas, interfaces, k)` for the robots given, each holding
    /// `areas[k..=k + (held_to − old k)]` as before, if a schedule still exists.
    fn adopt_routes(&mut self, new_routes: BTreeMap<usize, NewRoute>) -> Result<(), Refusal> {
        let n = self.n_robots();
        let mut routes = Vec::with_capacity(n);
        let (mut k, mut held_to) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for j in 0..n {
            let (kj, hj) = (self.claims.k(j), self.claims.held_to(j));
            match new_routes.get(&j) {
                Some((areas, _, nk)) => {
                    routes.push(areas.clone());
                    k.push(*nk);
                    held_to.push(nk + (hj - kj));
                }
                None => {
                    routes.push(self.ctx.table.route(j).to_vec());
                    k.push(kj);
                    held_to.push(hj);
                }
            }
        }
        let ctx = Ctx::new(self.map, routes, self.ctx.params);
        let budget_states = self.ctx.params.budget_states;
        match feasibility::schedule_exists(self.map, &ctx.table, &held_to, budget_states) {
            Feasibility::Feasible => {}
            Feasibility::Infeasible => return Err(Refusal::NoSchedule),
            Feasibility::Unknown => return Err(Refusal::Undecided { budget_states }),
        }
        // The holdings are the ones the current state has, so this cannot overlap; a refusal
        // would still leave the fleet as it was.
        let mut claims = Claims::restore(&ctx, &k, &held_to).map_err(|_| Refusal::NoSchedule)?;
        update(&ctx, &mut claims);
        for (j, (_, interfaces, _)) in new_routes {
            self.interfaces[j] = interfaces;
        }
        self.ctx = ctx;
        self.claims = claims;
        self.version += 1;
        Ok(())
    }
}
