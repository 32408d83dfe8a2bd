//! The sim process: owns the simulated world ([`claimnav_sim::World`]); in lockstep (the
//! default) publishes every robot's pose at each control step, waits for every agent's command
//! for that step and integrates; at wall-clock pace (`realtime`) integrates on its own 50 Hz
//! clock and observes each robot once a control period at the robot's own tick
//! ([`realtime_loop`]); at the end collects every process's report.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use crate::error::{Error, Result};
use claimnav_map::SemanticMap;
use claimnav_protocol::PROTOCOL_VERSION;
use claimnav_protocol::keys::RobotTopic;
use claimnav_protocol::msg::{
    AgentReport, Command, CoordinatorReport, Finished, Hello, Method, Pose, Role, SolveOutcome,
};
use claimnav_sim::{Pose2, SimParams, World};
use serde::{Deserialize, Serialize};

use crate::ros::RosGraph;
use crate::transport::{Bus, Liveness, Transport, cpu_time_s, decode_sample};
use claimnav_protocol::ros;

#[derive(Debug, Clone)]
pub struct SimConfig {
    pub transport: Transport,
    pub fleet: String,
    pub sim: SimParams,
    /// Run at wall-clock pace: a command that misses its control period is not waited for.
    pub realtime: bool,
    /// How long to wait for the coordinator and every agent, and for a missing command.
    pub patience: Duration,
    /// Recorders to wait for before the first step (`claimnav run --record`): each declares
    /// its liveliness token once it hears every agent, so it misses none of the run.
    pub watchers: usize,
    /// Every robot a ROS 2 base on this ROS graph (always at wall-clock pace).
    pub ros: Option<RosSim>,
}

/// The sim's robots as ROS 2 bases over rmw_zenoh: robot `i` is node `base` in namespace
/// `/robot_<i>` ([`claimnav_protocol::ros::robot_namespace`]); it publishes `odom`
/// (`nav_msgs/msg/Odometry`, frame `odom`, which is the map's frame, child `base_link`) once per
/// control period and drives by the newest `cmd_vel` (`geometry_msgs/msg/Twist`) it has heard,
/// braking to a stop when none came for the base's watchdog time (0.5 s).
#[derive(Debug, Clone)]
pub struct RosSim {
    /// The ROS graph's endpoints (the agents connect to where the sim listens).
    pub transport: Transport,
    pub domain: u32,
}

/// Waits until `n` recorders' liveliness tokens are there (a recorder declares its token once it
/// hears every agent, so the run's first step is recorded).
async fn wait_for_watchers(bus: &Bus, n: usize, patience: Duration) -> Result<()> {
    let sub = bus.liveliness(&bus.keys.alive_recorders()).await?;
    let mut seen = BTreeSet::new();
    let deadline = tokio::time::Instant::now() + patience;
    while seen.len() < n {
        tokio::select! {
            s = sub.recv_async() => {
                let Ok(s) = s else {
                    return Err(Error::zenoh("receiving", "the session closed"));
                };
                if s.kind() == zenoh::sample::SampleKind::Put {
                    seen.insert(s.key_expr().as_str().to_owned());
                }
            }
            _ = tokio::time::sleep_until(deadline) => {
                return Err(Error::Timeout {
                    what: format!("{} of {n} recorders ready", seen.len()),
                    after: patience,
                    hint: " (a recorder connects to the coordinator, this sim and every agent)".into(),
                });
            }
        }
    }
    Ok(())
}

/// A pose whose command has not come is published again after this long.
const RESEND: Duration = Duration::from_millis(30);

/// How long the run goes on for a gone agent's robot once every other robot has arrived
/// (wall clock, from the moment the agent went away): two Zenoh leases.
pub const REVIVE_GRACE: Duration = Duration::from_secs(20);

