//! The `claimnav` command line: the commands over the pure cores. Composition lives here (above
//! `map` and `coordinator`); nothing depends on this crate.

pub mod bench;
pub mod closed_loop;
pub mod launch;

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use claimnav_coordinator::{ClaimParams, PolicyVariant, feasibility, instance, verify};
use claimnav_map::SemanticMap;
use clap::{Args, Parser, Subcommand, ValueEnum};

#[derive(Debug, Parser)]
#[command(
    name = "claimnav",
    version,
    about = "Fleet navigation by area claims: maps, claim policy, verification"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Check, render or route on a map file.
    #[command(subcommand)]
    Map(MapCommand),
    /// Verify the claim policy: safety (no area held twice) and progress (no deadlock).
    Verify(VerifyArgs),
    /// Run one closed-loop simulation in this process: claims, one MPC per robot, the simulator.
    Sim(SimArgs),
    /// The paper's benchmark: scenarios × runs × methods, Markdown tables beside the paper's.
    Bench(BenchArgs),
    /// The main job: a fleet as separate processes on this host (coordinator, sim, one agent
    /// per robot, over Zenoh); stops every process it started.
    Run(RunArgs),
    /// The coordinator process: serves the map and tasks, grants claims.
    Coordinator(CoordinatorArgs),
    /// One robot's agent process: its MPC, configured from its grants.
    Agent(AgentArgs),
}

/// Zenoh endpoints and the fleet's name, for the process subcommands.
#[derive(Debug, Args)]
pub struct NetArgs {
    /// Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (default: a free loopback port).
    #[arg(long)]
    pub listen: Vec<String>,
    /// Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447.
    #[arg(long)]
    pub connect: Vec<String>,
    /// The fleet's name: the key-space prefix of one run's processes.
    #[arg(long, default_value = "default", env = "CLAIMNAV_FLEET")]
    pub fleet: String,
    /// Inject faults into what this process sends (see `claimnav run --help`).
    #[arg(long)]
    pub faults: Option<claimnav_runtime::faults::FaultSpec>,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub source: MapSource,
    /// Robots (default: 3, 6, 9, 12 for s1..s4).
    #[arg(long)]
    pub robots: Option<usize>,
    /// claim or never (joint is a central planner: `claimnav sim --method joint`).
    #[arg(long, value_enum, default_value_t = MethodArg::Claim)]
    pub method: MethodArg,
    #[arg(long, default_value_t = 1, env = "CLAIMNAV_SEED")]
    pub seed: u64,
    #[arg(long, default_value_t = 180.0)]
    pub max_time_s: f64,
    #[arg(long, default_value_t = claimnav_agent::MpcParams::default().iterations)]
    pub mpc_iterations: usize,
    /// Pace the sim at wall-clock 5 Hz instead of lockstep (not reproducible).
    #[arg(long)]
    pub realtime: bool,
    /// Inject faults into every process's messages, seeded: comma-separated `drop=P`, `dup=P`,
    /// `delay=P:MSms`, `reorder=P`, `keys=CLASS+…` (pose, cmd, progress, grant, report, hello,
    /// finished; default every key), `seed=N`. Example: `drop=0.2,dup=0.05`.
    #[arg(long)]
    pub faults: Option<claimnav_runtime::faults::FaultSpec>,
    /// Kill the coordinator at this sim time (s) and start a new one on the same endpoint
    /// (repeatable).
    #[arg(long, value_name = "SIM_TIME_S")]
    pub kill_coordinator_at: Vec<f64>,
    /// Kill an agent process at a sim time: `ROBOT@SIM_TIME_S` (repeatable).
    #[arg(long, value_name = "ROBOT@S")]
    pub kill_agent: Vec<String>,
    /// Pause an agent process (SIGSTOP, then SIGCONT): `ROBOT@SIM_TIME_S:PAUSE_S` (repeatable).
    #[arg(long, value_name = "ROBOT@S:FOR")]
    pub pause_agent: Vec<String>,
    /// Publish this many hostile messages per second onto every key during the run (random
    /// bytes, stale or misaddressed grants, impossible progress, poses off the map, …).
    #[arg(long, default_value_t = 0.0, value_name = "PER_S")]
    pub hostile: f64,
    #[arg(long)]
    pub json: bool,
    #[arg(long)]
    pub svg: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct CoordinatorArgs {
    #[command(flatten)]
    pub source: MapSource,
    #[arg(long)]
    pub robots: Option<usize>,
    #[arg(long, value_enum, default_value_t = MethodArg::Claim)]
    pub method: MethodArg,
    #[arg(long, default_value_t = 1, env = "CLAIMNAV_SEED")]
    pub seed: u64,
    #[arg(long, default_value_t = 180.0)]
    pub max_time_s: f64,
    #[command(flatten)]
    pub net: NetArgs,
}

#[derive(Debug, Args)]
pub struct AgentArgs {
    /// The robot this agent drives (0-based).
    #[arg(long)]
    pub id: u32,
    #[arg(long, default_value_t = claimnav_agent::MpcParams::default().iterations)]
    pub mpc_iterations: usize,
    /// How long to wait for the coordinator, for the sim's first pose or for a grant, s.
    #[arg(long, default_value_t = 30.0)]
    pub patience_s: f64,
    #[command(flatten)]
    pub net: NetArgs,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodChoice {
    Claim,
    Never,
    Joint,
    /// claim, joint and never.
    All,
}

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Scenarios (s1, s2, s3, s4, any file stem under `scenarios/`), comma-separated, or `all`
    /// for s1..s4.
    #[arg(long, value_delimiter = ',', default_value = "all")]
    pub scenario: Vec<String>,
    /// Runs per scenario and method (run r uses seed + r, the same instance for every method).
    #[arg(long, default_value_t = 50)]
    pub runs: usize,
    #[arg(long, value_enum, default_value_t = MethodChoice::All)]
    pub method: MethodChoice,
    #[arg(long, default_value_t = 1, env = "CLAIMNAV_SEED")]
    pub seed: u64,
    /// Robots per run (default: 3, 6, 9, 12 for s1..s4).
    #[arg(long)]
    pub robots: Option<usize>,
    /// Runs in parallel (default: the machine's cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Sim-time limit of a run, s.
    #[arg(long, default_value_t = 180.0)]
    pub max_time_s: f64,
    /// Convex subproblems per MPC step.
    #[arg(long, default_value_t = claimnav_agent::MpcParams::default().iterations)]
    pub mpc_iterations: usize,
    /// Print JSON (per scenario and method) instead of the Markdown tables.
    #[arg(long)]
    pub json: bool,
    /// Also write the Markdown tables to this file.
    #[arg(long)]
    pub markdown: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum MethodArg {
    /// The paper's method: area claims, one single-robot MPC per robot.
    Claim,
    /// No coordination: each robot plans as if alone (the paper's `never` baseline).
    Never,
    /// The paper's earlier work: one MPC per coordinating group with robot–robot constraints.
    Joint,
}

impl From<MethodArg> for closed_loop::Method {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Claim => Self::Claim,
            MethodArg::Never => Self::Never,
            MethodArg::Joint => Self::Joint,
        }
    }
}

