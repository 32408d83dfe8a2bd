//! Every message between claimnav's processes. Units in names, SI units, radians.
//!
//! The zone-access words follow VDA 5050 v3 where they fit: an agent's [`Progress`] is its
//! standing *request* (and its report of what it has left), a [`Grant`] the *granted* areas;
//! a robot whose next area is not granted yet is *queued*. Claimnav never *revokes* a grant:
//! an area is released only by its holder leaving it.

use serde::{Deserialize, Serialize};

/// Who a process is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Role {
    Coordinator,
    Agent,
    Sim,
    /// A recorder of the run (it sends nothing; its liveliness token says it hears everyone).
    Recorder,
}

/// Sent by every process until the sim has seen it: the protocol version it speaks.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Hello {
    pub version: u16,
    pub role: Role,
    /// The robot id of an agent.
    pub robot: Option<u32>,
}

impl Hello {
    /// Refused: an agent without a robot id or with one beyond a fleet of `robots`, or another
    /// role naming a robot. (Another protocol version is not refused here: it is the news.)
    pub fn validate(&self, robots: usize) -> Result<(), String> {
        match (self.role, self.robot) {
            (Role::Agent, Some(r)) if (r as usize) < robots => Ok(()),
            (Role::Agent, r) => Err(format!("hello of agent {r:?} (the fleet has {robots})")),
            (Role::Recorder, _) | (_, None) => Ok(()),
            (role, Some(r)) => Err(format!("hello of the {role:?} naming robot {r}")),
        }
    }
}

/// Which coordinator of which run speaks: the run's random 128-bit id, drawn by its first
/// coordinator, and how many times the coordinator has been replaced since. A restarted
/// coordinator learns the run and the count from the robots' progress and speaks with the next
/// count, so its grants are heard whatever its host's clock says, and grants of another run
/// (an earlier one on the same fleet name) are not.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Epoch {
    pub run: u128,
    pub restart: u32,
}

impl Epoch {
    /// Whether a message of epoch `self` is to be heard by a process at `ours`: the same run,
    /// from this coordinator or a later one.
    pub fn admits(&self, ours: Epoch) -> bool {
        self.run == ours.run && self.restart >= ours.restart
    }
}

impl std::fmt::Display for Epoch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:032x}.{}", self.run, self.restart)
    }
}

/// How robots are coordinated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Method {
    /// Area claims from the coordinator gate every robot.
    Claim,
    /// No coordination: each agent holds its whole route from the start.
    Never,
}

/// One robot's task: its route (area and interface indices into the map's element order), its
/// start pose and its goal point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Task {
    pub robot: u32,
    pub route: Vec<u32>,
    /// `interfaces[t]` joins `route[t]` and `route[t + 1]`.
    pub interfaces: Vec<u32>,
    /// `[x_m, y_m, heading_rad]`.
    pub start: [f64; 3],
    /// `[x_m, y_m]`.
    pub goal: [f64; 2],
}

/// What every process needs to take part in a run: served by the coordinator (a queryable),
/// so an agent needs only an endpoint and its id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Setup {
    pub version: u16,
    /// The run and its coordinator ([`Epoch`]): grants of another run or an earlier
    /// coordinator are not heard.
    pub epoch: Epoch,
    /// The map file's text, exactly as loaded by the coordinator.
    pub map_toml: String,
    /// Where the coordinator read it (for messages).
    pub map_source: String,
    pub seed: u64,
    pub method: Method,
    pub tasks: Vec<Task>,
    /// Control period, s.
    pub dt_control_s: f64,
    /// A run not finished by then ends, s of sim time.
    pub max_time_s: f64,
    /// Same-direction following is on: a grant may name a leader the robot follows through
    /// an area both hold ([`Grant::leader`]).
    pub sharing: bool,
    /// A lifelong run: every robot starts idle in its start area (its task's route is that one
    /// area), takes route after route ([`Route`]) as the coordinator's dispatcher gives it
    /// tasks, and the run ends at `max_time_s`, not when every robot has arrived.
    pub lifelong: bool,
}

