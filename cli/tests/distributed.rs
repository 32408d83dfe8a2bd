//! The distributed runtime end to end: `claimnav run` starts a coordinator, a sim and one agent
//! process per robot over Zenoh on the loopback; the outcome matches the in-process runner;
//! every process it started is gone when it returns, also when it is interrupted.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn claimnav(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_claimnav"))
        .args(args)
        .current_dir(repo())
        .output()
        .expect("claimnav runs")
}

fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "{e}: stdout {:?}, stderr {}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

/// Processes (other than `parent`) whose command line names the fleet `run<parent>`.
fn processes_of(parent: u32) -> Vec<String> {
    let fleet = format!("run{parent}");
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        if pid == parent {
            continue;
        }
        let Ok(cmd) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmd
            .split(|b| *b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        if args.contains(&fleet) {
            found.push(args.join(" "));
        }
    }
    found
}

/// S1 and S2 as separate processes: every robot home, no collision, no robot ever outside the
/// areas it holds, and the same outcome as the in-process runner for the same seeds.
#[test]
fn s1_and_s2_over_processes_match_the_in_process_runner() {
    for (scenario, robots) in [("s1", 3), ("s2", 6)] {
        for seed in ["1", "2"] {
            let dist = json(&claimnav(&[
                "run",
                "--scenario",
                scenario,
                "--seed",
                seed,
                "--json",
            ]));
            let local = json(&claimnav(&[
                "sim",
                "--scenario",
                scenario,
                "--seed",
                seed,
                "--json",
            ]));
            let at = format!("{scenario} seed {seed}");
            assert_eq!(dist["success_pct"], 100.0, "{at}: {dist}");
            assert_eq!(dist["collision_pct"], 0.0, "{at}");
            assert_eq!(dist["left_held_areas"], 0, "{at}");
            assert_eq!(dist["robots_done"], robots, "{at}");
            assert_eq!(dist["starts"], local["starts"], "{at}: same instance");
            assert_eq!(dist["goals"], local["goals"], "{at}: same instance");
            assert_eq!(dist["success"], local["success"], "{at}: same outcome");
            assert_eq!(dist["collisions"], local["collisions"], "{at}");
            let t = &dist["transport"];
            assert_eq!(t["processes"], robots + 2, "{at}");
            assert_eq!(t["reports_missing"], 0, "{at}: every process reported");
            assert!(t["messages"].as_u64().unwrap() > 0, "{at}");
            assert!(
                t["pose_to_command_ms"]["p50"].as_f64().unwrap() > 0.0,
                "{at}"
            );
        }
    }
}

/// While a run goes, each robot is its own process with `agent` on its command line; when it
/// returns, none of the processes it started is left.
#[test]
fn every_robot_is_a_process_and_none_is_left_after_the_run() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_claimnav"))
        .args(["run", "--scenario", "s2", "--seed", "3", "--json"])
        .current_dir(repo())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let pid = child.id();
    let mut most_agents = 0;
    let started = Instant::now();
    let status = loop {
        let agents = processes_of(pid)
            .iter()
            .filter(|c| c.contains(" agent "))
            .count();
        most_agents = most_agents.max(agents);
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        assert!(started.elapsed() < Duration::from_secs(300), "run hangs");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success());
    assert_eq!(most_agents, 6, "one agent process per robot");
    assert_eq!(processes_of(pid), Vec::<String>::new(), "left behind");
}

