//! The distributed runtime from the command line: the process subcommands (`coordinator`,
//! `agent`, `sim --connect`) and `claimnav run`, which starts one coordinator, one sim and one
//! agent process per robot on this host, waits for the run, and stops every process it started.

use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Proc, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use claimnav_coordinator::Blocked;
use claimnav_map::{SemanticMap, Vec2};
use claimnav_protocol::msg::Method as WireMethod;
use claimnav_runtime::Transport;
use claimnav_runtime::monitor::MonitorReport;
use claimnav_runtime::sim::SimOutcome;
use std::sync::atomic::AtomicU64;

use crate::closed_loop::{Method, RunResult, Samples, Stats, Unfinished};

/// The processes a launcher started: killed and reaped on every way out.
#[derive(Debug, Default)]
pub struct Children(Mutex<Vec<(String, Child)>>);

impl Children {
    fn push(&self, name: String, child: Child) {
        if let Ok(mut v) = self.0.lock() {
            v.push((name, child));
        }
    }

    /// Kills every child still running and waits for all of them.
    pub fn kill_all(&self) {
        if let Ok(mut v) = self.0.lock() {
            for (_, c) in v.iter_mut() {
                let _ = c.kill();
            }
            for (_, c) in v.iter_mut() {
                let _ = c.wait();
            }
            v.clear();
        }
    }

    /// Waits up to `grace` for every child to exit by itself, then kills the rest. Returns
    /// the names of those that had to be killed or exited with failure.
    fn finish(&self, grace: Duration) -> Vec<String> {
        let deadline = Instant::now() + grace;
        let mut bad = Vec::new();
        if let Ok(mut v) = self.0.lock() {
            for (name, c) in v.iter_mut() {
                loop {
                    match c.try_wait() {
                        Ok(Some(status)) => {
                            if !status.success() {
                                bad.push(format!("{name} ({status})"));
                            }
                            break;
                        }
                        Ok(None) if Instant::now() < deadline => {
                            std::thread::sleep(Duration::from_millis(20));
                        }
                        _ => {
                            let _ = c.kill();
                            let _ = c.wait();
                            bad.push(format!("{name} (killed after {grace:?})"));
                            break;
                        }
                    }
                }
            }
            v.clear();
        }
        bad
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        self.kill_all();
    }
}

/// `n` distinct free loopback ports for the run's processes to listen on, each held until all
/// are found. They are taken below the kernel's ephemeral range
/// (`/proc/sys/net/ipv4/ip_local_port_range`): a port picked there could be taken by an
/// outgoing connection (an agent connecting to the coordinator) in the moment between this
/// probe and the process binding it, which happened in CI. The probe starts at a place drawn
/// from the process id and the clock, so runs started together probe different ports.
pub fn free_ports(n: usize) -> Result<Vec<u16>> {
    const LOWEST: u32 = 10_000;
    let ephemeral_low = std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range")
        .ok()
        .and_then(|t| t.split_whitespace().next()?.parse::<u32>().ok())
        .unwrap_or(32_768);
    let span = ephemeral_low.saturating_sub(LOWEST);
    let mut held = Vec::with_capacity(n);
    if span as usize >= 4 * n {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        let start = (std::process::id().wrapping_mul(7_919) ^ nanos) % span;
        for offset in 0..span {
            if held.len() == n {
                break;
            }
            let port = LOWEST + (start + offset) % span;
            if let Ok(l) = std::net::TcpListener::bind(("127.0.0.1", port as u16)) {
                held.push(l);
            }
        }
    }
    // No room below the ephemeral range (or every port there taken): let the kernel choose.
    while held.len() < n {
        held.push(std::net::TcpListener::bind("127.0.0.1:0").context("finding a free port")?);
    }
    held.iter().map(|l| Ok(l.local_addr()?.port())).collect()
}

