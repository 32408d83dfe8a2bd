//! The fleet run continuously in process: tasks keep coming, the dispatcher
//! ([`claimnav_coordinator::lifelong::Dispatcher`]) gives them to free robots, each robot's MPC
//! drives its current route, the simulator closes the loop, for a given span of sim time.
//!
//! Memory stays bounded however long it runs: timings and task latencies go into fixed-size
//! [`Histogram`]s, no trajectory is kept, and the dispatcher keeps only its last finished
//! tasks. The run stops as a failure when the fleet *stalls*: no robot crossed an interface
//! and no task changed state for [`LifelongConfig::stall_s`] of sim time while tasks were
//! open.

use std::collections::BTreeMap;
use std::time::Instant;

use claimnav_agent::Mpc;
use claimnav_agent::config::has_crossed;
use claimnav_coordinator::lifelong::{Dispatcher, Fleet, TaskState, source};
use claimnav_coordinator::{ClaimParams, instance};
use claimnav_map::geometry::disc_in_union;
use claimnav_map::{AreaId, SemanticMap, Vec2, robot};
use claimnav_sim::{Command, Pose2, World};
use serde::Serialize;

use crate::closed_loop::{RunConfig, RunError, act, neighbour_walls, prepare};
use crate::result::{Histogram, Method, Spread, Stats};
use crate::waits::{AreaWait, ByCause, WaitLog, cause};

use claimnav_coordinator::asking::ExitWaits;
pub use claimnav_coordinator::lifelong::NUDGE_AFTER_S;

pub use claimnav_coordinator::lifelong::source::{Planned, Tasks};

/// A lifelong run: the closed loop's configuration (its `max_time_s` unused), the span of sim
/// time, the task source.
#[derive(Debug, Clone)]
pub struct LifelongConfig {
    pub run: RunConfig,
    pub duration_s: f64,
    pub tasks: Tasks,
    /// No progress for this long while tasks are open is a stall, s of sim time.
    pub stall_s: f64,
    /// Where the robots start (`None`: distinct random stations drawn with the seed).
    pub starts: Option<Vec<AreaId>>,
}

impl LifelongConfig {
    pub fn new(robots: usize, seed: u64, duration_s: f64, tasks: Tasks) -> Self {
        Self {
            run: RunConfig::new(robots, seed),
            duration_s,
            tasks,
            stall_s: claimnav_coordinator::lifelong::STALL_AFTER_S,
            starts: None,
        }
    }
}

/// Why the fleet stalled: when, and where every robot was.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stall {
    pub t_s: f64,
    pub open_tasks: usize,
    pub robots: Vec<String>,
}

/// What a lifelong run did (`--json` of `sim --lifelong`).
#[derive(Debug, Clone, Serialize)]
pub struct LifelongResult {
    pub seed: u64,
    pub method: Method,
    pub robots: usize,
    /// Where the robots started.
    pub starts: Vec<String>,
    /// Sim time run, s (the duration asked, or less after a stall).
    pub duration_s: f64,
    /// No stall, no collision, and some task done.
    pub success: bool,
    pub tasks_submitted: u64,
    /// Tasks done (a patrol's every lap counts).
    pub tasks_done: u64,
    /// Of those, by robot: a robot starved by the others shows here.
    pub tasks_done_by_robot: Vec<u64>,
    pub tasks_failed: u64,
    pub throughput_per_h: f64,
    /// The rate the same tasks would be done at if every robot drove its own alone, back to
    /// back (each leg timed alone, from station to station, with the same controller):
    /// `Σ_robots tasks / (Σ leg times + dwells) × 3600`. `None` when no task was done.
    pub solo_throughput_per_h: Option<f64>,
    /// `throughput_per_h / solo_throughput_per_h`.
    pub throughput_ratio: Option<f64>,
    /// Submitted to done, s.
    pub task_latency_s: Option<Spread>,
    /// Share of robot-time with no task (free, or moving out of the way), %.
    pub idle_pct: f64,
    /// Share of robot-time spent waiting for a grant (stopped or braking at the end of its
    /// held areas, [`crate::waits`]), %: with `idle_pct`, where the time the fleet loses
    /// against driving alone goes.
    pub wait_pct: f64,
    /// Each robot's mean wait over the run by why its next area was not granted, s.
    pub wait_by_cause_s: Option<ByCause>,
    /// The areas waited for, longest total wait first.
    pub waits: Vec<AreaWait>,
    /// Routes adopted (task legs, move-outs, steps aside).
    pub routes_adopted: u64,
    /// Idle robots sent out of the way (and robots that stepped aside for them).
    pub moved_out: u64,
    /// Areas granted to robots that had waited [`NUDGE_AFTER_S`] at the end of their claims.
    pub nudges: u64,
    /// Routes changed mid-way (around a closed area or a dead robot).
    pub reroutes: u64,
    /// Legs not adopted at once, by reason (tried again once the fleet changes).
    pub refused: BTreeMap<String, u64>,
    /// 0 or 1: the run ended in a stall ([`Stall`]).
    pub stalled: u64,
    pub stall: Option<Stall>,
    pub collisions: usize,
    pub wall_contacts: usize,
    pub infeasible_solves: usize,
    pub capped_solves: usize,
    /// Sim steps at which a robot's disc was not inside the areas it held.
    pub left_held_areas: usize,
    pub t_mpc_ms: Option<Stats>,
    /// Control steps taken.
    pub control_steps: u64,
}

