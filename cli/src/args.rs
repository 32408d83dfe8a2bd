//! The command line: every subcommand's arguments, and the options that `run`, `sim`, `bench`
//! and `coordinator` share ([`FleetOpts`]), validated in one place.

use std::path::PathBuf;

use anyhow::{Result, bail};
use claimnav_coordinator::{ClaimParams, feasibility};
use claimnav_protocol::acl::Identity;
use clap::{Args, Parser, Subcommand, ValueEnum};

#[derive(Debug, Parser)]
#[command(
    name = "claimnav",
    version,
    about = "Fleet navigation by area claims: a fleet of robots shares a building through a claim policy, each robot with its own MPC"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Check, describe, render or route on a map file.
    #[command(subcommand)]
    Map(MapCommand),
    /// Verify the claim policy: safety (no area held twice) and progress (no deadlock).
    Verify(VerifyArgs),
    /// One closed-loop simulation in this process (claims, one MPC per robot, the simulator);
    /// with --connect, the sim process of a distributed run.
    Sim(SimArgs),
    /// The paper's benchmark: scenarios × runs × methods, Markdown tables beside the paper's.
    Bench(BenchArgs),
    /// The main job: a fleet as separate processes on this host (coordinator, sim, one agent
    /// per robot, over Zenoh); stops every process it started.
    Run(RunArgs),
    /// The coordinator process: serves the map and tasks, grants claims.
    Coordinator(CoordinatorArgs),
    /// One robot's agent process: its MPC, configured from its grants.
    Agent(AgentArgs),
    /// Watch a running fleet: record what crosses the wire (MCAP, HTML replay) and serve it
    /// live to Foxglove, from outside the fleet's processes.
    View(ViewCmdArgs),
    /// Give a running lifelong fleet a task, or list its tasks, over the task API (JSON on
    /// Zenoh: docs/task-api.md).
    #[command(subcommand)]
    Task(TaskCommand),
    /// Make a secure fleet's CA and every process's certificate (docs/security.md), or renew
    /// one identity's certificate.
    Certs(CertsArgs),
}

#[derive(Debug, Args)]
pub struct CertsArgs {
    /// The fleet's certificate directory (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The fleet's name (its processes' `--fleet`).
    #[arg(long, default_value = "default", env = "CLAIMNAV_FLEET")]
    pub fleet: String,
    /// How many robots (one agent certificate each: agent-0 …).
    #[arg(long, default_value_t = 3)]
    pub robots: u32,
    /// Renew one identity's key and certificate with the fleet's CA in --out (coordinator,
    /// sim, agent-<i>, observer, operator) instead of making a fleet.
    #[arg(long, value_name = "NAME")]
    pub renew: Option<String>,
}

#[derive(Debug, Subcommand)]
pub enum TaskCommand {
    /// Submit a task; prints the reply (accepted with its id, or rejected with the reason),
    /// and with --follow every change of its state until it is done or failed.
    Submit(TaskSubmitArgs),
    /// Every task the coordinator knows (open ones, and the newest finished), as JSON.
    List(TaskClientArgs),
}

/// Where the fleet's coordinator is.
#[derive(Debug, Clone, Args)]
pub struct TaskClientArgs {
    /// The coordinator's Zenoh endpoint, e.g. tcp/127.0.0.1:7447 (`claimnav run --lifelong`
    /// prints it).
    #[arg(long, required = true)]
    pub connect: Vec<String>,
    /// peer: link to the peers at --connect; client: link only to the Zenoh router (zenohd)
    /// at --connect.
    #[arg(long, default_value_t, env = "CLAIMNAV_ZENOH_MODE")]
    pub mode: claimnav_runtime::transport::Mode,
    /// The fleet's name: the key-space prefix of its processes.
    #[arg(long, default_value = "default", env = "CLAIMNAV_FLEET")]
    pub fleet: String,
    /// How long to wait for the coordinator's answer, s.
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub wait_s: f64,
    /// A secure fleet's certificate directory (`claimnav certs`): every link is mutual TLS
    /// (endpoints tls/HOST:PORT) and what the client receives is checked against the
    /// fleet's access control.
    #[arg(long, value_name = "DIR", env = "CLAIMNAV_TLS")]
    pub tls: Option<PathBuf>,
}

