//! The in-process closed loop (claims + one MPC per robot + the simulator) end to end.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code

use claimnav_runner::{RunConfig, RunResult, run};
use claimnav_tests::scenario;

/// Every robot reaches its goal, nobody collides, no solve is infeasible, and no robot's disc is
/// ever outside the areas it holds.
#[test]
fn s1_runs_complete_without_collisions_inside_held_areas() {
    let map = scenario("s1");
    for seed in 1..=3 {
        let r = run(&map, &RunConfig::new(3, seed)).unwrap();
        assert!(
            r.success,
            "seed {seed}: {}/{} home",
            r.robots_done, r.robots
        );
        assert_eq!(r.collisions, 0, "seed {seed}");
        assert_eq!(r.infeasible_solves, 0, "seed {seed}");
        assert_eq!(
            r.left_held_areas, 0,
            "seed {seed}: a robot left its held areas"
        );
        assert_eq!(r.wall_contacts, 0, "seed {seed}");
        assert!(r.makespan_s.unwrap() > 5.0);
    }
}

/// A recorded run tells what the run did: every robot at every step from its start to where it
/// ended, its grants and its arrival, no conflicting holdings; the replay page carries it all.
#[test]
fn a_recording_follows_the_run_step_by_step() {
    let map = scenario("s4");
    let cfg = RunConfig {
        record: true,
        ..RunConfig::new(12, 1)
    };
    let r = run(&map, &cfg).unwrap();
    assert!(r.success);
    let rec = r.recording.as_ref().unwrap();
    claimnav_tests::check_recording(&map, rec, &(&r).into(), 1e-9);
    // Waiting is seen where the breakdown books waits.
    let waited = rec
        .steps
        .iter()
        .flat_map(|s| s.robots.iter().flatten())
        .filter(|x| matches!(x.state, claimnav_record::State::Waiting { .. }))
        .count();
    let wait_s: f64 = r.wait_s.iter().flatten().sum();
    assert!(
        (waited as f64 * cfg.mpc.dt_s - wait_s).abs() < 1e-6,
        "{waited} waiting steps, {wait_s} s of waits"
    );
    let page = claimnav_record::html::render(&map, rec);
    assert!(page.len() < 2_000_000, "{} bytes", page.len());
    // Not recorded unless asked.
    assert!(
        run(&map, &RunConfig::new(12, 1))
            .unwrap()
            .recording
            .is_none()
    );
}

/// The 12-robot warehouse with its lanes and its single-robot divider zone.
#[test]
fn s4_twelve_robots_complete() {
    let r = run(&scenario("s4"), &RunConfig::new(12, 1)).unwrap();
    assert!(r.success, "{}/{} home", r.robots_done, r.robots);
    assert_eq!((r.collisions, r.left_held_areas), (0, 0));
    assert!(r.largest_group_mean.unwrap() >= 1.0);
}

/// Same seed, same run: identical instance, trajectories and arrival times.
#[test]
fn a_seed_reproduces_a_run() {
    let map = scenario("s2");
    let a = run(&map, &RunConfig::new(6, 4)).unwrap();
    let b = run(&map, &RunConfig::new(6, 4)).unwrap();
    assert_eq!(a.starts, b.starts);
    assert_eq!(a.goals, b.goals);
    assert_eq!(a.arrival_s, b.arrival_s);
    assert_eq!(a.trajectories, b.trajectories);
    let c = run(&map, &RunConfig::new(6, 5)).unwrap();
    assert_ne!(a.starts, c.starts, "another seed draws another instance");
}

/// Without coordination robots run into each other, and the simulator sees it; with claims the
/// same instance has none.
#[test]
fn never_collides_where_claim_does_not() {
    use claimnav_runner::Method;
    let map = scenario("s2");
    let never = run(
        &map,
        &RunConfig {
            method: Method::Never,
            ..RunConfig::new(6, 1)
        },
    )
    .unwrap();
    assert!(
        never.collisions > 0,
        "uncoordinated robots should collide on s2 seed 1"
    );
    assert!(!never.success);
    let claim = run(&map, &RunConfig::new(6, 1)).unwrap();
    assert_eq!(claim.starts, never.starts, "same seed, same instance");
    assert_eq!(claim.collisions, 0);
    assert!(claim.success);
}

