//! The coordinator's lifelong half, without Zenoh: the fleet's claim state under changing
//! routes ([`Fleet`]), the dispatcher and the run's task stream, the route versions the agents
//! are told of, the task API's answers, and the run's figures. The coordinator process
//! ([`crate::coordinator`]) calls it once per decided control step and for each API query.

use std::collections::VecDeque;

use claimnav_coordinator::ClaimParams;
use claimnav_coordinator::asking::ExitWaits;
use claimnav_coordinator::lifelong::source::{Source, Tasks};
use claimnav_coordinator::lifelong::{Dispatcher, Fleet, STALL_AFTER_S, TaskSpec, TaskState};
use claimnav_map::{AreaId, SemanticMap};
use claimnav_protocol::msg::{LATENCIES_KEPT, LifelongReport, Progress, Route};
use claimnav_protocol::task_api::{TaskEntry, TaskReply, TaskRequest, TaskStateWord, TaskStatus};

/// What a lifelong coordinator serves: its task stream, and where the robots start.
#[derive(Debug, Clone, PartialEq)]
pub struct LifelongPlan {
    pub tasks: Tasks,
    /// `None`: distinct stations drawn with the seed.
    pub starts: Option<Vec<AreaId>>,
}

fn word(s: TaskState) -> TaskStateWord {
    match s {
        TaskState::Queued => TaskStateWord::Queued,
        TaskState::Assigned => TaskStateWord::Assigned,
        TaskState::Active => TaskStateWord::Active,
        TaskState::Done => TaskStateWord::Done,
        TaskState::Failed => TaskStateWord::Failed,
    }
}

/// Whether a robot measured at `at` with speed `v_mps`, holding `route[k..=held_to]`, stands
/// stopped or braking at the exit of the last area it holds: the in-process runner's rule
/// (`claimnav_agent::config::at_closed_exit`), on what the robot reported.
pub(crate) fn stands_at_closed_exit(
    map: &SemanticMap,
    route: &[AreaId],
    interfaces: &[claimnav_map::InterfaceId],
    (k, held_to): (usize, usize),
    at: [f64; 2],
    v_mps: f64,
) -> bool {
    let holding = claimnav_agent::Holding {
        route,
        interfaces,
        k,
        held_to,
    };
    claimnav_agent::config::at_closed_exit(
        map,
        holding,
        claimnav_map::Vec2::new(at[0], at[1]),
        v_mps,
        claimnav_agent::MpcParams::default().v_max_mps,
    )
}

/// The lifelong state of one coordinator.
pub struct Life<'m> {
    map: &'m SemanticMap,
    pub fleet: Fleet<'m>,
    dispatch: Dispatcher,
    source: Source,
    epoch: claimnav_protocol::msg::Epoch,
    dt_s: f64,
    /// Per robot: the version of its route, the areas sent under it, and whether its agent
    /// has reported on it.
    version: Vec<u32>,
    sent: Vec<Vec<AreaId>>,
    taken: Vec<bool>,
    /// Its agent's newest report (of its current route) says it stands parked at the end.
    arrived: Vec<bool>,
    /// Where its newest report measured it: (step, `[x_m, y_m]`, speed m/s).
    measured: Vec<Option<(u64, [f64; 2], f64)>>,
    /// How long each robot has stood at the closed exit of what it holds (for a nudge).
    exit_waits: ExitWaits,
    gone: Vec<bool>,
    latencies: VecDeque<f64>,
    last_progress_s: f64,
    /// Status changes to publish.
    statuses: Vec<TaskStatus>,
    figures: LifelongReport,
}

impl std::fmt::Debug for Life<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Life")
            .field("version", &self.version)
            .field("figures", &self.figures)
            .finish_non_exhaustive()
    }
}