/// What the run did, as the sim saw it, with every process's report.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SimOutcome {
    pub seed: u64,
    pub map_source: String,
    pub method: Method,
    pub robots: usize,
    pub starts: Vec<String>,
    pub goals: Vec<String>,
    /// Sim time each robot reported arrival, s.
    pub arrival_s: Vec<Option<f64>>,
    pub robot_contacts: usize,
    pub wall_contacts: usize,
    pub steps: u64,
    pub t_end_s: f64,
    pub wall_time_s: f64,
    /// Every robot's path, one point per control period.
    pub trajectories: Vec<Vec<[f64; 2]>>,
    pub contact_points: Vec<[f64; 2]>,
    /// Pose published → command received, per robot step, ms (wall clock).
    pub latency_ms: Vec<f64>,
    /// Commands that missed their control period (`realtime` only).
    pub late_commands: u64,
    /// Commands the sim waited for: one per live robot and control step.
    pub commands_awaited: u64,
    pub agents: Vec<Option<AgentReport>>,
    pub coordinator: Option<CoordinatorReport>,
    pub sim_messages_sent: u64,
    pub sim_bytes_sent: u64,
    pub sim_cpu_s: Option<f64>,
    /// The most resident memory the sim process had, MB.
    pub sim_rss_max_mb: Option<f64>,
    /// Messages the sim's fault injector dropped.
    pub sim_faults_dropped: u64,
    /// Robots whose agent process went away during the run and did not come back.
    pub dead_agents: Vec<u32>,
    /// Robots whose agent went away (a lease expired) and came back.
    pub revived_agents: Vec<u32>,
    /// Commands the sim ignored (undecodable, for an unknown robot, not finite).
    pub sim_rejected_messages: u64,
    /// A run of ROS 2 bases (`--ros`): the odometry messages the sim's bases published.
    pub ros_odometry_sent: Option<u64>,
}

/// The robots whose command for this step has not come although their agent is alive.
fn awaited<'a>(
    got: &'a [Option<Command>],
    dead: &'a BTreeSet<u32>,
) -> impl Iterator<Item = usize> + 'a {
    (0..got.len()).filter(|&i| got[i].is_none() && !dead.contains(&(i as u32)))
}

/// Hellos the sim keeps unread (the newest) while it waits for its setup.
const HELLOS_KEPT: usize = 256;

/// Runs the sim until every robot has arrived or the setup's time limit.
pub async fn run(cfg: SimConfig) -> Result<SimOutcome> {
    use tracing::Instrument as _;
    let span = tracing::info_span!("sim", fleet = %cfg.fleet);
    simulate(cfg).instrument(span).await
}