/// Ctrl-C (SIGINT) to `claimnav run` mid-run stops every process it started.
#[test]
fn an_interrupted_run_stops_every_process() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_claimnav"))
        .args(["run", "--scenario", "s4", "--seed", "1", "--realtime"])
        .current_dir(repo())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let started = Instant::now();
    while processes_of(pid).len() < 14 {
        assert!(started.elapsed() < Duration::from_secs(60), "never started");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    let kill = Command::new("kill")
        .args(["-INT", &pid.to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "interrupted");
    assert_eq!(processes_of(pid), Vec::<String>::new(), "left behind");
}

/// An agent with nobody to talk to gives up with a clear error, not a hang or a panic.
#[test]
fn an_agent_without_a_coordinator_fails_clearly() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let out = claimnav(&[
        "agent",
        "--id",
        "0",
        "--connect",
        &format!("tcp/127.0.0.1:{port}"),
        "--fleet",
        "lonely",
        "--patience-s",
        "1",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no coordinator answered"), "{err}");
}

/// An agent that reaches the coordinator but not the sim (its second `--connect` forgotten)
/// says which link is missing instead of waiting forever.
#[test]
fn an_agent_that_cannot_reach_the_sim_names_the_missing_link() {
    let listen = format!(
        "tcp/127.0.0.1:{}",
        std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    );
    let fleet = format!("nosim{}", std::process::id());
    let _coordinator = Procs(vec![spawn(
        &[
            "coordinator",
            "--scenario",
            "s1",
            "--listen",
            &listen,
            "--fleet",
            &fleet,
        ],
        Stdio::null(),
    )]);
    let out = claimnav(&[
        "agent",
        "--id",
        "0",
        "--connect",
        &listen,
        "--fleet",
        &fleet,
        "--patience-s",
        "5",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no pose from the sim"), "{err}");
    assert!(err.contains("--connect"), "{err}");
}

/// Children killed on drop, so a failing test leaves no process behind.
struct Procs(Vec<std::process::Child>);

impl Drop for Procs {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn spawn(args: &[&str], stdout: Stdio) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_claimnav"))
        .args(args)
        .current_dir(repo())
        .stdout(stdout)
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// The coordinator dies mid-run (SIGKILL) and a new one starts on the same endpoint: it first
/// rebuilds what every robot holds from their reports, then grants again. The run completes,
/// nobody collides, and no robot is ever outside the areas it holds.
#[test]
fn a_restarted_coordinator_rebuilds_the_holdings_and_the_run_completes() {
    // The coordinator's port and the sim's, picked as `claimnav run` picks them.
    let ports = claimnav::launch::free_ports(2).unwrap();
    let [listen, sim_listen] = [0, 1].map(|i| format!("tcp/127.0.0.1:{}", ports[i]));
    let fleet = format!("restart{}", std::process::id());
    let coordinator = [
        "coordinator",
        "--scenario",
        "s1",
        "--seed",
        "2",
        "--listen",
        &listen,
        "--fleet",
        &fleet,
    ];
    let mut procs = Procs(vec![spawn(&coordinator, Stdio::null())]);
    for id in ["0", "1", "2"] {
        procs.0.push(spawn(
            &[
                "agent",
                "--id",
                id,
                "--connect",
                &listen,
                "--connect",
                &sim_listen,
                "--fleet",
                &fleet,
            ],
            Stdio::null(),
        ));
    }
    let mut sim = spawn(
        &[
            "sim",
            "--connect",
            &listen,
            "--listen",
            &sim_listen,
            "--fleet",
            &fleet,
            "--realtime",
            "--json",
        ],
        Stdio::piped(),
    );
    std::thread::sleep(Duration::from_secs(6));
    procs.0[0].kill().unwrap();
    procs.0[0].wait().unwrap();
    std::thread::sleep(Duration::from_millis(500));
    procs.0.push(spawn(&coordinator, Stdio::null()));
    let started = Instant::now();
    while sim.try_wait().unwrap().is_none() {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "the run hangs"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let out = sim.wait_with_output().unwrap();
    assert!(out.status.success());
    let o: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let arrived = o["arrival_s"].as_array().unwrap();
    assert!(arrived.iter().all(|a| a.is_number()), "{}", o["arrival_s"]);
    assert_eq!(o["robot_contacts"], 0);
    assert!(
        o["late_commands"].as_u64().unwrap() > 0,
        "the outage was not felt: was the coordinator killed mid-run?"
    );
    for a in o["agents"].as_array().unwrap() {
        assert_eq!(a["left_held_steps"], 0, "{a}");
    }
    assert!(o["coordinator"].is_object(), "the new coordinator reported");
}

/// A fifth of every message on every key is dropped (and some duplicated and reordered): the
/// lockstep protocol resends until answered, so the run is the fault-free run, step for step.
#[test]
fn a_run_survives_dropped_duplicated_and_reordered_messages() {
    let clean = json(&claimnav(&[
        "run",
        "--scenario",
        "s1",
        "--seed",
        "4",
        "--json",
    ]));
    let faulty = json(&claimnav(&[
        "run",
        "--scenario",
        "s1",
        "--seed",
        "4",
        "--faults",
        "drop=0.2,dup=0.05,reorder=0.1,seed=7",
        "--json",
    ]));
    assert_eq!(faulty["success_pct"], 100.0, "{faulty}");
    assert_eq!(faulty["collisions"], 0);
    assert_eq!(faulty["left_held_areas"], 0);
    assert!(faulty["transport"]["faults_dropped"].as_u64().unwrap() > 50);
    // Step for step, unless the MPC's wall-clock cap cut a solve short on a loaded machine.
    if faulty["capped_solves"] == 0 && clean["capped_solves"] == 0 {
        assert_eq!(
            faulty["arrival_s"], clean["arrival_s"],
            "same run, step for step"
        );
    }
    let bad = claimnav(&["run", "--scenario", "s1", "--faults", "drop=1.5"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("drop=1.5"));
}

/// The safety monitor sees what it must: nothing under the claim policy, and the overlapping
/// holdings of `never` (every robot holds its whole route) as double grants.
#[test]
fn the_safety_monitor_counts_double_grants_only_where_there_are_some() {
    let claim = json(&claimnav(&[
        "run",
        "--scenario",
        "s1",
        "--seed",
        "1",
        "--json",
    ]));
    assert_eq!(claim["double_grants"], 0);
    assert_eq!(claim["physical_overlaps"], 0);
    let m = &claim["transport"]["monitor"];
    assert!(m["grant_steps_checked"].as_u64().unwrap() > 50, "{m}");
    let never = json(&claimnav(&[
        "run",
        "--scenario",
        "s1",
        "--seed",
        "1",
        "--method",
        "never",
        "--json",
    ]));
    assert!(never["double_grants"].as_u64().unwrap() > 0, "{never}");
}

/// An agent process killed mid-run: its robot brakes and stays; nobody collides, nothing is
/// granted twice, and the run still ends (robots that need its place wait; the others finish).
/// A paused agent (SIGSTOP for a second) just delays the lockstep: the run succeeds.
#[test]
fn a_killed_or_paused_agent_breaks_nothing() {
    let killed = json(&claimnav(&[
        "run",
        "--scenario",
        "s2",
        "--seed",
        "2",
        "--kill-agent",
        "2@10",
        "--json",
    ]));
    assert_eq!(killed["collisions"], 0, "{killed}");
    assert_eq!(killed["double_grants"], 0);
    assert_eq!(killed["physical_overlaps"], 0);
    assert_eq!(killed["left_held_areas"], 0);
    assert_eq!(killed["transport"]["dead_agents"], serde_json::json!([2]));
    assert!(
        killed["arrival_s"][2].is_null(),
        "the dead robot does not arrive"
    );
    assert!(killed["robots_done"].as_u64().unwrap() >= 3, "{killed}");
    // Every robot that does not need the dead robot's areas finishes.
    assert_eq!(killed["stranded"], 0, "{killed}");
    for u in killed["unfinished"].as_array().unwrap() {
        assert!(
            u["agent_gone"] == true || u["blocked_by_gone_agent"] != "no",
            "{u}"
        );
    }
    let paused = json(&claimnav(&[
        "run",
        "--scenario",
        "s1",
        "--seed",
        "1",
        "--pause-agent",
        "1@3:1",
        "--json",
    ]));
    assert_eq!(paused["success_pct"], 100.0, "{paused}");
    assert_eq!(paused["double_grants"], 0);
}

/// A coordinator restarted after an agent died cannot hear that robot's holdings: it takes
/// them from where the sim shows the robot's body, and the others go on (no double grant, no
/// collision, nobody stranded).
#[test]
fn a_coordinator_restarted_after_an_agent_died_takes_its_robot_from_the_sim() {
    let out = json(&claimnav(&[
        "run",
        "--scenario",
        "s2",
        "--seed",
        "2",
        "--kill-agent",
        "2@5",
        "--kill-coordinator-at",
        "15",
        "--json",
    ]));
    assert_eq!(
        out["transport"]["dead_agents"],
        serde_json::json!([2]),
        "{out}"
    );
    assert_eq!(out["collisions"], 0, "{out}");
    assert_eq!(out["double_grants"], 0);
    assert_eq!(out["physical_overlaps"], 0);
    assert_eq!(out["left_held_areas"], 0);
    assert_eq!(out["stranded"], 0, "{out}");
    assert!(out["robots_done"].as_u64().unwrap() >= 4, "{out}");
    let restarts = out["transport"]["coordinator_restarts"].as_array().unwrap();
    assert!(restarts[0]["moving_again_after_s"].is_number(), "{out}");
}

/// An agent paused for longer than its Zenoh lease (10 s) at wall-clock pace is given up for
/// gone (the others stop waiting for it; its robot keeps what it holds) and taken back when it
/// resumes, and every robot gets home. Seed 2: while robot 1 is gone, robot 2 goes for the
/// junction robot 1 needs next; had robot 1's route been cut, the two would each wait for the
/// other once it is back.
#[test]
fn an_agent_back_after_its_lease_expired_rejoins_the_run() {
    let out = json(&claimnav(&[
        "run",
        "--scenario",
        "s1",
        "--seed",
        "2",
        "--realtime",
        "--pause-agent",
        "1@3:13",
        "--json",
    ]));
    assert_eq!(
        out["transport"]["revived_agents"],
        serde_json::json!([1]),
        "{out}"
    );
    assert_eq!(out["transport"]["dead_agents"], serde_json::json!([]));
    assert_eq!(out["success_pct"], 100.0, "{out}");
    assert_eq!(out["double_grants"], 0);
    assert_eq!(out["left_held_areas"], 0);
}

/// A hostile peer floods every key with junk and wrong messages during a run: every process
/// ignores and counts them, no grant changes, the run is the clean run.
#[test]
fn hostile_messages_are_ignored_and_counted() {
    // A paused agent holds the lockstep for 2 s of wall time (the run is the same run), so the
    // hostile peer gets to send however loaded the machine is.
    let clean = json(&claimnav(&[
        "run",
        "--scenario",
        "s1",
        "--seed",
        "3",
        "--pause-agent",
        "0@2:2",
        "--json",
    ]));
    let attacked = json(&claimnav(&[
        "run",
        "--scenario",
        "s1",
        "--seed",
        "3",
        "--pause-agent",
        "0@2:2",
        "--hostile",
        "300",
        "--json",
    ]));
    assert_eq!(attacked["success_pct"], 100.0, "{attacked}");
    assert_eq!(attacked["collisions"], 0);
    assert_eq!(attacked["double_grants"], 0);
    assert_eq!(attacked["left_held_areas"], 0);
    let t = &attacked["transport"];
    assert!(t["hostile_sent"].as_u64().unwrap() > 20, "{t}");
    assert!(t["rejected_messages"].as_u64().unwrap() > 0, "{t}");
    // The same run, step for step, unless the MPC's wall-clock cap cut a solve short (a
    // loaded machine), which is the one thing in a lockstep run that depends on the clock.
    if attacked["capped_solves"] == 0 && clean["capped_solves"] == 0 {
        assert_eq!(attacked["arrival_s"], clean["arrival_s"], "the same run");
    }
}
