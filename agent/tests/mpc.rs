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

/// One 50 Hz tick of the unicycle `x` = [x, y, θ, v]: the base follows the commanded speed
/// under a 0.5 m/s² acceleration limit and turns at the commanded rate.
fn base_tick(x: &mut [f64; 4], v_cmd: f64, w_cmd: f64) {
    const DT_S: f64 = 0.02;
    x[3] += (v_cmd - x[3]).clamp(-0.5 * DT_S, 0.5 * DT_S);
    x[2] += w_cmd * DT_S;
    x[0] += x[3] * x[2].cos() * DT_S;
    x[1] += x[3] * x[2].sin() * DT_S;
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
    let mut mpc = Mpc::new(params).unwrap();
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
            let out = mpc
                .step(&MpcInput {
                    state: x,
                    path,
                    speed_limit_mps: limits,
                    walls: &walls,
                    leaders: &[],
                })
                .unwrap();
            r.statuses.push(out.status);
            r.solve_times_s.push(out.solve_time_s);
            (v_cmd, w_cmd) = (out.v_mps, out.omega_radps);
        }
        base_tick(&mut x, v_cmd, w_cmd);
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
    let mut mpc = Mpc::new(MpcParams::default()).unwrap();
    let out = mpc
        .step(&MpcInput {
            state: [0.4, 0.05, 0.0, 0.3],
            path: &path,
            speed_limit_mps: &[0.5],
            walls: &walls,
            leaders: &[],
        })
        .unwrap();
    assert_eq!(out.status, MpcStatus::Infeasible);
    assert!(
        out.v_mps < 0.3 && out.omega_radps == 0.0,
        "brakes, does not turn: {out:?}"
    );
}

/// A robot brakes towards the closed exit of its corridor (the exit is a wall), then the next
/// area is granted and it drives on. Its warm start, shifted from the braking plan, has
/// passed through the bottom wall of the next area; the half-plane for such a stage must face
/// back to the free side, else the plan pulls the robot into that wall until it is pinned there
/// (seen on S4, seed 3, before the fix).
#[test]
fn a_warm_start_through_a_wall_does_not_pin_the_robot_to_it() {
    let seg = |a: (f64, f64), b: (f64, f64)| Wall::Segment([v(a.0, a.1), v(b.0, b.1)]);
    // The corridor x 1.6..3.6, y 0..0.8, its east end closed.
    let corridor = vec![
        seg((1.6, 0.0), (3.6, 0.0)),
        seg((3.6, 0.0), (3.6, 0.8)),
        seg((3.6, 0.8), (1.6, 0.8)),
        seg((1.6, 0.8), (1.6, 0.0)),
    ];
    // Granted: the junction x 3.6..5.2, y 0..1.6 and the lane on to x = 7.2.
    let open = vec![
        seg((1.6, 0.0), (3.6, 0.0)),
        seg((3.6, 0.8), (1.6, 0.8)),
        seg((1.6, 0.8), (1.6, 0.0)),
        seg((3.6, 0.0), (5.2, 0.0)),
        seg((5.2, 0.8), (5.2, 1.6)),
        seg((5.2, 1.6), (3.6, 1.6)),
        seg((3.6, 1.6), (3.6, 0.8)),
        seg((5.2, 0.0), (7.2, 0.0)),
        seg((7.2, 0.0), (7.2, 0.8)),
        seg((7.2, 0.8), (5.2, 0.8)),
    ];
    let mut mpc = Mpc::new(MpcParams::default()).unwrap();
    let mut x = [3.15, 0.42, -0.1, 0.32];
    let mut min_y = f64::INFINITY;
    for step in 0..20 {
        let closed = step < 3;
        let mut path = vec![v(x[0], x[1])];
        if closed {
            path.push(v(3.36, 0.4));
        } else {
            if x[0] < 3.6 {
                path.push(v(3.6, 0.4));
            }
            path.extend([v(5.2, 0.4), v(6.96, 0.4)]);
        }
        let out = mpc
            .step(&MpcInput {
                state: x,
                path: &path,
                speed_limit_mps: &[0.5],
                walls: if closed { &corridor } else { &open },
                leaders: &[],
            })
            .unwrap();
        assert_eq!(out.status, MpcStatus::Solved, "step {step}");
        // Exact unicycle over one control period.
        for _ in 0..10 {
            x = [
                x[0] + 0.02 * out.v_mps * x[2].cos(),
                x[1] + 0.02 * out.v_mps * x[2].sin(),
                x[2] + 0.02 * out.omega_radps,
                out.v_mps,
            ];
            min_y = min_y.min(x[1]);
        }
        if closed {
            assert!(x[0] <= 3.6 - 0.15, "step {step}: through the closed exit");
        }
    }
    assert!(
        min_y >= 0.25,
        "turned towards the bottom wall: y down to {min_y:.3}"
    );
    assert!(x[0] > 4.5, "did not drive on: stopped at x = {:.3}", x[0]);
}

