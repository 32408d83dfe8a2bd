//! The MPC in closed loop with an exact unicycle (integrated at 50 Hz, commands at 5 Hz) in an
//! L-shaped corridor: it reaches the goal, keeps its disc off every wall, respects the bounds;
//! an impossible start is an outcome, not a crash.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code

use claimnav_agent::{Mpc, MpcInput, MpcParams, MpcStatus, Wall};
use claimnav_map::Vec2;
use claimnav_map::geometry::distance_to_segment;

fn v(x: f64, y: f64) -> Vec2 {
    Vec2::new(x, y)
}

/// A 0.8 m wide corridor east from x = 0 to 3, then north to y = 3.
fn l_corridor() -> Vec<Wall> {
    let seg = |a: Vec2, b: Vec2| Wall::Segment([a, b]);
    vec![
        seg(v(0.0, 0.0), v(3.0, 0.0)),
        seg(v(3.0, 0.0), v(3.0, 3.0)),
        seg(v(0.0, 0.8), v(2.2, 0.8)),
        seg(v(2.2, 0.8), v(2.2, 3.0)),
        seg(v(0.0, 0.0), v(0.0, 0.8)),
        seg(v(2.2, 3.0), v(3.0, 3.0)),
    ]
}

struct Run {
    reached_s: Option<f64>,
    min_clearance_m: f64,
    max_v: f64,
    max_w: f64,
    statuses: Vec<MpcStatus>,
    solve_times_s: Vec<f64>,
}

fn run(params: MpcParams, start: [f64; 4], path: &[Vec2], limits: &[f64], seconds: f64) -> Run {
    let walls = l_corridor();
    let mut mpc = Mpc::new(params);
    let mut x = start;
    let goal = *path.last().unwrap();
    let mut r = Run {
        reached_s: None,
        min_clearance_m: f64::INFINITY,
        max_v: 0.0,
        max_w: 0.0,
        statuses: vec![],
        solve_times_s: vec![],
    };
    let (mut v_cmd, mut w_cmd) = (0.0, 0.0);
    for tick in 0..(seconds / 0.02) as usize {
        if tick % 10 == 0 {
            let out = mpc.step(&MpcInput {
                state: x,
                path,
                speed_limit_mps: limits,
                walls: &walls,
            });
            r.statuses.push(out.status);
            r.solve_times_s.push(out.solve_time_s);
            (v_cmd, w_cmd) = (out.v_mps, out.omega_radps);
        }
        // The base follows the commanded speed under the acceleration limit.
        let dv = (v_cmd - x[3]).clamp(-0.5 * 0.02, 0.5 * 0.02);
        x[3] += dv;
        x[2] += w_cmd * 0.02;
        x[0] += x[3] * x[2].cos() * 0.02;
        x[1] += x[3] * x[2].sin() * 0.02;
        r.max_v = r.max_v.max(x[3]);
        r.max_w = r.max_w.max(w_cmd.abs());
        let p = v(x[0], x[1]);
        for w in &walls {
            if let Wall::Segment([a, b]) = w {
                r.min_clearance_m = r.min_clearance_m.min(distance_to_segment(p, *a, *b));
            }
        }
        if r.reached_s.is_none() && p.distance(goal) < 0.1 && x[3] < 0.05 {
            r.reached_s = Some(tick as f64 * 0.02);
        }
    }
    r
}

#[test]
fn the_robot_drives_round_the_corner_to_the_goal_without_touching_a_wall() {
    let path = [v(0.4, 0.4), v(2.6, 0.4), v(2.6, 2.6)];
    let r = run(
        MpcParams::default(),
        [0.4, 0.4, 0.0, 0.0],
        &path,
        &[0.5],
        30.0,
    );
    assert!(
        r.statuses.iter().all(|s| *s == MpcStatus::Solved),
        "{:?}",
        r.statuses
    );
    let mut sorted = r.solve_times_s.clone();
    sorted.sort_by(f64::total_cmp);
    eprintln!(
        "reached {:?} s, clearance {:.3} m, max v {:.3}, max ω {:.3}, {} solves, median {:.2} ms, max {:.2} ms",
        r.reached_s,
        r.min_clearance_m,
        r.max_v,
        r.max_w,
        sorted.len(),
        sorted[sorted.len() / 2] * 1e3,
        sorted[sorted.len() - 1] * 1e3
    );
    let t = r.reached_s.expect("goal reached");
    // 4.4 m at ≤ 0.5 m/s with a 90° turn: no faster than 8.8 s, and not dawdling.
    assert!(t > 8.8 && t < 20.0, "reached after {t} s");
    assert!(
        r.min_clearance_m >= 0.15 - 0.01,
        "disc touched a wall: clearance {}",
        r.min_clearance_m
    );
    assert!(
        r.max_v <= 0.5 + 1e-6 && r.max_w <= 0.5 + 1e-6,
        "bounds: v {} ω {}",
        r.max_v,
        r.max_w
    );
    let mut times = r.solve_times_s.clone();
    times.sort_by(f64::total_cmp);
    assert!(
        times[times.len() / 2] < 0.15,
        "median solve time within the cap"
    );
}

#[test]
fn the_area_speed_limit_is_kept() {
    let path = [v(0.4, 0.4), v(2.6, 0.4)];
    let r = run(
        MpcParams::default(),
        [0.4, 0.4, 0.0, 0.0],
        &path,
        &[0.2],
        15.0,
    );
    assert!(r.reached_s.is_some());
    assert!(r.max_v <= 0.2 + 1e-3, "max speed {}", r.max_v);
}

#[test]
fn a_start_inside_the_robot_radius_of_a_wall_is_an_infeasible_outcome_with_a_stop() {
    let walls = l_corridor();
    let path = [v(0.4, 0.05), v(2.6, 0.05)];
    let mut mpc = Mpc::new(MpcParams::default());
    let out = mpc.step(&MpcInput {
        state: [0.4, 0.05, 0.0, 0.3],
        path: &path,
        speed_limit_mps: &[0.5],
        walls: &walls,
    });
    assert_eq!(out.status, MpcStatus::Infeasible);
    assert!(
        out.v_mps < 0.3 && out.omega_radps == 0.0,
        "brakes, does not turn: {out:?}"
    );
}