#[derive(Debug, Clone, Args)]
pub struct TaskSubmitArgs {
    #[command(flatten)]
    pub client: TaskClientArgs,
    /// The station to go to (an area name of the map).
    #[arg(
        long,
        conflicts_with = "stations",
        required_unless_present = "stations"
    )]
    pub goal: Option<String>,
    /// Stations to visit in order, comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub stations: Vec<String>,
    /// Only this robot may do it.
    #[arg(long)]
    pub robot: Option<u32>,
    /// Time to stay at each station, s.
    #[arg(long, default_value_t = 0.0, value_name = "S")]
    pub dwell_s: f64,
    /// Higher first.
    #[arg(long, default_value_t = 0)]
    pub priority: i32,
    /// Not before this sim time, s.
    #[arg(long, default_value_t = 0.0, value_name = "S")]
    pub earliest_s: f64,
    /// Repeat the stations as a loop until the run ends.
    #[arg(long)]
    pub patrol: bool,
    /// Follow the task's state changes (one JSON line each) until it is done or failed, for
    /// at most this many seconds.
    #[arg(long, value_name = "S", num_args = 0..=1, default_missing_value = "600")]
    pub follow: Option<f64>,
}

/// Ways to see a run: a recording for Foxglove or Rerun, a replay page.
#[derive(Debug, Clone, Default, Args)]
pub struct ViewArgs {
    /// Record the run to an indexed MCAP file with Foxglove's schemas (open it in Foxglove or
    /// Rerun): poses, plans, commands, states, the map, the claims and the events.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Write a self-contained HTML replay of the run (opens from disk in any browser).
    #[arg(long, value_name = "FILE.html")]
    pub html: Option<PathBuf>,
}

impl ViewArgs {
    pub fn any(&self) -> bool {
        self.record.is_some() || self.html.is_some()
    }
}

#[derive(Debug, Args)]
pub struct ViewCmdArgs {
    /// Zenoh endpoints of the fleet's processes (each: the recorder hears what each publishes;
    /// one router's, where the fleet runs through `zenohd`).
    #[arg(long, required = true)]
    pub connect: Vec<String>,
    /// peer: link to the peers at --connect; client: link only to the Zenoh router (zenohd)
    /// at --connect.
    #[arg(long, default_value_t, env = "CLAIMNAV_ZENOH_MODE")]
    pub mode: claimnav_runtime::transport::Mode,
    /// The fleet's name: the key-space prefix of its processes.
    #[arg(long, default_value = "default", env = "CLAIMNAV_FLEET")]
    pub fleet: String,
    /// Serve the run live over the Foxglove WebSocket protocol on HOST:PORT (connect the
    /// Foxglove app to ws://HOST:PORT).
    #[arg(long, value_name = "HOST:PORT")]
    pub serve: Option<String>,
    #[command(flatten)]
    pub view: ViewArgs,
    /// A secure fleet's certificate directory (`claimnav certs`): every link is mutual TLS
    /// (endpoints tls/HOST:PORT) and what the viewer (the observer's certificate) receives is checked against the
    /// fleet's access control.
    #[arg(long, value_name = "DIR", env = "CLAIMNAV_TLS")]
    pub tls: Option<PathBuf>,
}

/// A fleet that runs continuously: tasks keep coming (docs/tasks.md).
#[derive(Debug, Clone, Default, Args)]
pub struct LifelongArgs {
    /// Run continuously for --duration-s: a random station for any robot each time a robot is
    /// free (drawn with the seed).
    #[arg(long)]
    pub lifelong: bool,
    /// Run continuously on the tasks of this file instead (TOML, docs/tasks.md); implies
    /// --lifelong.
    #[arg(long, value_name = "FILE")]
    pub tasks: Option<PathBuf>,
    /// Lifelong: simulated time to run, s [default: 600].
    #[arg(long, value_name = "S")]
    pub duration_s: Option<f64>,
    /// Lifelong, random tasks: how long a robot stays at each station, s [default: 0].
    #[arg(long, value_name = "S")]
    pub dwell_s: Option<f64>,
}

impl LifelongArgs {
    pub fn any(&self) -> bool {
        self.lifelong || self.tasks.is_some()
    }

    /// The flags given without --lifelong or --tasks (which they would be ignored without).
    pub fn stray(&self) -> Vec<&'static str> {
        let mut out = Vec::new();
        if !self.any() {
            if self.duration_s.is_some() {
                out.push("--duration-s");
            }
            if self.dwell_s.is_some() {
                out.push("--dwell-s");
            }
        }
        out
    }
}

