//! The key space: every Zenoh key expression claimnav uses is built and parsed here.
//!
//! | key | payload | from → to |
//! |---|---|---|
//! | `claimnav/<fleet>/setup` | [`Setup`](crate::msg::Setup) (queryable) | coordinator → all |
//! | `claimnav/<fleet>/hello/<role>[/<id>]` | [`Hello`](crate::msg::Hello) | all → sim |
//! | `claimnav/<fleet>/robot/<id>/pose` | [`Pose`](crate::msg::Pose) | sim → agent |
//! | `claimnav/<fleet>/robot/<id>/cmd` | [`Command`](crate::msg::Command) | agent → sim |
//! | `claimnav/<fleet>/robot/<id>/progress` | [`Progress`](crate::msg::Progress) | agent → coordinator |
//! | `claimnav/<fleet>/robot/<id>/grant` | [`Grant`](crate::msg::Grant) | coordinator → agent |
//! | `claimnav/<fleet>/robot/<id>/plan` | [`Plan`](crate::msg::Plan) | agent → the recorder, anyone watching |
//! | `claimnav/<fleet>/robot/<id>/route` | [`Route`](crate::msg::Route) | coordinator → agent, monitor (lifelong runs) |
//! | `claimnav/<fleet>/robot/<id>/report` | [`AgentReport`](crate::msg::AgentReport) | agent → sim |
//! | `claimnav/<fleet>/finished` | [`Finished`](crate::msg::Finished) | sim → all |
//! | `claimnav/<fleet>/report/coordinator` | [`CoordinatorReport`](crate::msg::CoordinatorReport) | coordinator → sim |
//! | `claimnav/<fleet>/alive/<role>[/<id>]` | liveliness token | each process |
//! | `claimnav/<fleet>/task/submit`, `…/task/list` | JSON (queryables, [`task_api`](crate::task_api)) | outside systems → coordinator |
//! | `claimnav/<fleet>/task/status/<id>` | JSON [`TaskStatus`](crate::task_api::TaskStatus) | coordinator → outside systems |
//!
//! `<fleet>` names one run or deployment (letters, digits, `-`, `_`), so fleets sharing a
//! network do not hear each other.

use crate::msg::Role;

/// A fleet name that cannot be a key chunk.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("fleet name {0:?}: use 1–64 letters, digits, '-' or '_'")]
pub struct BadFleet(pub String);

/// What a robot key carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobotTopic {
    Pose,
    Cmd,
    Progress,
    Grant,
    Plan,
    Route,
    Report,
}

impl RobotTopic {
    fn chunk(self) -> &'static str {
        match self {
            Self::Pose => "pose",
            Self::Cmd => "cmd",
            Self::Progress => "progress",
            Self::Grant => "grant",
            Self::Plan => "plan",
            Self::Route => "route",
            Self::Report => "report",
        }
    }

    fn parse(chunk: &str) -> Option<Self> {
        Some(match chunk {
            "pose" => Self::Pose,
            "cmd" => Self::Cmd,
            "progress" => Self::Progress,
            "grant" => Self::Grant,
            "plan" => Self::Plan,
            "route" => Self::Route,
            "report" => Self::Report,
            _ => return None,
        })
    }
}

fn role_chunk(role: Role) -> &'static str {
    match role {
        Role::Coordinator => "coordinator",
        Role::Agent => "agent",
        Role::Sim => "sim",
        Role::Recorder => "recorder",
    }
}

/// The keys of one fleet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    prefix: String,
}

impl Keys {
    pub fn new(fleet: &str) -> Result<Self, BadFleet> {
        let ok = !fleet.is_empty()
            && fleet.len() <= 64
            && fleet
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !ok {
            return Err(BadFleet(fleet.to_owned()));
        }
        Ok(Self {
            prefix: format!("claimnav/{fleet}"),
        })
    }

    /// Every key of the fleet.
    pub fn all(&self) -> String {
        format!("{}/**", self.prefix)
    }

    pub fn setup(&self) -> String {
        format!("{}/setup", self.prefix)
    }