/// Longest control period a setup may ask, s.
pub const SETUP_MAX_DT_S: f64 = 10.0;
/// Longest run a setup may ask, s of sim time (a year).
pub const SETUP_MAX_TIME_S: f64 = 3.2e7;

impl Setup {
    /// Refused: a control period or time limit that is not a finite positive number in range,
    /// tasks not numbered 0.. in order, a route that is empty or whose interfaces do not join
    /// it, or a start or goal that is not finite. (Indices are checked against the map by
    /// whoever loads it, [`Task::fits`].)
    pub fn validate(&self) -> Result<(), String> {
        if !(self.dt_control_s.is_finite()
            && self.dt_control_s > 0.0
            && self.dt_control_s <= SETUP_MAX_DT_S)
        {
            return Err(format!(
                "setup with a control period of {} s (0 to {SETUP_MAX_DT_S} s)",
                self.dt_control_s
            ));
        }
        if !(self.max_time_s.is_finite()
            && self.max_time_s > 0.0
            && self.max_time_s <= SETUP_MAX_TIME_S)
        {
            return Err(format!(
                "setup with a time limit of {} s (0 to {SETUP_MAX_TIME_S} s)",
                self.max_time_s
            ));
        }
        if self.tasks.is_empty() {
            return Err("setup with no robot".to_owned());
        }
        for (i, t) in self.tasks.iter().enumerate() {
            if t.robot as usize != i {
                return Err(format!("setup's task {i} is for robot {}", t.robot));
            }
            if t.route.is_empty()
                || t.route.len() > ROUTE_MAX_AREAS
                || t.interfaces.len() + 1 != t.route.len()
            {
                return Err(format!(
                    "setup's route of robot {i}: {} areas, {} interfaces",
                    t.route.len(),
                    t.interfaces.len()
                ));
            }
            if !(t.start.iter().chain(&t.goal).all(|x| x.is_finite())) {
                return Err(format!("setup's start or goal of robot {i} is not finite"));
            }
        }
        Ok(())
    }
}

impl Task {
    /// Whether every area and interface index is one of a map of `areas` areas and
    /// `interfaces` interfaces.
    pub fn fits(&self, areas: usize, interfaces: usize) -> bool {
        self.route.iter().all(|&a| (a as usize) < areas)
            && self.interfaces.iter().all(|&f| (f as usize) < interfaces)
    }
}

/// The sim's measurement of one robot at a control step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub step: u64,
    pub t_s: f64,
    pub robot: u32,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    pub v_mps: f64,
}

impl Pose {
    /// Refused: a non-finite number.
    pub fn validate(&self) -> Result<(), String> {
        let finite = [self.t_s, self.x_m, self.y_m, self.heading_rad, self.v_mps]
            .iter()
            .all(|x| x.is_finite());
        if finite {
            Ok(())
        } else {
            Err(format!(
                "pose of robot {} with a non-finite number",
                self.robot
            ))
        }
    }
}

/// How an agent's MPC step ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SolveOutcome {
    Solved,
    /// Turned in place: no QP solved.
    Aligned,
    Infeasible,
    TimeCapped,
    /// At its goal: no MPC run.
    Parked,
    /// Following a robot whose position it has not heard yet, inside the area they share: it
    /// stops where it is (no MPC run).
    HeldBack,
}

/// An agent's command for a control step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Command {
    pub step: u64,
    pub robot: u32,
    pub v_mps: f64,
    pub omega_radps: f64,
    /// The robot has reached its goal and stays.
    pub arrived: bool,
    pub outcome: SolveOutcome,
    /// Wall-clock time of the MPC step, ms.
    pub mpc_ms: f64,
    /// Observation, configuration and MPC, ms (without waiting for a grant).
    pub total_ms: f64,
}

