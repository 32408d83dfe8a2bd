//! An independent safety monitor: its own Zenoh session, not part of the coordinator. It hears
//! every grant and every pose on the wire and records
//! - each **double grant**: two live robots (their agent process still there) told overlapping
//!   areas at once (an area's exclusive set: itself, its sub- and super-areas, its single-robot
//!   zone) — unless one follows the other through that one area, as the run's sharing rule
//!   allows ([`claimnav_map::follow::leads`]: the area allows it, the leader is in it and holds
//!   past it, both pass it the same way) and no third robot holds it, or the area has room for
//!   several (`capacity`) and no more hold it than that, none passing another head-on
//!   ([`claimnav_map::follow::head_on`]); such decisions are counted as **shared holds** — and
//! - each **physical overlap**: at a control step, two robots' discs overlapping (the step's
//!   poses brought to one moment: at wall-clock pace each robot is observed at its own tick).
//!
//! "At once" is the coordinator's own order: every grant names the decision of the
//! coordinator's state it reads ([`Grant::decision`]), and a robot's grant stands for it until
//! its next one. The monitor replays the decisions in order ([`Replay`]): a decision is
//! replayed once every live robot's next grant in its sequence (`seq` counts one up per new
//! grant) is in, so that a grant late on the wire (a resend after a loss, a reorder) is never
//! compared with a state it does not belong to, and a robot whose agent is gone (it gets no
//! grant) does not stop the checking. This holds for both paces: in lockstep all grants of a
//! step read one decision, at wall-clock pace each answered report is one. In a lifelong run
//! each grant is read with the route of its version ([`Route`]): a decision with a grant whose
//! route is not in yet (lost on the wire and sent again) waits for it, and a grant whose route
//! never came is counted as unverified, never passed.

use std::collections::BTreeMap;
use std::time::Duration;

use crate::error::Result;
use claimnav_map::{AreaId, AreaSet, SemanticMap};
use claimnav_protocol::keys::RobotTopic;
use claimnav_protocol::msg::{Grant, Pose, Route};
use serde::{Deserialize, Serialize};

use crate::transport::{Bus, Transport, decode_sample};

/// What the monitor saw.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct MonitorReport {
    pub grants_seen: u64,
    pub poses_seen: u64,
    /// The coordinator's decisions replayed and checked (in lockstep, one a control step).
    pub grant_steps_checked: u64,
    /// Robot pairs found told overlapping areas, at the decision where one of them was told.
    pub double_grants: u64,
    /// Checked decisions at which some area was held by two robots, one following the other
    /// as the sharing rule allows.
    pub shared_hold_steps: u64,
    /// Steps whose poses from every robot were compared.
    pub pose_steps_checked: u64,
    pub physical_overlaps: u64,
    /// The first few violations, described.
    pub examples: Vec<String>,
    /// Grants and poses it ignored: undecodable, or forged (an unknown robot, another robot's key, an old epoch).
    pub malformed: u64,
    /// Routes of a lifelong run heard (each robot's new legs).
    pub routes_seen: u64,
    /// Grants whose route the monitor never heard (it cannot say what they hold): must be 0
    /// for the run to count as checked.
    pub unverified_grants: u64,
    /// Grants outside their robot's sequence, never replayed: a forgery with a made-up `seq`,
    /// or a grant of a sequence the monitor joined late.
    pub unchained_grants: u64,
    /// Decisions replayed before every live robot's next grant was in, because the grants
    /// waiting passed [`WAITING_MAX`] (a robot the monitor takes for alive that gets none).
    pub early_replays: u64,
}

/// Route versions kept per robot: a step's grants are of the newest few.
const ROUTES_KEPT: usize = 16;

