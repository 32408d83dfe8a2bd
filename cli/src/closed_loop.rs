//! The in-process closed loop: the coordinator core, one agent core (MPC) per robot and the
//! simulator, in lockstep on the sim clock. Same seed, same run (solve *times* differ, the
//! trajectory does not).
//!
//! Claims follow the physical robots: a robot crosses into its next area (and the area it leaves
//! is released) only when its disc is entirely clear of that area, so at every moment its disc
//! lies in areas it holds. This is checked on every sim step and counted in
//! [`RunResult::left_held_areas`].

use std::time::Instant;

use claimnav_agent::{Holding, Mpc, MpcInput, MpcParams, MpcStatus, configure};
use claimnav_coordinator::{ClaimParams, Claims, Ctx, instance, update};
use claimnav_map::geometry::{convex_contains, disc_in_union, distance_to_segment};
use claimnav_map::{AreaId, InterfaceId, SemanticMap, Vec2};
use claimnav_sim::{Command, ContactKind, Pose2, SimParams, World};
use serde::Serialize;

/// How robots are coordinated (paper, "Validation").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// The paper's method: a robot drives only into areas the claim policy granted it.
    Claim,
    /// No coordination: each robot plans as if alone, every interface of its route active.
    Never,
}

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
        }
    }
}

/// min / avg / median / p99 / max of a sample.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Stats {
    pub min: f64,
    pub avg: f64,
    pub median: f64,
    pub p99: f64,
    pub max: f64,
}

impl Stats {
    pub fn of(xs: &[f64]) -> Self {
        if xs.is_empty() {
            return Self::default();
        }
        let mut v = xs.to_vec();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
        Self {
            min: v[0],
            avg: v.iter().sum::<f64>() / v.len() as f64,
            median: at(0.5),
            p99: at(0.99),
            max: v[v.len() - 1],
        }
    }
}

/// What one run did.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    pub seed: u64,
    pub method: Method,
    pub robots: usize,
    pub starts: Vec<String>,
    pub goals: Vec<String>,
    /// Every robot reached its goal, with no collision, before the deadline.
    pub success: bool,
    pub robots_done: usize,
    /// Robot–robot contacts.
    pub collisions: usize,
    pub wall_contacts: usize,
    pub infeasible_solves: usize,
    pub capped_solves: usize,
    /// Sim steps in which some robot's disc was outside the areas it held (must be 0).
    pub left_held_areas: usize,
    /// Mean over claim updates of the largest coordinating group `|F|` (method `claim`; for
    /// `never` the groups at the start only, since claims do not follow the robots).
    pub largest_group_mean: f64,
    /// MPC computation time per robot control step (wall clock), ms.
    pub t_mpc_ms: Stats,
    /// Clarabel's own `solve_time` summed over the step's subproblems, ms (reads higher than
    /// `t_mpc_ms`, the wall clock around the whole step; kept for comparison).
    pub t_solver_ms: Stats,
    /// Configuration + MPC + the claim updates of the step, per robot control step, ms.
    pub t_total_ms: Stats,
    /// Sim time at which each robot arrived, s.
    pub arrival_s: Vec<Option<f64>>,
    /// Sim time until the last robot arrived, s (the run's task time `T_1`).
    pub t_task_s: Option<f64>,
    #[serde(skip)]
    pub trajectories: Vec<Vec<Vec2>>,
    #[serde(skip)]
    pub contact_points: Vec<Vec2>,
}

/// Why a run could not start.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(
        "the map has {stations} stations for {robots} robots: each needs its own start and goal"
    )]
    TooFewStations { stations: usize, robots: usize },
    #[error("no feasible instance of {robots} robots drawn in {attempts} attempts (seed {seed})")]
    NoFeasibleInstance {
        robots: usize,
        attempts: usize,
        seed: u64,
    },
}

fn disc_clear_of(poly: &[Vec2], c: Vec2, r: f64) -> bool {
    if convex_contains(poly, c) {
        return false;
    }
    let n = poly.len();
    (0..n).all(|i| distance_to_segment(c, poly[i], poly[(i + 1) % n]) >= r - 1e-9)
}