/// The `joint` baseline: the instance where `never` collides (above) is solved by one MPC per
/// coordinating group with robot–robot constraints; groups of more than one robot really form
/// and are solved jointly.
#[test]
fn joint_groups_plan_together_without_collisions() {
    use claimnav_runner::Method;
    let r = run(
        &scenario("s2"),
        &RunConfig {
            method: Method::Joint,
            ..RunConfig::new(6, 1)
        },
    )
    .unwrap();
    assert_eq!(r.collisions, 0);
    assert!(r.success, "{}/{} home", r.robots_done, r.robots);
    let g = r.largest_group_mean.unwrap();
    assert!(g > 1.0, "{g}");
    assert!(
        r.t_mpc_by_group_size_ms.keys().any(|&size| size > 1),
        "no joint QP was solved: {:?}",
        r.t_mpc_by_group_size_ms.keys().collect::<Vec<_>>()
    );
}

/// The free-flow bound: a robot alone on the map, from the same start to the same goal with
/// the same controller. A lone robot's run is its own bound (delay 0); in a fleet no robot
/// arrives earlier than it does alone, and the delay is measured, not assumed.
#[test]
fn each_robot_is_measured_against_itself_driving_alone() {
    let t = claimnav_tests::repo().join("tests/maps/t_junction.toml");
    let map = claimnav_map::SemanticMap::load(t).unwrap();
    let lone = run(&map, &RunConfig::new(1, 3)).unwrap();
    assert_eq!(
        lone.t_solo_s, lone.arrival_s,
        "a lone robot is its own bound"
    );
    assert_eq!(lone.delay_pct, Some(0.0));
    let map = scenario("s2");
    for seed in 1..=3 {
        let r = run(&map, &RunConfig::new(6, seed)).unwrap();
        assert!(r.success, "seed {seed}");
        for (i, (a, s)) in r.arrival_s.iter().zip(&r.t_solo_s).enumerate() {
            let (a, s) = (
                a.unwrap(),
                s.unwrap_or_else(|| panic!("seed {seed}: robot {i} alone did not arrive")),
            );
            assert!(
                s > 0.0 && a >= s - 0.2,
                "seed {seed}: robot {i} at goal in {a} s, alone {s} s"
            );
        }
        let d = r.delay_pct.unwrap();
        assert!(d >= 0.0, "seed {seed}: delay {d} %");
    }
}

/// One instance on a test map (start and goal areas by name), run with the claim policy (areas
/// shared as the map and the rules allow) and with every area held by one robot at a time, the
/// same seed. Both must bring every robot home without a collision, an infeasible solve, a
/// robot outside what it holds or a wall touched; with sharing robots 0 and 1 must hold an area
/// together yet never touch (centres at least 2 r apart), and robot 0 be home no later than
/// without. Returns the run with sharing.
fn shared_against_exclusive(map: &str, starts: &[&str], goals: &[&str], seed: u64) -> RunResult {
    use claimnav_coordinator::instance;
    use claimnav_runner::{Method, run_instance};
    let map = claimnav_tests::test_map(map);
    let ids =
        |names: &[&str]| -> Vec<_> { names.iter().map(|n| map.area_by_name(n).unwrap()).collect() };
    let inst =
        instance::check(&map, &ids(starts), &ids(goals), 20_000).expect("a feasible instance");
    let drawn = instance::Drawn::of(&map, inst).unwrap();
    let cfg = |method| RunConfig {
        method,
        ..RunConfig::new(starts.len(), seed)
    };
    let shared = run_instance(&map, &drawn, &cfg(Method::Claim)).unwrap();
    let exclusive = run_instance(&map, &drawn, &cfg(Method::Exclusive)).unwrap();
    for r in [&shared, &exclusive] {
        assert!(
            r.success,
            "{:?}: {}/{} home",
            r.method, r.robots_done, r.robots
        );
        assert_eq!(
            (
                r.collisions,
                r.infeasible_solves,
                r.left_held_areas,
                r.wall_contacts
            ),
            (0, 0, 0, 0),
            "{:?}",
            r.method
        );
    }
    assert!(
        shared.shared_holds.unwrap() > 0,
        "robots 0 and 1 never held an area together"
    );
    assert_eq!(exclusive.shared_holds, Some(0));
    let gap = closest_m(&shared, 0, 1);
    assert!(gap >= 2.0 * claimnav_map::robot::RADIUS_M, "gap {gap:.3} m");
    let (a, b) = (
        shared.arrival_s[0].unwrap(),
        exclusive.arrival_s[0].unwrap(),
    );
    assert!(
        a <= b,
        "sharing made robot 0 later: {a:.1} s against {b:.1} s"
    );
    eprintln!("robot 0 home at {a:.1} s (exclusive {b:.1} s), closest {gap:.3} m");
    shared
}