impl<'m> Life<'m> {
    pub fn new(
        map: &'m SemanticMap,
        starts: &[AreaId],
        params: ClaimParams,
        tasks: &Tasks,
        seed: u64,
        epoch: claimnav_protocol::msg::Epoch,
        dt_s: f64,
    ) -> Result<Self, String> {
        let fleet = Fleet::new(map, starts, params).map_err(|e| format!("starts: {e}"))?;
        let n = starts.len();
        Ok(Self {
            map,
            sent: (0..n).map(|i| fleet.route(i).0.to_vec()).collect(),
            fleet,
            dispatch: Dispatcher::new(n),
            source: Source::new(map, n, tasks, seed),
            epoch,
            dt_s,
            version: vec![0; n],
            taken: vec![true; n],
            arrived: vec![false; n],
            measured: vec![None; n],
            exit_waits: ExitWaits::new(n),
            gone: vec![false; n],
            latencies: VecDeque::new(),
            last_progress_s: 0.0,
            statuses: Vec::new(),
            figures: LifelongReport {
                tasks_submitted: 0,
                tasks_done: 0,
                tasks_done_by_robot: vec![0; n],
                tasks_failed: 0,
                task_latency_s: Vec::new(),
                idle_steps: 0,
                robot_steps: 0,
                routes_adopted: 0,
                moved_out: 0,
                nudges: 0,
                reroutes: 0,
                refused: Vec::new(),
                api_submitted: 0,
                api_rejected: 0,
                cut_off: Vec::new(),
                tasks_done_since_gone: None,
                stranded: Vec::new(),
                stalled_at_s: None,
            },
        })
    }

    /// The version of robot `i`'s route.
    pub fn version(&self, i: usize) -> u32 {
        self.version[i]
    }

    /// Whether a report of robot `i` is of its current route (a stale one is not applied:
    /// its indices are of a route the robot has left).
    pub fn current(&self, p: &Progress) -> bool {
        p.route_version == self.version[p.robot as usize]
    }

    /// The last index of robot `i`'s route.
    pub fn last(&self, i: usize) -> usize {
        self.fleet.route(i).0.len() - 1
    }

    /// Robot `i`'s route as its agent is told of it.
    pub fn route_msg(&self, i: usize) -> Route {
        let (areas, ifaces) = self.fleet.route(i);
        let goal = self.map.area(self.fleet.goal(i)).centroid;
        Route {
            epoch: self.epoch,
            robot: i as u32,
            version: self.version[i],
            route: areas.iter().map(|a| a.0).collect(),
            interfaces: ifaces.iter().map(|f| f.0).collect(),
            k: self.fleet.claims().k(i) as u32,
            goal: [goal.x, goal.y],
        }
    }

    /// Robot `i`'s agent has not yet reported on its newest route: send it again.
    pub fn untaken(&self, i: usize) -> bool {
        !self.taken[i]
    }

    /// A report heard: where the robot was, whether it has taken its route, and stands parked
    /// at its end.
    pub fn heard(&mut self, p: &Progress) {
        let i = p.robot as usize;
        if self.measured[i].is_none_or(|(step, ..)| p.step >= step) {
            self.measured[i] = Some((p.step, p.at_m, p.v_mps));
        }
        if self.current(p) {
            self.taken[i] = true;
            self.arrived[i] = p.arrived;
        }
    }

    /// A crossing applied: the fleet moves.
    pub fn crossed(&mut self, now_s: f64) {
        self.last_progress_s = now_s;
    }

    /// Whether robot `i`, where its newest report measured it, is stopped or braking at the
    /// exit of the last area it holds (no report yet: no).
    fn at_closed_exit(&self, i: usize) -> bool {
        let Some((_, at, v_mps)) = self.measured[i] else {
            return false;
        };
        let (route, interfaces) = self.fleet.route(i);
        let c = self.fleet.claims();
        stands_at_closed_exit(
            self.map,
            route,
            interfaces,
            (c.k(i), c.held_to(i)),
            at,
            v_mps,
        )
    }

