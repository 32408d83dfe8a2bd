//! The task queue over a [`Fleet`]: which robot does what next (module doc of
//! [`crate::lifelong`]).
//!
//! A task's states follow VDA 5050's order states where they fit: `queued` (waiting for a
//! robot), `assigned` (a robot is bound to it, its first leg not under way yet), `active` (the
//! robot drives to or dwells at its stations), `done`, `failed` (with the reason).

use std::collections::{BTreeMap, VecDeque};

use claimnav_map::{AreaId, SemanticMap};
use serde::Serialize;

use super::Fleet;

/// What a task asks: visit `stations` in order, staying `dwell_s` at each.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TaskSpec {
    pub stations: Vec<AreaId>,
    pub dwell_s: f64,
    /// Only this robot may do it (it waits for that robot).
    pub robot: Option<usize>,
    /// Higher first; ties in order of submission.
    pub priority: i32,
    /// Not assigned before this time, s.
    pub earliest_s: f64,
    /// Repeats its stations as a loop until the run ends; every lap counts as a task done.
    pub patrol: bool,
}

impl TaskSpec {
    /// Go to `station` (no dwell, any robot).
    pub fn goto(station: AreaId) -> Self {
        Self {
            stations: vec![station],
            dwell_s: 0.0,
            robot: None,
            priority: 0,
            earliest_s: 0.0,
            patrol: false,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskState {
    Queued,
    Assigned,
    Active,
    Done,
    Failed,
}

/// A submitted task and what became of it. Times are s of the caller's clock.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Task {
    pub id: u64,
    pub spec: TaskSpec,
    pub state: TaskState,
    pub robot: Option<usize>,
    pub submitted_s: f64,
    pub assigned_s: Option<f64>,
    pub done_s: Option<f64>,
    /// Laps completed (a patrol); 1 for a done task.
    pub laps: u32,
    /// The index of the station it is bound for next.
    pub stop: usize,
    /// When the current lap began (a patrol): its last lap's end, else its submission.
    pub lap_started_s: f64,
    pub failure: Option<String>,
}

/// Why a task was not accepted.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, thiserror::Error)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum TaskRejection {
    #[error("a task needs at least one station")]
    NoStations,
    #[error("\"{station}\" does not allow waiting: it cannot be a station")]
    NoWait { station: String },
    #[error("\"{station}\" is closed")]
    Closed { station: String },
    #[error("the fleet has no robot {robot}")]
    UnknownRobot { robot: usize },
    #[error("robot {robot}'s agent is gone")]
    RobotGone { robot: usize },
    #[error("no route from \"{from}\" to \"{to}\"")]
    Unreachable { from: String, to: String },
    #[error("dwell {dwell_s} s: a dwell is a finite time ≥ 0")]
    BadDwell { dwell_s: String },
}

/// One status change, for whoever follows the tasks.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Change {
    pub task: u64,
    pub state: TaskState,
    pub robot: Option<usize>,
    pub t_s: f64,
    /// Lap just completed (a patrol's lap counts as a task done: state `done` with the patrol
    /// going on).
    pub lap: Option<u32>,
    /// A task done: from its submission (a patrol's lap: from the lap's start) to now, s.
    pub latency_s: Option<f64>,
}

/// What one [`Dispatcher::tick`] did.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct TickReport {
    pub changes: Vec<Change>,
    /// Routes adopted (task legs and move-outs).
    pub routes_adopted: usize,
    /// Idle robots sent out of the way.
    pub moved_out: usize,
    /// Legs not adopted now, by reason (tried again once the fleet or the other robots'
    /// duties change).
    pub refused: BTreeMap<&'static str, usize>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Duty {
    Free,
    /// Driving out of the way; then back to the task it was bound to, if any.
    MovingOut {
        task: Option<u64>,
    },
    Task {
        id: u64,
        phase: Phase,
    },
    /// Its agent is gone ([`Dispatcher::fail_robot`]): it takes no task again.
    Gone,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// The next leg is not adopted yet.
    Pending,
    Driving,
    Dwelling {
        until_s: f64,
    },
}