/// Two robots swap ends of an open 4 m × 2 m hall, nearly head-on. Planned jointly (the `joint`
/// baseline's controller), they keep their discs apart and pass each other; planned alone,
/// the same start runs them into each other.
#[test]
fn a_joint_group_keeps_robots_apart_where_lone_plans_collide() {
    use claimnav_agent::GroupMpc;
    let seg = |a: (f64, f64), b: (f64, f64)| Wall::Segment([v(a.0, a.1), v(b.0, b.1)]);
    let hall = vec![
        seg((0.0, 0.0), (4.0, 0.0)),
        seg((4.0, 0.0), (4.0, 2.0)),
        seg((4.0, 2.0), (0.0, 2.0)),
        seg((0.0, 2.0), (0.0, 0.0)),
    ];
    let goals = [v(3.5, 0.97), v(0.5, 1.03)];
    let simulate = |joint: bool| -> (f64, [[f64; 4]; 2]) {
        let params = MpcParams::default();
        let mut mpcs = [Mpc::new(params).unwrap(), Mpc::new(params).unwrap()];
        let mut group = GroupMpc::new(params).unwrap();
        let mut x = [
            [0.5, 0.97, 0.0, 0.0],
            [3.5, 1.03, std::f64::consts::PI, 0.0],
        ];
        let mut min_gap = f64::INFINITY;
        for _ in 0..150 {
            let paths: Vec<Vec<Vec2>> = (0..2)
                .map(|r| vec![v(x[r][0], x[r][1]), goals[r]])
                .collect();
            let inputs: Vec<MpcInput<'_>> = (0..2)
                .map(|r| MpcInput {
                    state: x[r],
                    path: &paths[r],
                    speed_limit_mps: &[0.5],
                    walls: &hall,
                    leaders: &[],
                })
                .collect();
            let outs = if joint {
                let [a, b] = &mut mpcs;
                group.step(&mut [a, b], &inputs).unwrap()
            } else {
                mpcs.iter_mut()
                    .zip(&inputs)
                    .map(|(m, i)| m.step(i).unwrap())
                    .collect()
            };
            for _ in 0..10 {
                for r in 0..2 {
                    let (vc, wc) = (outs[r].v_mps, outs[r].omega_radps);
                    let s = x[r];
                    x[r] = [
                        s[0] + 0.02 * vc * s[2].cos(),
                        s[1] + 0.02 * vc * s[2].sin(),
                        s[2] + 0.02 * wc,
                        vc,
                    ];
                }
                min_gap = min_gap.min((x[0][0] - x[1][0]).hypot(x[0][1] - x[1][1]));
            }
        }
        (min_gap, x)
    };
    let r = MpcParams::default().r_hard_m;
    let (gap, x) = simulate(true);
    assert!(
        gap >= 2.0 * r - 0.01,
        "joint: discs {gap:.3} m apart at the closest"
    );
    for (i, g) in goals.iter().enumerate() {
        let d = (x[i][0] - g.x).hypot(x[i][1] - g.y);
        assert!(d < 0.2, "joint: robot {i} ended {d:.2} m from its goal");
    }
    let (gap_alone, _) = simulate(false);
    assert!(
        gap_alone < 2.0 * r,
        "alone: discs never met ({gap_alone:.3} m)"
    );
}