async fn simulate(cfg: SimConfig) -> Result<SimOutcome> {
    let wall = Instant::now();
    let bus = Bus::open(&cfg.transport, &cfg.fleet).await?;
    let keys = bus.keys.clone();
    let cmd_sub = bus.subscribe(&keys.robot_all(RobotTopic::Cmd)).await?;
    let report_sub = bus.subscribe(&keys.robot_all(RobotTopic::Report)).await?;
    let coord_sub = bus.subscribe(&keys.coordinator_report()).await?;
    // Hellos come before the setup does (an agent that has its setup says hello four times a
    // second): a FIFO not read until the setup comes would fill and block this session's
    // reception, and with it the setup's reply, for good. They repeat, so the newest suffice.
    let hello_sub = bus.subscribe_newest(&keys.hello_all(), HELLOS_KEPT).await?;
    let _alive = bus.alive(Role::Sim, None).await?;
    let setup = bus.fetch_setup(cfg.patience).await?;
    let map = SemanticMap::from_toml_str(&setup.map_toml, &setup.map_source)?;
    let n = setup.tasks.len();
    // Subscribed before the setup (a fleet's commands come only after the sim's first pose),
    // declared once the fleet's size is known (reports, one per agent, are not worth it).
    bus.declare_robot_keys(RobotTopic::Cmd, n).await?;
    let starts: Vec<Pose2> = setup
        .tasks
        .iter()
        .map(|t| Pose2::new(t.start[0], t.start[1], t.start[2]))
        .collect();
    let area_name = |a: Option<&u32>| {
        a.and_then(|&a| map.areas.get(a as usize))
            .map_or_else(String::new, |x| x.name.clone())
    };
    let start_names = setup
        .tasks
        .iter()
        .map(|t| area_name(t.route.first()))
        .collect();
    let goal_names = setup
        .tasks
        .iter()
        .map(|t| area_name(t.route.last()))
        .collect();
    let goals: Vec<claimnav_map::Vec2> = setup
        .tasks
        .iter()
        .map(|t| claimnav_map::Vec2::new(t.goal[0], t.goal[1]))
        .collect();

    // Everyone is there and speaks our protocol.
    let mut agents_seen = BTreeSet::new();
    let mut coordinator_seen = false;
    let mut mismatch: Option<String> = None;
    let deadline = tokio::time::Instant::now() + cfg.patience;
    while !(coordinator_seen && agents_seen.len() == n) {
        let s = tokio::select! {
            s = hello_sub.recv_async() => s,
            _ = tokio::time::sleep_until(deadline) => {
                let missing: Vec<usize> = (0..n).filter(|i| !agents_seen.contains(&(*i as u32))).collect();
                return Err(Error::Timeout {
                    what: format!("not every process said hello: coordinator {}, agents missing: {missing:?}{}", if coordinator_seen { "seen" } else { "missing" }, mismatch.as_deref().map_or(String::new(), |m| format!("; {m}"))),
                    after: cfg.patience,
                    hint: if missing.is_empty() { String::new() } else { " (an agent connects to the coordinator and to this sim: give the sim --listen ENDPOINT and each agent a second --connect ENDPOINT)".into() },
                });
            }
        };
        let Ok(s) = s else {
            return Err(Error::zenoh("receiving", "the session closed"));
        };
        match decode_sample::<Hello>(&s) {
            Ok(h) if h.validate(n).is_err() => {}
            Ok(h) if h.version != PROTOCOL_VERSION => {
                // Not fatal here (anyone can send a hello): named if the wait times out.
                mismatch = Some(format!(
                    "{:?} {:?} speaks protocol {}, this sim {PROTOCOL_VERSION}",
                    h.role, h.robot, h.version
                ));
            }
            Ok(Hello {
                role: Role::Coordinator,
                ..
            }) => coordinator_seen = true,
            Ok(Hello {
                role: Role::Agent,
                robot: Some(i),
                ..
            }) if (i as usize) < n => {
                agents_seen.insert(i);
            }
            Ok(_) => {}
            Err(e) => tracing::warn!(error = %format!("{e:#}"), "hello dropped"),
        }
    }
    // Hellos are not read from here on: an unread subscription would fill and stall the link
    // it comes over (a hostile peer sends them hundreds a second).
    drop(hello_sub);
    if cfg.watchers > 0 {
        wait_for_watchers(&bus, cfg.watchers, cfg.patience).await?;
    }

    let mut liveness = crate::transport::AgentLiveness::new(&bus).await?;
    let mut rejected = crate::transport::Rejections::default();
    let mut world = World::new(&map, &starts, cfg.sim);
    let ticks = (setup.dt_control_s / cfg.sim.dt_s).round().max(1.0) as usize;
    let mut arrival: Vec<Option<f64>> = vec![None; n];
    let mut trajectories: Vec<Vec<[f64; 2]>> =
        starts.iter().map(|p| vec![[p.x_m, p.y_m]]).collect();
    let mut latency_ms = crate::transport::Samples::default();
    let mut late = 0u64;
    let mut awaited_n = 0u64;
    let mut step = 0u64;
    let mut ros_odometry_sent = None;
    let period = Duration::from_secs_f64(setup.dt_control_s);
    let floor = Floor {
        dt_s: cfg.sim.dt_s,
        bus: &bus,
        setup: &setup,
        world: &mut world,
        goals: &goals,
        liveness: &mut liveness,
        rejected: &mut rejected,
        cmds: &cmd_sub,
    };
    let tally = Tally {
        arrival: &mut arrival,
        trajectories: &mut trajectories,
        latency_ms: &mut latency_ms,
        late: &mut late,
        awaited: &mut awaited_n,
        step: &mut step,
    };
    if let Some(ros) = &cfg.ros {
        ros_odometry_sent = Some(ros_loop(ros, floor, tally).await?);
    } else if cfg.realtime {
        realtime_loop(floor, tally).await?;
    } else {
        loop {
            let t = world.time_s();
            let poses = poses_at(&mut world, step)?;
            let published = Instant::now();
            for p in &poses {
                bus.put(&keys.robot(p.robot, RobotTopic::Pose), p).await?;
            }
            let mut got: Vec<Option<Command>> = vec![None; n];
            awaited_n += awaited(&got, &liveness.dead).count() as u64;
            let mut give_up = crate::transport::Patience::new(cfg.patience);
            let mut backoff = crate::transport::Backoff::new(RESEND);
            let mut resend = tokio::time::Instant::now() + backoff.wait();
            while awaited(&got, &liveness.dead).next().is_some() {
                tokio::select! {
                    change = liveness.next(&keys) => match change {
                        Some(Liveness::Gone(id)) => tracing::info!(robot = id, sim_s = t, "agent {id} is gone: its robot gets no more commands (the watchdog brakes it)"),
                        Some(Liveness::Back(id)) => tracing::info!(robot = id, sim_s = t, "agent {id} is back: its commands are waited for again"),
                        None => {}
                    },
                    s = cmd_sub.recv_async() => {
                        let Ok(s) = s else { return Err(Error::zenoh("receiving commands", "the session closed")) };
                        // Checked before it can take a step's slot: a forged or broken command
                        // must not crowd out the real one.
                        match decode_sample::<Command>(&s) {
                            Ok(c) if (c.robot as usize) < n && c.validate().is_ok() && c.step == step => {
                                let i = c.robot as usize;
                                if got[i].is_none() {
                                    latency_ms.push(published.elapsed().as_secs_f64() * 1e3);
                                    got[i] = Some(c);
                                }
                            }
                            Ok(c) if (c.robot as usize) >= n || !(c.v_mps.is_finite() && c.omega_radps.is_finite()) => {
                                rejected.note("sim", format_args!("command for robot {} (v {}, ω {})", c.robot, c.v_mps, c.omega_radps));
                            }
                            Ok(_) => {} // a repeat for an earlier step
                            Err(e) => rejected.note("sim", format_args!("{e:#}")),
                        }
                    }
                    _ = tokio::time::sleep_until(resend) => {
                        if give_up.expired() {
                            let silent: Vec<usize> = awaited(&got, &liveness.dead).collect();
                            return Err(Error::Timeout { what: format!("step {step}: no command from agents {silent:?}"), after: cfg.patience, hint: String::new() });
                        }
                        for (i, p) in poses.iter().enumerate() {
                            if got[i].is_none() {
                                bus.put(&keys.robot(p.robot, RobotTopic::Pose), p).await?;
                            }
                        }
                        resend = tokio::time::Instant::now() + backoff.wait();
                    }
                }
            }
            for (i, c) in got.iter().enumerate() {
                let Some(c) = c else { continue };
                let _ = world.command(
                    i,
                    claimnav_sim::Command {
                        v_mps: c.v_mps,
                        omega_radps: c.omega_radps,
                        stamp_s: t,
                    },
                );
                debug_assert!(c.outcome != SolveOutcome::Parked || c.arrived);
            }
            // Everyone whose agent is alive has arrived. A gone agent may come back (a paused
            // process resumed, a partition healed), so its robot is waited for a while, at
            // wall-clock pace so that its absence lasts as long in sim time as it does for real.
            // A lifelong run goes on to its time limit: its robots take task after task.
            let (over, live_done) = run_over(&setup, &arrival, &liveness, t);
            if over {
                break;
            }
            for _ in 0..ticks {
                world.step();
                mark_arrivals(&world, &goals, &mut arrival);
            }
            // Not kept in a lifelong run: its memory must not grow with its length.
            for (i, traj) in trajectories
                .iter_mut()
                .enumerate()
                .filter(|_| !setup.lifelong)
            {
                if let Ok(p) = world.pose(i) {
                    traj.push([p.x_m, p.y_m]);
                }
            }
            step += 1;
            if live_done {
                tokio::select! {
                    change = liveness.next(&keys) => {
                        if let Some(Liveness::Back(id)) = change {
                            tracing::info!(robot = id, sim_s = t, "agent {id} is back: its commands are waited for again");
                        }
                    }
                    () = tokio::time::sleep(period) => {}
                }
            }
        }
    }
    let finished = Finished {
        step,
        t_s: world.time_s(),
        all_arrived: arrival.iter().all(Option::is_some),
    };
    bus.put(&keys.finished(), &finished).await?;
    // Collect every report (each process sends one when it hears `finished`).
    let mut agents: Vec<Option<AgentReport>> = vec![None; n];
    let mut coordinator = None;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
    let mut again = tokio::time::interval(Duration::from_millis(500));
    let missing = |agents: &[Option<AgentReport>], dead: &BTreeSet<u32>| {
        (0..n).any(|i| agents[i].is_none() && !dead.contains(&(i as u32)))
    };
    while missing(&agents, &liveness.dead) || coordinator.is_none() {
        tokio::select! {
            s = report_sub.recv_async() => {
                if let Ok(Ok(r)) = s.map(|s| decode_sample::<AgentReport>(&s))
                    && r.validate(n).is_ok()
                    && let Some(slot) = agents.get_mut(r.robot as usize)
                {
                    *slot = Some(r);
                }
            }
            s = coord_sub.recv_async() => {
                if let Ok(Ok(r)) = s.map(|s| decode_sample::<CoordinatorReport>(&s))
                    && r.validate(n, map.areas.len()).is_ok()
                {
                    coordinator = Some(r);
                }
            }
            _ = again.tick() => bus.put(&keys.finished(), &finished).await?,
            _ = tokio::time::sleep_until(deadline) => break,
        }
    }
    let m = world.metrics();
    let contact_points = world
        .robot_contact_samples(setup.dt_control_s)
        .into_iter()
        .filter_map(|(robot, k)| trajectories.get(robot)?.get(k).copied())
        .collect();
    let (sent, bytes) = bus.sent();
    let outcome = SimOutcome {
        seed: setup.seed,
        map_source: setup.map_source.clone(),
        method: setup.method,
        robots: n,
        starts: start_names,
        goals: goal_names,
        arrival_s: arrival,
        robot_contacts: m.robot_robot_contacts,
        wall_contacts: m.robot_wall_contacts + m.off_map_contacts,
        steps: step,
        t_end_s: world.time_s(),
        wall_time_s: wall.elapsed().as_secs_f64(),
        trajectories,
        contact_points,
        latency_ms: latency_ms.into_vec(),
        late_commands: late,
        commands_awaited: awaited_n,
        agents,
        coordinator,
        sim_messages_sent: sent,
        sim_bytes_sent: bytes,
        sim_cpu_s: cpu_time_s(),
        sim_rss_max_mb: crate::transport::rss_max_mb(),
        sim_faults_dropped: bus.injected().0,
        dead_agents: liveness.dead.iter().copied().collect(),
        revived_agents: liveness
            .ever_dead()
            .filter(|i| !liveness.dead.contains(i))
            .collect(),
        sim_rejected_messages: rejected.count,
        ros_odometry_sent,
    };
    bus.close().await;
    Ok(outcome)
}