/// What `claimnav run` starts.
#[derive(Debug, Clone)]
pub struct Launch {
    pub map_path: PathBuf,
    pub robots: usize,
    pub seed: u64,
    pub method: WireMethod,
    pub max_time_s: f64,
    pub mpc_iterations: usize,
    pub realtime: bool,
    pub faults: Option<claimnav_runtime::faults::FaultSpec>,
    /// Process faults at given sim times.
    pub events: Vec<ProcessFault>,
    /// Hostile messages per second published onto every key during the run (0: none).
    pub hostile_hz: f64,
}

/// A process fault during a run, at (the first control step at or after) a sim time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ProcessFault {
    /// SIGKILL the coordinator and start a new one on the same endpoint.
    RestartCoordinator { at_s: f64 },
    /// SIGKILL one agent process (its robot stays where it stopped).
    KillAgent { robot: usize, at_s: f64 },
    /// SIGSTOP one agent process, SIGCONT it `for_s` seconds of wall time later.
    PauseAgent { robot: usize, at_s: f64, for_s: f64 },
}

impl ProcessFault {
    fn at_s(&self) -> f64 {
        match *self {
            Self::RestartCoordinator { at_s }
            | Self::KillAgent { at_s, .. }
            | Self::PauseAgent { at_s, .. } => at_s,
        }
    }
}

fn signal(pid: u32, sig: &str) {
    let _ = Proc::new("kill")
        .args([sig, &pid.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
}

fn log_tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(8)..].join("\n")
}

/// What a distributed run produced: the sim's outcome and the safety monitor's report.
#[derive(Debug)]
pub struct Launched {
    pub outcome: SimOutcome,
    pub monitor: Option<MonitorReport>,
    /// Hostile messages published during the run.
    pub hostile_sent: u64,
    /// Each coordinator restart: (sim time, s of wall time from the new coordinator's start
    /// until the sim moved on again).
    pub restarts: Vec<(f64, f64)>,
}