#[derive(Debug, Args)]
pub struct SimArgs {
    /// A scenario under `scenarios/` (in process; the sim process gets its map from the
    /// coordinator).
    #[arg(long, conflicts_with = "map", required_unless_present_any = ["map", "connect", "listen"])]
    pub scenario: Option<String>,
    /// A map file.
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Run as the sim process of a distributed run, reached over these Zenoh endpoints.
    #[arg(long)]
    pub connect: Vec<String>,
    #[arg(long)]
    pub listen: Vec<String>,
    #[arg(long, default_value = "default", env = "CLAIMNAV_FLEET")]
    pub fleet: String,
    /// Sim process: pace at wall-clock 5 Hz instead of lockstep.
    #[arg(long, env = "CLAIMNAV_REALTIME")]
    pub realtime: bool,
    /// Sim process: inject faults into what it sends (see `claimnav run --help`).
    #[arg(long)]
    pub faults: Option<claimnav_runtime::faults::FaultSpec>,
    /// Robots (default: 3, 6, 9, 12 for s1..s4).
    #[arg(long)]
    pub robots: Option<usize>,
    #[arg(long, value_enum, default_value_t = MethodArg::Claim)]
    pub method: MethodArg,
    #[arg(long, default_value_t = 1, env = "CLAIMNAV_SEED")]
    pub seed: u64,
    /// Sim-time limit of the run, s.
    #[arg(long, default_value_t = 180.0)]
    pub max_time_s: f64,
    /// Convex subproblems per MPC step (sequential convex programming iterations).
    #[arg(long, default_value_t = claimnav_agent::MpcParams::default().iterations)]
    pub mpc_iterations: usize,
    #[arg(long)]
    pub json: bool,
    /// Draw every robot's trajectory (start square, goal ring, collisions as red crosses).
    #[arg(long)]
    pub svg: Option<PathBuf>,
}