/// A map: a scenario by name or a file.
#[derive(Debug, Clone, Args)]
pub struct MapSource {
    /// A scenario: s1, s2, s3, s4, xl (built in), or any file stem under `./scenarios` or
    /// `$CLAIMNAV_SCENARIOS`.
    #[arg(long, conflicts_with = "map")]
    pub scenario: Option<String>,
    /// A map file (docs/map-format.md).
    #[arg(long)]
    pub map: Option<PathBuf>,
}

impl MapSource {
    pub fn is_given(&self) -> bool {
        self.scenario.is_some() || self.map.is_some()
    }
}

/// The options of one fleet run, shared by `run`, `sim`, `bench` and `coordinator`. Each is
/// `None` when not given, so that a process that would ignore it can refuse it.
#[derive(Debug, Clone, Default, Args)]
pub struct FleetOpts {
    /// Robots (default: 3, 6, 9, 12 for s1..s4; required for other maps).
    #[arg(long)]
    pub robots: Option<usize>,
    /// The instance's seed: start and goal areas and poses, sim noise [default: 1, or
    /// $CLAIMNAV_SEED].
    #[arg(long, env = "CLAIMNAV_SEED")]
    pub seed: Option<u64>,
    /// A run that has not ended by this much simulated time fails [default: 180].
    #[arg(long, value_name = "SIM_S")]
    pub max_time_s: Option<f64>,
    /// Convex subproblems per MPC step (sequential convex programming iterations) [default: 2].
    #[arg(long)]
    pub mpc_iterations: Option<usize>,
    /// Wall-clock cap on one MPC step, s: a step that reaches it is a capped solve (safe stop)
    /// [default: 0.15, the paper's]. Lift it (e.g. 30) for runs that must be reproducible
    /// step for step on a loaded machine: nothing else in a lockstep run reads the clock.
    #[arg(long, value_name = "S")]
    pub mpc_time_cap_s: Option<f64>,
    /// Same-direction following: a robot may follow another into an area both pass the same
    /// way, keeping behind it (`on`, the default); `off` holds every area for one robot at a
    /// time, the paper's rule.
    #[arg(long, value_enum, value_name = "ON|OFF")]
    pub sharing: Option<Switch>,
    /// When a robot claims areas others need: `near` (the default) once it holds at most its
    /// own area ahead, and only to the nearest place to wait that keeps a schedule; `far` as
    /// soon as it is evaluated, through to the first area nobody else needs, and only where the
    /// paper's `T` and head-on tests allow (the policy before issue 11, for comparison).
    #[arg(long, value_enum, value_name = "NEAR|FAR")]
    pub claim_ahead: Option<ClaimAhead>,
}

/// When a robot claims contested areas (`--claim-ahead`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ClaimAhead {
    Near,
    Far,
}

impl ClaimAhead {
    /// `params` with this timing.
    pub fn apply(self, params: ClaimParams) -> ClaimParams {
        let near = ClaimParams::default();
        match self {
            Self::Near => ClaimParams {
                short_claims: near.short_claims,
                claim_lead: near.claim_lead,
                trap_filters: near.trap_filters,
                ask_when_waiting: near.ask_when_waiting,
                ..params
            },
            Self::Far => ClaimParams {
                short_claims: false,
                claim_lead: None,
                trap_filters: true,
                ask_when_waiting: false,
                ..params
            },
        }
    }
}

/// A feature switched on or off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Switch {
    On,
    Off,
}

impl Switch {
    pub fn is_on(self) -> bool {
        self == Self::On
    }
}

/// [`FleetOpts`] checked and with their defaults.
#[derive(Debug, Clone, Copy)]
pub struct Fleet {
    pub robots: usize,
    pub seed: u64,
    pub max_time_s: f64,
    /// The MPC's parameters (iterations and time cap from the options, the rest Table I's).
    pub mpc: claimnav_agent::MpcParams,
    /// The claim policy's parameters (`--sharing` applied).
    pub claims: ClaimParams,
}

impl FleetOpts {
    /// The options with their defaults; `default_robots` is the scenario's robot count.
    pub fn validate(&self, map_label: &str, default_robots: Option<usize>) -> Result<Fleet> {
        let robots = match self.robots.or(default_robots) {
            Some(r) if r > 0 => r,
            Some(_) => bail!("--robots must be at least 1"),
            None => bail!("give --robots (at least 1) for {map_label}"),
        };
        let max_time_s = self.max_time_s.unwrap_or(180.0);
        if !(max_time_s.is_finite() && max_time_s > 0.0) {
            bail!("--max-time-s must be a positive number of seconds, not {max_time_s}");
        }
        Ok(Fleet {
            robots,
            seed: self.seed.unwrap_or(1),
            max_time_s,
            mpc: mpc_params(self.mpc_iterations, self.mpc_time_cap_s)?,
            claims: self
                .claim_ahead
                .unwrap_or(ClaimAhead::Near)
                .apply(ClaimParams {
                    sharing: self.sharing.is_none_or(Switch::is_on),
                    ..ClaimParams::default()
                }),
        })
    }

