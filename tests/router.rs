//! The router topology end to end: `claimnav run --router` starts the real Zenoh router
//! (`zenohd`, built from crates.io) and every process is its client. The run is the mesh's run
//! step for step, no process of it listens anywhere but the router, and it survives message
//! loss and a coordinator restart as the mesh does.
//!
//! These tests need `zenohd` (on the PATH or at `$CLAIMNAV_ZENOHD`): `cargo install zenohd
//! --version 1.10.2 --locked`. They are ignored by the README's test command, which needs
//! nothing installed; `.ci/run` installs zenohd and runs them with `--ignored`.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code

use std::process::Stdio;
use std::time::{Duration, Instant};

use claimnav_tests::{assert_loss_changes_nothing, assert_success, command, json, run_json};

const NEEDS: &str = "cargo install zenohd --version 1.10.2 --locked";

/// The router binary the runs will start, checked to be there: a test run on purpose
/// (`--ignored`) fails without it, never passes.
fn zenohd() -> String {
    let exe = std::env::var("CLAIMNAV_ZENOHD").unwrap_or_else(|_| "zenohd".to_owned());
    let out = std::process::Command::new(&exe)
        .arg("--version")
        .output()
        .unwrap_or_else(|e| panic!("{exe}: {e} ({NEEDS})"));
    assert!(out.status.success(), "{exe} --version failed ({NEEDS})");
    exe
}

/// A lockstep run whose only clock-dependent part, the MPC's time cap, is lifted.
fn reproducible(scenario: &str, seed: &str, extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "run",
        "--scenario",
        scenario,
        "--seed",
        seed,
        "--mpc-time-cap-s",
        "30",
    ];
    args.extend_from_slice(extra);
    run_json(&args)
}

/// Through the router S4 (robots following each other) is the run of the mesh, step for step;
/// the router's cost is reported.
#[test]
#[ignore = "needs zenohd: cargo install zenohd --version 1.10.2 --locked"]
fn a_run_through_the_router_is_the_run_of_the_mesh() {
    let zenohd = zenohd();
    let mesh = reproducible("s4", "3", &[]);
    let routed = reproducible("s4", "3", &["--router", "--zenohd", &zenohd]);
    assert_success(&mesh, "mesh");
    assert_success(&routed, "router");
    assert_eq!(
        routed["arrival_s"], mesh["arrival_s"],
        "same run, step for step"
    );
    assert!(
        routed["shared_holds"].as_u64().unwrap() > 0,
        "nobody followed"
    );
    let router = &routed["transport"]["router"];
    assert!(router["cpu_s"].as_f64().unwrap() > 0.0, "{router}");
    assert!(router["rss_max_mb"].as_f64().unwrap() > 0.0, "{router}");
    assert!(mesh["transport"]["router"].is_null());
}

/// `claimnav run` of S1 seed 2 at wall-clock pace through the router `zenohd`.
fn s1_at_wall_clock_pace(zenohd: &str) -> [&str; 9] {
    [
        "run",
        "--scenario",
        "s1",
        "--seed",
        "2",
        "--realtime",
        "--router",
        "--zenohd",
        zenohd,
    ]
}

/// The inodes of the TCP sockets listening in this network namespace.
fn listening_inodes() -> Vec<u64> {
    let mut inodes = Vec::new();
    for table in ["/proc/net/tcp", "/proc/net/tcp6"] {
        let Ok(text) = std::fs::read_to_string(table) else {
            continue;
        };
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            // st 0A: LISTEN; the inode is the tenth field.
            if f.get(3) == Some(&"0A")
                && let Some(inode) = f.get(9).and_then(|i| i.parse().ok())
            {
                inodes.push(inode);
            }
        }
    }
    inodes
}

/// Whether process `pid` holds one of `inodes` (its fds' `socket:[INODE]` links).
fn holds_any(pid: u32, inodes: &[u64]) -> bool {
    let Ok(fds) = std::fs::read_dir(format!("/proc/{pid}/fd")) else {
        return false;
    };
    fds.flatten().any(|fd| {
        std::fs::read_link(fd.path()).is_ok_and(|l| {
            let l = l.to_string_lossy();
            l.strip_prefix("socket:[")
                .and_then(|r| r.strip_suffix(']'))
                .and_then(|i| i.parse::<u64>().ok())
                .is_some_and(|i| inodes.contains(&i))
        })
    })
}

