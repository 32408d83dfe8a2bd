//! The recorder of a distributed run: its own Zenoh session, like the safety monitor, hearing
//! what crossed the wire (poses from the sim; commands and plans from the agents; grants from
//! the coordinator; the agents' liveliness) and building a [`Recording`] of it, step by step.
//! Nothing here comes from a process's inner state: a robot whose messages were lost is missing
//! from those steps.
//!
//! A control step is complete, and recorded, once the poses of every robot for a step
//! [`SETTLE_STEPS`] later have been heard (the commands and plans of a step arrive after its
//! poses), or at the end of the run. Each step recorded is passed to `on_step` as it is, for a
//! live view.

use std::collections::BTreeMap;
use std::time::Duration;

use claimnav_map::SemanticMap;
use claimnav_protocol::keys::RobotTopic;
use claimnav_protocol::msg::{Command, Finished, Grant, Plan, Pose, Setup};
use claimnav_record::{
    EventKind, Meta, Recording, RobotInfo, RobotStep, State, Step, robot_colour, state_of,
};

use crate::error::Result;
use crate::transport::{AgentLiveness, Bus, Liveness, Transport, decode_sample};

/// Steps after a step's poses by which its commands and plans are taken to have arrived.
pub const SETTLE_STEPS: u64 = 2;

/// What was heard of one step so far.
#[derive(Debug, Clone, Default)]
struct Heard {
    poses: Vec<Option<Pose>>,
    cmds: Vec<Option<Command>>,
    plans: Vec<Option<Plan>>,
}

/// What the recorder heard, counted.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct RecorderCounts {
    pub poses: u64,
    pub commands: u64,
    pub plans: u64,
    pub grants: u64,
    /// Messages it ignored: undecodable, out of range, or on another robot's key.
    pub refused: u64,
}

/// The recording being built, and what it needs to build the next step.
struct Builder {
    map: SemanticMap,
    rec: Recording,
    heard: BTreeMap<u64, Heard>,
    /// Each robot's grants by the step they answer (the newest per step).
    grants: Vec<BTreeMap<u64, Grant>>,
    arrived: Vec<bool>,
    epoch: Option<claimnav_protocol::msg::Epoch>,
    v_max_mps: f64,
    n: usize,
    /// Events heard ahead of the steps recorded (faults the launcher injected, a new
    /// coordinator), at the sim time they came, until a step that late is
    /// recorded: events stay in time order.
    pending: Vec<(f64, Option<u32>, EventKind, String)>,
    /// The newest sim time heard in a pose.
    latest_t_s: f64,
    /// Since when (sim time) each robot's agent has been gone.
    gone_since: Vec<Option<f64>>,
}

impl Builder {
    fn new(setup: &Setup, map: SemanticMap, revision: &str) -> Self {
        let n = setup.tasks.len();
        let area = |route: &[u32], last: bool| {
            let a = if last { route.last() } else { route.first() };
            a.and_then(|&a| map.areas.get(a as usize))
                .map_or_else(String::new, |a| a.name.clone())
        };
        let robots = setup
            .tasks
            .iter()
            .enumerate()
            .map(|(i, t)| RobotInfo {
                id: t.robot,
                start: t.start,
                goal: t.goal,
                start_area: area(&t.route, false),
                goal_area: area(&t.route, true),
                route: t.route.clone(),
                interfaces: t.interfaces.clone(),
                colour: robot_colour(i).to_owned(),
            })
            .collect();
        let mut params = BTreeMap::new();
        params.insert("robots".to_owned(), n.to_string());
        params.insert("sharing".to_owned(), setup.sharing.to_string());
        params.insert("max_time_s".to_owned(), setup.max_time_s.to_string());
        params.insert("protocol_version".to_owned(), setup.version.to_string());
        let meta = Meta {
            map: map.name.clone(),
            map_source: setup.map_source.clone(),
            seed: setup.seed,
            method: match setup.method {
                claimnav_protocol::msg::Method::Claim if setup.sharing => "claim",
                claimnav_protocol::msg::Method::Claim => "exclusive",
                claimnav_protocol::msg::Method::Never => "never",
            }
            .to_owned(),
            revision: revision.to_owned(),
            source: "wire".to_owned(),
            dt_control_s: setup.dt_control_s,
            params,
        };
        Self {
            rec: Recording::new(meta, robots),
            map,
            heard: BTreeMap::new(),
            grants: vec![BTreeMap::new(); n],
            arrived: vec![false; n],
            epoch: None,
            v_max_mps: claimnav_agent::MpcParams::default().v_max_mps,
            n,
            pending: Vec::new(),
            latest_t_s: 0.0,
            gone_since: vec![None; n],
        }
    }