/// Watches the fleet until the sim announces the end, or `stop` resolves.
/// `ready`, when given, is told once the monitor listens and knows the run (start the agents
/// and the sim after that, so it sees every grant). `sim_time_s`, when given, follows the newest pose's sim time (as `f64` bits), for whoever
/// schedules faults at a sim time.
pub async fn run(
    transport: Transport,
    fleet: String,
    stop: impl std::future::Future<Output = ()>,
    sim_time_s: Option<std::sync::Arc<std::sync::atomic::AtomicU64>>,
    ready: Option<std::sync::mpsc::Sender<()>>,
) -> Result<MonitorReport> {
    let bus = Bus::open(&transport, &fleet).await?;
    let keys = bus.keys.clone();
    // The setup first (FIFOs declared before it could fill and block the setup's reply, see
    // the recorder); the fleet is started once this monitor is ready, after these.
    let setup = bus.fetch_setup(Duration::from_secs(60)).await?;
    let n = setup.tasks.len();
    let grant_sub = bus.subscribe_robots(RobotTopic::Grant, n).await?;
    let route_sub = bus.subscribe_robots(RobotTopic::Route, n).await?;
    let pose_sub = bus.subscribe_robots(RobotTopic::Pose, n).await?;
    let finished_sub = bus.subscribe(&keys.finished()).await?;
    let map = SemanticMap::from_toml_str(&setup.map_toml, &setup.map_source)?;
    // Each robot's routes by version (0: the setup's; a lifelong run's legs after).
    let mut routes: Vec<BTreeMap<u32, Vec<AreaId>>> = setup
        .tasks
        .iter()
        .map(|t| BTreeMap::from([(0, t.route.iter().map(|&a| AreaId(a)).collect())]))
        .collect();
    let mut liveness = crate::transport::AgentLiveness::new(&bus).await?;
    if let Some(ready) = ready {
        let _ = ready.send(());
    }
    let mut r = MonitorReport::default();
    let mut replay = Replay::new(n, map.areas.len());
    let mut poses: BTreeMap<u64, Vec<Option<Pose>>> = BTreeMap::new();
    let mut previous: Vec<Option<Pose>> = vec![None; n];
    tokio::pin!(stop);
    loop {
        tokio::select! {
            _ = liveness.next(&keys) => {}
            s = route_sub.recv_async() => {
                let Ok(s) = s else { break };
                hear_route(&keys, &s, &map, setup.epoch, &mut routes, &mut r);
                // Decisions that waited for this route.
                replay.run(&map, &routes, &liveness.dead, setup.sharing, false, &mut r);
            }
            s = grant_sub.recv_async() => {
                let Ok(s) = s else { break };
                // What an agent would act on only: a known robot, on its own key, of the run's
                // epoch or a later one (a restarted coordinator). Anything else is a forgery
                // the agents refuse too.
                let from_key = keys.parse_robot(s.key_expr().as_str()).map(|(id, _)| id);
                let g = match decode_sample::<Grant>(&s) {
                    Ok(g) if (g.robot as usize) < n && from_key == Some(g.robot) && g.epoch.admits(setup.epoch) => g,
                    _ => { r.malformed += 1; continue; }
                };
                r.grants_seen += 1;
                // Routes sent before this grant came on another subscription: read them first.
                while let Ok(Some(s)) = route_sub.try_recv() {
                    hear_route(&keys, &s, &map, setup.epoch, &mut routes, &mut r);
                }
                replay.hear(g);
                replay.run(&map, &routes, &liveness.dead, setup.sharing, false, &mut r);
            }
            s = pose_sub.recv_async() => {
                let Ok(s) = s else { break };
                let p = match decode_sample::<Pose>(&s) {
                    Ok(p) if (p.robot as usize) < n => p,
                    _ => { r.malformed += 1; continue; }
                };
                r.poses_seen += 1;
                if let Some(t) = &sim_time_s {
                    t.fetch_max(p.t_s.max(0.0).to_bits(), std::sync::atomic::Ordering::Relaxed);
                }
                let row = poses.entry(p.step).or_insert_with(|| vec![None; n]);
                row[p.robot as usize] = Some(p);
                if row.iter().all(Option::is_some) {
                    r.pose_steps_checked += 1;
                    let sampled: Vec<Pose> = row.iter().flatten().copied().collect();
                    let at = at_one_time(&sampled, &previous);
                    previous = sampled.into_iter().map(Some).collect();
                    for (a, b, d) in overlapping_discs(&at, 2.0 * claimnav_map::robot::RADIUS_M) {
                        r.physical_overlaps += 1;
                        if r.examples.len() < 5 {
                            r.examples.push(format!("step {}: robots {a} and {b} {d:.3} m apart", at[a].step));
                        }
                    }
                    let step = p.step;
                    poses.retain(|&s, _| s > step);
                }
            }
            f = finished_sub.recv_async() => {
                if f.is_err() || f.is_ok_and(|s| crate::transport::decode_finished(&s, &setup).is_ok()) {
                    break;
                }
            }
            () = &mut stop => break,
        }
    }
    // The run is over: no grant is still to come, so what waits is replayed as it is.
    while let Ok(Some(s)) = route_sub.try_recv() {
        hear_route(&keys, &s, &map, setup.epoch, &mut routes, &mut r);
    }
    replay.run(&map, &routes, &liveness.dead, setup.sharing, true, &mut r);
    bus.close().await;
    Ok(r)
}

