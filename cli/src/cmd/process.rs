//! The distributed runtime from the command line: `claimnav run` (every process of a fleet on
//! this host, through `claimnav_runtime::launch`), and the `coordinator` and `agent` process
//! subcommands it starts.

use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use claimnav_coordinator::ClaimParams;
use claimnav_protocol::acl::Identity;
use claimnav_runtime::launch;

use crate::args::{AgentArgs, CoordinatorArgs, RunArgs};
use crate::{report, scenario};

pub fn run(a: RunArgs) -> Result<ExitCode> {
    let src = scenario::resolve(&a.source)?;
    let mut fleet = a.fleet.validate(&src.label, src.default_robots)?;
    if let Some(flag) = a.lifelong.stray().first() {
        bail!("{flag} is for lifelong runs: add --lifelong or --tasks FILE");
    }
    // Fail here, not in a child, on an instance or a task file that cannot be used.
    let lifelong = if a.lifelong.any() {
        if a.method != crate::args::ProcessMethod::Claim {
            bail!("a lifelong run drives on claims: --method claim");
        }
        if !a.kill_coordinator_at.is_empty() {
            bail!(
                "--kill-coordinator-at: a lifelong coordinator's routes and tasks are not recovered by a new one (docs/tasks.md)"
            );
        }
        let cfg = crate::cmd::lifelong::for_processes(&src.map, &mut fleet, &a.lifelong)?;
        if cfg.starts.is_none() {
            claimnav_coordinator::lifelong::source::draw_starts(&src.map, fleet.robots, fleet.seed)
                .with_context(|| src.label.clone())?;
        }
        crate::cmd::lifelong::coordinator_flags(&a.lifelong, cfg.duration_s)?
    } else {
        claimnav_coordinator::instance::draw_feasible(
            &src.map,
            fleet.robots,
            fleet.seed,
            ClaimParams::default().budget_states,
        )
        .with_context(|| src.label.clone())?;
        Vec::new()
    };
    let mut events: Vec<launch::ProcessFault> = a
        .kill_coordinator_at
        .iter()
        .map(|&at_s| launch::ProcessFault::RestartCoordinator { at_s })
        .collect();
    for k in &a.kill_agent {
        events.push(launch::parse_agent_fault(k, false)?);
    }
    for p in &a.pause_agent {
        events.push(launch::parse_agent_fault(p, true)?);
    }
    for e in &events {
        if let launch::ProcessFault::KillAgent { robot, .. }
        | launch::ProcessFault::PauseAgent { robot, .. } = e
            && *robot >= fleet.robots
        {
            bail!("agent {robot}: the run has robots 0..{}", fleet.robots - 1);
        }
    }
    if a.router && a.secure {
        bail!(
            "--router with --secure: {}",
            claimnav_runtime::transport::SECURE_IS_A_MESH
        );
    }
    if a.router && a.impostor.is_some() {
        bail!(
            "--router with --impostor: the impostor attacks the links of a mesh of peers (a secure fleet's), and a fleet behind a router is an open one"
        );
    }
    if a.router && a.coordinator_listen.is_some() {
        bail!(
            "--router with --coordinator-listen: in the router topology the coordinator listens nowhere (the task API is reached through the router, whose endpoint the run prints)"
        );
    }
    if !(a.hostile.is_finite() && a.hostile >= 0.0) {
        bail!("--hostile must be a non-negative rate, not {}", a.hostile);
    }
    claimnav_runtime::coordinator::refuse_unmeasured_sharing(
        &src.map,
        &src.label,
        fleet.claims.sharing && a.method == crate::args::ProcessMethod::Claim,
        a.realtime || a.ros,
    )?;
    let l = launch::Launch {
        exe: std::env::current_exe().context("locating the claimnav binary")?,
        map_args: src.args.clone(),
        robots: fleet.robots,
        seed: fleet.seed,
        method: a.method.into(),
        max_time_s: fleet.max_time_s,
        mpc: fleet.mpc,
        realtime: a.realtime || a.ros,
        faults: a.faults.clone(),
        events,
        hostile_hz: a.hostile,
        sharing: fleet.claims.sharing,
        claim_near: fleet.claims.short_claims,
        monitor_connect: None,
        lifelong,
        coordinator_listen: a.coordinator_listen.clone(),
        fleet: a.fleet_name.clone(),
        secure: a.secure,
        impostor: a.impostor,
        ros: a.ros,
        router: a.router.then(|| a.zenohd.clone()),
    };
    let children = std::sync::Arc::new(launch::Children::default());
    let on_signal = children.clone();
    crate::on_ctrl_c(move || {
        on_signal.kill_all();
        eprintln!("interrupted: every process stopped");
        std::process::exit(130);
    });
    // Everything after this point is the run, not its arguments: a run that cannot be
    // carried through (its monitor did not start, a process failed) fails with exit 1.
    let hook = (a.view.any() || a.serve.is_some())
        .then(|| live_hook(a.serve.as_deref()))
        .transpose()?;
    let launched = match launch::launch_recorded(&l, &children, hook) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("error: the run failed: {e:#}");
            return Ok(ExitCode::from(1));
        }
    };
    if a.lifelong.any() {
        return crate::cmd::lifelong::run_report(&src, &launched, a.json, a.secure);
    }
    let result = report::from_processes(&src.map, &launched.outcome);
    let mut transport = report::launched_transport_json(&launched, a.secure)?;
    if let Some(recorded) = launched.recording {
        let mut rec = recorded.recording;
        transport["recorder"] = serde_json::to_value(recorded.counts)?;
        if let Some(f) = &a.faults {
            rec.meta.params.insert("faults".into(), format!("{f:?}"));
        }
        crate::view::write_files(&a.view, &src.map, &rec)?;
    }
    report::run(&src, &result, a.svg.as_deref(), a.json, Some(transport))
}