/// Each leg's time when driven alone, memoised by (from, to).
struct SoloLegs<'a> {
    map: &'a SemanticMap,
    cfg: RunConfig,
    times: BTreeMap<(AreaId, AreaId, Option<i32>), Option<f64>>,
}

/// Headings at the start of a solo leg are taken in bins this wide, rad (15°): legs that start
/// in one bin share one timing.
const SOLO_HEADING_BIN_RAD: f64 = std::f64::consts::PI / 12.0;

/// The bin of a heading (`None`: facing the first interface, as a fleet's robots start).
fn heading_bin(heading_rad: Option<f64>) -> Option<i32> {
    heading_rad.map(|h| {
        let bins = (std::f64::consts::TAU / SOLO_HEADING_BIN_RAD).round() as i32;
        ((h / SOLO_HEADING_BIN_RAD).round() as i32).rem_euclid(bins)
    })
}

impl SoloLegs<'_> {
    /// The time of the leg `from` → `to` driven alone, starting at rest at `from`'s centroid
    /// facing `heading_rad` (the heading the fleet's robot had when the leg began: a robot that
    /// drove into a dock alone faces into it too, and turns before it leaves) or, without one,
    /// facing the leg's first interface.
    fn time_s(
        &mut self,
        from: AreaId,
        to: AreaId,
        heading_rad: Option<f64>,
    ) -> Result<Option<f64>, RunError> {
        if from == to {
            return Ok(Some(0.0));
        }
        let bin = heading_bin(heading_rad);
        if let Some(t) = self.times.get(&(from, to, bin)) {
            return Ok(*t);
        }
        let Ok(route) = self.map.route(from, to) else {
            self.times.insert((from, to, bin), None);
            return Ok(None);
        };
        let c = self.map.area(to).centroid;
        let mut start = instance::start_pose(self.map, from, route.interfaces.first().copied());
        if let Some(b) = bin {
            start[2] = f64::from(b) * SOLO_HEADING_BIN_RAD;
        }
        let drawn = instance::Drawn {
            instance: instance::Instance {
                starts: vec![from],
                goals: vec![to],
                routes: vec![route.areas.clone()],
            },
            start_poses: vec![start],
            goal_points: vec![[c.x, c.y]],
            routes: vec![(route.areas, route.interfaces)],
        };
        let alone = RunConfig {
            robots: 1,
            solo: false,
            record: false,
            method: Method::Claim,
            ..self.cfg
        };
        let t = crate::closed_loop::run_instance(self.map, &drawn, &alone)?.arrival_s[0];
        self.times.insert((from, to, bin), t);
        Ok(t)
    }
}

/// Runs the fleet for `cfg.duration_s` of sim time (or to a stall). Methods `claim` and
/// `exclusive` (robots drive on claims; tasks need the claim state).
pub fn run_lifelong(map: &SemanticMap, cfg: &LifelongConfig) -> Result<LifelongResult, RunError> {
    run_lifelong_observed(map, cfg, &mut |_| {})
}

