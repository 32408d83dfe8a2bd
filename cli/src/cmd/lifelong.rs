//! `claimnav sim --lifelong` / `--tasks FILE`: the fleet run continuously in this process.

use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use claimnav_runner::lifelong::{LifelongConfig, LifelongResult, Planned, Tasks};

use crate::args::{Fleet, LifelongArgs};
use crate::scenario::Resolved;
use crate::{emit, emit_json};

/// The task source the flags ask for, read and checked against the map, and where the robots
/// start if the task file says.
pub fn tasks(
    map: &claimnav_map::SemanticMap,
    fleet: &Fleet,
    a: &LifelongArgs,
) -> Result<(Tasks, Option<Vec<claimnav_map::AreaId>>)> {
    let dwell_s = a.dwell_s.unwrap_or(0.0);
    if !(dwell_s.is_finite() && dwell_s >= 0.0) {
        bail!("--dwell-s must be a finite number of seconds ≥ 0, not {dwell_s}");
    }
    let Some(path) = &a.tasks else {
        return Ok((Tasks::Random { dwell_s }, None));
    };
    if a.dwell_s.is_some() {
        bail!("--dwell-s is for random tasks: a task file gives each task's dwell_s");
    }
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read the task file", path.display()))?;
    let file = claimnav_coordinator::lifelong::file::parse(
        &text,
        &path.display().to_string(),
        map,
        fleet.robots,
    )?;
    let tasks = file.tasks.into_iter().map(Planned::from).collect();
    Ok((Tasks::Listed(tasks), file.starts))
}

/// The lifelong configuration of the flags.
pub fn config(
    map: &claimnav_map::SemanticMap,
    fleet: &Fleet,
    method: claimnav_runner::Method,
    a: &LifelongArgs,
) -> Result<LifelongConfig> {
    let duration_s = a.duration_s.unwrap_or(600.0);
    if !(duration_s.is_finite() && duration_s > 0.0) {
        bail!("--duration-s must be a positive number of seconds, not {duration_s}");
    }
    if !method.uses_claims() {
        bail!(
            "a lifelong run drives on claims: --method claim or exclusive (not {})",
            method.name()
        );
    }
    let (tasks, starts) = tasks(map, fleet, a)?;
    let mut cfg = LifelongConfig::new(fleet.robots, fleet.seed, duration_s, tasks);
    cfg.starts = starts;
    cfg.run.method = method;
    cfg.run.mpc = fleet.mpc;
    cfg.run.claims = fleet.claims;
    Ok(cfg)
}

/// The lifelong configuration of a run over processes (method claim): the run's time limit
/// becomes its duration.
pub fn for_processes(
    map: &claimnav_map::SemanticMap,
    fleet: &mut Fleet,
    a: &LifelongArgs,
) -> Result<LifelongConfig> {
    let cfg = config(map, fleet, claimnav_runner::Method::Claim, a)?;
    fleet.max_time_s = cfg.duration_s;
    Ok(cfg)
}

/// This process's resident set size, KiB (Linux; `None` elsewhere).
fn rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()
}

/// The resident set after the first minute of sim time and at the end: the run's memory
/// stays flat when its growth is near 0.
#[derive(Debug, Default, serde::Serialize)]
struct Memory {
    rss_after_60s_kib: Option<u64>,
    rss_end_kib: Option<u64>,
    growth_pct: Option<f64>,
    /// Why a figure is null.
    #[serde(skip_serializing_if = "Option::is_none")]
    why_null: Option<String>,
}

