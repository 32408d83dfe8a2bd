//! Fuzzing at scale, without a nightly toolchain: seeded random and mutated inputs for
//! - `decode`: every message type of the wire protocol (random bytes, and valid encodings with
//!   bytes flipped, cut or appended), and
//! - `map`: the map loader (the scenario files with random edits: bytes flipped, lines
//!   dropped or repeated, numbers replaced), and
//! - `fields`: structure-aware: valid encodings of every message type with out-of-range
//!   values (NaN, infinities, ids and indices past the fleet, the map and the route, steps
//!   far from the receiver's), decoded and validated, and the grants, routes and poses among
//!   them fed to a robot's agent on S2: a message refused changes none of its state.
//!
//! A panic is the failure (the process aborts with its message); otherwise it prints how many
//! inputs ran and how many were accepted. Usage:
//! `cargo run --release -p claimnav-runtime --example fuzz -- decode|map|fields INPUTS [SEED]`

use claimnav_map::SemanticMap;
use claimnav_protocol::codec::{decode, encode};
use claimnav_protocol::msg::*;
use claimnav_protocol::ros;

fn samples() -> Vec<Vec<u8>> {
    let grant = Grant {
        epoch: Epoch { run: 7, restart: 1 },
        seq: 3,
        step: 11,
        robot: 2,
        k: 1,
        held_to: 4,
        progress_seen: 9,
        leader: Some(Leader {
            robot: 3,
            heard: Some((10, [1.0, 2.0])),
        }),
        co_holders: vec![Leader {
            robot: 1,
            heard: None,
        }],
        route_version: 1,
        decision: 1,
    };
    vec![
        encode(&grant),
        encode(&Pose {
            step: 4,
            t_s: 0.8,
            robot: 1,
            x_m: 1.5,
            y_m: -2.0,
            heading_rad: 0.3,
            v_mps: 0.2,
        }),
        encode(&Progress {
            step: 4,
            robot: 1,
            seq: 8,
            k: 2,
            held_to: 3,
            arrived: false,
            at_m: [1.5, -2.0],
            v_mps: 0.2,
            route_version: 1,
            epoch: Epoch { run: 7, restart: 1 },
        }),
        encode(&Route {
            epoch: Epoch { run: 7, restart: 1 },
            robot: 1,
            version: 2,
            route: vec![0, 1, 2],
            interfaces: vec![0, 1],
            k: 0,
            goal: [5.0, 0.5],
        }),
        encode(&Command {
            step: 4,
            robot: 1,
            v_mps: 0.4,
            omega_radps: -0.2,
            arrived: false,
            outcome: SolveOutcome::Solved,
            mpc_ms: 0.9,
            total_ms: 1.1,
        }),
        encode(&Hello {
            version: claimnav_protocol::PROTOCOL_VERSION,
            role: Role::Agent,
            robot: Some(3),
        }),
        encode(&Finished {
            step: 9,
            t_s: 1.8,
            all_arrived: true,
        }),
        encode(&Plan {
            robot: 1,
            step: 4,
            t_s: 0.8,
            pose: [1.5, -2.0, 0.3],
            v_mps: 0.2,
            predicted: vec![[1.6, -2.0], [1.7, -2.0]],
        }),
        // ROS 2 payloads (`--ros`): CDR after its encapsulation header.
        ros::encode(&ros::Twist::planar(0.4, -0.2)),
        ros::encode(&ros::Odometry {
            header: ros::Header {
                stamp: ros::Time::from_s(3.5),
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            ..Default::default()
        }),
        ros::encode(&ros::PoseWithCovarianceStamped {
            header: ros::Header {
                stamp: ros::Time::from_s(3.5),
                frame_id: "map".into(),
            },
            ..Default::default()
        }),
        ros::Attachment {
            sequence_number: 3,
            source_timestamp_ns: 1,
            source_gid: [7; 16],
        }
        .to_bytes()
        .to_vec(),
    ]
}

/// Tries every message type on `bytes`; returns how many accepted it.
fn decode_all(bytes: &[u8]) -> usize {
    [
        decode::<Grant>(bytes).is_ok_and(|g| g.validate().is_ok()),
        decode::<Pose>(bytes).is_ok(),
        decode::<Progress>(bytes).is_ok(),
        decode::<Command>(bytes).is_ok(),
        decode::<Hello>(bytes).is_ok(),
        decode::<Finished>(bytes).is_ok(),
        decode::<Plan>(bytes).is_ok_and(|p| p.validate().is_ok()),
        decode::<Route>(bytes).is_ok_and(|r| r.validate(64, 64).is_ok()),
        claimnav_protocol::task_api::TaskRequest::parse(bytes).is_ok(),
        decode::<Setup>(bytes).is_ok(),
        decode::<AgentReport>(bytes).is_ok(),
        decode::<CoordinatorReport>(bytes).is_ok(),
        ros::decode::<ros::Twist>(bytes).is_ok_and(|t| t.validate().is_ok()),
        ros::decode::<ros::Odometry>(bytes)
            .is_ok_and(|o| ros::MapFrame::default().odometry(&o, "odom").is_ok()),
        ros::decode::<ros::PoseWithCovarianceStamped>(bytes).is_ok_and(|p| {
            ros::MapFrame::default()
                .planar(&p.header, &p.pose.pose, "map")
                .is_ok()
        }),
        ros::Attachment::from_bytes(bytes).is_ok(),
    ]
    .iter()
    .filter(|ok| **ok)
    .count()
}

fn mutate(rng: &mut fastrand::Rng, base: &[u8]) -> Vec<u8> {
    let mut b = base.to_vec();
    for _ in 0..rng.usize(1..4) {
        match rng.u8(0..4) {
            0 if !b.is_empty() => {
                let i = rng.usize(..b.len());
                b[i] = rng.u8(..);
            }
            1 if !b.is_empty() => b.truncate(rng.usize(..b.len())),
            2 => b.extend((0..rng.usize(1..8)).map(|_| rng.u8(..))),
            _ => {
                let i = rng.usize(..=b.len());
                b.insert(i, rng.u8(..));
            }
        }
    }
    b
}

fn mutate_text(rng: &mut fastrand::Rng, base: &str) -> String {
    let mut lines: Vec<String> = base.lines().map(str::to_owned).collect();
    for _ in 0..rng.usize(1..4) {
        if lines.is_empty() {
            break;
        }
        let i = rng.usize(..lines.len());
        match rng.u8(0..5) {
            0 => {
                lines.remove(i);
            }
            1 => {
                let l = lines[i].clone();
                lines.insert(i, l);
            }
            2 => {
                // A number replaced by another, possibly absurd.
                let l = &lines[i];
                if let Some(pos) = l.find(|c: char| c.is_ascii_digit()) {
                    let repl = ["-1", "0", "1e309", "nan", "99999", "0.0001", "\"x\""];
                    lines[i] = format!("{}{}", &l[..pos], repl[rng.usize(..repl.len())]);
                }
            }
            3 => {
                let mut b = lines[i].clone().into_bytes();
                if !b.is_empty() {
                    let j = rng.usize(..b.len());
                    b[j] = rng.u8(32..127);
                }
                lines[i] = String::from_utf8_lossy(&b).into_owned();
            }
            _ => {
                let j = rng.usize(..lines.len());
                lines.swap(i, j);
            }
        }
    }
    lines.join("\n")
}

/// Values where validators break: the edges of each type and of the run's ranges.
struct Pick<'a> {
    rng: &'a mut fastrand::Rng,
}

