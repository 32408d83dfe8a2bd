//! `claimnav verify`: the claim policy's safety and progress over random or all instances.

use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use claimnav_coordinator::lifelong::verify as lifelong;
use claimnav_coordinator::{ClaimParams, PolicyVariant, instance, verify};

use crate::args::{PolicyArg, VerifyArgs};
use crate::{emit, emit_json, scenario};

/// Exhaustive verification refuses to start beyond this many start/goal combinations.
const MAX_EXHAUSTIVE_INSTANCES: u64 = 50_000_000;

pub fn run(a: VerifyArgs) -> Result<ExitCode> {
    let src = scenario::resolve(&a.source)?;
    let (label, map) = (&src.label, &src.map);
    let params = a.claim_ahead.apply(ClaimParams {
        n_h: a.n_h,
        n_ch: a.n_ch,
        variant: match a.policy {
            PolicyArg::Claimnav => PolicyVariant::Claimnav,
            PolicyArg::Paper => PolicyVariant::Paper,
        },
        budget_states: a.budget_states,
        partial_budget_states: a.partial_budget_states,
        sharing: a.sharing.is_on(),
        ..ClaimParams::default()
    });
    if a.robots == 0 {
        bail!("--robots must be at least 1");
    }
    if let Some(s) = a.max_seconds
        && !(s.is_finite() && s >= 0.0)
    {
        bail!("--max-seconds must be a non-negative number, not {s}");
    }
    if a.lifelong && a.policy == PolicyArg::Paper {
        bail!(
            "--lifelong verifies claimnav's policy: the paper's rebuilds claims from scratch and has no route changes to keep"
        );
    }
    if a.lifelong && a.tasks_per_robot == 0 {
        bail!("--tasks-per-robot must be at least 1");
    }
    let progress = Arc::new(verify::Progress::with_deadline(a.max_seconds));
    let (candidates, planned) = if a.exhaustive {
        let candidates = if a.stations_only {
            map.stations()
        } else {
            instance::wait_areas(map)
        };
        if candidates.len() < a.robots {
            bail!(
                "{label}: {} candidate areas for {} robots",
                candidates.len(),
                a.robots
            );
        }
        let combos = if a.lifelong {
            lifelong::exhaustive_count(candidates.len(), a.robots, a.tasks_per_robot)
        } else {
            verify::exhaustive_instance_count(candidates.len(), a.robots)
        };
        if combos > MAX_EXHAUSTIVE_INSTANCES {
            bail!(
                "{label}: {combos} start/goal combinations for {} robots over {} areas is too many to enumerate (limit {MAX_EXHAUSTIVE_INSTANCES}); use --stations-only, fewer robots, or random mode",
                a.robots,
                candidates.len()
            );
        }
        (candidates, combos)
    } else {
        let candidates = instance::candidate_areas(map);
        if candidates.len() < a.robots {
            bail!(
                "{label}: {} stations for {} robots: each robot needs its own start and goal",
                candidates.len(),
                a.robots
            );
        }
        (candidates, a.instances)
    };
    // Ctrl-C stops the verification at the next instance; the report covers what was done.
    {
        let progress = progress.clone();
        crate::on_ctrl_c(move || progress.stop.store(true, Ordering::Relaxed));
    }
    let bar = crate::cmd::bench::progress_bar(planned, "instances");
    let shown = progress.clone();
    let ticker = {
        let bar = bar.clone();
        std::thread::spawn(move || {
            while !bar.is_finished() {
                bar.set_position(shown.done.load(Ordering::Relaxed));
                std::thread::sleep(Duration::from_millis(200));
            }
        })
    };
    let mut report = if a.lifelong && a.exhaustive {
        lifelong::verify_exhaustive(
            map,
            &candidates,
            a.robots,
            a.tasks_per_robot,
            params,
            &progress,
        )
    } else if a.lifelong {
        lifelong::verify_random(
            map,
            &candidates,
            a.robots,
            a.tasks_per_robot,
            a.instances,
            a.seed,
            params,
            &progress,
        )
    } else if a.exhaustive {
        verify::verify_exhaustive(map, &candidates, a.robots, params, &progress)
    } else {
        verify::verify_random(
            map,
            &candidates,
            a.robots,
            a.instances,
            a.seed,
            params,
            &progress,
        )
    };
    bar.finish_and_clear();
    let _ = ticker.join();
    report.policy = format!("{:?}", params.variant).to_lowercase();
    if let (Some(out), Some(c)) = (&a.svg, &report.counterexample)
        && !a.lifelong
    {
        std::fs::write(out, claimnav_runner::draw::counterexample_svg(map, c))
            .with_context(|| format!("writing {}", out.display()))?;
    }
    let failed = report.safety_violations + report.deadlocks > 0;
    if a.json {
        let mut v = serde_json::to_value(&report)?;
        v["map"] = label.clone().into();
        emit_json(v)?;
    } else {
        let reasons: Vec<String> = report
            .rejected_by_reason
            .iter()
            .map(|(why, n)| format!("{n} {why}"))
            .collect();
        emit(&format!(
            "{label} ({} mode, {} policy, {} robots{}{}): {}{} instances verified, {} rejected{}, {} states explored ({} with an area shared) in {:.1} s — {} safety violations, {} deadlocks, {} undecided schedule searches",
            report.mode,
            if a.sharing.is_on() {
                report.policy.clone()
            } else {
                format!("{}, sharing off", report.policy)
            },
            report.robots,
            report.tasks_per_robot.map_or(String::new(), |k| format!(
                ", {k} tasks each, {} done",
                report.tasks_done.unwrap_or(0)
            )),
            if a.exhaustive {
                String::new()
            } else {
                format!(", seed {}", report.seed)
            },
            if report.complete {
                String::new()
            } else {
                format!(
                    "STOPPED EARLY after {} of {} planned: ",
                    progress.done.load(Ordering::Relaxed),
                    report.planned
                )
            },
            report.instances,
            report.rejected,
            if reasons.is_empty() {
                String::new()
            } else {
                format!(" ({})", reasons.join(", "))
            },
            report.states_explored,
            report.shared_states,
            report.elapsed_s,
            report.safety_violations,
            report.deadlocks,
            report
                .undecided
                .map_or("uncounted".to_owned(), |u| u.to_string())
        ))?;
        if let Some(c) = &report.counterexample {
            emit(&format!(
                "counterexample ({:?}): {}\n{}",
                c.kind,
                c.detail,
                serde_json::to_string_pretty(c)?
            ))?;
        }
    }
    Ok(if failed {
        ExitCode::from(1)
    } else if !report.complete {
        // A partial verification is not a pass.
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}