pub fn sim(
    src: &Resolved,
    fleet: &Fleet,
    method: claimnav_runner::Method,
    a: &LifelongArgs,
    json: bool,
) -> Result<ExitCode> {
    let cfg = config(&src.map, fleet, method, a)?;
    if matches!(&cfg.tasks, Tasks::Listed(t) if t.is_empty()) {
        bail!(
            "the task file has no [[task]]: such a fleet is fed through the task API, which only `claimnav run` serves (docs/task-api.md)"
        );
    }
    let mut memory = Memory::default();
    let mut sampled = false;
    let result = claimnav_runner::lifelong::run_lifelong_observed(&src.map, &cfg, &mut |t_s| {
        if t_s >= 60.0 && !sampled {
            sampled = true;
            memory.rss_after_60s_kib = rss_kib();
        }
    })
    .with_context(|| src.label.clone())?;
    memory.rss_end_kib = rss_kib();
    memory.growth_pct = match (memory.rss_after_60s_kib, memory.rss_end_kib) {
        (Some(a), Some(b)) => Some(100.0 * (b as f64 / a as f64 - 1.0)),
        _ => {
            memory.why_null = Some(if result.duration_s < 60.0 {
                "the run was shorter than a minute of sim time".to_owned()
            } else {
                "no /proc/self/status on this system".to_owned()
            });
            None
        }
    };
    print(src, &result, Some(serde_json::to_value(&memory)?), json)
}