/// What a run's loop counts as it goes.
struct Tally<'a> {
    arrival: &'a mut [Option<f64>],
    trajectories: &'a mut [Vec<[f64; 2]>],
    latency_ms: &'a mut crate::transport::Samples,
    late: &'a mut u64,
    /// Commands waited for (one per live robot and step).
    awaited: &'a mut u64,
    step: &'a mut u64,
}

/// What a wall-clock run's loop drives and listens to.
struct Floor<'a, 'm> {
    /// The simulator's tick, s.
    dt_s: f64,
    bus: &'a Bus,
    setup: &'a claimnav_protocol::msg::Setup,
    world: &'a mut World<'m>,
    goals: &'a [claimnav_map::Vec2],
    liveness: &'a mut crate::transport::AgentLiveness,
    rejected: &'a mut crate::transport::Rejections,
    /// The fleet's command key.
    cmds: &'a crate::transport::Subscription,
}

/// Whether the run is over: every robot whose agent is alive has arrived (a gone agent's
/// robot waited for a while: it may come back), or the time limit.
fn run_over(
    setup: &claimnav_protocol::msg::Setup,
    arrival: &[Option<f64>],
    liveness: &crate::transport::AgentLiveness,
    t_s: f64,
) -> (bool, bool) {
    let n = arrival.len();
    let live_done = !setup.lifelong
        && (0..n).all(|i| arrival[i].is_some() || liveness.dead.contains(&(i as u32)));
    let gone_waiting = (0..n).any(|i| arrival[i].is_none() && liveness.dead.contains(&(i as u32)));
    let grace_over = liveness
        .last_gone
        .is_none_or(|g| g.elapsed() >= REVIVE_GRACE);
    (
        (live_done && (!gone_waiting || grace_over)) || t_s >= setup.max_time_s,
        live_done,
    )
}

