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

mod assemble;
mod layout;
mod nominal;
mod scp;
mod walls;

use assemble::*;
use layout::*;
use nominal::*;
use scp::*;
use walls::*;

pub use walls::{CO_HOLDER_MARGIN_M, co_holder_wall, disc_wall, leader_wall};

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
            r_hard_m: claimnav_map::robot::RADIUS_M,
            r_soft_m: claimnav_map::robot::SOFT_RADIUS_M,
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
    /// The discs of robots ahead that this one follows through an area they share
    /// ([`leader_wall`]): kept at every stage before the nearest of `walls`, so that a follower
    /// always keeps behind its leader (its QP grows by nothing: they take wall slots).
    pub leaders: &'a [Wall],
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

/// What a control step did, beside its [`MpcStatus`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepDetail {
    /// Convex subproblems were solved (or tried); Clarabel's status of the last one.
    Qp(SolverStatus),
    /// Stopped and facing away from the path: the robot turns in place; no QP.
    AlignInPlace,
    /// Standing where the last solved step left it at rest, asked what that step was asked:
    /// told to stand, no QP (see [`Mpc::step`]).
    AtRest,
}

/// A controller that cannot run at all: bad settings, a QP the solver refuses to set up, or
/// inputs that do not fit the controller. (A solve that fails is an [`MpcStatus`], not this.)
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MpcError {
    #[error("MPC settings refused by the solver: {0}")]
    Settings(String),
    #[error("the solver could not be set up for the MPC's QP: {0}")]
    Setup(String),
    #[error("a QP for {robots} robots was given {memories} controllers and {inputs} inputs")]
    Shape {
        robots: usize,
        memories: usize,
        inputs: usize,
    },
}

/// The result of one control step.
#[derive(Debug, Clone, PartialEq)]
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
    pub detail: StepDetail,
}

/// A robot's MPC: keeps its solver and its previous solution between steps.
pub struct Mpc {
    params: MpcParams,
    mem: Memory,
    qp: Qp,
    /// The last step that was solved and left the robot at rest, with what it was asked.
    rest: Option<Box<AtRest>>,
}

/// A solved step whose command leaves the robot at rest (a robot waiting at the end of what it
/// holds for its next grant), kept with its question: asked again, the robot stands.
struct AtRest {
    state: [f64; 4],
    path: Vec<Vec2>,
    speed_limit_mps: Vec<f64>,
    walls: Vec<Wall>,
    leaders: Vec<Wall>,
    out: MpcOutput,
    mem: Memory,
}

/// At rest and the same: a speed or turn rate below this (m/s, rad/s) is no motion, and states,
/// path points and wall corners this close (m, rad, m/s) are the same. A solve that ends a wait
/// leaves speed and turn rate decaying towards zero for seconds (the input-rate penalty), well
/// below anything a base can act on.
const AT_REST_TOL: f64 = 1e-3;

impl AtRest {
    /// `out`, solved for `input`, kept if it leaves the robot standing.
    fn keep(input: &MpcInput<'_>, out: &MpcOutput, mem: &Memory) -> Option<Box<Self>> {
        let still = out.status == MpcStatus::Solved
            && out.subproblems > 0
            && input.state[3].abs() <= AT_REST_TOL
            && out.v_mps.abs() <= AT_REST_TOL
            && out.omega_radps.abs() <= AT_REST_TOL;
        still.then(|| {
            Box::new(Self {
                state: input.state,
                path: input.path.to_vec(),
                speed_limit_mps: input.speed_limit_mps.to_vec(),
                walls: input.walls.to_vec(),
                leaders: input.leaders.to_vec(),
                out: out.clone(),
                mem: mem.clone(),
            })
        })
    }

    /// `input` is the question this answered: the robot where it stood, the same path, limits,
    /// walls and leaders.
    fn asks(&self, input: &MpcInput<'_>) -> bool {
        fn all_near(a: &[Vec2], b: &[Vec2]) -> bool {
            a.len() == b.len() && a.iter().zip(b).all(|(a, b)| a.distance(*b) <= AT_REST_TOL)
        }
        fn same_walls(a: &[Wall], b: &[Wall]) -> bool {
            a.len() == b.len()
                && a.iter().zip(b).all(|(a, b)| match (a, b) {
                    (Wall::Segment(a), Wall::Segment(b)) => all_near(a, b),
                    (Wall::Polygon(a), Wall::Polygon(b)) => all_near(a, b),
                    _ => false,
                })
        }
        self.state
            .iter()
            .zip(&input.state)
            .all(|(a, b)| (a - b).abs() <= AT_REST_TOL)
            && self.speed_limit_mps == input.speed_limit_mps
            && all_near(&self.path, input.path)
            && same_walls(&self.walls, input.walls)
            && same_walls(&self.leaders, input.leaders)
    }
}