impl Command {
    /// Refused: a non-finite speed or turn rate.
    pub fn validate(&self) -> Result<(), String> {
        if self.v_mps.is_finite() && self.omega_radps.is_finite() {
            Ok(())
        } else {
            Err(format!(
                "command of robot {} with a non-finite speed or turn rate",
                self.robot
            ))
        }
    }
}

/// An agent's report to the coordinator, sent every control step: where it is (`k`, the index
/// in its route of the area it is in, having left every earlier one), what it holds (up to
/// `held_to`, from the newest grant it has), and whether it has arrived. Resent until the
/// step's grant comes, and repeated while the agent waits for its next pose, so that a
/// restarted coordinator learns what every robot holds before it grants anything. It carries
/// where the robot was measured, which the coordinator passes on to a robot following it
/// ([`Grant::leader`]): a report is resent until answered, so a follower's word of its leader
/// does not depend on any message that may be lost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    pub step: u64,
    pub robot: u32,
    /// Increases with every report of this agent.
    pub seq: u64,
    pub k: u32,
    pub held_to: u32,
    pub arrived: bool,
    /// `[x_m, y_m]`: where the robot was measured at `step` (the pose this report answers).
    pub at_m: [f64; 2],
    /// Its measured speed at `step`: a lifelong coordinator nudges a robot that has stood at
    /// the closed exit of what it holds for a while, as the in-process runner does.
    pub v_mps: f64,
    /// The version of the route `k` and `held_to` index ([`Route::version`]; 0: the setup's).
    pub route_version: u32,
    /// The epoch of the newest grant the agent has (the setup's before the first): what a
    /// restarted coordinator learns the run from.
    pub epoch: Epoch,
}

impl Progress {
    /// Refused: a non-finite position or speed, a robot beyond a fleet of `robots`, an area index after what it holds, or
    /// a holding beyond `last_index` (the last index of the robot's route; `None`: a route the
    /// receiver does not know, so only the order of `k` and `held_to` is checked).
    pub fn validate(&self, robots: usize, last_index: Option<usize>) -> Result<(), String> {
        if !self.at_m.iter().all(|x| x.is_finite()) || !self.v_mps.is_finite() {
            return Err(format!(
                "progress of robot {} at a non-finite position or speed",
                self.robot
            ));
        }
        if self.robot as usize >= robots {
            return Err(format!(
                "progress of robot {} (the fleet has {robots})",
                self.robot
            ));
        }
        if self.k > self.held_to || last_index.is_some_and(|l| self.held_to as usize > l) {
            return Err(format!(
                "robot {} reports area {} held to {}: not on its route",
                self.robot, self.k, self.held_to
            ));
        }
        Ok(())
    }
}

/// Most areas a [`Route`] may have.
pub const ROUTE_MAX_AREAS: usize = 4096;

/// A robot's new route in a lifelong run, from the coordinator: sent when it changes (a task
/// leg, a move out of the way, a way round a dead robot or a closed area) and again with every
/// grant until the robot's progress reports it has taken it. A grant names the version of the
/// route its indices are of ([`Grant::route_version`]); an agent acts on a grant only with
/// that route in hand. What the robot holds is the same areas before and after: `k` is the
/// index, in the new route, of the area the robot is in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Route {
    pub epoch: Epoch,
    pub robot: u32,
    /// Increases with every route of this robot in an epoch (the setup's is 0).
    pub version: u32,
    /// Area and interface indices into the map's element order.
    pub route: Vec<u32>,
    pub interfaces: Vec<u32>,
    pub k: u32,
    /// `[x_m, y_m]`: where the robot parks at the route's end.
    pub goal: [f64; 2],
}