    /// An event heard now, recorded with the step it came at.
    fn later(&mut self, robot: Option<u32>, kind: EventKind, text: String) {
        self.pending.push((self.latest_t_s, robot, kind, text));
    }

    fn slot(&mut self, step: u64) -> &mut Heard {
        let n = self.n;
        self.heard.entry(step).or_insert_with(|| Heard {
            poses: vec![None; n],
            cmds: vec![None; n],
            plans: vec![None; n],
        })
    }

    /// Records every step that is complete (all `through` when given: the end of the run).
    fn settle(&mut self, through: Option<u64>, on_step: &mut dyn FnMut(&SemanticMap, &Recording)) {
        loop {
            let Some((&first, _)) = self.heard.iter().next() else {
                return;
            };
            let complete =
                match through {
                    Some(last) => first <= last,
                    None => self.heard.range(first + SETTLE_STEPS..).next().is_some_and(
                        |(&later, h)| {
                            later > first + SETTLE_STEPS || h.poses.iter().all(Option::is_some)
                        },
                    ),
                };
            if !complete {
                return;
            }
            let Some(h) = self.heard.remove(&first) else {
                return;
            };
            self.record(first, h);
            on_step(&self.map, &self.rec);
        }
    }

    fn record(&mut self, step: u64, h: Heard) {
        let t_s = h
            .poses
            .iter()
            .flatten()
            .map(|p| p.t_s)
            .next()
            .unwrap_or(step as f64 * self.rec.meta.dt_control_s);
        let robots = (0..self.n)
            .map(|i| {
                let p = h.poses[i]?;
                let cmd = h.cmds[i];
                if cmd.is_some_and(|c| c.arrived) {
                    self.arrived[i] = true;
                }
                let held = self.grants[i]
                    .range(..=step)
                    .next_back()
                    .map(|(_, g)| (g.k, g.held_to));
                let pose = [p.x_m, p.y_m, p.heading_rad];
                // Gone from the step its token went at (steps are recorded later than that).
                let state = if self.gone_since[i].is_some_and(|t| t <= t_s) {
                    State::Gone
                } else {
                    state_of(
                        &self.map,
                        &self.rec.robots[i],
                        held,
                        pose,
                        p.v_mps,
                        self.v_max_mps,
                        self.arrived[i],
                    )
                };
                Some(RobotStep {
                    pose,
                    v_mps: p.v_mps,
                    cmd: cmd.map(|c| [c.v_mps, c.omega_radps]),
                    plan: h.plans[i]
                        .as_ref()
                        .map_or_else(Vec::new, |p| p.predicted.clone()),
                    held,
                    state,
                })
            })
            .collect();
        self.rec.push(&self.map, Step { step, t_s, robots });
        while let Some(k) = self.pending.iter().position(|f| f.0 <= t_s) {
            let (_, robot, kind, text) = self.pending.remove(k);
            self.rec.note_at(t_s, step, robot, kind, text);
        }
        // Grants older than the newest at or before this step are no longer needed.
        for g in &mut self.grants {
            let keep = g.range(..=step).next_back().map(|(&s, _)| s);
            if let Some(keep) = keep {
                g.retain(|&s, _| s >= keep);
            }
        }
    }
}

