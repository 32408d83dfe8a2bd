//! The paper's benchmark: scenarios × runs × methods, the paper's metrics per (scenario, method),
//! Markdown tables laid out like the paper's with its figures beside ours.
//!
//! Run `r` of a scenario uses seed `seed + r` for every method, so the methods meet the same
//! instances.

use std::collections::BTreeMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use claimnav_map::SemanticMap;
use serde::Serialize;

use crate::closed_loop::{RunConfig, RunError, run};
use crate::result::{Method, RunResult, Stats, mean};

/// min / avg / max of a sample (`None` when it is empty).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Range {
    pub min: f64,
    pub avg: f64,
    pub max: f64,
}

impl Range {
    pub fn of(xs: &[f64]) -> Option<Self> {
        let s = Stats::of(xs)?;
        Some(Self {
            min: s.min,
            avg: s.avg,
            max: s.max,
        })
    }
}

/// The paper's metrics over a set of runs of one (scenario, method).
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub method: Method,
    pub robots: usize,
    pub runs: usize,
    /// Runs in which every robot reached its goal with no robot–robot collision, % (`None`
    /// with no run: so for every percentage).
    pub success_pct: Option<f64>,
    /// Runs with at least one infeasible or time-capped solve, %.
    pub infeasible_pct: Option<f64>,
    /// Runs with at least one robot–robot collision, %.
    pub collision_pct: Option<f64>,
    /// Runs in which a robot touched a wall or left the map, %.
    pub wall_contact_pct: Option<f64>,
    /// Sim steps, summed over runs, in which a robot's disc was outside the areas it held
    /// (`claim` only; must be 0).
    pub left_held_area_steps: usize,
    /// Mean over runs of the run's mean largest coordinating group `|F|` (runs that observed
    /// no control cycle do not count; `None` if none did).
    pub largest_group_mean: Option<f64>,
    /// Per control step over all runs (`joint`: per group solve), ms; `None` with no sample.
    pub t_mpc_ms: Option<Stats>,
    pub t_total_ms: Option<Stats>,
    /// `t_mpc_ms` by the number of robots in the QP.
    pub t_mpc_by_group_size_ms: BTreeMap<usize, Stats>,
    /// `t_mpc_ms` of the steps in which a robot followed another, ms (`None`: nobody did).
    pub t_mpc_follower_ms: Option<Stats>,
    /// Each robot's task completion time (its arrival), over the successful runs, s; `null`
    /// when no run succeeded.
    pub t_task_s: Option<Range>,
    /// Each robot's task time driving alone (`t_solo_s`), over the successful runs, s.
    pub t_solo_s: Option<Range>,
    /// `100 × (mean T_1 / mean t_solo − 1)` over the successful runs' robots that arrived
    /// both ways: the delay against each robot driving alone (issue 11's measure).
    pub delay_pct: Option<f64>,
    /// Each robot's time stopped or braking for want of a grant, over the successful runs, s
    /// (`None` for methods without grants).
    pub wait_s: Option<Range>,
    /// The areas waited for in the successful runs, longest total first, with how often.
    pub waits: Vec<crate::waits::AreaWait>,
    /// Each robot's wait in the successful runs by cause (mean over robots), s.
    pub wait_by_cause_s: Option<crate::waits::ByCause>,
    /// Control steps with an area held by two robots at once, summed over runs (`None`
    /// without claims).
    pub shared_holds: Option<usize>,
    /// Seeds of the runs that did not succeed.
    pub failed_seeds: Vec<u64>,
}

fn pct(count: usize, of: usize) -> Option<f64> {
    (of > 0).then(|| 100.0 * count as f64 / of as f64)
}