    /// The flags given (for a process that refuses them).
    pub fn given(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        if self.robots.is_some() {
            v.push("--robots");
        }
        if self.max_time_s.is_some() {
            v.push("--max-time-s");
        }
        if self.mpc_iterations.is_some() {
            v.push("--mpc-iterations");
        }
        if self.mpc_time_cap_s.is_some() {
            v.push("--mpc-time-cap-s");
        }
        if self.sharing.is_some() {
            v.push("--sharing");
        }
        if self.claim_ahead.is_some() {
            v.push("--claim-ahead");
        }
        v
    }
}

/// The MPC's parameters with `--mpc-iterations` and `--mpc-time-cap-s` applied and checked.
pub fn mpc_params(
    iterations: Option<usize>,
    time_cap_s: Option<f64>,
) -> Result<claimnav_agent::MpcParams> {
    let mut mpc = claimnav_agent::MpcParams::default();
    if let Some(n) = iterations {
        if n == 0 {
            bail!("--mpc-iterations must be at least 1");
        }
        mpc.iterations = n;
    }
    if let Some(cap) = time_cap_s {
        if !(cap.is_finite() && cap > 0.0) {
            bail!("--mpc-time-cap-s must be a positive number of seconds, not {cap}");
        }
        mpc.time_cap_s = cap;
    }
    Ok(mpc)
}

/// Zenoh endpoints and the fleet's name, for the process subcommands.
#[derive(Debug, Clone, Args)]
pub struct NetArgs {
    /// Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (default: a free loopback port).
    #[arg(long)]
    pub listen: Vec<String>,
    /// Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447.
    #[arg(long)]
    pub connect: Vec<String>,
    /// peer: listen (--listen) and link to the peers at --connect; client: link only to the
    /// Zenoh router (zenohd) at --connect, listen nowhere.
    #[arg(long, default_value_t, env = "CLAIMNAV_ZENOH_MODE")]
    pub mode: claimnav_runtime::transport::Mode,
    /// The fleet's name: the key-space prefix of one run's processes.
    #[arg(long, default_value = "default", env = "CLAIMNAV_FLEET")]
    pub fleet: String,
    /// Inject faults into what this process sends (see `claimnav run --help`).
    #[arg(long)]
    pub faults: Option<claimnav_runtime::faults::FaultSpec>,
    /// A secure fleet's certificate directory (`claimnav certs`): every link is mutual TLS
    /// (endpoints tls/HOST:PORT) and what this process receives is checked against the
    /// fleet's access control.
    #[arg(long, value_name = "DIR", env = "CLAIMNAV_TLS")]
    pub tls: Option<PathBuf>,
}

impl NetArgs {
    /// The process's transport, with the certificate of `who` when the fleet is secure.
    pub fn transport(&self, who: Identity) -> Result<claimnav_runtime::Transport> {
        Ok(claimnav_runtime::Transport {
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            mode: self.mode,
            faults: self.faults.clone(),
            tls: tls_of(self.tls.as_deref(), who)?,
        })
    }
}

/// The TLS files of `who` in a fleet's certificate directory, if one is given.
pub fn tls_of(
    dir: Option<&std::path::Path>,
    who: Identity,
) -> Result<Option<claimnav_runtime::certs::Tls>> {
    dir.map(|d| claimnav_runtime::certs::Tls::load(d, who))
        .transpose()
        .map_err(Into::into)
}

/// How robots are coordinated, as separate processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum)]
pub enum ProcessMethod {
    /// The paper's method: area claims, one single-robot MPC per robot.
    #[default]
    Claim,
    /// No coordination: each robot plans as if alone (the paper's `never` baseline).
    Never,
}

impl From<ProcessMethod> for claimnav_protocol::msg::Method {
    fn from(m: ProcessMethod) -> Self {
        match m {
            ProcessMethod::Claim => Self::Claim,
            ProcessMethod::Never => Self::Never,
        }
    }
}