impl Pick<'_> {
    fn f(&mut self) -> f64 {
        const ODD: [f64; 10] = [
            0.0,
            -0.0,
            -1.0,
            1e9,
            -1e9,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MIN_POSITIVE,
            f64::MAX,
        ];
        if self.rng.bool() {
            ODD[self.rng.usize(..ODD.len())]
        } else {
            self.rng.f64() * 20.0 - 2.0
        }
    }
    /// An id or index near `n` (the count it must stay below), or far past it.
    fn u(&mut self, n: u32) -> u32 {
        match self.rng.u8(0..6) {
            0 => u32::MAX,
            1 => n,
            2 => n.saturating_sub(1),
            3 => 4096,
            _ => self.rng.u32(0..n.max(1) + 2),
        }
    }
    fn step(&mut self, now: u64) -> u64 {
        match self.rng.u8(0..5) {
            0 => u64::MAX,
            1 => now + self.rng.u64(0..3),
            2 => now.saturating_sub(self.rng.u64(0..3)),
            3 => self.rng.u64(..),
            _ => now,
        }
    }
    fn epoch(&mut self, ours: Epoch) -> Epoch {
        match self.rng.u8(0..4) {
            0 => Epoch {
                run: self.rng.u128(..),
                restart: self.rng.u32(..),
            },
            1 => Epoch {
                restart: ours.restart + self.rng.u32(0..3),
                ..ours
            },
            _ => ours,
        }
    }
    fn pair(&mut self) -> [f64; 2] {
        [self.f(), self.f()]
    }
}

