//! The single-robot MPC (paper, "MPC Formulation", Table I), solved by sequential convex
//! programming on Clarabel.
//!
//! State `x = [x, y, θ, v]`, input `u = [a, ω]`, unicycle dynamics with step `ΔT`, horizon `N`.
//! Each control step linearises the dynamics around a nominal trajectory (the previous solution
//! shifted by one step and rolled out from the measured state) and replaces every wall by a
//! separating half-plane through the wall's point closest to the nominal position of each stage:
//! `n·p_k ≥ n·c + r_hard` (hard) and `n·p_k ≥ n·c + r_soft − s_k`, `s_k ≥ 0` with an L1 penalty
//! (soft). The cost tracks points along the reference path (active interfaces to the exit of the
//! last held area, or the goal) at the predicted area's speed limit, and penalises inputs and
//! input rates. The QP has a fixed sparsity pattern, so one Clarabel solver is built once and its
//! data updated each step.
//!
//! An infeasible or time-capped solve is an [`MpcStatus`], not an error: the returned command is
//! then a braking stop along the current heading.

use claimnav_map::Vec2;
use claimnav_map::geometry::{move_crosses_segment, wrap_angle};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use parry2d_f64::math::{Pose, Vector};
use parry2d_f64::query::PointQuery;
use parry2d_f64::shape::{ConvexPolygon, Segment};
use serde::Serialize;

const NX: usize = 4;
const NU: usize = 2;

/// MPC parameters; defaults are the paper's Table I.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MpcParams {
    pub dt_s: f64,
    pub horizon: usize,
    pub v_max_mps: f64,
    pub a_max_mps2: f64,
    pub omega_max_radps: f64,
    /// Robot radius, hard constraint, m.
    pub r_hard_m: f64,
    /// Enlarged radius, soft constraint, m.
    pub r_soft_m: f64,
    /// Nearest walls kept per stage.
    pub walls_per_stage: usize,
    /// Stages `1..=hard_stages` keep the robot radius as a hard constraint; later stages carry
    /// it with the L1 slack. Around a convex corner the half-plane built for a late stage's
    /// nominal position can cut off the robot's current position, which makes the linearised
    /// problem infeasible although the robot is nowhere near a wall (seen on S4's pockets); the
    /// commands actually applied act on the first stages, which stay hard.
    pub hard_stages: usize,
    /// Most convex subproblems solved per control step.
    pub iterations: usize,
    /// Sequential convex programming stops early once a solution's predicted positions and
    /// headings stay this close to the trajectory it was linearised around (m, and rad per m):
    /// relinearising there would give nearly the same problem.
    pub scp_tol_m: f64,
    /// Cap on the solver time of a whole control step (all its subproblems), s: a step that
    /// reaches it before any subproblem is solved is [`MpcStatus::TimeCapped`].
    pub time_cap_s: f64,
    /// A (nearly) stopped robot whose heading is further than this from the path direction turns
    /// in place first, rad. Turning a disc in place touches nothing; it gets the robot out of the
    /// local minimum of facing a corner that the convexified problem cannot see past.
    pub align_first_rad: f64,
    pub w_position: f64,
    pub w_terminal: f64,
    pub w_speed: f64,
    pub w_accel: f64,
    pub w_turn: f64,
    pub w_accel_rate: f64,
    pub w_turn_rate: f64,
    /// L1 weight of the soft-radius slack (1e3 was too small in our prototype, 1e4 fine).
    pub w_slack: f64,
}

impl Default for MpcParams {
    fn default() -> Self {
        Self {
            dt_s: 0.2,
            horizon: 20,
            v_max_mps: 0.5,
            a_max_mps2: 0.5,
            omega_max_radps: 0.5,
            r_hard_m: 0.15,
            r_soft_m: 0.19,
            walls_per_stage: 4,
            hard_stages: 5,
            iterations: 2,
            scp_tol_m: 0.01,
            time_cap_s: 0.15,
            align_first_rad: 0.8,
            w_position: 1.0,
            w_terminal: 10.0,
            w_speed: 0.5,
            w_accel: 0.1,
            w_turn: 0.1,
            w_accel_rate: 0.5,
            w_turn_rate: 2.0,
            w_slack: 1e4,
        }
    }
}

