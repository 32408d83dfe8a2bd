//! `claimnav sim`: one closed-loop run in this process, or the sim process of a distributed
//! run (`--connect`).

use std::process::ExitCode;

use anyhow::{Context, Result, bail};

use crate::args::SimArgs;
use crate::{emit, emit_json_line, report, scenario};

pub fn run(a: SimArgs) -> Result<ExitCode> {
    if a.is_process() {
        return process(a);
    }
    // Given on the command line, that is: a value that came from the environment
    // (CLAIMNAV_FLEET, CLAIMNAV_REALTIME, set for a deployment's sim process) is no mistake.
    let from_env = |var: &str| std::env::var_os(var).is_some();
    let mut ignored = Vec::new();
    if a.realtime && !from_env("CLAIMNAV_REALTIME") {
        ignored.push("--realtime");
    }
    if a.faults.is_some() {
        ignored.push("--faults");
    }
    if a.ros || !a.ros_listen.is_empty() {
        ignored.push("--ros");
    }
    if a.watchers > 0 {
        ignored.push("--watchers");
    }
    if a.fleet_name.is_some() && !from_env("CLAIMNAV_FLEET") {
        ignored.push("--fleet");
    }
    if !ignored.is_empty() {
        bail!(
            "{}: only the sim process of a distributed run (with --connect) takes these; in process the run is lockstep on the sim clock, in this process",
            ignored.join(", ")
        );
    }
    if !a.source.is_given() {
        bail!("give --scenario or --map (or --connect, for the sim process of a distributed run)");
    }
    let stray = a.lifelong.stray();
    if !stray.is_empty() {
        bail!(
            "{}: only a lifelong run (--lifelong or --tasks) takes these",
            stray.join(", ")
        );
    }
    let src = scenario::resolve(&a.source)?;
    let fleet = a.fleet.validate(&src.label, src.default_robots)?;
    let method = claimnav_runner::Method::from(a.method.unwrap_or(crate::args::MethodArg::Claim));
    if a.lifelong.any() {
        if a.view.any() || a.svg.is_some() {
            bail!(
                "--record, --html and --svg draw one instance from start to end; a lifelong run keeps no trajectory (its memory stays bounded for hours)"
            );
        }
        return super::lifelong::sim(&src, &fleet, method, &a.lifelong, a.json);
    }
    let mut cfg = claimnav_runner::RunConfig {
        max_time_s: fleet.max_time_s,
        method,
        ..claimnav_runner::RunConfig::new(fleet.robots, fleet.seed)
    };
    cfg.mpc = fleet.mpc;
    cfg.claims = fleet.claims;
    cfg.record = a.view.any();
    cfg.threads = match a.threads {
        Some(0) => bail!("--threads must be at least 1"),
        Some(t) => t,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let mut result = claimnav_runner::run(&src.map, &cfg).with_context(|| src.label.clone())?;
    if let Some(mut rec) = result.recording.take() {
        rec.meta.map_source = src.label.clone();
        rec.meta.revision = crate::REVISION.to_owned();
        crate::view::write_files(&a.view, &src.map, &rec)?;
    }
    report::run(&src, &result, a.svg.as_deref(), a.json, None)
}

/// The sim process: it gets the map, the robots and the method from the coordinator, so it
/// refuses the flags that would choose them.
fn process(a: SimArgs) -> Result<ExitCode> {
    let mut refused = a.fleet.given();
    if a.source.scenario.is_some() {
        refused.push("--scenario");
    }
    if a.source.map.is_some() {
        refused.push("--map");
    }
    if a.method.is_some() {
        refused.push("--method");
    }
    if a.threads.is_some() {
        refused.push("--threads");
    }
    if a.svg.is_some() {
        refused.push("--svg");
    }
    if a.view.record.is_some() {
        refused.push("--record");
    }
    if a.view.html.is_some() {
        refused.push("--html");
    }
    if a.ros && a.ros_listen.is_empty() {
        bail!(
            "--ros needs --ros-listen ENDPOINT: where the agents' --ros-connect reaches the bases' ROS graph"
        );
    }
    if !refused.is_empty() {
        bail!(
            "the sim process takes the map, the robots and the method from the coordinator: {} would be ignored (draw or record a distributed run with `claimnav run --svg`, `--record`, `--html`)",
            refused.join(", ")
        );
    }
    let cfg = claimnav_runtime::sim::SimConfig {
        transport: claimnav_runtime::Transport {
            listen: a.listen.clone(),
            connect: a.connect.clone(),
            mode: a.mode,
            faults: a.faults.clone(),
            tls: crate::args::tls_of(a.tls.as_deref(), claimnav_protocol::acl::Identity::Sim)?,
        },
        fleet: a.fleet_name.clone().unwrap_or_else(|| "default".into()),
        sim: claimnav_sim::SimParams {
            seed: a.fleet.seed.unwrap_or(1),
            ..claimnav_sim::SimParams::default()
        },
        realtime: a.realtime || a.ros,
        patience: std::time::Duration::from_secs(60),
        watchers: a.watchers,
        ros: a.ros.then(|| claimnav_runtime::sim::RosSim {
            transport: claimnav_runtime::Transport {
                listen: a.ros_listen.clone(),
                connect: vec![],
                mode: claimnav_runtime::transport::Mode::Peer,
                faults: None,
                tls: None,
            },
            domain: a.ros_domain,
        }),
    };
    let rt = claimnav_runtime::transport::runtime(2)?;
    let outcome = rt.block_on(claimnav_runtime::sim::run(cfg))?;
    if a.json {
        emit_json_line(serde_json::to_value(&outcome)?)?;
    } else {
        let done = outcome.arrival_s.iter().filter(|x| x.is_some()).count();
        emit(&format!(
            "sim: {done}/{} robots at goal at {:.1} s of simulated time, {} robot contacts, {} steps",
            outcome.robots, outcome.t_end_s, outcome.robot_contacts, outcome.steps
        ))?;
    }
    Ok(ExitCode::SUCCESS)
}