#[derive(Debug, Subcommand)]
pub enum MapCommand {
    /// Validate a map file; prints a one-line summary or the located errors.
    Check { file: PathBuf },
    /// Draw a map as SVG.
    Render {
        file: PathBuf,
        /// Output file.
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Print the shortest route between two areas.
    Route {
        file: PathBuf,
        from: String,
        to: String,
    },
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PolicyArg {
    /// claimnav's policy (Algorithm 1 with the documented fixes).
    Claimnav,
    /// Algorithm 1 as printed in the paper, for comparison.
    Paper,
}

#[derive(Debug, Args)]
pub struct MapSource {
    /// A scenario under `scenarios/` (s1, s2, s3, s4, or any file stem there).
    #[arg(long, conflicts_with = "map", required_unless_present = "map")]
    pub scenario: Option<String>,
    /// A map file.
    #[arg(long)]
    pub map: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct VerifyArgs {
    #[command(flatten)]
    pub source: MapSource,
    /// Robots per instance.
    #[arg(long, default_value_t = 3)]
    pub robots: usize,
    /// Random mode: how many feasible instances to verify.
    #[arg(long, default_value_t = 1000)]
    pub instances: u64,
    /// Seed of the random mode (instance t uses seed + t).
    #[arg(long, default_value_t = 1, env = "CLAIMNAV_SEED")]
    pub seed: u64,
    /// Explore every reachable state of every start/goal combination instead.
    #[arg(long)]
    pub exhaustive: bool,
    /// Exhaustive mode: start/goal candidates are the stations only (default: every area that
    /// allows waiting).
    #[arg(long)]
    pub stations_only: bool,
    #[arg(long, value_enum, default_value_t = PolicyArg::Claimnav)]
    pub policy: PolicyArg,
    /// Claim horizon N_ch.
    #[arg(long, default_value_t = 4)]
    pub n_ch: usize,
    /// Semantic horizon N_h.
    #[arg(long, default_value_t = 4)]
    pub n_h: usize,
    /// State budget of the schedule search (feasibility check, progress fallback).
    #[arg(long, default_value_t = feasibility::DEFAULT_BUDGET_STATES)]
    pub budget_states: usize,
    /// State budget of the schedule check that guards optional partial claims.
    #[arg(long, default_value_t = ClaimParams::default().partial_budget_states)]
    pub partial_budget_states: usize,
    /// Print one JSON object instead of a summary.
    #[arg(long)]
    pub json: bool,
    /// Draw the counterexample, if one is found, as SVG: each robot's route, what it holds at
    /// the failure, where it stands.
    #[arg(long)]
    pub svg: Option<PathBuf>,
}

/// Exhaustive verification refuses to start beyond this many start/goal combinations.
const MAX_EXHAUSTIVE_INSTANCES: u64 = 50_000_000;

/// Runs one command; the exit code is 1 when a verification found a violation.
pub fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Map(m) => map_command(m),
        Command::Verify(v) => verify_command(v),
        Command::Sim(a) => sim_command(a),
        Command::Bench(a) => bench_command(a),
        Command::Run(a) => run_command(a),
        Command::Coordinator(a) => coordinator_command(a),
        Command::Agent(a) => agent_command(a),
    }
}

/// Writes to stdout; a closed pipe (`claimnav … | head`) ends output quietly instead of panicking.
fn emit(text: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    match writeln!(out, "{text}").and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => Ok(r?),
    }
}

fn load(path: &Path) -> Result<SemanticMap> {
    Ok(SemanticMap::load(path)?)
}

/// Where `--scenario NAME` looks: `$CLAIMNAV_SCENARIOS`, `./scenarios`, then the source tree's.
pub fn scenario_path(name: &str) -> Result<PathBuf> {
    let file = if name.ends_with(".toml") {
        name.to_string()
    } else {
        format!("{name}.toml")
    };
    let mut dirs: Vec<PathBuf> = Vec::new();
    if let Ok(d) = std::env::var("CLAIMNAV_SCENARIOS") {
        dirs.push(d.into());
    }
    dirs.push("scenarios".into());
    dirs.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios"));
    for d in &dirs {
        let p = d.join(&file);
        if p.is_file() {
            return Ok(p);
        }
    }
    bail!(
        "scenario \"{name}\" not found (looked for {file} in {})",
        dirs.iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    )
}