    /// After a step's crossings: tasks due are submitted, the dispatcher moves every robot's
    /// duty on, robots long unable to move ask with the full search. Returns the robots whose
    /// route changed (their new version is to be sent before their grants).
    pub fn after_step(&mut self, now_s: f64, periods: f64) -> Vec<usize> {
        let n = self.fleet.n_robots();
        let fed = self.source.feed(&self.fleet, &mut self.dispatch, now_s);
        self.figures.tasks_submitted += fed.submitted;
        self.figures.tasks_failed += fed.refused;
        if !fed.starved.is_empty() {
            tracing::debug!(robots = ?fed.starved, sim_s = now_s, "free robots with no station open to them");
        }
        // Since a robot went out of service: the free robots that can reach no station.
        if self.figures.tasks_done_since_gone.is_some() {
            self.figures.stranded = fed.starved.iter().map(|&i| i as u32).collect();
        }
        if tracing::enabled!(tracing::Level::DEBUG)
            && ((now_s / self.dt_s).round() as u64).is_multiple_of(100)
        {
            tracing::debug!(sim_s = now_s, robots = ?self.describe(), "fleet");
        }
        let arrived = &self.arrived;
        let report = self.dispatch.tick(&mut self.fleet, now_s, |i| arrived[i]);
        self.figures.routes_adopted += report.routes_adopted as u64;
        self.figures.moved_out += report.moved_out as u64;
        for (k, v) in &report.refused {
            match self.figures.refused.iter_mut().find(|(r, _)| r == k) {
                Some((_, c)) => *c += *v as u64,
                None => self.figures.refused.push(((*k).to_owned(), *v as u64)),
            }
        }
        if !report.changes.is_empty() {
            self.last_progress_s = now_s;
        }
        self.note_changes(&report.changes);
        for i in (0..n).filter(|&i| !self.gone[i]) {
            self.figures.robot_steps += 1;
            if self.dispatch.task_of(i).is_none() || self.dispatch.is_moving_out(i) {
                self.figures.idle_steps += 1;
            }
            let at_exit = self.at_closed_exit(i);
            self.exit_waits.observe(i, at_exit, periods * self.dt_s);
        }
        // The in-process runner's rule (`claimnav_agent::config::at_closed_exit`): a robot that
        // has stood at the closed exit of what it holds for NUDGE_AFTER_S and holds nothing
        // ahead asks with the full search, the longest wait first (in robot order the policy
        // already favours low ids).
        let gone = &self.gone;
        let fleet = &self.fleet;
        for i in self.exit_waits.asking(|i| !gone[i] && fleet.stuck(i)) {
            let version = self.fleet.version();
            if self.exit_waits.may_ask(i, version) {
                let granted = self.fleet.nudge(i);
                self.exit_waits.answered(i, granted, version);
                self.figures.nudges += u64::from(granted);
            }
        }
        if self.dispatch.open() > 0
            && now_s - self.last_progress_s > STALL_AFTER_S
            && self.figures.stalled_at_s.is_none()
        {
            self.figures.stalled_at_s = Some(now_s);
            let robots = self.describe();
            tracing::error!(
                sim_s = now_s,
                open = self.dispatch.open(),
                robots = ?robots,
                "stalled: no crossing and no task change for {STALL_AFTER_S} s while tasks are open"
            );
        }
        self.changed_routes()
    }

    /// Where every robot is, what it holds and is bound for (for a stall's report and the
    /// debug log).
    fn describe(&self) -> Vec<String> {
        let tasks = self.dispatch.open_tasks().map(|t| {
            format!(
                "task {} {:?} for {:?} to {:?}",
                t.id,
                t.state,
                t.spec.robot,
                t.spec
                    .stations
                    .iter()
                    .map(|&a| self.map.area(a).name.as_str())
                    .collect::<Vec<_>>()
            )
        });
        tasks
            .chain((0..self.fleet.n_robots()).map(|i| {
                let name = |a: AreaId| self.map.area(a).name.as_str();
                let route = self.fleet.route(i).0;
                format!(
                    "robot {i} on {:?} in {} holding to {}, task {:?}, free {}, arrived {}{}",
                    route.iter().map(|&a| name(a)).collect::<Vec<_>>(),
                    name(self.fleet.area(i)),
                    name(route[self.fleet.claims().held_to(i)]),
                    self.dispatch.task_of(i),
                    self.dispatch.is_free(i),
                    self.arrived[i],
                    if self.gone[i] { ", out of service" } else { "" }
                )
            }))
            .collect()
    }

    /// Robots whose route is not the one last sent: a new version each.
    fn changed_routes(&mut self) -> Vec<usize> {
        let mut out = Vec::new();
        for i in 0..self.fleet.n_robots() {
            let now = self.fleet.route(i).0;
            if self.sent[i] != now {
                self.sent[i] = now.to_vec();
                self.version[i] += 1;
                self.taken[i] = false;
                self.arrived[i] = false;
                out.push(i);
            }
        }
        out
    }

