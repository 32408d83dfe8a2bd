//! Instances on which Algorithm 1 as printed (our reading, `PolicyVariant::Paper`) deadlocks,
//! found by the verifier, and which the claimnav policy completes for every interleaving.

use claimnav_coordinator::policy::CrossError;
use claimnav_coordinator::verify::{ViolationKind, explore};
use claimnav_coordinator::{ClaimParams, Claims, Ctx, PolicyVariant, Rejection, instance, update};
use claimnav_map::SemanticMap;

use crate::load;

fn names(map: &SemanticMap, v: &[&str]) -> Vec<claimnav_map::AreaId> {
    v.iter()
        .map(|n| map.area_by_name(n).unwrap_or_else(|| panic!("no area {n}")))
        .collect()
}

fn both_policies(
    map: &SemanticMap,
    starts: &[&str],
    goals: &[&str],
) -> (Option<ViolationKind>, Option<ViolationKind>) {
    let inst = instance::check(map, &names(map, starts), &names(map, goals), 20_000)
        .expect("instance is feasible");
    let run = |variant| {
        let ctx = Ctx::new(
            map,
            inst.routes.clone(),
            ClaimParams {
                variant,
                ..Default::default()
            },
        );
        explore(&ctx).violation.map(|v| v.0)
    };
    (run(PolicyVariant::Paper), run(PolicyVariant::Claimnav))
}

/// Two robots whose goal lanes lie on each other's route: every area ahead meets the other's
/// conflict set, so `k_free` is past the end, `T` covers the whole route and neither robot claims
/// anything. The claimnav fallback finds the step that keeps a schedule.
#[test]
fn paper_deadlocks_when_every_area_ahead_is_an_in_conflict_goal_approach() {
    let map = load("tests/maps/two_lane.toml");
    let (paper, ours) = both_policies(&map, &["EN", "WN"], &["S0e", "S0w"]);
    assert_eq!(paper, Some(ViolationKind::Deadlock));
    assert_eq!(ours, None);
}

/// Six robots in the S2 warehouse (found by `claimnav verify --scenario s2 --robots 6
/// --instances 2000 --seed 7 --policy paper`, on the map with split junctions): partial
/// `k_nblock` claims into the two-lane corridor set up a cycle of waits between the robots
/// crossing between the first two junctions that no pairwise head-on test sees.
#[test]
fn paper_deadlocks_on_a_six_robot_warehouse_instance() {
    let map = load("scenarios/s2.toml");
    let (paper, ours) = both_policies(
        &map,
        &["P1", "N1", "N2", "A03", "N3", "N0"],
        &["A03", "N0", "A23", "P1", "P3", "N1"],
    );
    assert_eq!(paper, Some(ViolationKind::Deadlock));
    assert_eq!(ours, None);
}

#[test]
fn the_feasibility_check_names_why_it_rejects() {
    let map = load("tests/maps/t_junction.toml");
    let check =
        |s: &[&str], g: &[&str]| instance::check(&map, &names(&map, s), &names(&map, g), 20_000);
    assert!(matches!(
        check(&["W1", "W1"], &["E1", "E2"]),
        Err(Rejection::SharedStart { a: 0, b: 1, .. })
    ));
    assert!(matches!(
        check(&["W1", "W2"], &["E1", "E1"]),
        Err(Rejection::SharedGoal { .. })
    ));
    assert!(matches!(
        check(&["W1"], &["J"]),
        Err(Rejection::GoalNoWait { robot: 0, .. })
    ));
    // A head-on swap through a single-lane corridor has no schedule at all.
    assert_eq!(
        check(&["W1", "E1"], &["E1", "W1"]),
        Err(Rejection::NoSchedule)
    );
    // Crossing paths are feasible when an order exists: robot 1 turns south before robot 0 passes.
    assert!(check(&["W1", "E1"], &["E2", "S2"]).is_ok());
}

/// On the T-junction map, robot 0 from W2 turns south through J to S2 while robot 1 comes from
/// E2 through J to W1.
fn crossing_the_t(map: &SemanticMap) -> instance::Instance {
    instance::check(
        map,
        &names(map, &["W2", "E2"]),
        &names(map, &["S2", "W1"]),
        20_000,
    )
    .expect("feasible")
}

#[test]
fn a_robot_cannot_cross_into_an_area_it_does_not_hold() {
    let map = load("tests/maps/t_junction.toml");
    let inst = instance::check(
        &map,
        &names(&map, &["W2", "E2"]),
        &names(&map, &["E1", "W1"]),
        20_000,
    );
    // W2→E1 and E2→W1 swap through J with no side arm used: infeasible, rejected.
    assert_eq!(inst, Err(Rejection::NoSchedule));
    let inst = crossing_the_t(&map);
    let ctx = Ctx::new(&map, inst.routes.clone(), ClaimParams::default());
    let mut c = Claims::new(&ctx);
    // Before the first update nobody holds more than its start area.
    assert_eq!(c.cross(&ctx, 0), Err(CrossError::NotHeld(0)));
    assert_eq!(c.cross(&ctx, 7), Err(CrossError::UnknownRobot(7)));
    update(&ctx, &mut c);
    let j = map.area_by_name("J").expect("junction");
    let w1 = map.area_by_name("W1").expect("W1");
    let holding_j =
        |c: &Claims| -> Vec<usize> { (0..2).filter(|&i| c.held(&ctx, i).contains(&j)).collect() };
    // Robot 0 claims only to the nearest place to wait that keeps a schedule (W1), so it
    // cannot yet cross into the junction.
    assert_eq!(c.held(&ctx, 0).last(), Some(&w1));
    assert_eq!(holding_j(&c), Vec::<usize>::new());
    assert_eq!(c.cross(&ctx, 0), Ok(()));
    assert_eq!(c.cross(&ctx, 0), Err(CrossError::NotHeld(0)));
    update(&ctx, &mut c);
    assert_eq!(
        holding_j(&c),
        vec![0],
        "robot 0 claims through the junction to S1, robot 1 waits short of it"
    );
    assert!(
        c.can_move(1),
        "robot 1 may still advance into E1, which robot 0 never needs"
    );
    assert!(c.safety_violation(&ctx).is_none());
}

