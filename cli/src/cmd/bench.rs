//! `claimnav bench`: the paper's benchmark over threads, as Markdown tables or JSON.

use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use claimnav_runner::{Method, bench};

use crate::args::{BenchArgs, MethodChoice};
use crate::{emit, emit_json, scenario};

/// A progress bar on stderr, drawn only when stderr is a terminal.
pub fn progress_bar(total: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{elapsed_precise}} [{{bar:40}}] {{pos}}/{{len}} {what}, eta {{eta}}"
        ))
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar
}

pub fn run(a: BenchArgs) -> Result<ExitCode> {
    if a.runs == 0 {
        bail!("--runs must be at least 1");
    }
    if a.jobs == Some(0) {
        bail!("--jobs must be at least 1");
    }
    let names: Vec<String> = if a.scenario.iter().any(|s| s == "all") {
        ["s1", "s2", "s3", "s4"].map(String::from).to_vec()
    } else {
        a.scenario.clone()
    };
    let mut scenarios = Vec::new();
    let mut fleet = None;
    for name in names {
        let src = scenario::scenario(&name)?;
        let f = a.fleet.validate(&src.label, src.default_robots)?;
        scenarios.push(bench::Scenario {
            name: src.name,
            map: src.map,
            robots: f.robots,
        });
        fleet = Some(f);
    }
    let Some(fleet) = fleet else {
        bail!("give at least one --scenario");
    };
    let methods = match a.method {
        MethodChoice::Claim => vec![Method::Claim],
        MethodChoice::Exclusive => vec![Method::Exclusive],
        MethodChoice::Never => vec![Method::Never],
        MethodChoice::Joint => vec![Method::Joint],
        MethodChoice::All => vec![
            Method::Claim,
            Method::Exclusive,
            Method::Joint,
            Method::Never,
        ],
    };
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if a.lifelong.any() {
        return super::lifelong::bench(&a, scenarios, &fleet, jobs);
    }
    let mut template = claimnav_runner::RunConfig::new(1, fleet.seed);
    template.max_time_s = fleet.max_time_s;
    template.mpc = fleet.mpc;
    template.claims = fleet.claims;
    let cfg = bench::BenchConfig {
        methods,
        runs: a.runs,
        seed: fleet.seed,
        jobs,
        template,
    };
    eprintln!(
        "bench: {} scenarios × {} methods × {} runs, seeds {}..={}, {} jobs",
        scenarios.len(),
        cfg.methods.len(),
        cfg.runs,
        cfg.seed,
        cfg.seed + cfg.runs as u64 - 1,
        jobs
    );
    let total = (scenarios.len() * cfg.methods.len() * cfg.runs) as u64;
    let bar = progress_bar(total, "runs");
    let summaries = bench::run_all(&scenarios, &cfg, &|done, _| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    let md = bench::markdown(&summaries);
    if let Some(file) = &a.markdown {
        let text = format!(
            "<!-- claimnav bench, revision {}, seeds {}..={} -->\n\n{md}",
            crate::REVISION,
            cfg.seed,
            cfg.seed + cfg.runs as u64 - 1
        );
        std::fs::write(file, text).with_context(|| format!("writing {}", file.display()))?;
    }
    if a.json {
        let mut results = serde_json::Map::new();
        for s in &summaries {
            let per = results
                .entry(s.scenario.clone())
                .or_insert_with(|| serde_json::Value::Object(serde_json::Map::new()));
            per[s.method.name()] = serde_json::to_value(s)?;
        }
        emit_json(serde_json::json!({
            "seed": cfg.seed,
            "runs": cfg.runs,
            "jobs": jobs,
            "results": results,
        }))?;
    } else {
        emit(&md)?;
    }
    Ok(ExitCode::SUCCESS)
}
