//! Trust on the wire (docs/security.md): `claimnav run --secure` puts every link on mutual TLS
//! with certificates of the run's own CA and has every process enforce the fleet's access
//! control; `--impostor` attacks the run from one more process. Secure, the impostor gets
//! nothing accepted and the run is the clean run, step for step; open, a forger with a valid
//! robot's identity gets through (what `--secure` is for).

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code

use claimnav_tests::{assert_success, claimnav, run_json, text};

/// The MPC's wall-clock cap lifted: nothing else in a lockstep run depends on the clock, so
/// a run that nothing got into is the clean run.
const S2: [&str; 7] = [
    "run",
    "--scenario",
    "s2",
    "--seed",
    "1",
    "--mpc-time-cap-s",
    "30",
];

fn impostor(v: &serde_json::Value) -> &serde_json::Value {
    &v["transport"]["impostor"]
}

#[test]
fn no_impostor_gets_anything_past_a_secure_fleet() {
    let clean = run_json(&S2);
    assert_success(&clean, "clean");
    let secure = run_json(&[&S2[..], &["--secure"]].concat());
    assert_success(&secure, "secure");
    assert_eq!(secure["transport"]["secure"], true);
    assert_eq!(
        secure["arrival_s"], clean["arrival_s"],
        "TLS changes no decision"
    );
    for kind in ["nocert", "robot:2", "replay"] {
        let v = run_json(&[&S2[..], &["--secure", "--impostor", kind]].concat());
        let at = format!("--secure --impostor {kind}");
        assert_success(&v, &at);
        let imp = impostor(&v);
        assert_eq!(imp["kind"], kind, "{at}");
        assert!(
            imp["sent"].as_u64().unwrap() > 0,
            "{at}: it sent nothing: {imp}"
        );
        assert_eq!(imp["accepted"], 0, "{at}: {imp}");
        // Every kind of forgery that can be told was tried and refused.
        for line in imp["messages"].as_array().unwrap() {
            if line["accepted"].is_null() {
                assert!(line["why_null"].is_string(), "{at}: {line}");
            } else {
                assert_eq!(line["accepted"], 0, "{at}: {line}");
            }
        }
        // What cannot be told from the wire (a command the sim took, a replayed message taken
        // again) would show here: the run is the clean run.
        assert_eq!(
            v["arrival_s"], clean["arrival_s"],
            "{at}: not the clean run"
        );
        assert_eq!(v["capped_solves"], 0, "{at}");
    }
}

/// Without `--secure` the same impostors get in: a peer without a certificate links to every
/// process, and one with robot 2's identity has forged grants, progress and poses taken.
#[test]
fn an_open_fleet_shows_what_an_impostor_got_through() {
    let v = run_json(&[&S2[..], &["--impostor", "nocert"]].concat());
    let imp = impostor(&v);
    // The coordinator, the sim and six agents.
    assert_eq!(imp["messages"][0]["sent"], 8, "{imp}");
    assert_eq!(imp["accepted"], 8, "{imp}");
    // The forger may break the run (a robot whose agent then never answers ends it): the
    // launcher's error says what the impostor got, else the run's JSON does.
    let args = [
        &S2[..],
        &["--impostor", "robot:2", "--max-time-s", "60", "--json"],
    ]
    .concat();
    let out = claimnav(&args);
    match serde_json::from_slice::<serde_json::Value>(&out.stdout) {
        Ok(v) => {
            let imp = impostor(&v);
            assert!(imp["accepted"].as_u64().unwrap() > 0, "{imp}");
            assert_eq!(v["transport"]["secure"], false);
        }
        Err(_) => {
            let err = text(&out.stderr);
            let accepted: u64 = err
                .split("impostor robot:2: ")
                .nth(1)
                .and_then(|r| r.split(" accepted").next())
                .and_then(|r| r.rsplit(' ').next())
                .and_then(|n| n.parse().ok())
                .unwrap_or_else(|| panic!("no impostor figures in: {err}"));
            assert!(accepted > 0, "{err}");
        }
    }
}