    pub fn hello(&self, role: Role, robot: Option<u32>) -> String {
        match robot {
            Some(id) => format!("{}/hello/{}/{id}", self.prefix, role_chunk(role)),
            None => format!("{}/hello/{}", self.prefix, role_chunk(role)),
        }
    }

    /// Every hello.
    pub fn hello_all(&self) -> String {
        format!("{}/hello/**", self.prefix)
    }

    pub fn robot(&self, robot: u32, topic: RobotTopic) -> String {
        format!("{}/robot/{robot}/{}", self.prefix, topic.chunk())
    }

    /// One topic of every robot.
    pub fn robot_all(&self, topic: RobotTopic) -> String {
        format!("{}/robot/*/{}", self.prefix, topic.chunk())
    }

    /// The robot id and topic of a robot key of this fleet.
    pub fn parse_robot(&self, key: &str) -> Option<(u32, RobotTopic)> {
        let rest = key.strip_prefix(&self.prefix)?.strip_prefix("/robot/")?;
        let (id, topic) = rest.split_once('/')?;
        Some((id.parse().ok()?, RobotTopic::parse(topic)?))
    }

    /// The task API's submission queryable.
    pub fn task_submit(&self) -> String {
        format!("{}/task/submit", self.prefix)
    }

    /// The task API's list queryable.
    pub fn task_list(&self) -> String {
        format!("{}/task/list", self.prefix)
    }

    /// Where a task's status changes are published.
    pub fn task_status(&self, task: u64) -> String {
        format!("{}/task/status/{task}", self.prefix)
    }

    /// Every task's status changes.
    pub fn task_status_all(&self) -> String {
        format!("{}/task/status/*", self.prefix)
    }

    pub fn finished(&self) -> String {
        format!("{}/finished", self.prefix)
    }

    pub fn coordinator_report(&self) -> String {
        format!("{}/report/coordinator", self.prefix)
    }

    pub fn alive(&self, role: Role, robot: Option<u32>) -> String {
        match robot {
            Some(id) => format!("{}/alive/{}/{id}", self.prefix, role_chunk(role)),
            None => format!("{}/alive/{}", self.prefix, role_chunk(role)),
        }
    }

    /// Every agent's liveliness token.
    pub fn alive_agents(&self) -> String {
        format!("{}/alive/agent/*", self.prefix)
    }

    /// The robot id of an agent's liveliness key of this fleet.
    pub fn parse_alive_agent(&self, key: &str) -> Option<u32> {
        key.strip_prefix(&self.prefix)?
            .strip_prefix("/alive/agent/")?
            .parse()
            .ok()
    }

    /// Every recorder's liveliness token.
    pub fn alive_recorders(&self) -> String {
        format!("{}/alive/recorder/**", self.prefix)
    }

    pub fn alive_all(&self) -> String {
        format!("{}/alive/**", self.prefix)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn keys_round_trip_and_bad_fleets_are_refused() {
        let k = Keys::new("run-7").unwrap();
        assert_eq!(
            k.robot(3, RobotTopic::Grant),
            "claimnav/run-7/robot/3/grant"
        );
        assert_eq!(
            k.parse_robot(&k.robot(12, RobotTopic::Cmd)),
            Some((12, RobotTopic::Cmd))
        );
        assert_eq!(k.parse_robot("claimnav/other/robot/1/cmd"), None);
        assert_eq!(k.parse_robot("claimnav/run-7/robot/x/cmd"), None);
        assert_eq!(k.parse_robot("claimnav/run-7/robot/1/nope"), None);
        assert_eq!(k.robot_all(RobotTopic::Pose), "claimnav/run-7/robot/*/pose");
        assert_eq!(
            k.parse_robot("claimnav/run-7/robot/4/plan"),
            Some((4, RobotTopic::Plan))
        );
        assert_eq!(
            k.hello(Role::Agent, Some(2)),
            "claimnav/run-7/hello/agent/2"
        );
        for bad in ["", "a/b", "a*", "x y", &"z".repeat(65)] {
            assert!(Keys::new(bad).is_err(), "{bad:?}");
        }
    }
}