/// A wall the robot's disc must not touch: a boundary, or an inactive interface.
#[derive(Debug, Clone, PartialEq)]
pub enum Wall {
    Segment([Vec2; 2]),
    /// Convex.
    Polygon(Vec<Vec2>),
}

/// One control step's data.
#[derive(Debug, Clone, Copy)]
pub struct MpcInput<'a> {
    /// Measured `[x_m, y_m, heading_rad, v_mps]`.
    pub state: [f64; 4],
    /// Reference path, from near the robot to its target (exit point or goal), metres.
    pub path: &'a [Vec2],
    /// Speed limit per stage `1..=N` (of the area predicted for it), m/s; a shorter slice
    /// repeats its last value.
    pub speed_limit_mps: &'a [f64],
    pub walls: &'a [Wall],
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MpcStatus {
    Solved,
    /// The QP was infeasible (or the solver failed): the command is a braking stop.
    Infeasible,
    /// The solver hit the time cap: the command is a braking stop.
    TimeCapped,
}

/// The result of one control step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MpcOutput {
    pub status: MpcStatus,
    /// Command for the base: speed, m/s, and turn rate, rad/s.
    pub v_mps: f64,
    pub omega_radps: f64,
    /// Predicted states `x_0..=x_N` (the nominal when not solved).
    pub predicted: Vec<[f64; 4]>,
    /// Solver time summed over the step's subproblems, s.
    pub solve_time_s: f64,
    /// Convex subproblems (QPs) solved in this step: 0 when the robot turned in place.
    pub subproblems: usize,
    /// Clarabel's status of the last subproblem (`Solved`, `PrimalInfeasible`, …).
    pub solver_status: String,
}

fn f(x: &[f64; 4], u: &[f64; 2], dt: f64) -> [f64; 4] {
    [
        x[0] + dt * x[3] * x[2].cos(),
        x[1] + dt * x[3] * x[2].sin(),
        x[2] + dt * u[1],
        x[3] + dt * u[0],
    ]
}

/// Variable and row layout of a QP over `robots` robots: one block per robot (states, inputs,
/// slacks), then the robot–robot rows. A single robot is the one-block case.
#[derive(Debug, Clone, Copy)]
struct Layout {
    n: usize,
    m: usize,
    robots: usize,
    /// Stages `1..=hard` carry the hard radius (and the soft one); later stages only the soft
    /// one: with the stage's slack on both, `r_soft > r_hard` makes the hard row redundant.
    hard: usize,
}

impl Layout {
    fn block(&self) -> usize {
        NX * (self.n + 1) + NU * self.n + self.n
    }
    fn x(&self, r: usize, k: usize, i: usize) -> usize {
        r * self.block() + NX * k + i
    }
    fn u(&self, r: usize, k: usize, j: usize) -> usize {
        r * self.block() + NX * (self.n + 1) + NU * k + j
    }
    /// Slack of stage `k` in `1..=n`.
    fn s(&self, r: usize, k: usize) -> usize {
        r * self.block() + NX * (self.n + 1) + NU * self.n + k - 1
    }
    fn n_vars(&self) -> usize {
        self.robots * self.block()
    }
    fn n_eq(&self) -> usize {
        NX * (self.n + 1)
    }
    /// Inequality rows of one robot's block: speed, input and slack bounds, walls.
    fn n_ineq(&self) -> usize {
        2 * self.n + 4 * self.n + self.n + self.m * (self.hard + self.n)
    }
    fn n_pairs(&self) -> usize {
        self.robots * self.robots.saturating_sub(1) / 2
    }
    /// Per robot its dynamics (zero cone) then its inequalities; the pair rows last.
    fn cones(&self) -> Vec<SupportedConeT<f64>> {
        let mut cones = Vec::with_capacity(2 * self.robots + 1);
        for _ in 0..self.robots {
            cones.push(SupportedConeT::ZeroConeT(self.n_eq()));
            cones.push(SupportedConeT::NonnegativeConeT(self.n_ineq()));
        }
        if self.n_pairs() > 0 {
            cones.push(SupportedConeT::NonnegativeConeT(
                (self.hard + self.n) * self.n_pairs(),
            ));
        }
        cones
    }
}

