//! The `claimnav` binary end to end: map check/render/route on good and broken files, and the
//! `verify --json` interface.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test/bench code: a failed setup should panic

use std::path::PathBuf;

use claimnav_tests::{claimnav, json, repo, text};

/// Every file under tests/maps/broken starts with `# expect: FILE:LINE: message`; `map check`
/// must fail with exactly that located error.
#[test]
fn broken_maps_fail_with_their_located_error() {
    let dir = repo().join("tests/maps/broken");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 10, "only {} broken maps", files.len());
    for f in files {
        let body = std::fs::read_to_string(&f).unwrap();
        let expect = body
            .lines()
            .next()
            .and_then(|l| l.strip_prefix("# expect: "))
            .unwrap_or_else(|| panic!("{}: no `# expect:` line", f.display()));
        let rel = format!(
            "tests/maps/broken/{}",
            f.file_name().unwrap().to_string_lossy()
        );
        let out = claimnav(&["map", "check", &rel]);
        assert_eq!(out.status.code(), Some(2), "{rel} must be rejected");
        let err = text(&out.stderr);
        assert!(
            err.contains(&format!("tests/maps/broken/{expect}")),
            "{rel}: expected\n  {expect}\ngot\n  {err}"
        );
        assert!(!err.contains("panicked"), "{rel}: {err}");
    }
}