/// A step's poses brought to one moment, the step's first observation: at wall-clock pace
/// the sim observes each robot at its own tick of the control period, so one step's poses are
/// up to a period apart, and two robots following each other would look overlapping (or a
/// meeting apart) if compared as sampled. Each later pose is moved back along the straight line
/// from the robot's pose of the step before, which was observed before that moment (a control
/// period of 0.2 s at 0.5 m/s: the chord of a turn of at most 1 rad/s is off its arc by under
/// a centimetre). A pose with no such predecessor (the first step, a row that never
/// completed) is taken as sampled. In lockstep all of a step's poses share one time and none
/// moves.
fn at_one_time(row: &[Pose], previous: &[Option<Pose>]) -> Vec<Pose> {
    let t_ref = row.iter().map(|p| p.t_s).fold(f64::INFINITY, f64::min);
    row.iter()
        .zip(previous)
        .map(|(p, q)| match q {
            Some(q) if q.step + 1 == p.step && q.t_s <= t_ref && p.t_s > t_ref => {
                let f = (t_ref - q.t_s) / (p.t_s - q.t_s);
                Pose {
                    x_m: q.x_m + f * (p.x_m - q.x_m),
                    y_m: q.y_m + f * (p.y_m - q.y_m),
                    t_s: t_ref,
                    ..*p
                }
            }
            _ => *p,
        })
        .collect()
}

/// The pairs of discs closer than `min_m` (centre to centre), with their distance: sorted by
/// `x` and swept, so a step's check costs O(n log n) for a spread-out fleet.
fn overlapping_discs(at: &[Pose], min_m: f64) -> Vec<(usize, usize, f64)> {
    let mut order: Vec<usize> = (0..at.len()).collect();
    order.sort_by(|&a, &b| at[a].x_m.total_cmp(&at[b].x_m));
    let mut out = Vec::new();
    for (i, &a) in order.iter().enumerate() {
        for &b in &order[i + 1..] {
            if at[b].x_m - at[a].x_m >= min_m {
                break;
            }
            let d = (at[a].x_m - at[b].x_m).hypot(at[a].y_m - at[b].y_m);
            if d < min_m {
                out.push((a.min(b), a.max(b), d));
            }
        }
    }
    out.sort_by_key(|&(a, b, _)| (a, b));
    out
}

/// Most grants kept waiting for their turn before decisions are replayed without waiting
/// for every live robot (memory stays bounded if a robot the monitor takes for alive gets
/// no grant for a long time).
pub const WAITING_MAX: usize = 65_536;

/// The coordinator's decisions replayed in order from the grants heard (any order, with
/// repeats): which areas every robot is told it holds after each decision, checked as each
/// decision is replayed. The sequence key of a grant is `(restart, seq)`; its place in time is
/// `(restart, decision)`.
#[derive(Debug)]
struct Replay {
    /// Per robot: grants heard, not replayed yet, by sequence key.
    waiting: Vec<BTreeMap<(u32, u64), Grant>>,
    /// Per robot: its grant in the replayed state.
    cur: Vec<Option<Grant>>,
    /// Per robot: the areas it holds in the replayed state (exclusive sets), and in which
    /// route `(route, k, held_to)` (empty when its agent is gone or its route is unknown).
    sets: Vec<AreaSet>,
    runs: Vec<Option<(Vec<AreaId>, usize, usize)>>,
    /// Per robot: whether its agent was live when its holdings were last set.
    live: Vec<bool>,
    /// Per area: the robots whose set holds it.
    holders: Vec<Vec<u32>>,
    n_waiting: usize,
}

impl Replay {
    fn new(n: usize, n_areas: usize) -> Self {
        Self {
            waiting: vec![BTreeMap::new(); n],
            cur: vec![None; n],
            sets: vec![AreaSet::with_capacity(n_areas); n],
            runs: vec![None; n],
            live: vec![true; n],
            holders: vec![Vec::new(); n_areas],
            n_waiting: 0,
        }
    }

    /// A grant heard (a robot of the run, checked by the caller). One already replayed or
    /// already waiting (a resend) changes nothing.
    fn hear(&mut self, g: Grant) {
        let i = g.robot as usize;
        let key = (g.epoch.restart, g.seq);
        if self.cur[i]
            .as_ref()
            .is_some_and(|c| key <= (c.epoch.restart, c.seq))
        {
            return;
        }
        if self.waiting[i].insert(key, g).is_none() {
            self.n_waiting += 1;
        }
    }