/// How robots are coordinated, in process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// The paper's method: area claims, one single-robot MPC per robot.
    Claim,
    /// Area claims with every area held by one robot at a time (`claim --sharing off`).
    Exclusive,
    /// No coordination: each robot plans as if alone (the paper's `never` baseline).
    Never,
    /// The paper's earlier work: one MPC per coordinating group with robot–robot constraints,
    /// solved centrally (in process only).
    Joint,
}

impl From<MethodArg> for claimnav_runner::Method {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Claim => Self::Claim,
            MethodArg::Exclusive => Self::Exclusive,
            MethodArg::Never => Self::Never,
            MethodArg::Joint => Self::Joint,
        }
    }
}

#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub source: MapSource,
    #[command(flatten)]
    pub fleet: FleetOpts,
    /// How robots are coordinated (`joint` plans groups centrally: `claimnav sim --method
    /// joint`).
    #[arg(long, value_enum, default_value_t)]
    pub method: ProcessMethod,
    /// Pace control at wall-clock 5 Hz (the sim still integrates at 50 Hz) instead of
    /// lockstep, where each step waits for every robot's command (not reproducible).
    #[arg(long)]
    pub realtime: bool,
    /// Inject faults into every process's messages, seeded: comma-separated `drop=P`, `dup=P`,
    /// `delay=P:MSms`, `reorder=P`, `keys=CLASS+…` (pose, cmd, progress, grant, report, hello,
    /// finished; default every key), `seed=N`. Example: `drop=0.2,dup=0.05`.
    #[arg(long)]
    pub faults: Option<claimnav_runtime::faults::FaultSpec>,
    /// Kill the coordinator at this sim time (s) and start a new one on the same endpoint
    /// (repeatable).
    #[arg(long, value_name = "SIM_TIME_S")]
    pub kill_coordinator_at: Vec<f64>,
    /// Kill an agent process at a sim time: `ROBOT@SIM_TIME_S` (repeatable).
    #[arg(long, value_name = "ROBOT@S")]
    pub kill_agent: Vec<String>,
    /// Pause an agent process (SIGSTOP, then SIGCONT): `ROBOT@SIM_TIME_S:PAUSE_S` (repeatable).
    #[arg(long, value_name = "ROBOT@S:FOR")]
    pub pause_agent: Vec<String>,
    /// Publish this many hostile messages per second onto every key during the run (random
    /// bytes, stale or misaddressed grants, impossible progress, poses off the map, …).
    #[arg(long, default_value_t = 0.0, value_name = "PER_S")]
    pub hostile: f64,
    /// Mutual TLS on every link, with a CA and certificates made for the run, and the fleet's
    /// access control enforced by every process (who may say what: docs/security.md).
    #[arg(long)]
    pub secure: bool,
    /// Start one more process that attacks the run and reports what it achieved in the
    /// JSON's `impostor`: nocert (no certificate), robot:ID (robot ID's valid certificate,
    /// forging grants, progress, commands, poses and setup replies) or replay.
    #[arg(long, value_name = "KIND")]
    pub impostor: Option<claimnav_runtime::impostor::ImpostorKind>,
    /// Every robot a ROS 2 base: the sim's robots publish odometry and take cmd_vel over
    /// rmw_zenoh, and every agent drives its robot through them (at wall-clock pace).
    #[arg(long)]
    pub ros: bool,
    /// The router topology: start one Zenoh router (`zenohd`) and make every process its
    /// client (none listens, each reaches the others through the router only). The JSON's
    /// `transport.router` gives its CPU and memory.
    #[arg(long)]
    pub router: bool,
    /// The `zenohd` binary of --router (`cargo install zenohd --version 1.10.2 --locked`).
    #[arg(
        long,
        value_name = "PATH",
        env = "CLAIMNAV_ZENOHD",
        default_value = "zenohd"
    )]
    pub zenohd: PathBuf,
    /// Print every metric as one JSON object instead of the summary lines.
    #[arg(long)]
    pub json: bool,
    /// Draw every robot's trajectory to this SVG file.
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
    #[command(flatten)]
    pub view: ViewArgs,
    /// Serve the run live over the Foxglove WebSocket protocol on HOST:PORT while it goes
    /// (connect the Foxglove app to ws://HOST:PORT; with --realtime, watch it as it happens).
    #[arg(long, value_name = "HOST:PORT")]
    pub serve: Option<String>,
    #[command(flatten)]
    pub lifelong: LifelongArgs,
    /// The coordinator's Zenoh endpoint (default: a free loopback port): where outside
    /// systems reach the task API of a lifelong run.
    #[arg(long, value_name = "ENDPOINT")]
    pub coordinator_listen: Option<String>,
    /// The fleet's name, the key-space prefix of the run's processes (default: run<pid>).
    #[arg(long)]
    pub fleet_name: Option<String>,
}

