//! The distributed runtime end to end: `claimnav run` starts a coordinator, a sim and one agent
//! process per robot over Zenoh on the loopback; the outcome matches the in-process runner;
//! every process it started is gone when it returns, also when it is interrupted.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use claimnav_tests::{
    Procs, assert_safe, assert_success, claimnav, command, free_port, json, processes_of, run_json,
    spawn, text,
};

/// S1 and S2 as separate processes: every robot home, no collision, no robot ever outside the
/// areas it holds, and the same outcome as the in-process runner for the same seeds.
#[test]
fn s1_and_s2_over_processes_match_the_in_process_runner() {
    for (scenario, robots) in [("s1", 3), ("s2", 6)] {
        for seed in ["1", "2"] {
            let dist = run_json(&["run", "--scenario", scenario, "--seed", seed]);
            let local = run_json(&["sim", "--scenario", scenario, "--seed", seed]);
            let at = format!("{scenario} seed {seed}");
            assert_success(&dist, &at);
            assert_eq!(dist["robots_done"], robots, "{at}");
            // T_total (observation + configuration + MPC) and T_mpc are sampled on the same
            // steps: the total is never below the MPC alone.
            let (total, mpc) = (&dist["t_total_ms"], &dist["t_mpc_ms"]);
            for k in ["min", "avg", "median", "max"] {
                assert!(
                    total[k].as_f64().unwrap() >= mpc[k].as_f64().unwrap(),
                    "{at}: {k}: T_total {total} < T_mpc {mpc}"
                );
            }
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
    let mut child = command(&["run", "--scenario", "s2", "--seed", "3", "--json"])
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
    let mut child = command(&["run", "--scenario", "s4", "--seed", "1", "--realtime"])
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
    let port = free_port();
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
    let err = text(&out.stderr);
    assert!(err.contains("no coordinator answered"), "{err}");
}

/// An agent that reaches the coordinator but not the sim (its second `--connect` forgotten)
/// says which link is missing instead of waiting forever.
#[test]
fn an_agent_that_cannot_reach_the_sim_names_the_missing_link() {
    let listen = format!("tcp/127.0.0.1:{}", free_port());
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
    let err = text(&out.stderr);
    assert!(err.contains("no pose from the sim"), "{err}");
    assert!(err.contains("--connect"), "{err}");
}

/// The coordinator of S1, seed 1, for `fleet`, listening on `listen`.
fn coordinator_s1(listen: &str, fleet: &str) -> std::process::Child {
    spawn(
        &[
            "coordinator",
            "--scenario",
            "s1",
            "--seed",
            "1",
            "--listen",
            listen,
            "--fleet",
            fleet,
        ],
        Stdio::null(),
    )
}

/// Agents 0..n of `fleet`, each connected to the coordinator and to the sim.
fn agents(n: u32, coordinator: &str, sim: &str, fleet: &str) -> Vec<std::process::Child> {
    (0..n)
        .map(|id| {
            let id = id.to_string();
            let args = ["agent", "--id", &id, "--connect", coordinator];
            spawn(
                &[&args[..], &["--connect", sim, "--fleet", fleet]].concat(),
                Stdio::null(),
            )
        })
        .collect()
}

/// The coordinator dies mid-run (SIGKILL) and a new one starts on the same endpoint: it first
/// rebuilds what every robot holds from their reports, then grants again. The run completes,
/// nobody collides, and no robot is ever outside the areas it holds.
#[test]
fn a_restarted_coordinator_rebuilds_the_holdings_and_the_run_completes() {
    // The coordinator's port and the sim's, picked as `claimnav run` picks them.
    let ports = claimnav_runtime::launch::free_ports(2).unwrap();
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
    procs.0.extend(agents(3, &listen, &sim_listen, &fleet));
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

/// Hellos reach the sim before its setup does (on a starved host the coordinator answers
/// late while agents that have their setup already say hello): however many, the sim still gets
/// its setup and the run completes. A thousand hellos flood the sim before the coordinator
/// starts and go on during the run.
#[test]
fn hellos_before_the_setup_do_not_keep_the_sim_from_starting() {
    use claimnav_protocol::msg::{Hello, Role};
    use claimnav_runtime::transport::{Bus, Mode, Transport};
    use std::sync::atomic::{AtomicBool, Ordering};
    let ports = claimnav_runtime::launch::free_ports(2).unwrap();
    let [listen, sim_listen] = [0, 1].map(|i| format!("tcp/127.0.0.1:{}", ports[i]));
    let fleet = format!("hellos{}", std::process::id());
    let sim = command(&[
        "sim",
        "--connect",
        &listen,
        "--listen",
        &sim_listen,
        "--fleet",
        &fleet,
        "--json",
    ])
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    let mut procs = Procs(vec![sim]);
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let (flooded_tx, flooded_rx) = std::sync::mpsc::channel::<u64>();
    let flooder = {
        let (stop, fleet, sim_listen) = (stop.clone(), fleet.clone(), sim_listen.clone());
        std::thread::spawn(move || -> u64 {
            let rt = claimnav_runtime::transport::runtime(1).unwrap();
            rt.block_on(async {
                let transport = Transport {
                    listen: vec![],
                    connect: vec![sim_listen],
                    mode: Mode::Peer,
                    faults: None,
                    tls: None,
                };
                let bus = Bus::open(&transport, &fleet).await.unwrap();
                // The sim's token is declared after its hello subscription.
                let sim_alive = bus
                    .liveliness(&bus.keys.alive(Role::Sim, None))
                    .await
                    .unwrap();
                sim_alive.recv_async().await.unwrap();
                let hello = Hello {
                    version: claimnav_protocol::PROTOCOL_VERSION,
                    role: Role::Agent,
                    robot: Some(0),
                };
                let key = bus.keys.hello(Role::Agent, Some(0));
                let mut sent = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    if bus.put(&key, &hello).await.is_err() {
                        break;
                    }
                    sent += 1;
                    // A thousand at once, then one every 5 ms.
                    if sent == 1000 {
                        let _ = flooded_tx.send(sent);
                    }
                    if sent >= 1000 {
                        std::thread::sleep(Duration::from_millis(5));
                    }
                }
                bus.close().await;
                sent
            })
        })
    };
    assert_eq!(
        flooded_rx.recv_timeout(Duration::from_secs(60)),
        Ok(1000),
        "the flood did not reach the sim"
    );
    procs.0.push(coordinator_s1(&listen, &fleet));
    procs.0.extend(agents(3, &listen, &sim_listen, &fleet));
    let out = procs.0.remove(0).wait_with_output().unwrap();
    stop.store(true, Ordering::Relaxed);
    let sent = flooder.join().unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        sent > 1000,
        "the flood stopped before the run: {sent} hellos"
    );
    let o: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let arrived = o["arrival_s"].as_array().unwrap();
    assert_eq!(arrived.len(), 3);
    assert!(arrived.iter().all(|a| a.is_number()), "{}", o["arrival_s"]);
    assert_eq!(o["robot_contacts"], 0);
}

/// `claimnav run|sim` of a scenario and seed that is the same run step for step however loaded
/// the machine is: the MPC's wall-clock cap, the one thing in a lockstep run that reads the
/// clock, is lifted.
fn reproducible<'a>(command: &'a str, scenario: &'a str, seed: &'a str) -> [&'a str; 7] {
    [
        command,
        "--scenario",
        scenario,
        "--seed",
        seed,
        "--mpc-time-cap-s",
        "30",
    ]
}