/// Triplets in a fixed order; converted to CSC once, values re-permuted on every update.
struct Pattern {
    perm: Vec<usize>,
    colptr: Vec<usize>,
    rowval: Vec<usize>,
}

impl Pattern {
    fn new(n_cols: usize, trip: &[(usize, usize, f64)]) -> Self {
        let mut perm: Vec<usize> = (0..trip.len()).collect();
        perm.sort_by_key(|&t| (trip[t].1, trip[t].0));
        let mut colptr = vec![0usize; n_cols + 1];
        for &(_, c, _) in trip {
            colptr[c + 1] += 1;
        }
        for c in 0..n_cols {
            colptr[c + 1] += colptr[c];
        }
        let rowval = perm.iter().map(|&t| trip[t].0).collect();
        Self {
            perm,
            colptr,
            rowval,
        }
    }
    fn values(&self, trip: &[(usize, usize, f64)]) -> Vec<f64> {
        self.perm.iter().map(|&t| trip[t].2).collect()
    }
    fn matrix(&self, n_rows: usize, trip: &[(usize, usize, f64)]) -> CscMatrix<f64> {
        CscMatrix::new(
            n_rows,
            self.colptr.len() - 1,
            self.colptr.clone(),
            self.rowval.clone(),
            self.values(trip),
        )
    }
}

struct Problem {
    a_trip: Vec<(usize, usize, f64)>,
    b: Vec<f64>,
    q: Vec<f64>,
}

/// What a robot's controller keeps between steps.
#[derive(Debug, Clone)]
struct Memory {
    /// Previous solution's inputs (warm start of the nominal), `u_0..u_{N-1}`.
    u_prev: Vec<[f64; 2]>,
    /// The last command's acceleration and turn rate (for the rate penalty at stage 0).
    last_u: [f64; 2],
}

impl Memory {
    fn new(horizon: usize) -> Self {
        Self {
            u_prev: vec![[0.0; 2]; horizon],
            last_u: [0.0; 2],
        }
    }

    fn reset(&mut self) {
        self.u_prev.iter_mut().for_each(|u| *u = [0.0; 2]);
        self.last_u = [0.0; 2];
    }
}

/// One Clarabel solver for a fixed layout: built on first use, its data updated afterwards.
struct Qp {
    layout: Layout,
    p: CscMatrix<f64>,
    solver: Option<DefaultSolver<f64>>,
    a_pattern: Option<Pattern>,
}

impl Qp {
    fn new(params: &MpcParams, robots: usize) -> Self {
        let layout = Layout {
            n: params.horizon.max(1),
            m: params.walls_per_stage,
            robots,
            hard: params.hard_stages.min(params.horizon.max(1)),
        };
        Self {
            layout,
            p: cost_matrix(params, &layout),
            solver: None,
            a_pattern: None,
        }
    }

