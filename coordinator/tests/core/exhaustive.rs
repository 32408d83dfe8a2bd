//! Every start/goal combination on the three small maps, every interleaving: no area held twice,
//! no deadlock. Also random interleavings on the four scenario maps.

use claimnav_coordinator::{ClaimParams, instance, verify};

use crate::load;

/// With sharing off no state explored has an area held by two robots, and it stays safe and
/// deadlock-free.
fn nothing_shared_with_sharing_off(rel: &str, robots: usize) {
    let map = load(rel);
    let off = verify::verify_exhaustive(
        &map,
        &instance::wait_areas(&map),
        robots,
        ClaimParams {
            sharing: false,
            ..ClaimParams::default()
        },
        &verify::Progress::default(),
    );
    assert!(off.instances > 0, "{rel}: no feasible instance");
    assert_eq!(
        (off.safety_violations, off.deadlocks, off.shared_states),
        (0, 0, 0),
        "{rel}, sharing off: {:?}",
        off.counterexample
    );
}

fn exhaustive_clean(rel: &str, robots: usize) -> verify::VerifyReport {
    let map = load(rel);
    let candidates = instance::wait_areas(&map);
    let r = verify::verify_exhaustive(
        &map,
        &candidates,
        robots,
        ClaimParams::default(),
        &verify::Progress::default(),
    );
    assert!(
        r.instances > 0,
        "{rel}: no feasible instance for {robots} robots"
    );
    assert_eq!(
        r.safety_violations, 0,
        "{rel}, {robots} robots: {:?}",
        r.counterexample
    );
    assert_eq!(
        r.deadlocks, 0,
        "{rel}, {robots} robots: {:?}",
        r.counterexample
    );
    r
}

/// The adversary also makes robots that hold nothing ahead ask with the full search at any
/// moment (`ClaimParams::ask_when_waiting`, on by default): it reaches states the crossings
/// alone do not (grants the update's small search did not make), and they are as safe and
/// deadlock-free.
#[test]
fn robots_asking_at_any_moment_reach_more_states_all_safe_and_deadlock_free() {
    for rel in [
        "tests/maps/t_junction.toml",
        "tests/maps/split_junction.toml",
    ] {
        let map = load(rel);
        let run = |ask_when_waiting| {
            verify::verify_exhaustive(
                &map,
                &instance::wait_areas(&map),
                3,
                ClaimParams {
                    ask_when_waiting,
                    ..ClaimParams::default()
                },
                &verify::Progress::default(),
            )
        };
        let (asking, not) = (run(true), run(false));
        for r in [&asking, &not] {
            assert_eq!(
                (r.safety_violations, r.deadlocks),
                (0, 0),
                "{rel}: {:?}",
                r.counterexample
            );
        }
        assert_eq!(asking.instances, not.instances, "{rel}");
        assert!(
            asking.states_explored > not.states_explored,
            "{rel}: asking explored {} states, crossings alone {}",
            asking.states_explored,
            not.states_explored
        );
    }
}

#[test]
fn t_junction_every_instance_and_interleaving_is_safe_and_deadlock_free() {
    for robots in 2..=4 {
        exhaustive_clean("tests/maps/t_junction.toml", robots);
    }
}

#[test]
fn dead_end_with_pockets_every_instance_and_interleaving_is_safe_and_deadlock_free() {
    for robots in 2..=4 {
        exhaustive_clean("tests/maps/dead_end.toml", robots);
    }
}

#[test]
fn two_lane_corridor_every_instance_and_interleaving_is_safe_and_deadlock_free() {
    for robots in 2..=3 {
        exhaustive_clean("tests/maps/two_lane.toml", robots);
    }
}

#[test]
fn two_lane_corridor_four_robots() {
    let r = exhaustive_clean("tests/maps/two_lane.toml", 4);
    // The lanes must really be shared by robots in opposite directions in some instance.
    assert!(r.states_explored > r.instances * 5);
    assert!(
        r.shared_states > 0,
        "no robot ever followed another down a lane"
    );
}

