//! The QP's data for one control step: each robot's dynamics, limits, walls and path
//! tracking, and the robot–robot rows of a group.

#[allow(clippy::wildcard_imports)]
use super::*;

/// Speed limit of stage `k` in `1..=N`, m/s.
pub(super) fn stage_limit(pr: &MpcParams, input: &MpcInput<'_>, k: usize) -> f64 {
    let lim = input
        .speed_limit_mps
        .get(k - 1)
        .or(input.speed_limit_mps.last())
        .copied()
        .unwrap_or(pr.v_max_mps);
    lim.min(pr.v_max_mps).max(0.0)
}

/// Appends robot `rb`'s block (dynamics rows, then its inequality rows) linearised around its
/// nominal `xs` (states `0..=N`) and `us` (inputs `0..N`), and its linear cost.
#[allow(clippy::too_many_arguments)]
pub(super) fn assemble_robot(
    pr: &MpcParams,
    l: &Layout,
    rb: usize,
    input: &MpcInput<'_>,
    walls: &[WallShape],
    keep: usize,
    xs: &[[f64; 4]],
    us: &[[f64; 2]],
    last_u: [f64; 2],
    prob: &mut Problem,
) {
    let dt = pr.dt_s;
    let Problem { a_trip, b, q } = prob;
    let first_row = b.len();
    let mut row = first_row;
    // x_0 = measured state.
    for i in 0..NX {
        a_trip.push((row, l.x(rb, 0, i), 1.0));
        b.push(input.state[i]);
        row += 1;
    }
    // x_{k+1} − A_k x_k − B_k u_k = c_k.
    for k in 0..l.n {
        let (x, u) = (&xs[k], &us[k]);
        let (st, ct) = (x[2].sin(), x[2].cos());
        let fx = f(x, u, dt);
        // A_k = I + dt·J: rows px, py depend on θ and v; θ on ω; v on a.
        let jx = [
            [1.0, 0.0, -dt * x[3] * st, dt * ct],
            [0.0, 1.0, dt * x[3] * ct, dt * st],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let ju = [[0.0, 0.0], [0.0, 0.0], [0.0, dt], [dt, 0.0]];
        for i in 0..NX {
            a_trip.push((row, l.x(rb, k + 1, i), 1.0));
            let mut c = fx[i];
            for j in 0..NX {
                c -= jx[i][j] * x[j];
            }
            for j in 0..NU {
                c -= ju[i][j] * u[j];
            }
            // Fixed pattern: px/py rows carry px|py, θ, v; θ row carries θ, ω; v row v, a.
            let cols: &[usize] = match i {
                0 => &[0, 2, 3],
                1 => &[1, 2, 3],
                2 => &[2],
                _ => &[3],
            };
            for &j in cols {
                a_trip.push((row, l.x(rb, k, j), -jx[i][j]));
            }
            match i {
                2 => a_trip.push((row, l.u(rb, k, 1), -ju[i][1])),
                3 => a_trip.push((row, l.u(rb, k, 0), -ju[i][0])),
                _ => {}
            }
            b.push(c);
            row += 1;
        }
    }
    debug_assert_eq!(row - first_row, l.n_eq());
    // Bounds: 0 ≤ v_k ≤ limit, |a_k| ≤ a_max, |ω_k| ≤ ω_max, s_k ≥ 0.
    for k in 1..=l.n {
        a_trip.push((row, l.x(rb, k, 3), 1.0));
        b.push(stage_limit(pr, input, k));
        row += 1;
        a_trip.push((row, l.x(rb, k, 3), -1.0));
        b.push(0.0);
        row += 1;
    }
    for k in 0..l.n {
        for (j, bound) in [(0, pr.a_max_mps2), (1, pr.omega_max_radps)] {
            a_trip.push((row, l.u(rb, k, j), 1.0));
            b.push(bound);
            row += 1;
            a_trip.push((row, l.u(rb, k, j), -1.0));
            b.push(bound);
            row += 1;
        }
    }
    for k in 1..=l.n {
        a_trip.push((row, l.s(rb, k), -1.0));
        b.push(0.0);
        row += 1;
    }
    // Walls: the `m` nearest per stage, as half-planes through the closest point. The measured
    // position is on the free side of every wall; a nominal that has passed through a segment
    // since (an odd number of times) is on its wrong side.
    let mut tunnelled = vec![false; walls.len()];
    for (k, xk) in xs.iter().enumerate().take(l.n + 1).skip(1) {
        let p = Vec2::new(xk[0], xk[1]);
        let prev = Vec2::new(xs[k - 1][0], xs[k - 1][1]);
        for (w, wall) in walls.iter().enumerate() {
            if let WallShape::Segment(_, [a, b]) = wall
                && move_crosses_segment(prev, p, *a, *b)
            {
                tunnelled[w] = !tunnelled[w];
            }
        }
        // The first `keep` (leaders) always, nearest first; then the nearest of the rest.
        let planes = |range: std::ops::Range<usize>| {
            let mut v: Vec<(f64, Vec2, Vec2)> = walls[range.clone()]
                .iter()
                .zip(&tunnelled[range])
                .filter_map(|(w, &t)| w.halfplane(p, t))
                .collect();
            v.sort_by(|a, b| a.0.total_cmp(&b.0));
            v
        };
        let mut near = planes(0..keep.min(walls.len()));
        near.extend(planes(keep.min(walls.len())..walls.len()));
        for slot in 0..l.m {
            let (nx, ny, rhs_hard, rhs_soft) = match near.get(slot) {
                Some(&(_, c, n)) => {
                    let nc = n.dot(c);
                    (n.x, n.y, -(nc + pr.r_hard_m), -(nc + pr.r_soft_m))
                }
                None => (0.0, 0.0, 1.0, 1.0),
            };
            // The hard radius binds only the first stages: see `MpcParams::hard_stages`.
            if k <= l.hard {
                a_trip.push((row, l.x(rb, k, 0), -nx));
                a_trip.push((row, l.x(rb, k, 1), -ny));
                b.push(rhs_hard);
                row += 1;
            }
            a_trip.push((row, l.x(rb, k, 0), -nx));
            a_trip.push((row, l.x(rb, k, 1), -ny));
            a_trip.push((row, l.s(rb, k), -1.0));
            b.push(rhs_soft);
            row += 1;
        }
    }
    debug_assert_eq!(row - first_row, l.n_eq() + l.n_ineq());
    // Linear cost: position targets along the path, speed targets, slack, input rate at 0.
    let here = Vec2::new(input.state[0], input.state[1]);
    let (s0, length) = project_on_path(input.path, here);
    let mut s = s0;
    for k in 1..=l.n {
        let lim = stage_limit(pr, input, k);
        let remaining = (length - s).max(0.0);
        // Slow down to stop at the end of the path.
        let v_ref = lim.min((2.0 * 0.8 * pr.a_max_mps2 * remaining).sqrt());
        s = (s + v_ref * dt).min(length);
        let target = point_at(input.path, s);
        let w = if k == l.n {
            pr.w_terminal
        } else {
            pr.w_position
        };
        q[l.x(rb, k, 0)] = -2.0 * w * target.x;
        q[l.x(rb, k, 1)] = -2.0 * w * target.y;
        q[l.x(rb, k, 3)] = -2.0 * pr.w_speed * v_ref;
        q[l.s(rb, k)] = pr.w_slack;
    }
    q[l.u(rb, 0, 0)] = -2.0 * pr.w_accel_rate * last_u[0];
    q[l.u(rb, 0, 1)] = -2.0 * pr.w_turn_rate * last_u[1];
}

/// Robot–robot rows of every pair at every stage, linearised around the nominal positions:
/// `n·(p_a − p_b) ≥ 2r` with `n` the unit vector from `b`'s nominal position to `a`'s (a
/// conservative half-plane of the disc-disc constraint). The hard radius binds the first
/// `hard_stages` stages; the soft radius, slackened by both robots' slacks, every stage.
pub(super) fn assemble_pairs(pr: &MpcParams, l: &Layout, xs: &[Vec<[f64; 4]>], prob: &mut Problem) {
    let Problem { a_trip, b, .. } = prob;
    let mut row = b.len();
    for ra in 0..l.robots {
        for rb in ra + 1..l.robots {
            let stages = xs[ra].iter().zip(&xs[rb]).enumerate().take(l.n + 1).skip(1);
            for (k, (pa, pb)) in stages {
                let d = Vec2::new(pa[0] - pb[0], pa[1] - pb[1]);
                let len = d.norm();
                let n = if len > 1e-9 {
                    d.scale(1.0 / len)
                } else {
                    Vec2::new(1.0, 0.0)
                };
                let hard = (k <= l.hard).then_some((pr.r_hard_m, 0.0));
                for (radius, slack) in hard.into_iter().chain([(pr.r_soft_m, -1.0)]) {
                    a_trip.push((row, l.x(ra, k, 0), -n.x));
                    a_trip.push((row, l.x(ra, k, 1), -n.y));
                    a_trip.push((row, l.x(rb, k, 0), n.x));
                    a_trip.push((row, l.x(rb, k, 1), n.y));
                    if slack != 0.0 {
                        a_trip.push((row, l.s(ra, k), slack));
                        a_trip.push((row, l.s(rb, k), slack));
                    }
                    b.push(-2.0 * radius);
                    row += 1;
                }
            }
        }
    }
}
