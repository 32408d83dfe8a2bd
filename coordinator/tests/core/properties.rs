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
    let n = table.len();
    let start = vec![0usize; n];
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
}
