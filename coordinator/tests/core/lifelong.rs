//! Lifelong operation in the discrete model: routes change as robots take task after task.
//! Every stream of two tasks per robot on the small maps, every interleaving of crossings and
//! dispatches; random streams on the scenarios; the fleet's move-outs and reroutes.

use claimnav_coordinator::lifelong::{Dispatcher, Fleet, Refusal, TaskSpec, TaskState, verify};
use claimnav_coordinator::{ClaimParams, instance};
use claimnav_map::AreaSet;

use crate::load;

fn clean(r: &claimnav_coordinator::verify::VerifyReport, what: &str, per_stream: u64) {
    assert!(r.instances > 0, "{what}: nothing verified");
    assert_eq!(r.safety_violations, 0, "{what}: {:#?}", r.counterexample);
    assert_eq!(r.deadlocks, 0, "{what}: {:#?}", r.counterexample);
    assert_eq!(
        r.tasks_done,
        Some(r.instances * per_stream),
        "{what}: every task of every stream is done"
    );
}

#[test]
fn every_two_task_stream_and_interleaving_on_the_small_maps_is_safe_and_deadlock_free() {
    for rel in [
        "tests/maps/t_junction.toml",
        "tests/maps/dead_end.toml",
        "tests/maps/single_lane.toml",
    ] {
        let map = load(rel);
        let candidates = instance::wait_areas(&map);
        let r = verify::verify_exhaustive(
            &map,
            &candidates,
            2,
            2,
            ClaimParams::default(),
            &claimnav_coordinator::verify::Progress::default(),
        );
        assert!(r.complete);
        assert_eq!(r.instances + r.rejected, r.planned, "{rel}");
        clean(&r, rel, 4);
    }
}

#[test]
fn random_task_streams_on_the_scenarios_are_safe_and_deadlock_free() {
    for (rel, robots) in [
        ("scenarios/s1.toml", 3),
        ("scenarios/s2.toml", 4),
        ("scenarios/s3.toml", 8),
        ("scenarios/s4.toml", 12),
    ] {
        let map = load(rel);
        let candidates = instance::candidate_areas(&map);
        let r = verify::verify_random(
            &map,
            &candidates,
            robots,
            5,
            40,
            7,
            ClaimParams::default(),
            &claimnav_coordinator::verify::Progress::default(),
        );
        clean(&r, rel, robots as u64 * 5);
    }
}

/// A task taking robot `robot` to `station`.
fn goto_for(robot: usize, station: claimnav_map::AreaId) -> TaskSpec {
    TaskSpec {
        robot: Some(robot),
        ..TaskSpec::goto(station)
    }
}

/// Drives the discrete fleet: crossings in robot order, a dispatch after each round, until no
/// task is open (or a bound of rounds), checking safety after every move.
fn drive(fleet: &mut Fleet<'_>, d: &mut Dispatcher, rounds: usize) -> usize {
    for round in 0..rounds {
        d.tick(fleet, round as f64, |_| true);
        if d.open() == 0 {
            return round;
        }
        for i in 0..fleet.n_robots() {
            if fleet.claims().can_move(i) {
                fleet.cross(i).unwrap();
                assert_eq!(fleet.claims().safety_violation(fleet.ctx()), None);
            }
        }
    }
    panic!("tasks still open after {rounds} rounds");
}

/// The swap Open-RMF's users report deadlocking: two robots on a T-junction of single lanes
/// trade places. Robot 1 idles at robot 0's goal and is sent out of the way first.
#[test]
fn an_idle_robot_in_the_way_is_moved_out_and_robots_swap_places() {
    let map = load("scenarios/s1.toml");
    let id = |n: &str| map.area_by_name(n).unwrap();
    let mut fleet = Fleet::new(&map, &[id("W3"), id("E3")], ClaimParams::default()).unwrap();
    let mut d = Dispatcher::new(2);
    let t0 = d.submit(&fleet, goto_for(0, id("E3")), 0.0).unwrap();
    let t1 = d.submit(&fleet, goto_for(1, id("W3")), 0.0).unwrap();
    let r = d.tick(&mut fleet, 0.0, |_| true);
    assert_eq!(r.moved_out, 1, "robot 1 leaves E3 for robot 0: {r:?}");
    assert_ne!(fleet.goal(1), id("E3"));
    drive(&mut fleet, &mut d, 200);
    assert_eq!(d.task(t0).unwrap().state, TaskState::Done);
    assert_eq!(d.task(t1).unwrap().state, TaskState::Done);
    assert_eq!((fleet.area(0), fleet.area(1)), (id("E3"), id("W3")));
}

