//! An independent safety monitor: its own Zenoh session, not part of the coordinator. It hears
//! every grant and every pose on the wire and records
//! - each **double grant**: at a control step, two live robots (their agent process still
//!   there) whose newest grants for that step hold overlapping areas (an area's exclusive set: itself, its sub- and super-areas, its
//!   single-robot zone) — unless one follows the other through that one area, as the run's
//!   sharing rule allows ([`claimnav_map::follow::leads`]: the area allows it, the leader is
//!   in it and holds past it, both pass it the same way) and no third robot holds it; such
//!   steps are counted as **shared holds** — and
//! - each **physical overlap**: at a control step, two robots' discs overlapping.
//!
//! Grants of one step are compared once every robot's grant for that step has been seen, or a
//! grant of a later step has (a step's grants are one snapshot of the coordinator's state, all
//! sent before any of the next step's), so a grant still in flight never looks like a double
//! grant, and a robot whose agent is gone (it gets no grant) does not stop the checking. In a
//! lifelong run each grant is read with the route of its version ([`Route`]); a grant whose
//! route never came is counted as unverified, never passed.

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
    /// Steps whose grants from every robot were compared.
    pub grant_steps_checked: u64,
    pub double_grants: u64,
    /// Checked steps in which some area was held by two robots, one following the other as
    /// the sharing rule allows.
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
    let grant_sub = bus.subscribe(&keys.robot_all(RobotTopic::Grant)).await?;
    let route_sub = bus.subscribe(&keys.robot_all(RobotTopic::Route)).await?;
    let pose_sub = bus.subscribe(&keys.robot_all(RobotTopic::Pose)).await?;
    let finished_sub = bus.subscribe(&keys.finished()).await?;
    let setup = bus.fetch_setup(Duration::from_secs(60)).await?;
    let map = SemanticMap::from_toml_str(&setup.map_toml, &setup.map_source)?;
    let n = setup.tasks.len();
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
    let mut grants: BTreeMap<u64, Vec<Option<Grant>>> = BTreeMap::new();
    let mut checked_through: Option<u64> = None;
    let mut poses: BTreeMap<u64, Vec<Option<Pose>>> = BTreeMap::new();
    tokio::pin!(stop);
    loop {
        tokio::select! {
            _ = liveness.next(&keys) => {}
            s = route_sub.recv_async() => {
                let Ok(s) = s else { break };
                hear_route(&keys, &s, &map, setup.epoch, &mut routes, &mut r);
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
                // A grant for a step already checked (an answer repeated to an agent that
                // was away) says what the robot holds now; the next step's row checks that.
                if checked_through.is_some_and(|c| g.step <= c) {
                    continue;
                }
                // The coordinator sends every grant of a step (resent ones too: a step is
                // decided only once every live robot has its answer to the one before) before
                // any grant of a later step, on one session: rows before this grant's step are
                // final. The monitor cannot always see which agents are alive (their tokens
                // may not reach it), so it does not wait for a gone robot's grant.
                // Routes sent before this grant came on another subscription: read them first.
                while let Ok(Some(s)) = route_sub.try_recv() {
                    hear_route(&keys, &s, &map, setup.epoch, &mut routes, &mut r);
                }
                let done: Vec<u64> = grants.range(..g.step).map(|(s, _)| *s).collect();
                for step in done {
                    if let Some(row) = grants.remove(&step) {
                        check_row(&map, &routes, &row, &liveness, setup.sharing, &mut r);
                        checked_through = Some(step);
                    }
                }
                let row = grants.entry(g.step).or_insert_with(|| vec![None; n]);
                let slot = &mut row[g.robot as usize];
                if slot.is_none_or(|old| g.newer_than(&old)) {
                    *slot = Some(g);
                }
                // Complete: checked now, unless a route of it has not come yet (sent again
                // until its robot has it, always before the next step's grants).
                let known = |g: &Grant| routes[g.robot as usize].contains_key(&g.route_version);
                if row.iter().all(|g| g.as_ref().is_some_and(known)) {
                    let step = g.step;
                    if let Some(row) = grants.remove(&step) {
                        check_row(&map, &routes, &row, &liveness, setup.sharing, &mut r);
                    }
                    checked_through = Some(step);
                }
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
                    let at: Vec<Pose> = row.iter().flatten().copied().collect();
                    for a in 0..n {
                        for b in a + 1..n {
                            let d = (at[a].x_m - at[b].x_m).hypot(at[a].y_m - at[b].y_m);
                            if d < 2.0 * claimnav_map::robot::RADIUS_M {
                                r.physical_overlaps += 1;
                                if r.examples.len() < 5 {
                                    r.examples.push(format!("step {}: robots {a} and {b} {d:.3} m apart", at[a].step));
                                }
                            }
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
    bus.close().await;
    Ok(r)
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

/// Checks one step's row of grants: live holders only (a gone agent's last grant is used by
/// nobody; its robot's body is still checked through the poses), each with the route its
/// indices are of.
fn check_row(
    map: &SemanticMap,
    routes: &[BTreeMap<u32, Vec<AreaId>>],
    row: &[Option<Grant>],
    liveness: &crate::transport::AgentLiveness,
    sharing: bool,
    r: &mut MonitorReport,
) {
    r.grant_steps_checked += 1;
    let mut held: Vec<(Grant, &[AreaId])> = Vec::with_capacity(row.len());
    for g in row.iter().flatten() {
        if liveness.dead.contains(&g.robot) {
            continue;
        }
        match routes[g.robot as usize].get(&g.route_version) {
            Some(route) => held.push((*g, route.as_slice())),
            None => r.unverified_grants += 1,
        }
    }
    check_grants(map, &held, sharing, r);
}

/// Compares a step's grants, each with the route its indices are of.
fn check_grants(
    map: &SemanticMap,
    held: &[(Grant, &[AreaId])],
    sharing: bool,
    r: &mut MonitorReport,
) {
    // Each grant's (route, k, held_to), clamped to the route.
    let runs: Vec<(&[AreaId], usize, usize)> = held
        .iter()
        .map(|&(g, route)| {
            let last = route.len().saturating_sub(1);
            let h = (g.held_to as usize).min(last);
            (route, (g.k as usize).min(h), h)
        })
        .collect();
    let sets: Vec<AreaSet> = runs
        .iter()
        .map(|&(route, k, h)| {
            let mut s = AreaSet::with_capacity(map.areas.len());
            for a in &route[k..=h] {
                s.union_with(map.exclusive_set(*a));
            }
            s
        })
        .collect();
    let mut holders = vec![0u32; map.areas.len()];
    for s in &sets {
        for a in s.iter() {
            holders[a.index()] += 1;
        }
    }
    // Whether robot `a` leads robot `b` through `area`, as the sharing rule allows.
    let leads = |a: usize, b: usize, area: AreaId| {
        let (lead, k, h) = runs[a];
        let (follow, kb, hb) = runs[b];
        (kb..=hb)
            .any(|t| follow[t] == area && claimnav_map::follow::leads(map, lead, k, h, follow, t))
    };
    let mut shared = false;
    for a in 0..sets.len() {
        for b in a + 1..sets.len() {
            let common = sets[a].intersection(&sets[b]);
            let mut areas = common.iter();
            let first = areas.next();
            let legal = sharing
                && first.is_some_and(|area| {
                    areas.next().is_none()
                        && holders[area.index()] == 2
                        && (leads(a, b, area) || leads(b, a, area))
                });
            if legal {
                shared = true;
            } else if let Some(area) = first {
                r.double_grants += 1;
                if r.examples.len() < 5 {
                    r.examples.push(format!(
                        "step {}: robots {} and {} both granted \"{}\"",
                        held[a].0.step,
                        held[a].0.robot,
                        held[b].0.robot,
                        map.area(area).name
                    ));
                }
            }
        }
    }
    r.shared_hold_steps += u64::from(shared);
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use crate::test_maps::CORRIDOR;

    fn grant(robot: u32, k: u32, held_to: u32) -> Grant {
        Grant {
            epoch: claimnav_protocol::msg::Epoch { run: 1, restart: 0 },
            seq: 1,
            step: 5,
            robot,
            k,
            held_to,
            progress_seen: 0,
            leader: None,
            route_version: 0,
        }
    }

    /// A robot following another through the corridor's middle cell is a shared hold; the same
    /// holdings with sharing off, or robots meeting head-on, are double grants.
    #[test]
    fn following_is_a_shared_hold_and_anything_else_a_double_grant() {
        let map = SemanticMap::from_toml_str(CORRIDOR, "corridor.toml").unwrap();
        let east: Vec<AreaId> = (0..4).map(AreaId).collect();
        let west: Vec<AreaId> = east.iter().rev().copied().collect();
        // Robot 0 in B holding C; robot 1 in A holding B behind it.
        let follow = [(grant(0, 1, 2), &east[..]), (grant(1, 0, 1), &east[..])];
        let mut r = MonitorReport::default();
        check_grants(&map, &follow, true, &mut r);
        assert_eq!(
            (r.double_grants, r.shared_hold_steps),
            (0, 1),
            "{:?}",
            r.examples
        );
        let mut off = MonitorReport::default();
        check_grants(&map, &follow, false, &mut off);
        assert_eq!((off.double_grants, off.shared_hold_steps), (1, 0));
        // Robot 1 comes west, in C holding B, while robot 0 is in B holding C.
        let mut head_on = MonitorReport::default();
        let meet = [(grant(0, 1, 2), &east[..]), (grant(1, 1, 2), &west[..])];
        check_grants(&map, &meet, true, &mut head_on);
        assert_eq!(head_on.double_grants, 1);
    }
}