/// A fifth of every message on every key is dropped (and some duplicated and reordered): the
/// lockstep protocol resends until answered, so the run is the fault-free run, step for step.
#[test]
fn a_run_survives_dropped_duplicated_and_reordered_messages() {
    let (clean, faulty) = claimnav_tests::assert_loss_changes_nothing(&[]);
    assert_eq!(
        (
            clean["capped_solves"].clone(),
            faulty["capped_solves"].clone()
        ),
        (0.into(), 0.into())
    );
    let bad = claimnav(&["run", "--scenario", "s1", "--faults", "drop=1.5"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(text(&bad.stderr).contains("drop=1.5"));
}

/// `base`, a lockstep `claimnav run` (its first word `run`), clean and with a fifth of every
/// message dropped: both succeed with shared holds (which the independent monitor accepted as
/// the sharing rule allows: no double grant), more than `min_dropped` messages were dropped, and
/// both are the in-process run (`claimnav sim`, the same flags) step for step; with
/// `--sharing off` the run succeeds with nothing shared. Returns the clean, lossy and off runs.
fn assert_shared_as_in_process(base: &[&str], min_dropped: u64) -> [serde_json::Value; 3] {
    let clean = run_json(base);
    let lossy = run_json(&[base, &["--faults", "drop=0.2,seed=3"]].concat());
    for (v, at) in [(&clean, "clean"), (&lossy, "20 % drop")] {
        assert_success(v, at);
        assert!(
            v["shared_holds"].as_u64().unwrap() > 0,
            "{at}: no area was shared: {v}"
        );
    }
    assert!(lossy["transport"]["faults_dropped"].as_u64().unwrap() > min_dropped);
    let sim = run_json(&[&["sim"][..], &base[1..]].concat());
    assert_eq!(sim["success"], true);
    assert_eq!(
        clean["arrival_s"], sim["arrival_s"],
        "the in-process run, step for step"
    );
    assert_eq!(
        lossy["arrival_s"], clean["arrival_s"],
        "the lossy run, step for step"
    );
    let off = run_json(&[base, &["--sharing", "off"]].concat());
    assert_success(&off, "sharing off");
    assert_eq!(off["shared_holds"], 0);
    [clean, lossy, off]
}

/// Same-direction following over processes: on S4 robots follow others (the independent
/// monitor sees shared holds and accepts them as the sharing rule allows, no double grant),
/// with and without a fifth of every message dropped; the same run is the in-process run, and
/// in lockstep the lossy run is too (a follower hears of its leader from the leader's progress,
/// which is resent until answered, so a lost message delays a step and changes nothing);
/// with sharing off nothing is shared.
#[test]
fn robots_follow_each_other_over_processes_under_message_loss() {
    let [clean, lossy, _] = assert_shared_as_in_process(&reproducible("run", "s4", "3"), 100);
    for v in [&clean, &lossy] {
        assert_eq!(v["infeasible_solves"], 0, "{v}");
    }
    // At wall-clock pace robots are told at decisions of their own: a follower is told the
    // shared area only once its leader was told what makes the share allowed, so the monitor,
    // which compares what was told, sees shares and no double grant, under loss too.
    let wall = run_json(&[
        "run",
        "--scenario",
        "s4",
        "--seed",
        "1",
        "--realtime",
        "--faults",
        "drop=0.2",
    ]);
    assert_success(&wall, "wall clock, 20 % drop");
    assert!(
        wall["shared_holds"].as_u64().unwrap() > 0,
        "nobody followed: {wall}"
    );
}

/// Areas with room for several robots over processes, in lockstep: on the capacity map robot 0
/// comes down the corridor from the hall and robot 1 out of the north pocket, and they hold a
/// two-robot cell together, each keeping off the other where the grant says it was (grants name
/// their co-holders). The independent monitor sees shared holds and no double grant, nobody
/// touches anybody, and the run is the in-process run step for step, with a fifth of every
/// message dropped too; with sharing off nothing is shared and robot 0 is home later. At
/// wall-clock pace such a map with sharing on is refused before any process starts, naming the
/// file, the line and the area, and runs with sharing off.
#[test]
fn robots_hold_an_area_with_room_for_two_together_over_processes() {
    let base = [
        "run",
        "--map",
        "tests/maps/capacity.toml",
        "--robots",
        "2",
        "--seed",
        "24",
        "--mpc-time-cap-s",
        "30",
    ];
    let [clean, _, off] = assert_shared_as_in_process(&base, 50);
    let robot_0 = |v: &serde_json::Value| v["arrival_s"][0].as_f64().unwrap();
    assert!(
        robot_0(&clean) < robot_0(&off),
        "robot 0 home in {} s shared against {} s off",
        robot_0(&clean),
        robot_0(&off)
    );
    let wall = claimnav(&[&base[..], &["--realtime"]].concat());
    let err = text(&wall.stderr);
    assert_eq!(wall.status.code(), Some(2), "{err}");
    assert!(
        err.contains("capacity.toml:")
            && err.contains("area \"W\" has capacity = 3")
            && err.contains("--sharing off"),
        "{err}"
    );
    let wall_off = run_json(&[&base[..], &["--realtime", "--sharing", "off"]].concat());
    assert_success(&wall_off, "wall clock, sharing off");
    assert_eq!(wall_off["shared_holds"], 0);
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
    let child = command(&[
        "run",
        "--scenario",
        "s2",
        "--seed",
        "2",
        "--kill-agent",
        "2@10",
        "--json",
    ])
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    let pid = child.id();
    let killed = json(&child.wait_with_output().unwrap());
    // A process ended on purpose is no failure: the run keeps no logs.
    let logs = std::env::temp_dir().join(format!("claimnav-run{pid}"));
    assert!(!logs.exists(), "{} left behind", logs.display());
    assert_safe(&killed, "killed");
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
    assert_success(&paused, "paused");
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
    assert_safe(&out, "out");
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
    assert_success(&out, "back after its lease");
}

/// At wall-clock pace no robot's grants wait for another robot's report: agent 1 paused for
/// 6 s (under its 10 s lease, so the coordinator still counts it live) delays its own robot by
/// about the pause and no other robot (on S2 seed 2 none needs an area robot 1 holds then).
/// With a step decided only once every live robot reported it, each of them arrived 5.2–5.8 s
/// later.
#[test]
fn a_paused_agent_delays_no_other_robots_grants() {
    let run = |extra: &[&str]| {
        let mut args = vec![
            "run",
            "--scenario",
            "s2",
            "--seed",
            "2",
            "--realtime",
            "--json",
        ];
        args.extend_from_slice(extra);
        json(&claimnav(&args))
    };
    let clean = run(&[]);
    let paused = run(&["--pause-agent", "1@8:6"]);
    for (v, at) in [(&clean, "clean"), (&paused, "paused")] {
        assert_success(v, at);
        assert!(
            v["transport"]["monitor"]["grant_steps_checked"]
                .as_u64()
                .unwrap()
                > 300,
            "{at}: every answered report is a decision of its own: {v}"
        );
    }
    let arrival = |v: &serde_json::Value, i: usize| v["arrival_s"][i].as_f64().unwrap();
    let delay = |i| arrival(&paused, i) - arrival(&clean, i);
    assert!(delay(1) > 3.0, "the paused robot is late: {}", delay(1));
    for i in [0, 2, 3, 4, 5] {
        assert!(
            delay(i).abs() < 1.5,
            "robot {i} arrives {:.2} s later than in the clean run",
            delay(i)
        );
    }
}

/// The router topology fails clearly without its router, and is refused with a secure fleet
/// (whose access control tells senders apart by their links) and with an impostor (who attacks
/// a secure fleet's links).
#[test]
fn a_router_run_without_zenohd_or_with_secure_fails_clearly() {
    let missing = claimnav(&[
        "run",
        "--scenario",
        "s1",
        "--router",
        "--zenohd",
        "/nonexistent/zenohd",
    ]);
    assert_eq!(missing.status.code(), Some(1));
    let err = text(&missing.stderr);
    assert!(err.contains("/nonexistent/zenohd"), "{err}");
    assert!(err.contains("cargo install zenohd"), "{err}");
    let secure = claimnav(&["run", "--scenario", "s1", "--router", "--secure"]);
    assert_eq!(secure.status.code(), Some(2), "{}", text(&secure.stderr));
    assert!(text(&secure.stderr).contains("mesh of peers"));
    let impostor = claimnav(&[
        "run",
        "--scenario",
        "s1",
        "--router",
        "--impostor",
        "replay",
    ]);
    assert_eq!(impostor.status.code(), Some(2));
    assert!(text(&impostor.stderr).contains("--impostor"));
    // A client of a router listens nowhere and needs the router's endpoint.
    for args in [
        &["agent", "--id", "0", "--mode", "client"][..],
        &[
            "agent",
            "--id",
            "0",
            "--mode",
            "client",
            "--connect",
            "tcp/127.0.0.1:9",
            "--listen",
            "tcp/127.0.0.1:0",
        ][..],
    ] {
        let out = claimnav(args);
        assert_ne!(out.status.code(), Some(0));
        assert!(
            text(&out.stderr).contains("client of a Zenoh router"),
            "{}",
            text(&out.stderr)
        );
    }
}

/// A hostile peer floods every key with junk and wrong messages during a run: every process
/// ignores and counts them, no grant changes, the run is the clean run.
#[test]
fn hostile_messages_are_ignored_and_counted() {
    // A paused agent holds the lockstep for 2 s of wall time (the run is the same run), so the
    // hostile peer gets to send however loaded the machine is.
    let base = [
        &reproducible("run", "s1", "3")[..],
        &["--pause-agent", "0@2:2"],
    ]
    .concat();
    let clean = run_json(&base);
    let attacked = run_json(&[&base[..], &["--hostile", "300"]].concat());
    assert_success(&attacked, "hostile peer");
    let t = &attacked["transport"];
    assert!(t["hostile_sent"].as_u64().unwrap() > 20, "{t}");
    assert!(t["rejected_messages"].as_u64().unwrap() > 0, "{t}");
    // The same run, step for step (the MPC's wall-clock cap lifted: nothing else in a
    // lockstep run depends on the clock).
    assert_eq!(attacked["capped_solves"], 0);
    assert_eq!(clean["capped_solves"], 0);
    assert_eq!(attacked["arrival_s"], clean["arrival_s"], "the same run");
}

/// The recorder hears a whole run off the wire: every robot at (nearly) every step from its start
/// to where the sim says it ended, grants and arrivals, no conflicting holdings, and its hook
/// (the live view's) called once per step as the run goes; a robot's plan is heard too.
#[test]
fn the_recorder_hears_a_whole_run_off_the_wire() {
    let l = launch_of("s2", 6, 2, 120.0, vec![]);
    let calls = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let counted = calls.clone();
    let hook = claimnav_runtime::launch::RecordHook {
        revision: "test".into(),
        on_step: Box::new(move |_, rec| {
            counted.store(rec.steps.len(), std::sync::atomic::Ordering::Relaxed);
        }),
    };
    let children = std::sync::Arc::new(claimnav_runtime::launch::Children::default());
    let launched = claimnav_runtime::launch::launch_recorded(&l, &children, Some(hook)).unwrap();
    assert!(launched.outcome.arrival_s.iter().all(Option::is_some));
    let recorded = launched.recording.unwrap();
    let rec = &recorded.recording;
    assert_eq!(rec.meta.source, "wire");
    assert_eq!(
        calls.load(std::sync::atomic::Ordering::Relaxed),
        rec.steps.len()
    );
    claimnav_tests::check_recording(&recorded.map, rec, &(&launched.outcome).into(), 0.08);
    let planned = rec
        .steps
        .iter()
        .flat_map(|s| s.robots.iter().flatten())
        .filter(|r| !r.plan.is_empty())
        .count();
    assert!(planned > rec.steps.len(), "{planned} plans heard");
    assert_eq!(recorded.counts.refused, 0);
}

/// A launch of `robots` robots on a built-in scenario, claims with sharing, lockstep, no faults
/// but `events`.
fn launch_of(
    scenario: &str,
    robots: usize,
    seed: u64,
    max_time_s: f64,
    events: Vec<claimnav_runtime::launch::ProcessFault>,
) -> claimnav_runtime::launch::Launch {
    claimnav_runtime::launch::Launch {
        exe: claimnav_tests::exe(),
        map_args: vec!["--scenario".into(), scenario.into()],
        robots,
        seed,
        method: claimnav_protocol::msg::Method::Claim,
        max_time_s,
        mpc: claimnav_agent::MpcParams::default(),
        realtime: false,
        faults: None,
        events,
        hostile_hz: 0.0,
        sharing: true,
        claim_near: true,
        monitor_connect: None,
        lifelong: vec![],
        coordinator_listen: None,
        fleet: None,
        secure: false,
        impostor: None,
        ros: false,
        router: None,
    }
}

/// `claimnav view` attached to a fleet started by hand (as a deployment would): the sim, told to
/// wait for one recorder, starts once the recorder hears every agent, and the replay it writes
/// holds every robot from its start at every step the sim made.
#[test]
fn claimnav_view_records_a_fleet_started_by_hand() {
    let at = |port: u16| format!("tcp/127.0.0.1:{port}");
    let (c, s) = (at(free_port()), at(free_port()));
    let agents: Vec<String> = (0..3).map(|_| at(free_port())).collect();
    let fleet = format!("view{}", std::process::id());
    let dir = std::env::temp_dir().join(format!("claimnav-view-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let html = dir.join("run.html");
    let mut procs = Procs::default();
    procs.0.push(coordinator_s1(&c, &fleet));
    let sim = command(&[
        "sim",
        "--connect",
        &c,
        "--listen",
        &s,
        "--fleet",
        &fleet,
        "--json",
        "--watchers",
        "1",
    ])
    .stdout(Stdio::piped())
    .stderr(Stdio::null())
    .spawn()
    .unwrap();
    procs.0.push(sim);
    let mut view_args = vec!["view", "--fleet", &fleet, "--html", html.to_str().unwrap()];
    for e in std::iter::once(&c).chain([&s]).chain(&agents) {
        view_args.extend(["--connect", e.as_str()]);
    }
    let view = command(&view_args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    procs.0.push(view);
    for (i, e) in agents.iter().enumerate() {
        let id = i.to_string();
        procs.0.push(spawn(
            &[
                "agent",
                "--id",
                &id,
                "--connect",
                &c,
                "--connect",
                &s,
                "--listen",
                e,
                "--fleet",
                &fleet,
            ],
            Stdio::null(),
        ));
    }
    let sim = procs.0.remove(1);
    let out = sim.wait_with_output().unwrap();
    assert!(out.status.success());
    let outcome: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let view = procs.0.remove(1);
    let out = view.wait_with_output().unwrap();
    let said = text(&out.stderr);
    assert!(out.status.success(), "{said}");
    assert!(said.contains("steps recorded"), "{said}");
    let page = std::fs::read_to_string(&html).unwrap();
    let start = page.find("id=\"data\"").unwrap();
    let body = &page[page[start..].find('>').unwrap() + start + 1..];
    let data: serde_json::Value =
        serde_json::from_str(&body[..body.find("</script>").unwrap()]).unwrap();
    // One recorded step per sim step, from the first.
    let steps = outcome["steps"].as_u64().unwrap() as usize;
    let recorded = data["t"].as_array().unwrap().len();
    assert!(
        recorded + 1 >= steps && recorded <= steps + 1,
        "{recorded} of {steps} steps"
    );
    assert_eq!(data["t"][0], 0.0);
    for i in 0..3 {
        let start = &outcome["trajectories"][i][0];
        let pose = &data["pose"][i];
        let d = (pose[0].as_f64().unwrap() - start[0].as_f64().unwrap())
            .hypot(pose[1].as_f64().unwrap() - start[1].as_f64().unwrap());
        assert!(d < 0.08, "robot {i} first recorded {d} m from its start");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Faults are events of the recording: a killed agent is a fault injected, then its robot gone
/// (its liveliness token went), and the recording still holds to the run.
#[test]
fn a_recording_shows_the_faults_injected() {
    let kill = claimnav_runtime::launch::ProcessFault::KillAgent {
        robot: 1,
        at_s: 4.0,
    };
    let l = launch_of("s2", 6, 2, 30.0, vec![kill]);
    let hook = claimnav_runtime::launch::RecordHook {
        revision: "test".into(),
        on_step: Box::new(|_, _| {}),
    };
    let children = std::sync::Arc::new(claimnav_runtime::launch::Children::default());
    let launched = claimnav_runtime::launch::launch_recorded(&l, &children, Some(hook)).unwrap();
    let recorded = launched.recording.unwrap();
    let rec = &recorded.recording;
    claimnav_tests::check_recording(&recorded.map, rec, &(&launched.outcome).into(), 0.08);
    use claimnav_record::EventKind;
    let at = |kind, text: &str| {
        rec.events
            .iter()
            .find(|e| e.kind == kind && e.robot == Some(1) && e.text.contains(text))
            .map(|e| e.t_s)
    };
    let killed = at(EventKind::Fault, "agent 1 killed").expect("the fault is an event");
    let gone = at(EventKind::Gone, "agent gone").expect("its robot is gone");
    assert_eq!(
        rec.events
            .iter()
            .filter(|e| e.kind == EventKind::Gone)
            .count(),
        1,
        "one robot gone, once"
    );
    assert!((4.0..=4.5).contains(&killed), "killed at {killed} s");
    // Gone at the newest step the recorder had heard when the token went: its poses come from
    // the sim, the launcher's clock from the monitor's, so it may be a step or two behind.
    assert!(
        gone >= killed - 2.0 * 0.2 + 1e-9,
        "gone at {gone} s, killed at {killed} s"
    );
    let last = rec.steps.last().unwrap().robots[1].as_ref().unwrap();
    assert_eq!(last.state, claimnav_record::State::Gone);
}

/// A run does not start without its independent safety monitor: the launcher gives up, stops
/// every process it started and says why (`claimnav run` then exits 1). Process faults are
/// timed off the monitor's clock, so a run without it would also silently skip them.
#[test]
fn a_run_is_refused_without_its_safety_monitor() {
    let kill = claimnav_runtime::launch::ProcessFault::KillAgent {
        robot: 1,
        at_s: 5.0,
    };
    let l = claimnav_runtime::launch::Launch {
        // Nothing listens there: the monitor cannot hear the run.
        monitor_connect: Some(vec![format!("tcp/127.0.0.1:{}", free_port())]),
        ..launch_of("s1", 3, 1, 60.0, vec![kill])
    };
    let children = std::sync::Arc::new(claimnav_runtime::launch::Children::default());
    let started = Instant::now();
    let err = claimnav_runtime::launch::launch(&l, &children).unwrap_err();
    let msg = format!("{err:#}");
    assert!(msg.contains("safety monitor"), "{msg}");
    assert!(msg.contains("not started"), "{msg}");
    assert!(started.elapsed() < Duration::from_secs(90));
    // No process of it is left, and no log directory.
    assert_eq!(processes_of(std::process::id()), Vec::<String>::new());
    let logs = std::env::temp_dir().join(format!("claimnav-run{}", std::process::id()));
    assert!(!logs.exists(), "{} left behind", logs.display());
}

/// `claimnav run --lifelong` over processes: the coordinator's dispatcher keeps every robot
/// busy, routes travel to the agents versioned, the independent monitor checks every step's
/// grants against the routes they index, and the run is the in-process run (`sim`), task for
/// task: the same core decides both, nudges and dwells included.
#[test]
fn a_lifelong_fleet_over_processes_keeps_doing_tasks_safely() {
    let args = |command| {
        [
            command,
            "--scenario",
            "s2",
            "--lifelong",
            "--duration-s",
            "90",
            "--seed",
            "2",
            "--dwell-s",
            "1",
            "--mpc-time-cap-s",
            "30",
        ]
    };
    let v = run_json(&args("run"));
    let sim = run_json(&args("sim"));
    for key in ["tasks_done_by_robot", "task_latency_s", "nudges"] {
        assert_eq!(v[key], sim[key], "{key}: over processes and in process");
    }
    let at = "s2 lifelong 90 s over processes";
    assert_safe(&v, at);
    assert_eq!(v["success"], true, "{at}: {v}");
    assert_eq!(v["stalled"], 0, "{at}");
    assert_eq!(
        v["unverified_grants"], 0,
        "{at}: grants the monitor could not read"
    );
    assert!(
        v["grant_steps_checked"].as_u64().unwrap() >= 400,
        "{at}: {v}"
    );
    // Each robot takes route after route: more routes than robots, and tasks done by most.
    assert!(v["routes_adopted"].as_u64().unwrap() > 6, "{at}: {v}");
    let by_robot: Vec<u64> = v["tasks_done_by_robot"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap())
        .collect();
    assert!(
        by_robot.iter().filter(|&&d| d > 0).count() >= 4,
        "{at}: tasks by robot {by_robot:?}"
    );
    assert_eq!(
        v["tasks_done"].as_u64().unwrap(),
        by_robot.iter().sum::<u64>()
    );
}

/// The task API from the command line against a running lifelong fleet fed by nothing else:
/// a station that is not on the map is rejected with its reason, a task to a real one is
/// accepted, followed from queued to done, and listed; the run's figures count both.
#[test]
fn a_task_submitted_through_the_api_is_done_and_its_status_followed() {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let fleet = format!("api{}", std::process::id());
    let run = spawn(
        &[
            "run",
            "--scenario",
            "s2",
            "--robots",
            "3",
            "--tasks",
            "scenarios/tasks/s2-api.toml",
            "--duration-s",
            "75",
            "--realtime",
            "--coordinator-listen",
            &endpoint,
            "--fleet-name",
            &fleet,
            "--json",
        ],
        std::process::Stdio::piped(),
    );
    let client = |extra: &[&str]| {
        let mut args = vec!["task"];
        args.extend_from_slice(extra);
        args.extend(["--connect", &endpoint, "--fleet", &fleet, "--wait-s", "30"]);
        claimnav(&args)
    };
    let bad = client(&["submit", "--goal", "NOWHERE"]);
    assert!(!bad.status.success());
    let reply: serde_json::Value = serde_json::from_slice(&bad.stdout).unwrap();
    assert_eq!(reply["result"], "rejected", "{reply}");
    assert_eq!(reply["reason"], "unknown_station", "{reply}");
    let good = client(&["submit", "--goal", "A33", "--follow", "60"]);
    let lines = text(&good.stdout);
    assert!(good.status.success(), "{lines} {}", text(&good.stderr));
    let states: Vec<String> = lines
        .lines()
        .map(|l| {
            let s: serde_json::Value = serde_json::from_str(l).unwrap();
            s["state"].as_str().unwrap().to_owned()
        })
        .collect();
    assert_eq!(
        states.first().map(String::as_str),
        Some("queued"),
        "{lines}"
    );
    assert!(states.iter().any(|s| s == "active"), "{lines}");
    assert_eq!(states.last().map(String::as_str), Some("done"), "{lines}");
    let list = client(&["list"]);
    let tasks: serde_json::Value = serde_json::from_slice(&list.stdout).unwrap();
    let done: Vec<&serde_json::Value> = tasks
        .as_array()
        .unwrap()
        .iter()
        .filter(|t| t["state"] == "done")
        .collect();
    assert_eq!(done.len(), 1, "{tasks}");
    assert_eq!(done[0]["stations"][0], "A33");
    assert!(done[0]["robot"].is_u64(), "{tasks}");
    let out = run.wait_with_output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_safe(&v, "api run");
    assert_eq!(
        (v["api_submitted"].as_u64(), v["api_rejected"].as_u64()),
        (Some(1), Some(1)),
        "{v}"
    );
    assert_eq!(v["tasks_done"], 1, "{v}");
}

/// A lifelong fleet whose agent is killed goes on: the gone robot's task fails, the robots
/// whose way it blocks stop short or are reported, and the others keep doing tasks, with no
/// grant the monitor could not check.
#[test]
fn a_lifelong_fleet_goes_on_after_an_agent_is_killed() {
    let v = run_json(&[
        "run",
        "--scenario",
        "s2",
        "--lifelong",
        "--duration-s",
        "120",
        "--seed",
        "2",
        "--kill-agent",
        "1@40",
    ]);
    let at = "s2 lifelong, agent 1 killed at 40 s";
    assert_safe(&v, at);
    assert_eq!(v["dead_agents"], serde_json::json!([1]), "{at}: {v}");
    assert_eq!(v["stalled"], 0, "{at}: {v}");
    assert_eq!(v["unverified_grants"], 0, "{at}");
    assert!(
        v["tasks_failed"].as_u64().unwrap() >= 1,
        "{at}: the gone robot's task: {v}"
    );
    assert!(
        v["tasks_done_since_gone"].as_u64().unwrap() >= 2,
        "{at}: the others go on: {v}"
    );
    // Checked on through the end, not only until the kill.
    assert!(
        v["grant_steps_checked"].as_u64().unwrap() >= 550,
        "{at}: {v}"
    );
}