/// Records the fleet until the sim announces the end, or `stop` resolves; then every step
/// heard is recorded and the recording returned. `ready` is told once the recorder listens and
/// knows the run; `on_step` is called with the map and the recording after each step is
/// added; `faults` brings the faults a launcher injects (sim time, robot, what), recorded as
/// events.
pub async fn run(
    transport: Transport,
    fleet: String,
    revision: String,
    stop: impl std::future::Future<Output = ()>,
    ready: Option<std::sync::mpsc::Sender<()>>,
    mut on_step: impl FnMut(&SemanticMap, &Recording) + Send,
    mut faults: Option<tokio::sync::mpsc::UnboundedReceiver<FaultNote>>,
) -> Result<Recorded> {
    let bus = Bus::open(&transport, &fleet).await?;
    let keys = bus.keys.clone();
    // The setup first: FIFOs declared before it, of a fleet already running, would fill
    // while the coordinator answers and block this session's reception (and with it the
    // setup's reply). Nothing is missed of a fleet that waits for this recorder: its token,
    // declared after these, is what the sim waits for.
    let setup = bus.fetch_setup(Duration::from_secs(60)).await?;
    let n = setup.tasks.len();
    let pose_sub = bus.subscribe_robots(RobotTopic::Pose, n).await?;
    let cmd_sub = bus.subscribe_robots(RobotTopic::Cmd, n).await?;
    let plan_sub = bus.subscribe_robots(RobotTopic::Plan, n).await?;
    let grant_sub = bus.subscribe_robots(RobotTopic::Grant, n).await?;
    let finished_sub = bus.subscribe(&keys.finished()).await?;
    let map = SemanticMap::from_toml_str(&setup.map_toml, &setup.map_source)?;
    let mut b = Builder::new(&setup, map, &revision);
    let mut liveness = AgentLiveness::new(&bus).await?;
    if let Some(ready) = ready {
        let _ = ready.send(());
    }
    // Once every agent's token is heard (a link to each), this recorder's own token says so: a
    // sim told to wait for recorders starts then. Until then, what comes is recorded as usual.
    let mut token = None;
    let mut counts = RecorderCounts::default();
    let mut finished: Option<Finished> = None;
    // The robot a sample's key names, when it is one of the run's.
    let robot_of = |s: &zenoh::sample::Sample| {
        keys.parse_robot(s.key_expr().as_str())
            .map(|(id, _)| id)
            .filter(|&id| (id as usize) < n)
    };
    tokio::pin!(stop);
    loop {
        tokio::select! {
            Some(f) = async {
                match faults.as_mut() {
                    Some(rx) => rx.recv().await,
                    None => std::future::pending().await,
                }
            } => b.pending.push((f.0, f.1, EventKind::Fault, f.2)),
            // A robot is gone from the newest step heard when its agent's token went: its
            // state is `Gone` from then on, and that step's events say so.
            change = liveness.next(&keys) => {
                let (id, since) = match change {
                    Some(Liveness::Gone(id)) => (id, Some(b.latest_t_s)),
                    Some(Liveness::Back(id)) => (id, None),
                    None => (u32::MAX, None),
                };
                // A token of a robot the run does not have changes nothing.
                if let Some(slot) = b.gone_since.get_mut(id as usize) {
                    *slot = since;
                }
                if token.is_none() && liveness.alive.len() == n {
                    // A name of its own among the fleet's recorders: the process and its count.
                    static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
                    let id = std::process::id()
                        .wrapping_mul(64)
                        .wrapping_add(NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed));
                    token = Some(bus.alive(claimnav_protocol::msg::Role::Recorder, Some(id)).await?);
                }
            }
            s = pose_sub.recv_async() => {
                let Ok(s) = s else { break };
                match decode_sample::<Pose>(&s) {
                    Ok(p) if robot_of(&s) == Some(p.robot) && p.validate().is_ok() => {
                        counts.poses += 1;
                        b.latest_t_s = b.latest_t_s.max(p.t_s);
                        b.slot(p.step).poses[p.robot as usize] = Some(p);
                        b.settle(None, &mut on_step);
                    }
                    _ => counts.refused += 1,
                }
            }
            s = cmd_sub.recv_async() => {
                let Ok(s) = s else { break };
                match decode_sample::<Command>(&s) {
                    Ok(c) if robot_of(&s) == Some(c.robot) && c.validate().is_ok() => {
                        counts.commands += 1;
                        if b.heard.keys().next().is_none_or(|&first| c.step >= first) {
                            b.slot(c.step).cmds[c.robot as usize] = Some(c);
                        }
                    }
                    _ => counts.refused += 1,
                }
            }
            s = plan_sub.recv_async() => {
                let Ok(s) = s else { break };
                match decode_sample::<Plan>(&s) {
                    Ok(p) if robot_of(&s) == Some(p.robot) && p.validate().is_ok() => {
                        counts.plans += 1;
                        if b.heard.keys().next().is_none_or(|&first| p.step >= first) {
                            let (robot, step) = (p.robot as usize, p.step);
                            b.slot(step).plans[robot] = Some(p);
                        }
                    }
                    _ => counts.refused += 1,
                }
            }
            s = grant_sub.recv_async() => {
                let Ok(s) = s else { break };
                match decode_sample::<Grant>(&s) {
                    Ok(g) if robot_of(&s) == Some(g.robot) && g.validate().is_ok() && g.epoch.admits(setup.epoch) => {
                        counts.grants += 1;
                        if b.epoch.is_some_and(|e| g.epoch.restart > e.restart) {
                            b.later(None, EventKind::Fault, format!("a new coordinator grants (epoch {}): the old one is gone", g.epoch));
                        }
                        b.epoch = Some(b.epoch.map_or(g.epoch, |e| if g.epoch.restart > e.restart { g.epoch } else { e }));
                        let slot = b.grants[g.robot as usize].entry(g.step).or_insert_with(|| g.clone());
                        if g.newer_than(slot) {
                            *slot = g;
                        }
                    }
                    _ => counts.refused += 1,
                }
            }
            f = finished_sub.recv_async() => {
                match f.map(|s| crate::transport::decode_finished(&s, &setup)) {
                    Ok(Ok(f)) => { finished = Some(f); break; }
                    Ok(Err(_)) => counts.refused += 1,
                    Err(_) => break,
                }
            }
            () = &mut stop => break,
        }
    }
    // The last commands and plans may still be on their way.
    let linger = tokio::time::sleep(Duration::from_millis(200));
    tokio::pin!(linger);
    loop {
        tokio::select! {
            s = cmd_sub.recv_async() => {
                let Ok(s) = s else { break };
                if let Ok(c) = decode_sample::<Command>(&s)
                    && robot_of(&s) == Some(c.robot)
                    && c.validate().is_ok()
                {
                    b.slot(c.step).cmds[c.robot as usize] = Some(c);
                }
            }
            () = &mut linger => break,
        }
    }
    // A step with no pose heard at all is not a step of the run (a late command's).
    b.heard.retain(|_, h| h.poses.iter().any(Option::is_some));
    b.settle(Some(u64::MAX), &mut on_step);
    for (_, robot, kind, text) in std::mem::take(&mut b.pending) {
        b.rec.note(robot, kind, text);
    }
    if let Some(f) = finished {
        let text = if f.all_arrived {
            format!("every robot at its goal at {:.1} s", f.t_s)
        } else {
            format!(
                "the run ended at {:.1} s with robots short of their goals",
                f.t_s
            )
        };
        b.rec.note(None, EventKind::End, text);
    }
    drop(token);
    bus.close().await;
    Ok(Recorded {
        map: b.map,
        recording: b.rec,
        counts,
    })
}

/// A fault a launcher injected: its sim time, the robot it hit (if one) and what it was.
pub type FaultNote = (f64, Option<u32>, String);

/// What [`run`] heard: the run's map, its recording, and the messages counted.
#[derive(Debug)]
pub struct Recorded {
    pub map: SemanticMap,
    pub recording: Recording,
    pub counts: RecorderCounts,
}
