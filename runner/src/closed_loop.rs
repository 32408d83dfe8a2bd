//! The in-process closed loop: the coordinator core, one agent core (MPC) per robot and the
//! simulator, in lockstep on the sim clock. Same seed, same run (solve *times* differ, the
//! trajectory does not).
//!
//! Claims follow the physical robots: a robot crosses into its next area (and the area it leaves
//! is released) only when its disc is entirely clear of that area, so at every moment its disc
//! lies in areas it holds. This is checked on every sim step and counted in
//! [`RunResult::left_held_areas`].

use std::time::Instant;

use std::collections::BTreeMap;

use claimnav_agent::config::{StepInput, advance_index, has_crossed};
use claimnav_agent::{
    GroupMpc, Holding, Mpc, MpcInput, MpcOutput, MpcParams, MpcStatus, Wall, co_holder_wall,
    disc_wall, leader_wall,
};
use claimnav_coordinator::asking::ExitWaits;
use claimnav_coordinator::policy::{self, groups_at};
use claimnav_coordinator::{Blocked, ClaimParams, Claims, Ctx, instance, nudge, update};

use crate::result::{Method, RunResult, Samples, Stats, Unfinished, mean};
use crate::waits::{WaitLog, cause, waiting_for};
use claimnav_map::geometry::disc_in_union;
use claimnav_map::{AreaId, InterfaceId, SemanticMap, Vec2, robot};
use claimnav_record::{EventKind, Meta, Recording, RobotInfo, RobotStep, Step, state_of};
use claimnav_sim::{Command, Pose2, SimParams, World};

/// Parameters of one closed-loop run.
#[derive(Debug, Clone, Copy)]
pub struct RunConfig {
    pub method: Method,
    pub robots: usize,
    pub seed: u64,
    /// A run that has not finished by then is a failure, s of sim time.
    pub max_time_s: f64,
    pub mpc: MpcParams,
    pub sim: SimParams,
    pub claims: ClaimParams,
    /// Also run each robot alone for `t_solo_s` and `delay_pct` (a caller that has the solo
    /// times of the same instance already, such as the benchmark's other methods, skips it).
    pub solo: bool,
    /// Keep a [`Recording`] of the run ([`RunResult::recording`]).
    pub record: bool,
    /// Threads for the robots' MPCs at each control step and for the solo runs (1: all on the
    /// calling thread). The result is the same for any count: every robot is observed and
    /// configured, and its command applied, in the same order; only the solves, which share
    /// nothing, run side by side (as ever, a solve cut short by the wall-clock time cap on a
    /// loaded machine can change a run). The benchmark runs whole runs in parallel instead and
    /// keeps 1.
    pub threads: usize,
}

impl RunConfig {
    pub fn new(robots: usize, seed: u64) -> Self {
        Self {
            method: Method::Claim,
            robots,
            seed,
            max_time_s: 180.0,
            mpc: MpcParams::default(),
            sim: SimParams {
                seed,
                ..SimParams::default()
            },
            claims: ClaimParams::default(),
            solo: true,
            record: false,
            threads: 1,
        }
    }
}

/// Why a run could not be carried out.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// No feasible instance could be drawn.
    #[error(transparent)]
    Draw(#[from] instance::DrawError),
    /// A controller could not run (bad settings, a QP the solver refused).
    #[error(transparent)]
    Mpc(#[from] claimnav_agent::MpcError),
    /// A run that cannot be asked for this way (the message says why).
    #[error("{0}")]
    Unsupported(String),
}

/// One robot's MPC input for a control step, and the time it took to observe and configure.
pub(crate) struct Prepared {
    pub(crate) step: StepInput,
    prepare_s: f64,
}

impl Prepared {
    pub(crate) fn input(&self) -> MpcInput<'_> {
        self.step.input()
    }
}