#[derive(Debug, Args)]
pub struct CoordinatorArgs {
    #[command(flatten)]
    pub source: MapSource,
    #[command(flatten)]
    pub fleet: FleetOpts,
    #[arg(long, value_enum, default_value_t)]
    pub method: ProcessMethod,
    #[command(flatten)]
    pub net: NetArgs,
    #[command(flatten)]
    pub lifelong: LifelongArgs,
    /// For a sim at wall-clock pace (its --realtime): decide each robot's report as it comes,
    /// so that no robot's grant waits for another robot's report (lockstep otherwise).
    #[arg(long, env = "CLAIMNAV_REALTIME")]
    pub realtime: bool,
}

#[derive(Debug, Args)]
pub struct AgentArgs {
    /// The robot this agent drives (0-based).
    #[arg(long)]
    pub id: u32,
    /// Convex subproblems per MPC step [default: 2].
    #[arg(long)]
    pub mpc_iterations: Option<usize>,
    /// Wall-clock cap on one MPC step, s [default: 0.15].
    #[arg(long, value_name = "S")]
    pub mpc_time_cap_s: Option<f64>,
    /// How long to wait for the coordinator, for the sim's first pose or for a grant, s.
    #[arg(long, default_value_t = 30.0)]
    pub patience_s: f64,
    #[command(flatten)]
    pub net: NetArgs,
    #[command(flatten)]
    pub ros: AgentRosArgs,
}

/// Driving a ROS 2 base over rmw_zenoh (docs/ros2.md).
#[derive(Debug, Args)]
pub struct AgentRosArgs {
    /// Drive a ROS 2 base: the robot's pose from a ROS topic, its commands on cmd_vel, over
    /// rmw_zenoh (no ROS install needed here). The claims still go to the coordinator.
    #[arg(long)]
    pub ros: bool,
    /// The robot's ROS graph: where its Zenoh router (rmw_zenoh's `rmw_zenohd`) or a ROS peer
    /// listens (repeatable).
    #[arg(long, value_name = "ENDPOINT", default_value = "tcp/127.0.0.1:7447")]
    pub ros_connect: Vec<String>,
    /// The ROS domain id (ROS_DOMAIN_ID).
    #[arg(long, default_value_t = 0, env = "ROS_DOMAIN_ID")]
    pub ros_domain: u32,
    /// The robot's namespace [default: /robot_<ID>]; relative topics are under it.
    #[arg(long, value_name = "NS")]
    pub ros_namespace: Option<String>,
    /// The topic of the robot's pose: nav_msgs/msg/Odometry, or with --pose-msg pose a
    /// geometry_msgs/msg/PoseWithCovarianceStamped (a localiser's `amcl_pose`).
    #[arg(long, default_value = "odom")]
    pub pose_topic: String,
    /// The pose topic's type [default: pose for a topic named amcl_pose, else odometry].
    #[arg(long, value_enum)]
    pub pose_msg: Option<PoseMsgArg>,
    /// The topic the agent publishes geometry_msgs/msg/Twist commands on.
    #[arg(long, default_value = "cmd_vel")]
    pub cmd_topic: String,
    /// The frame the pose must be in (its header's frame_id); any other is refused
    /// [default: odom for odometry, map for a pose].
    #[arg(long, value_name = "FRAME")]
    pub ros_frame_id: Option<String>,
    /// Where that frame sits in the claimnav map: X,Y,YAW (m, m, rad): a point p of the ROS
    /// frame is R(YAW) p + (X, Y) on the map.
    #[arg(
        long,
        value_name = "X,Y,YAW",
        default_value = "0,0,0",
        allow_hyphen_values = true
    )]
    pub ros_map_frame: claimnav_protocol::ros::MapFrame,
    /// No valid pose for this long: zero velocity until one comes, s.
    #[arg(long, value_name = "S", default_value_t = 0.5)]
    pub pose_timeout_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PoseMsgArg {
    /// nav_msgs/msg/Odometry.
    Odometry,
    /// geometry_msgs/msg/PoseWithCovarianceStamped.
    Pose,
}