    /// Robot `i`'s next grant in its sequence, if it is in: the one after its current grant
    /// (the next `seq`, or the first of a later restart: a new coordinator counts from 1).
    fn head(&self, i: usize) -> Option<&Grant> {
        let (&(restart, seq), g) = self.waiting[i].first_key_value()?;
        let next = match &self.cur[i] {
            None => seq == 1,
            Some(c) if restart == c.epoch.restart => seq == c.seq + 1,
            Some(c) => restart > c.epoch.restart && seq == 1,
        };
        // A coordinator's decisions only go forward.
        let forward = self.cur[i]
            .as_ref()
            .is_none_or(|c| restart > c.epoch.restart || g.decision >= c.decision);
        (next && forward).then_some(g)
    }

    /// Replays every decision that is complete: every live robot has its next grant in (or
    /// `flush`: the run is over, nothing more will come, and what waits is replayed in order
    /// of decisions however it chains). Each decision's changed robots are checked against
    /// everyone's holdings.
    fn run(
        &mut self,
        map: &SemanticMap,
        routes: &[BTreeMap<u32, Vec<AreaId>>],
        dead: &std::collections::BTreeSet<u32>,
        sharing: bool,
        flush: bool,
        r: &mut MonitorReport,
    ) {
        let n = self.cur.len();
        loop {
            let heads: Vec<Option<(u32, u64)>> = (0..n)
                .map(|i| self.head(i).map(|g| (g.epoch.restart, g.decision)))
                .collect();
            let Some(at) = heads.iter().flatten().min().copied() else {
                break;
            };
            // A live robot with no next grant in could still be told something at `at`.
            let blocked =
                !flush && (0..n).any(|i| heads[i].is_none() && !dead.contains(&(i as u32)));
            let changed: Vec<usize> = (0..n).filter(|&i| heads[i] == Some(at)).collect();
            // A live robot told of a route the monitor has not heard yet (the route was lost
            // and is sent again until the agent takes it; the agent acts on no grant of it
            // before): the decision waits for the route, so that it is checked, not passed.
            let unrouted = changed.iter().any(|&i| {
                let v = self.head(i).map_or(0, |g| g.route_version);
                !dead.contains(&(i as u32))
                    && !routes[i].contains_key(&v)
                    && routes[i]
                        .last_key_value()
                        .is_none_or(|(&newest, _)| v > newest)
            });
            let blocked = blocked || (!flush && unrouted);
            if blocked && self.n_waiting <= WAITING_MAX {
                break;
            }
            r.early_replays += u64::from(blocked);
            for &i in &changed {
                let key = self.waiting[i].first_key_value().map(|(k, _)| *k);
                if let Some(g) = key.and_then(|k| self.waiting[i].remove(&k)) {
                    self.n_waiting -= 1;
                    self.set(i, Some(g), map, routes, dead, r);
                }
            }
            r.grant_steps_checked += 1;
            self.check(&changed, at.1, map, sharing, r);
        }
        // Robots whose agent went or came back: held as the replayed state says.
        for i in 0..n {
            if self.live[i] == dead.contains(&(i as u32)) {
                let g = self.cur[i].clone();
                self.set(i, g, map, routes, dead, r);
            }
        }
        if flush {
            // What is left never chained: forged, or of a sequence joined late.
            self.waiting.iter_mut().for_each(BTreeMap::clear);
            r.unchained_grants += self.n_waiting as u64;
            self.n_waiting = 0;
        }
    }

    /// Robot `i` is told `g` (`None`: nothing yet): its holdings in the replayed state, none
    /// while its agent is gone.
    fn set(
        &mut self,
        i: usize,
        g: Option<Grant>,
        map: &SemanticMap,
        routes: &[BTreeMap<u32, Vec<AreaId>>],
        dead: &std::collections::BTreeSet<u32>,
        r: &mut MonitorReport,
    ) {
        for a in self.sets[i].iter() {
            self.holders[a.index()].retain(|&h| h as usize != i);
        }
        self.sets[i].clear();
        self.runs[i] = None;
        self.cur[i] = g.clone();
        self.live[i] = !dead.contains(&(i as u32));
        let Some(g) = g.filter(|_| self.live[i]) else {
            return;
        };
        let Some(route) = routes[i].get(&g.route_version) else {
            r.unverified_grants += 1;
            return;
        };
        let last = route.len().saturating_sub(1);
        let h = (g.held_to as usize).min(last);
        let k = (g.k as usize).min(h);
        for a in &route[k..=h] {
            self.sets[i].union_with(map.exclusive_set(*a));
        }
        for a in self.sets[i].iter() {
            self.holders[a.index()].push(i as u32);
        }
        self.runs[i] = Some((route.clone(), k, h));
    }