/// [`run_lifelong`], calling `observe` with the sim time at every control step (how the
/// command line samples its memory after the first minute).
pub fn run_lifelong_observed(
    map: &SemanticMap,
    cfg: &LifelongConfig,
    observe: &mut dyn FnMut(f64),
) -> Result<LifelongResult, RunError> {
    let rc = &cfg.run;
    if !rc.method.uses_claims() {
        return Err(RunError::Unsupported(format!(
            "lifelong runs drive on claims: method {} has none",
            rc.method.name()
        )));
    }
    let starts = match &cfg.starts {
        Some(s) => s.clone(),
        None => source::draw_starts(map, rc.robots, rc.seed).map_err(RunError::Draw)?,
    };
    let n = starts.len();
    let params = ClaimParams {
        sharing: rc.claims.sharing && rc.method == Method::Claim,
        ..rc.claims
    };
    let mut fleet = Fleet::new(map, &starts, params)
        .map_err(|e| RunError::Unsupported(format!("starts: {e}")))?;
    let mut dispatch = Dispatcher::new(n);
    let start_poses: Vec<Pose2> = starts
        .iter()
        .map(|&s| {
            let c = map.area(s).centroid;
            Pose2::new(c.x, c.y, 0.0)
        })
        .collect();
    let mut world = World::new(map, &start_poses, rc.sim);
    let mut mpcs: Vec<Mpc> = (0..n).map(|_| Mpc::new(rc.mpc)).collect::<Result<_, _>>()?;
    let radius = rc.sim.base.radius_m;
    let ticks_per_control = (rc.mpc.dt_s / rc.sim.dt_s).round().max(1.0) as usize;
    let max_ticks = (cfg.duration_s / rc.sim.dt_s).ceil() as usize;
    let control_dt_s = ticks_per_control as f64 * rc.sim.dt_s;
    let goal_point = |fleet: &Fleet<'_>, i: usize| map.area(fleet.goal(i)).centroid;

    let mut source = source::Source::new(map, n, &cfg.tasks, rc.seed);
    let mut t_mpc = Histogram::new();
    let mut latency = Histogram::new();
    let (mut infeasible, mut capped, mut left_held) = (0, 0, 0);
    let (mut submitted, mut done, mut failed) = (0u64, 0u64, 0u64);
    let (mut adopted, mut moved_out) = (0u64, 0u64);
    let mut refused: BTreeMap<String, u64> = BTreeMap::new();
    let mut idle_robot_s = 0.0;
    let mut control_steps = 0u64;
    let mut last_progress_s = 0.0;
    let mut stall = None;
    let mut measured_before: Vec<Vec2> = start_poses.iter().map(|p| p.position()).collect();
    let mut measured_now = measured_before.clone();
    // Per task: the legs driven for it since its last lap (from, to); per robot: tasks done
    // and the time they would take alone.
    let mut legs: BTreeMap<u64, Vec<(AreaId, AreaId, Option<f64>)>> = BTreeMap::new();
    let mut from_area: Vec<AreaId> = starts.clone();
    let mut solo = SoloLegs {
        map,
        cfg: *rc,
        times: BTreeMap::new(),
    };
    let mut exit_waits = ExitWaits::new(n);
    let mut waits = WaitLog::new(n);
    let mut done_by_robot = vec![0u64; n];
    let mut nudges = 0u64;
    let mut solo_busy_s = vec![0.0; n];
    let mut solo_tasks = vec![0u64; n];

    for tick in 0..max_ticks {
        if tick % ticks_per_control == 0 {
            // The control step's time as the coordinator process reckons it (step × period),
            // not the sim's sum of ticks: a dwell then ends at the same step in both.
            let now = (tick / ticks_per_control) as f64 * control_dt_s;
            observe(now);
            control_steps += 1;
            measured_before.clone_from(&measured_now);
            let fed = source.feed(&fleet, &mut dispatch, now);
            submitted += fed.submitted;
            failed += fed.refused;
            let goals: Vec<AreaId> = (0..n).map(|i| fleet.goal(i)).collect();
            // Who stands at the end of its route now (a route the tick replaces is no longer
            // idle, so this is only read of robots whose route stays).
            let arrived: Vec<bool> = (0..n)
                .map(|i| world.at_goal(i, goal_point(&fleet, i)))
                .collect();
            let report = dispatch.tick(&mut fleet, now, |i| arrived[i]);
            adopted += report.routes_adopted as u64;
            moved_out += report.moved_out as u64;
            for (k, v) in &report.refused {
                *refused.entry((*k).to_owned()).or_default() += *v as u64;
            }
            for i in 0..n {
                if fleet.goal(i) != goals[i] {
                    // A new route: a task leg (kept for the solo time) or a move-out.
                    // Solo legs run from task station to task station: a move-out between
                    // is the fleet's cost, not the task's.
                    if let Some(id) = dispatch.task_of(i).filter(|_| !dispatch.is_moving_out(i)) {
                        // Alone, the robot would stand at the leg's first station as it does
                        // now (facing the way it came in); after a move-out it does not stand
                        // there, and the leg is timed from facing its way out.
                        let here = fleet.route(i).0.first() == Some(&from_area[i]);
                        let heading = world.pose(i).ok().filter(|_| here).map(|p| p.heading_rad);
                        legs.entry(id)
                            .or_default()
                            .push((from_area[i], fleet.goal(i), heading));
                        from_area[i] = fleet.goal(i);
                    }
                }
                if dispatch.task_of(i).is_none() || dispatch.is_moving_out(i) {
                    idle_robot_s += control_dt_s;
                }
            }
            if !report.changes.is_empty() {
                last_progress_s = now;
            }
            for ch in &report.changes {
                match ch.state {
                    TaskState::Done => {
                        done += 1;
                        if let Some(r) = ch.robot {
                            done_by_robot[r] += 1;
                        }
                        let task = dispatch.task(ch.task);
                        if let (Some(t), Some(r)) = (task, ch.robot) {
                            latency.add(ch.latency_s.unwrap_or(f64::NAN));
                            let dwell = t.spec.dwell_s;
                            let mut busy = 0.0;
                            let mut all = true;
                            for (a, b, heading) in legs.remove(&ch.task).unwrap_or_default() {
                                match solo.time_s(a, b, heading)? {
                                    Some(s) => busy += s + dwell,
                                    None => all = false,
                                }
                            }
                            if all {
                                solo_busy_s[r] += busy;
                                solo_tasks[r] += 1;
                            }
                        }
                    }
                    TaskState::Failed => failed += 1,
                    _ => {}
                }
            }
            if dispatch.open() > 0 && now - last_progress_s > cfg.stall_s {
                stall = Some(Stall {
                    t_s: now,
                    open_tasks: dispatch.open(),
                    robots: (0..n)
                        .map(|i| {
                            format!(
                                "robot {i} in \"{}\" holding to \"{}\", bound for \"{}\"",
                                map.area(fleet.area(i)).name,
                                map.area(fleet.ctx().table.route(i)[fleet.claims().held_to(i)])
                                    .name,
                                map.area(fleet.goal(i)).name
                            )
                        })
                        .collect(),
                });
                break;
            }
            // A robot that has waited at the end of its claims for NUDGE_AFTER_S asks for its
            // next area with the full schedule search (`policy::nudge`): in a fleet that never
            // drains, the progress fallback (when nobody can move) would never reach it.
            for i in 0..n {
                let (Ok(pose), Ok((v, _))) = (world.pose(i), world.velocity(i)) else {
                    continue;
                };
                let (areas, ifaces) = fleet.route(i);
                let holding = claimnav_agent::Holding {
                    route: areas,
                    interfaces: ifaces,
                    k: fleet.claims().k(i),
                    held_to: fleet.claims().held_to(i),
                };
                let wait = claimnav_agent::config::waiting_for(
                    map,
                    holding,
                    pose.position(),
                    v,
                    rc.mpc.v_max_mps,
                )
                .map(|a| (a, cause(fleet.ctx(), fleet.claims(), i)));
                waits.observe(map, i, wait, control_dt_s);
                let at_exit = claimnav_agent::config::at_closed_exit(
                    map,
                    holding,
                    pose.position(),
                    v,
                    rc.mpc.v_max_mps,
                );
                exit_waits.observe(i, at_exit, control_dt_s);
            }
            for i in exit_waits.asking(|i| fleet.stuck(i)) {
                let version = fleet.version();
                if exit_waits.may_ask(i, version) {
                    let granted = fleet.nudge(i);
                    exit_waits.answered(i, granted, version);
                    nudges += u64::from(granted);
                }
            }
            for i in 0..n {
                let goal = goal_point(&fleet, i);
                let parked = fleet.is_idle(i) && world.at_goal(i, goal);
                if parked {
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
                let (areas, ifaces) = fleet.route(i);
                let route = (areas.to_vec(), ifaces.to_vec());
                let (k, held_to) = (fleet.claims().k(i), fleet.claims().held_to(i));
                let Some(mut p) = prepare(
                    map,
                    &mut world,
                    i,
                    &route,
                    k,
                    held_to,
                    goal,
                    robot::PATH_CLEARANCE_M,
                ) else {
                    continue;
                };
                let here = Vec2::new(p.step.state[0], p.step.state[1]);
                measured_now[i] = here;
                p.step.leaders =
                    neighbour_walls(fleet.ctx(), fleet.claims(), i, here, &measured_before);
                let started = Instant::now();
                let out = mpcs[i].step(&p.input())?;
                if out.subproblems > 0 {
                    t_mpc.add(started.elapsed().as_secs_f64() * 1e3);
                }
                act(&mut world, i, &out, now, &mut infeasible, &mut capped);
            }
        }
        world.step();
        for i in 0..n {
            let Ok(pose) = world.pose(i) else { continue };
            let p = pose.position();
            while fleet.claims().can_move(i) {
                let route = fleet.ctx().table.route(i);
                let k = fleet.claims().k(i);
                if !has_crossed(map, route[k], route[k + 1], p, radius) {
                    break;
                }
                if fleet.cross(i).is_err() {
                    break;
                }
                last_progress_s = world.time_s();
            }
            let held = fleet.claims().held(fleet.ctx(), i);
            if !disc_in_union(
                held.iter().map(|a| map.area(*a).polygon.as_slice()),
                p,
                radius,
            ) {
                left_held += 1;
            }
        }
    }
    let duration_s = world.time_s();
    let m = world.metrics();
    let hours = duration_s / 3600.0;
    let throughput_per_h = if hours > 0.0 {
        done as f64 / hours
    } else {
        0.0
    };
    let solo_throughput_per_h = (0..n)
        .filter(|&r| solo_tasks[r] > 0 && solo_busy_s[r] > 0.0)
        .map(|r| solo_tasks[r] as f64 / solo_busy_s[r] * 3600.0)
        .reduce(|a, b| a + b);
    let throughput_ratio = solo_throughput_per_h
        .filter(|s| *s > 0.0)
        .map(|s| throughput_per_h / s);
    let share_pct = |robot_s: f64| {
        if duration_s > 0.0 {
            100.0 * robot_s / (duration_s * n as f64)
        } else {
            0.0
        }
    };
    let (waited_by_robot_s, waits) = waits.finish();
    Ok(LifelongResult {
        seed: rc.seed,
        method: rc.method,
        robots: n,
        starts: starts.iter().map(|a| map.area(*a).name.clone()).collect(),
        duration_s,
        success: stall.is_none() && m.robot_robot_contacts == 0 && done > 0,
        tasks_submitted: submitted,
        tasks_done: done,
        tasks_done_by_robot: done_by_robot,
        tasks_failed: failed,
        throughput_per_h,
        solo_throughput_per_h,
        throughput_ratio,
        task_latency_s: Spread::of(&latency),
        idle_pct: share_pct(idle_robot_s),
        wait_pct: share_pct(waited_by_robot_s.iter().sum()),
        wait_by_cause_s: ByCause::per_robot(&waits, n),
        waits,
        routes_adopted: adopted,
        moved_out,
        nudges,
        reroutes: 0,
        refused,
        stalled: u64::from(stall.is_some()),
        stall,
        collisions: m.robot_robot_contacts,
        wall_contacts: m.robot_wall_contacts + m.off_map_contacts,
        infeasible_solves: infeasible,
        capped_solves: capped,
        left_held_areas: left_held,
        t_mpc_ms: t_mpc.stats(),
        control_steps,
    })
}

/// One row of the lifelong benchmark: a scenario and method over its runs (seeds `seed..`).
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    pub scenario: String,
    pub method: Method,
    pub robots: usize,
    pub runs: usize,
    pub duration_s: f64,
    /// Means over the runs (`None`: no run measured it).
    pub tasks_done: f64,
    pub throughput_per_h: f64,
    pub solo_throughput_per_h: Option<f64>,
    pub throughput_ratio: Option<f64>,
    pub latency_median_s: Option<f64>,
    pub latency_p95_s: Option<f64>,
    pub idle_pct: f64,
    pub wait_pct: f64,
    /// The areas waited for over the runs, longest total wait first.
    pub waits: Vec<AreaWait>,
    /// Sums over the runs.
    pub stalls: u64,
    pub collisions: usize,
    pub left_held_areas: usize,
    pub moved_out: u64,
    pub nudges: u64,
}