/// One structure-aware input of a message type: encoded, decoded, validated; for the agent's
/// messages, fed to it. Panics (the failure) when a refused message changed the agent.
struct Fields {
    agent: claimnav_runtime::agent::AgentCore,
    setup: Setup,
    robots: usize,
    areas: usize,
    interfaces: usize,
    route_len: u32,
    step: u64,
    refused: [u64; 11],
}

fn round_trip<T: serde::Serialize + serde::de::DeserializeOwned>(m: &T) -> T {
    match decode(&encode(m)) {
        Ok(t) => t,
        Err(e) => panic!("a valid encoding did not decode: {e}"),
    }
}

impl Fields {
    fn new(map_text: String) -> Self {
        let cfg = claimnav_runtime::coordinator::CoordinatorConfig {
            transport: claimnav_runtime::Transport::default(),
            fleet: "fuzz".into(),
            map_toml: map_text,
            map_source: "s2.toml".into(),
            robots: 6,
            seed: 1,
            method: Method::Claim,
            max_time_s: 120.0,
            dt_control_s: 0.2,
            claims: claimnav_coordinator::ClaimParams::default(),
            lifelong: None,
            realtime: false,
        };
        let epoch = Epoch { run: 7, restart: 0 };
        let (map, setup) = match claimnav_runtime::coordinator::build_setup(&cfg, epoch) {
            Ok(x) => x,
            Err(e) => panic!("no setup for S2: {e}"),
        };
        let agent = match claimnav_runtime::agent::AgentCore::new(
            2,
            &setup,
            claimnav_agent::MpcParams::default(),
        ) {
            Ok(a) => a,
            Err(e) => panic!("no agent: {e}"),
        };
        Self {
            route_len: setup.tasks[2].route.len() as u32,
            agent,
            robots: setup.tasks.len(),
            areas: map.areas.len(),
            interfaces: map.interfaces.len(),
            setup,
            step: 0,
            refused: [0; 11],
        }
    }

    /// Where robot 2 starts, as a pose of the next step: the agent's real traffic, so that its
    /// state moves on between hostile inputs.
    fn real_pose(&mut self) -> Pose {
        self.step += 1;
        let s = self.setup.tasks[2].start;
        Pose {
            step: self.step,
            t_s: self.step as f64 * 0.2,
            robot: 2,
            x_m: s[0],
            y_m: s[1],
            heading_rad: s[2],
            v_mps: 0.0,
        }
    }

    fn unchanged(&self, before: &str, what: &str) {
        let after = format!("{:?}", self.agent);
        if after != before {
            panic!("a refused {what} changed the agent:\n{before}\n{after}");
        }
    }