#[test]
fn a_goal_another_robot_is_bound_for_is_refused_and_the_fleet_is_unchanged() {
    let map = load("scenarios/s1.toml");
    let id = |n: &str| map.area_by_name(n).unwrap();
    let mut fleet = Fleet::new(&map, &[id("W3"), id("E3")], ClaimParams::default()).unwrap();
    fleet.assign(0, id("S3"), |_| true).unwrap();
    let before = fleet.key();
    let err = fleet.assign(1, id("S3"), |_| true).unwrap_err();
    assert!(matches!(err, Refusal::GoalTaken { by: 0, .. }), "{err}");
    assert_eq!(fleet.key(), before);
    // An idle robot that may not be moved stays, and a route through it has no schedule.
    let mut fleet = Fleet::new(&map, &[id("W3"), id("W1")], ClaimParams::default()).unwrap();
    let err = fleet.assign(0, id("E3"), |_| false).unwrap_err();
    assert_eq!(err, Refusal::NoSchedule);
}

/// A lifelong fleet claims free areas at most `LIFELONG_N_CH` ahead, where one instance with
/// the same route and parameters claims `N_ch` ahead: the routes a lifelong fleet will be given
/// are not known when it grants.
#[test]
fn a_lifelong_fleet_claims_free_areas_at_most_two_ahead() {
    use claimnav_coordinator::lifelong::LIFELONG_N_CH;
    use claimnav_coordinator::{Claims, Ctx, update};
    let map = load("scenarios/s4.toml");
    let id = |n: &str| map.area_by_name(n).unwrap();
    let params = ClaimParams::default();
    assert!(
        params.n_ch > LIFELONG_N_CH,
        "the cap must bind for this test"
    );
    let mut fleet = Fleet::new(&map, &[id("N0")], params).unwrap();
    fleet.assign(0, id("S4"), |_| true).unwrap();
    let route = fleet.route(0).0.to_vec();
    assert!(route.len() > params.n_ch + 1, "a route longer than N_ch");
    // Alone, every area is free: one instance claims N_ch ahead.
    let ctx = Ctx::new(&map, vec![route.clone()], params);
    let mut one = Claims::new(&ctx);
    update(&ctx, &mut one);
    assert_eq!(one.held_to(0), params.n_ch);
    // A lifelong fleet: at most LIFELONG_N_CH ahead, or through to the first area it may wait
    // in (nobody stops in a junction), whichever is further.
    let bound = |k: usize| {
        let wait = (k + 1..route.len())
            .find(|&t| map.area(route[t]).wait_allowed)
            .unwrap();
        (k + LIFELONG_N_CH).max(wait)
    };
    assert_eq!(fleet.claims().held_to(0), bound(0));
    assert!(fleet.claims().held_to(0) < one.held_to(0));
    while fleet.claims().held_to(0) + params.n_ch < route.len() {
        fleet.cross(0).unwrap();
        let (k, held_to) = (fleet.claims().k(0), fleet.claims().held_to(0));
        assert!(held_to > k, "at index {k}: it keeps claiming");
        assert!(held_to <= bound(k), "at index {k}: holds to {held_to}");
    }
}

/// A closed area: a new route goes around it, a route under way is changed only beyond what
/// its robot holds, and a task for a closed station is refused.
#[test]
fn routes_go_around_a_closed_area_and_keep_what_is_held() {
    // S4's aisles make loops between its two corridors.
    let map = load("scenarios/s4.toml");
    let id = |n: &str| map.area_by_name(n).unwrap();
    let mut fleet = Fleet::new(&map, &[id("N0")], ClaimParams::default()).unwrap();
    fleet.assign(0, id("S4"), |_| true).unwrap();
    let (route, _) = fleet.route(0);
    let held = fleet.claims().held(fleet.ctx(), 0).to_vec();
    let end = route[fleet.claims().held_to(0)];
    let beyond = route[fleet.claims().held_to(0) + 1..].to_vec();
    assert!(!beyond.is_empty());
    // The first area beyond the claims that has a way around it.
    let closed = beyond
        .iter()
        .copied()
        .find(|&a| {
            let mut avoid = AreaSet::with_capacity(map.areas.len());
            avoid.insert(a);
            map.route_avoiding(end, id("S4"), &avoid).is_ok()
        })
        .expect("s4 has loops");
    fleet.set_closed(closed, true);
    let mut avoid = AreaSet::with_capacity(map.areas.len());
    avoid.insert(closed);
    assert_eq!(fleet.reroute(0, &avoid), Ok(true));
    let (route, ifaces) = fleet.route(0);
    assert!(!route.contains(&closed), "the new route avoids it");
    assert_eq!(fleet.claims().held(fleet.ctx(), 0), held.as_slice());
    assert_eq!(ifaces.len() + 1, route.len());
    assert_eq!(*route.last().unwrap(), id("S4"));
    assert_eq!(
        fleet.reroute(0, &avoid),
        Ok(false),
        "nothing left to change"
    );
    let d = &mut Dispatcher::new(1);
    let err = d.submit(&fleet, TaskSpec::goto(closed), 0.0);
    assert!(err.is_err());
}