/// `claimnav certs` makes a fleet once, renews one identity, and names what is wrong.
#[test]
fn claimnav_certs_makes_a_fleet_and_renews_an_identity() {
    let dir = std::env::temp_dir().join(format!("claimnav-certs-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let d = dir.display().to_string();
    let out = claimnav(&["certs", "--out", &d, "--fleet", "yard", "--robots", "2"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    for f in [
        "ca.pem",
        "ca.key",
        "fleet.json",
        "agent-1.pem",
        "agent-1.key",
        "operator.key",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    assert!(!dir.join("agent-2.pem").exists());
    use std::os::unix::fs::PermissionsExt as _;
    let mode = std::fs::metadata(dir.join("ca.key"))
        .unwrap()
        .permissions()
        .mode();
    assert_eq!(mode & 0o077, 0, "the CA key is readable by others");
    let again = claimnav(&["certs", "--out", &d, "--fleet", "yard"]);
    assert!(!again.status.success());
    assert!(
        text(&again.stderr).contains("already holds a fleet CA"),
        "{}",
        text(&again.stderr)
    );
    let before = std::fs::read(dir.join("agent-1.pem")).unwrap();
    let renew = claimnav(&["certs", "--out", &d, "--renew", "agent-1"]);
    assert!(renew.status.success(), "{}", text(&renew.stderr));
    assert_ne!(std::fs::read(dir.join("agent-1.pem")).unwrap(), before);
    // A process of another fleet, or on a plain TCP endpoint, refuses to start.
    let wrong = claimnav(&[
        "task",
        "list",
        "--connect",
        "tls/127.0.0.1:1",
        "--fleet",
        "other",
        "--tls",
        &d,
    ]);
    assert!(
        text(&wrong.stderr).contains("fleet \"yard\""),
        "{}",
        text(&wrong.stderr)
    );
    let plain = claimnav(&[
        "task",
        "list",
        "--connect",
        "tcp/127.0.0.1:1",
        "--fleet",
        "yard",
        "--tls",
        &d,
    ]);
    assert!(
        text(&plain.stderr).contains("must be tls/"),
        "{}",
        text(&plain.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The task API of a secure lifelong fleet answers the operator's certificate and no peer
/// without one.
#[test]
fn a_secure_fleets_task_api_answers_only_its_operator() {
    let endpoint = format!("tls/127.0.0.1:{}", claimnav_tests::free_port());
    let fleet = format!("secapi{}", std::process::id());
    let run = claimnav_tests::spawn(
        &[
            "run",
            "--scenario",
            "s2",
            "--robots",
            "3",
            "--tasks",
            "scenarios/tasks/s2-api.toml",
            "--duration-s",
            "30",
            "--realtime",
            "--secure",
            "--coordinator-listen",
            &endpoint,
            "--fleet-name",
            &fleet,
            "--json",
        ],
        std::process::Stdio::piped(),
    );
    // The run's certificates, where the launcher makes them (its log directory).
    let certs = std::env::temp_dir()
        .join(format!("claimnav-{fleet}"))
        .join("certs");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    while !certs.join("operator.key").is_file() && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let certs = certs.display().to_string();
    let client = |extra: &[&str], tls: bool| {
        let mut args = vec!["task"];
        args.extend_from_slice(extra);
        args.extend(["--connect", &endpoint, "--fleet", &fleet, "--wait-s", "10"]);
        if tls {
            args.extend(["--tls", &certs]);
        }
        claimnav(&args)
    };
    let good = client(&["submit", "--goal", "A33"], true);
    let reply: serde_json::Value = serde_json::from_slice(&good.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", text(&good.stderr)));
    assert_eq!(reply["result"], "accepted", "{reply}");
    let stranger = client(&["list"], false);
    assert!(!stranger.status.success());
    assert!(
        text(&stranger.stderr).contains("no answer"),
        "{}",
        text(&stranger.stderr)
    );
    let out = run.wait_with_output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    claimnav_tests::assert_safe(&v, "secure api run");
    assert_eq!(v["transport"]["secure"], true, "{v}");
    assert_eq!(v["api_submitted"], 1, "{v}");
}