impl BenchRow {
    fn of(scenario: &str, results: &[LifelongResult]) -> Option<Self> {
        let first = results.first()?;
        let k = results.len() as f64;
        let mean = |f: &dyn Fn(&LifelongResult) -> f64| results.iter().map(f).sum::<f64>() / k;
        let mean_of = |f: &dyn Fn(&LifelongResult) -> Option<f64>| {
            let v: Vec<f64> = results.iter().filter_map(f).collect();
            crate::result::mean(&v)
        };
        Some(Self {
            scenario: scenario.to_owned(),
            method: first.method,
            robots: first.robots,
            runs: results.len(),
            duration_s: mean(&|r| r.duration_s),
            tasks_done: mean(&|r| r.tasks_done as f64),
            throughput_per_h: mean(&|r| r.throughput_per_h),
            solo_throughput_per_h: mean_of(&|r| r.solo_throughput_per_h),
            throughput_ratio: mean_of(&|r| r.throughput_ratio),
            latency_median_s: mean_of(&|r| r.task_latency_s.map(|s| s.median)),
            latency_p95_s: mean_of(&|r| r.task_latency_s.map(|s| s.p95)),
            idle_pct: mean(&|r| r.idle_pct),
            wait_pct: mean(&|r| r.wait_pct),
            waits: crate::waits::merge(results.iter().map(|r| r.waits.as_slice())),
            stalls: results.iter().map(|r| r.stalled).sum(),
            collisions: results.iter().map(|r| r.collisions).sum(),
            left_held_areas: results.iter().map(|r| r.left_held_areas).sum(),
            moved_out: results.iter().map(|r| r.moved_out).sum(),
            nudges: results.iter().map(|r| r.nudges).sum(),
        })
    }
}