    /// Solves with the solver's time limit set to `time_limit_s`.
    fn solve(&mut self, prob: &Problem, time_limit_s: f64) -> (SolverStatus, Vec<f64>, f64) {
        let n_rows = prob.b.len();
        let reuse = match (&mut self.solver, &self.a_pattern) {
            (Some(solver), Some(pat)) => {
                let vals = pat.values(&prob.a_trip);
                let mut limited = solver.settings().clone();
                limited.time_limit = time_limit_s;
                solver.update_settings(limited).is_ok()
                    && solver.update_A(&vals).is_ok()
                    && solver.update_b(&prob.b).is_ok()
                    && solver.update_q(&prob.q).is_ok()
            }
            _ => false,
        };
        if !reuse {
            let pat = Pattern::new(self.layout.n_vars(), &prob.a_trip);
            let a = pat.matrix(n_rows, &prob.a_trip);
            self.solver = DefaultSolver::new(
                &self.p,
                &prob.q,
                &a,
                &prob.b,
                &self.layout.cones(),
                settings(time_limit_s),
            )
            .ok();
            self.a_pattern = Some(pat);
        }
        let Some(solver) = self.solver.as_mut() else {
            return (SolverStatus::NumericalError, vec![], 0.0);
        };
        solver.solve();
        (
            solver.solution.status,
            solver.solution.x.clone(),
            solver.solution.solve_time,
        )
    }
}

/// A robot's MPC: keeps its solver and its previous solution between steps.
pub struct Mpc {
    params: MpcParams,
    mem: Memory,
    qp: Qp,
}

impl std::fmt::Debug for Mpc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mpc")
            .field("params", &self.params)
            .finish_non_exhaustive()
    }
}

fn settings(time_cap_s: f64) -> DefaultSettings<f64> {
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
        .unwrap_or_default()
}

/// A wall as a parry shape, built once per control step.
enum WallShape {
    Segment(Segment, [Vec2; 2]),
    Polygon(ConvexPolygon),
}

impl WallShape {
    fn new(wall: &Wall) -> Option<Self> {
        let v = |q: &Vec2| Vector::new(q.x, q.y);
        Some(match wall {
            Wall::Segment([a, b]) => Self::Segment(Segment::new(v(a), v(b)), [*a, *b]),
            Wall::Polygon(poly) => Self::Polygon(ConvexPolygon::from_convex_polyline(
                poly.iter().map(v).collect(),
            )?),
        })
    }

    /// The separating half-plane for a nominal position `p`: (signed distance, a point on the
    /// boundary line, unit normal pointing to the free side). `tunnelled` says the nominal
    /// trajectory has passed through this segment wall an odd number of times: `p` is on its
    /// wrong side, and the half-plane through the closest point would point further away from
    /// the free side; the segment's own line, normal back to the free side, is used instead.
    fn halfplane(&self, p: Vec2, tunnelled: bool) -> Option<(f64, Vec2, Vec2)> {
        if let (Self::Segment(_, [a, b]), true) = (self, tunnelled) {
            let d = *b - *a;
            let len = d.norm();
            if len < 1e-12 {
                return None;
            }
            let mut n = Vec2::new(-d.y, d.x).scale(1.0 / len);
            let side = n.dot(p - *a);
            if side > 0.0 {
                n = n.scale(-1.0);
            }
            return Some((-side.abs(), *a, n));
        }
        let (c, inside) = self.closest(p);
        let d = if inside { c - p } else { p - c };
        let len = d.norm();
        (len > 1e-9).then(|| (if inside { -len } else { len }, c, d.scale(1.0 / len)))
    }

    /// Point of the wall closest to `p`, and whether `p` lies inside it.
    fn closest(&self, p: Vec2) -> (Vec2, bool) {
        let pt = Vector::new(p.x, p.y);
        let proj = match self {
            Self::Segment(s, _) => s.project_point(&Pose::identity(), pt, false),
            Self::Polygon(c) => c.project_point(&Pose::identity(), pt, false),
        };
        (Vec2::new(proj.point.x, proj.point.y), proj.is_inside)
    }
}