impl Summary {
    pub fn of(scenario: &str, method: Method, robots: usize, runs: &[RunResult]) -> Self {
        let count = |f: &dyn Fn(&RunResult) -> bool| runs.iter().filter(|r| f(r)).count();
        let all = |f: &dyn Fn(&RunResult) -> &Vec<f64>| -> Vec<f64> {
            runs.iter().flat_map(|r| f(r).iter().copied()).collect()
        };
        let mut by_size: BTreeMap<usize, Vec<f64>> = BTreeMap::new();
        for r in runs {
            for (size, v) in &r.samples.t_mpc_by_group_size_ms {
                by_size.entry(*size).or_default().extend(v);
            }
        }
        let arrivals: Vec<f64> = runs
            .iter()
            .filter(|r| r.success)
            .flat_map(|r| r.arrival_s.iter().flatten().copied())
            .collect();
        Self {
            scenario: scenario.to_owned(),
            method,
            robots,
            runs: runs.len(),
            success_pct: pct(count(&|r| r.success), runs.len()),
            infeasible_pct: pct(
                count(&|r| r.infeasible_solves + r.capped_solves > 0),
                runs.len(),
            ),
            collision_pct: pct(count(&|r| r.collisions > 0), runs.len()),
            wall_contact_pct: pct(count(&|r| r.wall_contacts > 0), runs.len()),
            left_held_area_steps: runs.iter().map(|r| r.left_held_areas).sum(),
            largest_group_mean: mean(
                &runs
                    .iter()
                    .filter_map(|r| r.largest_group_mean)
                    .collect::<Vec<_>>(),
            ),
            t_mpc_ms: Stats::of(&all(&|r| &r.samples.t_mpc_ms)),
            t_total_ms: Stats::of(&all(&|r| &r.samples.t_total_ms)),
            t_mpc_by_group_size_ms: Stats::of_each(&by_size),
            t_mpc_follower_ms: Stats::of(&all(&|r| &r.samples.t_mpc_follower_ms)),
            t_task_s: Range::of(&arrivals),
            t_solo_s: Range::of(
                &runs
                    .iter()
                    .filter(|r| r.success)
                    .flat_map(|r| r.t_solo_s.iter().flatten().copied())
                    .collect::<Vec<_>>(),
            ),
            delay_pct: {
                let (a, s): (Vec<Option<f64>>, Vec<Option<f64>>) = runs
                    .iter()
                    .filter(|r| r.success)
                    .flat_map(|r| r.arrival_s.iter().copied().zip(r.t_solo_s.iter().copied()))
                    .unzip();
                crate::closed_loop::delay_pct(&a, &s)
            },
            wait_s: Range::of(
                &runs
                    .iter()
                    .filter(|r| r.success)
                    .flat_map(|r| r.wait_s.iter().flatten().copied())
                    .collect::<Vec<_>>(),
            ),
            waits: crate::waits::merge(
                runs.iter()
                    .filter(|r| r.success)
                    .map(|r| r.waits.as_slice()),
            ),
            shared_holds: runs
                .iter()
                .map(|r| r.shared_holds)
                .sum::<Option<usize>>()
                .filter(|_| !runs.is_empty()),
            failed_seeds: runs.iter().filter(|r| !r.success).map(|r| r.seed).collect(),
            wait_by_cause_s: None,
        }
        .with_causes(runs)
    }

    fn with_causes(mut self, runs: &[RunResult]) -> Self {
        let measured: usize = runs
            .iter()
            .filter(|r| r.success)
            .map(|r| r.wait_s.iter().flatten().count())
            .sum();
        self.wait_by_cause_s = crate::waits::ByCause::per_robot(&self.waits, measured);
        self
    }
}

/// One scenario of a benchmark.
#[derive(Debug)]
pub struct Scenario {
    pub name: String,
    pub map: SemanticMap,
    pub robots: usize,
}

/// What to run.
#[derive(Debug, Clone)]
pub struct BenchConfig {
    pub methods: Vec<Method>,
    pub runs: usize,
    pub seed: u64,
    /// Runs in parallel (one thread each).
    pub jobs: usize,
    /// Run configuration template (its method, robots and seed are replaced per run).
    pub template: RunConfig,
}

/// (scenario, method, run) indices.
type Job = (usize, usize, usize);

