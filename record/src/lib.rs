//! What a run looked like over time: every control step's poses, plans, commands, claims and
//! robot states, and the events between them (grants, crossings and releases, waits, arrivals,
//! faults, processes gone and back). The in-process closed loop builds a [`Recording`] from its
//! own state; over processes the recorder builds one from what crossed the wire. Both go
//! through [`Recording::push`], which derives the events, so the two read alike. What is made
//! of a recording (the HTML replay here, the MCAP file and the live view in the binary) reads
//! nothing else.

pub mod html;

use std::collections::BTreeMap;

use claimnav_agent::config::{Holding, waiting_for};
use claimnav_map::{AreaId, InterfaceId, SemanticMap, Vec2};
use serde::Serialize;

/// Twenty colours that stay apart from each other and from the map's own (Sasha Trubetskoy's
/// "20 distinct colours", without white and the map's pale tones); past twenty robots the
/// palette repeats, and the robot's number beside its marker tells them apart.
pub const ROBOT_COLOURS: [&str; 20] = [
    "#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4", "#f032e6", "#9a6324",
    "#469990", "#800000", "#000075", "#808000", "#bfef45", "#dcbeff", "#aaffc3", "#ffe119",
    "#fabed4", "#a9a9a9", "#ffd8b1", "#000000",
];

/// The drawing colour of robot `i`.
pub fn robot_colour(i: usize) -> &'static str {
    ROBOT_COLOURS[i % ROBOT_COLOURS.len()]
}

/// Robot `i`'s colour as `[r, g, b]` in `0..=1`.
pub fn robot_rgb(i: usize) -> [f64; 3] {
    let hex = robot_colour(i).trim_start_matches('#');
    let channel = |k: usize| {
        u8::from_str_radix(hex.get(2 * k..2 * k + 2).unwrap_or("0"), 16).unwrap_or(0) as f64 / 255.0
    };
    [channel(0), channel(1), channel(2)]
}

/// What the run was.
#[derive(Debug, Clone, Serialize)]
pub struct Meta {
    /// The map's name and where it was read.
    pub map: String,
    pub map_source: String,
    pub seed: u64,
    pub method: String,
    /// The claimnav revision that ran it.
    pub revision: String,
    /// `in_process` (the closed loop's own state) or `wire` (what crossed the network, as the
    /// recorder heard it).
    pub source: String,
    /// Control period, s: one [`Step`] each.
    pub dt_control_s: f64,
    /// Every other setting worth knowing, as text.
    pub params: BTreeMap<String, String>,
}

/// One robot's task.
#[derive(Debug, Clone, Serialize)]
pub struct RobotInfo {
    pub id: u32,
    /// `[x_m, y_m, heading_rad]`.
    pub start: [f64; 3],
    /// `[x_m, y_m]`.
    pub goal: [f64; 2],
    pub start_area: String,
    pub goal_area: String,
    /// Area ids, in order; `interfaces[t]` joins `route[t]` and `route[t + 1]`.
    pub route: Vec<u32>,
    pub interfaces: Vec<u32>,
    pub colour: String,
}

/// What a robot is doing at a control step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum State {
    Moving,
    /// Stopped or braking at the exit of its last held area for want of a grant of `area`
    /// (the rule of `claimnav_agent::config::waiting_for`).
    Waiting {
        area: u32,
    },
    /// At its goal.
    Done,
    /// Its agent process is gone.
    Gone,
}

/// One robot at one control step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobotStep {
    /// Measured `[x_m, y_m, heading_rad]`.
    pub pose: [f64; 3],
    pub v_mps: f64,
    /// The command for this step, `[v_mps, omega_radps]` (`None`: none heard).
    pub cmd: Option<[f64; 2]>,
    /// The MPC's predicted `[x_m, y_m]`, one control period apart (empty: no plan heard).
    pub plan: Vec<[f64; 2]>,
    /// It holds `route[k..=held_to]`, as `(k, held_to)` (`None`: no claims in this method, or
    /// no grant heard yet).
    pub held: Option<(u32, u32)>,
    pub state: State,
}

