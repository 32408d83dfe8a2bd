//! The harness of claimnav's end-to-end tests, shared by this crate's tests and the
//! `claimnav` binary's command-line tests: where the repository and the binary are, running
//! the binary and reading its JSON, the safety block every fleet run is held to, and a guard
//! that leaves no process behind.
//!
//! The `claimnav` binary is the one Cargo built beside the test executable
//! (`target/<profile>/claimnav`): `cargo test --workspace` builds it, since the binary's own
//! package has integration tests.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::missing_panics_doc)] // test code

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

use claimnav_map::SemanticMap;

/// The repository's root (test fixtures and scenarios are found from here).
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The `claimnav` binary of this build.
pub fn exe() -> PathBuf {
    let test = std::env::current_exe().expect("the test's own path");
    // target/<profile>/deps/<test> → target/<profile>/claimnav
    let dir = test
        .parent()
        .and_then(Path::parent)
        .expect("a test executable lives in target/<profile>/deps");
    let bin = dir.join(format!("claimnav{}", std::env::consts::EXE_SUFFIX));
    assert!(
        bin.is_file(),
        "{} is missing: build it with the tests (`cargo test --workspace`) or `cargo build -p claimnav` in the same profile",
        bin.display()
    );
    bin
}

/// A `claimnav` command in the repository's root, reading nothing from stdin.
pub fn command(args: &[&str]) -> Command {
    let mut c = Command::new(exe());
    c.args(args).current_dir(repo()).stdin(Stdio::null());
    c
}

/// Runs `claimnav ARGS` to the end.
pub fn claimnav(args: &[&str]) -> Output {
    command(args).output().expect("claimnav runs")
}

/// Starts `claimnav ARGS` with its stderr discarded.
pub fn spawn(args: &[&str], stdout: Stdio) -> Child {
    command(args)
        .stdout(stdout)
        .stderr(Stdio::null())
        .spawn()
        .expect("claimnav starts")
}

pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// The JSON a command printed (the test fails with its output if there is none).
pub fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "{e}: stdout {:?}, stderr {}",
            text(&out.stdout),
            text(&out.stderr)
        )
    })
}

/// `claimnav ARGS --json`, read.
pub fn run_json(args: &[&str]) -> serde_json::Value {
    let mut all = args.to_vec();
    all.push("--json");
    json(&claimnav(&all))
}

/// What every fleet run is held to, faults or not: no robot–robot collision, no robot outside
/// the areas it holds and, over processes, no area granted to two live robots and no two
/// robots' discs overlapping by the independent monitor, which replayed every grant.
pub fn assert_safe(v: &serde_json::Value, at: &str) {
    assert_eq!(v["collisions"], 0, "{at}: collisions in {v}");
    assert_eq!(
        v["left_held_areas"], 0,
        "{at}: a robot outside its held areas"
    );
    if v.get("transport").is_some() {
        assert_eq!(v["double_grants"], 0, "{at}: double grants");
        assert_eq!(v["physical_overlaps"], 0, "{at}: physical overlaps");
        // Every grant on the wire was one of the coordinator's, in its sequence: the monitor
        // compared them all.
        let m = &v["transport"]["monitor"];
        assert_eq!(
            m["unchained_grants"], 0,
            "{at}: grants out of sequence: {m}"
        );
    }
}

/// S1 seed 4 in lockstep (the MPC's time cap lifted) with `extra` flags, clean and with a fifth
/// of every message on every key dropped (and some duplicated and reordered): the lockstep
/// resends until answered, so the faulty run must succeed and be the clean run, step for step.
/// Returns both runs' JSON.
pub fn assert_loss_changes_nothing(extra: &[&str]) -> (serde_json::Value, serde_json::Value) {
    let base = [
        &[
            "run",
            "--scenario",
            "s1",
            "--seed",
            "4",
            "--mpc-time-cap-s",
            "30",
        ][..],
        extra,
    ]
    .concat();
    let clean = run_json(&base);
    let faulty = run_json(
        &[
            &base[..],
            &["--faults", "drop=0.2,dup=0.05,reorder=0.1,seed=7"],
        ]
        .concat(),
    );
    assert_success(&faulty, "20 % drop");
    assert!(faulty["transport"]["faults_dropped"].as_u64().unwrap() > 50);
    assert_eq!(
        faulty["arrival_s"], clean["arrival_s"],
        "same run, step for step"
    );
    (clean, faulty)
}

/// [`assert_safe`], and every robot at its goal.
pub fn assert_success(v: &serde_json::Value, at: &str) {
    assert_safe(v, at);
    assert_eq!(v["success"], true, "{at}: not every robot arrived: {v}");
    assert_eq!(v["robots_done"], v["robots"], "{at}");
}