/// Junctions split into a south and a north half (as on S2–S4 and xl): every
/// start/goal combination, every interleaving, safe and deadlock-free.
#[test]
fn split_junctions_every_instance_and_interleaving_is_safe_and_deadlock_free() {
    for robots in 2..=3 {
        exhaustive_clean("tests/maps/split_junction.toml", robots);
    }
}

/// Two robots crossing junction J1 of S3 in opposite directions, one eastbound and one
/// westbound, hold one half each at the same time (the state is accepted and safe, which it
/// could not be with the junction one area), and every interleaving of their whole runs is
/// safe and ends with both home.
#[test]
fn robots_crossing_a_split_junction_the_opposite_ways_hold_one_half_each() {
    let map = load("scenarios/s3.toml");
    let id = |n: &str| map.area_by_name(n).unwrap_or_else(|| panic!("no area {n}"));
    let inst = instance::check(&map, &[id("N0"), id("N3")], &[id("N2"), id("N1")], 20_000)
        .expect("feasible");
    let names = |i: usize| -> Vec<&str> {
        inst.routes[i]
            .iter()
            .map(|&a| map.area(a).name.as_str())
            .collect()
    };
    assert_eq!(
        names(0),
        [
            "N0", "J0n", "J0s", "C01e", "J1s", "C12e", "J2s", "J2n", "N2"
        ]
    );
    assert_eq!(names(1), ["N3", "J3n", "C23w", "J2n", "C12w", "J1n", "N1"]);
    let ctx = claimnav_coordinator::Ctx::new(&map, inst.routes.clone(), ClaimParams::default());
    // Robot 0 in C01e holding J1s and C12e; robot 1 in C12w holding J1n.
    let both = claimnav_coordinator::Claims::restore(&ctx, &[3, 4], &[5, 5])
        .expect("the halves are held apart");
    assert_eq!(both.safety_violation(&ctx), None);
    assert!(both.held(&ctx, 0).contains(&id("J1s")) && both.held(&ctx, 1).contains(&id("J1n")));
    let out = verify::explore(&ctx);
    assert_eq!(out.violation, None);
}

/// Same-direction following on a single lane: robots that go the same way may hold one cell
/// at once, a robot going the other way never meets one inside a cell, and nobody deadlocks,
/// for every start/goal combination and every interleaving; with sharing off nothing is shared.
#[test]
fn single_lane_with_following_every_instance_and_interleaving_is_safe_and_deadlock_free() {
    for robots in 2..=3 {
        let r = exhaustive_clean("tests/maps/single_lane.toml", robots);
        if robots == 3 {
            assert!(r.shared_states > 0, "sharing was never exercised");
        }
    }
    nothing_shared_with_sharing_off("tests/maps/single_lane.toml", 3);
}

#[test]
fn scenario_maps_random_interleavings_are_safe_and_deadlock_free() {
    for (rel, robots) in [
        ("scenarios/s1.toml", 3),
        ("scenarios/s2.toml", 6),
        ("scenarios/s3.toml", 9),
        ("scenarios/s4.toml", 12),
        ("scenarios/xl.toml", 30),
    ] {
        let map = load(rel);
        let r = verify::verify_random(
            &map,
            &instance::candidate_areas(&map),
            robots,
            150,
            42,
            ClaimParams::default(),
            &verify::Progress::default(),
        );
        assert!(r.complete && r.planned == 150, "{rel}");
        assert_eq!(r.instances, 150, "{rel}");
        assert_eq!(
            (r.safety_violations, r.deadlocks),
            (0, 0),
            "{rel}: {:?}",
            r.counterexample
        );
    }
}

/// Areas with room for several robots: robots merge into the two cells of the corridor that
/// are two robots wide and gather in the hall for three, never more in one area than it has
/// room for, never two in one passing it head-on, and nobody deadlocks, for every start/goal
/// combination and every interleaving; with sharing off every area is held by one robot at a
/// time again.
#[test]
fn areas_with_room_for_several_every_instance_and_interleaving_is_safe_and_deadlock_free() {
    for robots in 2..=4 {
        let r = exhaustive_clean("tests/maps/capacity.toml", robots);
        assert!(
            r.shared_states > 0,
            "{robots} robots: no area was ever shared"
        );
    }
    nothing_shared_with_sharing_off("tests/maps/capacity.toml", 3);
}