/// Settings the solver would refuse are an error when the controller is made, never a silent
/// fall back to the solver's defaults or a stream of "infeasible" steps.
#[test]
fn settings_the_solver_refuses_are_an_error_at_construction() {
    for cap in [f64::NAN, 0.0, -1.0] {
        let params = MpcParams {
            time_cap_s: cap,
            ..MpcParams::default()
        };
        let err = Mpc::new(params).unwrap_err();
        assert!(
            matches!(err, claimnav_agent::MpcError::Settings(_)),
            "cap {cap}: {err}"
        );
        assert!(err.to_string().contains("time_cap_s"), "{err}");
        assert!(claimnav_agent::GroupMpc::new(params).is_err());
    }
}

/// A robot waiting at the end of what it holds (an interface it may not cross yet: a wall)
/// asks the same every step once it stands: it is answered without a solve, keeps off the wall,
/// and the moment the interface opens (its walls and path change) it solves again and drives on.
#[test]
fn a_robot_at_rest_before_a_closed_interface_is_answered_without_a_solve_and_goes_on_when_it_opens()
{
    use claimnav_agent::StepDetail;
    let corridor = l_corridor();
    let interface = Wall::Segment([v(1.5, 0.0), v(1.5, 0.8)]);
    let closed: Vec<Wall> = corridor.iter().cloned().chain([interface]).collect();
    let to_interface = [v(0.4, 0.4), v(1.5, 0.4)];
    let to_goal = [v(0.4, 0.4), v(2.6, 0.4)];
    let mut mpc = Mpc::new(MpcParams::default()).unwrap();
    let mut x = [0.4, 0.4, 0.0, 0.0];
    let (mut v_cmd, mut w_cmd) = (0.0, 0.0);
    let mut details = Vec::new();
    let mut min_gap_m = f64::INFINITY;
    let opens_at = 600; // ticks of 20 ms: the grant comes at 12 s
    let mut reached = None;
    for tick in 0..1500 {
        let open = tick >= opens_at;
        if tick % 10 == 0 {
            let (walls, path) = if open {
                (&corridor, &to_goal[..])
            } else {
                (&closed, &to_interface[..])
            };
            let out = mpc
                .step(&MpcInput {
                    state: x,
                    path,
                    speed_limit_mps: &[0.5],
                    walls,
                    leaders: &[],
                })
                .unwrap();
            assert_eq!(out.status, MpcStatus::Solved, "tick {tick}");
            details.push((tick, out.detail));
            (v_cmd, w_cmd) = (out.v_mps, out.omega_radps);
        }
        base_tick(&mut x, v_cmd, w_cmd);
        if !open {
            min_gap_m = min_gap_m.min(1.5 - x[0]);
        }
        if reached.is_none() && v(x[0], x[1]).distance(v(2.6, 0.4)) < 0.1 && x[3] < 0.05 {
            reached = Some(tick);
        }
    }
    assert!(
        min_gap_m >= 0.15 - 0.01,
        "touched the interface: {min_gap_m} m"
    );
    let waiting: Vec<_> = details.iter().filter(|(t, _)| *t < opens_at).collect();
    let at_rest = waiting
        .iter()
        .filter(|(_, d)| *d == StepDetail::AtRest)
        .count();
    // It drives ~1 m at up to 0.5 m/s and brakes: standing after ~5 s of the 12.
    assert!(
        at_rest >= waiting.len() / 3,
        "{at_rest} of {} waiting steps answered at rest: {details:?}",
        waiting.len()
    );
    // Once it answers at rest it stays at rest until the interface opens.
    let first = waiting
        .iter()
        .position(|(_, d)| *d == StepDetail::AtRest)
        .unwrap();
    assert!(
        waiting[first..]
            .iter()
            .all(|(_, d)| *d == StepDetail::AtRest),
        "{details:?}"
    );
    let opened = details.iter().find(|(t, _)| *t == opens_at).unwrap();
    assert!(matches!(opened.1, StepDetail::Qp(_)), "{opened:?}");
    let reached = reached.expect("goal reached once the interface opened");
    assert!(reached > opens_at, "{reached}");
}
