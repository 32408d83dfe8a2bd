//! One claim update (a robot crosses an interface, Algorithm 1 runs over the whole fleet) for
//! 12, 100 and 1000 robots on synthetic warehouse grids. Run: `cargo bench -p claimnav-coordinator`.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test/bench code: a failed setup should panic

use claimnav_coordinator::{ClaimParams, Claims, Ctx, instance, update};
use claimnav_map::{SemanticMap, synth};
use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};

/// A feasible instance of `n` robots on a warehouse grid with about four stations per robot.
fn setup(n: usize, seed: u64) -> (SemanticMap, instance::Instance) {
    let blocks = ((n as f64).sqrt().ceil() as usize).max(2);
    let side = 3 * blocks + 1;
    let map = synth::warehouse(side, side).expect("synthetic map is valid");
    let candidates = map.stations();
    let mut rng = fastrand::Rng::with_seed(seed);
    for _ in 0..100 {
        let (s, g) = instance::draw(&candidates, n, &mut rng).expect("enough stations");
        if let Ok(inst) = instance::check(&map, &s, &g, 20_000) {
            return (map, inst);
        }
    }
    panic!("no feasible instance of {n} robots drawn (seed {seed})");
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("claim_update");
    for n in [12usize, 100, 1000] {
        let (map, inst) = setup(n, 1);
        let ctx = Ctx::new(&map, inst.routes.clone(), ClaimParams::default());
        let mut claims = Claims::new(&ctx);
        update(&ctx, &mut claims);
        // Advance the fleet a little so the measured update starts mid-run.
        let mut rng = fastrand::Rng::with_seed(2);
        for _ in 0..n / 2 {
            let movable: Vec<usize> = (0..n).filter(|&i| claims.can_move(i)).collect();
            if movable.is_empty() {
                break;
            }
            let i = movable[rng.usize(..movable.len())];
            claims.cross(&ctx, i).expect("movable robot crosses");
            update(&ctx, &mut claims);
        }
        let mover = (0..n)
            .find(|&i| claims.can_move(i))
            .expect("someone can move");
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter_batched(
                || claims.clone(),
                |mut c| {
                    c.cross(&ctx, mover).expect("crossing is allowed");
                    update(&ctx, &mut c)
                },
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
