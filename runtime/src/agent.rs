//! One robot's agent process: fetches the setup, then for every pose the sim publishes it
//! reports its progress to the coordinator, waits for the step's grant, configures its MPC
//! from the granted areas only ([`claimnav_agent::config`]) and sends its command.

use std::time::{Duration, Instant};

use crate::error::{Error, Result};
use claimnav_agent::config::{StepInput, advance_index};
use claimnav_agent::{Holding, Mpc, MpcParams, MpcStatus, StepDetail, co_holder_wall, leader_wall};
use claimnav_map::geometry::disc_in_union;
use claimnav_map::{AreaId, InterfaceId, SemanticMap, Vec2, robot};
use claimnav_protocol::PROTOCOL_VERSION;
use claimnav_protocol::keys::RobotTopic;
use claimnav_protocol::msg::{
    AgentReport, Command, Epoch, Grant, Hello, Plan, Pose, Progress, Role, Route, Setup,
    SolveOutcome,
};

use crate::ros::{NodeTokens, RosGraph, RosPublisher};
use crate::transport::{Bus, NewestSubscription, Transport, cpu_time_s, decode_sample};
use claimnav_protocol::msg::RosBaseReport;
use claimnav_protocol::ros::{
    self, MapFrame, Odometry, PlanarPose, PoseWithCovarianceStamped, RosNode, Twist,
};

#[derive(Debug, Clone)]
pub struct AgentConfig {
    pub transport: Transport,
    pub fleet: String,
    pub robot: u32,
    pub mpc: MpcParams,
    /// How long to wait for the coordinator's setup, and for a grant, before giving up.
    pub patience: Duration,
    /// Drive a ROS 2 base instead of the sim's robot: its pose from a ROS topic, its commands
    /// on `cmd_vel`.
    pub ros: Option<RosAgent>,
}

/// Which ROS message carries the robot's pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseMsg {
    /// `nav_msgs/msg/Odometry` (a base's odometry; its speed is read from it too).
    Odometry,
    /// `geometry_msgs/msg/PoseWithCovarianceStamped` (a localiser's pose, e.g. `amcl_pose`;
    /// the speed is taken to be the last one commanded).
    PoseWithCovarianceStamped,
}

/// How an agent drives a ROS 2 base over rmw_zenoh ([`claimnav_protocol::ros`]).
#[derive(Debug, Clone)]
pub struct RosAgent {
    /// The robot's ROS graph: where its rmw_zenoh router (or a peer) is.
    pub transport: Transport,
    /// The agent's node: domain, the robot's namespace, the node's name.
    pub node: RosNode,
    pub pose_topic: String,
    pub pose_msg: PoseMsg,
    pub cmd_topic: String,
    /// The frame a pose must be given in; a pose in any other is refused.
    pub frame_id: String,
    /// Where that frame sits in the claimnav map.
    pub map_frame: MapFrame,
    /// No valid pose for this long: the agent sends zero velocity and takes no step until a
    /// fresh one comes.
    pub pose_timeout: Duration,
}

/// A ROS 2 base as the agent drives it: the newest valid pose, a control clock of its own
/// (a base publishes odometry at its own rate), and `cmd_vel`.
struct RosBase {
    graph: RosGraph,
    cmd: RosPublisher,
    _tokens: NodeTokens,
    poses: NewestSubscription,
    cfg: RosAgent,
    period: Duration,
    /// When the next step is due (none before the first pose).
    due: Option<Instant>,
    step: u64,
    newest: Option<(PlanarPose, Instant)>,
    /// Since when no valid pose has come (the pose timeout passed).
    lost_since: Option<Instant>,
    last_v_mps: f64,
    report: RosBaseReport,
}

impl RosBase {
    async fn open(cfg: &RosAgent, period_s: f64) -> Result<Self> {
        let graph = RosGraph::open(&cfg.transport).await?;
        let pose_ty = match cfg.pose_msg {
            PoseMsg::Odometry => ros::ODOMETRY,
            PoseMsg::PoseWithCovarianceStamped => ros::POSE_WITH_COVARIANCE_STAMPED,
        };
        let (mut pubs, tokens) = graph
            .node(
                &cfg.node,
                &[(&cfg.cmd_topic, ros::TWIST)],
                &[(&cfg.pose_topic, pose_ty)],
            )
            .await?;
        let fq = cfg
            .node
            .topic(&cfg.pose_topic)
            .map_err(|e| Error::Argument(e.to_string()))?;
        let poses = graph
            .subscribe_newest(&ros::data_key(cfg.node.domain, &fq, pose_ty), 16)
            .await?;
        let cmd = pubs
            .pop()
            .ok_or_else(|| Error::Run("no cmd_vel publisher".into()))?;
        let period = Duration::from_secs_f64(period_s.max(1e-3));
        Ok(Self {
            graph,
            cmd,
            _tokens: tokens,
            poses,
            cfg: cfg.clone(),
            period,
            due: None,
            step: 0,
            newest: None,
            lost_since: None,
            last_v_mps: 0.0,
            report: RosBaseReport::default(),
        })
    }