/// A robot whose agent is gone: its tasks, bound or waiting for it, fail with the reason, the
/// others' stay, and a finished task is still found by id.
#[test]
fn a_gone_robots_tasks_fail_and_the_others_stay() {
    let map = load("scenarios/s1.toml");
    let id = |n: &str| map.area_by_name(n).unwrap();
    let mut fleet = Fleet::new(&map, &[id("W3"), id("E3")], ClaimParams::default()).unwrap();
    let mut d = Dispatcher::new(2);
    let mine = d.submit(&fleet, goto_for(1, id("S3")), 0.0).unwrap();
    let later = d.submit(&fleet, goto_for(1, id("PW")), 0.0).unwrap();
    let other = d.submit(&fleet, goto_for(0, id("PE")), 0.0).unwrap();
    d.tick(&mut fleet, 0.0, |_| true);
    let changes = d.fail_robot(1, 3.0, "agent gone");
    assert_eq!(changes.len(), 2, "{changes:?}");
    for t in [mine, later] {
        let t = d.task(t).unwrap();
        assert_eq!(t.state, TaskState::Failed);
        assert_eq!(t.failure.as_deref(), Some("agent gone"));
    }
    assert_ne!(d.task(other).unwrap().state, TaskState::Failed);
    // Out of service: nothing is given to it again.
    assert!(!d.is_free(1));
    assert_eq!(d.open(), 1);
    let again = d.submit(&fleet, goto_for(1, id("PW")), 4.0);
    assert_eq!(
        again,
        Err(claimnav_coordinator::lifelong::TaskRejection::RobotGone { robot: 1 })
    );
}