impl Route {
    /// Refused: an empty or oversized route, interfaces that do not join it, `k` off it, a
    /// non-finite goal, or indices beyond a map of `areas` areas and `interfaces` interfaces.
    pub fn validate(&self, areas: usize, interfaces: usize) -> Result<(), String> {
        let why = if self.route.is_empty() || self.route.len() > ROUTE_MAX_AREAS {
            Some(format!("{} areas", self.route.len()))
        } else if self.interfaces.len() + 1 != self.route.len() {
            Some(format!(
                "{} interfaces for {} areas",
                self.interfaces.len(),
                self.route.len()
            ))
        } else if self.k as usize >= self.route.len() {
            Some(format!("k {} off its {} areas", self.k, self.route.len()))
        } else if !self.goal.iter().all(|x| x.is_finite()) {
            Some("a non-finite goal".to_owned())
        } else if self.route.iter().any(|&a| a as usize >= areas)
            || self.interfaces.iter().any(|&f| f as usize >= interfaces)
        {
            Some("an area or interface not on the map".to_owned())
        } else {
            None
        };
        match why {
            Some(why) => Err(format!(
                "route {} of robot {} with {why}",
                self.version, self.robot
            )),
            None => Ok(()),
        }
    }
}

/// Most robots a [`Grant`] may name as its holder's co-holders (an area holds at most 16).
pub const GRANT_MAX_CO_HOLDERS: usize = 64;

/// The coordinator's grant to one robot: it may drive in `route[k..=held_to]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Grant {
    pub epoch: Epoch,
    /// Increases with every grant the coordinator sends this robot in an epoch.
    pub seq: u64,
    /// The control step this grant answers.
    pub step: u64,
    pub robot: u32,
    pub k: u32,
    pub held_to: u32,
    /// The highest progress `seq` of this robot the coordinator has applied.
    pub progress_seen: u64,
    /// The robot ahead of this one in the last area of `route[k..=held_to]`, which both hold
    /// (same-direction following), and where it was last measured: the robot must keep behind
    /// it, and must not enter that area before it knows where the leader is.
    pub leader: Option<Leader>,
    /// The robots holding an area with room for several (`capacity`) together with this one,
    /// each with where it was last measured, as for the leader: the robot keeps off each one's
    /// disc, and does not move before it knows where each is.
    pub co_holders: Vec<Leader>,
    /// The version of the route `k` and `held_to` index ([`Route`]; 0: the setup's).
    pub route_version: u32,
    /// The coordinator's state this grant reads: the one after its `decision`-th change in
    /// the epoch (it counts up from 1; every grant of a lockstep step shares one, at wall-clock
    /// pace each answered report is one). A robot's grant of decision d stands for it until
    /// its next grant, so the safety monitor can say what every robot was told at any
    /// decision and compare them.
    pub decision: u64,
}

/// The robot a grant's holder follows (or holds an area for several with), and where that robot
/// was measured in the newest of its [`Progress`] reports the coordinator had decided before
/// this grant's step (`None`: none yet): in lockstep, its position of the step before. The
/// coordinator passes it on because agents hear only the coordinator and the sim.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Leader {
    pub robot: u32,
    /// The plan's step and the measured `[x_m, y_m]`.
    pub heard: Option<(u64, [f64; 2])>,
}