/// The closest robots `a` and `b` came in a run, centre to centre (m).
fn closest_m(r: &RunResult, a: usize, b: usize) -> f64 {
    r.trajectories[a]
        .iter()
        .zip(&r.trajectories[b])
        .map(|(p, q)| p.distance(*q))
        .fold(f64::INFINITY, f64::min)
}

/// Same-direction following on a single lane: robot 1 starts in the lane ahead of robot 0 and
/// both go east; robot 2 comes out of the north pocket and goes west. With sharing robot 0
/// follows robot 1 into a cell it still occupies (its MPC keeps behind robot 1's disc), nobody
/// touches anybody, every robot stays in what it holds, and robot 0 is home no later than with
/// every cell held by one robot at a time (here 14.8 s against 15.2 s).
#[test]
fn a_robot_follows_another_down_a_lane_without_touching_it() {
    let shared =
        shared_against_exclusive("single_lane.toml", &["W", "L0", "PN"], &["E", "PS", "W"], 1);
    assert!(shared.t_mpc_follower_ms.is_some());
}

/// An area with room for two: robot 0 comes down the corridor from the hall and robot 1 out of
/// the north pocket, and both go on east through the corridor's two-robot cells. With sharing
/// they hold a cell together (each keeps off the other's disc), nobody touches anybody, every
/// robot stays in what it holds, and robot 0 is home no later than with every cell held by one
/// robot at a time (here 9.8 s against 10.4 s).
#[test]
fn two_robots_merging_into_an_area_with_room_for_two_hold_it_together_without_touching() {
    shared_against_exclusive("capacity.toml", &["W", "PN"], &["PS", "E"], 24);
}

/// A fleet that never finishes: random stations as robots become free, for five minutes of
/// sim time. Tasks keep being done by every robot (none starves), nobody collides, nobody
/// leaves its held areas, the fleet never stalls, and the throughput is measured against the
/// same tasks driven alone.
#[test]
fn a_lifelong_fleet_keeps_every_robot_doing_tasks_without_collisions() {
    use claimnav_runner::lifelong::{LifelongConfig, Tasks, run_lifelong};
    let map = scenario("s2");
    let cfg = LifelongConfig::new(6, 1, 300.0, Tasks::Random { dwell_s: 1.0 });
    let r = run_lifelong(&map, &cfg).unwrap();
    assert!(r.success, "{r:#?}");
    assert_eq!(
        (r.stalled, r.collisions, r.left_held_areas),
        (0, 0, 0),
        "{r:#?}"
    );
    assert!(
        r.tasks_done_by_robot.iter().all(|&d| d >= 3),
        "every robot keeps working: {:?}",
        r.tasks_done_by_robot
    );
    assert_eq!(r.tasks_done, r.tasks_done_by_robot.iter().sum::<u64>());
    let lat = r.task_latency_s.unwrap();
    assert!(lat.min >= 1.0, "a task includes its dwell: {lat:?}");
    assert_eq!(lat.count, r.tasks_done);
    let ratio = r.throughput_ratio.unwrap();
    assert!(
        ratio > 0.0 && ratio <= 1.0,
        "the fleet is not faster than its robots alone: {ratio}"
    );
    assert!((r.throughput_per_h - r.tasks_done as f64 * 12.0).abs() < 1e-6);
    // Where the time goes: on S2's single lanes robots wait for one another, and every second
    // of it is booked on the area waited for and on why it was not granted.
    assert!(
        r.wait_pct > 0.0 && r.wait_pct + r.idle_pct < 100.0,
        "waiting {} %, idle {} %",
        r.wait_pct,
        r.idle_pct
    );
    let booked_s: f64 = r.waits.iter().map(|w| w.wait_s).sum();
    assert!(
        (100.0 * booked_s / (r.duration_s * 6.0) - r.wait_pct).abs() < 1e-6,
        "{booked_s} s booked on areas"
    );
    let c = r.wait_by_cause_s.unwrap();
    let by_cause_s = c.held_same_way_s + c.held_early_s + c.held_other_way_s + c.not_granted_s;
    assert!((by_cause_s * 6.0 - booked_s).abs() < 1e-6, "{c:?}");
    // A robot alone never waits for a grant.
    let alone = run_lifelong(
        &map,
        &LifelongConfig::new(1, 1, 120.0, Tasks::Random { dwell_s: 1.0 }),
    )
    .unwrap();
    assert!(alone.tasks_done > 0, "{alone:#?}");
    assert_eq!(alone.wait_pct, 0.0, "{:?}", alone.waits);
}