/// Arc length of the projection of `p` onto the polyline, and the polyline's length.
fn project_on_path(path: &[Vec2], p: Vec2) -> (f64, f64) {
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

fn point_at(path: &[Vec2], s: f64) -> Vec2 {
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

impl Mpc {
    pub fn new(params: MpcParams) -> Self {
        Self {
            params,
            mem: Memory::new(params.horizon.max(1)),
            qp: Qp::new(&params, 1),
        }
    }

    pub fn params(&self) -> &MpcParams {
        &self.params
    }

    /// Forgets the previous solution (after a fallback stop, or a new route).
    pub fn reset(&mut self) {
        self.mem.reset();
    }

    /// One control step.
    pub fn step(&mut self, input: &MpcInput<'_>) -> MpcOutput {
        if let Some(out) = align_first(&self.params, &mut self.mem, input) {
            return out;
        }
        let params = self.params;
        let mut out = solve(
            &params,
            &mut self.qp,
            &mut [&mut self.mem],
            std::slice::from_ref(input),
        );
        out.pop()
            .unwrap_or_else(|| brake(&params, input, 0.0, "Empty"))
    }
}

/// The `joint` baseline's controller (the paper's earlier work): the robots of one coordinating
/// group planned together in one QP, with robot–robot collision constraints between every pair
/// at every stage. Each member keeps its own [`Mpc`] (its warm start survives regrouping); this
/// keeps one solver per group size, since the sparsity pattern depends only on the size.
///
/// A member that turns in place this step (see [`MpcParams::align_first_rad`]) is left out of
/// the QP and becomes a disc obstacle for the others.
pub struct GroupMpc {
    params: MpcParams,
    qps: std::collections::BTreeMap<usize, Qp>,
}

impl std::fmt::Debug for GroupMpc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GroupMpc")
            .field("params", &self.params)
            .field("group_sizes_built", &self.qps.keys().collect::<Vec<_>>())
            .finish()
    }
}

/// The wall a stopped robot at `c` makes for others: the octagon around its disc of radius `r`.
pub fn disc_wall(c: Vec2, r: f64) -> Wall {
    let rv = r / (std::f64::consts::PI / 8.0).cos();
    Wall::Polygon(
        (0..8)
            .map(|i| {
                let a = std::f64::consts::PI / 8.0 + i as f64 * std::f64::consts::FRAC_PI_4;
                Vec2::new(c.x + rv * a.cos(), c.y + rv * a.sin())
            })
            .collect(),
    )
}

impl GroupMpc {
    pub fn new(params: MpcParams) -> Self {
        Self {
            params,
            qps: std::collections::BTreeMap::new(),
        }
    }