impl Grant {
    /// Refused: decision 0, a holding that ends before the area the robot is in, a leader or
    /// co-holder position that is not finite, the robot itself as its leader or co-holder, a
    /// co-holder named twice or also as the leader, or more than [`GRANT_MAX_CO_HOLDERS`].
    pub fn validate(&self) -> Result<(), String> {
        if self.decision == 0 {
            return Err(format!(
                "grant of robot {} of decision 0 (decisions count from 1)",
                self.robot
            ));
        }
        if self.held_to < self.k {
            return Err(format!(
                "grant of robot {} held to {} before its area {}",
                self.robot, self.held_to, self.k
            ));
        }
        if self.co_holders.len() > GRANT_MAX_CO_HOLDERS {
            return Err(format!(
                "grant of robot {} naming {} co-holders (at most {GRANT_MAX_CO_HOLDERS})",
                self.robot,
                self.co_holders.len()
            ));
        }
        for (n, c) in self.co_holders.iter().enumerate() {
            let why = if c.robot == self.robot {
                Some("itself")
            } else if self.co_holders[..n].iter().any(|o| o.robot == c.robot) {
                Some("twice")
            } else if self.leader.is_some_and(|l| l.robot == c.robot) {
                Some("its leader")
            } else if c
                .heard
                .is_some_and(|(_, p)| !p.iter().all(|x| x.is_finite()))
            {
                Some("at a non-finite position")
            } else {
                None
            };
            if let Some(why) = why {
                return Err(format!(
                    "grant of robot {} naming robot {} a co-holder: {why}",
                    self.robot, c.robot
                ));
            }
        }
        match self.leader {
            Some(l) if l.robot == self.robot => Err(format!(
                "grant of robot {} naming itself its leader",
                self.robot
            )),
            Some(Leader {
                heard: Some((_, p)),
                ..
            }) if !p.iter().all(|x| x.is_finite()) => Err(format!(
                "grant of robot {} with a non-finite leader position",
                self.robot
            )),
            _ => Ok(()),
        }
    }

    /// Whether `self` is newer than `other` (a later coordinator of the run, or a later seq
    /// of the same one).
    pub fn newer_than(&self, other: &Grant) -> bool {
        (self.epoch.restart, self.seq) > (other.epoch.restart, other.seq)
    }
}

/// Most predicted positions a [`Plan`] may carry (the MPC's horizon is 20 stages).
pub const PLAN_MAX_POSITIONS: usize = 64;

/// An agent's plan, sent every control step it acts (not once parked): where the robot was
/// measured (its pose and speed at `step`) and the positions its MPC predicts for the next
/// stages, for whoever watches (the recorder, the live view). A follower's word of its leader
/// comes from the leader's [`Progress`], not from here.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub robot: u32,
    pub step: u64,
    pub t_s: f64,
    /// `[x_m, y_m, heading_rad]`.
    pub pose: [f64; 3],
    pub v_mps: f64,
    /// Predicted `[x_m, y_m]` at stages `1..`, one control period apart.
    pub predicted: Vec<[f64; 2]>,
}

impl Plan {
    /// The plan made at `pose` (the robot's measurement), with its predicted positions.
    pub fn at(pose: &Pose, predicted: Vec<[f64; 2]>) -> Self {
        Self {
            robot: pose.robot,
            step: pose.step,
            t_s: pose.t_s,
            pose: [pose.x_m, pose.y_m, pose.heading_rad],
            v_mps: pose.v_mps,
            predicted,
        }
    }

    /// Refused: non-finite numbers, or more predicted positions than [`PLAN_MAX_POSITIONS`].
    pub fn validate(&self) -> Result<(), String> {
        let finite = self.t_s.is_finite()
            && self.v_mps.is_finite()
            && self.pose.iter().all(|x| x.is_finite())
            && self.predicted.iter().flatten().all(|x| x.is_finite());
        if !finite {
            return Err(format!(
                "plan of robot {} with a non-finite number",
                self.robot
            ));
        }
        if self.predicted.len() > PLAN_MAX_POSITIONS {
            return Err(format!(
                "plan of robot {} with {} positions (at most {PLAN_MAX_POSITIONS})",
                self.robot,
                self.predicted.len()
            ));
        }
        Ok(())
    }
}