/// How many finished tasks are kept for queries: the queue's memory stays bounded however long
/// the fleet runs.
pub const FINISHED_KEPT: usize = 1024;

/// The task queue and each robot's duty (module doc).
#[derive(Debug, Clone)]
pub struct Dispatcher {
    duty: Vec<Duty>,
    /// Queued, assigned and active tasks, by id.
    open: BTreeMap<u64, Task>,
    finished: VecDeque<Task>,
    next_id: u64,
    /// Per robot, the leg last refused: (fleet version, the other robots' duties, station).
    /// The same leg in the same state is refused again, so it is not searched again.
    refused: Vec<Option<(u64, u64, AreaId)>>,
}

impl Dispatcher {
    pub fn new(n_robots: usize) -> Self {
        Self {
            duty: vec![Duty::Free; n_robots],
            open: BTreeMap::new(),
            finished: VecDeque::new(),
            next_id: 1,
            refused: vec![None; n_robots],
        }
    }

    /// Accepts a task, or says why not. Checks that every station can be waited in and is
    /// open, that the robot exists, and that each station can be reached from the one before
    /// (a patrol's first from its last too).
    pub fn submit(
        &mut self,
        fleet: &Fleet<'_>,
        spec: TaskSpec,
        now_s: f64,
    ) -> Result<u64, TaskRejection> {
        let map: &SemanticMap = fleet.map;
        let name = |a: AreaId| map.area(a).name.clone();
        if spec.stations.is_empty() {
            return Err(TaskRejection::NoStations);
        }
        if !(spec.dwell_s.is_finite() && spec.dwell_s >= 0.0) {
            return Err(TaskRejection::BadDwell {
                dwell_s: spec.dwell_s.to_string(),
            });
        }
        if let Some(robot) = spec.robot.filter(|&r| r >= fleet.n_robots()) {
            return Err(TaskRejection::UnknownRobot { robot });
        }
        if let Some(robot) = spec.robot.filter(|&r| self.duty[r] == Duty::Gone) {
            return Err(TaskRejection::RobotGone { robot });
        }
        for &s in &spec.stations {
            if !map.area(s).wait_allowed {
                return Err(TaskRejection::NoWait { station: name(s) });
            }
            if fleet.is_closed(s) {
                return Err(TaskRejection::Closed { station: name(s) });
            }
        }
        let legs = spec.stations.windows(2).map(|w| (w[0], w[1]));
        let back = spec
            .stations
            .last()
            .copied()
            .zip(spec.stations.first().copied())
            .filter(|_| spec.patrol);
        for (a, b) in legs.chain(back) {
            if fleet.route_avoiding_closed(a, b).is_none() {
                return Err(TaskRejection::Unreachable {
                    from: name(a),
                    to: name(b),
                });
            }
        }
        let id = self.next_id;
        self.next_id += 1;
        self.open.insert(
            id,
            Task {
                id,
                spec,
                state: TaskState::Queued,
                robot: None,
                submitted_s: now_s,
                assigned_s: None,
                done_s: None,
                laps: 0,
                stop: 0,
                lap_started_s: now_s,
                failure: None,
            },
        );
        Ok(id)
    }

    /// A task by id: open, or among the last [`FINISHED_KEPT`] finished.
    pub fn task(&self, id: u64) -> Option<&Task> {
        self.open
            .get(&id)
            .or_else(|| self.finished.iter().find(|t| t.id == id))
    }

    /// Open tasks (queued, assigned, active), by id, then the finished ones kept.
    pub fn tasks(&self) -> impl Iterator<Item = &Task> {
        self.open.values().chain(&self.finished)
    }

    /// Open tasks (queued, assigned, active), by id.
    pub fn open_tasks(&self) -> impl Iterator<Item = &Task> {
        self.open.values()
    }

    /// Tasks waiting for a robot.
    pub fn queued(&self) -> usize {
        self.open
            .values()
            .filter(|t| t.state == TaskState::Queued)
            .count()
    }

    /// Tasks not finished (queued, assigned or active).
    pub fn open(&self) -> usize {
        self.open.len()
    }

