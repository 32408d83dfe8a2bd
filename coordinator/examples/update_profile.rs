//! Prints how much work claim updates do on a large synthetic fleet (schedule checks per
//! update, groups), to see where the claim-update time goes. `cargo run --release -p
//! claimnav-coordinator --example update_profile -- 1000`

#![allow(clippy::unwrap_used, clippy::expect_used)] // test/bench code: a failed setup should panic
use claimnav_coordinator::{ClaimParams, Claims, Ctx, instance, update};
use claimnav_map::synth;

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(1000);
    let blocks = ((n as f64).sqrt().ceil() as usize).max(2);
    let map = synth::warehouse(3 * blocks + 1, 3 * blocks + 1).expect("valid map");
    let mut rng = fastrand::Rng::with_seed(1);
    let inst = loop {
        let (s, g) = instance::draw(&map.stations(), n, &mut rng).expect("enough stations");
        if let Ok(i) = instance::check(&map, &s, &g, 20_000) {
            break i;
        }
    };
    let ctx = Ctx::new(&map, inst.routes.clone(), ClaimParams::default());
    let mut c = Claims::new(&ctx);
    let (mut checks, mut updates, mut largest, mut moves) = (0, 0, 0, 0);
    let t0 = std::time::Instant::now();
    let r = update(&ctx, &mut c);
    checks += r.schedule_checks;
    updates += 1;
    while !c.all_done(&ctx) {
        let movable: Vec<usize> = (0..n).filter(|&i| c.can_move(i)).collect();
        let Some(&i) = movable.get(rng.usize(..movable.len().max(1))) else {
            println!("deadlock after {moves} moves");
            break;
        };
        c.cross(&ctx, i).expect("movable");
        moves += 1;
        let r = update(&ctx, &mut c);
        checks += r.schedule_checks;
        largest = largest.max(r.largest_group());
        updates += 1;
    }
    let dt = t0.elapsed().as_secs_f64();
    println!(
        "{n} robots: {updates} updates, {moves} moves, {:.1} schedule checks/update, largest group {largest}, {:.3} ms/update",
        checks as f64 / updates as f64,
        dt * 1e3 / updates as f64
    );
}