/// Every scenario × method × run (seed `template.run.seed + r`), on `jobs` threads; one row
/// per scenario and method.
pub fn bench(
    scenarios: &[crate::bench::Scenario],
    methods: &[Method],
    runs: usize,
    template: &LifelongConfig,
    jobs: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<BenchRow>, RunError> {
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let work: Vec<(usize, usize, usize)> = (0..scenarios.len())
        .flat_map(|s| (0..runs).flat_map(move |r| (0..methods.len()).map(move |m| (s, m, r))))
        .collect();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    type Outcomes = BTreeMap<(usize, usize, usize), Result<LifelongResult, RunError>>;
    let results: Mutex<Outcomes> = Mutex::new(BTreeMap::new());
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, work.len().max(1)) {
            scope.spawn(|| {
                while let Some(&(s, m, r)) = work.get(next.fetch_add(1, Ordering::Relaxed)) {
                    let seed = template.run.seed + r as u64;
                    let mut cfg = template.clone();
                    cfg.run.method = methods[m];
                    cfg.run.robots = scenarios[s].robots;
                    cfg.run.seed = seed;
                    cfg.run.sim.seed = seed;
                    let out = run_lifelong(&scenarios[s].map, &cfg);
                    if let Ok(mut map) = results.lock() {
                        map.insert((s, m, r), out);
                    }
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1, work.len());
                }
            });
        }
    });
    let mut results = results.into_inner().unwrap_or_else(|e| e.into_inner());
    let mut rows = Vec::new();
    for (s, sc) in scenarios.iter().enumerate() {
        for m in 0..methods.len() {
            let mut of_row = Vec::with_capacity(runs);
            for r in 0..runs {
                if let Some(out) = results.remove(&(s, m, r)) {
                    of_row.push(out?);
                }
            }
            rows.extend(BenchRow::of(&sc.name, &of_row));
        }
    }
    Ok(rows)
}

