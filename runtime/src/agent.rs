//! One robot's agent process: fetches the setup, then for every pose the sim publishes it
//! reports its progress to the coordinator, waits for the step's grant, configures its MPC
//! from the granted areas only ([`claimnav_agent::config`]) and sends its command.

use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use claimnav_agent::config::{StepInput, advance_index};
use claimnav_agent::{Holding, Mpc, MpcParams, MpcStatus};
use claimnav_map::geometry::disc_in_union;
use claimnav_map::{AreaId, InterfaceId, SemanticMap, Vec2, robot};
use claimnav_protocol::PROTOCOL_VERSION;
use claimnav_protocol::keys::RobotTopic;
use claimnav_protocol::msg::{
    AgentReport, Command, Finished, Grant, Hello, Pose, Progress, Role, SolveOutcome,
};

use crate::transport::{Bus, Transport, cpu_time_s, decode_sample};

#[derive(Debug, Clone)]
pub struct AgentConfig {
    pub transport: Transport,
    pub fleet: String,
    pub robot: u32,
    pub mpc: MpcParams,
    /// How long to wait for the coordinator's setup, and for a grant, before giving up.
    pub patience: Duration,
}

/// A pose farther than this from every area the robot holds is refused, m.
const POSE_TOLERANCE_M: f64 = 0.5;

/// The pose in a sample, if it decodes, is for robot `id` and is finite; else counted.
fn valid_pose(
    s: &zenoh::sample::Sample,
    id: u32,
    who: &str,
    rejected: &mut crate::transport::Rejections,
) -> Option<Pose> {
    match decode_sample::<Pose>(s) {
        Ok(p)
            if p.robot == id
                && p.x_m.is_finite()
                && p.y_m.is_finite()
                && p.heading_rad.is_finite()
                && p.v_mps.is_finite() =>
        {
            Some(p)
        }
        Ok(p) => {
            rejected.note(who, format_args!("pose of robot {} on our key", p.robot));
            None
        }
        Err(e) => {
            rejected.note(who, format_args!("{e:#}"));
            None
        }
    }
}

/// Runs the agent until the sim announces the end of the run (or Ctrl-C).
pub async fn run(cfg: AgentConfig) -> Result<AgentReport> {
    use tracing::Instrument as _;
    let span = tracing::info_span!("agent", robot = cfg.robot, fleet = %cfg.fleet);
    drive(cfg).instrument(span).await
}