/// Observes robot `i` and configures its controller for holding `route[k..=held_to]`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn prepare(
    map: &SemanticMap,
    world: &mut World,
    i: usize,
    route: &(Vec<AreaId>, Vec<InterfaceId>),
    k: usize,
    held_to: usize,
    goal: Vec2,
    clearance: f64,
) -> Option<Prepared> {
    let started = Instant::now();
    let (Ok(obs), Ok((v, _))) = (world.observe(i), world.velocity(i)) else {
        return None;
    };
    let holding = Holding {
        route: &route.0,
        interfaces: &route.1,
        k,
        held_to,
    };
    let step = StepInput::new(
        map,
        holding,
        [obs.x_m, obs.y_m, obs.heading_rad, v],
        goal,
        clearance,
    );
    Some(Prepared {
        step,
        prepare_s: started.elapsed().as_secs_f64(),
    })
}

/// The walls robot `i`, now at `here`, keeps off at every stage of its plan: the robots it
/// follows ([`leader_wall`]) and those it holds an area with room for several together with
/// ([`co_holder_wall`]), each where it was measured the step before (what robot `i` would have
/// heard of it over the network by now).
pub(crate) fn neighbour_walls(
    ctx: &Ctx<'_>,
    claims: &Claims,
    i: usize,
    here: Vec2,
    measured_before: &[Vec2],
) -> Vec<Wall> {
    let leaders = claims.leaders(ctx, i);
    let leader_walls = leaders
        .iter()
        .map(|&l| leader_wall(here, measured_before[l]));
    let others = claims
        .co_holders(ctx, i)
        .into_iter()
        .filter(|o| !leaders.contains(o))
        .map(|o| co_holder_wall(here, measured_before[o]));
    leader_walls.chain(others).collect()
}

/// Sends robot `i` the command of `out`, stamped `now`, and counts an infeasible or
/// time-capped solve.
pub(crate) fn act(
    world: &mut World,
    i: usize,
    out: &MpcOutput,
    now: f64,
    infeasible: &mut usize,
    capped: &mut usize,
) {
    match out.status {
        MpcStatus::Solved => {}
        MpcStatus::Infeasible => *infeasible += 1,
        MpcStatus::TimeCapped => *capped += 1,
    }
    let _ = world.command(
        i,
        Command {
            v_mps: out.v_mps,
            omega_radps: out.omega_radps,
            stamp_s: now,
        },
    );
}

/// Draws a feasible instance for `cfg.robots` robots with `cfg.seed` and runs it to the end;
/// then runs each robot alone on the same map, from the same start to the same goal, with the
/// same controller: the free-flow bound its task time is compared with (`t_solo_s`,
/// `delay_pct`).
pub fn run(map: &SemanticMap, cfg: &RunConfig) -> Result<RunResult, RunError> {
    let drawn = instance::draw_feasible(map, cfg.robots, cfg.seed, cfg.claims.budget_states)?;
    run_instance(map, &drawn, cfg)
}

/// Runs a given instance (its robot count, not `cfg.robots`) to the end, and each robot alone
/// when `cfg.solo`: [`run`] without the drawing.
pub fn run_instance(
    map: &SemanticMap,
    drawn: &instance::Drawn,
    cfg: &RunConfig,
) -> Result<RunResult, RunError> {
    let mut result = run_drawn(map, drawn, cfg)?;
    if cfg.solo {
        result.t_solo_s = solo_times(map, drawn, cfg)?;
        result.delay_pct = delay_pct(&result.arrival_s, &result.t_solo_s);
    }
    Ok(result)
}

/// Each robot's task time when it drives alone (`None` where it does not arrive in time).
fn solo_times(
    map: &SemanticMap,
    drawn: &instance::Drawn,
    cfg: &RunConfig,
) -> Result<Vec<Option<f64>>, RunError> {
    let alone = RunConfig {
        method: Method::Claim,
        robots: 1,
        record: false,
        ..*cfg
    };
    let alone_time = |i: usize| -> Result<Option<f64>, RunError> {
        let one = instance::Drawn {
            instance: instance::Instance {
                starts: vec![drawn.instance.starts[i]],
                goals: vec![drawn.instance.goals[i]],
                routes: vec![drawn.instance.routes[i].clone()],
            },
            routes: vec![drawn.routes[i].clone()],
            start_poses: vec![drawn.start_poses[i]],
            goal_points: vec![drawn.goal_points[i]],
        };
        Ok(run_drawn(
            map,
            &one,
            &RunConfig {
                threads: 1,
                ..alone
            },
        )?
        .arrival_s[0])
    };
    let mut robots: Vec<usize> = (0..drawn.routes.len()).collect();
    on_threads(&mut robots, cfg.threads, "a solo run", |i| alone_time(*i))
}