/// Draws a feasible instance for `cfg.robots` robots with `cfg.seed` and runs it to the end.
pub fn run(map: &SemanticMap, cfg: &RunConfig) -> Result<RunResult, RunError> {
    let stations = instance::candidate_areas(map);
    if stations.len() < cfg.robots {
        return Err(RunError::TooFewStations {
            stations: stations.len(),
            robots: cfg.robots,
        });
    }
    let mut rng = fastrand::Rng::with_seed(cfg.seed);
    const ATTEMPTS: usize = 1000;
    let inst = (0..ATTEMPTS)
        .find_map(|_| {
            let (s, g) = instance::draw(&stations, cfg.robots, &mut rng)?;
            instance::check(map, &s, &g, cfg.claims.budget_states).ok()
        })
        .ok_or(RunError::NoFeasibleInstance {
            robots: cfg.robots,
            attempts: ATTEMPTS,
            seed: cfg.seed,
        })?;
    let n = cfg.robots;
    let routes: Vec<(Vec<AreaId>, Vec<InterfaceId>)> = inst
        .starts
        .iter()
        .zip(&inst.goals)
        .map(|(s, g)| {
            map.route(*s, *g)
                .map(|r| (r.areas, r.interfaces))
                .unwrap_or_else(|_| (vec![*s], vec![]))
        })
        .collect();
    let ctx = Ctx::new(
        map,
        routes.iter().map(|r| r.0.clone()).collect(),
        cfg.claims,
    );
    let mut claims = Claims::new(&ctx);
    let mut group_sizes = vec![update(&ctx, &mut claims).largest_group() as f64];

    let goal_pt: Vec<Vec2> = inst.goals.iter().map(|g| map.area(*g).centroid).collect();
    let starts: Vec<Pose2> = routes
        .iter()
        .map(|(areas, ifaces)| {
            let c = map.area(areas[0]).centroid;
            let toward = ifaces.first().map_or(c, |i| map.interface(*i).midpoint());
            let d = toward - c;
            Pose2::new(c.x, c.y, if d.norm() > 1e-9 { d.y.atan2(d.x) } else { 0.0 })
        })
        .collect();
    let mut world = World::new(map, &starts, cfg.sim);
    let mut mpcs: Vec<Mpc> = (0..n).map(|_| Mpc::new(cfg.mpc)).collect();
    let radius = cfg.sim.base.radius_m;
    let clearance = cfg.mpc.r_soft_m + 0.05;
    let ticks_per_control = (cfg.mpc.dt_s / cfg.sim.dt_s).round().max(1.0) as usize;
    let max_ticks = (cfg.max_time_s / cfg.sim.dt_s).ceil() as usize;

    let mut arrival: Vec<Option<f64>> = vec![None; n];
    let mut trajectories: Vec<Vec<Vec2>> = starts.iter().map(|p| vec![p.position()]).collect();
    let (mut t_mpc, mut t_solver, mut t_total) = (Vec::new(), Vec::new(), Vec::new());
    let (mut infeasible, mut capped, mut left_held) = (0, 0, 0);
    let mut claim_time_s = vec![0.0; n];
    // Method `never`: each robot's area index, following its position.
    let mut k_phys = vec![0usize; n];

    for tick in 0..max_ticks {
        if tick % ticks_per_control == 0 {
            for i in 0..n {
                let now = world.time_s();
                if arrival[i].is_some() {
                    let _ = world.command(
                        i,
                        Command {
                            v_mps: 0.0,
                            omega_radps: 0.0,
                            stamp_s: now,
                        },
                    );
                    continue;
                }
                let started = Instant::now();
                let (Ok(obs), Ok((v, _))) = (world.observe(i), world.velocity(i)) else {
                    continue;
                };
                let last = routes[i].0.len() - 1;
                let (k, held_to) = match cfg.method {
                    Method::Claim => (claims.k(i), claims.held_to(i)),
                    Method::Never => (k_phys[i], last),
                };
                let holding = Holding {
                    route: &routes[i].0,
                    interfaces: &routes[i].1,
                    k,
                    held_to,
                };
                let conf = configure(map, holding, obs.position(), goal_pt[i], clearance);
                let held = &routes[i].0[k..=held_to];
                let limit = held
                    .iter()
                    .map(|a| map.area(*a).speed_limit_mps)
                    .fold(f64::INFINITY, f64::min);
                let mpc_started = Instant::now();
                let out = mpcs[i].step(&MpcInput {
                    state: [obs.x_m, obs.y_m, obs.heading_rad, v],
                    path: &conf.path,
                    speed_limit_mps: &[limit],
                    walls: &conf.walls,
                });
                // Wall-clock time of the whole MPC step (linearisation, assembly, solves): the
                // paper's T_mpc. (Clarabel's own `solve_time` reads higher than this.)
                t_mpc.push(mpc_started.elapsed().as_secs_f64() * 1e3);
                t_solver.push(out.solve_time_s * 1e3);
                match out.status {
                    MpcStatus::Solved => {}
                    MpcStatus::Infeasible => infeasible += 1,
                    MpcStatus::TimeCapped => capped += 1,
                }
                let _ = world.command(
                    i,
                    Command {
                        v_mps: out.v_mps,
                        omega_radps: out.omega_radps,
                        stamp_s: now,
                    },
                );
                t_total.push((started.elapsed().as_secs_f64() + claim_time_s[i]) * 1e3);
                claim_time_s[i] = 0.0;
            }
        }
        world.step();
        for i in 0..n {
            let Ok(pose) = world.pose(i) else { continue };
            let p = pose.position();
            trajectories[i].push(p);
            let route = &routes[i].0;
            if cfg.method == Method::Never {
                // No claims: the area index just follows the robot.
                while k_phys[i] + 1 < route.len()
                    && disc_clear_of(&map.area(route[k_phys[i]]).polygon, p, radius)
                    && convex_contains(&map.area(route[k_phys[i] + 1]).polygon, p)
                {
                    k_phys[i] += 1;
                }
                if arrival[i].is_none()
                    && k_phys[i] + 1 == route.len()
                    && p.distance(goal_pt[i]) < 0.15
                    && world.velocity(i).is_ok_and(|(v, _)| v.abs() < 0.05)
                {
                    arrival[i] = Some(world.time_s());
                }
                continue;
            }
            // Cross (and release) while the disc has fully left the current area.
            while claims.can_move(i) {
                let (here, next) = (route[claims.k(i)], route[claims.k(i) + 1]);
                if !(disc_clear_of(&map.area(here).polygon, p, radius)
                    && convex_contains(&map.area(next).polygon, p))
                {
                    break;
                }
                let started = Instant::now();
                if claims.cross(&ctx, i).is_err() {
                    break;
                }
                group_sizes.push(update(&ctx, &mut claims).largest_group() as f64);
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
            if arrival[i].is_none()
                && claims.is_done(&ctx, i)
                && p.distance(goal_pt[i]) < 0.15
                && world.velocity(i).is_ok_and(|(v, _)| v.abs() < 0.05)
            {
                arrival[i] = Some(world.time_s());
            }
        }
        if arrival.iter().all(Option::is_some) {
            break;
        }
    }
    let m = world.metrics();
    let contact_points = world
        .contacts()
        .iter()
        .filter(|c| matches!(c.kind, ContactKind::Robot { .. }))
        .filter_map(|c| {
            trajectories[c.robot]
                .get((c.time_s / cfg.sim.dt_s).round() as usize)
                .copied()
        })
        .collect();
    let robots_done = arrival.iter().filter(|a| a.is_some()).count();
    let t_task_s = if robots_done == n {
        arrival.iter().flatten().copied().reduce(f64::max)
    } else {
        None
    };
    let names = |v: &[AreaId]| v.iter().map(|a| map.area(*a).name.clone()).collect();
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
        largest_group_mean: group_sizes.iter().sum::<f64>() / group_sizes.len() as f64,
        t_mpc_ms: Stats::of(&t_mpc),
        t_solver_ms: Stats::of(&t_solver),
        t_total_ms: Stats::of(&t_total),
        arrival_s: arrival,
        t_task_s,
        trajectories,
        contact_points,
    })
}