async fn drive(cfg: AgentConfig) -> Result<AgentReport> {
    let bus = Bus::open(&cfg.transport, &cfg.fleet).await?;
    let keys = bus.keys.clone();
    let id = cfg.robot;
    // Only the newest pose is where the robot is, and a newer grant supersedes an older one.
    // Poses are not read while the agent waits for a grant, grants not while it waits for a
    // pose: a FIFO could fill during a long wait and stall the link it comes over.
    let pose_sub = bus
        .subscribe_newest(&keys.robot(id, RobotTopic::Pose), 32)
        .await?;
    let grant_sub = bus
        .subscribe_newest(&keys.robot(id, RobotTopic::Grant), 32)
        .await?;
    let finished_sub = bus.subscribe(&keys.finished()).await?;
    let _alive = bus.alive(Role::Agent, Some(id)).await?;
    let setup = bus.fetch_setup(cfg.patience).await?;
    let Some(task) = setup.tasks.get(id as usize).cloned() else {
        bail!(
            "no task for robot {id}: the run has {} robots",
            setup.tasks.len()
        );
    };
    let map = SemanticMap::from_toml_str(&setup.map_toml, &setup.map_source)?;
    let route: Vec<AreaId> = task.route.iter().map(|&a| AreaId(a)).collect();
    let interfaces: Vec<InterfaceId> = task.interfaces.iter().map(|&f| InterfaceId(f)).collect();
    if route.is_empty()
        || route.iter().any(|a| a.index() >= map.areas.len())
        || interfaces.iter().any(|f| f.index() >= map.interfaces.len())
        || interfaces.len() + 1 != route.len()
    {
        bail!("robot {id}: the task's route does not fit the map");
    }
    let last = route.len() - 1;
    let goal = Vec2::new(task.goal[0], task.goal[1]);
    let clearance = robot::PATH_CLEARANCE_M;
    let mut mpc = Mpc::new(cfg.mpc)?;

    let hello = Hello {
        version: PROTOCOL_VERSION,
        role: Role::Agent,
        robot: Some(id),
    };
    let who = format!("agent {id}");
    let mut rejected = crate::transport::Rejections::default();
    let mut hello_tick = tokio::time::interval(Duration::from_millis(250));
    let mut heartbeat = tokio::time::interval(Duration::from_millis(500));
    let mut first_pose = crate::transport::Patience::new(cfg.patience);
    let mut last_progress: Option<Progress> = None;
    let mut started = false;
    let mut k = 0usize;
    let mut arrived = false;
    let mut seq = 0u64;
    let mut grant: Option<Grant> = None;
    let mut cached: Option<Command> = None;
    let mut report = AgentReport {
        robot: id,
        t_mpc_ms: vec![],
        t_total_ms: vec![],
        infeasible_solves: 0,
        capped_solves: 0,
        left_held_steps: 0,
        cpu_s: None,
        messages_sent: 0,
        bytes_sent: 0,
        faults_dropped: 0,
        rejected_messages: 0,
    };

    'run: loop {
        let pose: Pose = tokio::select! {
            _ = hello_tick.tick(), if !started => {
                if first_pose.expired() {
                    bail!("agent {id}: no pose from the sim within {:?} (the coordinator answered): is this agent connected to the sim's endpoint too (a second --connect)?", cfg.patience);
                }
                bus.put(&keys.hello(Role::Agent, Some(id)), &hello).await?;
                continue;
            }
            _ = heartbeat.tick(), if last_progress.is_some() => {
                // Between poses: repeat where we are and what we hold (a restarted
                // coordinator rebuilds its state from these before granting anything).
                if let Some(p) = last_progress.as_mut() {
                    seq += 1;
                    p.seq = seq;
                    p.held_to = grant.map_or(0, |g| g.held_to).max(p.k);
                    bus.put(&keys.robot(id, RobotTopic::Progress), &*p).await?;
                }
                continue;
            }
            s = pose_sub.recv_async() => {
                let Ok(s) = s else { break };
                // Poses that queued up while we waited (at wall-clock pace, or after a pause):
                // only the newest is where the robot is.
                let mut newest = valid_pose(&s, id, &who, &mut rejected);
                while let Ok(Some(s)) = pose_sub.try_recv() {
                    if let Some(p) = valid_pose(&s, id, &who, &mut rejected)
                        && newest.is_none_or(|n| p.step >= n.step)
                    {
                        newest = Some(p);
                    }
                }
                let Some(p) = newest else { continue };
                p
            }
            f = finished_sub.recv_async() => {
                match f.map(|s| decode_sample::<Finished>(&s)) {
                    Ok(Ok(_)) | Err(_) => break,
                    Ok(Err(e)) => { rejected.note(&who, format_args!("{e:#}")); continue; }
                }
            }
            _ = tokio::signal::ctrl_c() => break,
        };
        // A robot is always inside what it holds: a pose far from every held area is a fault
        // or a forgery, not where the robot is.
        let held_now = &route[k.min(last)..=grant.map_or(0, |g| g.held_to as usize).clamp(k, last)];
        let here_now = Vec2::new(pose.x_m, pose.y_m);
        if !held_now.iter().any(|a| {
            claimnav_map::geometry::disc_touches(&map.area(*a).polygon, here_now, POSE_TOLERANCE_M)
        }) {
            rejected.note(
                &who,
                format_args!(
                    "pose ({:.2}, {:.2}) far from every area robot {id} holds",
                    pose.x_m, pose.y_m
                ),
            );
            continue;
        }
        started = true;
        // A pose the sim sent again (our command was lost): repeat the command.
        if let Some(c) = cached {
            if pose.step == c.step {
                bus.put(&keys.robot(id, RobotTopic::Cmd), &c).await?;
                continue;
            }
            if pose.step < c.step {
                continue;
            }
        }
        let began = Instant::now();
        let held_to = grant.map_or(0, |g| g.held_to as usize).max(k);
        let here = Vec2::new(pose.x_m, pose.y_m);
        k = advance_index(&map, &route, k, held_to, here, robot::RADIUS_M);
        arrived |= k == last && robot::at_goal(here, pose.v_mps, goal);
        seq += 1;
        let mut progress = Progress {
            step: pose.step,
            robot: id,
            seq,
            k: k as u32,
            held_to: held_to as u32,
            arrived,
        };
        bus.put(&keys.robot(id, RobotTopic::Progress), &progress)
            .await?;
        let prepare_s = began.elapsed().as_secs_f64();
        // Wait for this step's grant, repeating the report while it does not come.
        let mut patience = crate::transport::Patience::new(cfg.patience);
        while grant.is_none_or(|g| g.step < pose.step) {
            tokio::select! {
                s = grant_sub.recv_async() => {
                    let Ok(s) = s else { break 'run };
                    match decode_sample::<Grant>(&s) {
                        Ok(g) if g.robot == id && g.epoch >= setup.epoch => {
                            if grant.is_none_or(|old| g.newer_than(&old)) {
                                grant = Some(g);
                            }
                        }
                        Ok(g) => rejected.note(&who, format_args!("grant for robot {} of epoch {} (ours: {}, epoch {})", g.robot, g.epoch, id, setup.epoch)),
                        Err(e) => rejected.note(&who, format_args!("{e:#}")),
                    }
                }
                _ = tokio::time::sleep(Duration::from_millis(20)) => {
                    if patience.expired() {
                        bail!("agent {id}: no grant for step {} within {:?}", pose.step, cfg.patience);
                    }
                    seq += 1;
                    progress.seq = seq;
                    progress.held_to = grant.map_or(0, |g| g.held_to).max(progress.k);
                    bus.put(&keys.robot(id, RobotTopic::Progress), &progress).await?;
                }
                f = finished_sub.recv_async() => {
                    if f.is_err() || f.is_ok_and(|s| decode_sample::<Finished>(&s).is_ok()) {
                        break 'run;
                    }
                }
                _ = tokio::signal::ctrl_c() => break 'run,
            }
        }
        last_progress = Some(progress);
        heartbeat.reset();
        let Some(g) = grant else { continue };
        // The safety rule, checked where it matters: the disc lies in what this robot holds.
        let held = &route[k.min(last)..=(g.held_to as usize).clamp(k, last)];
        if !disc_in_union(
            held.iter().map(|a| map.area(*a).polygon.as_slice()),
            here,
            robot::RADIUS_M,
        ) {
            report.left_held_steps += 1;
        }
        let compute_started = Instant::now();
        // `t_total_ms` is sampled on the same steps as `t_mpc_ms` (those that solved a QP), so
        // that the two compare: total = configuration + MPC on every such step.
        let mut solved_qp = false;
        let command = if arrived {
            Command {
                step: pose.step,
                robot: id,
                v_mps: 0.0,
                omega_radps: 0.0,
                arrived: true,
                outcome: SolveOutcome::Parked,
                mpc_ms: 0.0,
                total_ms: 0.0,
            }
        } else {
            // Only granted areas: from where the robot is to the end of its grant.
            let holding = Holding {
                route: &route,
                interfaces: &interfaces,
                k,
                held_to: (g.held_to as usize).clamp(k, last),
            };
            let step = StepInput::new(
                &map,
                holding,
                [pose.x_m, pose.y_m, pose.heading_rad, pose.v_mps],
                goal,
                clearance,
            );
            let mpc_started = Instant::now();
            let out = mpc.step(&step.input())?;
            let mpc_ms = mpc_started.elapsed().as_secs_f64() * 1e3;
            let outcome = match out.status {
                MpcStatus::Solved if out.subproblems == 0 => SolveOutcome::Aligned,
                MpcStatus::Solved => SolveOutcome::Solved,
                MpcStatus::Infeasible => SolveOutcome::Infeasible,
                MpcStatus::TimeCapped => SolveOutcome::TimeCapped,
            };
            match outcome {
                SolveOutcome::Infeasible => report.infeasible_solves += 1,
                SolveOutcome::TimeCapped => report.capped_solves += 1,
                _ => {}
            }
            if matches!(outcome, SolveOutcome::Infeasible | SolveOutcome::TimeCapped) {
                tracing::warn!(
                    step = pose.step,
                    ?outcome,
                    detail = ?out.detail,
                    mpc_ms,
                    "safe stop: braking inside the held areas"
                );
            }
            if out.subproblems > 0 {
                report.t_mpc_ms.push(mpc_ms);
            }
            solved_qp = out.subproblems > 0;
            Command {
                step: pose.step,
                robot: id,
                v_mps: out.v_mps,
                omega_radps: out.omega_radps,
                arrived: false,
                outcome,
                mpc_ms,
                total_ms: 0.0,
            }
        };
        let total_ms = (prepare_s + compute_started.elapsed().as_secs_f64()) * 1e3;
        if solved_qp {
            report.t_total_ms.push(total_ms);
        }
        let command = Command {
            total_ms,
            ..command
        };
        bus.put(&keys.robot(id, RobotTopic::Cmd), &command).await?;
        cached = Some(command);
    }
    report.cpu_s = cpu_time_s();
    let (m, b) = bus.sent();
    report.messages_sent = m + 1;
    report.bytes_sent = b;
    report.faults_dropped = bus.injected().0;
    report.rejected_messages = rejected.count;
    // Three times: a report is sent once per run and nothing asks for it again.
    for _ in 0..3 {
        bus.put(&keys.robot(id, RobotTopic::Report), &report)
            .await?;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    bus.close().await;
    Ok(report)
}