#[test]
fn map_check_summarises_a_valid_map() {
    let out = claimnav(&["map", "check", "scenarios/s1.toml"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let s = text(&out.stdout);
    assert!(
        s.contains("13 areas") && s.contains("12 interfaces") && s.contains("28 boundaries"),
        "{s}"
    );
}

#[test]
fn map_render_draws_every_area_label() {
    let svg = std::env::temp_dir().join(format!("claimnav-test-{}.svg", std::process::id()));
    let out = claimnav(&[
        "map",
        "render",
        "scenarios/s4.toml",
        "-o",
        svg.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let doc = std::fs::read_to_string(&svg).unwrap();
    std::fs::remove_file(&svg).ok();
    assert!(doc.starts_with("<svg"));
    for name in ["J0", "NC01e", "NC01w", "D", "Dn", "Ds", "P4c"] {
        assert!(
            doc.contains(&format!(">{name}</text>")),
            "label {name} missing"
        );
    }
}

#[test]
fn map_route_respects_one_way_lanes() {
    let east = text(&claimnav(&["map", "route", "tests/maps/two_lane.toml", "WN", "EN"]).stdout);
    let west = text(&claimnav(&["map", "route", "tests/maps/two_lane.toml", "EN", "WN"]).stdout);
    assert!(east.starts_with("WN → WJ → S0e → EJ → EN"), "{east}");
    assert!(west.starts_with("EN → EJ → S0w → WJ → WN"), "{west}");
}

#[test]
fn verify_json_reports_the_documented_fields() {
    let out = claimnav(&[
        "verify",
        "--scenario",
        "s2",
        "--robots",
        "6",
        "--instances",
        "300",
        "--seed",
        "3",
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v = json(&out);
    assert_eq!(v["instances"], 300);
    assert_eq!(v["safety_violations"], 0);
    assert_eq!(v["deadlocks"], 0);
    assert_eq!(
        v["undecided"], 0,
        "no full-budget schedule search may run out on S2"
    );
    assert_eq!(v["seed"], 3);
    assert!(v["states_explored"].as_u64().unwrap() > 300 * 6);
    assert!(v["rejected"].is_u64());
    assert!(v["counterexample"].is_null());
}

/// The verifier finds what it is there to find: the paper's Algorithm 1 deadlocks on the
/// two-lane corridor, and the exit code and counterexample say so.
#[test]
fn verify_reports_a_counterexample_and_fails_when_the_policy_is_broken() {
    let svg = std::env::temp_dir().join(format!("claimnav-cex-{}.svg", std::process::id()));
    let out = claimnav(&[
        "verify",
        "--map",
        "tests/maps/two_lane.toml",
        "--robots",
        "2",
        "--exhaustive",
        "--policy",
        "paper",
        "--json",
        "--svg",
        svg.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let v = json(&out);
    assert!(v["deadlocks"].as_u64().unwrap() > 0);
    assert_eq!(v["counterexample"]["kind"], "deadlock");
    assert_eq!(v["counterexample"]["routes"].as_array().unwrap().len(), 2);
    // And it is drawn: both robots' positions and the failure are on the picture.
    let doc = std::fs::read_to_string(&svg).unwrap();
    std::fs::remove_file(&svg).ok();
    assert!(
        doc.contains(">0</text>") && doc.contains(">1</text>") && doc.contains("Deadlock after"),
        "{doc}"
    );
}

#[test]
fn a_missing_scenario_and_too_many_robots_are_clear_errors() {
    let out = claimnav(&["verify", "--scenario", "nope", "--robots", "2"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("scenario \"nope\" not found"));
    let out = claimnav(&[
        "verify",
        "--scenario",
        "s4",
        "--robots",
        "12",
        "--exhaustive",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("too many to enumerate"),
        "{}",
        text(&out.stderr)
    );
    let out = claimnav(&["verify", "--scenario", "s1", "--robots", "7"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("6 stations for 7 robots"),
        "{}",
        text(&out.stderr)
    );
}

/// docs/map-format.md stays true: its worked example loads, matches docs/example-map.toml, and
/// the command output it shows is what the commands print.
#[test]
fn the_map_format_doc_example_is_valid_and_its_outputs_are_current() {
    let doc = std::fs::read_to_string(repo().join("docs/map-format.md")).unwrap();
    let start = doc.find("```toml\n").expect("toml block") + 8;
    let block = &doc[start..start + doc[start..].find("```").unwrap()];
    let map = claimnav_map::SemanticMap::from_toml_str(block, "docs/map-format.md")
        .unwrap_or_else(|e| panic!("{e}"));
    let file = claimnav_map::SemanticMap::load(repo().join("docs/example-map.toml")).unwrap();
    assert_eq!(map.areas.len(), file.areas.len());
    assert_eq!(map.interfaces.len(), file.interfaces.len());
    for (cmd, args) in [
        (
            "claimnav map check docs/example-map.toml",
            vec!["map", "check", "docs/example-map.toml"],
        ),
        (
            "claimnav map route docs/example-map.toml S3 D",
            vec!["map", "route", "docs/example-map.toml", "S3", "D"],
        ),
        (
            "claimnav map route docs/example-map.toml D S2",
            vec!["map", "route", "docs/example-map.toml", "D", "S2"],
        ),
    ] {
        let out = text(&claimnav(&args).stdout);
        assert!(
            doc.contains(&format!("$ {cmd}\n{out}")),
            "docs/map-format.md shows stale output for `{cmd}`: now\n{out}"
        );
    }
}

/// `sim --json`: one run's metrics in the benchmark's shape, on a map file that is not one of the
/// scenarios; `--svg` draws every robot's trajectory.
#[test]
fn sim_json_reports_one_run_in_the_benchmark_shape() {
    let svg = std::env::temp_dir().join(format!("claimnav-sim-{}.svg", std::process::id()));
    let out = claimnav(&[
        "sim",
        "--map",
        "tests/maps/t_junction.toml",
        "--robots",
        "2",
        "--seed",
        "3",
        "--json",
        "--svg",
        svg.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v = json(&out);
    assert_eq!(v["runs"], 1);
    assert_eq!(v["method"], "claim");
    assert_eq!(v["success_pct"], 100.0);
    assert_eq!(v["collision_pct"], 0.0);
    assert_eq!(v["infeasible_pct"], 0.0);
    assert_timing(&v["t_mpc_ms"], "t_mpc_ms");
    assert_timing(&v["t_total_ms"], "t_total_ms");
    // Configuration + MPC + claims: never less than the MPC alone.
    assert!(v["t_total_ms"]["avg"].as_f64() >= v["t_mpc_ms"]["avg"].as_f64());
    assert!(v["revision"].is_string() && v["machine"]["cores"].as_u64().unwrap() >= 1);
    for k in ["min", "avg", "max"] {
        assert!(v["t_task_s"][k].as_f64().unwrap() > 0.0, "t_task_s.{k}");
    }
    assert!(v["largest_group_mean"].as_f64().unwrap() >= 1.0);
    let drawn = std::fs::read_to_string(&svg).unwrap();
    assert!(
        drawn.matches("<polyline").count() >= 2,
        "a trajectory per robot"
    );
    let _ = std::fs::remove_file(&svg);
}

/// A timing statistic that was measured: every field a positive number, in order.
fn assert_timing(t: &serde_json::Value, what: &str) {
    let f = |k: &str| {
        t[k].as_f64()
            .unwrap_or_else(|| panic!("{what}.{k} is not a number: {t}"))
    };
    let (min, median, p99, max) = (f("min"), f("median"), f("p99"), f("max"));
    assert!(
        min > 0.0 && min <= median && median <= p99 && p99 <= max,
        "{what}: {t}"
    );
    assert!(min <= f("avg") && f("avg") <= max, "{what}: {t}");
}

/// `bench --json`: per scenario and method the paper's metrics; the Markdown tables put the
/// paper's figures beside ours.
#[test]
fn bench_reports_every_scenario_and_method() {
    let md = std::env::temp_dir().join(format!("claimnav-bench-{}.md", std::process::id()));
    let out = claimnav(&[
        "bench",
        "--scenario",
        "s1",
        "--runs",
        "2",
        "--method",
        "all",
        "--seed",
        "5",
        "--json",
        "--markdown",
        md.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v = json(&out);
    assert_eq!(v["seed"], 5);
    for m in ["claim", "joint", "never"] {
        let r = &v["results"]["s1"][m];
        assert_eq!(r["runs"], 2, "{m}");
        assert_eq!(r["robots"], 3, "{m}");
        for k in ["success_pct", "infeasible_pct", "collision_pct"] {
            let pct = r[k].as_f64().unwrap();
            assert!((0.0..=100.0).contains(&pct), "{m}.{k} = {pct}");
        }
        assert!(r["largest_group_mean"].as_f64().unwrap() >= 1.0, "{m}");
        assert_timing(&r["t_mpc_ms"], &format!("{m}.t_mpc_ms"));
        assert_timing(&r["t_total_ms"], &format!("{m}.t_total_ms"));
    }
    assert!(v["revision"].is_string());
    let claim = &v["results"]["s1"]["claim"];
    assert_eq!(claim["success_pct"], 100.0);
    assert_eq!(claim["collision_pct"], 0.0);
    assert!(claim["t_task_s"]["avg"].as_f64().unwrap() > 0.0);
    assert_eq!(v["results"]["s1"]["never"]["largest_group_mean"], 1.0);
    let tables = std::fs::read_to_string(&md).unwrap();
    assert!(
        tables.contains("| claim (ours) | claim (paper) |"),
        "{tables}"
    );
    assert!(
        tables.contains("| s1 | [100, 0, 0] | [100, 0, 0] |"),
        "{tables}"
    );
    let _ = std::fs::remove_file(&md);
}

#[test]
fn bench_refuses_bad_arguments_with_a_clear_error() {
    let out = claimnav(&["bench", "--scenario", "s9", "--runs", "1"]);
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("s9"), "{}", text(&out.stderr));
    let out = claimnav(&["bench", "--scenario", "s1", "--runs", "0"]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("--runs"),
        "{}",
        text(&out.stderr)
    );
}

/// The sim process takes its map, robots and method from the coordinator: flags it would
/// ignore are refused by name, before it connects anywhere.
#[test]
fn the_sim_process_refuses_flags_it_would_ignore() {
    for extra in [
        &["--svg", "x.svg"][..],
        &["--method", "joint"],
        &["--robots", "3"],
        &["--scenario", "s1"],
        &["--max-time-s", "10"],
    ] {
        let mut args = vec!["sim", "--connect", "tcp/127.0.0.1:9"];
        args.extend_from_slice(extra);
        let out = claimnav(&args);
        assert_eq!(out.status.code(), Some(2), "{extra:?}");
        let err = text(&out.stderr);
        assert!(
            err.contains(extra[0]) && err.contains("ignored"),
            "{extra:?}: {err}"
        );
    }
    // And the in-process sim refuses the process's own flags.
    let out = claimnav(&["sim", "--scenario", "s1", "--realtime"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("--realtime"));
}

/// `run --method` offers only what runs as processes.
#[test]
fn run_offers_only_the_methods_it_runs() {
    let help = text(&claimnav(&["run", "--help"]).stdout);
    // The values clap lists under `--method` ("- claim: …").
    let offered: Vec<&str> = help
        .lines()
        .filter_map(|l| l.trim_start().strip_prefix("- "))
        .filter_map(|v| v.split(':').next())
        .collect();
    assert!(
        offered.contains(&"claim") && offered.contains(&"never"),
        "{help}"
    );
    assert!(
        !offered.contains(&"joint"),
        "run must not offer joint: {help}"
    );
    let out = claimnav(&["run", "--scenario", "s1", "--method", "joint"]);
    assert_eq!(out.status.code(), Some(2));
    for flag in ["--json", "--svg", "--max-time-s", "--mpc-iterations"] {
        let line = help
            .lines()
            .find(|l| l.trim_start().starts_with(flag))
            .unwrap_or_else(|| panic!("{flag} not in run --help"));
        let described = line.trim_start().len() > flag.len() + 12
            || help
                .lines()
                .skip_while(|l| !l.trim_start().starts_with(flag))
                .nth(1)
                .is_some_and(|next| !next.trim_start().starts_with('-'));
        assert!(described, "{flag} has no help text: {line}");
    }
}

/// A verification stopped by its time bound prints what it covered, says it stopped early and
/// does not exit 0.
#[test]
fn a_verification_stopped_early_reports_what_it_covered() {
    let out = claimnav(&[
        "verify",
        "--scenario",
        "s4",
        "--robots",
        "12",
        "--instances",
        "100000000",
        "--max-seconds",
        "1",
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out.stderr));
    let v = json(&out);
    assert_eq!(v["complete"], false);
    assert_eq!(v["planned"], 100_000_000u64);
    let done = v["instances"].as_u64().unwrap();
    assert!(done > 0 && done < 100_000_000, "{done}");
    assert!(v["revision"].is_string() && v["machine"]["cores"].is_number());
    // The summary line names its rejection reasons.
    let out = claimnav(&[
        "verify",
        "--scenario",
        "s2",
        "--robots",
        "6",
        "--instances",
        "300",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let line = text(&out.stdout);
    assert!(
        line.contains("rejected (") || line.contains(" 0 rejected,"),
        "{line}"
    );
}

/// `map info` lists every area with its kind, so a user can name areas in `map route`.
#[test]
fn map_info_lists_every_area() {
    let out = claimnav(&["map", "info", "scenarios/s1.toml"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let table = text(&out.stdout);
    let map = claimnav_tests::scenario("s1");
    for a in &map.areas {
        assert!(
            table.lines().any(|l| l.starts_with(&a.name)),
            "{} missing:\n{table}",
            a.name
        );
    }
    let v = json(&claimnav(&["map", "info", "scenarios/s1.toml", "--json"]));
    assert_eq!(v["areas"].as_array().unwrap().len(), map.areas.len());
    assert!(
        v["areas"]
            .as_array()
            .unwrap()
            .iter()
            .any(|a| a["kind"] == "station")
    );
}

/// A scenario is found from any directory (it is built in), and a missing map file's error
/// names the OS error once.
#[test]
fn scenarios_are_built_in_and_read_errors_say_it_once() {
    let out = claimnav_tests::command(&["map", "info", "nope.toml"])
        .output()
        .unwrap();
    let err = text(&out.stderr);
    assert_eq!(err.matches("No such file").count(), 1, "{err}");
    let elsewhere = std::env::temp_dir();
    let out = std::process::Command::new(claimnav_tests::exe())
        .args(["verify", "--scenario", "s1", "--instances", "5"])
        .current_dir(&elsewhere)
        .env_remove("CLAIMNAV_SCENARIOS")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stdout).contains("(built in)"),
        "{}",
        text(&out.stdout)
    );
}

/// `sim --lifelong --json`: the documented fields of a lifelong run, its memory sampled after
/// the first minute and at the end, and a task file whose mistakes are named by line.
#[test]
fn sim_lifelong_reports_throughput_and_memory_and_names_bad_task_lines() {
    let out = claimnav(&[
        "sim",
        "--scenario",
        "s1",
        "--lifelong",
        "--duration-s",
        "90",
        "--seed",
        "2",
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v = json(&out);
    assert_eq!(v["lifelong"], true);
    assert_eq!(
        (v["stalled"].as_u64(), v["collisions"].as_u64()),
        (Some(0), Some(0))
    );
    let done = v["tasks_done"].as_u64().unwrap();
    assert!(done > 0);
    assert!((v["throughput_per_h"].as_f64().unwrap() - done as f64 * 40.0).abs() < 1e-6);
    assert!(
        v["solo_throughput_per_h"].as_f64().unwrap() >= v["throughput_per_h"].as_f64().unwrap()
    );
    for k in ["min", "avg", "median", "p95", "max"] {
        assert!(
            v["task_latency_s"][k].as_f64().unwrap() > 0.0,
            "task_latency_s.{k}"
        );
    }
    let idle = v["idle_pct"].as_f64().unwrap();
    assert!((0.0..=100.0).contains(&idle));
    for k in ["rss_after_60s_kib", "rss_end_kib"] {
        assert!(
            v["memory"][k].as_u64().unwrap() > 1000,
            "memory.{k}: {}",
            v["memory"]
        );
    }
    assert!(v["memory"]["growth_pct"].is_number());
    // Shorter than a minute: no figure, and it says why.
    let short = json(&claimnav(&[
        "sim",
        "--scenario",
        "s1",
        "--lifelong",
        "--duration-s",
        "20",
        "--json",
    ]));
    assert!(short["memory"]["growth_pct"].is_null());
    assert!(
        short["memory"]["why_null"]
            .as_str()
            .unwrap()
            .contains("minute")
    );

    let bad = std::env::temp_dir().join(format!("claimnav-tasks-{}.toml", std::process::id()));
    std::fs::write(
        &bad,
        "[[task]]\nstations = [\"W3\"]\n\n[[task]]\nstations = [\"E3\", \"NOWHERE\"]\nrobot = 9\n",
    )
    .unwrap();
    let out = claimnav(&["sim", "--scenario", "s1", "--tasks", bad.to_str().unwrap()]);
    let err = text(&out.stderr);
    assert!(!out.status.success());
    let at = format!("{}:5: no area \"NOWHERE\"", bad.display());
    assert!(err.contains(&at), "{err}");
    assert!(
        err.contains(&format!("{}:4: robot 9", bad.display())),
        "{err}"
    );
    let _ = std::fs::remove_file(&bad);
    // Flags a one-shot run would ignore are refused.
    let out = claimnav(&["sim", "--scenario", "s1", "--duration-s", "20"]);
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("--duration-s"));
    // A fleet fed only by the task API runs only where the API is served.
    let out = claimnav(&[
        "sim",
        "--scenario",
        "s2",
        "--robots",
        "3",
        "--tasks",
        "scenarios/tasks/s2-api.toml",
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("task API"),
        "{}",
        text(&out.stderr)
    );
}

/// `verify --lifelong`: streams of tasks, every robot's done, in the JSON.
#[test]
fn verify_lifelong_counts_the_tasks_of_every_stream() {
    let out = claimnav(&[
        "verify",
        "--scenario",
        "s2",
        "--robots",
        "4",
        "--lifelong",
        "--tasks-per-robot",
        "3",
        "--instances",
        "20",
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v = json(&out);
    assert_eq!(v["mode"], "lifelong_random");
    assert_eq!(v["tasks_per_robot"], 3);
    assert_eq!(v["instances"], 20);
    assert_eq!(v["tasks_done"], 20 * 4 * 3);
    assert_eq!(
        (v["safety_violations"].as_u64(), v["deadlocks"].as_u64()),
        (Some(0), Some(0))
    );
}

/// The task client against no coordinator, and with a task no fleet could take: clear errors,
/// non-zero exits, nothing sent.
#[test]
fn the_task_client_says_what_is_wrong() {
    let port = claimnav_tests::free_port().to_string();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let out = claimnav(&["task", "list", "--connect", &endpoint, "--wait-s", "1"]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(
        err.contains("no answer on claimnav/default/task/list"),
        "{err}"
    );
    assert!(err.contains("claimnav run --lifelong"), "{err}");
    // Checked before anything is sent: a negative dwell.
    let out = claimnav(&[
        "task",
        "submit",
        "--connect",
        &endpoint,
        "--goal",
        "A33",
        "--dwell-s=-1",
    ]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains("dwell_s -1"), "{err}");
    // Neither a goal nor stations.
    let out = claimnav(&["task", "submit", "--connect", &endpoint]);
    assert!(!out.status.success());
}

/// `map generate warehouse` writes a map `map check` accepts, with the stations it says; a
/// fleet drives on it to every goal without a collision, also from a dock to the dock beside it
/// (these seeds stalled there before the path crossed interfaces straight); bad sizes are
/// refused with the flag named.
#[test]
fn generated_warehouses_are_valid_and_drivable() {
    let dir = std::env::temp_dir().join(format!("claimnav-gen-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (flags, seed, stations) in [
        (
            &[
                "--aisles",
                "3",
                "--aisle-length-m",
                "4.8",
                "--stations-per-aisle-end",
                "2",
            ][..],
            "4",
            15,
        ),
        (
            &[
                "--aisles",
                "3",
                "--aisle-length-m",
                "3.2",
                "--stations-per-aisle-end",
                "3",
                "--two-lane",
            ][..],
            "1",
            18,
        ),
    ] {
        let file = dir.join(format!("w{seed}.toml"));
        let mut args = vec!["map", "generate", "warehouse"];
        args.extend_from_slice(flags);
        args.extend_from_slice(&["-o", file.to_str().unwrap()]);
        let out = claimnav(&args);
        assert!(out.status.success(), "{}", text(&out.stderr));
        let out = claimnav(&["map", "check", file.to_str().unwrap()]);
        assert!(out.status.success(), "{}", text(&out.stderr));
        assert!(
            text(&out.stdout).contains(&format!("{stations} stations")),
            "{}",
            text(&out.stdout)
        );
        let out = claimnav(&[
            "sim",
            "--map",
            file.to_str().unwrap(),
            "--robots",
            "8",
            "--seed",
            seed,
            "--json",
        ]);
        let v = json(&out);
        assert_eq!(
            v["robots_done"], 8,
            "{flags:?} seed {seed}: {}",
            v["unfinished"]
        );
        assert_eq!(v["collisions"], 0);
        assert_eq!(v["wall_contacts"], 0);
    }
    let out = claimnav(&["map", "generate", "warehouse", "--aisles", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("--aisles must be 1 to 500"),
        "{}",
        text(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}