/// Processes (other than `parent`) whose command line names the fleet `run<parent>`.
pub fn processes_of(parent: u32) -> Vec<String> {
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

/// Children killed on drop, so a failing test leaves no process behind.
#[derive(Debug, Default)]
pub struct Procs(pub Vec<Child>);

impl Drop for Procs {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A scenario map of `scenarios/`, loaded.
pub fn scenario(name: &str) -> SemanticMap {
    SemanticMap::load(repo().join(format!("scenarios/{name}.toml"))).unwrap()
}

/// A test map of `tests/maps/`, loaded.
pub fn test_map(file: &str) -> SemanticMap {
    SemanticMap::load(repo().join("tests/maps").join(file)).unwrap()
}

/// A free loopback port for a process to listen on (as `claimnav run` picks them).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// What a run says of itself, to hold its recording to.
#[derive(Debug, Clone)]
pub struct RunFacts {
    pub arrival_s: Vec<Option<f64>>,
    pub start_m: Vec<Option<[f64; 2]>>,
    pub end_m: Vec<Option<[f64; 2]>>,
    /// In process: the steps with a shared hold (the recording must count the same).
    pub shared_holds: Option<usize>,
}

impl From<&claimnav_runner::RunResult> for RunFacts {
    fn from(r: &claimnav_runner::RunResult) -> Self {
        Self {
            arrival_s: r.arrival_s.clone(),
            start_m: r.start_m.clone(),
            end_m: r.end_m.clone(),
            shared_holds: r.shared_holds,
        }
    }
}

impl From<&claimnav_runtime::sim::SimOutcome> for RunFacts {
    fn from(o: &claimnav_runtime::sim::SimOutcome) -> Self {
        Self {
            arrival_s: o.arrival_s.clone(),
            start_m: o.trajectories.iter().map(|t| t.first().copied()).collect(),
            end_m: o.trajectories.iter().map(|t| t.last().copied()).collect(),
            shared_holds: None,
        }
    }
}

/// Holds a run's [`claimnav_record::Recording`] to what the run says of itself: every robot at
/// every step (off the wire, at least 98 % of them), its first pose its start and its last
/// where it ended (within `tol_m`: the sim's pose noise off the wire), log times increasing,
/// every robot granted something and, where it arrived, an arrival event at that time; and no
/// two robots holding conflicting areas in any step unless one follows the other through a
/// single area that allows it.
pub fn check_recording(
    map: &SemanticMap,
    rec: &claimnav_record::Recording,
    r: &RunFacts,
    tol_m: f64,
) {
    use claimnav_map::AreaId;
    use claimnav_record::EventKind;
    let n = r.arrival_s.len();
    assert_eq!(rec.robots.len(), n);
    assert!(rec.steps.len() > 10, "{} steps", rec.steps.len());
    assert!(
        rec.steps
            .windows(2)
            .all(|w| w[0].t_s < w[1].t_s && w[0].step < w[1].step),
        "steps out of order"
    );
    let wire = rec.meta.source == "wire";
    for i in 0..n {
        let seen = rec.steps.iter().filter(|s| s.robots[i].is_some()).count();
        if wire {
            assert!(
                seen * 100 >= rec.steps.len() * 98,
                "robot {i}: {seen} of {} steps",
                rec.steps.len()
            );
        } else {
            assert_eq!(seen, rec.steps.len(), "robot {i}");
        }
        let (first, last) = rec.first_and_last_pose(i).unwrap();
        let d = |p: [f64; 3], q: Option<[f64; 2]>| {
            let q = q.unwrap();
            (p[0] - q[0]).hypot(p[1] - q[1])
        };
        assert!(
            d(first, r.start_m[i]) <= tol_m,
            "robot {i}: first pose {first:?}, start {:?}",
            r.start_m[i]
        );
        assert!(
            d(last, r.end_m[i]) <= tol_m,
            "robot {i}: last pose {last:?}, end {:?}",
            r.end_m[i]
        );
        let of = |kind| {
            rec.events
                .iter()
                .filter(move |e| e.robot == Some(i as u32) && e.kind == kind)
        };
        assert!(
            of(EventKind::Grant).count() > 0,
            "robot {i} never granted anything"
        );
        match r.arrival_s[i] {
            Some(t) => {
                let arrived: Vec<f64> = of(EventKind::Arrive).map(|e| e.t_s).collect();
                assert_eq!(arrived.len(), 1, "robot {i}: arrivals {arrived:?}");
                assert!(
                    arrived[0] >= t - 1e-6 && arrived[0] <= t + rec.meta.dt_control_s + 0.05,
                    "robot {i}: arrival event at {} s, arrived at {t} s",
                    arrived[0]
                );
            }
            None => assert_eq!(of(EventKind::Arrive).count(), 0, "robot {i}"),
        }
    }
    let mut shared_steps = 0;
    for s in &rec.steps {
        let held: Vec<(usize, &[u32])> = (0..n)
            .filter_map(|i| Some((i, rec.held_areas(i, s.robots[i].as_ref()?.held))))
            .collect();
        let mut shared = false;
        for (x, &(i, a)) in held.iter().enumerate() {
            for &(j, b) in &held[x + 1..] {
                let common: Vec<(u32, u32)> = a
                    .iter()
                    .flat_map(|&p| b.iter().map(move |&q| (p, q)))
                    .filter(|&(p, q)| map.conflicts(AreaId(p), AreaId(q)))
                    .collect();
                let legal =
                    matches!(common.as_slice(), [(p, q)] if p == q && map.area(AreaId(*p)).follow);
                assert!(
                    common.is_empty() || legal,
                    "step {}: robots {i} and {j} hold conflicting areas {common:?}",
                    s.step
                );
                shared |= legal;
            }
        }
        shared_steps += usize::from(shared);
    }
    if let (Some(holds), false) = (r.shared_holds, wire) {
        // In process the recording is the claims themselves: the same count.
        assert_eq!(
            shared_steps, holds,
            "shared holds in the recording and in the run"
        );
    }
}