/// Computation figures of one agent, sent when the run ends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentReport {
    pub robot: u32,
    /// Wall-clock MPC time of each step that solved a QP, ms.
    pub t_mpc_ms: Vec<f64>,
    /// Observation, configuration and MPC of the same steps (those that solved a QP), ms;
    /// the claim updates are the coordinator's (`CoordinatorReport::step_ms`).
    pub t_total_ms: Vec<f64>,
    pub infeasible_solves: u32,
    pub capped_solves: u32,
    /// Control steps at which the robot's disc was not inside the areas it held (must be 0).
    pub left_held_steps: u32,
    /// CPU time the agent process used, s (`None` where the OS does not tell).
    pub cpu_s: Option<f64>,
    /// The most resident memory the agent process had, MB (`None` where the OS does not
    /// tell).
    pub rss_max_mb: Option<f64>,
    /// Messages the agent sent, and their payload bytes.
    pub messages_sent: u64,
    pub bytes_sent: u64,
    /// Messages its fault injector dropped (0 without `--faults`).
    pub faults_dropped: u64,
    /// Messages it ignored: undecodable, for another robot, stale, or a pose far from what
    /// it holds.
    pub rejected_messages: u64,
    /// An agent driving a ROS 2 base (`--ros`): what went over the robot's ROS graph.
    pub ros: Option<RosBaseReport>,
}

/// What an agent driving a ROS 2 base heard and sent on the robot's ROS graph.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RosBaseReport {
    /// Pose messages received (Odometry or PoseWithCovarianceStamped).
    pub poses_received: u64,
    /// Of those, refused: bad CDR, another frame, a non-finite or implausible pose, or one
    /// far from every area the robot holds.
    pub poses_refused: u64,
    /// Control periods without a fresh valid pose (the pose timeout passed): the agent sent
    /// zero velocity instead of a step.
    pub pose_timeouts: u64,
    /// `cmd_vel` messages sent.
    pub twists_sent: u64,
    /// Of those, zero velocity sent for want of a pose or of a grant in time, and at the end.
    pub stops_sent: u64,
}

/// Published by the sim when the run is over; every process then reports and exits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Finished {
    pub step: u64,
    pub t_s: f64,
    pub all_arrived: bool,
}

impl Finished {
    /// Refused: a time that is not finite, negative, or past the run's limit `max_time_s`
    /// (the setup's, with `dt_s`, one control period, of slack: the sim ends on the step that
    /// reaches it).
    pub fn validate(&self, dt_s: f64, max_time_s: f64) -> Result<(), String> {
        if !(self.t_s.is_finite() && self.t_s >= 0.0 && self.t_s <= max_time_s + dt_s) {
            return Err(format!(
                "finished at step {} and {} s (the run ends by {max_time_s} s)",
                self.step, self.t_s
            ));
        }
        Ok(())
    }
}

/// Most samples of one kind a report may carry (a bounded ring of the newest).
pub const REPORT_MAX_SAMPLES: usize = 65_536;

/// Whether every sample is a finite non-negative number and there are at most
/// [`REPORT_MAX_SAMPLES`].
fn samples_ok(v: &[f64]) -> bool {
    v.len() <= REPORT_MAX_SAMPLES && v.iter().all(|x| x.is_finite() && *x >= 0.0)
}

fn time_ok(x: Option<f64>) -> bool {
    x.is_none_or(|x| x.is_finite() && x >= 0.0)
}

impl AgentReport {
    /// Refused: a robot beyond a fleet of `robots`, a time that is not a finite non-negative
    /// number, or more samples than [`REPORT_MAX_SAMPLES`].
    pub fn validate(&self, robots: usize) -> Result<(), String> {
        if self.robot as usize >= robots {
            return Err(format!(
                "report of robot {} (the fleet has {robots})",
                self.robot
            ));
        }
        if !(samples_ok(&self.t_mpc_ms)
            && samples_ok(&self.t_total_ms)
            && time_ok(self.cpu_s)
            && time_ok(self.rss_max_mb))
        {
            return Err(format!(
                "report of robot {} with times out of range or too many",
                self.robot
            ));
        }
        Ok(())
    }
}