/// Every robot's observed pose at control step `step`.
fn poses_at(world: &mut World<'_>, step: u64) -> Result<Vec<Pose>> {
    (0..world.n_robots())
        .map(|i| observe(world, i, step))
        .collect()
}

/// Robot `i`'s observed pose now, as its pose of control step `step`.
fn observe(world: &mut World<'_>, i: usize, step: u64) -> Result<Pose> {
    let (obs, v) = (world.observe(i)?, world.velocity(i)?.0);
    Ok(Pose {
        step,
        t_s: world.time_s(),
        robot: i as u32,
        x_m: obs.x_m,
        y_m: obs.y_m,
        heading_rad: obs.heading_rad,
        v_mps: v,
    })
}

/// The control-period tick at which robot `i` is observed, at wall-clock pace: the fleet's
/// robots are spread over the period's `ticks` simulator ticks, as independent robots are (no
/// two real bases share a clock). A fleet observed all at once has every agent solve at the
/// same moment: on a host with fewer cores than robots the last command of the burst comes a
/// whole burst's CPU time after the pose. Spread, each tick wakes a tenth of the fleet.
fn phase_tick(i: usize, ticks: usize) -> usize {
    i % ticks.max(1)
}

/// A robot's pose of its current control step, waiting for the step's command.
struct Awaiting {
    pose: Pose,
    published: Instant,
    /// The command for this pose came (and drives the robot from the tick it came in).
    answered: bool,
    backoff: crate::transport::Backoff,
    resend_at: tokio::time::Instant,
}