    /// One control step of the whole group: `inputs[r]` belongs to `members[r]`; one output
    /// per member, in order. An infeasible or time-capped joint solve brakes every member in it.
    pub fn step(&mut self, members: &mut [&mut Mpc], inputs: &[MpcInput<'_>]) -> Vec<MpcOutput> {
        let pr = self.params;
        let count = members.len().min(inputs.len());
        let mut outs: Vec<Option<MpcOutput>> = (0..count)
            .map(|r| align_first(&pr, &mut members[r].mem, &inputs[r]))
            .collect();
        let parked: Vec<Wall> = (0..count)
            .filter(|&r| outs[r].is_some())
            .map(|r| {
                let x = inputs[r].state;
                disc_wall(Vec2::new(x[0], x[1]), pr.r_hard_m)
            })
            .collect();
        let movers: Vec<usize> = (0..count).filter(|&r| outs[r].is_none()).collect();
        let walls: Vec<Vec<Wall>> = movers
            .iter()
            .map(|&r| inputs[r].walls.iter().chain(&parked).cloned().collect())
            .collect();
        let mover_inputs: Vec<MpcInput<'_>> = movers
            .iter()
            .zip(&walls)
            .map(|(&r, w)| MpcInput {
                walls: w,
                ..inputs[r]
            })
            .collect();
        let solved = match movers.as_slice() {
            [] => vec![],
            &[r] => {
                let m = &mut *members[r];
                solve(&pr, &mut m.qp, &mut [&mut m.mem], &mover_inputs)
            }
            _ => {
                let qp = self
                    .qps
                    .entry(movers.len())
                    .or_insert_with(|| Qp::new(&pr, movers.len()));
                let mut mems: Vec<&mut Memory> = members
                    .iter_mut()
                    .take(count)
                    .enumerate()
                    .filter(|(r, _)| outs[*r].is_none())
                    .map(|(_, m)| &mut m.mem)
                    .collect();
                solve(&pr, qp, &mut mems, &mover_inputs)
            }
        };
        for (&r, out) in movers.iter().zip(solved) {
            outs[r] = Some(out);
        }
        outs.into_iter()
            .zip(inputs)
            .map(|(o, input)| o.unwrap_or_else(|| brake(&pr, input, 0.0, "Empty")))
            .collect()
    }
}

fn cost_matrix(pr: &MpcParams, l: &Layout) -> CscMatrix<f64> {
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

/// Speed limit of stage `k` in `1..=N`, m/s.
fn stage_limit(pr: &MpcParams, input: &MpcInput<'_>, k: usize) -> f64 {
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
fn assemble_robot(
    pr: &MpcParams,
    l: &Layout,
    rb: usize,
    input: &MpcInput<'_>,
    walls: &[WallShape],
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
        let mut near: Vec<(f64, Vec2, Vec2)> = walls
            .iter()
            .zip(&tunnelled)
            .filter_map(|(w, &t)| w.halfplane(p, t))
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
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
fn assemble_pairs(pr: &MpcParams, l: &Layout, xs: &[Vec<[f64; 4]>], prob: &mut Problem) {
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

/// A braking stop along the current heading, no turning: the outcome of a failed solve.
fn brake(pr: &MpcParams, input: &MpcInput<'_>, solve_time_s: f64, why: &str) -> MpcOutput {
    MpcOutput {
        status: MpcStatus::Infeasible,
        v_mps: (input.state[3] - pr.a_max_mps2 * pr.dt_s).max(0.0),
        omega_radps: 0.0,
        predicted: vec![input.state],
        solve_time_s,
        subproblems: 0,
        solver_status: why.into(),
    }
}

/// Turn in place towards the path when stopped and facing far away from it.
fn align_first(pr: &MpcParams, mem: &mut Memory, input: &MpcInput<'_>) -> Option<MpcOutput> {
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
        solver_status: "AlignInPlace".into(),
    })
}

/// Inputs of a pure-pursuit rollout along the path: turn towards a point 0.4 m ahead,
/// accelerate only when roughly facing it.
fn pursuit_guess(pr: &MpcParams, n: usize, input: &MpcInput<'_>) -> Vec<[f64; 2]> {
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

fn rollout(pr: &MpcParams, state: [f64; 4], us: &[[f64; 2]]) -> Vec<[f64; 4]> {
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
fn nominal(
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

/// Sequential convex programming over the robots of `qp`'s layout (one robot, or a group):
/// `inputs[r]` and `mems[r]` belong to block `r`.
fn solve(
    pr: &MpcParams,
    qp: &mut Qp,
    mems: &mut [&mut Memory],
    inputs: &[MpcInput<'_>],
) -> Vec<MpcOutput> {
    let l = qp.layout;
    if mems.len() != l.robots || inputs.len() != l.robots {
        return inputs
            .iter()
            .map(|i| brake(pr, i, 0.0, "LayoutMismatch"))
            .collect();
    }
    let walls: Vec<Vec<WallShape>> = inputs
        .iter()
        .map(|i| i.walls.iter().filter_map(WallShape::new).collect())
        .collect();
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
                &xs[r],
                &us[r],
                mems[r].last_u,
                &mut prob,
            );
        }
        assemble_pairs(pr, &l, &xs, &mut prob);
        let (st, z, t) = qp.solve(&prob, remaining_s);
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
    let solver_status = format!("{last_status:?}");
    (0..l.robots)
        .map(|r| {
            if status != MpcStatus::Solved {
                mems[r].reset();
                return MpcOutput {
                    status,
                    predicted: std::mem::take(&mut xs[r]),
                    subproblems,
                    ..brake(pr, &inputs[r], total_time, &solver_status)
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
                solver_status: solver_status.clone(),
            }
        })
        .collect()
}