    /// Robot `i` has nothing to do (no task, not moving out of the way).
    pub fn is_free(&self, i: usize) -> bool {
        self.duty[i] == Duty::Free
    }

    /// Robot `i` is driving out of another's way (or stepping aside for it).
    pub fn is_moving_out(&self, i: usize) -> bool {
        matches!(self.duty[i], Duty::MovingOut { .. })
    }

    /// The task robot `i` is bound to.
    pub fn task_of(&self, i: usize) -> Option<u64> {
        match self.duty[i] {
            Duty::Task { id, .. } => Some(id),
            Duty::MovingOut { task } => task,
            Duty::Free | Duty::Gone => None,
        }
    }

    /// Whether robot `i` may be sent out of another's way: free, or bound to a task whose
    /// next leg is not under way (standing at a station it has done with).
    fn movable(duty: &[Duty], i: usize) -> bool {
        matches!(
            duty[i],
            Duty::Free
                | Duty::Task {
                    phase: Phase::Pending,
                    ..
                }
        )
    }

    /// The state as numbers, for the verifier's memo: every robot's duty, every open task's
    /// state, robot and next station (times left out: the verifier's tasks have no dwell).
    pub fn key(&self) -> Vec<u32> {
        let mut out = Vec::new();
        for d in &self.duty {
            out.extend(match *d {
                Duty::Free => [0, 0],
                Duty::Gone => [5, 0],
                Duty::MovingOut { task } => [1, task.map_or(0, |t| t as u32)],
                Duty::Task { id, phase } => [
                    match phase {
                        Phase::Pending => 2,
                        Phase::Driving => 3,
                        Phase::Dwelling { .. } => 4,
                    },
                    id as u32,
                ],
            });
        }
        for t in self.open.values() {
            out.extend([
                t.id as u32,
                t.state as u32,
                t.robot.map_or(u32::MAX, |r| r as u32),
                t.stop as u32,
            ]);
        }
        out
    }

    /// Fails every open task bound to robot `i` or only for it (its agent is gone), and takes
    /// it out of service: no task is left waiting for a robot that will not come, and none is
    /// given to it again.
    pub fn fail_robot(&mut self, i: usize, now_s: f64, why: &str) -> Vec<Change> {
        let ids: Vec<u64> = self
            .open
            .values()
            .filter(|t| t.robot == Some(i) || t.spec.robot == Some(i))
            .map(|t| t.id)
            .collect();
        self.duty[i] = Duty::Gone;
        ids.into_iter()
            .filter_map(|id| self.finish(id, TaskState::Failed, now_s, Some(why.to_owned())))
            .collect()
    }

    /// Robot `i` cannot go on with its task (its way is blocked for good, and its route now
    /// ends short of the station): the task it is bound to fails with `why`, and the robot is
    /// free for another.
    pub fn abandon(&mut self, i: usize, now_s: f64, why: &str) -> Vec<Change> {
        let id = match self.duty[i] {
            Duty::Gone => return Vec::new(),
            _ => self.task_of(i),
        };
        self.duty[i] = Duty::Free;
        id.and_then(|id| self.finish(id, TaskState::Failed, now_s, Some(why.to_owned())))
            .into_iter()
            .collect()
    }

    fn finish(
        &mut self,
        id: u64,
        state: TaskState,
        now_s: f64,
        why: Option<String>,
    ) -> Option<Change> {
        let mut t = self.open.remove(&id)?;
        t.state = state;
        t.done_s = Some(now_s);
        t.failure = why;
        if state == TaskState::Done {
            t.laps += 1;
        }
        let change = Change {
            task: id,
            state,
            robot: t.robot,
            t_s: now_s,
            lap: (state == TaskState::Done).then_some(t.laps),
            latency_s: (state == TaskState::Done).then_some(now_s - t.submitted_s),
        };
        if self.finished.len() == FINISHED_KEPT {
            self.finished.pop_front();
        }
        self.finished.push_back(t);
        Some(change)
    }