/// One control step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Step {
    pub step: u64,
    pub t_s: f64,
    /// Indexed by robot id (`None`: nothing heard of it at this step).
    pub robots: Vec<Option<RobotStep>>,
}

/// What an event is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// A robot was granted more areas.
    Grant,
    /// A robot entered its next area and released the one it left.
    Cross,
    /// A robot began to wait for an area.
    Wait,
    Arrive,
    /// A fault was injected (a process killed, paused or restarted).
    Fault,
    /// An agent process is gone, or back.
    Gone,
    Back,
    /// The run's outcome.
    End,
}

/// Something that happened, at a step's sim time.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Event {
    pub t_s: f64,
    pub step: u64,
    pub robot: Option<u32>,
    pub kind: EventKind,
    pub text: String,
}

/// What a robot held (`route[k..=held_to]`) and was doing, at a step.
type Seen = (Option<(u32, u32)>, State);

/// A whole run, step by step.
#[derive(Debug, Clone, Serialize)]
pub struct Recording {
    pub meta: Meta,
    pub robots: Vec<RobotInfo>,
    pub steps: Vec<Step>,
    pub events: Vec<Event>,
    /// What each robot held and was doing at its newest step, to derive the events of the
    /// next one.
    #[serde(skip)]
    last: Vec<Option<Seen>>,
}

impl Recording {
    pub fn new(meta: Meta, robots: Vec<RobotInfo>) -> Self {
        let last = vec![None; robots.len()];
        Self {
            meta,
            robots,
            steps: Vec::new(),
            events: Vec::new(),
            last,
        }
    }

    /// The areas robot `i` holds, as area ids (empty without claims).
    pub fn held_areas(&self, i: usize, held: Option<(u32, u32)>) -> &[u32] {
        let (Some(info), Some((k, h))) = (self.robots.get(i), held) else {
            return &[];
        };
        let last = info.route.len().saturating_sub(1);
        let h = (h as usize).min(last);
        info.route.get((k as usize).min(h)..=h).unwrap_or(&[])
    }

    /// Who holds each area at `step`: area id → robot ids, in robot order.
    pub fn holders(&self, step: &Step) -> BTreeMap<u32, Vec<u32>> {
        let mut out: BTreeMap<u32, Vec<u32>> = BTreeMap::new();
        for (i, r) in step.robots.iter().enumerate() {
            let Some(r) = r else { continue };
            for &a in self.held_areas(i, r.held) {
                out.entry(a).or_default().push(i as u32);
            }
        }
        out
    }