/// Starts the run's processes and the safety monitor, waits for the sim's outcome, stops
/// everything.
pub fn launch(l: &Launch, children: &Arc<Children>) -> Result<Launched> {
    let exe = std::env::current_exe().context("locating the claimnav binary")?;
    // Every process listens on a known endpoint. The agents and the monitor connect to the
    // coordinator and the sim, the sim to the coordinator (the lockstep's links, each a
    // configured one that Zenoh re-opens whenever it closes: see `Transport`); the hostile
    // peer of `--hostile` connects to every process.
    let ports = free_ports(2 + l.robots)?;
    let at = |port: u16| format!("tcp/127.0.0.1:{port}");
    let endpoint = at(ports[0]);
    let sim_endpoint = at(ports[1]);
    let agent_endpoints: Vec<String> = ports[2..].iter().map(|&p| at(p)).collect();
    let both = vec![endpoint.clone(), sim_endpoint.clone()];
    let fleet = format!("run{}", std::process::id());
    let logs = std::env::temp_dir().join(format!("claimnav-{fleet}"));
    std::fs::create_dir_all(&logs).with_context(|| logs.display().to_string())?;
    let method = match l.method {
        WireMethod::Claim => "claim",
        WireMethod::Never => "never",
    };
    // Each process its own fault seed, derived from the run's.
    let faults_for = |index: u64| -> Vec<String> {
        l.faults.as_ref().map_or_else(Vec::new, |f| {
            let mut f = f.clone();
            f.seed = f.seed.wrapping_mul(1_000_003).wrapping_add(index);
            vec!["--faults".to_owned(), f.to_string()]
        })
    };
    let spawn = |name: String, mut args: Vec<String>, stdout: Stdio| -> Result<Child> {
        let index = match name.strip_prefix("agent-") {
            Some(i) => 2 + i.parse::<u64>().unwrap_or(0),
            None => u64::from(name == "sim"),
        };
        args.extend(faults_for(index));
        let log = std::fs::File::create(logs.join(format!("{name}.log")))?;
        Proc::new(&exe)
            .args(&args)
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(log)
            .spawn()
            .with_context(|| format!("starting {name}"))
    };
    let s = |x: &str| x.to_owned();
    let coordinator_args = vec![
        s("coordinator"),
        s("--map"),
        l.map_path.display().to_string(),
        s("--robots"),
        l.robots.to_string(),
        s("--seed"),
        l.seed.to_string(),
        s("--method"),
        s(method),
        s("--max-time-s"),
        l.max_time_s.to_string(),
        s("--listen"),
        endpoint.clone(),
        s("--fleet"),
        fleet.clone(),
    ];
    let coordinator = spawn(s("coordinator"), coordinator_args.clone(), Stdio::null())?;
    children.push(s("coordinator"), coordinator);
    // The independent safety monitor: a session of its own in this process.
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let sim_time = Arc::new(AtomicU64::new(0));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<()>();
    let monitor = {
        let transport = Transport {
            listen: vec![],
            connect: both.clone(),
            faults: None,
        };
        let (fleet, sim_time) = (fleet.clone(), sim_time.clone());
        std::thread::spawn(move || -> Option<MonitorReport> {
            let rt = claimnav_runtime::transport::runtime(1).ok()?;
            let stop = async {
                let _ = stop_rx.await;
            };
            rt.block_on(claimnav_runtime::monitor::run(
                transport,
                fleet,
                stop,
                Some(sim_time),
                Some(ready_tx),
            ))
            .map_err(|e| eprintln!("monitor: {e:#}"))
            .ok()
        })
    };
    if ready_rx.recv_timeout(Duration::from_secs(30)).is_err() {
        eprintln!("warning: the safety monitor is not ready; starting the run without waiting");
    }
    for (i, agent_endpoint) in agent_endpoints.iter().enumerate() {
        let agent = spawn(
            format!("agent-{i}"),
            vec![
                s("agent"),
                s("--id"),
                i.to_string(),
                s("--connect"),
                endpoint.clone(),
                s("--connect"),
                sim_endpoint.clone(),
                s("--listen"),
                agent_endpoint.clone(),
                s("--fleet"),
                fleet.clone(),
                s("--mpc-iterations"),
                l.mpc_iterations.to_string(),
            ],
            Stdio::null(),
        )?;
        children.push(format!("agent-{i}"), agent);
    }
    let mut sim_args = vec![
        s("sim"),
        s("--connect"),
        endpoint.clone(),
        s("--listen"),
        sim_endpoint.clone(),
        s("--fleet"),
        fleet.clone(),
        s("--seed"),
        l.seed.to_string(),
        s("--json"),
    ];
    if l.realtime {
        sim_args.push(s("--realtime"));
    }
    let mut sim = spawn(s("sim"), sim_args, Stdio::piped())?;
    // Read the sim's output while it runs (a full pipe would block it).
    let mut out = sim.stdout.take().ok_or_else(|| anyhow!("no sim stdout"))?;
    let reader = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = out.read_to_string(&mut text);
        text
    });
    children.push(s("sim"), sim);
    let (hostile_stop, hostile_rx) = tokio::sync::oneshot::channel::<()>();
    let hostile = (l.hostile_hz > 0.0).then(|| {
        let transport = Transport {
            listen: vec![],
            connect: both.iter().chain(&agent_endpoints).cloned().collect(),
            faults: None,
        };
        let (fleet, robots, rate, seed) = (fleet.clone(), l.robots as u32, l.hostile_hz, l.seed);
        std::thread::spawn(move || -> u64 {
            let Ok(rt) = claimnav_runtime::transport::runtime(1) else {
                return 0;
            };
            let stop = async {
                let _ = hostile_rx.await;
            };
            rt.block_on(claimnav_runtime::hostile::run(
                transport, fleet, robots, rate, seed, stop,
            ))
            .unwrap_or(0)
        })
    });
    // Sim time runs faster than the wall in lockstep, slower never by more than this.
    let budget = Duration::from_secs_f64(l.max_time_s * 3.0 + 120.0);
    let started = Instant::now();
    let mut pending: Vec<ProcessFault> = l.events.clone();
    pending.sort_by(|a, b| a.at_s().total_cmp(&b.at_s()));
    let mut resume: Vec<(Instant, u32)> = Vec::new();
    // Coordinator restarts: (new one started, sim time then) until the sim moves again.
    let mut restarting: Vec<(Instant, f64)> = Vec::new();
    let mut restarts: Vec<(f64, f64)> = Vec::new();
    let sim_status = loop {
        let t = f64::from_bits(sim_time.load(std::sync::atomic::Ordering::Relaxed));
        while pending.first().is_some_and(|e| e.at_s() <= t) {
            let e = pending.remove(0);
            let pid_of = |name: &str| {
                children
                    .0
                    .lock()
                    .ok()
                    .and_then(|v| v.iter().rev().find(|(n, _)| n == name).map(|(_, c)| c.id()))
            };
            match e {
                ProcessFault::RestartCoordinator { .. } => {
                    if let Ok(mut v) = children.0.lock()
                        && let Some((_, c)) = v.iter_mut().find(|(n, _)| n == "coordinator")
                    {
                        let _ = c.kill();
                        let _ = c.wait();
                    }
                    eprintln!(
                        "run: coordinator killed at {t:.1} s of sim time; starting a new one"
                    );
                    let fresh = spawn(s("coordinator-2"), coordinator_args.clone(), Stdio::null())?;
                    children.push(s("coordinator-2"), fresh);
                    restarting.push((Instant::now(), t));
                }
                ProcessFault::KillAgent { robot, .. } => {
                    if let Some(pid) = pid_of(&format!("agent-{robot}")) {
                        signal(pid, "-KILL");
                        eprintln!("run: agent {robot} killed at {t:.1} s of sim time");
                    }
                }
                ProcessFault::PauseAgent { robot, for_s, .. } => {
                    if let Some(pid) = pid_of(&format!("agent-{robot}")) {
                        signal(pid, "-STOP");
                        resume.push((Instant::now() + Duration::from_secs_f64(for_s), pid));
                        eprintln!(
                            "run: agent {robot} paused at {t:.1} s of sim time for {for_s} s"
                        );
                    }
                }
            }
        }
        restarting.retain(|&(since, at)| {
            if t > at + 0.2 {
                restarts.push((at, since.elapsed().as_secs_f64()));
                false
            } else {
                true
            }
        });
        resume.retain(|&(when, pid)| {
            if Instant::now() >= when {
                signal(pid, "-CONT");
                false
            } else {
                true
            }
        });
        let status = children.0.lock().ok().and_then(|mut v| {
            v.iter_mut()
                .find(|(n, _)| n == "sim")
                .and_then(|(_, c)| c.try_wait().ok().flatten())
        });
        if let Some(st) = status {
            break st;
        }
        if started.elapsed() > budget {
            children.kill_all();
            bail!(
                "the run did not end within {budget:?}; logs in {}",
                logs.display()
            );
        }
        std::thread::sleep(Duration::from_millis(if l.events.is_empty() {
            50
        } else {
            2
        }));
    };
    for (_, pid) in resume {
        signal(pid, "-CONT");
    }
    let text = reader.join().unwrap_or_default();
    let _ = stop_tx.send(());
    let _ = hostile_stop.send(());
    let monitor = monitor.join().ok().flatten();
    let hostile_sent = hostile.and_then(|h| h.join().ok()).unwrap_or(0);
    let bad = children.finish(Duration::from_secs(10));
    if !sim_status.success() {
        bail!(
            "the sim failed ({sim_status}):\n{}\nlogs in {}",
            log_tail(&logs.join("sim.log")),
            logs.display()
        );
    }
    if !bad.is_empty() {
        eprintln!(
            "warning: processes that did not end cleanly: {}; logs in {}",
            bad.join(", "),
            logs.display()
        );
    } else if std::env::var_os("CLAIMNAV_KEEP_LOGS").is_some() {
        eprintln!("run: logs in {}", logs.display());
    } else {
        let _ = std::fs::remove_dir_all(&logs);
    }
    let outcome = serde_json::from_str(&text).context("reading the sim's outcome")?;
    Ok(Launched {
        outcome,
        monitor,
        hostile_sent,
        restarts,
    })
}