    /// The robots told something at decision `at`, each against every robot it shares an area
    /// with (each pair once).
    fn check(
        &self,
        changed: &[usize],
        at: u64,
        map: &SemanticMap,
        sharing: bool,
        r: &mut MonitorReport,
    ) {
        // Whether robot `a` leads robot `b` through `area`, as the sharing rule allows.
        let leads = |a: usize, b: usize, area: AreaId| {
            let (Some((lead, k, h)), Some((follow, kb, hb))) = (&self.runs[a], &self.runs[b])
            else {
                return false;
            };
            (*kb..=*hb).any(|t| {
                follow[t] == area && claimnav_map::follow::leads(map, lead, *k, *h, follow, t)
            })
        };
        // Whether robots `a` and `b`, both holding `area`, pass it head-on (one leaving it into
        // the area the other comes from).
        let head_on = |a: usize, b: usize, area: AreaId| {
            let (Some((ra, ka, ha)), Some((rb, kb, hb))) = (&self.runs[a], &self.runs[b]) else {
                return true;
            };
            let (Some(ta), Some(tb)) = (
                (*ka..=*ha).find(|&t| ra[t] == area),
                (*kb..=*hb).find(|&t| rb[t] == area),
            ) else {
                return true;
            };
            claimnav_map::follow::head_on(ra, ta, rb, tb)
        };
        let mut shared = false;
        for &a in changed {
            let mut others: Vec<usize> = self.sets[a]
                .iter()
                .flat_map(|area| self.holders[area.index()].iter().map(|&h| h as usize))
                .filter(|&b| b != a && !(b < a && changed.contains(&b)))
                .collect();
            others.sort_unstable();
            others.dedup();
            for b in others {
                let common = self.sets[a].intersection(&self.sets[b]);
                // Shared areas without room for several: one, held by a robot and the one it
                // leads through it.
                let mut single = common.iter().filter(|&area| map.area(area).capacity == 1);
                let followed = match (single.next(), single.next()) {
                    (None, _) => true,
                    (Some(area), None) => {
                        self.holders[area.index()].len() == 2
                            && (leads(a, b, area) || leads(b, a, area))
                    }
                    _ => false,
                };
                // Areas with room for several: no more holders than room, none passing
                // another head-on.
                let roomy = common
                    .iter()
                    .filter(|&area| map.area(area).capacity > 1)
                    .all(|area| {
                        self.holders[area.index()].len() <= map.area(area).capacity as usize
                            && !head_on(a, b, area)
                    });
                let first = common.iter().next();
                let legal = sharing && first.is_some() && followed && roomy;
                if legal {
                    shared = true;
                } else if let Some(area) = first {
                    r.double_grants += 1;
                    if r.examples.len() < 5 {
                        let step = |i: usize| self.cur[i].as_ref().map_or(0, |g| g.step);
                        r.examples.push(format!(
                            "decision {at} (steps {} and {}): robots {a} and {b} both granted \"{}\"",
                            step(a),
                            step(b),
                            map.area(area).name
                        ));
                    }
                }
            }
        }
        r.shared_hold_steps += u64::from(shared);
    }
}