    /// A pose message, in the map, or why it is refused.
    fn read(&self, s: &zenoh::sample::Sample) -> std::result::Result<PlanarPose, String> {
        let bytes = s.payload().to_bytes();
        let frame = &self.cfg.frame_id;
        let p = match self.cfg.pose_msg {
            PoseMsg::Odometry => {
                let o: Odometry = ros::decode(&bytes).map_err(|e| e.to_string())?;
                self.cfg.map_frame.odometry(&o, frame)?
            }
            PoseMsg::PoseWithCovarianceStamped => {
                let m: PoseWithCovarianceStamped =
                    ros::decode(&bytes).map_err(|e| e.to_string())?;
                self.cfg.map_frame.planar(&m.header, &m.pose.pose, frame)?
            }
        };
        Ok(p)
    }

    /// The pose of the next control step: the first valid pose heard once the step is due
    /// (a quarter period early at most: a base's odometry need not be in phase with this
    /// clock, and at the control rate itself it jitters), so the agent acts on a fresh pose
    /// at once. While no valid pose comes for the pose timeout, it sends zero velocity every
    /// control period and takes no step.
    async fn next_pose(
        &mut self,
        core: &AgentCore,
        rejected: &mut crate::transport::Rejections,
    ) -> Result<Pose> {
        let robot = core.id;
        let slack = self.period / 4;
        loop {
            let now = tokio::time::Instant::now();
            let quiet_until = match self.newest {
                Some((_, at)) => tokio::time::Instant::from_std(at) + self.cfg.pose_timeout,
                None => self
                    .lost_since
                    .map_or(now + self.cfg.pose_timeout, |_| now + self.period),
            };
            tokio::select! {
                s = self.poses.recv_async() => {
                    let Ok(s) = s else {
                        return Err(Error::zenoh("receiving poses", "the ROS session closed"));
                    };
                    self.report.poses_received += 1;
                    let p = match self.read(&s).and_then(|p| core.near_held(p.x_m, p.y_m).map(|()| p)) {
                        Ok(p) => p,
                        Err(why) => {
                            self.report.poses_refused += 1;
                            rejected.note(&format!("agent {robot} (ros)"), why);
                            continue;
                        }
                    };
                    let now = Instant::now();
                    self.newest = Some((p, now));
                    if self.lost_since.take().is_some() {
                        tracing::info!(topic = %self.cfg.pose_topic, "poses again");
                    }
                    if self.due.is_some_and(|due| now + slack < due) {
                        continue;
                    }
                    self.due = Some(self.due.map_or(now, |d| d + self.period).max(now + self.period - slack));
                    let step = self.step;
                    self.step += 1;
                    return Ok(Pose {
                        step,
                        t_s: step as f64 * self.period.as_secs_f64(),
                        robot,
                        x_m: p.x_m,
                        y_m: p.y_m,
                        heading_rad: p.heading_rad,
                        v_mps: p.v_mps.unwrap_or(self.last_v_mps),
                    });
                }
                _ = tokio::time::sleep_until(quiet_until) => {
                    if self.lost_since.is_none() {
                        tracing::warn!(topic = %self.cfg.pose_topic, timeout_s = self.cfg.pose_timeout.as_secs_f64(), "no fresh pose: zero velocity until one comes");
                        self.lost_since = Some(Instant::now());
                    }
                    self.newest = None;
                    self.report.pose_timeouts += 1;
                    self.stop().await?;
                }
            }
        }
    }

    /// The pose just used was refused after all: it is not where the robot is, so the agent
    /// acts as on a lost pose.
    fn forget_pose(&mut self) {
        self.newest = None;
        self.report.poses_refused += 1;
    }

    async fn drive(&mut self, c: &Command) -> Result<()> {
        self.last_v_mps = c.v_mps;
        self.report.twists_sent += 1;
        self.graph
            .publish(&self.cmd, &Twist::planar(c.v_mps, c.omega_radps))
            .await
    }

    async fn stop(&mut self) -> Result<()> {
        self.last_v_mps = 0.0;
        self.report.twists_sent += 1;
        self.report.stops_sent += 1;
        self.graph.publish(&self.cmd, &Twist::default()).await
    }
}

/// Where an agent's commands go: the sim's robot (claimnav's own key) or a ROS 2 base.
async fn send_command(bus: &Bus, base: Option<&mut RosBase>, id: u32, c: &Command) -> Result<()> {
    match base {
        Some(b) => b.drive(c).await,
        None => bus.put(&bus.keys.robot(id, RobotTopic::Cmd), c).await,
    }
}