/// Runs every (scenario, method, run), spread over `jobs` threads; `progress` is called after
/// each finished run with (done, total). Results in (scenario, method) order.
pub fn run_all(
    scenarios: &[Scenario],
    cfg: &BenchConfig,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<Summary>, RunError> {
    // Jobs interleave the methods so that parallel threads mix heavy and light runs.
    let jobs: Vec<Job> = (0..scenarios.len())
        .flat_map(|s| {
            (0..cfg.runs).flat_map(move |r| (0..cfg.methods.len()).map(move |m| (s, m, r)))
        })
        .collect();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<BTreeMap<Job, Result<RunResult, RunError>>> = Mutex::new(BTreeMap::new());
    std::thread::scope(|scope| {
        for _ in 0..cfg.jobs.clamp(1, jobs.len().max(1)) {
            scope.spawn(|| {
                while let Some(&(s, m, r)) = jobs.get(next.fetch_add(1, Ordering::Relaxed)) {
                    let sc = &scenarios[s];
                    let seed = cfg.seed + r as u64;
                    let run_cfg = RunConfig {
                        method: cfg.methods[m],
                        robots: sc.robots,
                        seed,
                        sim: claimnav_sim::SimParams {
                            seed,
                            ..cfg.template.sim
                        },
                        // The solo bound is the instance's, not the method's: run once.
                        solo: m == 0,
                        ..cfg.template
                    };
                    let out = run(&sc.map, &run_cfg);
                    if let Ok(mut map) = results.lock() {
                        map.insert((s, m, r), out);
                    }
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1, jobs.len());
                }
            });
        }
    });
    let mut results = results.into_inner().unwrap_or_else(|e| e.into_inner());
    // The first method's runs measured each instance's solo times: the others share them.
    let solo: BTreeMap<(usize, usize), Vec<Option<f64>>> = results
        .iter()
        .filter(|((_, m, _), _)| *m == 0)
        .filter_map(|(&(s, _, r), res)| Some(((s, r), res.as_ref().ok()?.t_solo_s.clone())))
        .collect();
    for (&(s, m, r), res) in results.iter_mut() {
        if let (true, Ok(run), Some(t)) = (m > 0, res.as_mut(), solo.get(&(s, r))) {
            run.t_solo_s = t.clone();
            run.delay_pct = crate::closed_loop::delay_pct(&run.arrival_s, &run.t_solo_s);
        }
    }
    let mut out = Vec::new();
    for (s, sc) in scenarios.iter().enumerate() {
        for (m, &method) in cfg.methods.iter().enumerate() {
            let mut runs = Vec::with_capacity(cfg.runs);
            for r in 0..cfg.runs {
                if let Some(res) = results.remove(&(s, m, r)) {
                    runs.push(res?);
                }
            }
            out.push(Summary::of(&sc.name, method, sc.robots, &runs));
        }
    }
    Ok(out)
}

/// The paper's figures (Tables II–VI) for S1..S4, per method.
#[derive(Debug, Clone, Copy)]
pub struct PaperRow {
    /// succ., inf., coll., %.
    pub outcome: [f64; 3],
    /// min, avg, max, ms.
    pub t_mpc_ms: [f64; 3],
    pub t_total_ms: [f64; 3],
    pub largest_group: f64,
    /// min, avg, max, s.
    pub t_task_s: [f64; 3],
}

/// The paper's row for `scenario` (s1..s4) and `method`.
pub fn paper(scenario: &str, method: Method) -> Option<PaperRow> {
    let s = match scenario {
        "s1" => 0,
        "s2" => 1,
        "s3" => 2,
        "s4" => 3,
        _ => return None,
    };
    let m = match method {
        // The paper's claims are exclusive; both our claim variants sit beside its figures.
        Method::Claim | Method::Exclusive => 0,
        Method::Joint => 1,
        Method::Never => 2,
    };
    const OUTCOME: [[[f64; 3]; 3]; 4] = [
        [[100.0, 0.0, 0.0], [92.0, 2.0, 0.0], [90.0, 0.0, 10.0]],
        [[100.0, 0.0, 0.0], [48.0, 2.0, 10.0], [48.0, 0.0, 52.0]],
        [[100.0, 0.0, 0.0], [18.0, 12.0, 33.0], [22.0, 0.0, 78.0]],
        [[100.0, 0.0, 0.0], [4.0, 16.0, 48.0], [8.0, 0.0, 92.0]],
    ];
    const T_MPC: [[[f64; 3]; 3]; 4] = [
        [
            [30.0, 53.0, 166.0],
            [29.0, 74.0, 203.0],
            [30.0, 52.0, 110.0],
        ],
        [
            [31.0, 61.0, 173.0],
            [30.0, 97.0, 326.0],
            [32.0, 58.0, 130.0],
        ],
        [
            [31.0, 71.0, 195.0],
            [30.0, 142.0, 891.0],
            [33.0, 66.0, 147.0],
        ],
        [
            [29.0, 74.0, 173.0],
            [27.0, 186.0, 1415.0],
            [30.0, 69.0, 161.0],
        ],
    ];
    const T_TOTAL: [[[f64; 3]; 3]; 4] = [
        [
            [39.0, 66.0, 173.0],
            [45.0, 119.0, 651.0],
            [39.0, 64.0, 199.0],
        ],
        [
            [42.0, 84.0, 218.0],
            [45.0, 174.0, 1461.0],
            [43.0, 76.0, 216.0],
        ],
        [
            [43.0, 104.0, 224.0],
            [49.0, 315.0, 3326.0],
            [45.0, 89.0, 211.0],
        ],
        [
            [46.0, 119.0, 254.0],
            [59.0, 424.0, 3282.0],
            [45.0, 108.0, 273.0],
        ],
    ];
    const GROUP: [[f64; 3]; 4] = [
        [1.93, 1.59, 1.0],
        [3.25, 2.27, 1.0],
        [4.84, 3.30, 1.0],
        [5.25, 4.23, 1.0],
    ];
    const T_TASK: [[[f64; 3]; 3]; 4] = [
        [[8.0, 12.2, 19.8], [6.8, 10.8, 13.8], [6.8, 10.7, 13.8]],
        [[13.8, 22.1, 33.8], [12.8, 18.6, 29.0], [12.8, 17.4, 22.8]],
        [[16.8, 28.0, 51.4], [17.2, 21.3, 32.2], [12.8, 18.4, 24.8]],
        [[23.0, 41.6, 82.8], [26.4, 26.4, 26.4], [19.8, 26.3, 34.8]],
    ];
    Some(PaperRow {
        outcome: OUTCOME[s][m],
        t_mpc_ms: T_MPC[s][m],
        t_total_ms: T_TOTAL[s][m],
        largest_group: GROUP[s][m],
        t_task_s: T_TASK[s][m],
    })
}