/// The distributed run in the in-process runner's terms, so both report through one code path.
pub fn to_run_result(map: &SemanticMap, o: &SimOutcome) -> RunResult {
    let agents: Vec<_> = o.agents.iter().flatten().collect();
    let t_mpc: Vec<f64> = agents
        .iter()
        .flat_map(|a| a.t_mpc_ms.iter().copied())
        .collect();
    let t_total: Vec<f64> = agents
        .iter()
        .flat_map(|a| a.t_total_ms.iter().copied())
        .collect();
    let robots_done = o.arrival_s.iter().filter(|a| a.is_some()).count();
    let makespan_s = (robots_done == o.robots)
        .then(|| o.arrival_s.iter().flatten().copied().reduce(f64::max))
        .flatten();
    let trajectories: Vec<Vec<Vec2>> = o
        .trajectories
        .iter()
        .map(|t| t.iter().map(|p| Vec2::new(p[0], p[1])).collect())
        .collect();
    // Where each robot ended by the coordinator's claims, if its report came.
    let ends = o
        .coordinator
        .as_ref()
        .map(|c| c.robots.as_slice())
        .unwrap_or_default();
    let name = |a: u32| map.areas.get(a as usize).map(|x| x.name.clone());
    let unfinished: Vec<Unfinished> = (0..o.robots)
        .filter(|&i| o.arrival_s[i].is_none())
        .filter_map(|i| {
            let p = *trajectories.get(i)?.last()?;
            let end = ends.get(i);
            let area = end.and_then(|e| name(e.area)).unwrap_or_else(|| {
                map.areas
                    .iter()
                    .filter(|a| claimnav_map::geometry::convex_contains(&a.polygon, p))
                    .map(|a| a.name.clone())
                    .next_back()
                    .unwrap_or_default()
            });
            Some(Unfinished {
                robot: i,
                held_to: end.and_then(|e| name(e.held_to_area)),
                area,
                goal: o.goals.get(i).cloned().unwrap_or_default(),
                x_m: p.x,
                y_m: p.y,
                heading_rad: None,
                agent_gone: o.dead_agents.contains(&(i as u32)),
                blocked_by_gone_agent: match end {
                    Some(e) if e.needs_gone => Blocked::Directly,
                    Some(e) if e.behind_gone => Blocked::Behind,
                    _ => Blocked::No,
                },
            })
        })
        .collect();
    let stranded = unfinished
        .iter()
        .filter(|u| !u.agent_gone && u.blocked_by_gone_agent == Blocked::No)
        .count();
    let mut by_size = std::collections::BTreeMap::new();
    by_size.insert(1, t_mpc.clone());
    RunResult {
        seed: o.seed,
        method: match o.method {
            WireMethod::Claim => Method::Claim,
            WireMethod::Never => Method::Never,
        },
        robots: o.robots,
        starts: o.starts.clone(),
        goals: o.goals.clone(),
        success: robots_done == o.robots && o.robot_contacts == 0,
        robots_done,
        collisions: o.robot_contacts,
        wall_contacts: o.wall_contacts,
        infeasible_solves: agents.iter().map(|a| a.infeasible_solves as usize).sum(),
        capped_solves: agents.iter().map(|a| a.capped_solves as usize).sum(),
        left_held_areas: if o.method == WireMethod::Claim {
            agents.iter().map(|a| a.left_held_steps as usize).sum()
        } else {
            0
        },
        largest_group_mean: o.coordinator.as_ref().map_or(1.0, |c| c.largest_group_mean),
        t_mpc_ms: Stats::of(&t_mpc),
        // The agents report wall-clock MPC time only.
        t_solver_ms: None,
        t_total_ms: Stats::of(&t_total),
        t_mpc_by_group_size_ms: by_size.iter().map(|(k, v)| (*k, Stats::of(v))).collect(),
        arrival_s: o.arrival_s.clone(),
        makespan_s,
        unfinished,
        stranded,
        samples: Samples {
            t_mpc_ms: t_mpc,
            t_total_ms: t_total,
            t_mpc_by_group_size_ms: by_size,
        },
        trajectories,
        contact_points: o
            .contact_points
            .iter()
            .map(|p| Vec2::new(p[0], p[1]))
            .collect(),
    }
}