async fn next_ros_pose(
    base: &mut Option<RosBase>,
    core: &AgentCore,
    rejected: &mut crate::transport::Rejections,
) -> Result<Pose> {
    match base {
        Some(b) => b.next_pose(core, rejected).await,
        None => std::future::pending().await,
    }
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
    // A lifelong run's new routes (the newest is the one that counts).
    let route_sub = bus
        .subscribe_newest(&keys.robot(id, RobotTopic::Route), 8)
        .await?;
    let finished_sub = bus.subscribe(&keys.finished()).await?;
    let _alive = bus.alive(Role::Agent, Some(id)).await?;
    let setup = bus.fetch_setup(cfg.patience).await?;
    let mut core = AgentCore::new(id, &setup, cfg.mpc)?;
    let mut base = match &cfg.ros {
        Some(r) => Some(RosBase::open(r, setup.dt_control_s).await?),
        None => None,
    };
    let pose_source = match &cfg.ros {
        Some(r) => format!("no valid pose on ROS topic {}", r.pose_topic),
        None => "no pose from the sim".to_owned(),
    };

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
    let mut started = false;

    'run: loop {
        // Wait for a pose (saying hello until the first, repeating the progress between).
        let pose: Pose = tokio::select! {
            _ = hello_tick.tick(), if !started => {
                if first_pose.expired() {
                    return Err(Error::Timeout {
                        what: format!("agent {id}: {pose_source}"),
                        after: cfg.patience,
                        hint: if cfg.ros.is_some() {
                            " (the coordinator answered): is --ros-connect the robot's ROS graph, and --ros-namespace, --pose-topic and --ros-frame-id its own?".into()
                        } else {
                            " (the coordinator answered): is this agent connected to the sim's endpoint too (a second --connect)?".into()
                        },
                    });
                }
                bus.put(&keys.hello(Role::Agent, Some(id)), &hello).await?;
                continue;
            }
            s = route_sub.recv_async() => {
                let Ok(s) = s else { break };
                hear_route(&mut core, &s, &who, &mut rejected);
                continue;
            }
            _ = heartbeat.tick(), if core.has_reported() => {
                // Between poses: repeat where we are and what we hold (a restarted
                // coordinator rebuilds its state from these before granting anything).
                if let Some(p) = core.repeat_progress() {
                    bus.put(&keys.robot(id, RobotTopic::Progress), &p).await?;
                }
                continue;
            }
            p = next_ros_pose(&mut base, &core, &mut rejected), if base.is_some() => p?,
            s = pose_sub.recv_async(), if base.is_none() => {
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
                match f.map(|s| crate::transport::decode_finished(&s, &setup)) {
                    Ok(Ok(_)) | Err(_) => break,
                    Ok(Err(e)) => { rejected.note(&who, format_args!("{e:#}")); continue; }
                }
            }
            _ = tokio::signal::ctrl_c() => break,
        };
        let began = Instant::now();
        let progress = match core.observe(&pose) {
            Observed::Refused(why) => {
                rejected.note(&who, why);
                if let Some(b) = base.as_mut() {
                    b.forget_pose();
                }
                continue;
            }
            Observed::Repeat(c) => {
                started = true;
                send_command(&bus, base.as_mut(), id, &c).await?;
                continue;
            }
            Observed::Stale => continue,
            Observed::Report(p) => p,
        };
        started = true;
        bus.put(&keys.robot(id, RobotTopic::Progress), &progress)
            .await?;
        let prepare_s = began.elapsed().as_secs_f64();
        // Wait for this step's grant, repeating the report while it does not come.
        let mut patience = crate::transport::Patience::new(cfg.patience);
        let mut stopped = false;
        let mut backoff = crate::transport::Backoff::new(Duration::from_millis(20));
        let mut repeat_at = tokio::time::Instant::now() + backoff.wait();
        while !core.granted(pose.step) {
            tokio::select! {
                s = grant_sub.recv_async() => {
                    let Ok(s) = s else { break 'run };
                    match decode_sample::<Grant>(&s) {
                        Ok(g) => if let Err(why) = core.receive_grant(g) {
                            rejected.note(&who, why);
                        },
                        Err(e) => rejected.note(&who, format_args!("{e:#}")),
                    }
                }
                s = route_sub.recv_async() => {
                    let Ok(s) = s else { break 'run };
                    hear_route(&mut core, &s, &who, &mut rejected);
                }
                _ = tokio::time::sleep_until(repeat_at) => {
                    repeat_at = tokio::time::Instant::now() + backoff.wait();
                    if patience.expired() {
                        return Err(Error::Timeout {
                            what: format!("agent {id}: no grant for step {}", pose.step),
                            after: cfg.patience,
                            hint: String::new(),
                        });
                    }
                    if let Some(p) = core.repeat_progress() {
                        bus.put(&keys.robot(id, RobotTopic::Progress), &p).await?;
                    }
                    // A ROS base goes on with its last command: past one period without the
                    // grant it is told to stop (the sim's robot waits for its command).
                    if let Some(b) = base.as_mut()
                        && !stopped
                        && began.elapsed() > b.period
                    {
                        b.stop().await?;
                        stopped = true;
                    }
                }
                f = finished_sub.recv_async() => {
                    if f.is_err() || f.is_ok_and(|s| crate::transport::decode_finished(&s, &setup).is_ok()) {
                        break 'run;
                    }
                }
                _ = tokio::signal::ctrl_c() => break 'run,
            }
        }
        heartbeat.reset();
        let command = core.act(&pose, prepare_s)?;
        send_command(&bus, base.as_mut(), id, &command).await?;
        // Every step it acts: for the recorder and the live view (a follower hears of this
        // robot's position from its progress, through the coordinator).
        if let Some(plan) = core.take_plan() {
            bus.put(&keys.robot(id, RobotTopic::Plan), &plan).await?;
        }
    }
    let mut report = core.into_report();
    if let Some(b) = base.as_mut() {
        // The robot is left standing.
        let _ = b.stop().await;
        report.ros = Some(b.report);
    }
    report.cpu_s = cpu_time_s();
    report.rss_max_mb = crate::transport::rss_max_mb();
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
    if let Some(b) = base {
        b.graph.close().await;
    }
    Ok(report)
}

/// A route from the coordinator: adopted if it is new and fits the map, else counted.
fn hear_route(
    core: &mut AgentCore,
    s: &zenoh::sample::Sample,
    who: &str,
    rejected: &mut crate::transport::Rejections,
) {
    match decode_sample::<Route>(s) {
        Ok(r) => {
            if let Err(why) = core.receive_route(&r) {
                rejected.note(who, why);
            }
        }
        Err(e) => rejected.note(who, format_args!("{e:#}")),
    }
}

/// What to do with a pose ([`AgentCore::observe`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Observed {
    /// Refused and counted: far from every area the robot holds (a fault or a forgery, not
    /// where the robot is).
    Refused(String),
    /// The sim sent this step's pose again (our command was lost): send the command again.
    Repeat(Command),
    /// Older than our last command: nothing to do.
    Stale,
    /// A new step: report this progress, then wait for the step's grant.
    Report(Progress),
}