    fn one(&mut self, rng: &mut fastrand::Rng) {
        let ours = self.setup.epoch;
        let (n, areas, ifs, len) = (
            self.robots as u32,
            self.areas as u32,
            self.interfaces as u32,
            self.route_len,
        );
        let now = self.step;
        let mut p = Pick { rng };
        let kind = p.rng.usize(..11);
        let refused = match kind {
            0 => {
                let leader = match p.rng.u8(0..3) {
                    0 => None,
                    _ => Some(Leader {
                        robot: p.u(n),
                        heard: p.rng.bool().then(|| (p.step(now), p.pair())),
                    }),
                };
                let co_holders = (0..p.rng.usize(0..3))
                    .map(|_| Leader {
                        robot: p.u(n),
                        heard: p.rng.bool().then(|| (p.step(now), p.pair())),
                    })
                    .collect();
                let g = round_trip(&Grant {
                    epoch: p.epoch(ours),
                    seq: p.step(now),
                    step: p.step(now),
                    robot: if p.rng.bool() { 2 } else { p.u(n) },
                    k: p.u(len),
                    held_to: p.u(len),
                    progress_seen: p.step(now),
                    leader,
                    co_holders,
                    route_version: p.u(2),
                    decision: p.step(now),
                });
                let before = format!("{:?}", self.agent);
                let invalid = g.validate().is_err();
                let r = self.agent.receive_grant(g.clone());
                if invalid && r.is_ok() {
                    panic!("an invalid grant was taken: {g:?}");
                }
                if r.is_err() {
                    self.unchanged(&before, "grant");
                }
                r.is_err()
            }
            1 => {
                let size = p.u(len + 2).min(64) as usize;
                let route: Vec<u32> = (0..size).map(|_| p.u(areas)).collect();
                let interfaces: Vec<u32> = (0..size
                    .saturating_sub(usize::from(p.rng.u8(0..4) != 0)))
                    .map(|_| p.u(ifs))
                    .collect();
                let r = round_trip(&Route {
                    epoch: p.epoch(ours),
                    robot: if p.rng.bool() { 2 } else { p.u(n) },
                    version: p.u(3),
                    route,
                    interfaces,
                    k: p.u(size as u32),
                    goal: p.pair(),
                });
                let before = format!("{:?}", self.agent);
                let invalid = r.validate(self.areas, self.interfaces).is_err();
                let got = self.agent.receive_route(&r);
                if invalid && got.is_ok() {
                    panic!("an invalid route was taken: {r:?}");
                }
                if got.is_err() {
                    self.unchanged(&before, "route");
                }
                got.is_err()
            }
            2 => {
                let pose = round_trip(&Pose {
                    step: p.step(now),
                    t_s: p.f(),
                    robot: 2,
                    x_m: p.f(),
                    y_m: p.f(),
                    heading_rad: p.f(),
                    v_mps: p.f(),
                });
                // The shell drops a pose that does not validate before the core sees it;
                // the core refuses one far from what the robot holds on its own.
                if pose.validate().is_err() {
                    true
                } else {
                    let before = format!("{:?}", self.agent);
                    let seen = self.agent.observe(&pose);
                    let refused = matches!(seen, claimnav_runtime::agent::Observed::Refused(_));
                    if refused {
                        self.unchanged(&before, "pose");
                    }
                    refused
                }
            }
            3 => round_trip(&Progress {
                step: p.step(now),
                robot: p.u(n),
                seq: p.step(now),
                k: p.u(len),
                held_to: p.u(len),
                arrived: p.rng.bool(),
                at_m: p.pair(),
                v_mps: p.f(),
                route_version: p.u(2),
                epoch: p.epoch(ours),
            })
            .validate(self.robots, Some(len as usize - 1))
            .is_err(),
            4 => round_trip(&Command {
                step: p.step(now),
                robot: p.u(n),
                v_mps: p.f(),
                omega_radps: p.f(),
                arrived: p.rng.bool(),
                outcome: SolveOutcome::Solved,
                mpc_ms: p.f(),
                total_ms: p.f(),
            })
            .validate()
            .is_err(),
            5 => {
                let k = p.rng.usize(0..80);
                round_trip(&Plan {
                    robot: p.u(n),
                    step: p.step(now),
                    t_s: p.f(),
                    pose: [p.f(), p.f(), p.f()],
                    v_mps: p.f(),
                    predicted: (0..k).map(|_| p.pair()).collect(),
                })
                .validate()
                .is_err()
            }
            6 => round_trip(&Hello {
                version: p.rng.u16(..),
                role: [Role::Coordinator, Role::Agent, Role::Sim, Role::Recorder][p.rng.usize(..4)],
                robot: p.rng.bool().then(|| p.u(n)),
            })
            .validate(self.robots)
            .is_err(),
            7 => round_trip(&Finished {
                step: p.step(now),
                t_s: p.f(),
                all_arrived: p.rng.bool(),
            })
            .validate(0.2, 120.0)
            .is_err(),
            8 => {
                let k = p.rng.usize(0..8);
                round_trip(&AgentReport {
                    robot: p.u(n),
                    t_mpc_ms: (0..k).map(|_| p.f()).collect(),
                    t_total_ms: (0..k).map(|_| p.f()).collect(),
                    infeasible_solves: p.u(9),
                    capped_solves: p.u(9),
                    left_held_steps: p.u(9),
                    cpu_s: p.rng.bool().then(|| p.f()),
                    rss_max_mb: p.rng.bool().then(|| p.f()),
                    messages_sent: p.step(now),
                    bytes_sent: p.step(now),
                    faults_dropped: 0,
                    rejected_messages: 0,
                    ros: p.rng.bool().then(Default::default),
                })
                .validate(self.robots)
                .is_err()
            }
            9 => {
                let k = p.rng.usize(0..4);
                round_trip(&CoordinatorReport {
                    largest_group_mean: p.rng.bool().then(|| p.f()),
                    updates: p.step(now),
                    step_ms: (0..k).map(|_| p.f()).collect(),
                    refused_reports: 0,
                    cpu_s: p.rng.bool().then(|| p.f()),
                    rss_max_mb: p.rng.bool().then(|| p.f()),
                    messages_sent: 0,
                    bytes_sent: 0,
                    faults_dropped: 0,
                    rejected_messages: 0,
                    robots: (0..p.rng.usize(0..8))
                        .map(|_| RobotEnd {
                            area: p.u(areas),
                            held_to_area: p.u(areas),
                            gone: false,
                            needs_gone: false,
                            behind_gone: false,
                        })
                        .collect(),
                    lifelong: None,
                })
                .validate(self.robots, self.areas)
                .is_err()
            }
            _ => {
                let mut setup = self.setup.clone();
                setup.dt_control_s = p.f();
                setup.max_time_s = p.f();
                if p.rng.bool() && !setup.tasks.is_empty() {
                    let t = p.rng.usize(..setup.tasks.len());
                    setup.tasks[t].start[0] = p.f();
                    setup.tasks[t].robot = p.u(n);
                }
                round_trip(&setup).validate().is_err()
            }
        };
        self.refused[kind] += u64::from(refused);
    }