/// Transport figures of a distributed run.
pub fn transport_json(o: &SimOutcome) -> serde_json::Value {
    let agents: Vec<_> = o.agents.iter().flatten().collect();
    let messages = o.sim_messages_sent
        + o.coordinator.as_ref().map_or(0, |c| c.messages_sent)
        + agents.iter().map(|a| a.messages_sent).sum::<u64>();
    let bytes = o.sim_bytes_sent
        + o.coordinator.as_ref().map_or(0, |c| c.bytes_sent)
        + agents.iter().map(|a| a.bytes_sent).sum::<u64>();
    let cpu: Vec<f64> = agents.iter().filter_map(|a| a.cpu_s).collect();
    let lat = Stats::of(&o.latency_ms);
    serde_json::json!({
        "processes": 2 + o.robots,
        "messages": messages,
        "bytes": bytes,
        "pose_to_command_ms": { "p50": lat.median, "p99": lat.p99, "max": lat.max },
        "agent_cpu_s": Stats::of(&cpu),
        "agent_cpu_pct_of_wall": Stats::of(&cpu.iter().map(|c| 100.0 * c / o.wall_time_s.max(1e-9)).collect::<Vec<_>>()),
        "coordinator_cpu_s": o.coordinator.as_ref().and_then(|c| c.cpu_s),
        "sim_cpu_s": o.sim_cpu_s,
        "reports_missing": o.agents.iter().filter(|a| a.is_none()).count() + usize::from(o.coordinator.is_none()),
        "late_commands": o.late_commands,
        "dead_agents": o.dead_agents,
        "revived_agents": o.revived_agents,
        "rejected_messages": o.sim_rejected_messages
            + o.coordinator.as_ref().map_or(0, |c| c.rejected_messages)
            + agents.iter().map(|a| a.rejected_messages).sum::<u64>(),
        "faults_dropped": o.sim_faults_dropped
            + o.coordinator.as_ref().map_or(0, |c| c.faults_dropped)
            + agents.iter().map(|a| a.faults_dropped).sum::<u64>(),
        "wall_time_s": o.wall_time_s,
        "sim_time_s": o.t_end_s,
    })
}