/// The run at wall-clock pace (`realtime`): the world integrates on its own 50 Hz clock, as a
/// real floor does; each robot is observed once per control period at its own tick
/// ([`phase_tick`]; the first step's at once) and drives by the newest command for its step,
/// from the tick the command came in. A pose whose command has not come is sent again within the period (after 30, 60,
/// 120, then every 240 ms: a lost pose, progress, grant or command costs a few tens of ms, not
/// the period). A command still missing when the robot's next observation is due is late (the
/// robot keeps its last command; its base's watchdog brakes it after 0.5 s).
async fn realtime_loop(floor: Floor<'_, '_>, tally: Tally<'_>) -> Result<()> {
    let Floor {
        dt_s,
        bus,
        setup,
        world,
        goals,
        liveness,
        rejected,
        cmds: cmd_sub,
    } = floor;
    let n = goals.len();
    let ticks = (setup.dt_control_s / dt_s).round().max(1.0) as usize;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(dt_s));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut waiting: Vec<Option<Awaiting>> = (0..n).map(|_| None).collect();
    let mut k = 0usize;
    loop {
        tokio::select! {
            change = liveness.next(&bus.keys) => match change {
                Some(Liveness::Gone(id)) => tracing::info!(robot = id, sim_s = world.time_s(), "agent {id} is gone: its robot gets no more commands (the watchdog brakes it)"),
                Some(Liveness::Back(id)) => tracing::info!(robot = id, sim_s = world.time_s(), "agent {id} is back: its commands are waited for again"),
                None => {}
            },
            s = cmd_sub.recv_async() => {
                let Ok(s) = s else { return Err(Error::zenoh("receiving commands", "the session closed")) };
                match decode_sample::<Command>(&s) {
                    Ok(c) if (c.robot as usize) < n && c.validate().is_ok() => {
                        let i = c.robot as usize;
                        let Some(w) = waiting[i].as_mut().filter(|w| !w.answered && w.pose.step == c.step) else {
                            continue; // a repeat, or for an earlier step
                        };
                        tally.latency_ms.push(w.published.elapsed().as_secs_f64() * 1e3);
                        w.answered = true;
                        debug_assert!(c.outcome != SolveOutcome::Parked || c.arrived);
                        let _ = world.command(i, claimnav_sim::Command { v_mps: c.v_mps, omega_radps: c.omega_radps, stamp_s: world.time_s() });
                    }
                    Ok(c) => rejected.note("sim", format_args!("command for robot {} (v {}, ω {})", c.robot, c.v_mps, c.omega_radps)),
                    Err(e) => rejected.note("sim", format_args!("{e:#}")),
                }
            }
            _ = tick.tick() => {
                let phase = k % ticks;
                if phase == 0 {
                    if k > 0 {
                        *tally.step += 1;
                        if !setup.lifelong {
                            for (i, traj) in tally.trajectories.iter_mut().enumerate() {
                                if let Ok(p) = world.pose(i) {
                                    traj.push([p.x_m, p.y_m]);
                                }
                            }
                        }
                    }
                    if run_over(setup, tally.arrival, liveness, world.time_s()).0 {
                        break;
                    }
                }
                let now = tokio::time::Instant::now();
                for (i, slot) in waiting.iter_mut().enumerate() {
                    let alive = !liveness.dead.contains(&(i as u32));
                    // The first step observes everyone at once: the coordinator starts deciding
                    // once every robot has said where it is (spread, the first robots would
                    // wait most of a period for the last).
                    let due = if k < ticks { k == 0 } else { phase_tick(i, ticks) == phase };
                    if due {
                        if let Some(w) = slot.as_ref().filter(|w| alive && !w.answered) {
                            *tally.late += 1;
                            tracing::debug!(robot = i, step = w.pose.step, sim_s = world.time_s(), "late: no command by the robot's next observation");
                        }
                        let pose = observe(world, i, *tally.step)?;
                        bus.put(&bus.keys.robot(pose.robot, RobotTopic::Pose), &pose).await?;
                        *tally.awaited += u64::from(alive);
                        let mut backoff = crate::transport::Backoff::new(RESEND);
                        let resend_at = now + backoff.wait();
                        *slot = Some(Awaiting { pose, published: Instant::now(), answered: false, backoff, resend_at });
                    } else if let Some(w) = slot.as_mut().filter(|w| !w.answered && w.resend_at <= now) {
                        bus.put(&bus.keys.robot(w.pose.robot, RobotTopic::Pose), &w.pose).await?;
                        w.resend_at = now + w.backoff.wait();
                    }
                }
                world.step();
                mark_arrivals(world, goals, tally.arrival);
                k += 1;
            }
        }
    }
    Ok(())
}