/// A lifelong run's route heard: kept by robot and version if it is the run's and fits the
/// map, else counted as malformed.
fn hear_route(
    keys: &claimnav_protocol::keys::Keys,
    s: &zenoh::sample::Sample,
    map: &SemanticMap,
    epoch: claimnav_protocol::msg::Epoch,
    routes: &mut [BTreeMap<u32, Vec<AreaId>>],
    r: &mut MonitorReport,
) {
    let from_key = keys.parse_robot(s.key_expr().as_str()).map(|(id, _)| id);
    match decode_sample::<Route>(s) {
        Ok(rt)
            if (rt.robot as usize) < routes.len()
                && from_key == Some(rt.robot)
                && rt.epoch.admits(epoch)
                && rt.validate(map.areas.len(), map.interfaces.len()).is_ok() =>
        {
            r.routes_seen += 1;
            let kept = &mut routes[rt.robot as usize];
            kept.insert(rt.version, rt.route.iter().map(|&a| AreaId(a)).collect());
            while kept.len() > ROUTES_KEPT {
                kept.pop_first();
            }
        }
        _ => r.malformed += 1,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use crate::test_maps::CORRIDOR;

    fn grant(robot: u32, seq: u64, decision: u64, k: u32, held_to: u32) -> Grant {
        Grant {
            epoch: claimnav_protocol::msg::Epoch { run: 1, restart: 0 },
            seq,
            step: decision,
            robot,
            k,
            held_to,
            progress_seen: 0,
            leader: None,
            co_holders: Vec::new(),
            route_version: 0,
            decision,
        }
    }

    /// Replays `grants` heard in this order for two robots on the corridor, robot 0 going
    /// east and robot 1 east too or (`one_east` false) west; what the monitor found.
    fn replay(grants: &[Grant], one_east: bool, sharing: bool, flush: bool) -> MonitorReport {
        let map = SemanticMap::from_toml_str(CORRIDOR, "corridor.toml").unwrap();
        let east: Vec<AreaId> = (0..4).map(AreaId).collect();
        let west: Vec<AreaId> = east.iter().rev().copied().collect();
        let routes = [
            BTreeMap::from([(0, east.clone())]),
            BTreeMap::from([(0, if one_east { east } else { west })]),
        ];
        let mut replay = Replay::new(2, map.areas.len());
        let mut r = MonitorReport::default();
        for g in grants {
            replay.hear(g.clone());
            replay.run(&map, &routes, &Default::default(), sharing, false, &mut r);
        }
        if flush {
            replay.run(&map, &routes, &Default::default(), sharing, true, &mut r);
        }
        r
    }

    fn pose(robot: u32, step: u64, t_s: f64, x_m: f64) -> Pose {
        Pose {
            step,
            t_s,
            robot,
            x_m,
            y_m: 0.0,
            heading_rad: 0.0,
            v_mps: 0.5,
        }
    }

    /// Robot 1 follows robot 0 east at 0.5 m/s, 0.35 m centre to centre (0.05 m of air), and
    /// is observed 0.18 s after it in each period, as at wall-clock pace: as sampled the two
    /// are 0.26 m apart (overlapping discs), brought to one moment they are 0.35 m apart. A
    /// real overlap at that moment is still one.
    #[test]
    fn poses_observed_apart_in_a_period_are_compared_at_one_moment() {
        let min_m = 2.0 * claimnav_map::robot::RADIUS_M;
        let previous = [Some(pose(0, 0, 0.0, 1.0)), Some(pose(1, 0, 0.18, 0.74))];
        let row = [pose(0, 1, 0.2, 1.1), pose(1, 1, 0.38, 0.84)];
        assert_eq!(
            overlapping_discs(&row, min_m).len(),
            1,
            "as sampled they look overlapping"
        );
        let at = at_one_time(&row, &previous);
        assert!(
            (at[1].x_m - 0.75).abs() < 1e-9 && at[1].t_s == 0.2,
            "{at:?}"
        );
        assert!(overlapping_discs(&at, min_m).is_empty());
        // Robot 1 was 0.07 m further on: 0.28 m apart at the moment, a real overlap.
        let close = [Some(pose(0, 0, 0.0, 1.0)), Some(pose(1, 0, 0.18, 0.81))];
        let row = [pose(0, 1, 0.2, 1.1), pose(1, 1, 0.38, 0.91)];
        assert_eq!(
            overlapping_discs(&at_one_time(&row, &close), min_m).len(),
            1
        );
        // In lockstep nothing moves; without a step before, nothing either.
        let lock = [pose(0, 1, 0.2, 1.1), pose(1, 1, 0.2, 0.84)];
        assert_eq!(at_one_time(&lock, &previous)[1].x_m, 0.84);
        assert_eq!(at_one_time(&row, &[None, None])[1].x_m, 0.91);
    }

    /// A robot following another through the corridor's middle cell is a shared hold; the same
    /// holdings with sharing off, or robots meeting head-on, are double grants.
    #[test]
    fn following_is_a_shared_hold_and_anything_else_a_double_grant() {
        // One lockstep step: robot 0 in B holding C; robot 1 in A holding B behind it.
        let follow = [grant(0, 1, 1, 1, 2), grant(1, 1, 1, 0, 1)];
        let r = replay(&follow, true, true, false);
        assert_eq!(
            (r.double_grants, r.shared_hold_steps, r.grant_steps_checked),
            (0, 1, 1),
            "{:?}",
            r.examples
        );
        let off = replay(&follow, true, false, false);
        assert_eq!((off.double_grants, off.shared_hold_steps), (1, 0));
        // Robot 1 comes west, in C holding B, while robot 0 is in B holding C.
        let meet = [grant(0, 1, 1, 1, 2), grant(1, 1, 1, 1, 2)];
        assert_eq!(replay(&meet, false, true, false).double_grants, 1);
    }

    /// On the capacity map (two middle cells for two robots each), robots merging into `L1` —
    /// one from `L0`, one out of the pocket `PN`, both going on to `L2` — are a shared hold; a
    /// third merging too, two passing `L2` head-on, or the two merging with sharing off are
    /// double grants.
    #[test]
    fn an_area_for_two_is_shared_by_two_merging_and_never_by_three_nor_head_on() {
        let map = SemanticMap::from_toml_str(
            include_str!("../../tests/maps/capacity.toml"),
            "capacity.toml",
        )
        .unwrap();
        let route = |names: &[&str]| -> Vec<AreaId> {
            names.iter().map(|n| map.area_by_name(n).unwrap()).collect()
        };
        let check = |routes: &[Vec<AreaId>], grants: &[Grant], sharing: bool| {
            let routes: Vec<_> = routes
                .iter()
                .map(|r| BTreeMap::from([(0, r.clone())]))
                .collect();
            let mut replay = Replay::new(routes.len(), map.areas.len());
            let mut r = MonitorReport::default();
            for g in grants {
                replay.hear(g.clone());
            }
            replay.run(&map, &routes, &Default::default(), sharing, true, &mut r);
            assert_eq!(r.grant_steps_checked, 1);
            (r.double_grants, r.shared_hold_steps)
        };
        let east = route(&["W", "L0", "L1", "L2", "PS"]);
        let out_of_pocket = route(&["PN", "L1", "L2", "L3", "E"]);
        let behind = route(&["W", "L0", "L1", "L2", "L3", "E"]);
        // Robot 0 in L1 holding L2, robot 1 in PN holding L1; robot 2 in L0, holding L1 or not.
        let routes = [east.clone(), out_of_pocket, behind];
        let merge = |robot_2_held_to| {
            [
                grant(0, 1, 1, 2, 3),
                grant(1, 1, 1, 0, 1),
                grant(2, 1, 1, 1, robot_2_held_to),
            ]
        };
        assert_eq!(check(&routes, &merge(1), true), (0, 1));
        assert_eq!(check(&routes, &merge(1), false).0, 1);
        assert!(
            check(&routes, &merge(2), true).0 >= 1,
            "three in an area for two"
        );
        // Robot 1 comes west: in L3 holding L2, where robot 0 (in L1) goes on to PS.
        let west = route(&["E", "L3", "L2", "L1", "PN"]);
        let meet = [grant(0, 1, 1, 2, 3), grant(1, 1, 1, 1, 2)];
        assert_eq!(check(&[east, west], &meet, true), (1, 0));
    }

    /// At wall-clock pace each answer is a decision of its own. Robot 1, behind robot 0 on the
    /// corridor, is told A..=C at decision 3, after robot 0 left C at decision 2; heard in any
    /// order, that is no double grant, and nothing is checked before both robots' next grants
    /// are in. Told C while robot 0 still held it (robot 0's next grant, of decision 4, keeps
    /// C), it is one.
    #[test]
    fn decisions_are_compared_in_the_coordinators_order_not_the_wires() {
        // Robot 0 in B holding C, then (decision 2) in D; robot 1 in A, then A..=C.
        let [a, b] = [grant(0, 1, 1, 1, 2), grant(1, 1, 1, 0, 0)];
        let left = grant(0, 2, 2, 3, 3);
        let took = grant(1, 2, 3, 0, 2);
        let heard = |gs: &[&Grant]| {
            let mut all = vec![a.clone(), b.clone()];
            all.extend(gs.iter().map(|&g| g.clone()));
            all
        };
        let on_time = replay(&heard(&[&left, &took]), true, false, false);
        let late = replay(&heard(&[&took, &left]), true, false, false);
        for r in [&on_time, &late] {
            assert_eq!(r.double_grants, 0, "{:?}", r.examples);
        }
        // Decision 3 waits for robot 0's next grant (it could still be told something then).
        assert_eq!(
            (on_time.grant_steps_checked, late.grant_steps_checked),
            (2, 2)
        );
        let flushed = replay(&heard(&[&took, &left]), true, false, true);
        assert_eq!((flushed.grant_steps_checked, flushed.double_grants), (3, 0));
        // Robot 0's second grant comes after robot 1 was told C, still holding C: a double grant.
        let stayed = grant(0, 2, 4, 2, 2);
        let r = replay(&heard(&[&took, &stayed]), true, false, true);
        // Found at decision 3 and again at 4, where robot 0 is told C while robot 1 holds it.
        assert_eq!(r.double_grants, 2, "{:?}", r.examples);
        assert!(r.examples[0].contains("decision 3"), "{:?}", r.examples);
    }

    /// A grant outside its robot's sequence (a forgery with a made-up `seq`) is never
    /// replayed: it is counted, and the real sequence is checked as if it were not there.
    #[test]
    fn a_grant_out_of_sequence_is_counted_not_replayed() {
        let forged = Grant {
            seq: 1_000,
            ..grant(1, 1, 1, 0, 3)
        };
        let r = replay(
            &[grant(0, 1, 1, 0, 3), forged, grant(1, 1, 1, 3, 3)],
            true,
            false,
            true,
        );
        assert_eq!(
            (r.unchained_grants, r.double_grants),
            (1, 1),
            "{:?}",
            r.examples
        );
    }

    /// A lifelong run's grant of a new route the monitor has not heard yet (the route was lost
    /// on the wire and comes again): its decision waits for the route and is then checked —
    /// here a double grant, robot 1's new route (west) told C..=B while robot 0 holds B..=C.
    /// Only at the run's end, with the route never come, is it counted unverified.
    #[test]
    fn a_grant_waits_for_its_route_then_is_checked() {
        let map = SemanticMap::from_toml_str(CORRIDOR, "corridor.toml").unwrap();
        let east: Vec<AreaId> = (0..4).map(AreaId).collect();
        let west: Vec<AreaId> = east.iter().rev().copied().collect();
        let heard = |with_route: bool| {
            let mut routes = vec![
                BTreeMap::from([(0, east.clone())]),
                BTreeMap::from([(0, east.clone())]),
            ];
            let mut replay = Replay::new(2, map.areas.len());
            let mut r = MonitorReport::default();
            let none = Default::default();
            // Decision 1: robot 0 in B holding C, robot 1 in D (route 0).
            for g in [grant(0, 1, 1, 1, 2), grant(1, 1, 1, 3, 3)] {
                replay.hear(g);
                replay.run(&map, &routes, &none, false, false, &mut r);
            }
            // Decision 2: robot 1 on route 1 (D, C, B, A) told C..=B; robot 0 told the same.
            let moved = Grant {
                route_version: 1,
                ..grant(1, 2, 2, 1, 2)
            };
            for g in [grant(0, 2, 2, 1, 2), moved] {
                replay.hear(g);
                replay.run(&map, &routes, &none, false, false, &mut r);
            }
            let before = (r.grant_steps_checked, r.unverified_grants);
            if with_route {
                routes[1].insert(1, west.clone());
                replay.run(&map, &routes, &none, false, false, &mut r);
            }
            replay.run(&map, &routes, &none, false, true, &mut r);
            (before, r)
        };
        let (before, r) = heard(true);
        assert_eq!(before, (1, 0), "decision 2 waits for the route");
        assert_eq!(
            (r.grant_steps_checked, r.unverified_grants, r.double_grants),
            (2, 0, 1),
            "{:?}",
            r.examples
        );
        let (_, lost) = heard(false);
        assert_eq!((lost.unverified_grants, lost.double_grants), (1, 0));
    }

    /// The sweep finds exactly the pairs a comparison of every pair finds.
    #[test]
    fn the_disc_sweep_finds_every_overlapping_pair() {
        let mut rng = fastrand::Rng::with_seed(7);
        for _ in 0..200 {
            let at: Vec<Pose> = (0..30)
                .map(|i| Pose {
                    robot: i,
                    x_m: rng.f64() * 6.0,
                    y_m: rng.f64() * 3.0,
                    step: 0,
                    t_s: 0.0,
                    heading_rad: 0.0,
                    v_mps: 0.0,
                })
                .collect();
            let mut all = Vec::new();
            for a in 0..at.len() {
                for b in a + 1..at.len() {
                    let d = (at[a].x_m - at[b].x_m).hypot(at[a].y_m - at[b].y_m);
                    if d < 0.5 {
                        all.push((a, b));
                    }
                }
            }
            let swept: Vec<(usize, usize)> = overlapping_discs(&at, 0.5)
                .into_iter()
                .map(|(a, b, _)| (a, b))
                .collect();
            assert_eq!(swept, all);
        }
    }
}