    fn set_state(&mut self, id: u64, state: TaskState, now_s: f64) -> Option<Change> {
        let t = self.open.get_mut(&id)?;
        (t.state != state).then(|| {
            t.state = state;
            Change {
                task: id,
                state,
                robot: t.robot,
                t_s: now_s,
                lap: None,
                latency_s: None,
            }
        })
    }

    /// What the other robots' duties are, as one number (whether they may be moved out).
    fn others(&self, i: usize) -> u64 {
        self.duty.iter().enumerate().filter(|(j, _)| *j != i).fold(
            0xcbf2_9ce4_8422_2325_u64,
            |h, (j, d)| {
                let v = match *d {
                    Duty::Free => 0,
                    Duty::Gone => 5,
                    Duty::MovingOut { task } => 1 + (task.unwrap_or(0) << 3),
                    Duty::Task { id, phase } => {
                        (id << 3)
                            + match phase {
                                Phase::Pending => 2,
                                Phase::Driving => 3,
                                Phase::Dwelling { .. } => 4,
                            }
                    }
                };
                (h ^ (j as u64).wrapping_mul(31) ^ v).wrapping_mul(0x0100_0000_01b3)
            },
        )
    }

    /// Tries robot `i`'s next leg (its task's next station).
    fn try_leg(&mut self, fleet: &mut Fleet<'_>, i: usize, now_s: f64, report: &mut TickReport) {
        let Duty::Task { id, .. } = self.duty[i] else {
            return;
        };
        let Some(station) = self.open.get(&id).map(|t| t.spec.stations[t.stop]) else {
            return;
        };
        let state = (fleet.version(), self.others(i), station);
        if self.refused[i] == Some(state) {
            return;
        }
        let duty = self.duty.clone();
        match fleet.assign(i, station, |j| j != i && Self::movable(&duty, j)) {
            Ok(adopted) => {
                report.routes_adopted += 1 + adopted.moved_out.len();
                report.moved_out += adopted.moved_out.len();
                for (j, _) in adopted.moved_out {
                    self.duty[j] = Duty::MovingOut {
                        task: self.task_of(j),
                    };
                }
                if adopted.stepped_aside.is_some() {
                    report.moved_out += 1;
                    self.duty[i] = Duty::MovingOut { task: Some(id) };
                    report
                        .changes
                        .extend(self.set_state(id, TaskState::Active, now_s));
                    return;
                }
                self.duty[i] = Duty::Task {
                    id,
                    phase: Phase::Driving,
                };
                report
                    .changes
                    .extend(self.set_state(id, TaskState::Active, now_s));
            }
            Err(r) => {
                self.refused[i] = Some(state);
                *report.refused.entry(r.kind()).or_default() += 1;
            }
        }
    }

    /// Moves every robot's duty on (arrivals, dwells ended, legs and tasks assigned), given the
    /// time and which robots stand at the end of their routes physically (`arrived`).
    pub fn tick(
        &mut self,
        fleet: &mut Fleet<'_>,
        now_s: f64,
        arrived: impl Fn(usize) -> bool,
    ) -> TickReport {
        let mut report = TickReport::default();
        let n = self.duty.len();
        fleet.set_reserved(
            self.open
                .values()
                .flat_map(|t| t.spec.stations.iter().copied())
                .collect::<Vec<_>>(),
        );
        for i in 0..n {
            let at_end = fleet.is_idle(i) && arrived(i);
            match self.duty[i] {
                Duty::MovingOut { task } if at_end => {
                    self.duty[i] = match task {
                        Some(id) => Duty::Task {
                            id,
                            phase: Phase::Pending,
                        },
                        None => Duty::Free,
                    };
                }
                Duty::Task {
                    id,
                    phase: Phase::Driving,
                } if at_end => {
                    let dwell = self.open.get(&id).map_or(0.0, |t| t.spec.dwell_s);
                    self.duty[i] = Duty::Task {
                        id,
                        phase: Phase::Dwelling {
                            until_s: now_s + dwell,
                        },
                    };
                }
                _ => {}
            }
            if let Duty::Task {
                id,
                phase: Phase::Dwelling { until_s },
            } = self.duty[i]
                && now_s >= until_s
            {
                self.next_stop(i, id, now_s, &mut report);
            }
            if let Duty::Task {
                phase: Phase::Pending,
                ..
            } = self.duty[i]
            {
                self.try_leg(fleet, i, now_s, &mut report);
            }
        }
        self.assign_queued(fleet, now_s, &mut report);
        report
    }

