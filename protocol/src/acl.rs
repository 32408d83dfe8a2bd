//! Who may say what on a secure fleet (`--secure`): the identities of the fleet's certificates
//! and the Zenoh access-control rules every process enforces on what it receives.
//!
//! Every link of a secure fleet is mutual TLS with certificates from the fleet's CA; a peer's
//! identity is its certificate's common name ([`Identity::common_name`]). Each process enforces
//! the same rules on what reaches it (peer mode: peers talk directly, so each is its own
//! gate), with `deny` as the default:
//!
//! | sender | may put | may answer queries on | liveliness token |
//! |---|---|---|---|
//! | `coordinator` | grants, routes, its report, task status, its hello | setup, task API | `alive/coordinator` |
//! | `sim` | poses, `finished`, its hello | — | `alive/sim` |
//! | `agent-<i>` | robot `i`'s commands, progress, plans and report, its hello | — | `alive/agent/<i>` |
//! | `observer` (monitor, recorder, viewer) | its hello | — | `alive/recorder/…` |
//! | `operator` (task client) | — | — | — |
//!
//! Anyone of the fleet may subscribe and query; only the operator and the coordinator may
//! query the task API; only the coordinator may declare a queryable (so no query ever reaches
//! an impostor's). What a process sends is not restricted (the receiver decides).

use crate::keys::{Keys, RobotTopic};
use crate::msg::Role;
use serde_json::{Value, json};

/// Who a certificate of the fleet speaks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Identity {
    Coordinator,
    Sim,
    Agent(u32),
    /// The safety monitor, a recorder, a viewer: it hears everything and says nothing.
    Observer,
    /// An outside system using the task API.
    Operator,
}

impl Identity {
    /// The certificate's common name (also its file name in the fleet's certificate directory).
    pub fn common_name(self) -> String {
        match self {
            Self::Coordinator => "coordinator".to_owned(),
            Self::Sim => "sim".to_owned(),
            Self::Agent(i) => format!("agent-{i}"),
            Self::Observer => "observer".to_owned(),
            Self::Operator => "operator".to_owned(),
        }
    }

    /// The identity of a common name (`None`: not one of a fleet's).
    pub fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "coordinator" => Self::Coordinator,
            "sim" => Self::Sim,
            "observer" => Self::Observer,
            "operator" => Self::Operator,
            _ => {
                let id = name.strip_prefix("agent-")?;
                // No sign, no leading zero: one name per robot.
                if id.is_empty() || id.starts_with('+') || (id.len() > 1 && id.starts_with('0')) {
                    return None;
                }
                Self::Agent(id.parse().ok()?)
            }
        })
    }

    /// Every identity of a fleet of `robots` robots.
    pub fn all(robots: u32) -> Vec<Self> {
        let mut v = vec![Self::Coordinator, Self::Sim, Self::Observer, Self::Operator];
        v.extend((0..robots).map(Self::Agent));
        v
    }
}

/// What one identity may put, answer and declare.
struct Grants {
    put: Vec<String>,
    reply: Vec<String>,
    query: Vec<String>,
    queryable: Vec<String>,
    token: Vec<String>,
}

fn grants_of(keys: &Keys, who: Identity) -> Grants {
    let none = Vec::new;
    let everyone_queries = vec![keys.setup()];
    let task_api = vec![keys.task_submit(), keys.task_list()];
    match who {
        Identity::Coordinator => Grants {
            put: vec![
                keys.robot_all(RobotTopic::Grant),
                keys.robot_all(RobotTopic::Route),
                keys.coordinator_report(),
                keys.task_status_all(),
                keys.hello(Role::Coordinator, None),
            ],
            reply: [vec![keys.setup()], task_api.clone()].concat(),
            query: [everyone_queries, task_api.clone()].concat(),
            queryable: [vec![keys.setup()], task_api].concat(),
            token: vec![keys.alive(Role::Coordinator, None)],
        },
        Identity::Sim => Grants {
            put: vec![
                keys.robot_all(RobotTopic::Pose),
                keys.finished(),
                keys.hello(Role::Sim, None),
            ],
            reply: none(),
            query: everyone_queries,
            queryable: none(),
            token: vec![keys.alive(Role::Sim, None)],
        },
        Identity::Agent(i) => Grants {
            put: vec![
                keys.robot(i, RobotTopic::Cmd),
                keys.robot(i, RobotTopic::Progress),
                keys.robot(i, RobotTopic::Plan),
                keys.robot(i, RobotTopic::Report),
                keys.hello(Role::Agent, Some(i)),
            ],
            reply: none(),
            query: everyone_queries,
            queryable: none(),
            token: vec![keys.alive(Role::Agent, Some(i))],
        },
        Identity::Observer => Grants {
            put: vec![keys.hello(Role::Recorder, None)],
            reply: none(),
            query: [everyone_queries, vec![keys.task_list()]].concat(),
            queryable: none(),
            token: vec![keys.alive_recorders()],
        },
        Identity::Operator => Grants {
            put: none(),
            reply: none(),
            query: [everyone_queries, task_api].concat(),
            queryable: none(),
            token: none(),
        },
    }
}