/// The lifelong benchmark as a Markdown table.
pub fn bench_markdown(rows: &[BenchRow]) -> String {
    let num = |x: Option<f64>, d: usize| x.map_or_else(|| "n/a".to_owned(), |x| format!("{x:.d$}"));
    let mut out = String::from(
        "| scenario | method | robots | runs | sim time s | tasks done | tasks/h | alone tasks/h | ratio | latency median s | latency p95 s | idle % | waiting % | stalls | collisions | outside held | moved out | nudges |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        out.push_str(&format!(
            "| {} | {} | {} | {} | {:.0} | {:.1} | {:.0} | {} | {} | {} | {} | {:.1} | {:.1} | {} | {} | {} | {} | {} |\n",
            r.scenario,
            r.method.name(),
            r.robots,
            r.runs,
            r.duration_s,
            r.tasks_done,
            r.throughput_per_h,
            num(r.solo_throughput_per_h, 0),
            num(r.throughput_ratio, 2),
            num(r.latency_median_s, 1),
            num(r.latency_p95_s, 1),
            r.idle_pct,
            r.wait_pct,
            r.stalls,
            r.collisions,
            r.left_held_areas,
            r.moved_out,
            r.nudges,
        ));
    }
    let waited: Vec<&BenchRow> = rows.iter().filter(|r| !r.waits.is_empty()).collect();
    if !waited.is_empty() {
        out.push_str(
            "\n**Where robots waited for a grant: each robot's wait by why its next area was not \
             granted (another robot holds it passing another way and is in it or next to it; \
             holds it two or more areas short of it; nobody holds it; holds it passing the same \
             way), s per robot, and the areas with the longest total wait over the runs, s \
             (episodes)**\n\n| scenario | method | other way / early / not granted / same way | \
             areas |\n|---|---|---|---|\n",
        );
        for r in waited {
            let causes = ByCause::per_robot(&r.waits, r.robots * r.runs).map_or_else(
                || "n/a".to_owned(),
                |c| {
                    format!(
                        "{:.0} / {:.0} / {:.0} / {:.0}",
                        c.held_other_way_s, c.held_early_s, c.not_granted_s, c.held_same_way_s
                    )
                },
            );
            out.push_str(&format!(
                "| {} | {} | {} | {} |\n",
                r.scenario,
                r.method.name(),
                causes,
                crate::waits::longest(&r.waits, 5)
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed setup should panic

    use super::*;

    /// A robot that drove into a dock alone faces into it, and turns before it can leave: the
    /// alone time of the next leg counts that turn when the leg starts from the heading the
    /// fleet's robot arrived with, and not when it starts facing the way out.
    #[test]
    fn a_solo_leg_from_a_dock_counts_the_turn_a_robot_that_drove_in_must_make() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/s2.toml");
        let map = SemanticMap::load(path).unwrap();
        let id = |n: &str| map.area_by_name(n).unwrap();
        let mut solo = SoloLegs {
            map: &map,
            cfg: RunConfig::new(1, 1),
            times: BTreeMap::new(),
        };
        let (dock, to) = (id("N0"), id("N2"));
        let route = map.route(dock, to).unwrap();
        let facing_out = instance::start_pose(&map, dock, route.interfaces.first().copied())[2];
        let out = solo.time_s(dock, to, None).unwrap().expect("arrives");
        let same = solo
            .time_s(dock, to, Some(facing_out))
            .unwrap()
            .expect("arrives");
        let turned = solo
            .time_s(dock, to, Some(facing_out + std::f64::consts::PI))
            .unwrap()
            .expect("arrives");
        assert!(
            (same - out).abs() < 0.3,
            "facing out either way: {same} vs {out} s"
        );
        assert!(turned > out + 0.5, "a half turn first: {turned} vs {out} s");
        assert_eq!(solo.times.len(), 3, "one timing per heading bin");
    }
}