/// The transport shared by the process subcommands.
pub fn transport(
    listen: &[String],
    connect: &[String],
    faults: Option<claimnav_runtime::faults::FaultSpec>,
) -> Transport {
    Transport {
        listen: listen.to_vec(),
        connect: connect.to_vec(),
        faults,
    }
}

/// Parses `ID@S` (kill) or `ID@S:FOR` (pause) of `--kill-agent` / `--pause-agent`.
pub fn parse_agent_fault(text: &str, pause: bool) -> Result<ProcessFault> {
    let bad = || {
        anyhow!(
            "{text:?}: expected {}",
            if pause {
                "ROBOT@SIM_TIME_S:PAUSE_S, e.g. 2@10:3"
            } else {
                "ROBOT@SIM_TIME_S, e.g. 2@10"
            }
        )
    };
    let (robot, rest) = text.split_once('@').ok_or_else(bad)?;
    let robot: usize = robot.parse().map_err(|_| bad())?;
    let num = |v: &str| -> Result<f64> {
        v.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite() && *x >= 0.0)
            .ok_or_else(bad)
    };
    Ok(if pause {
        let (at, for_s) = rest.split_once(':').ok_or_else(bad)?;
        ProcessFault::PauseAgent {
            robot,
            at_s: num(at)?,
            for_s: num(for_s)?,
        }
    } else {
        ProcessFault::KillAgent {
            robot,
            at_s: num(rest)?,
        }
    })
}
