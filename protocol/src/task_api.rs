//! The task API: how an outside system (a warehouse management system, an operator's script)
//! gives a running lifelong fleet its work and follows it. JSON, not postcard, so that any
//! language with a plain Zenoh client can use it; the schema is in `docs/task-api.md`.
//!
//! | key | how | payload |
//! |---|---|---|
//! | `claimnav/<fleet>/task/submit` | query (payload: a [`TaskRequest`]) | reply: a [`TaskReply`] |
//! | `claimnav/<fleet>/task/list` | query | reply: a JSON array of [`TaskEntry`] |
//! | `claimnav/<fleet>/task/status/<id>` | subscription | [`TaskStatus`], on every change |
//!
//! The state words are VDA 5050's order states where they fit: `queued`, `assigned`,
//! `active`, `done`, `failed`.

use serde::{Deserialize, Serialize};

/// Most stations one task may list.
pub const TASK_MAX_STATIONS: usize = 256;
/// Longest dwell a task may ask, s (a day).
pub const TASK_MAX_DWELL_S: f64 = 86_400.0;

/// A task to submit: visit `stations` (area names of the map) in order, staying `dwell_s` at
/// each. Unknown fields are refused (a misspelt field must not be silently dropped).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskRequest {
    pub stations: Vec<String>,
    #[serde(default)]
    pub dwell_s: f64,
    /// Only this robot may do it (the task waits for it).
    #[serde(default)]
    pub robot: Option<u32>,
    /// Higher first; ties in order of submission.
    #[serde(default)]
    pub priority: i32,
    /// Not assigned before this sim time, s.
    #[serde(default)]
    pub earliest_s: f64,
    /// Repeat the stations as a loop until the run ends (every lap counts as a task done).
    #[serde(default)]
    pub patrol: bool,
}

impl TaskRequest {
    /// The request in `bytes` (JSON), checked: at least one and at most
    /// [`TASK_MAX_STATIONS`] stations, a finite dwell in `0..=`[`TASK_MAX_DWELL_S`], a finite
    /// earliest start ≥ 0. Stations are checked against the map by the coordinator.
    pub fn parse(bytes: &[u8]) -> Result<Self, String> {
        let r: Self =
            serde_json::from_slice(bytes).map_err(|e| format!("not a task request: {e}"))?;
        r.validate()?;
        Ok(r)
    }

    pub fn validate(&self) -> Result<(), String> {
        if self.stations.is_empty() || self.stations.len() > TASK_MAX_STATIONS {
            return Err(format!(
                "{} stations: a task has 1 to {TASK_MAX_STATIONS}",
                self.stations.len()
            ));
        }
        if !(self.dwell_s.is_finite() && (0.0..=TASK_MAX_DWELL_S).contains(&self.dwell_s)) {
            return Err(format!(
                "dwell_s {}: a finite time from 0 to {TASK_MAX_DWELL_S} s",
                self.dwell_s
            ));
        }
        if !(self.earliest_s.is_finite() && self.earliest_s >= 0.0) {
            return Err(format!("earliest_s {}: a finite time ≥ 0", self.earliest_s));
        }
        Ok(())
    }
}

/// The answer to a submission.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "result", rename_all = "snake_case")]
pub enum TaskReply {
    /// Queued under this id; follow it on `task/status/<task_id>`.
    Accepted { task_id: u64 },
    /// Not queued: `reason` is a word to branch on (`bad_request`, `unknown_station`,
    /// `no_wait`, `closed`, `unknown_robot`, `unreachable`, `not_lifelong`, …), `message`
    /// says it for a person.
    Rejected { reason: String, message: String },
}

/// A task's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskStateWord {
    Queued,
    Assigned,
    Active,
    Done,
    Failed,
}

/// One change of a task's state, published on `task/status/<task_id>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskStatus {
    pub task_id: u64,
    pub state: TaskStateWord,
    pub robot: Option<u32>,
    /// Sim time of the change, s.
    pub t_s: f64,
    /// A patrol's lap just completed (its state says `done` while the patrol goes on).
    pub lap: Option<u32>,
    /// Done: from submission (a patrol's lap: from the lap's start), s.
    pub latency_s: Option<f64>,
    /// Failed: why.
    pub failure: Option<String>,
}

/// A task as `task/list` shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskEntry {
    pub task_id: u64,
    pub state: TaskStateWord,
    pub stations: Vec<String>,
    /// The robot asked for (`None`: any).
    pub robot_asked: Option<u32>,
    /// The robot doing or done it.
    pub robot: Option<u32>,
    pub patrol: bool,
    pub submitted_s: f64,
    pub assigned_s: Option<f64>,
    pub done_s: Option<f64>,
    pub laps: u32,
    pub failure: Option<String>,
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A request in the documented shape parses with its defaults; a misspelt field, no
    /// station, a negative or non-finite dwell are refused with what is wrong.
    #[test]
    fn requests_parse_with_defaults_and_bad_ones_say_why() {
        let r = TaskRequest::parse(br#"{"stations": ["S3"], "robot": 2}"#).unwrap();
        assert_eq!(r.stations, ["S3"]);
        assert_eq!((r.robot, r.dwell_s, r.patrol), (Some(2), 0.0, false));
        let e = TaskRequest::parse(br#"{"stations": ["S3"], "dwel_s": 2}"#).unwrap_err();
        assert!(e.contains("dwel_s"), "{e}");
        let e = TaskRequest::parse(br#"{"stations": []}"#).unwrap_err();
        assert!(e.contains("0 stations"), "{e}");
        let e = TaskRequest::parse(br#"{"stations": ["A"], "dwell_s": -1}"#).unwrap_err();
        assert!(e.contains("dwell_s -1"), "{e}");
        assert!(TaskRequest::parse(b"\xff\x00").is_err());
        let reply = serde_json::to_string(&TaskReply::Accepted { task_id: 4 }).unwrap();
        assert_eq!(reply, r#"{"result":"accepted","task_id":4}"#);
    }
}