/// The recorder's hook of a run: the live view's, when serving one.
fn live_hook(serve: Option<&str>) -> Result<launch::RecordHook> {
    let mut live = match serve {
        Some(addr) => {
            let (live, port) = crate::view::Live::start(addr)?;
            eprintln!(
                "live view: connect Foxglove to ws://{}",
                with_port(addr, port)
            );
            Some(live)
        }
        None => None,
    };
    Ok(launch::RecordHook {
        revision: crate::REVISION.to_owned(),
        on_step: Box::new(move |map, rec| {
            if let Some(live) = live.as_mut() {
                live.update(map, rec);
            }
        }),
    })
}

/// `addr` with its port replaced by the one actually bound (`--serve 127.0.0.1:0`).
fn with_port(addr: &str, port: u16) -> String {
    match addr.rsplit_once(':') {
        Some((host, _)) => format!("{host}:{port}"),
        None => addr.to_owned(),
    }
}

/// `claimnav view`: the recorder attached to a running fleet, until the run ends or Ctrl-C.
pub fn view(a: crate::args::ViewCmdArgs) -> Result<ExitCode> {
    if !a.view.any() && a.serve.is_none() {
        bail!(
            "give --serve HOST:PORT, --record FILE.mcap or --html FILE.html: what to do with what is heard"
        );
    }
    let hook = live_hook(a.serve.as_deref())?;
    let transport = claimnav_runtime::Transport {
        listen: vec![],
        connect: a.connect.clone(),
        mode: a.mode,
        faults: None,
        tls: crate::args::tls_of(a.tls.as_deref(), Identity::Observer)?,
    };
    let rt = claimnav_runtime::transport::runtime(2)?;
    let stop = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    let recorded = rt.block_on(claimnav_runtime::recorder::run(
        transport,
        a.fleet.clone(),
        hook.revision,
        stop,
        None,
        hook.on_step,
        None,
    ))?;
    crate::view::write_files(&a.view, &recorded.map, &recorded.recording)?;
    let c = recorded.counts;
    eprintln!(
        "view: {} steps recorded ({} poses, {} commands, {} plans, {} grants heard; {} refused)",
        recorded.recording.steps.len(),
        c.poses,
        c.commands,
        c.plans,
        c.grants,
        c.refused
    );
    Ok(ExitCode::SUCCESS)
}