/// With the paper's `T` and head-on filters (`--claim-ahead far`'s), robot 0 may not wait in
/// W1, which robot 1 comes into from the junction robot 0 goes to next: it claims through the
/// junction at once. Without them (the default) the schedule check lets it wait in W1 (the
/// test above). Either way every interleaving is safe and ends.
#[test]
fn the_trap_filters_refuse_a_waiting_place_the_schedule_check_allows() {
    let map = load("tests/maps/t_junction.toml");
    let inst = crossing_the_t(&map);
    let j = map.area_by_name("J").expect("junction");
    for trap_filters in [true, false] {
        let params = ClaimParams {
            trap_filters,
            ..ClaimParams::default()
        };
        let ctx = Ctx::new(&map, inst.routes.clone(), params);
        let mut c = Claims::new(&ctx);
        update(&ctx, &mut c);
        assert_eq!(
            c.held(&ctx, 0).contains(&j),
            trap_filters,
            "trap_filters {trap_filters}: robot 0 holds {:?}",
            c.held(&ctx, 0)
        );
        assert_eq!(
            explore(&ctx).violation.map(|v| v.0),
            None,
            "trap_filters {trap_filters}"
        );
    }
}

/// The independent safety check accepts exactly the shares the policy may grant: a robot
/// following another that is in the cell and holds past it, the same way; not two robots
/// passing a cell head-on, nor a follower behind a leader that does not hold its next cell,
/// nor any share with sharing off.
#[test]
fn only_same_direction_following_may_share_a_cell() {
    let map = load("tests/maps/single_lane.toml");
    let route = |v: &[&str]| names(&map, v);
    let east = route(&["W", "L0", "L1", "L2", "L3", "E"]);
    let ctx = |routes: Vec<Vec<claimnav_map::AreaId>>, sharing| {
        Ctx::new(
            &map,
            routes,
            ClaimParams {
                sharing,
                ..Default::default()
            },
        )
    };
    // Robot 0 in L2 holding L3; robot 1 in L1 holding L2 behind it: a legal share.
    let same = ctx(vec![east.clone(), east.clone()], true);
    let c = Claims::restore(&same, &[3, 2], &[4, 3]).expect("a follower behind its leader");
    assert_eq!(c.shared_areas(), 1);
    assert_eq!(c.leaders(&same, 1), vec![0]);
    assert!(c.leaders(&same, 0).is_empty());
    // Restored with the follower first in robot order: who follows whom is still the rule's.
    let swapped = ctx(vec![east.clone(), east.clone()], true);
    let c = Claims::restore(&swapped, &[2, 3], &[3, 4]).expect("the same share, robots swapped");
    assert_eq!(c.leaders(&swapped, 0), vec![1], "robot 0 is behind robot 1");
    assert!(c.leaders(&swapped, 1).is_empty());
    // The leader does not hold past the cell: the follower could be stuck behind it.
    assert!(Claims::restore(&same, &[3, 2], &[3, 3]).is_err());
    // With sharing off, no share at all.
    let off = ctx(vec![east.clone(), east.clone()], false);
    assert!(Claims::restore(&off, &[3, 2], &[4, 3]).is_err());
    // Head-on: robot 1 comes west from L3 into L2 while robot 0 is in L2 going east.
    let west = route(&["E", "L3", "L2", "L1", "L0", "W"]);
    let head_on = ctx(vec![east, west], true);
    assert!(Claims::restore(&head_on, &[3, 1], &[4, 2]).is_err());
}

/// Progress on S3 does not rest on the schedule search's budget: with a budget of one state
/// (every search that needs a second state gives up) the policy still completes every
/// interleaving drawn, and no search of the policy's comes back undecided, as with the default
/// budget. (On these maps the free-move closure decides every search at its first step.) A
/// long-waiting robot's request (`ask_when_waiting`) is optional, as a partial claim is: with
/// a budget of one it may run out and be refused, so the one-state runs are without requests;
/// with the default budget, requests on, none runs out either.
#[test]
fn progress_on_s3_does_not_rest_on_the_search_budget() {
    let map = load("scenarios/s3.toml");
    let stations = map.stations();
    let mut verified = 0;
    for seed in 1..60u64 {
        let mut rng = fastrand::Rng::with_seed(seed);
        let Some((s, g)) = instance::draw(&stations, 9, &mut rng) else {
            continue;
        };
        let Ok(inst) = instance::check(&map, &s, &g, 20_000) else {
            continue;
        };
        for budget in [1, ClaimParams::default().budget_states] {
            let params = ClaimParams {
                budget_states: budget,
                partial_budget_states: budget.min(64),
                ask_when_waiting: budget > 1,
                ..Default::default()
            };
            let ctx = Ctx::new(&map, inst.routes.clone(), params);
            let out =
                claimnav_coordinator::verify::random_run(&ctx, &mut fastrand::Rng::with_seed(seed));
            assert_eq!(out.violation, None, "seed {seed}, budget {budget}");
            assert_eq!(out.undecided, 0, "seed {seed}, budget {budget}");
        }
        verified += 1;
    }
    assert!(verified >= 20, "only {verified} feasible instances");
}