    /// Appends a control step, and the events that tell it from each robot's previous one.
    pub fn push(&mut self, map: &SemanticMap, step: Step) {
        let name = |a: u32| {
            map.areas
                .get(a as usize)
                .map_or_else(|| format!("area {a}"), |x| x.name.clone())
        };
        let mut events = Vec::new();
        for (i, now) in step.robots.iter().enumerate() {
            let Some(now) = now else { continue };
            let before = self.last.get(i).copied().flatten();
            let (route, goal) = self.robots.get(i).map_or((&[][..], ""), |r| {
                (r.route.as_slice(), r.goal_area.as_str())
            });
            let names = |range: std::ops::Range<usize>| {
                route
                    .get(range)
                    .unwrap_or(&[])
                    .iter()
                    .map(|&a| name(a))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            let mut event = |kind, text: String| {
                events.push(Event {
                    t_s: step.t_s,
                    step: step.step,
                    robot: Some(i as u32),
                    kind,
                    text,
                })
            };
            let (k_before, h_before) = match before.and_then(|b| b.0) {
                Some((k, h)) => (Some(k as usize), Some(h as usize)),
                None => (None, None),
            };
            if let Some((k, h)) = now.held {
                let (k, h) = (k as usize, h as usize);
                let from = h_before.map_or(k, |b| b + 1);
                if h >= from {
                    event(
                        EventKind::Grant,
                        format!("robot {i} granted {}", names(from..h + 1)),
                    );
                }
                if let Some(kb) = k_before.filter(|&kb| k > kb) {
                    event(
                        EventKind::Cross,
                        format!(
                            "robot {i} entered {} and released {}",
                            names(k..k + 1),
                            names(kb..k)
                        ),
                    );
                }
            }
            let was = before.map(|b| b.1);
            if was != Some(now.state) {
                match now.state {
                    State::Waiting { area } => event(
                        EventKind::Wait,
                        format!("robot {i} waits for {}", name(area)),
                    ),
                    State::Done => event(
                        EventKind::Arrive,
                        format!("robot {i} arrived at {goal} ({:.1} s)", step.t_s),
                    ),
                    State::Gone => event(EventKind::Gone, format!("robot {i}: agent gone")),
                    State::Moving if was == Some(State::Gone) => {
                        event(EventKind::Back, format!("robot {i}: agent back"))
                    }
                    State::Moving => {}
                }
            }
        }
        for (slot, now) in self.last.iter_mut().zip(&step.robots) {
            if let Some(now) = now {
                *slot = Some((now.held, now.state));
            }
        }
        self.events.extend(events);
        self.steps.push(step);
    }

    /// Records an event from outside the robots' steps (a fault, the outcome), at the newest
    /// step's time.
    pub fn note(&mut self, robot: Option<u32>, kind: EventKind, text: String) {
        let (t_s, step) = self.steps.last().map_or((0.0, 0), |s| (s.t_s, s.step));
        self.note_at(t_s, step, robot, kind, text);
    }

    /// Records an event at a given sim time and step (at or after the events recorded so far:
    /// events stay in time order).
    pub fn note_at(
        &mut self,
        t_s: f64,
        step: u64,
        robot: Option<u32>,
        kind: EventKind,
        text: String,
    ) {
        let t_s = self.events.last().map_or(t_s, |e| t_s.max(e.t_s));
        self.events.push(Event {
            t_s,
            step,
            robot,
            kind,
            text,
        });
    }

    /// Each robot's first and last recorded pose.
    pub fn first_and_last_pose(&self, i: usize) -> Option<([f64; 3], [f64; 3])> {
        let mut poses = self
            .steps
            .iter()
            .filter_map(|s| s.robots.get(i)?.as_ref().map(|r| r.pose));
        let first = poses.next()?;
        Some((first, poses.next_back().unwrap_or(first)))
    }
}

/// What a robot is doing: at its goal, waiting for its next area (the waiting rule on what it
/// holds), or moving.
#[allow(clippy::too_many_arguments)]
pub fn state_of(
    map: &SemanticMap,
    info: &RobotInfo,
    held: Option<(u32, u32)>,
    pose: [f64; 3],
    v_mps: f64,
    v_max_mps: f64,
    done: bool,
) -> State {
    if done {
        return State::Done;
    }
    let Some((k, h)) = held else {
        return State::Moving;
    };
    let route: Vec<AreaId> = info.route.iter().map(|&a| AreaId(a)).collect();
    let interfaces: Vec<InterfaceId> = info.interfaces.iter().map(|&t| InterfaceId(t)).collect();
    let last = route.len().saturating_sub(1);
    let held_to = (h as usize).min(last);
    let holding = Holding {
        route: &route,
        interfaces: &interfaces,
        k: (k as usize).min(held_to),
        held_to,
    };
    match waiting_for(map, holding, Vec2::new(pose[0], pose[1]), v_mps, v_max_mps) {
        Some(a) => State::Waiting { area: a.0 },
        None => State::Moving,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    pub(crate) const CORRIDOR_MAP: &str = r#"
name = "corridor"
[[area]]
id = "A"
polygon = [[0, 0], [2, 0], [2, 1], [0, 1]]
station = true
[[area]]
id = "B"
polygon = [[2, 0], [4, 0], [4, 1], [2, 1]]
[[area]]
id = "C"
polygon = [[4, 0], [6, 0], [6, 1], [4, 1]]
station = true
[[interface]]
id = "AB"
areas = ["A", "B"]
segment = [[2, 0], [2, 1]]
[[interface]]
id = "BC"
areas = ["B", "C"]
segment = [[4, 0], [4, 1]]
"#;

    pub(crate) fn meta() -> Meta {
        Meta {
            map: "corridor".into(),
            map_source: "corridor.toml".into(),
            seed: 1,
            method: "claim".into(),
            revision: "test".into(),
            source: "in_process".into(),
            dt_control_s: 0.1,
            params: BTreeMap::new(),
        }
    }

    pub(crate) fn robot() -> RobotInfo {
        RobotInfo {
            id: 0,
            start: [1.0, 0.5, 0.0],
            goal: [5.0, 0.5],
            start_area: "A".into(),
            goal_area: "C".into(),
            route: vec![0, 1, 2],
            interfaces: vec![0, 1],
            colour: robot_colour(0).into(),
        }
    }

    fn at(step: u64, x: f64, v: f64, held: (u32, u32), state: State) -> Step {
        Step {
            step,
            t_s: step as f64 * 0.1,
            robots: vec![Some(RobotStep {
                pose: [x, 0.5, 0.0],
                v_mps: v,
                cmd: Some([v, 0.0]),
                plan: vec![],
                held: Some(held),
                state,
            })],
        }
    }

    /// A robot that waits at the end of A, is granted B and C, crosses and arrives yields the
    /// events in that order, each naming its areas; the waiting rule sees the wait.
    #[test]
    fn events_follow_what_changed_between_steps() {
        let map = SemanticMap::from_toml_str(CORRIDOR_MAP, "corridor.toml").unwrap();
        let info = robot();
        let mut rec = Recording::new(meta(), vec![info.clone()]);
        let waiting = state_of(&map, &info, Some((0, 0)), [1.7, 0.5, 0.0], 0.0, 0.5, false);
        assert_eq!(waiting, State::Waiting { area: 1 });
        let moving = state_of(&map, &info, Some((0, 0)), [0.5, 0.5, 0.0], 0.5, 0.5, false);
        assert_eq!(moving, State::Moving);
        rec.push(&map, at(0, 1.7, 0.0, (0, 0), waiting));
        rec.push(&map, at(1, 1.7, 0.0, (0, 2), State::Moving));
        rec.push(&map, at(2, 2.6, 0.5, (1, 2), State::Moving));
        rec.push(&map, at(3, 5.0, 0.0, (2, 2), State::Done));
        let kinds: Vec<(EventKind, &str)> = rec
            .events
            .iter()
            .map(|e| (e.kind, e.text.as_str()))
            .collect();
        assert_eq!(
            kinds,
            [
                (EventKind::Grant, "robot 0 granted A"),
                (EventKind::Wait, "robot 0 waits for B"),
                (EventKind::Grant, "robot 0 granted B, C"),
                (EventKind::Cross, "robot 0 entered B and released A"),
                (EventKind::Cross, "robot 0 entered C and released B"),
                (EventKind::Arrive, "robot 0 arrived at C (0.3 s)"),
            ]
        );
        assert_eq!(
            rec.holders(&rec.steps[1])
                .keys()
                .copied()
                .collect::<Vec<_>>(),
            [0, 1, 2]
        );
        assert_eq!(rec.first_and_last_pose(0).unwrap().1, [5.0, 0.5, 0.0]);
        // A grant naming areas past the route's end is clamped, never a panic.
        assert_eq!(rec.held_areas(0, Some((7, 9))), &[2]);
    }
}