impl CoordinatorReport {
    /// Refused: times or means that are not finite non-negative numbers, too many samples,
    /// more robots than a fleet of `robots`, or area ids beyond a map of `areas`.
    pub fn validate(&self, robots: usize, areas: usize) -> Result<(), String> {
        let why = if !(samples_ok(&self.step_ms)
            && time_ok(self.cpu_s)
            && time_ok(self.rss_max_mb)
            && time_ok(self.largest_group_mean))
        {
            Some("times out of range or too many")
        } else if self.robots.len() > robots {
            Some("more robots than the fleet's")
        } else if self
            .robots
            .iter()
            .any(|r| r.area as usize >= areas || r.held_to_area as usize >= areas)
        {
            Some("an area not on the map")
        } else if self.lifelong.as_ref().is_some_and(|l| {
            !samples_ok(&l.task_latency_s)
                || l.tasks_done_by_robot.len() > robots
                || l.stalled_at_s.is_some_and(|t| !(t.is_finite() && t >= 0.0))
        }) {
            Some("lifelong figures out of range")
        } else {
            None
        };
        match why {
            Some(why) => Err(format!("the coordinator's report with {why}")),
            None => Ok(()),
        }
    }
}

/// The coordinator's figures, sent when the run ends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CoordinatorReport {
    /// Mean over control steps of the largest coordinating group (`None`: no step decided).
    pub largest_group_mean: Option<f64>,
    /// Claim updates run (one per crossing).
    pub updates: u64,
    /// Wall-clock time of each control step's crossings and updates, ms.
    pub step_ms: Vec<f64>,
    /// Progress reports that claimed an area beyond the robot's grant (refused).
    pub refused_reports: u64,
    pub cpu_s: Option<f64>,
    /// The most resident memory the coordinator process had, MB.
    pub rss_max_mb: Option<f64>,
    pub messages_sent: u64,
    pub bytes_sent: u64,
    pub faults_dropped: u64,
    /// Messages it ignored (undecodable, for an unknown robot, on a key of another robot).
    pub rejected_messages: u64,
    /// Where every robot ended, by the claims (empty if the coordinator never had them).
    pub robots: Vec<RobotEnd>,
    /// A lifelong run's tasks (`None`: a one-shot run).
    pub lifelong: Option<LifelongReport>,
}

/// Most task latencies a [`LifelongReport`] carries (the newest).
pub const LATENCIES_KEPT: usize = 65_536;

/// What the coordinator's dispatcher did in a lifelong run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LifelongReport {
    pub tasks_submitted: u64,
    /// Tasks done (a patrol's every lap counts).
    pub tasks_done: u64,
    pub tasks_done_by_robot: Vec<u64>,
    pub tasks_failed: u64,
    /// Submitted to done, s: the newest [`LATENCIES_KEPT`].
    pub task_latency_s: Vec<f64>,
    /// Robot-control-steps with no task (free, or moving out of the way), and all of them.
    pub idle_steps: u64,
    pub robot_steps: u64,
    pub routes_adopted: u64,
    pub moved_out: u64,
    pub nudges: u64,
    /// Routes changed mid-way (around a dead robot's areas).
    pub reroutes: u64,
    /// Legs not adopted at once, by reason.
    pub refused: Vec<(String, u64)>,
    /// Tasks submitted through the task API, and refused there.
    pub api_submitted: u64,
    pub api_rejected: u64,
    /// Robots whose route ahead meets a dead robot's areas with no way round: they wait
    /// (reported, not stranded silently).
    pub cut_off: Vec<u32>,
    /// Tasks done since the first agent went away (`None`: none did): the fleet goes on.
    pub tasks_done_since_gone: Option<u64>,
    /// At the end, after an agent went away: free robots that can reach no station (the
    /// robots that will not move again close their way out). Reported, not left silent.
    pub stranded: Vec<u32>,
    /// When the fleet stalled: no crossing and no task change for 30 s of sim time while
    /// tasks were open (`None`: it never did).
    pub stalled_at_s: Option<f64>,
}