/// Prints a lifelong result: one JSON object, or a summary line.
pub fn print(
    src: &Resolved,
    r: &LifelongResult,
    memory: Option<serde_json::Value>,
    json: bool,
) -> Result<ExitCode> {
    if json {
        let mut v = serde_json::to_value(r)?;
        if let Some(obj) = v.as_object_mut() {
            obj.insert("map".into(), src.label.clone().into());
            obj.insert("lifelong".into(), true.into());
            if let Some(m) = memory {
                obj.insert("memory".into(), m);
            }
        }
        emit_json(v)?;
    } else {
        let num = |x: Option<f64>, digits: usize| {
            x.map_or_else(|| "n/a".to_owned(), |x| format!("{x:.digits$}"))
        };
        emit(&format!(
            "{} ({}, {} robots, seed {}, lifelong {:.0} s): {} — {} tasks done ({:.0}/h, {} % of the {}/h alone), latency median {} s (p95 {}), idle {:.1} %, waiting for a grant {:.1} %, {} moved out of the way, {} collisions, {} stalls",
            src.label,
            r.method.name(),
            r.robots,
            r.seed,
            r.duration_s,
            if r.success { "success" } else { "FAILED" },
            r.tasks_done,
            r.throughput_per_h,
            num(r.throughput_ratio.map(|x| 100.0 * x), 0),
            num(r.solo_throughput_per_h, 0),
            num(r.task_latency_s.map(|s| s.median), 1),
            num(r.task_latency_s.map(|s| s.p95), 1),
            r.idle_pct,
            r.wait_pct,
            r.moved_out,
            r.collisions,
            r.stalled,
        ))?;
        if let Some(s) = &r.stall {
            emit(&format!(
                "  stalled at {:.1} s with {} tasks open: {}",
                s.t_s,
                s.open_tasks,
                s.robots.join("; ")
            ))?;
        }
    }
    Ok(if r.success {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// `claimnav bench --lifelong`: claim and exclusive (the methods that drive on claims) on each
/// scenario, `--runs` seeds each, for `--duration-s`.
pub fn bench(
    a: &crate::args::BenchArgs,
    scenarios: Vec<claimnav_runner::bench::Scenario>,
    fleet: &Fleet,
    jobs: usize,
) -> Result<ExitCode> {
    use claimnav_runner::Method;
    let methods = match a.method {
        crate::args::MethodChoice::Claim => vec![Method::Claim],
        crate::args::MethodChoice::Exclusive => vec![Method::Exclusive],
        crate::args::MethodChoice::All => vec![Method::Claim, Method::Exclusive],
        crate::args::MethodChoice::Never | crate::args::MethodChoice::Joint => bail!(
            "a lifelong run drives on claims: --method claim, exclusive or all (claim and exclusive)"
        ),
    };
    if a.lifelong.tasks.is_some() {
        bail!("bench --lifelong draws random tasks on every scenario: --tasks is for sim");
    }
    let Some(first) = scenarios.first() else {
        bail!("give at least one --scenario");
    };
    let mut template = config(&first.map, fleet, Method::Claim, &a.lifelong)?;
    template.run.max_time_s = fleet.max_time_s;
    let total = scenarios.len() * methods.len() * a.runs;
    eprintln!(
        "bench --lifelong: {} scenarios × {} methods × {} runs of {:.0} s, seeds {}..={}, {} jobs",
        scenarios.len(),
        methods.len(),
        a.runs,
        template.duration_s,
        fleet.seed,
        fleet.seed + a.runs as u64 - 1,
        jobs
    );
    let bar = crate::cmd::bench::progress_bar(total as u64, "runs");
    let rows = claimnav_runner::lifelong::bench(
        &scenarios,
        &methods,
        a.runs,
        &template,
        jobs,
        &|d, _| bar.set_position(d as u64),
    )?;
    bar.finish_and_clear();
    let md = claimnav_runner::lifelong::bench_markdown(&rows);
    if let Some(file) = &a.markdown {
        let text = format!(
            "<!-- claimnav bench --lifelong, revision {}, seeds {}..={}, {:.0} s each -->\n\n{md}",
            crate::REVISION,
            fleet.seed,
            fleet.seed + a.runs as u64 - 1,
            template.duration_s
        );
        std::fs::write(file, text).with_context(|| format!("writing {}", file.display()))?;
    }
    if a.json {
        emit_json(serde_json::json!({
            "lifelong": true,
            "seed": fleet.seed,
            "runs": a.runs,
            "duration_s": template.duration_s,
            "jobs": jobs,
            "rows": rows,
        }))?;
    } else {
        emit(&md)?;
    }
    let failed = rows.iter().any(|r| r.stalls > 0 || r.collisions > 0);
    Ok(if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// The coordinator's flags of a `claimnav run --lifelong` (what its own `coordinator
/// --lifelong` takes).
pub fn coordinator_flags(a: &LifelongArgs, duration_s: f64) -> Result<Vec<String>> {
    let mut out = vec!["--duration-s".to_owned(), duration_s.to_string()];
    match &a.tasks {
        Some(path) => {
            let abs = std::fs::canonicalize(path)
                .with_context(|| format!("{}: cannot find the task file", path.display()))?;
            out.extend(["--tasks".to_owned(), abs.display().to_string()]);
        }
        None => {
            out.push("--lifelong".to_owned());
            if let Some(d) = a.dwell_s {
                out.extend(["--dwell-s".to_owned(), d.to_string()]);
            }
        }
    }
    Ok(out)
}

/// What a lifelong run over processes did (`claimnav run --lifelong --json`).
#[derive(Debug, serde::Serialize)]
struct WireLifelong {
    map: String,
    lifelong: bool,
    seed: u64,
    robots: usize,
    /// Sim time run, s.
    duration_s: f64,
    /// Some task done, no stall, no collision, no double grant, every grant checked.
    success: bool,
    tasks_submitted: u64,
    tasks_done: u64,
    tasks_done_by_robot: Vec<u64>,
    tasks_failed: u64,
    throughput_per_h: f64,
    /// Timed only in process, where each leg can be driven alone: `claimnav sim --lifelong`.
    solo_throughput_per_h: Option<f64>,
    why_null: &'static str,
    task_latency_s: Option<claimnav_runner::result::Spread>,
    idle_pct: Option<f64>,
    routes_adopted: u64,
    moved_out: u64,
    nudges: u64,
    reroutes: u64,
    refused: std::collections::BTreeMap<String, u64>,
    stalled: u64,
    stalled_at_s: Option<f64>,
    /// Robots whose way ahead met a dead robot's areas with no way round (they wait).
    cut_off: Vec<u32>,
    /// Tasks done after the first agent went away.
    tasks_done_since_gone: Option<u64>,
    /// Free robots, after an agent went away, that can reach no station.
    stranded: Vec<u32>,
    api_submitted: u64,
    api_rejected: u64,
    collisions: usize,
    wall_contacts: usize,
    /// Control steps at which a robot's disc was not inside the areas it held (its agent's
    /// count).
    left_held_areas: u64,
    double_grants: u64,
    physical_overlaps: u64,
    unverified_grants: u64,
    grant_steps_checked: u64,
    dead_agents: Vec<u32>,
    transport: serde_json::Value,
}

/// Prints a lifelong run over processes from the sim's outcome and the monitor's report.
pub fn run_report(
    src: &Resolved,
    launched: &claimnav_runtime::launch::Launched,
    json: bool,
    secure: bool,
) -> Result<ExitCode> {
    let o = &launched.outcome;
    let m = &launched.monitor;
    let Some(life) = o.coordinator.as_ref().and_then(|c| c.lifelong.clone()) else {
        eprintln!(
            "error: the coordinator's report of the lifelong run never came: nothing to report"
        );
        return Ok(ExitCode::from(1));
    };
    let mut lat = claimnav_runner::result::Histogram::new();
    for &l in &life.task_latency_s {
        lat.add(l);
    }
    let hours = o.t_end_s / 3600.0;
    let r = WireLifelong {
        map: src.label.clone(),
        lifelong: true,
        seed: o.seed,
        robots: o.robots,
        duration_s: o.t_end_s,
        success: life.tasks_done > 0
            && life.stalled_at_s.is_none()
            && o.robot_contacts == 0
            && m.double_grants == 0
            && m.physical_overlaps == 0
            && m.unverified_grants == 0
            && m.grant_steps_checked > 0,
        tasks_submitted: life.tasks_submitted,
        tasks_done: life.tasks_done,
        tasks_done_by_robot: life.tasks_done_by_robot.clone(),
        tasks_failed: life.tasks_failed,
        throughput_per_h: if hours > 0.0 {
            life.tasks_done as f64 / hours
        } else {
            0.0
        },
        solo_throughput_per_h: None,
        why_null: "solo_throughput_per_h: each leg is timed alone only in process (claimnav sim --lifelong)",
        task_latency_s: claimnav_runner::result::Spread::of(&lat),
        idle_pct: (life.robot_steps > 0)
            .then(|| 100.0 * life.idle_steps as f64 / life.robot_steps as f64),
        routes_adopted: life.routes_adopted,
        moved_out: life.moved_out,
        nudges: life.nudges,
        reroutes: life.reroutes,
        refused: life.refused.iter().cloned().collect(),
        stalled: u64::from(life.stalled_at_s.is_some()),
        stalled_at_s: life.stalled_at_s,
        cut_off: life.cut_off.clone(),
        tasks_done_since_gone: life.tasks_done_since_gone,
        stranded: life.stranded.clone(),
        api_submitted: life.api_submitted,
        api_rejected: life.api_rejected,
        collisions: o.robot_contacts,
        wall_contacts: o.wall_contacts,
        left_held_areas: o
            .agents
            .iter()
            .flatten()
            .map(|a| u64::from(a.left_held_steps))
            .sum(),
        double_grants: m.double_grants,
        physical_overlaps: m.physical_overlaps,
        unverified_grants: m.unverified_grants,
        grant_steps_checked: m.grant_steps_checked,
        dead_agents: o.dead_agents.clone(),
        transport: crate::report::launched_transport_json(launched, secure)?,
    };
    if json {
        emit_json(serde_json::to_value(&r)?)?;
    } else {
        emit(&format!(
            "{} (claim over processes, {} robots, seed {}, lifelong {:.0} s): {} — {} tasks done ({:.0}/h), latency median {} s, idle {} %, {} moved out, {} rerouted, {} collisions, {} double grants, {} stalls{}",
            r.map,
            r.robots,
            r.seed,
            r.duration_s,
            if r.success { "success" } else { "FAILED" },
            r.tasks_done,
            r.throughput_per_h,
            r.task_latency_s
                .map_or_else(|| "n/a".to_owned(), |s| format!("{:.1}", s.median)),
            r.idle_pct
                .map_or_else(|| "n/a".to_owned(), |x| format!("{x:.1}")),
            r.moved_out,
            r.reroutes,
            r.collisions,
            r.double_grants,
            r.stalled,
            if r.dead_agents.is_empty() {
                String::new()
            } else {
                format!(", agents gone: {:?}", r.dead_agents)
            },
        ))?;
    }
    Ok(if r.success {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
