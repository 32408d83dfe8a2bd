//! The nominal trajectory the QP is linearised around: the unicycle model, the reference
//! path, the previous solution shifted (or a pure-pursuit guess), and turning in place.

#[allow(clippy::wildcard_imports)]
use super::*;

pub(super) fn f(x: &[f64; 4], u: &[f64; 2], dt: f64) -> [f64; 4] {
    [
        x[0] + dt * x[3] * x[2].cos(),
        x[1] + dt * x[3] * x[2].sin(),
        x[2] + dt * u[1],
        x[3] + dt * u[0],
    ]
}

/// Arc length of the projection of `p` onto the polyline, and the polyline's length.
pub(super) fn project_on_path(path: &[Vec2], p: Vec2) -> (f64, f64) {
    let (mut best, mut best_s, mut acc) = (f64::INFINITY, 0.0, 0.0);
    for w in path.windows(2) {
        let (a, b) = (w[0], w[1]);
        let d = b - a;
        let len = d.norm();
        let t = if len > 1e-12 {
            ((p - a).dot(d) / (len * len)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = a + d.scale(t);
        let dist = q.distance(p);
        if dist < best {
            best = dist;
            best_s = acc + t * len;
        }
        acc += len;
    }
    (best_s, acc)
}

pub(super) fn point_at(path: &[Vec2], s: f64) -> Vec2 {
    let mut acc = 0.0;
    for w in path.windows(2) {
        let len = w[0].distance(w[1]);
        if s <= acc + len && len > 1e-12 {
            return w[0] + (w[1] - w[0]).scale((s - acc) / len);
        }
        acc += len;
    }
    path.last().copied().unwrap_or_default()
}

/// Turn in place towards the path when stopped and facing far away from it.
pub(super) fn align_first(
    pr: &MpcParams,
    mem: &mut Memory,
    input: &MpcInput<'_>,
) -> Option<MpcOutput> {
    let x = input.state;
    if x[3] > 0.05 {
        return None;
    }
    let p = Vec2::new(x[0], x[1]);
    let (s, length) = project_on_path(input.path, p);
    if length - s < 0.05 {
        return None; // at the end of the path: nothing to face
    }
    let d = point_at(input.path, (s + 0.3).min(length)) - p;
    if d.norm() < 0.05 {
        return None;
    }
    let err = wrap_angle(d.y.atan2(d.x) - x[2]);
    if err.abs() <= pr.align_first_rad {
        return None;
    }
    mem.reset();
    let omega = (2.0 * err).clamp(-pr.omega_max_radps, pr.omega_max_radps);
    mem.last_u = [0.0, omega];
    Some(MpcOutput {
        status: MpcStatus::Solved,
        v_mps: 0.0,
        omega_radps: omega,
        predicted: vec![x],
        solve_time_s: 0.0,
        subproblems: 0,
        detail: StepDetail::AlignInPlace,
    })
}

/// Inputs of a pure-pursuit rollout along the path: turn towards a point 0.4 m ahead,
/// accelerate only when roughly facing it.
pub(super) fn pursuit_guess(pr: &MpcParams, n: usize, input: &MpcInput<'_>) -> Vec<[f64; 2]> {
    let mut x = input.state;
    let (_, length) = project_on_path(input.path, Vec2::new(x[0], x[1]));
    (0..n)
        .map(|_| {
            let p = Vec2::new(x[0], x[1]);
            let (s, _) = project_on_path(input.path, p);
            let target = point_at(input.path, (s + 0.4).min(length));
            let d = target - p;
            let err = if d.norm() < 1e-6 {
                0.0
            } else {
                wrap_angle(d.y.atan2(d.x) - x[2])
            };
            let omega = (2.0 * err).clamp(-pr.omega_max_radps, pr.omega_max_radps);
            let v_goal = if err.abs() < 0.6 {
                0.5 * pr.v_max_mps
            } else {
                0.0
            };
            let a = ((v_goal - x[3]) / pr.dt_s).clamp(-pr.a_max_mps2, pr.a_max_mps2);
            let u = [a, omega];
            x = f(&x, &u, pr.dt_s);
            x[3] = x[3].max(0.0);
            u
        })
        .collect()
}

pub(super) fn rollout(pr: &MpcParams, state: [f64; 4], us: &[[f64; 2]]) -> Vec<[f64; 4]> {
    let mut xs = vec![state];
    for u in us {
        let Some(last) = xs.last() else { break };
        let mut nx = f(last, u, pr.dt_s);
        nx[3] = nx[3].max(0.0);
        xs.push(nx);
    }
    xs
}

/// The nominal trajectory: previous inputs shifted by one step, rolled out from the measured
/// state. A (nearly) stationary nominal makes the linearisation blind to turning (∂p/∂θ = 0 at
/// v = 0): a robot facing a corner would stand still for ever; it is seeded with a pursuit
/// rollout that turns towards the path first.
pub(super) fn nominal(
    pr: &MpcParams,
    n: usize,
    mem: &Memory,
    input: &MpcInput<'_>,
) -> (Vec<[f64; 2]>, Vec<[f64; 4]>) {
    let mut us: Vec<[f64; 2]> = (0..n)
        .map(|k| {
            mem.u_prev
                .get(k + 1)
                .or(mem.u_prev.last())
                .copied()
                .unwrap_or([0.0; 2])
        })
        .collect();
    let mut xs = rollout(pr, input.state, &us);
    if xs.iter().all(|x| x[3] < 0.05) {
        us = pursuit_guess(pr, n, input);
        xs = rollout(pr, input.state, &us);
    }
    (us, xs)
}