    fn note_changes(&mut self, changes: &[claimnav_coordinator::lifelong::Change]) {
        for ch in changes {
            match ch.state {
                TaskState::Done => {
                    self.figures.tasks_done += 1;
                    if let Some(d) = self.figures.tasks_done_since_gone.as_mut() {
                        *d += 1;
                    }
                    if let Some(r) = ch.robot {
                        self.figures.tasks_done_by_robot[r] += 1;
                    }
                    if let Some(l) = ch.latency_s {
                        if self.latencies.len() == LATENCIES_KEPT {
                            self.latencies.pop_front();
                        }
                        self.latencies.push_back(l);
                    }
                }
                TaskState::Failed => self.figures.tasks_failed += 1,
                _ => {}
            }
            let failure = self
                .dispatch
                .task(ch.task)
                .and_then(|t| t.failure.clone())
                .filter(|_| ch.state == TaskState::Failed);
            self.statuses.push(TaskStatus {
                task_id: ch.task,
                state: word(ch.state),
                robot: ch.robot.map(|r| r as u32),
                t_s: ch.t_s,
                lap: ch.lap,
                latency_s: ch.latency_s,
                failure,
            });
        }
    }

    /// Status changes since the last call, to publish.
    pub fn take_statuses(&mut self) -> Vec<TaskStatus> {
        std::mem::take(&mut self.statuses)
    }

    /// Robot `i`'s agent is gone: its tasks fail, it takes none again, and the others are
    /// rerouted round the areas it holds where the map allows. Returns the robots whose
    /// route changed.
    pub fn robot_gone(&mut self, i: usize, now_s: f64) -> Vec<usize> {
        if i >= self.gone.len() || self.gone[i] {
            return Vec::new();
        }
        self.gone[i] = true;
        self.figures.tasks_done_since_gone.get_or_insert(0);
        let changes = self.dispatch.fail_robot(i, now_s, "its agent is gone");
        self.note_changes(&changes);
        match self.fleet.retire(i) {
            Ok(r) => {
                tracing::info!(robot = i, rerouted = ?r.rerouted, stopped_short = ?r.stopped_short, out_of_service = ?r.out_of_service, "the others, round the gone robot's areas");
                self.figures.reroutes += r.rerouted.len() as u64;
                for &j in &r.stopped_short {
                    let why =
                        format!("robot {j}'s way is blocked by robot {i}, whose agent is gone");
                    let changes = self.dispatch.abandon(j, now_s, &why);
                    self.note_changes(&changes);
                }
                for j in r.out_of_service {
                    if self.gone[j] {
                        continue;
                    }
                    self.gone[j] = true;
                    self.figures.cut_off.push(j as u32);
                    let why = format!("robot {j} is cut off by robot {i}, whose agent is gone");
                    let changes = self.dispatch.fail_robot(j, now_s, &why);
                    self.note_changes(&changes);
                }
            }
            Err(e) => tracing::warn!(robot = i, error = %e, "could not retire the robot"),
        }
        self.changed_routes()
    }

    /// A submission that was not a task request (counted with the API's rejections).
    pub fn bad_request(&mut self) {
        self.figures.api_rejected += 1;
    }

    /// A task submitted through the API.
    pub fn submit(&mut self, req: &TaskRequest, now_s: f64) -> TaskReply {
        let reply = self.try_submit(req, now_s);
        match reply {
            TaskReply::Accepted { .. } => {
                self.figures.api_submitted += 1;
                self.figures.tasks_submitted += 1;
            }
            TaskReply::Rejected { .. } => self.figures.api_rejected += 1,
        }
        reply
    }

    fn try_submit(&mut self, req: &TaskRequest, now_s: f64) -> TaskReply {
        let rejected = |reason: &str, message: String| TaskReply::Rejected {
            reason: reason.to_owned(),
            message,
        };
        let mut stations = Vec::with_capacity(req.stations.len());
        for s in &req.stations {
            match self.map.area_by_name(s) {
                Some(a) => stations.push(a),
                None => {
                    return rejected(
                        "unknown_station",
                        format!("no area \"{s}\" on {}", self.map.name),
                    );
                }
            }
        }
        let spec = TaskSpec {
            stations,
            dwell_s: req.dwell_s,
            robot: req.robot.map(|r| r as usize),
            priority: req.priority,
            earliest_s: req.earliest_s,
            patrol: req.patrol,
        };
        match self.dispatch.submit(&self.fleet, spec, now_s) {
            Ok(task_id) => {
                self.statuses.push(TaskStatus {
                    task_id,
                    state: TaskStateWord::Queued,
                    robot: None,
                    t_s: now_s,
                    lap: None,
                    latency_s: None,
                    failure: None,
                });
                TaskReply::Accepted { task_id }
            }
            Err(e) => {
                let reason = serde_json::to_value(&e)
                    .ok()
                    .and_then(|v| v.get("reason")?.as_str().map(str::to_owned))
                    .unwrap_or_else(|| "refused".to_owned());
                rejected(&reason, e.to_string())
            }
        }
    }