#[derive(Debug, Args)]
pub struct SimArgs {
    #[command(flatten)]
    pub source: MapSource,
    #[command(flatten)]
    pub fleet: FleetOpts,
    /// How robots are coordinated [default: claim].
    #[arg(long, value_enum)]
    pub method: Option<MethodArg>,
    /// Print every metric as one JSON object instead of the summary line.
    #[arg(long)]
    pub json: bool,
    /// Draw every robot's trajectory (start square, goal ring, collisions as red crosses).
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
    /// Threads for the robots' MPC solves and the solo runs (the result is the same for any
    /// count) [default: the machine's cores].
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    #[command(flatten)]
    pub view: ViewArgs,
    #[command(flatten)]
    pub lifelong: LifelongArgs,
    /// Run as the sim process of a distributed run, reached over these Zenoh endpoints (the
    /// map, the robots and the method then come from the coordinator).
    #[arg(long)]
    pub connect: Vec<String>,
    /// Sim process: Zenoh endpoint to listen on.
    #[arg(long)]
    pub listen: Vec<String>,
    /// Sim process: peer (listen on --listen, link to the peers at --connect) or client (link
    /// only to the Zenoh router at --connect).
    #[arg(long, default_value_t, env = "CLAIMNAV_ZENOH_MODE")]
    pub mode: claimnav_runtime::transport::Mode,
    /// Sim process: the fleet's name [default: default, or $CLAIMNAV_FLEET].
    #[arg(long = "fleet", env = "CLAIMNAV_FLEET")]
    pub fleet_name: Option<String>,
    /// Sim process: pace control at wall-clock 5 Hz instead of lockstep.
    #[arg(long, env = "CLAIMNAV_REALTIME")]
    pub realtime: bool,
    /// Sim process: inject faults into what it sends (see `claimnav run --help`).
    #[arg(long)]
    pub faults: Option<claimnav_runtime::faults::FaultSpec>,
    /// Sim process: wait for this many recorders (`claimnav view`) to hear every agent before
    /// the first step, so that they record the whole run.
    #[arg(long, default_value_t = 0)]
    pub watchers: usize,
    /// Sim process: a secure fleet's certificate directory (`claimnav certs`): every link is mutual TLS
    /// (endpoints tls/HOST:PORT) and what this process receives is checked against the
    /// fleet's access control.
    #[arg(long, value_name = "DIR", env = "CLAIMNAV_TLS")]
    pub tls: Option<PathBuf>,
    /// Sim process: every robot a ROS 2 base over rmw_zenoh (node base in /robot_<i>:
    /// odometry on odom, Twist on cmd_vel, a 0.5 s command watchdog), at wall-clock pace.
    #[arg(long)]
    pub ros: bool,
    /// Sim process with --ros: the ROS graph's endpoint to listen on (the agents'
    /// --ros-connect).
    #[arg(long, value_name = "ENDPOINT")]
    pub ros_listen: Vec<String>,
    /// Sim process with --ros: the ROS domain id.
    #[arg(long, default_value_t = 0, env = "ROS_DOMAIN_ID")]
    pub ros_domain: u32,
}