/// The `access_control` section of a Zenoh configuration (JSON) for a secure fleet of
/// `robots` robots: what every process of the fleet enforces on what it receives.
pub fn access_control(keys: &Keys, robots: u32) -> Value {
    let everything = keys.all();
    let mut rules = vec![
        // What a process sends is the receiver's to judge.
        json!({
            "id": "send",
            "messages": ["put", "delete", "declare_subscriber", "query", "declare_queryable",
                         "reply", "liveliness_token", "declare_liveliness_subscriber",
                         "liveliness_query"],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": [everything],
        }),
        // Anyone of the fleet may listen.
        json!({
            "id": "listen",
            "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [everything],
        }),
    ];
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for who in Identity::all(robots) {
        let name = who.common_name();
        let g = grants_of(keys, who);
        let mut mine = vec!["send".to_owned(), "listen".to_owned()];
        for (what, messages, key_exprs) in [
            ("put", vec!["put"], g.put),
            ("reply", vec!["reply"], g.reply),
            ("query", vec!["query"], g.query),
            ("queryable", vec!["declare_queryable"], g.queryable),
            ("token", vec!["liveliness_token"], g.token),
        ] {
            if key_exprs.is_empty() {
                continue;
            }
            let id = format!("{name}-{what}");
            rules.push(json!({
                "id": id,
                "messages": messages,
                "flows": ["ingress"],
                "permission": "allow",
                "key_exprs": key_exprs,
            }));
            mine.push(id);
        }
        subjects.push(json!({ "id": name, "cert_common_names": [name] }));
        policies.push(json!({ "rules": mine, "subjects": [name] }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn identities_round_trip_and_odd_names_are_none() {
        for who in Identity::all(12) {
            assert_eq!(Identity::parse(&who.common_name()), Some(who));
        }
        for bad in [
            "agent-",
            "agent-01",
            "agent-+1",
            "agent-x",
            "Coordinator",
            "robot-2",
        ] {
            assert_eq!(Identity::parse(bad), None, "{bad}");
        }
    }

    /// Robot 2's certificate may put robot 2's commands, and nothing of robot 3 nor any grant.
    #[test]
    fn an_agent_may_speak_only_for_its_robot() {
        let keys = Keys::new("f").unwrap();
        let acl = access_control(&keys, 4);
        let rule = |id: &str| {
            acl["rules"]
                .as_array()
                .unwrap()
                .iter()
                .find(|r| r["id"] == id)
                .unwrap()
                .clone()
        };
        let puts = rule("agent-2-put");
        let puts: Vec<&str> = puts["key_exprs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|k| k.as_str().unwrap())
            .collect();
        assert!(puts.contains(&"claimnav/f/robot/2/cmd"));
        assert!(
            !puts
                .iter()
                .any(|k| k.contains("/3/") || k.contains("grant"))
        );
        assert_eq!(acl["default_permission"], "deny");
        assert_eq!(acl["subjects"].as_array().unwrap().len(), 8);
        assert!(
            rule("coordinator-put")["key_exprs"]
                .as_array()
                .unwrap()
                .iter()
                .any(|k| k == "claimnav/f/robot/*/grant")
        );
    }
}