/// `f` of every item, in order, with the items split into up to `threads` runs of neighbours,
/// each on its own thread (`what` names the work if a thread panics).
fn on_threads<T: Send, R: Send>(
    items: &mut [T],
    threads: usize,
    what: &str,
    f: impl Fn(&mut T) -> Result<R, RunError> + Sync,
) -> Result<Vec<R>, RunError> {
    if threads <= 1 || items.len() <= 1 {
        return items.iter_mut().map(f).collect();
    }
    let per_thread = items.len().div_ceil(threads);
    let f = &f;
    let parts: Vec<Result<Vec<R>, RunError>> = std::thread::scope(|s| {
        let handles: Vec<_> = items
            .chunks_mut(per_thread)
            .map(|chunk| s.spawn(move || chunk.iter_mut().map(f).collect()))
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(RunError::Unsupported(format!("{what} panicked"))))
            })
            .collect()
    });
    let mut out = Vec::with_capacity(items.len());
    for p in parts {
        out.extend(p?);
    }
    Ok(out)
}

/// Each prepared robot's MPC step and its wall-clock time (ms), in `prepared`'s order, solved
/// on up to `threads` threads. `prepared` names each robot at most once.
fn solve_each(
    mpcs: &mut [Mpc],
    prepared: &[(usize, Prepared)],
    threads: usize,
) -> Result<Vec<(MpcOutput, f64)>, RunError> {
    let mut slots: Vec<Option<&mut Mpc>> = mpcs.iter_mut().map(Some).collect();
    let mut work: Vec<(&mut Mpc, &Prepared)> = Vec::with_capacity(prepared.len());
    for (i, p) in prepared {
        let Some(m) = slots.get_mut(*i).and_then(Option::take) else {
            return Err(RunError::Unsupported(format!(
                "robot {i} prepared twice in one control step"
            )));
        };
        work.push((m, p));
    }
    // A thread costs tens of microseconds: worth it only for a few solves each.
    let threads = threads.clamp(1, (work.len() / 4).max(1));
    on_threads(&mut work, threads, "an MPC step", |(m, p)| {
        let started = Instant::now();
        let out = m.step(&p.input())?;
        Ok((out, started.elapsed().as_secs_f64() * 1e3))
    })
}

/// `100 × (mean T_1 / mean t_solo − 1)` over the robots that arrived both in the run and alone.
pub fn delay_pct(arrival_s: &[Option<f64>], solo_s: &[Option<f64>]) -> Option<f64> {
    let (t1, solo): (Vec<f64>, Vec<f64>) = arrival_s
        .iter()
        .zip(solo_s)
        .filter_map(|(a, s)| Some(((*a)?, (*s)?)))
        .unzip();
    let (t1, solo) = (mean(&t1)?, mean(&solo)?);
    (solo > 0.0).then(|| 100.0 * (t1 / solo - 1.0))
}

/// The run's [`Recording`], a control step at a time: what each robot was commanded and planned
/// this step, then [`StepLog::push`] once every robot has acted.
struct StepLog {
    rec: Recording,
    cmds: Vec<Option<[f64; 2]>>,
    plans: Vec<Vec<[f64; 2]>>,
    step: u64,
}

