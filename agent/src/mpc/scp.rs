//! Sequential convex programming: the Clarabel solver kept between steps and updated in
//! place, the cost, and the loop that linearises, solves and relinearises within the time cap.

#[allow(clippy::wildcard_imports)]
use super::*;

/// What a robot's controller keeps between steps.
#[derive(Debug, Clone)]
pub(super) struct Memory {
    /// Previous solution's inputs (warm start of the nominal), `u_0..u_{N-1}`.
    pub(super) u_prev: Vec<[f64; 2]>,
    /// The last command's acceleration and turn rate (for the rate penalty at stage 0).
    pub(super) last_u: [f64; 2],
}

impl Memory {
    pub(super) fn new(horizon: usize) -> Self {
        Self {
            u_prev: vec![[0.0; 2]; horizon],
            last_u: [0.0; 2],
        }
    }

    pub(super) fn reset(&mut self) {
        self.u_prev.iter_mut().for_each(|u| *u = [0.0; 2]);
        self.last_u = [0.0; 2];
    }
}

/// One Clarabel solver for a fixed layout: built on first use, its data updated afterwards.
pub(super) struct Qp {
    pub(super) layout: Layout,
    pub(super) settings: DefaultSettings<f64>,
    pub(super) p: CscMatrix<f64>,
    pub(super) solver: Option<DefaultSolver<f64>>,
    pub(super) a_pattern: Option<Pattern>,
}

impl Qp {
    pub(super) fn new(params: &MpcParams, robots: usize) -> Result<Self, MpcError> {
        let layout = Layout {
            n: params.horizon.max(1),
            m: params.walls_per_stage,
            robots,
            hard: params.hard_stages.min(params.horizon.max(1)),
        };
        Ok(Self {
            layout,
            settings: settings(params.time_cap_s)?,
            p: cost_matrix(params, &layout),
            solver: None,
            a_pattern: None,
        })
    }

    /// Solves with the solver's time limit set to `time_limit_s`.
    /// A solver Clarabel refuses to build (bad data or dimensions) is an error, not a solve.
    pub(super) fn solve(
        &mut self,
        prob: &Problem,
        time_limit_s: f64,
    ) -> Result<(SolverStatus, Vec<f64>, f64), MpcError> {
        let n_rows = prob.b.len();
        let mut limited = self.settings.clone();
        limited.time_limit = time_limit_s;
        let reuse = match (&mut self.solver, &self.a_pattern) {
            (Some(solver), Some(pat)) => {
                let vals = pat.values(&prob.a_trip);
                solver.update_settings(limited.clone()).is_ok()
                    && solver.update_A(&vals).is_ok()
                    && solver.update_b(&prob.b).is_ok()
                    && solver.update_q(&prob.q).is_ok()
            }
            _ => false,
        };
        if !reuse {
            let pat = Pattern::new(self.layout.n_vars(), &prob.a_trip);
            let a = pat.matrix(n_rows, &prob.a_trip);
            self.solver =
                DefaultSolver::new(&self.p, &prob.q, &a, &prob.b, &self.layout.cones(), limited)
                    .map(Some)
                    .map_err(|e| MpcError::Setup(format!("{e:?}")))?;
            self.a_pattern = Some(pat);
        }
        let Some(solver) = self.solver.as_mut() else {
            return Err(MpcError::Setup("no solver after setup".into()));
        };
        solver.solve();
        Ok((
            solver.solution.status,
            solver.solution.x.clone(),
            solver.solution.solve_time,
        ))
    }
}

/// The solver's settings; ones Clarabel refuses (a time cap that is not a positive number)
/// are an error, never a silent fall back to its defaults.
pub(super) fn settings(time_cap_s: f64) -> Result<DefaultSettings<f64>, MpcError> {
    if !(time_cap_s.is_finite() && time_cap_s > 0.0) {
        return Err(MpcError::Settings(format!(
            "time_cap_s must be a positive number of seconds, not {time_cap_s}"
        )));
    }
    // Tolerances 1e-5 and no iterative refinement: the largest speed-ups in our prototype.
    // Presolve off and structural zeros kept, as data updates require.
    DefaultSettingsBuilder::default()
        .verbose(false)
        .time_limit(time_cap_s)
        .tol_gap_abs(1e-5)
        .tol_gap_rel(1e-5)
        .tol_feas(1e-5)
        .iterative_refinement_enable(false)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .build()
        .map_err(|e| MpcError::Settings(e.to_string()))
}

pub(super) fn cost_matrix(pr: &MpcParams, l: &Layout) -> CscMatrix<f64> {
    let mut entries: std::collections::BTreeMap<(usize, usize), f64> =
        std::collections::BTreeMap::new();
    let mut add =
        |r: usize, c: usize, v: f64| *entries.entry((r.min(c), r.max(c))).or_insert(0.0) += v;
    for rb in 0..l.robots {
        for k in 1..=l.n {
            let w = if k == l.n {
                pr.w_terminal
            } else {
                pr.w_position
            };
            add(l.x(rb, k, 0), l.x(rb, k, 0), 2.0 * w);
            add(l.x(rb, k, 1), l.x(rb, k, 1), 2.0 * w);
            add(l.x(rb, k, 3), l.x(rb, k, 3), 2.0 * pr.w_speed);
        }
        for k in 0..l.n {
            let (ua, uw) = (l.u(rb, k, 0), l.u(rb, k, 1));
            add(ua, ua, 2.0 * (pr.w_accel + pr.w_accel_rate));
            add(uw, uw, 2.0 * (pr.w_turn + pr.w_turn_rate));
            if k > 0 {
                let (pa, pw) = (l.u(rb, k - 1, 0), l.u(rb, k - 1, 1));
                add(pa, pa, 2.0 * pr.w_accel_rate);
                add(pw, pw, 2.0 * pr.w_turn_rate);
                add(pa, ua, -2.0 * pr.w_accel_rate);
                add(pw, uw, -2.0 * pr.w_turn_rate);
            }
        }
    }
    // Every variable gets a diagonal entry (slacks and heading at zero weight) so the pattern
    // is complete.
    for v in 0..l.n_vars() {
        add(v, v, 0.0);
    }
    let trip: Vec<(usize, usize, f64)> = entries.into_iter().map(|((r, c), v)| (r, c, v)).collect();
    Pattern::new(l.n_vars(), &trip).matrix(l.n_vars(), &trip)
}