/// A robot that will never move again (its agent died) at a random moment of a random task
/// stream on S2 and S4: what everyone holds is untouched, its route and those of the robots
/// that went out of service with it end with what they hold (nothing held is given back), no robot still in service is
/// left with a route through their areas, and the others go on doing tasks, safely.
#[test]
fn a_retired_robot_is_routed_round_and_the_others_go_on() {
    use claimnav_coordinator::lifelong::source::{Source, Tasks, draw_starts};
    let mut after = 0;
    for (rel, robots) in [("scenarios/s2.toml", 6), ("scenarios/s4.toml", 12)] {
        let map = load(rel);
        for seed in 0..12u64 {
            let at = format!("{rel} seed {seed}");
            let starts = draw_starts(&map, robots, seed).unwrap();
            let mut fleet = Fleet::new(&map, &starts, ClaimParams::default()).unwrap();
            let mut d = Dispatcher::new(robots);
            let mut src = Source::new(&map, robots, &Tasks::Random { dwell_s: 0.0 }, seed);
            let mut rng = fastrand::Rng::with_seed(seed);
            let kill_at = rng.usize(5..40);
            let dead = rng.usize(..robots);
            let mut out: Vec<usize> = Vec::new();
            let mut done_after = 0;
            for round in 0..200 {
                let now = round as f64;
                src.feed(&fleet, &mut d, now);
                let report = d.tick(&mut fleet, now, |_| true);
                if round > kill_at {
                    done_after += report
                        .changes
                        .iter()
                        .filter(|c| c.state == TaskState::Done)
                        .count();
                }
                if round == kill_at {
                    let held: Vec<(usize, usize)> = (0..robots)
                        .map(|i| (fleet.claims().k(i), fleet.claims().held_to(i)))
                        .collect();
                    let areas: Vec<Vec<claimnav_map::AreaId>> = (0..robots)
                        .map(|i| fleet.ctx().table.route(i)[held[i].0..=held[i].1].to_vec())
                        .collect();
                    d.fail_robot(dead, now, "agent gone");
                    let r = fleet.retire(dead).unwrap();
                    for &j in &r.stopped_short {
                        d.abandon(j, now, "blocked");
                    }
                    for &j in &r.out_of_service {
                        d.fail_robot(j, now, "cut off");
                    }
                    out = std::iter::once(dead).chain(r.out_of_service).collect();
                    // Nothing held is given back (the policy may grant more once routes change).
                    for (i, before) in areas.iter().enumerate() {
                        let (k, h) = (fleet.claims().k(i), fleet.claims().held_to(i));
                        let now_held = &fleet.ctx().table.route(i)[k..=h];
                        assert!(
                            now_held.starts_with(before),
                            "{at}: robot {i} held {before:?}, now {now_held:?}"
                        );
                    }
                    for &x in &out {
                        assert!(
                            fleet.is_idle(x)
                                || fleet.ctx().table.last(x) == fleet.claims().held_to(x),
                            "{at}: robot {x} still has a way ahead"
                        );
                    }
                }
                if !out.is_empty() {
                    for i in (0..robots).filter(|i| !out.contains(i)) {
                        let route = fleet.ctx().table.route(i);
                        let gone_areas: Vec<claimnav_map::AreaId> = out
                            .iter()
                            .flat_map(|&x| {
                                let (k, h) = (fleet.claims().k(x), fleet.claims().held_to(x));
                                fleet.ctx().table.route(x)[k..=h].to_vec()
                            })
                            .collect();
                        for a in &route[fleet.claims().k(i)..] {
                            assert!(
                                !gone_areas.iter().any(|g| map.conflicts(*g, *a)),
                                "{at}: robot {i} in service is routed through \"{}\", held by a robot that will not move",
                                map.area(*a).name
                            );
                        }
                    }
                }
                for i in 0..robots {
                    if out.contains(&i) {
                        continue;
                    }
                    if fleet.claims().can_move(i) && rng.bool() {
                        fleet.cross(i).unwrap();
                        assert_eq!(fleet.claims().safety_violation(fleet.ctx()), None, "{at}");
                    }
                }
                for i in (0..robots).filter(|i| !out.contains(i)) {
                    if !fleet.claims().can_move(i) && !fleet.is_idle(i) {
                        fleet.nudge(i);
                    }
                }
            }
            after += done_after;
        }
    }
    assert!(
        after > 100,
        "the fleets went on doing tasks after the deaths: {after} done"
    );
}

/// Random tasks when stations run short: the only station nobody else is bound for is the one
/// a robot is leaving. The free robot is sent there (it waits for that robot to get out), not
/// left idle until some robot arrives somewhere; both tasks are done, safely.
#[test]
fn a_free_robot_is_sent_to_a_station_a_robot_is_leaving_when_no_other_is_open() {
    use claimnav_coordinator::lifelong::source::{Source, Tasks};
    let map = load("scenarios/s1.toml");
    let id = |n: &str| map.area_by_name(n).unwrap();
    let starts = [id("W3"), id("E3"), id("S3"), id("PE"), id("PS")];
    let mut fleet = Fleet::new(&map, &starts, ClaimParams::default()).unwrap();
    let mut d = Dispatcher::new(starts.len());
    let leaving = d.submit(&fleet, goto_for(0, id("PW")), 0.0).unwrap();
    d.tick(&mut fleet, 0.0, |_| true);
    assert_eq!(d.task(leaving).unwrap().state, TaskState::Active);
    assert_eq!((fleet.area(0), fleet.goal(0)), (id("W3"), id("PW")));
    let mut src = Source::new(&map, starts.len(), &Tasks::Random { dwell_s: 0.0 }, 1);
    let fed = src.feed(&fleet, &mut d, 0.2);
    assert_eq!(fed.submitted, 1, "{fed:?}");
    // Robot 1, free the longest with robots 2–4 and first of them, takes W3; the others find
    // nothing (W3 is wanted now, PW is bound for).
    assert_eq!(fed.starved, vec![2, 3, 4]);
    let sent = d
        .open_tasks()
        .find(|t| t.spec.robot == Some(1))
        .map(|t| (t.id, t.spec.stations.clone()))
        .expect("a task for robot 1");
    assert_eq!(sent.1, vec![id("W3")]);
    drive(&mut fleet, &mut d, 200);
    assert_eq!(d.task(leaving).unwrap().state, TaskState::Done);
    assert_eq!(d.task(sent.0).unwrap().state, TaskState::Done);
    assert_eq!((fleet.area(0), fleet.area(1)), (id("PW"), id("W3")));
}