    /// Robot `i` is done at its task's current station.
    fn next_stop(&mut self, i: usize, id: u64, now_s: f64, report: &mut TickReport) {
        let Some(t) = self.open.get_mut(&id) else {
            self.duty[i] = Duty::Free;
            return;
        };
        t.stop += 1;
        if t.stop < t.spec.stations.len() {
            self.duty[i] = Duty::Task {
                id,
                phase: Phase::Pending,
            };
            return;
        }
        if t.spec.patrol {
            t.stop = 0;
            t.laps += 1;
            let (lap, started) = (t.laps, t.lap_started_s);
            t.lap_started_s = now_s;
            report.changes.push(Change {
                task: id,
                state: TaskState::Done,
                robot: Some(i),
                t_s: now_s,
                lap: Some(lap),
                latency_s: Some(now_s - started),
            });
            self.duty[i] = Duty::Task {
                id,
                phase: Phase::Pending,
            };
            return;
        }
        self.duty[i] = Duty::Free;
        report
            .changes
            .extend(self.finish(id, TaskState::Done, now_s, None));
    }

    /// Binds queued tasks (highest priority first, then oldest) to free robots: the nearest
    /// by route length whose first leg can be adopted now.
    fn assign_queued(&mut self, fleet: &mut Fleet<'_>, now_s: f64, report: &mut TickReport) {
        let mut queue: Vec<(i32, u64)> = self
            .open
            .values()
            .filter(|t| t.state == TaskState::Queued && t.spec.earliest_s <= now_s)
            .map(|t| (-t.spec.priority, t.id))
            .collect();
        queue.sort_unstable();
        for (_, id) in queue {
            let (first, only) = {
                let t = &self.open[&id];
                (t.spec.stations[0], t.spec.robot)
            };
            let mut candidates: Vec<(f64, usize)> = (0..self.duty.len())
                .filter(|&i| self.is_free(i) && fleet.is_idle(i) && only.is_none_or(|r| r == i))
                .filter_map(|i| Some((fleet.distance_m(i, first)?, i)))
                .collect();
            if candidates.is_empty() {
                // Its only robot stands free where its station cannot be reached from (areas
                // closed since it was submitted): waiting would keep it queued for ever.
                if let Some(r) = only.filter(|&r| self.is_free(r) && fleet.is_idle(r)) {
                    let why = format!(
                        "\"{}\" cannot be reached from where robot {r} is (closed areas)",
                        fleet.map.area(first).name
                    );
                    report
                        .changes
                        .extend(self.finish(id, TaskState::Failed, now_s, Some(why)));
                }
                continue;
            }
            candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            for (_, i) in candidates {
                let Some(t) = self.open.get_mut(&id) else {
                    break;
                };
                t.robot = Some(i);
                t.assigned_s = Some(now_s);
                t.state = TaskState::Assigned;
                self.duty[i] = Duty::Task {
                    id,
                    phase: Phase::Pending,
                };
                let before = report.changes.len();
                self.try_leg(fleet, i, now_s, report);
                if self.open.get(&id).map(|t| t.state) == Some(TaskState::Active) {
                    report.changes.insert(
                        before,
                        Change {
                            task: id,
                            state: TaskState::Assigned,
                            robot: Some(i),
                            t_s: now_s,
                            lap: None,
                            latency_s: None,
                        },
                    );
                    break;
                }
                // Its leg cannot be adopted now: unbind and try the next robot.
                self.duty[i] = Duty::Free;
                if let Some(t) = self.open.get_mut(&id) {
                    t.robot = None;
                    t.assigned_s = None;
                    t.state = TaskState::Queued;
                }
            }
        }
    }
}
