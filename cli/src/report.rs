//! Printing a run: the one-line summary or the JSON object (the benchmark's metric shape, then
//! the run's details, then, for a distributed run, its transport figures), and the picture.
//! A distributed run is first put in the in-process runner's terms ([`from_processes`]) so
//! that both report through one code path.

use std::path::Path;
use std::process::ExitCode;

use anyhow::{Context, Result};
use claimnav_coordinator::Blocked;
use claimnav_map::{SemanticMap, Vec2};
use claimnav_protocol::msg::Method as WireMethod;
use claimnav_runner::result::{Method, RunResult, Samples, Stats, Unfinished};
use claimnav_runtime::sim::SimOutcome;

use crate::scenario::Resolved;
use crate::{emit, emit_json};

/// Prints one run, draws it if asked, and turns its outcome into the exit code.
pub fn run(
    src: &Resolved,
    result: &RunResult,
    svg: Option<&Path>,
    json: bool,
    transport: Option<serde_json::Value>,
) -> Result<ExitCode> {
    if let Some(out) = svg {
        std::fs::write(
            out,
            claimnav_runner::draw::trajectories_svg(&src.map, result),
        )
        .with_context(|| format!("writing {}", out.display()))?;
    }
    if json {
        let summary = claimnav_runner::bench::Summary::of(
            &src.name,
            result.method,
            result.robots,
            std::slice::from_ref(result),
        );
        let mut v = serde_json::to_value(&summary)?;
        if let (Some(obj), serde_json::Value::Object(details)) =
            (v.as_object_mut(), serde_json::to_value(result)?)
        {
            for (k, val) in details {
                obj.entry(k).or_insert(val);
            }
            obj.insert("map".into(), src.label.clone().into());
            if let Some(svg) = svg {
                obj.insert("svg".into(), svg.display().to_string().into());
            }
            if let Some(t) = transport {
                // The safety monitor's verdict at the top level.
                let m = &t["monitor"];
                obj.insert("double_grants".into(), m["double_grants"].clone());
                obj.insert("physical_overlaps".into(), m["physical_overlaps"].clone());
                // Over processes the monitor counts the steps with a shared hold.
                obj.insert("shared_holds".into(), m["shared_hold_steps"].clone());
                obj.insert("transport".into(), t);
            }
        }
        emit_json(v)?;
    } else {
        let ms = |s: Option<Stats>, f: fn(&Stats) -> f64| {
            s.as_ref()
                .map_or_else(|| "n/a".to_owned(), |s| format!("{:.2}", f(s)))
        };
        emit(&format!(
            "{} ({}, {} robots, seed {}): {} — {}/{} robots at goal{}, {} collisions, {} infeasible solves, T_mpc median {} ms (p99 {})",
            src.label,
            result.method.name(),
            result.robots,
            result.seed,
            if result.success { "success" } else { "FAILED" },
            result.robots_done,
            result.robots,
            result
                .makespan_s
                .map_or(String::new(), |t| format!(" in {t:.1} s of simulated time")),
            result.collisions,
            result.infeasible_solves,
            ms(result.t_mpc_ms, |s| s.median),
            ms(result.t_mpc_ms, |s| s.p99),
        ))?;
        if let Some(t) = transport {
            let num = |v: &serde_json::Value| {
                v.as_f64()
                    .map_or_else(|| "n/a".to_owned(), |x| format!("{x:.2}"))
            };
            emit(&format!(
                "  {} processes, {} messages ({} bytes), pose→command p50 {} ms / p99 {} ms, agent CPU {} s avg, {} s of wall time",
                t["processes"],
                t["messages"],
                t["bytes"],
                num(&t["pose_to_command_ms"]["p50"]),
                num(&t["pose_to_command_ms"]["p99"]),
                num(&t["agent_cpu_s"]["avg"]),
                num(&t["wall_time_s"]),
            ))?;
        }
        if let Some(svg) = svg {
            emit(&format!("  trajectories drawn to {}", svg.display()))?;
        }
    }
    Ok(if result.success {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// The distributed run in the in-process runner's terms, so both report through one code path.
pub fn from_processes(map: &SemanticMap, o: &SimOutcome) -> RunResult {
    let agents: Vec<_> = o.agents.iter().flatten().collect();
    let t_mpc: Vec<f64> = agents
        .iter()
        .flat_map(|a| a.t_mpc_ms.iter().copied())
        .collect();
    let t_total: Vec<f64> = agents
        .iter()
        .flat_map(|a| a.t_total_ms.iter().copied())
        .collect();
    let robots_done = o.arrival_s.iter().filter(|a| a.is_some()).count();
    let makespan_s = (robots_done == o.robots)
        .then(|| o.arrival_s.iter().flatten().copied().reduce(f64::max))
        .flatten();
    let trajectories: Vec<Vec<Vec2>> = o
        .trajectories
        .iter()
        .map(|t| t.iter().map(|p| Vec2::new(p[0], p[1])).collect())
        .collect();
    // Where each robot ended by the coordinator's claims, if its report came.
    let ends = o
        .coordinator
        .as_ref()
        .map(|c| c.robots.as_slice())
        .unwrap_or_default();
    let name = |a: u32| map.areas.get(a as usize).map(|x| x.name.clone());
    let unfinished: Vec<Unfinished> = (0..o.robots)
        .filter(|&i| o.arrival_s[i].is_none())
        .filter_map(|i| {
            let p = *trajectories.get(i)?.last()?;
            let end = ends.get(i);
            let area = end.and_then(|e| name(e.area)).unwrap_or_else(|| {
                map.areas
                    .iter()
                    .filter(|a| claimnav_map::geometry::convex_contains(&a.polygon, p))
                    .map(|a| a.name.clone())
                    .next_back()
                    .unwrap_or_default()
            });
            Some(Unfinished {
                robot: i,
                held_to: end.and_then(|e| name(e.held_to_area)),
                area,
                goal: o.goals.get(i).cloned().unwrap_or_default(),
                x_m: p.x,
                y_m: p.y,
                heading_rad: None,
                agent_gone: o.dead_agents.contains(&(i as u32)),
                blocked_by_gone_agent: match end {
                    Some(e) if e.needs_gone => Blocked::Directly,
                    Some(e) if e.behind_gone => Blocked::Behind,
                    _ => Blocked::No,
                },
            })
        })
        .collect();
    let stranded = unfinished
        .iter()
        .filter(|u| !u.agent_gone && u.blocked_by_gone_agent == Blocked::No)
        .count();
    let mut by_size = std::collections::BTreeMap::new();
    if !t_mpc.is_empty() {
        by_size.insert(1, t_mpc.clone());
    }
    let (start_m, end_m) = claimnav_runner::result::ends(&trajectories);
    RunResult {
        recording: None,
        start_m,
        end_m,
        seed: o.seed,
        method: match o.method {
            WireMethod::Claim => Method::Claim,
            WireMethod::Never => Method::Never,
        },
        robots: o.robots,
        starts: o.starts.clone(),
        goals: o.goals.clone(),
        success: robots_done == o.robots && o.robot_contacts == 0,
        robots_done,
        collisions: o.robot_contacts,
        wall_contacts: o.wall_contacts,
        infeasible_solves: agents.iter().map(|a| a.infeasible_solves as usize).sum(),
        capped_solves: agents.iter().map(|a| a.capped_solves as usize).sum(),
        left_held_areas: if o.method == WireMethod::Claim {
            agents.iter().map(|a| a.left_held_steps as usize).sum()
        } else {
            0
        },
        largest_group_mean: o.coordinator.as_ref().and_then(|c| c.largest_group_mean),
        t_mpc_ms: Stats::of(&t_mpc),
        // The agents report wall-clock MPC time only.
        t_solver_ms: None,
        t_total_ms: Stats::of(&t_total),
        t_mpc_by_group_size_ms: Stats::of_each(&by_size),
        arrival_s: o.arrival_s.clone(),
        makespan_s,
        unfinished,
        stranded,
        samples: Samples {
            t_mpc_ms: t_mpc,
            t_total_ms: t_total,
            t_mpc_by_group_size_ms: by_size,
            t_mpc_follower_ms: Vec::new(),
        },
        trajectories,
        contact_points: o
            .contact_points
            .iter()
            .map(|p| Vec2::new(p[0], p[1]))
            .collect(),
        // Not measured over processes: the solo runs are the in-process runner's (`claimnav sim`
        // on the same scenario and seed gives them).
        t_solo_s: vec![None; o.robots],
        delay_pct: None,
        // Not measured over processes: the sim knows no claims (the in-process run of the same
        // scenario and seed gives them).
        wait_s: vec![None; o.robots],
        waits: Vec::new(),
        shared_holds: None,
        nudges: None,
        t_mpc_follower_ms: None,
    }
}

/// [`transport_json`] of a run `claimnav run` launched, with what the launcher saw: the safety
/// monitor's report, the hostile messages and the impostor, the coordinator restarts, and the
/// Zenoh router's cost (the router counted among the processes).
pub fn launched_transport_json(
    l: &claimnav_runtime::launch::Launched,
    secure: bool,
) -> serde_json::Result<serde_json::Value> {
    let mut t = transport_json(&l.outcome);
    t["monitor"] = serde_json::to_value(&l.monitor)?;
    t["hostile_sent"] = l.hostile_sent.into();
    t["secure"] = secure.into();
    t["router"] = serde_json::to_value(l.router)?;
    if l.router.is_some() {
        t["processes"] = (3 + l.outcome.robots).into();
    }
    t["impostor"] = serde_json::to_value(&l.impostor)?;
    t["coordinator_restarts"] = l
        .restarts
        .iter()
        .map(|(at, after)| serde_json::json!({ "at_sim_s": at, "moving_again_after_s": after }))
        .collect();
    Ok(t)
}

/// Transport figures of a distributed run.
pub fn transport_json(o: &SimOutcome) -> serde_json::Value {
    let agents: Vec<_> = o.agents.iter().flatten().collect();
    let messages = o.sim_messages_sent
        + o.coordinator.as_ref().map_or(0, |c| c.messages_sent)
        + agents.iter().map(|a| a.messages_sent).sum::<u64>();
    let bytes = o.sim_bytes_sent
        + o.coordinator.as_ref().map_or(0, |c| c.bytes_sent)
        + agents.iter().map(|a| a.bytes_sent).sum::<u64>();
    let cpu: Vec<f64> = agents.iter().filter_map(|a| a.cpu_s).collect();
    let rss: Vec<f64> = agents.iter().filter_map(|a| a.rss_max_mb).collect();
    let lat = Stats::of(&o.latency_ms);
    serde_json::json!({
        "processes": 2 + o.robots,
        "messages": messages,
        "bytes": bytes,
        "pose_to_command_ms": lat.map(|l| serde_json::json!({ "p50": l.median, "p99": l.p99, "max": l.max })),
        "agent_cpu_s": Stats::of(&cpu),
        "agent_cpu_pct_of_wall": Stats::of(&cpu.iter().map(|c| 100.0 * c / o.wall_time_s.max(1e-9)).collect::<Vec<_>>()),
        "coordinator_cpu_s": o.coordinator.as_ref().and_then(|c| c.cpu_s),
        "sim_cpu_s": o.sim_cpu_s,
        "reports_missing": o.agents.iter().filter(|a| a.is_none()).count() + usize::from(o.coordinator.is_none()),
        "late_commands": o.late_commands,
        // Of the commands the sim waited for (one a live robot a step), those that missed
        // their control period (none in lockstep, which waits for every one).
        "late_steps_pct": (o.commands_awaited > 0)
            .then(|| 100.0 * o.late_commands as f64 / o.commands_awaited as f64),
        "agent_rss_max_mb": Stats::of(&rss),
        "coordinator_rss_max_mb": o.coordinator.as_ref().and_then(|c| c.rss_max_mb),
        "sim_rss_max_mb": o.sim_rss_max_mb,
        "dead_agents": o.dead_agents,
        "revived_agents": o.revived_agents,
        "rejected_messages": o.sim_rejected_messages
            + o.coordinator.as_ref().map_or(0, |c| c.rejected_messages)
            + agents.iter().map(|a| a.rejected_messages).sum::<u64>(),
        "faults_dropped": o.sim_faults_dropped
            + o.coordinator.as_ref().map_or(0, |c| c.faults_dropped)
            + agents.iter().map(|a| a.faults_dropped).sum::<u64>(),
        "wall_time_s": o.wall_time_s,
        "sim_time_s": o.t_end_s,
        "ros": o.ros_odometry_sent.map(|odometry| {
            let sum = |f: fn(&claimnav_protocol::msg::RosBaseReport) -> u64| {
                agents.iter().filter_map(|a| a.ros.as_ref()).map(f).sum::<u64>()
            };
            serde_json::json!({
                "odometry_sent": odometry,
                "poses_received": sum(|r| r.poses_received),
                "poses_refused": sum(|r| r.poses_refused),
                "pose_timeouts": sum(|r| r.pose_timeouts),
                "twists_sent": sum(|r| r.twists_sent),
                "stops_sent": sum(|r| r.stops_sent),
            })
        }),
    })
}