impl SimArgs {
    /// Whether this is the sim process of a distributed run.
    pub fn is_process(&self) -> bool {
        !self.connect.is_empty() || !self.listen.is_empty()
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodChoice {
    Claim,
    /// Claims with sharing off (the paper's exclusive rule).
    Exclusive,
    Never,
    Joint,
    /// claim, exclusive, joint and never.
    All,
}

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Scenarios (s1, s2, s3, s4, any scenario name), comma-separated, or `all` for s1..s4.
    #[arg(long, value_delimiter = ',', default_value = "all")]
    pub scenario: Vec<String>,
    #[command(flatten)]
    pub fleet: FleetOpts,
    /// Runs per scenario and method (run r uses seed + r, the same instance for every method).
    #[arg(long, default_value_t = 50)]
    pub runs: usize,
    #[arg(long, value_enum, default_value_t = MethodChoice::All)]
    pub method: MethodChoice,
    /// Runs in parallel (default: the machine's cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Print JSON (per scenario and method) instead of the Markdown tables.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub lifelong: LifelongArgs,
    /// Also write the Markdown tables to this file.
    #[arg(long, value_name = "FILE")]
    pub markdown: Option<PathBuf>,
}

#[derive(Debug, Subcommand)]
pub enum MapCommand {
    /// Validate a map file; prints a one-line summary or the located errors.
    Check { file: PathBuf },
    /// List a map's areas (id, kind, station, sub-areas), to name them in `map route`.
    Info {
        file: PathBuf,
        /// One JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Draw a map as SVG.
    Render {
        file: PathBuf,
        /// Output file.
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Print the shortest route between two areas.
    Route {
        file: PathBuf,
        from: String,
        to: String,
    },
    /// Write a map of any size (checked by the same loader as `map check` before it is written).
    #[command(subcommand)]
    Generate(GenerateCommand),
}

#[derive(Debug, Subcommand)]
pub enum GenerateCommand {
    /// Parallel north–south aisles between two two-lane cross corridors, docks at both ends of
    /// every aisle (`docs/map-format.md`, "Generated maps").
    Warehouse {
        /// Aisles, west to east.
        #[arg(long, default_value_t = 6)]
        aisles: usize,
        /// Length of each aisle between its two junctions, m.
        #[arg(long, default_value_t = 4.8, value_name = "M")]
        aisle_length_m: f64,
        /// Docks (stations) side by side at each end of each aisle.
        #[arg(long, default_value_t = 2, value_name = "S")]
        stations_per_aisle_end: usize,
        /// Aisles of two one-way lanes (robots pass each other) instead of one lane with a
        /// pocket halfway.
        #[arg(long)]
        two_lane: bool,
        /// Output file (default: standard output).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PolicyArg {
    /// claimnav's policy (Algorithm 1 with the documented fixes).
    Claimnav,
    /// Algorithm 1 as printed in the paper, for comparison.
    Paper,
}

#[derive(Debug, Args)]
pub struct VerifyArgs {
    #[command(flatten)]
    pub source: MapSource,
    /// Robots per instance.
    #[arg(long, default_value_t = 3)]
    pub robots: usize,
    /// Random mode: how many feasible instances to verify.
    #[arg(long, default_value_t = 1000)]
    pub instances: u64,
    /// Seed of the random mode (instance t uses seed + t).
    #[arg(long, default_value_t = 1, env = "CLAIMNAV_SEED")]
    pub seed: u64,
    /// Explore every reachable state of every start/goal combination instead.
    #[arg(long)]
    pub exhaustive: bool,
    /// Exhaustive mode: start/goal candidates are the stations only (default: every area that
    /// allows waiting).
    #[arg(long)]
    pub stations_only: bool,
    /// Stop after this much wall time and report what was covered (also on Ctrl-C).
    #[arg(long, value_name = "S")]
    pub max_seconds: Option<f64>,
    /// Lifelong operation: every robot takes --tasks-per-robot tasks one after another from
    /// the dispatcher, routes change as they do; the adversary interleaves crossings,
    /// dispatches and long-waiting robots' requests.
    #[arg(long)]
    pub lifelong: bool,
    /// Lifelong: tasks per robot in every stream.
    #[arg(long, default_value_t = 2, value_name = "K")]
    pub tasks_per_robot: usize,
    #[arg(long, value_enum, default_value_t = PolicyArg::Claimnav)]
    pub policy: PolicyArg,
    /// Claim horizon N_ch (a lifelong fleet's is capped at 2: `lifelong::LIFELONG_N_CH`).
    #[arg(long, default_value_t = 4)]
    pub n_ch: usize,
    /// Semantic horizon N_h.
    #[arg(long, default_value_t = 4)]
    pub n_h: usize,
    /// State budget of the schedule search (feasibility check, progress fallback).
    #[arg(long, default_value_t = feasibility::DEFAULT_BUDGET_STATES)]
    pub budget_states: usize,
    /// State budget of the schedule check that guards optional partial claims.
    #[arg(long, default_value_t = ClaimParams::default().partial_budget_states)]
    pub partial_budget_states: usize,
    /// Same-direction following (see `claimnav run --help`); `off` verifies the exclusive
    /// rule.
    #[arg(long, value_enum, default_value_t = Switch::On, value_name = "ON|OFF")]
    pub sharing: Switch,
    /// When a robot claims contested areas (see `claimnav run --help`).
    #[arg(long, value_enum, default_value_t = ClaimAhead::Near, value_name = "NEAR|FAR")]
    pub claim_ahead: ClaimAhead,
    /// Print one JSON object instead of a summary.
    #[arg(long)]
    pub json: bool,
    /// Draw the counterexample, if one is found, as SVG: each robot's route, what it holds at
    /// the failure, where it stands.
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
}