/// The agent's decisions, without Zenoh: one robot's route and claims as it knows them (only
/// from its grants), its MPC, and the named steps of a control cycle — [`observe`] a pose,
/// [`receive_grant`] until [`granted`], then [`act`]; [`repeat_progress`] between.
///
/// [`observe`]: Self::observe
/// [`receive_grant`]: Self::receive_grant
/// [`granted`]: Self::granted
/// [`act`]: Self::act
/// [`repeat_progress`]: Self::repeat_progress
pub struct AgentCore {
    id: u32,
    map: SemanticMap,
    route: Vec<AreaId>,
    interfaces: Vec<InterfaceId>,
    goal: Vec2,
    /// The version of `route` ([`Route::version`]): a grant of another version is not acted
    /// on.
    route_version: u32,
    /// The run and the newest coordinator heard: grants of another run or an earlier
    /// coordinator are not heard.
    epoch: Epoch,
    mpc: Mpc,
    /// The index of the area the robot is in.
    k: usize,
    arrived: bool,
    seq: u64,
    grant: Option<Grant>,
    /// The last command sent, for a pose the sim sends again.
    cached: Option<Command>,
    last_progress: Option<Progress>,
    /// Where each robot was last measured, as grants naming it our leader said: (step, x, y).
    leaders_at: Vec<Option<(u64, [f64; 2])>>,
    /// This robot's plan of its last MPC step, to publish.
    plan: Option<Plan>,
    report: AgentReport,
    /// The report's timing samples, bounded ([`crate::transport::Samples`]).
    t_mpc_ms: crate::transport::Samples,
    t_total_ms: crate::transport::Samples,
}

impl std::fmt::Debug for AgentCore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Every piece of state a message can change (the map, the MPC and the timing
        // samples aside): what the fuzzer compares to see that a refused message changed none.
        f.debug_struct("AgentCore")
            .field("id", &self.id)
            .field("route", &self.route)
            .field("interfaces", &self.interfaces)
            .field("goal", &self.goal)
            .field("route_version", &self.route_version)
            .field("epoch", &self.epoch)
            .field("k", &self.k)
            .field("arrived", &self.arrived)
            .field("seq", &self.seq)
            .field("grant", &self.grant)
            .field("cached", &self.cached)
            .field("last_progress", &self.last_progress)
            .field("leaders_at", &self.leaders_at)
            .finish_non_exhaustive()
    }
}

impl AgentCore {
    /// Robot `id`'s agent for the run `setup` describes; a task that does not fit the map is
    /// an error.
    pub fn new(id: u32, setup: &Setup, mpc: MpcParams) -> Result<Self> {
        let Some(task) = setup.tasks.get(id as usize).cloned() else {
            return Err(Error::Protocol(format!(
                "no task for robot {id}: the run has {} robots",
                setup.tasks.len()
            )));
        };
        let map = SemanticMap::from_toml_str(&setup.map_toml, &setup.map_source)?;
        let route: Vec<AreaId> = task.route.iter().map(|&a| AreaId(a)).collect();
        let interfaces: Vec<InterfaceId> =
            task.interfaces.iter().map(|&f| InterfaceId(f)).collect();
        if route.is_empty()
            || route.iter().any(|a| a.index() >= map.areas.len())
            || interfaces.iter().any(|f| f.index() >= map.interfaces.len())
            || interfaces.len() + 1 != route.len()
        {
            return Err(Error::Protocol(format!(
                "robot {id}: the task's route does not fit the map"
            )));
        }
        Ok(Self {
            id,
            goal: Vec2::new(task.goal[0], task.goal[1]),
            map,
            route,
            interfaces,
            route_version: 0,
            epoch: setup.epoch,
            mpc: Mpc::new(mpc)?,
            k: 0,
            arrived: false,
            seq: 0,
            grant: None,
            cached: None,
            last_progress: None,
            leaders_at: vec![None; setup.tasks.len()],
            plan: None,
            report: AgentReport {
                robot: id,
                t_mpc_ms: vec![],
                t_total_ms: vec![],
                infeasible_solves: 0,
                capped_solves: 0,
                left_held_steps: 0,
                cpu_s: None,
                rss_max_mb: None,
                messages_sent: 0,
                bytes_sent: 0,
                faults_dropped: 0,
                rejected_messages: 0,
                ros: None,
            },
            t_mpc_ms: crate::transport::Samples::default(),
            t_total_ms: crate::transport::Samples::default(),
        })
    }

    fn last(&self) -> usize {
        self.route.len() - 1
    }

    /// The newest grant, if it is of the route in hand.
    fn current_grant(&self) -> Option<&Grant> {
        self.grant
            .as_ref()
            .filter(|g| g.route_version == self.route_version)
    }