/// Open-RMF's users report fleets deadlocking when robots patrol loops that make them swap
/// places. Two robots on S1's T-junction of single lanes, and four on S2, patrol opposite
/// loops for ten minutes of sim time: every lap is done by both sides, nobody collides, the
/// fleet never stalls; idle robots in the way are moved out.
#[test]
fn robots_patrolling_opposite_loops_keep_swapping_places() {
    use claimnav_coordinator::lifelong::file;
    use claimnav_runner::lifelong::{LifelongConfig, Planned, Tasks, run_lifelong};
    for (name, robots, min_laps) in [("s1", 2, 5), ("s2", 4, 2)] {
        let map = scenario(name);
        let path = claimnav_tests::repo().join(format!("scenarios/tasks/{name}-patrol-swap.toml"));
        let text = std::fs::read_to_string(&path).unwrap();
        let f = file::parse(&text, "patrol", &map, robots).unwrap();
        let tasks = f.tasks.into_iter().map(Planned::from).collect();
        let mut cfg = LifelongConfig::new(robots, 1, 600.0, Tasks::Listed(tasks));
        cfg.starts = f.starts;
        let r = run_lifelong(&map, &cfg).unwrap();
        assert_eq!(
            (r.stalled, r.collisions, r.left_held_areas),
            (0, 0, 0),
            "{name}: {r:#?}"
        );
        assert!(
            r.tasks_done_by_robot.iter().all(|&l| l >= min_laps),
            "{name}: laps by robot {:?}",
            r.tasks_done_by_robot
        );
        assert!(
            r.moved_out > 0,
            "{name}: swapping needs a robot out of the way"
        );
    }
}

/// The robots' solves spread over threads change nothing but the wall time: the same arrivals
/// to the tick, the same end poses to the bit, the same waits and solo times. (The solver's
/// time cap is wall-clock, so a loaded machine could cut a solve short in one run and not the
/// other: the cap is lifted here, as the comparison is of the threads alone.)
#[test]
fn threads_do_not_change_the_run() {
    let map = scenario("s4");
    let mut cfg = RunConfig::new(12, 3);
    cfg.mpc.time_cap_s = 1e6;
    let one = run(&map, &cfg).unwrap();
    let three = run(&map, &RunConfig { threads: 3, ..cfg }).unwrap();
    assert!(one.success);
    assert_eq!(one.arrival_s, three.arrival_s);
    assert_eq!(one.end_m, three.end_m);
    assert_eq!(one.wait_s, three.wait_s);
    assert_eq!(one.t_solo_s, three.t_solo_s);
    assert_eq!(one.infeasible_solves, three.infeasible_solves);
}

/// A robot that has stood at the closed exit of what it holds asks with the full schedule
/// search (`claimnav_coordinator::asking`): on S3 the partial claims' small search leaves
/// robots standing for areas nobody holds, and asking lets them go. The same three instances
/// with asking on and off: every run safe and home, requests granted, and the fleet home
/// sooner on the sum of their task times (simulated time: the runs are deterministic).
#[test]
fn a_robot_that_has_waited_asks_with_the_full_search_and_the_fleet_gets_home_sooner() {
    let map = scenario("s3");
    let (mut asked, mut t_asking, mut t_not) = (0, 0.0, 0.0);
    for seed in 1..=3 {
        for ask_when_waiting in [true, false] {
            let mut cfg = RunConfig::new(9, seed);
            cfg.claims.ask_when_waiting = ask_when_waiting;
            cfg.mpc.time_cap_s = 30.0; // nothing in the run reads the clock
            cfg.solo = false;
            let r = run(&map, &cfg).unwrap();
            assert!(
                r.success,
                "seed {seed}, asking {ask_when_waiting}: {}/{} home",
                r.robots_done, r.robots
            );
            assert_eq!(
                (r.collisions, r.left_held_areas),
                (0, 0),
                "seed {seed}, asking {ask_when_waiting}"
            );
            let sum: f64 = r.arrival_s.iter().map(|a| a.unwrap()).sum();
            let nudges = r.nudges.unwrap();
            if ask_when_waiting {
                asked += nudges;
                t_asking += sum;
            } else {
                assert_eq!(nudges, 0, "seed {seed}: asked with asking off");
                t_not += sum;
            }
        }
    }
    assert!(asked > 0, "nobody asked in three S3 runs");
    assert!(
        t_asking < t_not,
        "task times {t_asking:.1} s asking against {t_not:.1} s not"
    );
}