/// The robot's odometry: its true pose and speeds (the sim's odometry frame is the map's).
fn odometry(obs: &Pose, omega_radps: f64) -> ros::Odometry {
    let (v, w) = (obs.v_mps, omega_radps);
    ros::Odometry {
        header: ros::Header {
            stamp: ros::Time::from_s(obs.t_s),
            frame_id: "odom".into(),
        },
        child_frame_id: "base_link".into(),
        pose: ros::PoseWithCovariance {
            pose: ros::RosPose {
                position: ros::Point {
                    x: obs.x_m,
                    y: obs.y_m,
                    z: 0.0,
                },
                orientation: ros::Quaternion::from_yaw(obs.heading_rad),
            },
            covariance: ros::Covariance::default(),
        },
        twist: ros::TwistWithCovariance {
            twist: ros::Twist::planar(v, w),
            covariance: ros::Covariance::default(),
        },
    }
}

/// The run with every robot a ROS 2 base ([`RosSim`]), at wall-clock pace: the world
/// integrates on its own 50 Hz clock, each robot publishes its odometry at the start of every
/// control period and drives by the newest `cmd_vel` it heard. A period in which a robot under
/// way (commanded before, not arrived) heard no `cmd_vel` is a late command; pose→command latency is from a robot's odometry
/// to the first `cmd_vel` after it.
async fn ros_loop(cfg: &RosSim, floor: Floor<'_, '_>, tally: Tally<'_>) -> Result<u64> {
    let Floor {
        dt_s,
        bus,
        setup,
        world,
        goals,
        liveness,
        rejected,
        cmds: claimnav_cmds,
    } = floor;
    let n = goals.len();
    let graph = RosGraph::open(&cfg.transport).await?;
    let mut odom = Vec::with_capacity(n);
    let mut tokens = Vec::with_capacity(n);
    for i in 0..n {
        let node = ros::RosNode::new(cfg.domain, &ros::robot_namespace(i), "base")
            .map_err(|e| Error::Argument(e.to_string()))?;
        let (mut pubs, t) = graph
            .node(
                &node,
                &[("odom", ros::ODOMETRY)],
                &[("cmd_vel", ros::TWIST)],
            )
            .await?;
        odom.push(pubs.remove(0));
        tokens.push(t);
    }
    let cmd_keys: Vec<String> = (0..n)
        .map(|i| {
            ros::data_key(
                cfg.domain,
                &format!("{}/cmd_vel", ros::robot_namespace(i)),
                ros::TWIST,
            )
        })
        .collect();
    let cmd_sub = graph
        .subscribe(&ros::data_key(cfg.domain, "*/cmd_vel", ros::TWIST))
        .await?;
    let ticks = (setup.dt_control_s / dt_s).round().max(1.0) as usize;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(dt_s));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut odom_at: Vec<Option<Instant>> = vec![None; n];
    let mut heard = vec![false; n];
    let mut commanded = vec![false; n];
    let mut k = 0usize;
    loop {
        tokio::select! {
            change = liveness.next(&bus.keys) => match change {
                Some(Liveness::Gone(id)) => tracing::info!(robot = id, "agent {id} is gone: its base's watchdog brakes it"),
                Some(Liveness::Back(id)) => tracing::info!(robot = id, "agent {id} is back"),
                None => {}
            },
            s = cmd_sub.recv_async() => {
                let Ok(s) = s else { return Err(Error::zenoh("receiving cmd_vel", "the session closed")) };
                let Some(i) = cmd_keys.iter().position(|k| k == s.key_expr().as_str()) else {
                    rejected.note("sim (ros)", format_args!("cmd_vel on {}", s.key_expr()));
                    continue;
                };
                let twist = ros::decode::<ros::Twist>(&s.payload().to_bytes()).map_err(|e| e.to_string()).and_then(|t| t.validate().map(|()| t));
                match twist {
                    Ok(t) => {
                        let c = claimnav_sim::Command { v_mps: t.linear.x, omega_radps: t.angular.z, stamp_s: world.time_s() };
                        if world.command(i, c).is_ok() {
                            heard[i] = true;
                            commanded[i] = true;
                            if let Some(at) = odom_at[i].take() {
                                tally.latency_ms.push(at.elapsed().as_secs_f64() * 1e3);
                            }
                        }
                    }
                    Err(why) => rejected.note("sim (ros)", format_args!("robot {i}: {why}")),
                }
            }
            s = claimnav_cmds.recv_async() => {
                if s.is_ok() {
                    rejected.note("sim (ros)", "a claimnav command in a run of ROS bases");
                }
            }
            _ = tick.tick() => {
                if k.is_multiple_of(ticks) {
                    let t = world.time_s();
                    if k > 0 {
                        *tally.step += 1;
                        for i in 0..n {
                            // Before its first command a base is not being driven yet (its agent
                            // waits for its first pose and grant).
                            let under_way = commanded[i] && tally.arrival[i].is_none() && !liveness.dead.contains(&(i as u32));
                            if under_way && !heard[i] {
                                *tally.late += 1;
                            }
                            heard[i] = false;
                            if !setup.lifelong && let Ok(p) = world.pose(i) {
                                tally.trajectories[i].push([p.x_m, p.y_m]);
                            }
                        }
                    }
                    if run_over(setup, tally.arrival, liveness, t).0 {
                        break;
                    }
                    let poses = poses_at(world, *tally.step)?;
                    for (i, (publisher, p)) in odom.iter().zip(&poses).enumerate() {
                        graph.publish(publisher, &odometry(p, world.velocity(i)?.1)).await?;
                        odom_at[i] = Some(Instant::now());
                    }
                    // The same poses on the fleet's keys, for whoever watches the run (the
                    // safety monitor, a recorder): the agents drive by their odometry.
                    for p in &poses {
                        bus.put(&bus.keys.robot(p.robot, RobotTopic::Pose), p).await?;
                    }
                }
                world.step();
                mark_arrivals(world, goals, tally.arrival);
                k += 1;
            }
        }
    }
    drop(tokens);
    let sent = graph.sent();
    graph.close().await;
    Ok(sent)
}

