//! Properties over random grid maps and random robots: safety after every claim update, no
//! deadlock on feasible instances, and the pruned schedule search agreeing with brute force.

use std::collections::{HashSet, VecDeque};

use claimnav_coordinator::fleet::RouteTable;
use claimnav_coordinator::verify::{explore, random_run};
use claimnav_coordinator::{
    ClaimParams, Claims, Ctx, Feasibility, instance, schedule_exists, update,
};
use claimnav_map::{SemanticMap, synth};
use proptest::prelude::*;

/// A random connected grid map of up to 4×4 cells, every cell a candidate start/goal: row 0 is
/// full and column `c` rises to height `1 + (mask >> 2c) & 3` (so every cell hangs off row 0).
fn grid_map(cols: usize, rows: usize, mask: u16) -> Option<SemanticMap> {
    let height = |c: usize| 1 + ((mask >> (2 * c)) & 3) as usize;
    synth::grid(cols, rows, |c, r| r < height(c), |_, _| false)
}

/// Brute force: breadth-first over every joint position, no pruning.
fn brute_force_feasible(map: &SemanticMap, table: &RouteTable) -> bool {
    brute_force_feasible_from(map, table, &vec![0; table.len()])
}

/// [`brute_force_feasible`] from the route indices `start`.
fn brute_force_feasible_from(map: &SemanticMap, table: &RouteTable, start: &[usize]) -> bool {
    let n = table.len();
    let start = start.to_vec();
    let mut seen = HashSet::from([start.clone()]);
    let mut queue = VecDeque::from([start]);
    while let Some(s) = queue.pop_front() {
        if (0..n).all(|j| s[j] == table.last(j)) {
            return true;
        }
        for j in 0..n {
            if s[j] == table.last(j) {
                continue;
            }
            let next = table.route(j)[s[j] + 1];
            if (0..n).any(|l| l != j && map.conflicts(next, table.route(l)[s[l]])) {
                continue;
            }
            let mut t = s.clone();
            t[j] += 1;
            if seen.insert(t.clone()) {
                queue.push_back(t);
            }
        }
    }
    false
}

thread_local! {
    /// The maps the mid-route property draws from (loaded once per test thread).
    static MAPS: std::rc::Rc<Vec<SemanticMap>> = std::rc::Rc::new(
        ["tests/maps/t_junction.toml", "tests/maps/dead_end.toml", "tests/maps/two_lane.toml",
         "tests/maps/single_lane.toml", "tests/maps/split_junction.toml", "scenarios/s2.toml",
         "scenarios/s3.toml", "scenarios/s4.toml"]
            .map(crate::load)
            .into(),
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, max_global_rejects: 100_000, ..ProptestConfig::default() })]

    /// After every claim update of a random interleaving no area is held by two robots, and a
    /// feasible instance never deadlocks.
    #[test]
    fn claims_stay_exclusive_and_runs_complete(cols in 2usize..=4, rows in 2usize..=4, mask in any::<u16>(), robots in 2usize..=4, seed in any::<u64>()) {
        let map = grid_map(cols, rows, mask);
        prop_assume!(map.is_some());
        let map = map.unwrap();
        let mut rng = fastrand::Rng::with_seed(seed);
        let cands = instance::wait_areas(&map);
        let drawn = instance::draw(&cands, robots, &mut rng);
        prop_assume!(drawn.is_some());
        let (s, g) = drawn.unwrap();
        let inst = instance::check(&map, &s, &g, 20_000);
        prop_assume!(inst.is_ok());
        let ctx = Ctx::new(&map, inst.unwrap().routes, ClaimParams::default());
        // One random interleaving, checked step by step here (independently of the verifier).
        let mut c = Claims::new(&ctx);
        update(&ctx, &mut c);
        loop {
            prop_assert!(c.safety_violation(&ctx).is_none(), "double claim");
            if c.all_done(&ctx) { break; }
            let movable: Vec<usize> = (0..robots).filter(|&i| c.can_move(i)).collect();
            prop_assert!(!movable.is_empty(), "deadlock");
            let i = movable[rng.usize(..movable.len())];
            prop_assert!(c.cross(&ctx, i).is_ok());
            update(&ctx, &mut c);
        }
        // And every interleaving.
        prop_assert_eq!(explore(&ctx).violation, None);
        prop_assert_eq!(random_run(&ctx, &mut rng).violation, None);
    }

    /// The schedule search with its free-move pruning decides exactly what brute force decides.
    #[test]
    fn pruned_schedule_search_agrees_with_brute_force(cols in 2usize..=4, rows in 2usize..=4, mask in any::<u16>(), robots in 2usize..=4, seed in any::<u64>()) {
        let map = grid_map(cols, rows, mask);
        prop_assume!(map.is_some());
        let map = map.unwrap();
        let mut rng = fastrand::Rng::with_seed(seed);
        let drawn = instance::draw(&instance::wait_areas(&map), robots, &mut rng);
        prop_assume!(drawn.is_some());
        let (s, g) = drawn.unwrap();
        let routes: Vec<_> = s.iter().zip(&g).map(|(a, b)| map.route(*a, *b).map(|r| r.areas)).collect::<Result<_, _>>().unwrap();
        let table = RouteTable::new(&map, routes);
        let pruned = schedule_exists(&map, &table, &vec![0; robots], 1_000_000);
        prop_assert_ne!(pruned, Feasibility::Unknown);
        prop_assert_eq!(pruned == Feasibility::Feasible, brute_force_feasible(&map, &table));
    }

    /// The same from robots part-way along their routes (where the coordinator asks: from what
    /// each robot holds), on the scenario and test maps with up to five robots: the walks, the
    /// refuted states and the pairs decide exactly what brute force decides, with the small
    /// budget of partial claims and the large one.
    #[test]
    fn schedule_search_from_mid_route_agrees_with_brute_force(which in 0usize..8, robots in 2usize..=5, seed in any::<u64>(), budget in prop::sample::select(vec![8usize, 20_000, 1_000_000])) {
        let map = &MAPS.with(|m| m.clone())[which];
        let mut rng = fastrand::Rng::with_seed(seed);
        let drawn = instance::draw(&instance::wait_areas(map), robots, &mut rng);
        prop_assume!(drawn.is_some());
        let (s, g) = drawn.unwrap();
        let routes: Vec<_> = s.iter().zip(&g).map(|(a, b)| map.route(*a, *b).map(|r| r.areas)).collect::<Result<_, _>>().unwrap();
        let table = RouteTable::new(map, routes);
        // Each robot somewhere on its route, no two in conflicting areas.
        let mut pos: Vec<usize> = Vec::new();
        for j in 0..robots {
            let free: Vec<usize> = (0..=table.last(j))
                .filter(|&k| (0..j).all(|l| !map.conflicts(table.route(j)[k], table.route(l)[pos[l]])))
                .collect();
            prop_assume!(!free.is_empty());
            pos.push(free[rng.usize(..free.len())]);
        }
        let truth = brute_force_feasible_from(map, &table, &pos);
        match schedule_exists(map, &table, &pos, budget) {
            Feasibility::Feasible => prop_assert!(truth, "feasible, brute force says not: {pos:?}"),
            Feasibility::Infeasible => prop_assert!(!truth, "infeasible, brute force found one: {pos:?}"),
            Feasibility::Unknown => prop_assert!(budget < 1_000_000, "undecided with a large budget"),
        }
    }
}