    /// Every task the dispatcher knows: open ones, then the newest finished.
    pub fn list(&self) -> Vec<TaskEntry> {
        let mut out: Vec<TaskEntry> = self
            .dispatch
            .tasks()
            .map(|t| TaskEntry {
                task_id: t.id,
                state: word(t.state),
                stations: t
                    .spec
                    .stations
                    .iter()
                    .map(|&a| self.map.area(a).name.clone())
                    .collect(),
                robot_asked: t.spec.robot.map(|r| r as u32),
                robot: t.robot.map(|r| r as u32),
                patrol: t.spec.patrol,
                submitted_s: t.submitted_s,
                assigned_s: t.assigned_s,
                done_s: t.done_s,
                laps: t.laps,
                failure: t.failure.clone(),
            })
            .collect();
        out.sort_by_key(|t| t.task_id);
        out
    }

    /// The run's figures.
    pub fn report(&self) -> LifelongReport {
        let mut r = self.figures.clone();
        r.task_latency_s = self.latencies.iter().copied().collect();
        r.refused.sort();
        r
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use crate::test_maps::CORRIDOR;

    /// The robot that did each task done, by task id.
    fn done_by(life: &Life<'_>) -> std::collections::BTreeMap<u64, Option<u32>> {
        life.list()
            .into_iter()
            .filter(|t| t.state == TaskStateWord::Done)
            .map(|t| (t.task_id, t.robot))
            .collect()
    }

    /// A task submitted by name is accepted, its route sent to the robot as version 1 with
    /// its area index, and it is done once the robot reports it stands at the end; a station
    /// not on the map is rejected with the word `unknown_station`.
    #[test]
    fn a_task_goes_from_submission_to_done_through_route_versions() {
        let map = SemanticMap::from_toml_str(CORRIDOR, "corridor.toml").unwrap();
        let (a, d) = (
            map.area_by_name("A").unwrap(),
            map.area_by_name("D").unwrap(),
        );
        let mut life = Life::new(
            &map,
            &[a],
            ClaimParams::default(),
            &Tasks::Listed(vec![]),
            1,
            claimnav_protocol::msg::Epoch { run: 7, restart: 0 },
            0.2,
        )
        .unwrap();
        let req = |s: &str| TaskRequest {
            stations: vec![s.into()],
            dwell_s: 0.0,
            robot: None,
            priority: 0,
            earliest_s: 0.0,
            patrol: false,
        };
        match life.submit(&req("Z"), 0.0) {
            TaskReply::Rejected { reason, .. } => assert_eq!(reason, "unknown_station"),
            r => panic!("{r:?}"),
        }
        let TaskReply::Accepted { task_id } = life.submit(&req("D"), 0.0) else {
            panic!("refused")
        };
        let changed = life.after_step(0.0, 1.0);
        assert_eq!(changed, [0]);
        let r = life.route_msg(0);
        assert_eq!((r.version, r.k, r.route.len()), (1, 0, 4));
        assert!(life.untaken(0));
        // The robot drives to D: three crossings.
        for _ in 0..3 {
            life.fleet.cross(0).unwrap();
        }
        let p = Progress {
            step: 40,
            robot: 0,
            seq: 9,
            k: 3,
            held_to: 3,
            arrived: true,
            at_m: [0.0, 0.0],
            v_mps: 0.0,
            route_version: 1,
            epoch: claimnav_protocol::msg::Epoch { run: 1, restart: 0 },
        };
        life.heard(&p);
        assert!(!life.untaken(0));
        life.after_step(8.0, 1.0);
        assert_eq!(done_by(&life).get(&task_id), Some(&Some(0)));
        assert_eq!(life.report().tasks_done, 1);
        let seen: Vec<TaskStateWord> = life
            .take_statuses()
            .into_iter()
            .filter(|s| s.task_id == task_id)
            .map(|s| s.state)
            .collect();
        assert_eq!(seen.first(), Some(&TaskStateWord::Queued));
        assert_eq!(seen.last(), Some(&TaskStateWord::Done));
        assert_eq!(map.area(d).name, "D");
    }
}