impl StepLog {
    fn new(map: &SemanticMap, drawn: &instance::Drawn, cfg: &RunConfig) -> Self {
        let n = drawn.routes.len();
        let robots = (0..n)
            .map(|i| RobotInfo {
                id: i as u32,
                start: drawn.start_poses[i],
                goal: drawn.goal_points[i],
                start_area: map.area(drawn.instance.starts[i]).name.clone(),
                goal_area: map.area(drawn.instance.goals[i]).name.clone(),
                route: drawn.routes[i].0.iter().map(|a| a.0).collect(),
                interfaces: drawn.routes[i].1.iter().map(|t| t.0).collect(),
                colour: claimnav_record::robot_colour(i).to_owned(),
            })
            .collect();
        let mut params = BTreeMap::new();
        params.insert("robots".to_owned(), n.to_string());
        params.insert("sharing".to_owned(), cfg.claims.sharing.to_string());
        params.insert(
            "claim_ahead".to_owned(),
            if cfg.claims.claim_lead.is_some() {
                "near"
            } else {
                "far"
            }
            .to_owned(),
        );
        params.insert("mpc_horizon".to_owned(), cfg.mpc.horizon.to_string());
        params.insert("v_max_mps".to_owned(), cfg.mpc.v_max_mps.to_string());
        params.insert("max_time_s".to_owned(), cfg.max_time_s.to_string());
        let meta = Meta {
            map: map.name.clone(),
            map_source: String::new(),
            seed: cfg.seed,
            method: cfg.method.name().to_owned(),
            revision: String::new(),
            source: "in_process".to_owned(),
            dt_control_s: cfg.mpc.dt_s,
            params,
        };
        Self {
            rec: Recording::new(meta, robots),
            cmds: vec![None; n],
            plans: vec![Vec::new(); n],
            step: 0,
        }
    }

    /// Records the control step just decided: every robot's true pose, this step's command and
    /// plan, what it holds (`None` without claims) and its state.
    fn push(
        &mut self,
        map: &SemanticMap,
        world: &World,
        held: impl Fn(usize) -> Option<(u32, u32)>,
        arrival: &[Option<f64>],
        v_max_mps: f64,
    ) {
        let robots = (0..self.rec.robots.len())
            .map(|i| {
                let (pose, (v, _)) = (world.pose(i).ok()?, world.velocity(i).ok()?);
                let pose = [pose.x_m, pose.y_m, pose.heading_rad];
                let held = held(i);
                let info = &self.rec.robots[i];
                let state = state_of(map, info, held, pose, v, v_max_mps, arrival[i].is_some());
                Some(RobotStep {
                    pose,
                    v_mps: v,
                    cmd: self.cmds[i].take(),
                    plan: std::mem::take(&mut self.plans[i]),
                    held,
                    state,
                })
            })
            .collect();
        let step = Step {
            step: self.step,
            t_s: world.time_s(),
            robots,
        };
        self.step += 1;
        self.rec.push(map, step);
    }
}

/// What robot `i` holds (`claims`) with where it is and how fast it goes, as the waits and
/// the requests read it; `None` for a robot the world no longer has.
fn seen<'r>(
    world: &World,
    route: &'r (Vec<AreaId>, Vec<InterfaceId>),
    claims: &Claims,
    i: usize,
) -> Option<(Holding<'r>, Vec2, f64)> {
    let (Ok(pose), Ok((v, _))) = (world.pose(i), world.velocity(i)) else {
        return None;
    };
    let holding = Holding {
        route: &route.0,
        interfaces: &route.1,
        k: claims.k(i),
        held_to: claims.held_to(i),
    };
    Some((holding, pose.position(), v))
}