/// The children of `parent`: (pid, command name).
fn children_of(parent: u32) -> Vec<(u32, String)> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else {
            continue;
        };
        // pid (comm) state ppid …
        let Some((comm, rest)) = stat.split_once(" (").and_then(|(_, r)| r.rsplit_once(") "))
        else {
            continue;
        };
        if rest.split_whitespace().nth(1).and_then(|p| p.parse().ok()) == Some(parent) {
            found.push((pid, comm.to_owned()));
        }
    }
    found
}

/// While a run at wall-clock pace goes, no process of it listens: the router alone does, and
/// every other process reaches the others through it. The run completes.
#[test]
#[ignore = "needs zenohd: cargo install zenohd --version 1.10.2 --locked"]
fn no_process_but_the_router_listens() {
    let zenohd = zenohd();
    let child = command(&[&s1_at_wall_clock_pace(&zenohd)[..], &["--json"]].concat())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let run = child.id();
    // Every process started and linked: the coordinator, the sim, three agents, the router.
    let started = Instant::now();
    let procs = loop {
        let procs = children_of(run);
        if procs.len() >= 6 {
            std::thread::sleep(Duration::from_secs(3));
            break children_of(run);
        }
        assert!(started.elapsed() < Duration::from_secs(60), "{procs:?}");
        std::thread::sleep(Duration::from_millis(100));
    };
    let listening = listening_inodes();
    let (routers, others): (Vec<_>, Vec<_>) = procs
        .iter()
        .partition(|(_, comm)| comm.starts_with("zenohd"));
    assert_eq!(routers.len(), 1, "one router: {procs:?}");
    assert_eq!(others.len(), 5, "{procs:?}");
    assert!(holds_any(routers[0].0, &listening), "the router listens");
    assert!(
        !holds_any(run, &listening),
        "the launcher (its safety monitor) listens"
    );
    for (pid, comm) in &others {
        assert!(
            !holds_any(*pid, &listening),
            "process {pid} ({comm}) listens: it should be a client of the router"
        );
    }
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_success(&json(&out), "router, wall-clock pace");
}

/// Through the router a fifth of every message dropped (and some duplicated and reordered)
/// changes nothing, as in the mesh: the lockstep resends until answered.
#[test]
#[ignore = "needs zenohd: cargo install zenohd --version 1.10.2 --locked"]
fn a_run_through_the_router_survives_message_loss() {
    let zenohd = zenohd();
    let (_, faulty) = assert_loss_changes_nothing(&["--router", "--zenohd", &zenohd]);
    assert!(faulty["transport"]["router"].is_object(), "{faulty}");
}

/// Through the router the coordinator is killed mid-run at wall-clock pace and a new one
/// joins the router: it rebuilds the holdings and the run completes safely.
#[test]
#[ignore = "needs zenohd: cargo install zenohd --version 1.10.2 --locked"]
fn a_coordinator_restarted_behind_the_router_takes_the_run_on() {
    let zenohd = zenohd();
    let v = run_json(
        &[
            &s1_at_wall_clock_pace(&zenohd)[..],
            &["--kill-coordinator-at", "5"],
        ]
        .concat(),
    );
    assert_success(&v, "router, coordinator restart");
    let restarts = v["transport"]["coordinator_restarts"].as_array().unwrap();
    assert_eq!(restarts.len(), 1, "{v}");
    // The run went on under the new coordinator: a robot arrived well after the restart, on
    // grants only it could give, and it reported at the end.
    let at = restarts[0]["at_sim_s"].as_f64().unwrap();
    let last = v["arrival_s"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(serde_json::Value::as_f64)
        .fold(0.0, f64::max);
    assert!(last > at + 5.0, "restart at {at} s, last arrival {last} s");
    assert_eq!(v["transport"]["reports_missing"], 0, "{v}");
}