impl std::fmt::Debug for Mpc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mpc")
            .field("params", &self.params)
            .finish_non_exhaustive()
    }
}

impl Mpc {
    /// A controller with `params`; settings the solver refuses are an error here, before any
    /// step.
    pub fn new(params: MpcParams) -> Result<Self, MpcError> {
        Ok(Self {
            params,
            mem: Memory::new(params.horizon.max(1)),
            qp: Qp::new(&params, 1)?,
            rest: None,
        })
    }

    pub fn params(&self) -> &MpcParams {
        &self.params
    }

    /// Forgets the previous solution (after a fallback stop, or a new route).
    pub fn reset(&mut self) {
        self.mem.reset();
        self.rest = None;
    }

    /// One control step.
    ///
    /// A robot that the last solved step left at rest (its speed and the commanded speed and
    /// turn rate within [`AT_REST_TOL`] of zero) and that is asked the same again (it stands
    /// where it stood, and its path, speed limits, walls and leaders are those of that step: it
    /// waits at the end of what it holds and nothing it reads changed) is told to stand, without
    /// a solve ([`StepDetail::AtRest`]; the plan is that step's), and its controller's memory is
    /// what that solve left. A waiting robot asks the same every step, and its QPs were most of
    /// a waiting fleet's CPU.
    pub fn step(&mut self, input: &MpcInput<'_>) -> Result<MpcOutput, MpcError> {
        if let Some(out) = align_first(&self.params, &mut self.mem, input) {
            self.rest = None;
            return Ok(out);
        }
        if let Some(rest) = self.rest.as_deref().filter(|r| r.asks(input)) {
            self.mem.clone_from(&rest.mem);
            return Ok(MpcOutput {
                v_mps: 0.0,
                omega_radps: 0.0,
                solve_time_s: 0.0,
                subproblems: 0,
                detail: StepDetail::AtRest,
                ..rest.out.clone()
            });
        }
        let params = self.params;
        let out = solve(
            &params,
            &mut self.qp,
            &mut [&mut self.mem],
            std::slice::from_ref(input),
        )?
        .pop()
        .ok_or(MpcError::Shape {
            robots: 1,
            memories: 1,
            inputs: 0,
        })?;
        self.rest = AtRest::keep(input, &out, &self.mem);
        Ok(out)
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

impl GroupMpc {
    pub fn new(params: MpcParams) -> Result<Self, MpcError> {
        settings(params.time_cap_s)?;
        Ok(Self {
            params,
            qps: std::collections::BTreeMap::new(),
        })
    }

    /// One control step of the whole group: `inputs[r]` belongs to `members[r]`; one output
    /// per member, in order. An infeasible or time-capped joint solve brakes every member in it.
    pub fn step(
        &mut self,
        members: &mut [&mut Mpc],
        inputs: &[MpcInput<'_>],
    ) -> Result<Vec<MpcOutput>, MpcError> {
        let pr = self.params;
        if members.len() != inputs.len() {
            return Err(MpcError::Shape {
                robots: members.len(),
                memories: members.len(),
                inputs: inputs.len(),
            });
        }
        let count = members.len();
        // A joint solve moves each member's memory on: what one kept at rest is gone.
        for m in members.iter_mut() {
            m.rest = None;
        }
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
                solve(&pr, &mut m.qp, &mut [&mut m.mem], &mover_inputs)?
            }
            _ => {
                let qp = match self.qps.entry(movers.len()) {
                    std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
                    std::collections::btree_map::Entry::Vacant(e) => {
                        e.insert(Qp::new(&pr, movers.len())?)
                    }
                };
                let mut mems: Vec<&mut Memory> = members
                    .iter_mut()
                    .take(count)
                    .enumerate()
                    .filter(|(r, _)| outs[*r].is_none())
                    .map(|(_, m)| &mut m.mem)
                    .collect();
                solve(&pr, qp, &mut mems, &mover_inputs)?
            }
        };
        for (&r, out) in movers.iter().zip(solved) {
            outs[r] = Some(out);
        }
        outs.into_iter()
            .map(|o| {
                o.ok_or(MpcError::Shape {
                    robots: count,
                    memories: count,
                    inputs: movers.len(),
                })
            })
            .collect()
    }
}