/// Arrival is the sim's to decide, by the rule the in-process runner applies (at the goal
/// point and nearly stopped, on every tick), from the robots' true poses: an agent's
/// `arrived` only says it has parked, and nothing an agent sends can mark a robot arrived.
fn mark_arrivals(world: &World<'_>, goals: &[claimnav_map::Vec2], arrival: &mut [Option<f64>]) {
    for (i, (at, goal)) in arrival.iter_mut().zip(goals).enumerate() {
        if at.is_none() && world.at_goal(i, *goal) {
            *at = Some(world.time_s());
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use crate::test_maps::CORRIDOR;

    /// A robot stopped at its goal point arrives; one at its goal point but still driving, or
    /// stopped anywhere else, does not: arrival is read off the world, not off any message.
    #[test]
    fn the_sim_decides_arrival_from_pose_and_speed() {
        let map = SemanticMap::from_toml_str(CORRIDOR, "corridor.toml").unwrap();
        let goals = [
            claimnav_map::Vec2::new(1.0, 0.5),
            claimnav_map::Vec2::new(3.0, 0.5),
        ];
        // Robot 0 stands on its goal; robot 1 stands at robot 0's goal, not its own.
        let starts = [Pose2::new(1.0, 0.5, 0.0), Pose2::new(1.6, 0.5, 0.0)];
        let mut world = World::new(&map, &starts, SimParams::default());
        let mut arrival = vec![None; 2];
        mark_arrivals(&world, &goals, &mut arrival);
        assert!(arrival[0].is_some(), "stopped at its goal");
        assert_eq!(arrival[1], None, "stopped, but not at its goal");
        // Robot 1 driven through its goal point at speed: passing is not arriving.
        let mut world2 = World::new(
            &map,
            &[starts[0], Pose2::new(2.3, 0.5, 0.0)],
            SimParams::default(),
        );
        let mut arrival2 = vec![None; 2];
        let mut passed = false;
        for _ in 0..150 {
            let t = world2.time_s();
            world2
                .command(
                    1,
                    claimnav_sim::Command {
                        v_mps: 0.5,
                        omega_radps: 0.0,
                        stamp_s: t,
                    },
                )
                .unwrap();
            world2.step();
            let near = world2.pose(1).unwrap().position().distance(goals[1]) < 0.1;
            mark_arrivals(&world2, &goals, &mut arrival2);
            if near {
                passed = true;
                assert!(world2.velocity(1).unwrap().0 > 0.1);
                assert_eq!(arrival2[1], None, "passing through its goal at speed");
            }
        }
        assert!(
            passed && world2.pose(1).unwrap().x_m > 3.2,
            "it drove past its goal"
        );
        assert_eq!(arrival2[1], None);
        world.step();
        assert!(arrival[0].is_some());
    }
}