pub fn resolve_map(src: &MapSource) -> Result<(PathBuf, SemanticMap)> {
    let path = match (&src.scenario, &src.map) {
        (Some(s), _) => scenario_path(s)?,
        (None, Some(m)) => m.clone(),
        (None, None) => bail!("give --scenario or --map"),
    };
    let map = load(&path)?;
    Ok((path, map))
}

fn map_command(cmd: MapCommand) -> Result<ExitCode> {
    match cmd {
        MapCommand::Check { file } => {
            let m = load(&file)?;
            let subs = m.areas.iter().filter(|a| a.parent.is_some()).count();
            emit(&format!(
                "{}: ok — map \"{}\": {} areas ({} sub-areas, {} stations), {} interfaces, {} boundaries, {} objectives, {} events",
                file.display(),
                m.name,
                m.areas.len(),
                subs,
                m.stations().len(),
                m.interfaces.len(),
                m.boundaries.len(),
                m.objectives.len(),
                m.events.len()
            ))?;
        }
        MapCommand::Render { file, output } => {
            let m = load(&file)?;
            std::fs::write(&output, claimnav_map::svg::render_map(&m))
                .with_context(|| format!("writing {}", output.display()))?;
            emit(&format!("wrote {}", output.display()))?;
        }
        MapCommand::Route { file, from, to } => {
            let m = load(&file)?;
            let id = |n: &str| {
                m.area_by_name(n)
                    .with_context(|| format!("{}: no area \"{n}\"", file.display()))
            };
            let r = m.route(id(&from)?, id(&to)?)?;
            let names: Vec<&str> = r.areas.iter().map(|a| m.area(*a).name.as_str()).collect();
            emit(&format!("{} ({:.2} m)", names.join(" → "), r.length_m))?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn verify_command(a: VerifyArgs) -> Result<ExitCode> {
    let (path, map) = resolve_map(&a.source)?;
    let params = ClaimParams {
        n_h: a.n_h,
        n_ch: a.n_ch,
        variant: match a.policy {
            PolicyArg::Claimnav => PolicyVariant::Claimnav,
            PolicyArg::Paper => PolicyVariant::Paper,
        },
        budget_states: a.budget_states,
        partial_budget_states: a.partial_budget_states,
    };
    if a.robots == 0 {
        bail!("--robots must be at least 1");
    }
    let mut report = if a.exhaustive {
        let candidates = if a.stations_only {
            map.stations()
        } else {
            instance::wait_areas(&map)
        };
        if candidates.len() < a.robots {
            bail!(
                "{}: {} candidate areas for {} robots",
                path.display(),
                candidates.len(),
                a.robots
            );
        }
        let combos = verify::exhaustive_instance_count(candidates.len(), a.robots);
        if combos > MAX_EXHAUSTIVE_INSTANCES {
            bail!(
                "{}: {combos} start/goal combinations for {} robots over {} areas is too many to enumerate (limit {MAX_EXHAUSTIVE_INSTANCES}); use --stations-only, fewer robots, or random mode",
                path.display(),
                a.robots,
                candidates.len()
            );
        }
        verify::verify_exhaustive(&map, &candidates, a.robots, params)
    } else {
        let candidates = instance::candidate_areas(&map);
        if candidates.len() < a.robots {
            bail!(
                "{}: {} stations for {} robots: each robot needs its own start and goal",
                path.display(),
                candidates.len(),
                a.robots
            );
        }
        verify::verify_random(&map, &candidates, a.robots, a.instances, a.seed, params)
    };
    report.policy = format!("{:?}", params.variant).to_lowercase();
    if let (Some(out), Some(c)) = (&a.svg, &report.counterexample) {
        std::fs::write(out, counterexample_svg(&map, c))
            .with_context(|| format!("writing {}", out.display()))?;
    }
    let failed = report.safety_violations + report.deadlocks > 0;
    if a.json {
        let mut v = serde_json::to_value(&report)?;
        v["map"] = serde_json::Value::String(path.display().to_string());
        emit(&serde_json::to_string_pretty(&v)?)?;
    } else {
        emit(&format!(
            "{} ({} mode, {} policy, {} robots{}): {} instances verified, {} rejected, {} states explored in {:.1} s — {} safety violations, {} deadlocks",
            path.display(),
            report.mode,
            report.policy,
            report.robots,
            if a.exhaustive {
                String::new()
            } else {
                format!(", seed {}", report.seed)
            },
            report.instances,
            report.rejected,
            report.states_explored,
            report.elapsed_s,
            report.safety_violations,
            report.deadlocks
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
    } else {
        ExitCode::SUCCESS
    })
}

/// Robot colours for drawings (colour-blind-safe palette, repeated past eight robots).
const ROBOT_COLOURS: [&str; 8] = [
    "#0072b2", "#d55e00", "#009e73", "#cc79a7", "#e69f00", "#56b4e9", "#7a5195", "#222222",
];

/// The map with a counterexample drawn on it: routes as lines, the areas each robot holds at the
/// failure filled in its colour, its position as a numbered disc, goals as rings.
pub fn counterexample_svg(map: &SemanticMap, c: &verify::Counterexample) -> String {
    use claimnav_map::svg::{Canvas, draw_map};
    let mut canvas = Canvas::for_map(map);
    draw_map(&mut canvas, map);
    let holdings = c.trace.last().map_or(&c.initial_holdings, |s| &s.holdings);
    let centre = |name: &str| map.area_by_name(name).map(|a| map.area(a).centroid);
    for (i, route) in c.routes.iter().enumerate() {
        let colour = ROBOT_COLOURS[i % ROBOT_COLOURS.len()];
        for name in holdings.get(i).into_iter().flatten() {
            if let Some(a) = map.area_by_name(name) {
                canvas.polygon(
                    &map.area(a).polygon,
                    colour,
                    colour,
                    2.0,
                    r#"fill-opacity="0.3""#,
                );
            }
        }
        let pts: Vec<claimnav_map::Vec2> = route.iter().filter_map(|n| centre(n)).collect();
        canvas.polyline(&pts, colour, 2.0, r#"stroke-dasharray="6 4""#);
        if let Some(g) = route.last().and_then(|n| centre(n)) {
            canvas.circle(g, 0.14, "none", colour);
        }
        if let Some(p) = holdings
            .get(i)
            .and_then(|h| h.first())
            .and_then(|n| centre(n))
        {
            canvas.circle(p, 0.15, colour, "#000");
            canvas.text(p, &i.to_string(), 11.0, "#fff");
        }
    }
    let (lo, hi) = map.bounds();
    canvas.text(
        claimnav_map::Vec2::new(0.5 * (lo.x + hi.x), lo.y - 0.2),
        &format!(
            "{:?} after {} crossings: {}",
            c.kind,
            c.trace.len(),
            c.detail
        ),
        12.0,
        "#b00",
    );
    canvas.finish()
}

/// The robot count of a paper scenario (s1..s4: 3, 6, 9, 12).
fn scenario_robots(name: Option<&str>) -> Option<usize> {
    match name? {
        "s1" => Some(3),
        "s2" => Some(6),
        "s3" => Some(9),
        "s4" => Some(12),
        _ => None,
    }
}

fn sim_command(a: SimArgs) -> Result<ExitCode> {
    if !a.connect.is_empty() || !a.listen.is_empty() {
        return sim_process(a);
    }
    let source = MapSource {
        scenario: a.scenario.clone(),
        map: a.map.clone(),
    };
    let (path, map) = resolve_map(&source)?;
    let robots = match a.robots.or_else(|| scenario_robots(a.scenario.as_deref())) {
        Some(r) if r > 0 => r,
        _ => bail!("give --robots (at least 1) for {}", path.display()),
    };
    let method = closed_loop::Method::from(a.method);
    if a.mpc_iterations == 0 {
        bail!("--mpc-iterations must be at least 1");
    }
    let mut cfg = closed_loop::RunConfig {
        max_time_s: a.max_time_s,
        method,
        ..closed_loop::RunConfig::new(robots, a.seed)
    };
    cfg.mpc.iterations = a.mpc_iterations;
    let result = closed_loop::run(&map, &cfg).with_context(|| path.display().to_string())?;
    let name = a.scenario.clone().unwrap_or_else(|| stem(&path));
    report_run(&map, &path, &name, &result, a.svg.as_deref(), a.json, None)
}

fn stem(path: &Path) -> String {
    path.file_stem()
        .map_or_else(String::new, |s| s.to_string_lossy().into_owned())
}

/// Prints one run (the benchmark's metric shape, then the run's details, then `extra` under
/// `transport`), draws it, and turns its outcome into the exit code.
fn report_run(
    map: &SemanticMap,
    path: &Path,
    name: &str,
    result: &closed_loop::RunResult,
    svg: Option<&Path>,
    json: bool,
    transport: Option<serde_json::Value>,
) -> Result<ExitCode> {
    if let Some(out) = svg {
        std::fs::write(out, trajectories_svg(map, result))
            .with_context(|| format!("writing {}", out.display()))?;
    }
    if json {
        let summary = bench::Summary::of(
            name,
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
            obj.insert("map".into(), path.display().to_string().into());
            if let Some(t) = transport {
                // The safety monitor's verdict at the top level (null when it did not run).
                let m = &t["monitor"];
                obj.insert("double_grants".into(), m["double_grants"].clone());
                obj.insert("physical_overlaps".into(), m["physical_overlaps"].clone());
                obj.insert("transport".into(), t);
            }
        }
        emit(&serde_json::to_string_pretty(&v)?)?;
    } else {
        emit(&format!(
            "{} ({}, {} robots, seed {}): {} — {}/{} robots home{}, {} collisions, {} infeasible solves, T_mpc median {:.2} ms (p99 {:.2})",
            path.display(),
            result.method.name(),
            result.robots,
            result.seed,
            if result.success { "success" } else { "FAILED" },
            result.robots_done,
            result.robots,
            result
                .makespan_s
                .map_or(String::new(), |t| format!(" in {t:.1} s")),
            result.collisions,
            result.infeasible_solves,
            result.t_mpc_ms.median,
            result.t_mpc_ms.p99
        ))?;
        if let Some(t) = transport {
            emit(&format!(
                "  {} processes, {} messages ({} bytes), pose→command p50 {:.2} ms / p99 {:.2} ms, agent CPU {:.2} s avg, {:.1} s wall",
                t["processes"],
                t["messages"],
                t["bytes"],
                t["pose_to_command_ms"]["p50"].as_f64().unwrap_or(f64::NAN),
                t["pose_to_command_ms"]["p99"].as_f64().unwrap_or(f64::NAN),
                t["agent_cpu_s"]["avg"].as_f64().unwrap_or(f64::NAN),
                t["wall_time_s"].as_f64().unwrap_or(f64::NAN),
            ))?;
        }
    }
    Ok(if result.success {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn wire_method(m: MethodArg) -> Result<claimnav_protocol::msg::Method> {
    Ok(match m {
        MethodArg::Claim => claimnav_protocol::msg::Method::Claim,
        MethodArg::Never => claimnav_protocol::msg::Method::Never,
        MethodArg::Joint => bail!(
            "joint plans each group centrally, not one process per robot: run it in process with `claimnav sim --method joint`"
        ),
    })
}

fn run_command(a: RunArgs) -> Result<ExitCode> {
    let (path, map) = resolve_map(&a.source)?;
    let robots = match a
        .robots
        .or_else(|| scenario_robots(a.source.scenario.as_deref()))
    {
        Some(r) if r > 0 => r,
        _ => bail!("give --robots (at least 1) for {}", path.display()),
    };
    if a.mpc_iterations == 0 {
        bail!("--mpc-iterations must be at least 1");
    }
    // Fail here, not in a child, on an instance that cannot be drawn.
    claimnav_coordinator::instance::draw_feasible(
        &map,
        robots,
        a.seed,
        ClaimParams::default().budget_states,
    )
    .with_context(|| path.display().to_string())?;
    let mut events: Vec<launch::ProcessFault> = a
        .kill_coordinator_at
        .iter()
        .map(|&at_s| launch::ProcessFault::RestartCoordinator { at_s })
        .collect();
    for k in &a.kill_agent {
        events.push(launch::parse_agent_fault(k, false)?);
    }
    for p in &a.pause_agent {
        events.push(launch::parse_agent_fault(p, true)?);
    }
    for e in &events {
        if let launch::ProcessFault::KillAgent { robot, .. }
        | launch::ProcessFault::PauseAgent { robot, .. } = e
            && *robot >= robots
        {
            bail!("agent {robot}: the run has robots 0..{}", robots - 1);
        }
    }
    let l = launch::Launch {
        map_path: path.clone(),
        robots,
        seed: a.seed,
        method: wire_method(a.method)?,
        max_time_s: a.max_time_s,
        mpc_iterations: a.mpc_iterations,
        realtime: a.realtime,
        faults: a.faults.clone(),
        events,
        hostile_hz: a.hostile,
    };
    let children = std::sync::Arc::new(launch::Children::default());
    let on_signal = children.clone();
    std::thread::spawn(move || {
        let Ok(rt) = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
        else {
            return;
        };
        if rt.block_on(tokio::signal::ctrl_c()).is_ok() {
            on_signal.kill_all();
            eprintln!("interrupted: every process stopped");
            std::process::exit(130);
        }
    });
    let launched = launch::launch(&l, &children)?;
    let result = launch::to_run_result(&map, &launched.outcome);
    let name = a.source.scenario.clone().unwrap_or_else(|| stem(&path));
    let mut transport = launch::transport_json(&launched.outcome);
    transport["monitor"] = serde_json::to_value(&launched.monitor)?;
    transport["hostile_sent"] = launched.hostile_sent.into();
    transport["coordinator_restarts"] = launched
        .restarts
        .iter()
        .map(|(at, after)| serde_json::json!({ "at_sim_s": at, "moving_again_after_s": after }))
        .collect();
    report_run(
        &map,
        &path,
        &name,
        &result,
        a.svg.as_deref(),
        a.json,
        Some(transport),
    )
}

fn coordinator_command(a: CoordinatorArgs) -> Result<ExitCode> {
    let (path, _) = resolve_map(&a.source)?;
    let robots = match a
        .robots
        .or_else(|| scenario_robots(a.source.scenario.as_deref()))
    {
        Some(r) if r > 0 => r,
        _ => bail!("give --robots (at least 1) for {}", path.display()),
    };
    let cfg = claimnav_runtime::coordinator::CoordinatorConfig {
        transport: launch::transport(&a.net.listen, &a.net.connect, a.net.faults.clone()),
        fleet: a.net.fleet.clone(),
        map_toml: std::fs::read_to_string(&path).with_context(|| path.display().to_string())?,
        map_source: path.display().to_string(),
        robots,
        seed: a.seed,
        method: wire_method(a.method)?,
        max_time_s: a.max_time_s,
        dt_control_s: claimnav_agent::MpcParams::default().dt_s,
        claims: ClaimParams::default(),
    };
    let rt = claimnav_runtime::transport::runtime(2)?;
    let report = rt.block_on(claimnav_runtime::coordinator::run(cfg))?;
    eprintln!(
        "coordinator: {} claim updates, largest group {:.2} on average, {} reports refused",
        report.updates, report.largest_group_mean, report.refused_reports
    );
    Ok(ExitCode::SUCCESS)
}

fn agent_command(a: AgentArgs) -> Result<ExitCode> {
    if a.mpc_iterations == 0 {
        bail!("--mpc-iterations must be at least 1");
    }
    let mpc = claimnav_agent::MpcParams {
        iterations: a.mpc_iterations,
        ..Default::default()
    };
    let cfg = claimnav_runtime::agent::AgentConfig {
        transport: launch::transport(&a.net.listen, &a.net.connect, a.net.faults.clone()),
        fleet: a.net.fleet.clone(),
        robot: a.id,
        mpc,
        patience: std::time::Duration::from_secs_f64(a.patience_s.max(0.1)),
    };
    let rt = claimnav_runtime::transport::runtime(1)?;
    rt.block_on(claimnav_runtime::agent::run(cfg))?;
    Ok(ExitCode::SUCCESS)
}

fn sim_process(a: SimArgs) -> Result<ExitCode> {
    let cfg = claimnav_runtime::sim::SimConfig {
        transport: launch::transport(&a.listen, &a.connect, a.faults.clone()),
        fleet: a.fleet.clone(),
        sim: claimnav_sim::SimParams {
            seed: a.seed,
            ..claimnav_sim::SimParams::default()
        },
        realtime: a.realtime,
        patience: std::time::Duration::from_secs(60),
    };
    let rt = claimnav_runtime::transport::runtime(2)?;
    let outcome = rt.block_on(claimnav_runtime::sim::run(cfg))?;
    if a.json {
        emit(&serde_json::to_string(&outcome)?)?;
    } else {
        let done = outcome.arrival_s.iter().filter(|x| x.is_some()).count();
        emit(&format!(
            "sim: {done}/{} robots home at {:.1} s, {} robot contacts, {} steps",
            outcome.robots, outcome.t_end_s, outcome.robot_contacts, outcome.steps
        ))?;
    }
    Ok(ExitCode::SUCCESS)
}

fn bench_command(a: BenchArgs) -> Result<ExitCode> {
    if a.runs == 0 {
        bail!("--runs must be at least 1");
    }
    if a.mpc_iterations == 0 {
        bail!("--mpc-iterations must be at least 1");
    }
    let names: Vec<String> = if a.scenario.iter().any(|s| s == "all") {
        ["s1", "s2", "s3", "s4"].map(String::from).to_vec()
    } else {
        a.scenario.clone()
    };
    let mut scenarios = Vec::new();
    for name in names {
        let (path, map) = resolve_map(&MapSource {
            scenario: Some(name.clone()),
            map: None,
        })?;
        let robots = match a.robots.or_else(|| scenario_robots(Some(&name))) {
            Some(r) if r > 0 => r,
            _ => bail!("give --robots (at least 1) for {}", path.display()),
        };
        scenarios.push(bench::Scenario { name, map, robots });
    }
    let methods = match a.method {
        MethodChoice::Claim => vec![closed_loop::Method::Claim],
        MethodChoice::Never => vec![closed_loop::Method::Never],
        MethodChoice::Joint => vec![closed_loop::Method::Joint],
        MethodChoice::All => vec![
            closed_loop::Method::Claim,
            closed_loop::Method::Joint,
            closed_loop::Method::Never,
        ],
    };
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let mut template = closed_loop::RunConfig::new(1, a.seed);
    template.max_time_s = a.max_time_s;
    template.mpc.iterations = a.mpc_iterations;
    let cfg = bench::BenchConfig {
        methods,
        runs: a.runs,
        seed: a.seed,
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
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} runs, eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let summaries = bench::run_all(&scenarios, &cfg, &|done, _| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    let md = bench::markdown(&summaries);
    if let Some(file) = &a.markdown {
        std::fs::write(file, &md).with_context(|| format!("writing {}", file.display()))?;
    }
    if a.json {
        let results: serde_json::Map<String, serde_json::Value> = summaries
            .iter()
            .map(|s| s.scenario.clone())
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .map(|sc| {
                let per_method: serde_json::Map<String, serde_json::Value> = summaries
                    .iter()
                    .filter(|s| s.scenario == sc)
                    .filter_map(|s| {
                        Some((s.method.name().to_owned(), serde_json::to_value(s).ok()?))
                    })
                    .collect();
                (sc, per_method.into())
            })
            .collect();
        let v = serde_json::json!({
            "seed": cfg.seed,
            "runs": cfg.runs,
            "jobs": jobs,
            "results": results,
        });
        emit(&serde_json::to_string_pretty(&v)?)?;
    } else {
        emit(&md)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The map with every robot's trajectory.
pub fn trajectories_svg(map: &SemanticMap, r: &closed_loop::RunResult) -> String {
    use claimnav_map::svg::{Canvas, draw_map};
    let mut canvas = Canvas::for_map(map);
    draw_map(&mut canvas, map);
    for (i, traj) in r.trajectories.iter().enumerate() {
        let colour = ROBOT_COLOURS[i % ROBOT_COLOURS.len()];
        // Thin the polyline: one point in five is plenty at 50 Hz.
        let pts: Vec<claimnav_map::Vec2> =
            traj.iter().step_by(5).chain(traj.last()).copied().collect();
        canvas.polyline(&pts, colour, 2.5, "");
        if let Some(s) = traj.first() {
            let d = 0.1;
            canvas.polygon(
                &[
                    claimnav_map::Vec2::new(s.x - d, s.y - d),
                    claimnav_map::Vec2::new(s.x + d, s.y - d),
                    claimnav_map::Vec2::new(s.x + d, s.y + d),
                    claimnav_map::Vec2::new(s.x - d, s.y + d),
                ],
                colour,
                "#000",
                1.0,
                "",
            );
            canvas.text(*s, &i.to_string(), 10.0, "#fff");
        }
        if let Some(g) = r.goals.get(i).and_then(|n| map.area_by_name(n)) {
            canvas.circle(map.area(g).centroid, 0.16, "none", colour);
        }
    }
    for c in &r.contact_points {
        canvas.polyline(
            &[
                claimnav_map::Vec2::new(c.x - 0.12, c.y - 0.12),
                claimnav_map::Vec2::new(c.x + 0.12, c.y + 0.12),
            ],
            "#d00",
            3.0,
            "",
        );
        canvas.polyline(
            &[
                claimnav_map::Vec2::new(c.x - 0.12, c.y + 0.12),
                claimnav_map::Vec2::new(c.x + 0.12, c.y - 0.12),
            ],
            "#d00",
            3.0,
            "",
        );
    }
    let (lo, hi) = map.bounds();
    canvas.text(
        claimnav_map::Vec2::new(0.5 * (lo.x + hi.x), lo.y - 0.2),
        &format!(
            "{}, {} robots, seed {}: {}/{} home, {} collisions",
            r.method.name(),
            r.robots,
            r.seed,
            r.robots_done,
            r.robots,
            r.collisions
        ),
        12.0,
        "#333",
    );
    canvas.finish()
}