/// Where one robot ended, as the coordinator's claims say.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RobotEnd {
    /// The area it is in and the last area it holds (map area ids).
    pub area: u32,
    pub held_to_area: u32,
    /// Its agent was gone at the end of the run.
    pub gone: bool,
    /// Its route ahead needs an area that a robot of a gone agent holds.
    pub needs_gone: bool,
    /// Its route ahead needs an area held by a robot that is blocked so (transitively).
    pub behind_gone: bool,
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn setup() -> Setup {
        Setup {
            version: crate::PROTOCOL_VERSION,
            epoch: Epoch { run: 1, restart: 0 },
            map_toml: String::new(),
            map_source: "m.toml".into(),
            seed: 1,
            method: Method::Claim,
            tasks: vec![Task {
                robot: 0,
                route: vec![0, 1],
                interfaces: vec![0],
                start: [0.0, 0.0, 0.0],
                goal: [1.0, 0.0],
            }],
            dt_control_s: 0.2,
            max_time_s: 60.0,
            sharing: true,
            lifelong: false,
        }
    }

    /// The setup numbers a process would panic on or loop on, and routes that do not hang
    /// together, are refused with what is wrong; a sound setup passes.
    #[test]
    fn setups_that_would_break_a_process_are_refused() {
        assert_eq!(setup().validate(), Ok(()));
        for dt in [-0.2, 0.0, f64::NAN, f64::INFINITY, 11.0] {
            let e = Setup {
                dt_control_s: dt,
                ..setup()
            }
            .validate()
            .unwrap_err();
            assert!(e.contains("control period"), "{dt}: {e}");
        }
        let e = Setup {
            max_time_s: f64::NAN,
            ..setup()
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("time limit"), "{e}");
        let mut s = setup();
        s.tasks[0].interfaces.clear();
        assert!(s.validate().unwrap_err().contains("route of robot 0"));
        let mut s = setup();
        s.tasks[0].robot = 3;
        assert!(s.validate().unwrap_err().contains("for robot 3"));
        let mut s = setup();
        s.tasks[0].goal[1] = f64::NAN;
        assert!(s.validate().unwrap_err().contains("not finite"));
        assert!(setup().tasks[0].fits(2, 1));
        assert!(!setup().tasks[0].fits(1, 1));
        // A grant held to before the robot's own area.
        let g = Grant {
            epoch: Epoch { run: 1, restart: 0 },
            seq: 1,
            step: 1,
            robot: 0,
            k: 3,
            held_to: 2,
            progress_seen: 0,
            leader: None,
            co_holders: Vec::new(),
            route_version: 0,
            decision: 1,
        };
        assert!(g.validate().unwrap_err().contains("before its area"));
        // Co-holders: never the robot itself, nobody twice, not its leader, positions finite.
        let ok = Grant {
            held_to: 3,
            co_holders: vec![
                Leader {
                    robot: 1,
                    heard: Some((0, [1.0, 2.0])),
                },
                Leader {
                    robot: 2,
                    heard: None,
                },
            ],
            ..g.clone()
        };
        assert_eq!(ok.validate(), Ok(()));
        let named = |robot: u32, heard: Option<(u64, [f64; 2])>| {
            let mut bad = ok.clone();
            bad.co_holders.push(Leader { robot, heard });
            bad.validate().unwrap_err()
        };
        assert!(named(0, None).contains("robot 0 a co-holder: itself"));
        assert!(named(1, None).contains("robot 1 a co-holder: twice"));
        assert!(named(3, Some((0, [f64::NAN, 0.0]))).contains("non-finite"));
        let led = Grant {
            leader: Some(Leader {
                robot: 2,
                heard: None,
            }),
            ..ok.clone()
        };
        assert!(
            led.validate()
                .unwrap_err()
                .contains("robot 2 a co-holder: its leader")
        );
        let crowd = Grant {
            co_holders: (1..=65)
                .map(|robot| Leader { robot, heard: None })
                .collect(),
            ..ok
        };
        assert!(crowd.validate().unwrap_err().contains("65 co-holders"));
    }
}