    /// The agent's real traffic between hostile inputs: a pose where it is, the grant of its
    /// start area for it.
    fn real(&mut self) {
        let pose = self.real_pose();
        if let claimnav_runtime::agent::Observed::Report(p) = self.agent.observe(&pose) {
            let g = Grant {
                epoch: self.setup.epoch,
                seq: 1_000_000 + self.step,
                step: p.step,
                robot: 2,
                k: p.k,
                held_to: p.k,
                progress_seen: p.seq,
                leader: None,
                co_holders: Vec::new(),
                route_version: p.route_version,
                decision: 1,
            };
            let _ = self.agent.receive_grant(g);
        }
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let target = args.next().unwrap_or_default();
    let inputs: u64 = args
        .next()
        .and_then(|a| a.parse().ok())
        .unwrap_or(1_000_000);
    let seed: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    let mut rng = fastrand::Rng::with_seed(seed);
    let started = std::time::Instant::now();
    let mut accepted = 0u64;
    match target.as_str() {
        "decode" => {
            let base = samples();
            for t in 0..inputs {
                let bytes = if t % 4 == 0 {
                    (0..rng.usize(0..64)).map(|_| rng.u8(..)).collect()
                } else {
                    let pick = rng.usize(..base.len());
                    mutate(&mut rng, &base[pick])
                };
                accepted += decode_all(&bytes) as u64;
            }
        }
        "map" => {
            // The scenario maps, from the working directory (the repository's root) or
            // $CLAIMNAV_SCENARIOS: fuzzing an empty text would test nothing.
            let dir = std::env::var("CLAIMNAV_SCENARIOS").unwrap_or_else(|_| "scenarios".into());
            let mut bases: Vec<String> = Vec::new();
            for s in ["s1", "s2", "s3", "s4"] {
                let path = format!("{dir}/{s}.toml");
                match std::fs::read_to_string(&path) {
                    Ok(text) => bases.push(text),
                    Err(e) => {
                        eprintln!(
                            "fuzz map: cannot read {path}: {e} (run from the repository's root)"
                        );
                        std::process::exit(2);
                    }
                }
            }
            for _ in 0..inputs {
                let pick = rng.usize(..bases.len());
                let text = mutate_text(&mut rng, &bases[pick]);
                accepted += u64::from(SemanticMap::from_toml_str(&text, "fuzz.toml").is_ok());
            }
        }
        "fields" => {
            let dir = std::env::var("CLAIMNAV_SCENARIOS").unwrap_or_else(|_| "scenarios".into());
            let path = format!("{dir}/s2.toml");
            let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
                eprintln!("fuzz fields: cannot read {path}: {e} (run from the repository's root)");
                std::process::exit(2);
            });
            let mut f = Fields::new(text);
            for t in 0..inputs {
                if t % 8 == 0 {
                    f.real();
                }
                f.one(&mut rng);
            }
            let refused: u64 = f.refused.iter().sum();
            accepted = inputs - refused;
            let names = [
                "grant",
                "route",
                "pose",
                "progress",
                "command",
                "plan",
                "hello",
                "finished",
                "agent report",
                "coordinator report",
                "setup",
            ];
            let by: Vec<String> = names
                .iter()
                .zip(f.refused)
                .map(|(n, r)| format!("{n} {r}"))
                .collect();
            println!(
                "fuzz fields: refused by type: {}; every refused grant, route and pose left the agent unchanged",
                by.join(", ")
            );
        }
        _ => {
            eprintln!("usage: fuzz decode|map|fields INPUTS [SEED]");
            std::process::exit(2);
        }
    }
    println!(
        "fuzz {target}: {inputs} inputs (seed {seed}), {accepted} accepted, no panic, {:.1} s",
        started.elapsed().as_secs_f64()
    );
}