pub fn coordinator(a: CoordinatorArgs) -> Result<ExitCode> {
    let src = scenario::resolve(&a.source)?;
    let mut fleet = a.fleet.validate(&src.label, src.default_robots)?;
    let lifelong = if a.lifelong.any() {
        let cfg = crate::cmd::lifelong::for_processes(&src.map, &mut fleet, &a.lifelong)?;
        Some(claimnav_runtime::lifelong::LifelongPlan {
            tasks: cfg.tasks,
            starts: cfg.starts,
        })
    } else {
        None
    };
    let cfg = claimnav_runtime::coordinator::CoordinatorConfig {
        transport: a.net.transport(Identity::Coordinator)?,
        fleet: a.net.fleet.clone(),
        map_toml: src.text.clone(),
        map_source: src.label.clone(),
        robots: fleet.robots,
        seed: fleet.seed,
        method: a.method.into(),
        max_time_s: fleet.max_time_s,
        dt_control_s: fleet.mpc.dt_s,
        claims: fleet.claims,
        lifelong,
        realtime: a.realtime,
    };
    let rt = claimnav_runtime::transport::runtime(2)?;
    rt.block_on(claimnav_runtime::coordinator::run(cfg))?;
    Ok(ExitCode::SUCCESS)
}

pub fn agent(a: AgentArgs) -> Result<ExitCode> {
    let mpc = crate::args::mpc_params(a.mpc_iterations, a.mpc_time_cap_s)?;
    if !(a.patience_s.is_finite() && a.patience_s > 0.0) {
        bail!(
            "--patience-s must be a positive number of seconds, not {}",
            a.patience_s
        );
    }
    let ros = a.ros.ros.then(|| ros_agent(a.id, &a.ros)).transpose()?;
    let cfg = claimnav_runtime::agent::AgentConfig {
        transport: a.net.transport(Identity::Agent(a.id))?,
        fleet: a.net.fleet.clone(),
        robot: a.id,
        mpc,
        patience: std::time::Duration::from_secs_f64(a.patience_s.max(0.1)),
        ros,
    };
    let rt = claimnav_runtime::transport::runtime(1)?;
    rt.block_on(claimnav_runtime::agent::run(cfg))?;
    Ok(ExitCode::SUCCESS)
}

/// What `--ros` and its flags ask of an agent, checked.
fn ros_agent(id: u32, r: &crate::args::AgentRosArgs) -> Result<claimnav_runtime::agent::RosAgent> {
    use claimnav_runtime::agent::PoseMsg;
    if !(r.pose_timeout_s.is_finite() && r.pose_timeout_s > 0.0) {
        bail!(
            "--pose-timeout-s must be a positive number of seconds, not {}",
            r.pose_timeout_s
        );
    }
    let namespace = r
        .ros_namespace
        .clone()
        .unwrap_or_else(|| claimnav_protocol::ros::robot_namespace(id as usize));
    let node = claimnav_protocol::ros::RosNode::new(r.ros_domain, &namespace, "claimnav_agent")
        .map_err(|e| anyhow::anyhow!("--ros-namespace / --ros-domain: {e}"))?;
    for (flag, topic) in [
        ("--pose-topic", &r.pose_topic),
        ("--cmd-topic", &r.cmd_topic),
    ] {
        node.topic(topic)
            .map_err(|e| anyhow::anyhow!("{flag}: {e}"))?;
    }
    let pose_msg = match r.pose_msg {
        Some(crate::args::PoseMsgArg::Odometry) => PoseMsg::Odometry,
        Some(crate::args::PoseMsgArg::Pose) => PoseMsg::PoseWithCovarianceStamped,
        None if r.pose_topic.rsplit('/').next() == Some("amcl_pose") => {
            PoseMsg::PoseWithCovarianceStamped
        }
        None => PoseMsg::Odometry,
    };
    let frame_id = r.ros_frame_id.clone().unwrap_or_else(|| {
        match pose_msg {
            PoseMsg::Odometry => "odom",
            PoseMsg::PoseWithCovarianceStamped => "map",
        }
        .to_owned()
    });
    Ok(claimnav_runtime::agent::RosAgent {
        transport: claimnav_runtime::Transport {
            listen: vec![],
            connect: r.ros_connect.clone(),
            mode: claimnav_runtime::transport::Mode::Peer,
            faults: None,
            tls: None,
        },
        node,
        pose_topic: r.pose_topic.clone(),
        pose_msg,
        cmd_topic: r.cmd_topic.clone(),
        frame_id,
        map_frame: r.ros_map_frame,
        pose_timeout: std::time::Duration::from_secs_f64(r.pose_timeout_s),
    })
}