/// A braking stop along the current heading, no turning: the outcome of a failed solve.
pub(super) fn brake(
    pr: &MpcParams,
    input: &MpcInput<'_>,
    solve_time_s: f64,
    detail: StepDetail,
) -> MpcOutput {
    MpcOutput {
        status: MpcStatus::Infeasible,
        v_mps: (input.state[3] - pr.a_max_mps2 * pr.dt_s).max(0.0),
        omega_radps: 0.0,
        predicted: vec![input.state],
        solve_time_s,
        subproblems: 0,
        detail,
    }
}

/// Sequential convex programming over the robots of `qp`'s layout (one robot, or a group):
/// `inputs[r]` and `mems[r]` belong to block `r`.
pub(super) fn solve(
    pr: &MpcParams,
    qp: &mut Qp,
    mems: &mut [&mut Memory],
    inputs: &[MpcInput<'_>],
) -> Result<Vec<MpcOutput>, MpcError> {
    let l = qp.layout;
    if mems.len() != l.robots || inputs.len() != l.robots {
        return Err(MpcError::Shape {
            robots: l.robots,
            memories: mems.len(),
            inputs: inputs.len(),
        });
    }
    // Each robot's leaders first (kept at every stage), then its walls.
    let (walls, keep): (Vec<Vec<WallShape>>, Vec<usize>) = inputs
        .iter()
        .map(|i| {
            let mut shapes: Vec<WallShape> = i.leaders.iter().filter_map(WallShape::new).collect();
            let keep = shapes.len();
            shapes.extend(i.walls.iter().filter_map(WallShape::new));
            (shapes, keep)
        })
        .unzip();
    let (mut us, mut xs): (Vec<_>, Vec<_>) = mems
        .iter()
        .zip(inputs)
        .map(|(m, i)| nominal(pr, l.n, m, i))
        .unzip();
    let mut total_time = 0.0;
    let mut status = MpcStatus::Solved;
    let mut last_status = SolverStatus::Unsolved;
    let mut subproblems = 0;
    for _ in 0..pr.iterations.max(1) {
        // The time cap bounds the whole step: a later subproblem gets what is left, and one
        // that runs out leaves the previous subproblem's solution in force.
        let remaining_s = pr.time_cap_s - total_time;
        if remaining_s <= 0.0 {
            if subproblems == 0 {
                status = MpcStatus::TimeCapped;
            }
            break;
        }
        subproblems += 1;
        let mut prob = Problem {
            a_trip: Vec::new(),
            b: Vec::new(),
            q: vec![0.0; l.n_vars()],
        };
        for r in 0..l.robots {
            assemble_robot(
                pr,
                &l,
                r,
                &inputs[r],
                &walls[r],
                keep[r],
                &xs[r],
                &us[r],
                mems[r].last_u,
                &mut prob,
            );
        }
        assemble_pairs(pr, &l, &xs, &mut prob);
        let (st, z, t) = qp.solve(&prob, remaining_s)?;
        total_time += t;
        last_status = st;
        match st {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let mut moved = 0.0f64;
                for r in 0..l.robots {
                    us[r] = (0..l.n)
                        .map(|k| [z[l.u(r, k, 0)], z[l.u(r, k, 1)]])
                        .collect();
                    let new_xs: Vec<[f64; 4]> = (0..=l.n)
                        .map(|k| {
                            [
                                z[l.x(r, k, 0)],
                                z[l.x(r, k, 1)],
                                z[l.x(r, k, 2)],
                                z[l.x(r, k, 3)],
                            ]
                        })
                        .collect();
                    // Heading error counted at a lever of 0.2 m (a point on the robot's rim).
                    for (a, b) in new_xs.iter().zip(&xs[r]) {
                        let d = (a[0] - b[0]).hypot(a[1] - b[1]) + 0.2 * (a[2] - b[2]).abs();
                        moved = moved.max(d);
                    }
                    xs[r] = new_xs;
                }
                if moved < pr.scp_tol_m {
                    break;
                }
            }
            SolverStatus::MaxTime => {
                if subproblems == 1 {
                    status = MpcStatus::TimeCapped;
                }
                break;
            }
            _ => {
                status = MpcStatus::Infeasible;
                break;
            }
        }
    }
    let detail = StepDetail::Qp(last_status);
    Ok((0..l.robots)
        .map(|r| {
            if status != MpcStatus::Solved {
                mems[r].reset();
                return MpcOutput {
                    status,
                    predicted: std::mem::take(&mut xs[r]),
                    subproblems,
                    ..brake(pr, &inputs[r], total_time, detail)
                };
            }
            mems[r].u_prev = us[r].clone();
            mems[r].last_u = us[r][0];
            MpcOutput {
                status,
                v_mps: xs[r][1][3].clamp(0.0, pr.v_max_mps),
                omega_radps: us[r][0][1].clamp(-pr.omega_max_radps, pr.omega_max_radps),
                predicted: std::mem::take(&mut xs[r]),
                solve_time_s: total_time,
                subproblems,
                detail,
            }
        })
        .collect())
}
