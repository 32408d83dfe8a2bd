//! The launcher behind `claimnav run`: starts one coordinator, one sim and one agent process
//! per robot on this host (each the `claimnav` binary with its process subcommand), the
//! independent safety monitor and, on request, a hostile peer; injects process faults at given
//! sim times; waits for the sim's outcome and stops every process it started.

use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Proc, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use std::sync::atomic::AtomicU64;

use claimnav_protocol::msg::Method as WireMethod;

use crate::Transport;
use crate::error::{Error, Result};
use crate::monitor::MonitorReport;
use crate::sim::SimOutcome;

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
    /// Those in `on_purpose` (killed by a process fault) are not counted.
    fn finish(&self, grace: Duration, on_purpose: &[String]) -> Vec<String> {
        let deadline = Instant::now() + grace;
        let mut bad = Vec::new();
        if let Ok(mut v) = self.0.lock() {
            // A run's router outlives every other process (each hears the run's end through
            // it), and is then stopped: it never ends by itself.
            v.sort_by_key(|(name, _)| name == ROUTER);
            for (name, c) in v.iter_mut() {
                if on_purpose.contains(name) || name == ROUTER {
                    let _ = c.kill();
                    let _ = c.wait();
                    continue;
                }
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
        held.push(
            std::net::TcpListener::bind("127.0.0.1:0").map_err(Error::io("finding a free port"))?,
        );
    }
    held.iter()
        .map(|l| {
            Ok(l.local_addr()
                .map_err(Error::io("reading a probed port"))?
                .port())
        })
        .collect()
}

/// What `claimnav run` starts.
#[derive(Debug, Clone)]
pub struct Launch {
    /// The `claimnav` binary every process is started from.
    pub exe: PathBuf,
    /// How the coordinator finds the map: `--scenario NAME` or `--map FILE`.
    pub map_args: Vec<String>,
    pub robots: usize,
    pub seed: u64,
    pub method: WireMethod,
    pub max_time_s: f64,
    /// The agents' MPC: its iterations and time cap are passed on.
    pub mpc: claimnav_agent::MpcParams,
    pub realtime: bool,
    pub faults: Option<crate::faults::FaultSpec>,
    /// Process faults at given sim times.
    pub events: Vec<ProcessFault>,
    /// Hostile messages per second published onto every key during the run (0: none).
    pub hostile_hz: f64,
    /// The coordinator's claim policy: same-direction following, and when contested areas
    /// are claimed (`--claim-ahead far` when `false`).
    pub sharing: bool,
    pub claim_near: bool,
    /// Where the safety monitor connects (default, `None`: the coordinator and the sim).
    /// A run whose monitor cannot start is not started.
    pub monitor_connect: Option<Vec<String>>,
    /// A lifelong run: the coordinator's task flags (`--lifelong --dwell-s 1`, `--tasks FILE`),
    /// empty for a one-shot run. `max_time_s` is then the run's duration.
    pub lifelong: Vec<String>,
    /// The coordinator's endpoint (default: a free loopback port).
    pub coordinator_listen: Option<String>,
    /// The fleet's name (default: `run<pid>`).
    pub fleet: Option<String>,
    /// A secure run: the launcher makes the fleet's CA and certificates (in the run's log
    /// directory), every link is mutual TLS and every process enforces the fleet's access
    /// control ([`crate::certs`], [`claimnav_protocol::acl`]).
    pub secure: bool,
    /// One more process that attacks the run ([`crate::impostor`]).
    pub impostor: Option<crate::impostor::ImpostorKind>,
    /// Every robot a ROS 2 base: the sim publishes odometry and takes `cmd_vel` over
    /// rmw_zenoh on a ROS graph of its own (it listens, every agent connects), and the agents
    /// drive through it (`--ros`). Implies wall-clock pace.
    pub ros: bool,
    /// The router topology: the `zenohd` binary to start (the real Zenoh router) on a
    /// loopback port; every process is then a client of it, listens nowhere and reaches the
    /// others only through it. Not with `secure` ([`Transport`]'s client mode says why).
    pub router: Option<PathBuf>,
}

/// The name of a `--router` run's Zenoh router among the run's [`Children`].
const ROUTER: &str = "router";

/// Starts `zenohd` (the Zenoh router of a `--router` run) listening on `endpoint`, scouting
/// off (the run's processes connect to it by address), and waits until it accepts connections.
fn start_router(exe: &Path, endpoint: &str, port: u16, log: &Path) -> Result<Child> {
    let log_file = std::fs::File::create(log).map_err(Error::io("creating the router's log"))?;
    let mut child = Proc::new(exe)
        .args(["--listen", endpoint, "--no-multicast-scouting"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(log_file)
        .spawn()
        .map_err(|e| {
            Error::Run(format!(
                "starting the Zenoh router {}: {e} (install it with `cargo install zenohd --version {ZENOHD_VERSION} --locked`, or name it with --zenohd PATH)",
                exe.display()
            ))
        })?;
    let deadline = Instant::now() + Duration::from_secs(20);
    let why = loop {
        if std::net::TcpStream::connect(("127.0.0.1", port)).is_ok() {
            return Ok(child);
        }
        if let Ok(Some(status)) = child.try_wait() {
            break format!("exited ({status}) before it listened on {endpoint}");
        }
        if Instant::now() > deadline {
            break format!("did not listen on {endpoint} within 20 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let _ = child.kill();
    let _ = child.wait();
    Err(Error::Run(format!(
        "the Zenoh router {} {why}:\n{}",
        exe.display(),
        log_tail(log)
    )))
}

/// What the router with process id `pid` has cost so far: CPU s and peak RSS MB.
fn router_usage(pid: u32) -> RouterUsage {
    RouterUsage {
        cpu_s: crate::transport::cpu_time_s_of(&format!("/proc/{pid}/stat")),
        rss_max_mb: crate::transport::rss_max_mb_of(&format!("/proc/{pid}/status")),
    }
}

/// The zenohd release the router topology is built and tested with: the `zenoh` crate's.
pub const ZENOHD_VERSION: &str = "1.10.2";

/// What the Zenoh router of a `--router` run cost, where the OS tells.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RouterUsage {
    pub cpu_s: Option<f64>,
    pub rss_max_mb: Option<f64>,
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

/// The run's log directory: removed when the launcher is done with it, unless a process
/// failed ([`LogDir::keep`], which the error message then points at) or `CLAIMNAV_KEEP_LOGS`
/// is set. Runs that end a process on purpose (tests, the fault matrix) leave nothing behind.
struct LogDir {
    path: PathBuf,
    keep: std::cell::Cell<bool>,
}

impl LogDir {
    fn create(path: PathBuf) -> Result<Self> {
        std::fs::create_dir_all(&path)
            .map_err(Error::io(format!("creating {}", path.display())))?;
        Ok(Self {
            path,
            keep: std::cell::Cell::new(false),
        })
    }

    /// Keeps the directory; returns its path.
    fn keep(&self) -> &Path {
        self.keep.set(true);
        &self.path
    }
}

impl Drop for LogDir {
    fn drop(&mut self) {
        if !self.keep.get() && std::env::var_os("CLAIMNAV_KEEP_LOGS").is_none() {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// What a distributed run produced: the sim's outcome and the safety monitor's report.
#[derive(Debug)]
pub struct Launched {
    pub outcome: SimOutcome,
    pub monitor: MonitorReport,
    /// Hostile messages published during the run.
    pub hostile_sent: u64,
    /// Each coordinator restart: (sim time, s of wall time from the new coordinator's start
    /// until the sim moved on again).
    pub restarts: Vec<(f64, f64)>,
    /// What the recorder heard, when the run had one ([`launch_recorded`]).
    pub recording: Option<crate::recorder::Recorded>,
    /// What the impostor achieved, when the run had one.
    pub impostor: Option<crate::impostor::ImpostorReport>,
    /// What the Zenoh router cost, in the router topology.
    pub router: Option<RouterUsage>,
}

/// Starts the run's processes and the safety monitor, waits for the sim's outcome, stops
/// everything.
pub fn launch(l: &Launch, children: &Arc<Children>) -> Result<Launched> {
    launch_recorded(l, children, None)
}

/// What a recorder does with the recording after each step it adds.
pub type OnStep = Box<dyn FnMut(&claimnav_map::SemanticMap, &claimnav_record::Recording) + Send>;

/// A recorder to run beside the monitor ([`crate::recorder`]): the revision to stamp on the
/// recording, and what to do with it after each step (a live view).
pub struct RecordHook {
    pub revision: String,
    pub on_step: OnStep,
}

impl std::fmt::Debug for RecordHook {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordHook")
            .field("revision", &self.revision)
            .finish_non_exhaustive()
    }
}

/// [`launch`], with a recorder when `record` is given: it hears every process (it connects to
/// each), is ready before the agents start, and its recording is in [`Launched::recording`].
pub fn launch_recorded(
    l: &Launch,
    children: &Arc<Children>,
    record: Option<RecordHook>,
) -> Result<Launched> {
    let exe = &l.exe;
    // Every process listens on a known endpoint. The agents and the monitor connect to the
    // coordinator and the sim, the sim to the coordinator (the lockstep's links, each a
    // configured one that Zenoh re-opens whenever it closes: see `Transport`); the hostile
    // peer of `--hostile` connects to every process.
    let ports = free_ports(4 + l.robots)?;
    // The ROS graph of a `--ros` run: plain TCP (a robot's own graph is not the fleet's).
    let ros_endpoint = format!("tcp/127.0.0.1:{}", ports[2 + l.robots]);
    let proto = if l.secure { "tls" } else { "tcp" };
    let at = |port: u16| format!("{proto}/127.0.0.1:{port}");
    let endpoint = l.coordinator_listen.clone().unwrap_or_else(|| at(ports[0]));
    let sim_endpoint = at(ports[1]);
    let agent_endpoints: Vec<String> = ports[2..2 + l.robots].iter().map(|&p| at(p)).collect();
    let fleet = l
        .fleet
        .clone()
        .unwrap_or_else(|| format!("run{}", std::process::id()));
    let log_dir = LogDir::create(std::env::temp_dir().join(format!("claimnav-{fleet}")))?;
    let logs = log_dir.path.clone();
    // The router topology: one zenohd, every process its client. What each process connects
    // to is then the router, and none listens.
    let router_port = ports[3 + l.robots];
    let router_endpoint = format!("tcp/127.0.0.1:{router_port}");
    if l.router.is_some() && l.secure {
        return Err(Error::Argument(format!(
            "--router with --secure: {}",
            crate::transport::SECURE_IS_A_MESH
        )));
    }
    let router = match &l.router {
        Some(exe) => {
            let child = start_router(exe, &router_endpoint, router_port, &logs.join("router.log"))?;
            let pid = child.id();
            children.push(ROUTER.to_owned(), child);
            Some(pid)
        }
        None => None,
    };
    let mode = match router {
        Some(_) => crate::transport::Mode::Client,
        None => crate::transport::Mode::Peer,
    };
    // `both`: where the coordinator and the sim are reached; `everyone`: every process (what
    // a recorder or a hostile peer connects to).
    let (both, everyone) = match &router {
        Some(_) => (vec![router_endpoint.clone()], vec![router_endpoint.clone()]),
        None => {
            let both = vec![endpoint.clone(), sim_endpoint.clone()];
            let everyone = both.iter().chain(&agent_endpoints).cloned().collect();
            (both, everyone)
        }
    };
    // A process's own endpoints: `--connect` (and `--listen` for a peer).
    let net_args = |listen: &str, connect: &[&String]| -> Vec<String> {
        match &router {
            Some(_) => vec![
                "--mode".to_owned(),
                "client".to_owned(),
                "--connect".to_owned(),
                router_endpoint.clone(),
            ],
            None => {
                let mut v: Vec<String> = connect
                    .iter()
                    .flat_map(|c| ["--connect".to_owned(), (*c).clone()])
                    .collect();
                v.extend(["--listen".to_owned(), listen.to_owned()]);
                v
            }
        }
    };
    // A secure run's certificates: made for this run, removed with its logs.
    let certs = match l.secure {
        true => {
            let dir = logs.join("certs");
            let _ = std::fs::remove_dir_all(&dir);
            crate::certs::make(&dir, &fleet, l.robots as u32)?;
            Some(dir)
        }
        false => None,
    };
    let observer_tls = certs
        .as_deref()
        .map(|d| crate::certs::Tls::load(d, claimnav_protocol::acl::Identity::Observer))
        .transpose()?;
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
        if let Some(dir) = &certs {
            args.extend(["--tls".to_owned(), dir.display().to_string()]);
        }
        let log = std::fs::File::create(logs.join(format!("{name}.log")))
            .map_err(Error::io(format!("creating {name}.log")))?;
        Proc::new(exe)
            .args(&args)
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(log)
            .spawn()
            .map_err(Error::io(format!("starting {name}")))
    };
    let s = |x: &str| x.to_owned();
    let mut coordinator_args = vec![s("coordinator")];
    coordinator_args.extend(l.map_args.iter().cloned());
    coordinator_args.extend([
        s("--robots"),
        l.robots.to_string(),
        s("--seed"),
        l.seed.to_string(),
        s("--method"),
        s(method),
        s("--max-time-s"),
        l.max_time_s.to_string(),
        s("--fleet"),
        fleet.clone(),
        s("--sharing"),
        s(if l.sharing { "on" } else { "off" }),
        s("--claim-ahead"),
        s(if l.claim_near { "near" } else { "far" }),
    ]);
    coordinator_args.extend(net_args(&endpoint, &[]));
    coordinator_args.extend(l.lifelong.iter().cloned());
    if l.realtime || l.ros {
        coordinator_args.push(s("--realtime"));
    }
    if !l.lifelong.is_empty() {
        tracing::info!(endpoint = %endpoint, fleet = %fleet, "task API");
        let tls = certs
            .as_ref()
            .map_or(String::new(), |d| format!(" --tls {}", d.display()));
        let reach = match router {
            Some(_) => format!("--mode client --connect {router_endpoint}"),
            None => format!("--connect {endpoint}"),
        };
        eprintln!("task API: claimnav task submit {reach} --fleet {fleet}{tls} --goal STATION");
    }
    let coordinator = spawn(s("coordinator"), coordinator_args.clone(), Stdio::null())?;
    children.push(s("coordinator"), coordinator);
    // The independent safety monitor: a session of its own in this process.
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let sim_time = Arc::new(AtomicU64::new(0));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<()>();
    let monitor = {
        let transport = Transport {
            listen: vec![],
            connect: l.monitor_connect.clone().unwrap_or_else(|| both.clone()),
            mode,
            faults: None,
            tls: observer_tls.clone(),
        };
        let (fleet, sim_time) = (fleet.clone(), sim_time.clone());
        std::thread::spawn(move || -> Result<MonitorReport> {
            let rt = crate::transport::runtime(1)?;
            let stop = async {
                let _ = stop_rx.await;
            };
            rt.block_on(crate::monitor::run(
                transport,
                fleet,
                stop,
                Some(sim_time),
                Some(ready_tx),
            ))
        })
    };
    // No run without its monitor: process faults are timed off the monitor's clock, and a run
    // it did not watch has no safety verdict.
    match ready_rx.recv_timeout(Duration::from_secs(30)) {
        Ok(()) => {}
        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
            children.kill_all();
            return Err(Error::Run(
                "the safety monitor was not ready within 30 s (no setup from the coordinator?): the run is not started without it".into(),
            ));
        }
        Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
            children.kill_all();
            let why = match monitor.join() {
                Ok(Err(e)) => format!("{e:#}"),
                Ok(Ok(_)) => "it ended before the run".to_owned(),
                Err(_) => "it panicked".to_owned(),
            };
            return Err(Error::Run(format!(
                "the safety monitor could not start ({why}): the run is not started without it"
            )));
        }
    }
    let (recorder_stop, recorder_stop_rx) = tokio::sync::oneshot::channel::<()>();
    let (fault_tx, fault_rx) = tokio::sync::mpsc::unbounded_channel::<crate::recorder::FaultNote>();
    let note = |t: f64, robot: Option<usize>, text: String| {
        let _ = fault_tx.send((t, robot.map(|r| r as u32), text));
    };
    let recorder = match record {
        None => None,
        Some(hook) => {
            let transport = Transport {
                listen: vec![],
                connect: everyone.clone(),
                mode,
                faults: None,
                tls: observer_tls.clone(),
            };
            let fleet = fleet.clone();
            let (ready_tx, ready_rx) = std::sync::mpsc::channel::<()>();
            let thread = std::thread::spawn(move || {
                let rt = crate::transport::runtime(1)?;
                let stop = async {
                    let _ = recorder_stop_rx.await;
                };
                rt.block_on(crate::recorder::run(
                    transport,
                    fleet,
                    hook.revision,
                    stop,
                    Some(ready_tx),
                    hook.on_step,
                    Some(fault_rx),
                ))
            });
            if ready_rx.recv_timeout(Duration::from_secs(30)).is_err() {
                children.kill_all();
                let why = match thread.join() {
                    Ok(Err(e)) => format!("{e:#}"),
                    Ok(Ok(_)) => "it ended before the run".to_owned(),
                    Err(_) => "it panicked".to_owned(),
                };
                return Err(Error::Run(format!("the recorder could not start: {why}")));
            }
            Some(thread)
        }
    };
    // The impostor starts before the agents, so that their setup queries can reach it.
    let (impostor_stop, impostor_rx) = tokio::sync::oneshot::channel::<()>();
    let impostor = l.impostor.map(|kind| {
        let targets = everyone.clone();
        let (fleet, certs) = (fleet.clone(), certs.clone());
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<()>();
        let thread = std::thread::spawn(move || -> Result<crate::impostor::ImpostorReport> {
            let rt = crate::transport::runtime(1)?;
            let stop = async {
                let _ = impostor_rx.await;
            };
            rt.block_on(crate::impostor::run(
                kind, targets, fleet, certs, ready_tx, stop,
            ))
        });
        // An impostor that never gets in place still attacks later: its report says what.
        let _ = ready_rx.recv_timeout(Duration::from_secs(15));
        thread
    });
    for (i, agent_endpoint) in agent_endpoints.iter().enumerate() {
        let ros_args = if l.ros {
            vec![s("--ros"), s("--ros-connect"), ros_endpoint.clone()]
        } else {
            vec![]
        };
        let agent = spawn(
            format!("agent-{i}"),
            [
                vec![
                    s("agent"),
                    s("--id"),
                    i.to_string(),
                    s("--fleet"),
                    fleet.clone(),
                    s("--mpc-iterations"),
                    l.mpc.iterations.to_string(),
                    s("--mpc-time-cap-s"),
                    l.mpc.time_cap_s.to_string(),
                ],
                ros_args,
                net_args(agent_endpoint, &[&endpoint, &sim_endpoint]),
            ]
            .concat(),
            Stdio::null(),
        )?;
        children.push(format!("agent-{i}"), agent);
    }
    let mut sim_args = vec![
        s("sim"),
        s("--fleet"),
        fleet.clone(),
        s("--seed"),
        l.seed.to_string(),
        s("--json"),
    ];
    sim_args.extend(net_args(&sim_endpoint, &[&endpoint]));
    if l.realtime || l.ros {
        sim_args.push(s("--realtime"));
    }
    if l.ros {
        sim_args.extend([s("--ros"), s("--ros-listen"), ros_endpoint.clone()]);
    }
    if recorder.is_some() {
        sim_args.extend([s("--watchers"), s("1")]);
    }
    let mut sim = spawn(s("sim"), sim_args, Stdio::piped())?;
    // Read the sim's output while it runs (a full pipe would block it).
    let mut out = sim
        .stdout
        .take()
        .ok_or_else(|| Error::Run("the sim's stdout could not be read".into()))?;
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
            connect: everyone.clone(),
            mode,
            faults: None,
            tls: observer_tls.clone(),
        };
        let (fleet, robots, rate, seed) = (fleet.clone(), l.robots as u32, l.hostile_hz, l.seed);
        std::thread::spawn(move || -> u64 {
            let Ok(rt) = crate::transport::runtime(1) else {
                return 0;
            };
            let stop = async {
                let _ = hostile_rx.await;
            };
            rt.block_on(crate::hostile::run(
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
    // Processes a fault ended on purpose: their end is no failure.
    let mut ended: Vec<String> = Vec::new();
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
                    ended.push(s("coordinator"));
                    tracing::info!(sim_s = t, "fault: coordinator killed; starting a new one");
                    note(t, None, "fault injected: coordinator killed (SIGKILL), a new one started on its endpoint".into());
                    let fresh = spawn(s("coordinator-2"), coordinator_args.clone(), Stdio::null())?;
                    children.push(s("coordinator-2"), fresh);
                    restarting.push((Instant::now(), t));
                }
                ProcessFault::KillAgent { robot, .. } => {
                    if let Some(pid) = pid_of(&format!("agent-{robot}")) {
                        signal(pid, "-KILL");
                        ended.push(format!("agent-{robot}"));
                        tracing::info!(robot, sim_s = t, "fault: agent killed");
                        note(
                            t,
                            Some(robot),
                            format!("fault injected: agent {robot} killed (SIGKILL)"),
                        );
                    }
                }
                ProcessFault::PauseAgent { robot, for_s, .. } => {
                    if let Some(pid) = pid_of(&format!("agent-{robot}")) {
                        signal(pid, "-STOP");
                        resume.push((Instant::now() + Duration::from_secs_f64(for_s), pid));
                        tracing::info!(robot, sim_s = t, for_s, "fault: agent paused");
                        note(
                            t,
                            Some(robot),
                            format!("fault injected: agent {robot} paused (SIGSTOP) for {for_s} s"),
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
            return Err(Error::Run(format!(
                "the run did not end within {budget:?}; logs in {}",
                log_dir.keep().display()
            )));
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
    let _ = impostor_stop.send(());
    let monitor = match monitor.join() {
        Ok(Ok(report)) => report,
        Ok(Err(e)) => {
            return Err(Error::Run(format!(
                "the safety monitor failed during the run: {e:#}"
            )));
        }
        Err(_) => {
            return Err(Error::Run(
                "the safety monitor panicked during the run".into(),
            ));
        }
    };
    let hostile_sent = hostile.and_then(|h| h.join().ok()).unwrap_or(0);
    let impostor = match impostor.map(|h| h.join()) {
        None => None,
        Some(Ok(Ok(r))) => Some(r),
        Some(Ok(Err(e))) => return Err(Error::Run(format!("the impostor failed: {e:#}"))),
        Some(Err(_)) => return Err(Error::Run("the impostor panicked".into())),
    };
    // The recorder ends on the sim's `finished`; a recorder that missed it is stopped.
    let _ = recorder_stop.send(());
    let recording = match recorder.map(|r| r.join()) {
        None => None,
        Some(Ok(Ok(r))) => Some(r),
        Some(Ok(Err(e))) => {
            return Err(Error::Run(format!(
                "the recorder failed during the run: {e:#}"
            )));
        }
        Some(Err(_)) => return Err(Error::Run("the recorder panicked during the run".into())),
    };
    let router = router.map(router_usage);
    let bad = children.finish(Duration::from_secs(10), &ended);
    if !sim_status.success() {
        // What an impostor achieved is the news of a run it broke.
        let impostor = impostor.as_ref().map_or(String::new(), |r| {
            format!(
                "\nimpostor {}: {} sent, {} accepted{}",
                r.kind,
                r.sent,
                r.accepted,
                serde_json::to_string(&r.messages).map_or(String::new(), |m| format!(" {m}"))
            )
        });
        return Err(Error::Run(format!(
            "the sim failed ({sim_status}):\n{}{impostor}\nlogs in {}",
            log_tail(&logs.join("sim.log")),
            log_dir.keep().display()
        )));
    }
    if !bad.is_empty() {
        tracing::warn!(
            "processes that did not end cleanly: {}; logs in {}",
            bad.join(", "),
            log_dir.keep().display()
        );
    } else if std::env::var_os("CLAIMNAV_KEEP_LOGS").is_some() {
        tracing::info!("logs in {}", log_dir.keep().display());
    }
    let outcome = serde_json::from_str(&text)
        .map_err(|e| Error::Run(format!("reading the sim's outcome: {e}")))?;
    Ok(Launched {
        outcome,
        monitor,
        hostile_sent,
        restarts,
        recording,
        impostor,
        router,
    })
}

/// Parses `ID@S` (kill) or `ID@S:FOR` (pause) of `--kill-agent` / `--pause-agent`.
pub fn parse_agent_fault(text: &str, pause: bool) -> Result<ProcessFault> {
    let bad = || {
        Error::Argument(format!(
            "{text:?}: expected {}",
            if pause {
                "ROBOT@SIM_TIME_S:PAUSE_S, e.g. 2@10:3"
            } else {
                "ROBOT@SIM_TIME_S, e.g. 2@10"
            }
        ))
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