    /// The last area the newest grant lets the robot drive in (its own area without one).
    fn held_to(&self) -> usize {
        self.current_grant()
            .map_or(0, |g| g.held_to as usize)
            .clamp(self.k, self.last())
    }

    /// A new route (a lifelong run's next leg, or a way round): adopted when it is newer than
    /// the one in hand; the robot is then in its area `k`, holds what the grants of that
    /// version say, and has not arrived. One for another robot, of an older epoch, or that
    /// does not fit the map is refused (the reason returned, to be counted).
    pub fn receive_route(&mut self, r: &Route) -> Result<(), String> {
        if r.robot != self.id || !r.epoch.admits(self.epoch) {
            return Err(format!(
                "route for robot {} of epoch {} (ours: {}, epoch {})",
                r.robot, r.epoch, self.id, self.epoch
            ));
        }
        r.validate(self.map.areas.len(), self.map.interfaces.len())?;
        if r.version <= self.route_version {
            return Ok(());
        }
        let here = self.route[self.k.min(self.last())];
        let k = r.k as usize;
        if AreaId(r.route[k]) != here {
            tracing::warn!(
                version = r.version,
                ours = %self.map.area(here).name,
                theirs = %self.map.area(AreaId(r.route[k])).name,
                "a new route puts the robot in another area than ours: the coordinator's word is taken"
            );
        }
        self.route = r.route.iter().map(|&a| AreaId(a)).collect();
        self.interfaces = r.interfaces.iter().map(|&f| InterfaceId(f)).collect();
        self.goal = Vec2::new(r.goal[0], r.goal[1]);
        self.k = k;
        self.route_version = r.version;
        self.arrived = false;
        tracing::debug!(version = r.version, areas = r.route.len(), "new route");
        Ok(())
    }

    /// Whether the robot has reported at least once (so there is something to repeat).
    pub fn has_reported(&self) -> bool {
        self.last_progress.is_some()
    }

    /// Refused: a position farther than [`POSE_TOLERANCE_M`] from every area the robot holds
    /// (a robot is always inside what it holds: a fault or a forgery, not where it is).
    pub fn near_held(&self, x_m: f64, y_m: f64) -> std::result::Result<(), String> {
        let here = Vec2::new(x_m, y_m);
        let held = &self.route[self.k.min(self.last())..=self.held_to()];
        if held.iter().any(|a| {
            claimnav_map::geometry::disc_touches(&self.map.area(*a).polygon, here, POSE_TOLERANCE_M)
        }) {
            Ok(())
        } else {
            Err(format!(
                "pose ({x_m:.2}, {y_m:.2}) far from every area robot {} holds",
                self.id
            ))
        }
    }

    /// Step 1: a pose. A robot is always inside what it holds, so a pose far from every held
    /// area is refused; a pose sent again gets the command again; a new one advances the
    /// robot's area index (a crossing needs the disc clear of the area left, and never goes
    /// past the grant) and gives the progress to report.
    pub fn observe(&mut self, pose: &Pose) -> Observed {
        let here = Vec2::new(pose.x_m, pose.y_m);
        if let Err(why) = self.near_held(pose.x_m, pose.y_m) {
            return Observed::Refused(why);
        }
        if let Some(c) = self.cached {
            if pose.step == c.step {
                return Observed::Repeat(c);
            }
            if pose.step < c.step {
                return Observed::Stale;
            }
        }
        let held_to = self.held_to();
        self.k = advance_index(
            &self.map,
            &self.route,
            self.k,
            held_to,
            here,
            robot::RADIUS_M,
        );
        self.arrived |= self.k == self.last() && robot::at_goal(here, pose.v_mps, self.goal);
        self.seq += 1;
        let progress = Progress {
            step: pose.step,
            robot: self.id,
            seq: self.seq,
            k: self.k as u32,
            held_to: held_to as u32,
            arrived: self.arrived,
            at_m: [pose.x_m, pose.y_m],
            v_mps: pose.v_mps,
            route_version: self.route_version,
            epoch: self.epoch,
        };
        self.last_progress = Some(progress);
        Observed::Report(progress)
    }

    /// Step 2: a grant. One for another robot or of an older epoch is refused (the reason
    /// returned, to be counted); an older one than we have is ignored; a newer one is adopted.
    pub fn receive_grant(&mut self, g: Grant) -> Result<(), String> {
        if g.robot != self.id || !g.epoch.admits(self.epoch) {
            return Err(format!(
                "grant for robot {} of epoch {} (ours: {}, epoch {})",
                g.robot, g.epoch, self.id, self.epoch
            ));
        }
        g.validate()?;
        // A grant answers a report: one for a step not reported yet is no coordinator's.
        let reported = self.last_progress.map_or(0, |p| p.step);
        if g.step > reported {
            return Err(format!(
                "grant of robot {} for step {}, not reported yet ({reported})",
                g.robot, g.step
            ));
        }
        if g.route_version == self.route_version && g.held_to as usize > self.last() {
            return Err(format!(
                "grant of robot {} held to {}, past the end of its route ({})",
                g.robot,
                g.held_to,
                self.last()
            ));
        }
        let named = g.leader.iter().map(|l| (l, "its leader"));
        let named = named.chain(g.co_holders.iter().map(|c| (c, "a co-holder")));
        if let Some((l, what)) = named
            .clone()
            .find(|(l, _)| l.robot as usize >= self.leaders_at.len())
        {
            return Err(format!(
                "grant naming robot {}, not in this run, {what}",
                l.robot
            ));
        }
        for (l, _) in named {
            // Where a robot was is kept: a newer grant may carry an older word of it.
            let slot = &mut self.leaders_at[l.robot as usize];
            if let Some(heard) = l.heard
                && slot.is_none_or(|old| heard.0 >= old.0)
            {
                *slot = Some(heard);
            }
        }
        if self.grant.as_ref().is_none_or(|old| g.newer_than(old)) {
            // A new coordinator of the run: earlier ones are not heard from here on.
            self.epoch = g.epoch;
            self.grant = Some(g);
        }
        Ok(())
    }

