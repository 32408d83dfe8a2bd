//! One 50 Hz tick of the simulator (every robot's base integrated, every contact found) for 12,
//! 30, 100 and 300 robots, all on one generated warehouse large enough for 300, robots driving
//! at the centres of its lanes, junctions and docks. Run: `cargo bench -p claimnav-sim`.

#![allow(clippy::unwrap_used, clippy::expect_used)] // bench code: a failed setup should panic

use claimnav_map::SemanticMap;
use claimnav_map::generate::Warehouse;
use claimnav_sim::{Command, Pose2, SimParams, World};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

/// `n` start poses spread evenly over the map's areas that have no sub-areas.
fn starts(map: &SemanticMap, n: usize) -> Vec<Pose2> {
    let leaves: Vec<_> = map.areas.iter().filter(|a| a.children.is_empty()).collect();
    assert!(leaves.len() >= n, "map too small for {n} robots");
    (0..n)
        .map(|k| {
            let a = leaves[k * leaves.len() / n];
            Pose2::new(a.centroid.x, a.centroid.y, 0.3 * k as f64)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let text = Warehouse {
        aisles: 24,
        aisle_length_m: 6.4,
        stations_per_aisle_end: 3,
        two_lane: false,
    }
    .toml()
    .unwrap();
    let map = SemanticMap::from_toml_str(&text, "generated").unwrap();
    let mut group = c.benchmark_group("sim_tick");
    for n in [12usize, 30, 100, 300] {
        let mut world = World::new(&map, &starts(&map, n), SimParams::default());
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                // A fresh command for every robot each tick keeps the watchdog from stopping
                // them (a 5 Hz controller sends one every tenth tick; the cost is the same).
                let t = world.time_s();
                for i in 0..n {
                    let cmd = Command {
                        v_mps: 0.05,
                        omega_radps: if i % 2 == 0 { 0.2 } else { -0.2 },
                        stamp_s: t,
                    };
                    world.command(i, cmd).unwrap();
                }
                world.step()
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