/// Runs `drawn` to the end.
fn run_drawn(
    map: &SemanticMap,
    drawn: &instance::Drawn,
    cfg: &RunConfig,
) -> Result<RunResult, RunError> {
    let inst = &drawn.instance;
    let n = drawn.routes.len();
    let routes = &drawn.routes;
    let claim_params = ClaimParams {
        sharing: cfg.claims.sharing && cfg.method == Method::Claim,
        ..cfg.claims
    };
    let ctx = Ctx::new(
        map,
        routes.iter().map(|r| r.0.clone()).collect(),
        claim_params,
    );
    let mut claims = Claims::new(&ctx);
    let mut claim_groups = update(&ctx, &mut claims).groups;

    let goal_pt: Vec<Vec2> = drawn
        .goal_points
        .iter()
        .map(|g| Vec2::new(g[0], g[1]))
        .collect();
    let starts: Vec<Pose2> = drawn
        .start_poses
        .iter()
        .map(|p| Pose2::new(p[0], p[1], p[2]))
        .collect();
    let mut world = World::new(map, &starts, cfg.sim);
    let mut mpcs: Vec<Mpc> = (0..n)
        .map(|_| Mpc::new(cfg.mpc))
        .collect::<Result<_, _>>()?;
    let mut group_mpc = GroupMpc::new(cfg.mpc)?;
    let radius = cfg.sim.base.radius_m;
    let clearance = robot::PATH_CLEARANCE_M;
    let ticks_per_control = (cfg.mpc.dt_s / cfg.sim.dt_s).round().max(1.0) as usize;
    let max_ticks = (cfg.max_time_s / cfg.sim.dt_s).ceil() as usize;

    let mut arrival: Vec<Option<f64>> = vec![None; n];
    let mut trajectories: Vec<Vec<Vec2>> = starts.iter().map(|p| vec![p.position()]).collect();
    let (mut t_mpc, mut t_solver, mut t_total) = (Vec::new(), Vec::new(), Vec::new());
    let mut t_mpc_by_size: BTreeMap<usize, Vec<f64>> = BTreeMap::new();
    let (mut infeasible, mut capped, mut left_held) = (0, 0, 0);
    let mut claim_time_s = vec![0.0; n];
    let mut group_sizes: Vec<f64> = Vec::new();
    // Methods `never` and `joint`: each robot's area index, following its position.
    let mut k_phys = vec![0usize; n];
    let mut waits = WaitLog::new(n);
    let mut exit_waits = ExitWaits::new(n);
    // Whether robots that have waited ask: the exits are watched only for them.
    let asks = claim_params.asks(n);
    // Bumped whenever the claims change: a refused request is not searched again before.
    let mut claims_version = 0u64;
    let mut nudges = 0u64;
    let mut shared_holds = 0usize;
    let mut t_mpc_follower: Vec<f64> = Vec::new();
    // Each robot's measured position (its controller's observation) at the previous control
    // step, and at this one.
    let mut measured_before: Vec<Vec2> = starts.iter().map(|p| p.position()).collect();
    let mut measured_now = measured_before.clone();
    let control_dt_s = ticks_per_control as f64 * cfg.sim.dt_s;
    let mut log = cfg.record.then(|| StepLog::new(map, drawn, cfg));
    let held_of = |claims: &Claims, i: usize| {
        cfg.method
            .uses_claims()
            .then(|| (claims.k(i) as u32, claims.held_to(i) as u32))
    };

    for tick in 0..max_ticks {
        if tick % ticks_per_control == 0 {
            let now = world.time_s();
            measured_before.clone_from(&measured_now);
            let grouping_started = Instant::now();
            let groups: Vec<Vec<usize>> = match cfg.method {
                Method::Claim | Method::Exclusive => claim_groups.clone(),
                Method::Never => (0..n).map(|i| vec![i]).collect(),
                Method::Joint => groups_at(&ctx, &k_phys),
            };
            let grouping_s = grouping_started.elapsed().as_secs_f64();
            group_sizes.push(groups.iter().map(Vec::len).max().unwrap_or(1) as f64);
            if cfg.method.uses_claims() {
                if claims.shared_areas() > 0 {
                    shared_holds += 1;
                }
                if asks {
                    // A robot that has stood at the closed exit of what it holds asks with the
                    // full search, as in lifelong operation (claimnav_coordinator::asking).
                    for i in (0..n).filter(|&i| arrival[i].is_none()) {
                        let Some((holding, at, v)) = seen(&world, &routes[i], &claims, i) else {
                            continue;
                        };
                        let at_exit = claimnav_agent::config::at_closed_exit(
                            map,
                            holding,
                            at,
                            v,
                            cfg.mpc.v_max_mps,
                        );
                        exit_waits.observe(i, at_exit, control_dt_s);
                    }
                    let stuck = |i: usize| {
                        arrival[i].is_none() && !claims.is_done(&ctx, i) && !claims.can_move(i)
                    };
                    for i in exit_waits.asking(stuck) {
                        if !exit_waits.may_ask(i, claims_version) {
                            continue;
                        }
                        let started = Instant::now();
                        let granted = nudge(&ctx, &mut claims, i);
                        claim_time_s[i] += started.elapsed().as_secs_f64();
                        exit_waits.answered(i, granted, claims_version);
                        if granted {
                            claims_version += 1;
                            nudges += 1;
                            claim_groups = policy::groups(&ctx, &claims);
                        }
                    }
                }
                // Waits are booked on what each robot holds after the requests, as the
                // recording shows the step: a robot granted more now is not waiting.
                for i in (0..n).filter(|&i| arrival[i].is_none()) {
                    let Some((holding, at, v)) = seen(&world, &routes[i], &claims, i) else {
                        continue;
                    };
                    let wait = waiting_for(map, holding, at, v, cfg.mpc.v_max_mps)
                        .map(|a| (a, cause(&ctx, &claims, i)));
                    waits.observe(map, i, wait, control_dt_s);
                }
            }
            for (i, a) in arrival.iter().enumerate() {
                if a.is_some() {
                    let _ = world.command(
                        i,
                        Command {
                            v_mps: 0.0,
                            omega_radps: 0.0,
                            stamp_s: now,
                        },
                    );
                }
            }
            // Robots with an MPC each are one batch (their solves can run side by side);
            // `joint` solves each group in one QP.
            let batches: Vec<Vec<usize>> = match cfg.method {
                Method::Joint => groups,
                _ => vec![groups.into_iter().flatten().collect()],
            };
            for group in &batches {
                let started = Instant::now();
                let movers: Vec<usize> = group
                    .iter()
                    .copied()
                    .filter(|&i| arrival[i].is_none())
                    .collect();
                // Robots at their goal stand still: obstacles for the group (joint only).
                let parked: Vec<_> = match cfg.method {
                    Method::Joint => group
                        .iter()
                        .filter(|&&i| arrival[i].is_some())
                        .filter_map(|&i| world.pose(i).ok())
                        .map(|p| disc_wall(p.position(), cfg.mpc.r_hard_m))
                        .collect(),
                    _ => Vec::new(),
                };
                let prepared: Vec<(usize, Prepared)> = movers
                    .iter()
                    .filter_map(|&i| {
                        let (k, held_to) = match cfg.method {
                            Method::Claim | Method::Exclusive => (claims.k(i), claims.held_to(i)),
                            Method::Never | Method::Joint => (k_phys[i], routes[i].0.len() - 1),
                        };
                        let mut p = prepare(
                            map, &mut world, i, &routes[i], k, held_to, goal_pt[i], clearance,
                        )?;
                        p.step.conf.walls.extend(parked.iter().cloned());
                        if cfg.method.uses_claims() {
                            // The leader where it was measured the step before: what a
                            // follower over the network has heard of it by now.
                            let here = Vec2::new(p.step.state[0], p.step.state[1]);
                            measured_now[i] = here;
                            p.step.leaders =
                                neighbour_walls(&ctx, &claims, i, here, &measured_before);
                        }
                        Some((i, p))
                    })
                    .collect();
                let joint = cfg.method == Method::Joint && prepared.len() > 1;
                // (robots in the QP, wall-clock ms) per solve.
                let (outs, per_qp): (Vec<MpcOutput>, Vec<(usize, f64)>) = if joint {
                    let inputs: Vec<MpcInput<'_>> =
                        prepared.iter().map(|(_, p)| p.input()).collect();
                    let mut members: Vec<&mut Mpc> = mpcs
                        .iter_mut()
                        .enumerate()
                        .filter(|(i, _)| prepared.iter().any(|(j, _)| j == i))
                        .map(|(_, m)| m)
                        .collect();
                    let mpc_started = Instant::now();
                    let outs = group_mpc.step(&mut members, &inputs)?;
                    let dt = mpc_started.elapsed().as_secs_f64() * 1e3;
                    (outs, vec![(prepared.len(), dt)])
                } else {
                    let mut outs = Vec::with_capacity(prepared.len());
                    let mut per_qp = Vec::with_capacity(prepared.len());
                    let solved = solve_each(&mut mpcs, &prepared, cfg.threads)?;
                    for ((_, p), (out, ms)) in prepared.iter().zip(solved) {
                        if !p.step.leaders.is_empty() && out.subproblems > 0 {
                            t_mpc_follower.push(ms);
                        }
                        outs.push(out);
                        per_qp.push((1, ms));
                    }
                    (outs, per_qp)
                };
                // Wall-clock time of the whole MPC step (linearisation, assembly, solves): the
                // paper's T_mpc. (Clarabel's own `solve_time` reads higher than this.)
                // Steps that solved no QP (turning in place, or at rest and asked the same again)
                // are not MPC samples.
                let solved_qp: Vec<bool> = if joint {
                    vec![outs.iter().any(|o| o.subproblems > 0)]
                } else {
                    outs.iter().map(|o| o.subproblems > 0).collect()
                };
                for (&(size, ms), _) in per_qp.iter().zip(&solved_qp).filter(|(_, q)| **q) {
                    t_mpc.push(ms);
                    t_mpc_by_size.entry(size).or_default().push(ms);
                }
                let solver_ms = outs
                    .iter()
                    .filter(|o| o.subproblems > 0)
                    .map(|o| o.solve_time_s * 1e3);
                if joint {
                    t_solver.extend(solver_ms.take(1));
                } else {
                    t_solver.extend(solver_ms);
                }
                for ((i, _), out) in prepared.iter().zip(&outs) {
                    act(&mut world, *i, out, now, &mut infeasible, &mut capped);
                    if let Some(log) = log.as_mut() {
                        log.cmds[*i] = Some([out.v_mps, out.omega_radps]);
                        log.plans[*i] =
                            out.predicted.iter().skip(1).map(|x| [x[0], x[1]]).collect();
                    }
                }
                // Sampled on the same steps as `t_mpc` (those that solved a QP), so the two
                // compare: total = configuration + MPC + claims on every such step.
                if joint {
                    if solved_qp[0] {
                        t_total.push((started.elapsed().as_secs_f64() + grouping_s) * 1e3);
                    }
                } else {
                    // Per robot: its observation and configuration, its MPC, and the claim
                    // updates its crossings caused since its last step.
                    for (((i, p), &(_, mpc_ms)), &qp) in
                        prepared.iter().zip(&per_qp).zip(&solved_qp)
                    {
                        if qp {
                            t_total.push((p.prepare_s + claim_time_s[*i]) * 1e3 + mpc_ms);
                            claim_time_s[*i] = 0.0;
                        }
                    }
                }
            }
            if let Some(log) = log.as_mut() {
                log.push(
                    map,
                    &world,
                    |i| held_of(&claims, i),
                    &arrival,
                    cfg.mpc.v_max_mps,
                );
            }
        }
        world.step();
        for i in 0..n {
            let Ok(pose) = world.pose(i) else { continue };
            let p = pose.position();
            trajectories[i].push(p);
            let route = &routes[i].0;
            if !cfg.method.uses_claims() {
                // No claims: the area index just follows the robot.
                k_phys[i] = advance_index(map, route, k_phys[i], route.len() - 1, p, radius);
                if arrival[i].is_none()
                    && k_phys[i] + 1 == route.len()
                    && world.at_goal(i, goal_pt[i])
                {
                    arrival[i] = Some(world.time_s());
                }
                continue;
            }
            // Cross (and release) while the disc has fully left the current area.
            while claims.can_move(i) {
                let (here, next) = (route[claims.k(i)], route[claims.k(i) + 1]);
                if !has_crossed(map, here, next, p, radius) {
                    break;
                }
                let started = Instant::now();
                if claims.cross(&ctx, i).is_err() {
                    break;
                }
                claim_groups = update(&ctx, &mut claims).groups;
                claims_version += 1;
                claim_time_s[i] += started.elapsed().as_secs_f64();
            }
            if !disc_in_union(
                claims
                    .held(&ctx, i)
                    .iter()
                    .map(|a| map.area(*a).polygon.as_slice()),
                p,
                radius,
            ) {
                left_held += 1;
            }
            if arrival[i].is_none() && claims.is_done(&ctx, i) && world.at_goal(i, goal_pt[i]) {
                arrival[i] = Some(world.time_s());
            }
        }
        if arrival.iter().all(Option::is_some) {
            break;
        }
    }
    let recording = log.map(|mut log| {
        // Where the run ended: every robot's last pose, those that arrived at their goals.
        log.push(
            map,
            &world,
            |i| held_of(&claims, i),
            &arrival,
            cfg.mpc.v_max_mps,
        );
        let done = arrival.iter().filter(|a| a.is_some()).count();
        log.rec.note(
            None,
            EventKind::End,
            format!(
                "{done}/{n} robots at their goals at {:.1} s",
                world.time_s()
            ),
        );
        log.rec
    });
    let m = world.metrics();
    let contact_points = world
        .robot_contact_samples(cfg.sim.dt_s)
        .into_iter()
        .filter_map(|(robot, k)| trajectories.get(robot)?.get(k).copied())
        .collect();
    let robots_done = arrival.iter().filter(|a| a.is_some()).count();
    let (start_m, end_m) = crate::result::ends(&trajectories);
    let (wait_s, waits) = match cfg.method {
        Method::Claim | Method::Exclusive => {
            let (per_robot, areas) = waits.finish();
            (per_robot.into_iter().map(Some).collect(), areas)
        }
        Method::Never | Method::Joint => (vec![None; n], Vec::new()),
    };
    let makespan_s = if robots_done == n {
        arrival.iter().flatten().copied().reduce(f64::max)
    } else {
        None
    };
    let names = |v: &[AreaId]| v.iter().map(|a| map.area(*a).name.clone()).collect();
    let area_name = |i: usize, k: usize| map.area(routes[i].0[k]).name.clone();
    let unfinished = (0..n)
        .filter(|&i| arrival[i].is_none())
        .filter_map(|i| {
            let pose = world.pose(i).ok()?;
            let (k, held_to) = match cfg.method {
                Method::Claim | Method::Exclusive => (claims.k(i), claims.held_to(i)),
                Method::Never | Method::Joint => (k_phys[i], k_phys[i]),
            };
            Some(Unfinished {
                robot: i,
                area: area_name(i, k),
                held_to: Some(area_name(i, held_to)),
                goal: map.area(inst.goals[i]).name.clone(),
                x_m: pose.x_m,
                y_m: pose.y_m,
                heading_rad: Some(pose.heading_rad),
                agent_gone: false,
                blocked_by_gone_agent: Blocked::No,
            })
        })
        .collect::<Vec<_>>();
    Ok(RunResult {
        seed: cfg.seed,
        method: cfg.method,
        robots: n,
        starts: names(&inst.starts),
        goals: names(&inst.goals),
        success: robots_done == n && m.robot_robot_contacts == 0,
        robots_done,
        collisions: m.robot_robot_contacts,
        wall_contacts: m.robot_wall_contacts + m.off_map_contacts,
        infeasible_solves: infeasible,
        capped_solves: capped,
        left_held_areas: left_held,
        largest_group_mean: mean(&group_sizes),
        t_mpc_ms: Stats::of(&t_mpc),
        t_solver_ms: Stats::of(&t_solver),
        t_total_ms: Stats::of(&t_total),
        t_mpc_by_group_size_ms: Stats::of_each(&t_mpc_by_size),
        t_mpc_follower_ms: Stats::of(&t_mpc_follower),
        arrival_s: arrival,
        makespan_s,
        stranded: unfinished.len(),
        unfinished,
        samples: Samples {
            t_mpc_ms: t_mpc,
            t_total_ms: t_total,
            t_mpc_by_group_size_ms: t_mpc_by_size,
            t_mpc_follower_ms: t_mpc_follower,
        },
        trajectories,
        contact_points,
        t_solo_s: vec![None; n],
        delay_pct: None,
        wait_s,
        waits,
        shared_holds: cfg.method.uses_claims().then_some(shared_holds),
        nudges: cfg.method.uses_claims().then_some(nudges),
        recording,
        start_m,
        end_m,
    })
}