    /// The plan of the last MPC step, once (to publish).
    pub fn take_plan(&mut self) -> Option<Plan> {
        self.plan.take()
    }

    /// Whether the grant answering `step` (or a later one) is in, for the route in hand.
    pub fn granted(&self, step: u64) -> bool {
        self.current_grant().is_some_and(|g| g.step >= step)
    }

    /// The last progress again, with a new sequence number and what the newest grant holds:
    /// repeated while a grant is awaited and between poses.
    pub fn repeat_progress(&mut self) -> Option<Progress> {
        let held_to = self.held_to() as u32;
        let (k, version, epoch) = (self.k as u32, self.route_version, self.epoch);
        let p = self.last_progress.as_mut()?;
        self.seq += 1;
        p.seq = self.seq;
        p.epoch = epoch;
        if p.route_version != version {
            // A new route since the report: where the robot is in it.
            p.k = k;
            p.route_version = version;
        }
        p.held_to = held_to.max(p.k);
        Some(*p)
    }

    /// Step 3: the command for `pose`'s step, from the granted areas only (parked once
    /// arrived). Checks the safety rule where it matters (the disc inside what the robot
    /// holds) and keeps the timing samples.
    pub fn act(&mut self, pose: &Pose, prepare_s: f64) -> Result<Command> {
        let here = Vec2::new(pose.x_m, pose.y_m);
        let held_to = self.held_to();
        // Following: keep behind the leader where it was last heard of; without word of it,
        // stay out of the area we share with it (the last one we hold), or stop if inside.
        let at = |l: u32| {
            let (_, p) = (*self.leaders_at.get(l as usize)?)?;
            Some(Vec2::new(p[0], p[1]))
        };
        let leader = self.current_grant().and_then(|g| g.leader).map(|l| l.robot);
        let leader_at = leader.and_then(at);
        // Robots holding an area for several with this one: keep off each one's disc; without
        // word of one of them, stop (it knows where this robot is and keeps off it).
        let co_holders: Option<Vec<Vec2>> = self
            .current_grant()
            .map_or(&[][..], |g| g.co_holders.as_slice())
            .iter()
            .map(|c| at(c.robot))
            .collect();
        let (drive_to, held_back) = match (leader, leader_at) {
            _ if co_holders.is_none() => (held_to, true),
            (Some(_), None) if held_to > self.k => (held_to - 1, false),
            (Some(_), None) => (held_to, true),
            _ => (held_to, false),
        };
        let held = &self.route[self.k.min(self.last())..=held_to];
        if !disc_in_union(
            held.iter().map(|a| self.map.area(*a).polygon.as_slice()),
            here,
            robot::RADIUS_M,
        ) {
            self.report.left_held_steps += 1;
        }
        let compute_started = Instant::now();
        let mut solved_qp = false;
        if held_back {
            self.plan = Some(Plan::at(pose, Vec::new()));
        }
        let command = if self.arrived || held_back {
            Command {
                step: pose.step,
                robot: self.id,
                v_mps: 0.0,
                omega_radps: 0.0,
                arrived: self.arrived,
                outcome: if self.arrived {
                    SolveOutcome::Parked
                } else {
                    SolveOutcome::HeldBack
                },
                mpc_ms: 0.0,
                total_ms: 0.0,
            }
        } else {
            let holding = Holding {
                route: &self.route,
                interfaces: &self.interfaces,
                k: self.k,
                held_to: drive_to,
            };
            let mut step = StepInput::new(
                &self.map,
                holding,
                [pose.x_m, pose.y_m, pose.heading_rad, pose.v_mps],
                self.goal,
                robot::PATH_CLEARANCE_M,
            );
            step.leaders = leader_at
                .map(|l| leader_wall(here, l))
                .into_iter()
                .chain(
                    co_holders
                        .iter()
                        .flatten()
                        .map(|&c| co_holder_wall(here, c)),
                )
                .collect();
            let mpc_started = Instant::now();
            let out = self.mpc.step(&step.input())?;
            let mpc_ms = mpc_started.elapsed().as_secs_f64() * 1e3;
            self.plan = Some(Plan::at(
                pose,
                out.predicted.iter().skip(1).map(|x| [x[0], x[1]]).collect(),
            ));
            solved_qp = out.subproblems > 0;
            let outcome = match out.status {
                MpcStatus::Solved if out.detail == StepDetail::AlignInPlace => {
                    SolveOutcome::Aligned
                }
                MpcStatus::Solved => SolveOutcome::Solved,
                MpcStatus::Infeasible => SolveOutcome::Infeasible,
                MpcStatus::TimeCapped => SolveOutcome::TimeCapped,
            };
            match outcome {
                SolveOutcome::Infeasible => self.report.infeasible_solves += 1,
                SolveOutcome::TimeCapped => self.report.capped_solves += 1,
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
            Command {
                step: pose.step,
                robot: self.id,
                v_mps: out.v_mps,
                omega_radps: out.omega_radps,
                arrived: false,
                outcome,
                mpc_ms,
                total_ms: 0.0,
            }
        };
        let total_ms = (prepare_s + compute_started.elapsed().as_secs_f64()) * 1e3;
        // `t_total_ms` is sampled on the same steps as `t_mpc_ms` (those that solved a QP), so
        // that the two compare: total = configuration + MPC on every such step.
        if solved_qp {
            self.t_mpc_ms.push(command.mpc_ms);
            self.t_total_ms.push(total_ms);
        }
        let command = Command {
            total_ms,
            ..command
        };
        self.cached = Some(command);
        Ok(command)
    }

    /// The run's figures so far (the shell adds CPU and traffic).
    pub fn into_report(self) -> AgentReport {
        AgentReport {
            t_mpc_ms: self.t_mpc_ms.into_vec(),
            t_total_ms: self.t_total_ms.into_vec(),
            ..self.report
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use claimnav_protocol::msg::{Method, Task};

    use super::*;
    use crate::test_maps::CORRIDOR;

    const RUN: Epoch = Epoch { run: 7, restart: 0 };

    fn core() -> AgentCore {
        core_of(1)
    }

    /// Robot 0's agent in a run of `robots` robots (the others' tasks are robot 0's).
    fn core_of(robots: u32) -> AgentCore {
        let task = |robot| Task {
            robot,
            route: vec![0, 1, 2],
            interfaces: vec![0, 1],
            start: [1.0, 0.5, 0.0],
            goal: [5.0, 0.5],
        };
        let setup = Setup {
            version: PROTOCOL_VERSION,
            epoch: RUN,
            map_toml: CORRIDOR.into(),
            map_source: "corridor.toml".into(),
            seed: 1,
            method: Method::Claim,
            tasks: (0..robots).map(task).collect(),
            dt_control_s: 0.2,
            max_time_s: 60.0,
            sharing: true,
            lifelong: false,
        };
        AgentCore::new(0, &setup, MpcParams::default()).unwrap()
    }

    fn pose(step: u64, x_m: f64, v_mps: f64) -> Pose {
        Pose {
            step,
            t_s: 0.2 * step as f64,
            robot: 0,
            x_m,
            y_m: 0.5,
            heading_rad: 0.0,
            v_mps,
        }
    }

    fn grant(seq: u64, step: u64, k: u32, held_to: u32) -> Grant {
        Grant {
            epoch: RUN,
            seq,
            step,
            robot: 0,
            k,
            held_to,
            progress_seen: 0,
            leader: None,
            co_holders: Vec::new(),
            route_version: 0,
            decision: 1,
        }
    }

    /// A robot never reports an area it was not granted, nor crosses past its grant, whatever
    /// its pose says; it refuses a pose far from what it holds.
    #[test]
    fn progress_never_runs_ahead_of_the_grant() {
        let mut a = core();
        // No grant yet: only the start area is held. A pose in C is far from it: refused.
        assert!(matches!(
            a.observe(&pose(0, 5.0, 0.0)),
            Observed::Refused(_)
        ));
        let Observed::Report(p) = a.observe(&pose(0, 1.0, 0.0)) else {
            panic!("a pose in the start area is reported")
        };
        assert_eq!((p.k, p.held_to, p.arrived), (0, 0, false));
        // Granted A..=B; the robot is across into B: it advances to B, not beyond.
        a.receive_grant(grant(1, 0, 0, 1)).unwrap();
        assert!(a.granted(0) && !a.granted(1));
        let Observed::Report(p) = a.observe(&pose(1, 2.5, 0.3)) else {
            panic!()
        };
        assert_eq!((p.k, p.held_to), (1, 1));
        // Its disc at the edge of C without a grant for C: still B.
        let Observed::Report(p) = a.observe(&pose(2, 3.9, 0.3)) else {
            panic!()
        };
        assert_eq!(p.k, 1, "no crossing into an area it does not hold");
    }

    /// Grants of another robot or an older coordinator are refused; an older grant never
    /// replaces a newer one.
    #[test]
    fn only_this_robots_current_grants_count() {
        let mut a = core();
        assert!(
            a.receive_grant(Grant {
                robot: 1,
                ..grant(1, 0, 0, 2)
            })
            .is_err()
        );
        // Another run's coordinator, even a later one of it.
        assert!(
            a.receive_grant(Grant {
                epoch: Epoch { run: 6, restart: 5 },
                ..grant(1, 0, 0, 2)
            })
            .is_err()
        );
        // A grant for a step the robot has not reported: no coordinator's answer.
        let e = a.receive_grant(grant(1, 3, 0, 1)).unwrap_err();
        assert!(e.contains("not reported yet"), "{e}");
        let _ = a.observe(&pose(3, 1.0, 0.0));
        // Held past the end of its route (three areas), or to before its own area: forged.
        assert!(a.receive_grant(grant(9, 0, 0, 10_000)).is_err());
        assert!(
            a.receive_grant(Grant {
                k: 2,
                ..grant(9, 0, 0, 1)
            })
            .is_err()
        );
        assert!(!a.granted(0));
        a.receive_grant(grant(5, 3, 0, 1)).unwrap();
        a.receive_grant(grant(4, 2, 0, 2)).unwrap();
        assert_eq!(a.held_to(), 1, "the older grant did not replace the newer");
        // A restarted coordinator of the run (its sequence numbers start again): heard, and
        // from then on the one before it is not; the progress names the new one.
        let next = Epoch { restart: 1, ..RUN };
        a.receive_grant(Grant {
            epoch: next,
            ..grant(1, 3, 0, 2)
        })
        .unwrap();
        assert_eq!(a.held_to(), 2);
        assert!(a.receive_grant(grant(6, 3, 0, 2)).is_err());
        assert_eq!(a.repeat_progress().unwrap().epoch, next);
    }

    /// A pose sent again gets the same command; an older one nothing; the heartbeat repeats
    /// the last progress with a new sequence number and the newest grant's holding.
    #[test]
    fn repeats_are_answered_from_what_was_sent() {
        let mut a = core();
        let Observed::Report(p) = a.observe(&pose(0, 1.0, 0.0)) else {
            panic!()
        };
        a.receive_grant(grant(1, 0, 0, 2)).unwrap();
        let c = a.act(&pose(0, 1.0, 0.0), 0.0).unwrap();
        assert_eq!(a.observe(&pose(0, 1.0, 0.0)), Observed::Repeat(c));
        let Observed::Report(_) = a.observe(&pose(1, 1.05, 0.1)) else {
            panic!()
        };
        a.act(&pose(1, 1.05, 0.1), 0.0).unwrap();
        assert_eq!(a.observe(&pose(0, 1.0, 0.0)), Observed::Stale);
        let r = a.repeat_progress().unwrap();
        assert!(r.seq > p.seq);
        assert_eq!(r.held_to, 2);
    }

    /// A follower keeps out of the area it shares until a grant says where its leader is;
    /// inside it without word it stops; a grant naming a leader not in the run, the robot
    /// itself, or a position that is not finite is refused; older word of the leader does not
    /// replace newer.
    #[test]
    fn a_follower_waits_for_word_of_its_leader() {
        use claimnav_protocol::msg::Leader;
        let mut a = core_of(2);
        let led = |seq, step, k, held_to, heard| Grant {
            leader: Some(Leader { robot: 1, heard }),
            ..grant(seq, step, k, held_to)
        };
        for bad in [
            Leader {
                robot: 7,
                heard: None,
            },
            Leader {
                robot: 0,
                heard: None,
            },
            Leader {
                robot: 1,
                heard: Some((0, [f64::NAN, 0.5])),
            },
        ] {
            let g = Grant {
                leader: Some(bad),
                ..grant(1, 0, 0, 1)
            };
            assert!(a.receive_grant(g).is_err(), "{bad:?}");
        }
        // Granted A..=B behind robot 1, in A, no word of it: it drives, but only in A.
        let _ = a.observe(&pose(0, 1.0, 0.0));
        a.receive_grant(led(1, 0, 0, 1, None)).unwrap();
        let c = a.act(&pose(0, 1.0, 0.0), 0.0).unwrap();
        assert_ne!(c.outcome, SolveOutcome::HeldBack);
        // Now in B (say it crossed on an earlier grant), still no word: it stops there.
        let _ = a.observe(&pose(1, 2.3, 0.2));
        a.receive_grant(led(2, 1, 1, 1, None)).unwrap();
        let c = a.act(&pose(1, 2.3, 0.2), 0.0).unwrap();
        assert_eq!((c.outcome, c.v_mps), (SolveOutcome::HeldBack, 0.0));
        assert!(a.take_plan().is_some_and(|p| p.predicted.is_empty()));
        // Word of robot 1 ahead: it plans again, keeping behind it.
        a.receive_grant(led(3, 1, 1, 1, Some((1, [3.5, 0.5]))))
            .unwrap();
        a.receive_grant(led(4, 1, 1, 1, Some((0, [2.9, 0.5]))))
            .unwrap();
        assert_eq!(
            a.leaders_at[1],
            Some((1, [3.5, 0.5])),
            "older word kept out"
        );
        let _ = a.observe(&pose(2, 2.35, 0.1));
        a.receive_grant(led(5, 2, 1, 1, None)).unwrap();
        let c = a.act(&pose(2, 2.35, 0.1), 0.0).unwrap();
        assert_ne!(c.outcome, SolveOutcome::HeldBack);
        let mine = a.take_plan().unwrap();
        assert_eq!((mine.robot, mine.step), (0, 2));
        assert!(!mine.predicted.is_empty());
    }

    /// At its goal and stopped, the robot parks and says so; it solves nothing more.
    #[test]
    fn at_its_goal_the_robot_parks() {
        let mut a = core();
        a.receive_grant(grant(1, 0, 0, 2)).unwrap();
        let _ = a.observe(&pose(0, 1.0, 0.0));
        let _ = a.observe(&pose(1, 3.0, 0.3));
        let Observed::Report(p) = a.observe(&pose(2, 5.0, 0.0)) else {
            panic!()
        };
        assert!(p.arrived && p.k == 2);
        let c = a.act(&pose(2, 5.0, 0.0), 0.0).unwrap();
        assert!(c.arrived && c.v_mps == 0.0 && c.outcome == SolveOutcome::Parked);
        assert!(a.into_report().t_mpc_ms.is_empty());
    }
}