fn triple(v: [f64; 3], digits: usize) -> String {
    format!("[{:.d$}, {:.d$}, {:.d$}]", v[0], v[1], v[2], d = digits)
}

/// The benchmark as Markdown: one table per metric, rows the scenarios, for each method our
/// figure and the paper's side by side.
pub fn markdown(summaries: &[Summary]) -> String {
    let mut scenarios: Vec<&str> = Vec::new();
    let mut methods: Vec<Method> = Vec::new();
    for s in summaries {
        if !scenarios.contains(&s.scenario.as_str()) {
            scenarios.push(&s.scenario);
        }
        if !methods.contains(&s.method) {
            methods.push(s.method);
        }
    }
    let find = |sc: &str, m: Method| summaries.iter().find(|s| s.scenario == sc && s.method == m);
    let dash = || "—".to_owned();
    let paper_cell =
        |sc: &str, m: Method, f: &dyn Fn(PaperRow) -> String| paper(sc, m).map_or_else(dash, f);
    let mut out = String::new();
    let mut table = |title: &str,
                     unit: &str,
                     ours: &dyn Fn(&Summary) -> String,
                     theirs: &dyn Fn(PaperRow) -> String| {
        out.push_str(&format!("**{title}**\n\n| {unit} |"));
        for m in &methods {
            out.push_str(&format!(" {} (ours) | {} (paper) |", m.name(), m.name()));
        }
        out.push_str("\n|---|");
        for _ in &methods {
            out.push_str("---|---|");
        }
        out.push('\n');
        for sc in &scenarios {
            out.push_str(&format!("| {sc} |"));
            for &m in &methods {
                let o = find(sc, m).map_or_else(dash, ours);
                out.push_str(&format!(" {o} | {} |", paper_cell(sc, m, theirs)));
            }
            out.push('\n');
        }
        out.push('\n');
    };
    table(
        "Task outcome: runs succeeded, with an infeasible solve, with a collision",
        "scenario: [succ., inf., coll.] %",
        &|s| match (s.success_pct, s.infeasible_pct, s.collision_pct) {
            (Some(a), Some(b), Some(c)) => triple([a, b, c], 0),
            _ => dash(),
        },
        &|p| triple(p.outcome, 0),
    );
    table(
        "Largest coordinating group |F| (mean)",
        "scenario",
        &|s| {
            s.largest_group_mean
                .map_or_else(dash, |g| format!("{g:.2}"))
        },
        &|p| format!("{:.2}", p.largest_group),
    );
    table(
        "T_mpc per control step: ours [min, avg, median, p99, max], the paper's [min, avg, max]",
        "scenario (ms)",
        &|s| s.t_mpc_ms.as_ref().map_or_else(dash, stats5),
        &|p| triple(p.t_mpc_ms, 0),
    );
    table(
        "T_total per control cycle: ours [min, avg, median, p99, max], the paper's [min, avg, max]",
        "scenario (ms)",
        &|s| s.t_total_ms.as_ref().map_or_else(dash, stats5),
        &|p| triple(p.t_total_ms, 0),
    );
    table(
        "Task completion time T_1 of each robot, successful runs [min, avg, max]",
        "scenario (s)",
        &|s| {
            s.t_task_s
                .map_or_else(dash, |r| triple([r.min, r.avg, r.max], 1))
        },
        &|p| triple(p.t_task_s, 1),
    );
    table(
        "Delay against each robot driving alone: delay_pct, % (mean T_1 alone, s); no paper figure",
        "scenario",
        &|s| match (s.delay_pct, s.t_solo_s) {
            (Some(d), Some(t)) => format!("{d:.0} ({:.1})", t.avg),
            _ => dash(),
        },
        &|_| dash(),
    );
    table(
        "Waiting for a grant: each robot's wait_s [avg, max], s; no paper figure",
        "scenario",
        &|s| {
            s.wait_s
                .map_or_else(dash, |w| format!("[{:.1}, {:.1}]", w.avg, w.max))
        },
        &|_| dash(),
    );
    table(
        "Same-direction following: control steps with an area shared (summed over runs); T_mpc of a follower's steps [median, p99], ms; no paper figure",
        "scenario",
        &|s| match (s.shared_holds, s.t_mpc_follower_ms) {
            (Some(n), Some(t)) => format!("{n}; [{:.2}, {:.2}]", t.median, t.p99),
            (Some(n), None) => format!("{n}; —"),
            _ => dash(),
        },
        &|_| dash(),
    );
    table(
        "Why robots waited: per robot, held by one going the same way / held early (by one two or more areas short of it) / held by one in or next to it going another way / free but not granted, s; no paper figure",
        "scenario",
        &|s| {
            s.wait_by_cause_s.map_or_else(dash, |c| {
                format!(
                    "{:.1} / {:.1} / {:.1} / {:.1}",
                    c.held_same_way_s, c.held_early_s, c.held_other_way_s, c.not_granted_s
                )
            })
        },
        &|_| dash(),
    );
    // Where the waits are: the breakdown that says which rule costs the most.
    let waited: Vec<&Summary> = summaries.iter().filter(|s| !s.waits.is_empty()).collect();
    if !waited.is_empty() {
        out.push_str(
            "**Where robots waited for a grant: the areas with the longest total wait over the \
             successful runs, s (episodes)**\n\n| scenario | method | areas |\n|---|---|---|\n",
        );
        for s in waited {
            out.push_str(&format!(
                "| {} | {} | {} |\n",
                s.scenario,
                s.method.name(),
                crate::waits::longest(&s.waits, 5)
            ));
        }
        out.push('\n');
    }
    // T_mpc by group size: how the joint baseline's one QP per group grows.
    let grouped: Vec<&Summary> = summaries
        .iter()
        .filter(|s| s.t_mpc_by_group_size_ms.len() > 1)
        .collect();
    let largest = grouped
        .iter()
        .flat_map(|s| s.t_mpc_by_group_size_ms.keys().copied())
        .max()
        .unwrap_or(0);
    if !grouped.is_empty() {
        out.push_str("**T_mpc by robots in one QP: median (p99), ms**\n\n| scenario | method |");
        for size in 1..=largest {
            out.push_str(&format!(" {size} |"));
        }
        out.push_str("\n|---|---|");
        for _ in 1..=largest {
            out.push_str("---|");
        }
        out.push('\n');
        for s in grouped {
            out.push_str(&format!("| {} | {} |", s.scenario, s.method.name()));
            for size in 1..=largest {
                match s.t_mpc_by_group_size_ms.get(&size) {
                    Some(st) => out.push_str(&format!(" {:.1} ({:.1}) |", st.median, st.p99)),
                    None => out.push_str(" — |"),
                }
            }
            out.push('\n');
        }
        out.push('\n');
    }
    out
}

fn stats5(s: &Stats) -> String {
    format!(
        "[{:.2}, {:.2}, {:.2}, {:.2}, {:.2}]",
        s.min, s.avg, s.median, s.p99, s.max
    )
}
