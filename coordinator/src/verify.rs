//! The discrete verifier: robots advance area by area; a robot may cross into its next area only
//! if it holds it; claims are recomputed after every crossing; an adversary picks which robot
//! moves next (robots have arbitrary, changing speeds) and, with
//! [`ClaimParams::ask_when_waiting`], which robot that holds nothing ahead of its area asks for
//! more with the full search ([`policy::nudge`]) at any moment (the closed loop asks once such a
//! robot has stood at its exit for a while: when depends on speeds the model leaves free).
//!
//! - [`explore`] visits *every* reachable state of one instance (breadth-first, so the trace to a
//!   violation is a shortest one) and reports any safety violation (an area, counting sub-/
//!   super-areas and single-robot zones, held by two robots) or deadlock (not all done, nobody
//!   can move).
//! - [`random_run`] follows one random interleaving.
//! - [`verify_exhaustive`] and [`verify_random`] run them over many instances, on all cores.

use std::collections::HashMap;
use std::time::Instant;

use claimnav_map::{AreaId, SemanticMap};
use serde::Serialize;

use crate::instance::{self, Instance};
use crate::policy::{self, ClaimParams, Claims, Ctx};

/// What went wrong in a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ViolationKind {
    /// An area held by two robots at once.
    Safety,
    /// Not every robot is done and none can move.
    Deadlock,
}

/// One step of a trace: which robot crossed into which area (or asked, standing in it), and
/// what everybody holds after the claim update that followed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TraceStep {
    pub robot: usize,
    pub entered: String,
    /// The robot did not cross: it asked for more ([`policy::nudge`]) and was granted it.
    pub asked: bool,
    pub holdings: Vec<Vec<String>>,
}

/// One move of the adversary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Move {
    /// The robot crosses into its next area (it holds it).
    Cross(usize),
    /// The robot, holding nothing ahead of its area, asks with the full search.
    Ask(usize),
}

/// The moves open in `c`: every crossing, then every request.
fn open_moves(ctx: &Ctx<'_>, c: &Claims) -> Vec<Move> {
    let n = c.n_robots();
    let mut out: Vec<Move> = (0..n).filter(|&i| c.can_move(i)).map(Move::Cross).collect();
    if ctx.params.asks(n) {
        out.extend(
            (0..n)
                .filter(|&i| !c.is_done(ctx, i) && !c.can_move(i))
                .map(Move::Ask),
        );
    }
    out
}

/// Applies `m` with the claim update after it: `None` when it changed nothing (a request
/// refused, a crossing not possible), else the full searches that ran out of budget.
fn apply(ctx: &Ctx<'_>, c: &mut Claims, m: Move) -> Option<usize> {
    match m {
        Move::Cross(i) => {
            c.cross(ctx, i).ok()?;
            Some(policy::update(ctx, c).undecided_checks)
        }
        Move::Ask(i) => {
            let mut report = policy::UpdateReport::default();
            policy::nudge_counted(ctx, c, i, &mut report).then_some(report.undecided_checks)
        }
    }
}

/// A failing instance with the shortest (exhaustive) or the found (random) trace to the failure.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Counterexample {
    pub kind: ViolationKind,
    pub detail: String,
    pub starts: Vec<String>,
    pub goals: Vec<String>,
    pub routes: Vec<Vec<String>>,
    /// Holdings after the initial claim update.
    pub initial_holdings: Vec<Vec<String>>,
    pub trace: Vec<TraceStep>,
}

/// Result of exploring one instance.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOutcome {
    pub states: usize,
    /// States explored in which some area was held by two robots (one following the other).
    pub shared_states: usize,
    /// The policy's full-budget schedule searches that ran out of budget, over every update of
    /// the exploration ([`policy::UpdateReport::undecided_checks`]).
    pub undecided: usize,
    pub violation: Option<(ViolationKind, String, Vec<Move>)>,
}

fn holdings(ctx: &Ctx<'_>, c: &Claims) -> Vec<Vec<String>> {
    (0..c.n_robots())
        .map(|i| {
            c.held(ctx, i)
                .iter()
                .map(|a| ctx.map.area(*a).name.clone())
                .collect()
        })
        .collect()
}

/// Two robots holding an area they may not both hold, said in words.
pub(crate) fn safety_of(ctx: &Ctx<'_>, c: &Claims) -> Option<(ViolationKind, String)> {
    let v = c.safety_violation(ctx)?;
    let [i, j] = v.robots;
    Some((
        ViolationKind::Safety,
        format!(
            "robots {i} and {j} both hold area \"{}\": {}",
            ctx.map.area(v.area).name,
            v.why
        ),
    ))
}

fn check_state(ctx: &Ctx<'_>, c: &Claims) -> Option<(ViolationKind, String)> {
    if let Some(v) = safety_of(ctx, c) {
        return Some(v);
    }
    if !c.all_done(ctx) && (0..c.n_robots()).all(|i| !c.can_move(i)) {
        let waiting: Vec<String> = (0..c.n_robots())
            .filter(|&i| !c.is_done(ctx, i))
            .map(|i| {
                format!(
                    "robot {i} in \"{}\"",
                    ctx.map.area(ctx.table.route(i)[c.k(i)]).name
                )
            })
            .collect();
        return Some((
            ViolationKind::Deadlock,
            format!("nobody can move: {}", waiting.join(", ")),
        ));
    }
    None
}

/// Explores every reachable state of one instance. The returned moves (robot indices) are a
/// shortest trace to the first violation found.
pub fn explore(ctx: &Ctx<'_>) -> RunOutcome {
    let mut init = Claims::new(ctx);
    let mut undecided = policy::update(ctx, &mut init).undecided_checks;
    if let Some((k, d)) = check_state(ctx, &init) {
        return RunOutcome {
            states: 1,
            shared_states: usize::from(init.shared_areas() > 0),
            undecided,
            violation: Some((k, d, vec![])),
        };
    }
    let mut states = vec![init];
    let mut parent: Vec<(usize, Option<Move>)> = vec![(usize::MAX, None)];
    let mut index: HashMap<Vec<(u32, u32)>, usize> = HashMap::new();
    index.insert(states[0].key(), 0);
    let mut head = 0;
    let mut shared_states = usize::from(states[0].shared_areas() > 0);
    while head < states.len() {
        let cur = states[head].clone();
        for m in open_moves(ctx, &cur) {
            let mut next = cur.clone();
            let Some(u) = apply(ctx, &mut next, m) else {
                continue;
            };
            undecided += u;
            let key = next.key();
            if index.contains_key(&key) {
                continue;
            }
            let id = states.len();
            index.insert(key, id);
            parent.push((head, Some(m)));
            shared_states += usize::from(next.shared_areas() > 0);
            if let Some((k, d)) = check_state(ctx, &next) {
                let mut trace = Vec::new();
                let mut s = id;
                while let (p, Some(m)) = parent[s] {
                    trace.push(m);
                    s = p;
                }
                trace.reverse();
                return RunOutcome {
                    states: states.len() + 1,
                    shared_states,
                    undecided,
                    violation: Some((k, d, trace)),
                };
            }
            states.push(next);
        }
        head += 1;
    }
    RunOutcome {
        states: states.len(),
        shared_states,
        undecided,
        violation: None,
    }
}

/// Follows one interleaving, the next move drawn from those open (a robot that can cross, or,
/// with [`ClaimParams::ask_when_waiting`], one that holds nothing ahead and asks). A refused
/// request changes nothing, so the robot does not ask again before the state changes.
pub fn random_run(ctx: &Ctx<'_>, rng: &mut fastrand::Rng) -> RunOutcome {
    let mut c = Claims::new(ctx);
    let mut undecided = policy::update(ctx, &mut c).undecided_checks;
    let mut moves = Vec::new();
    let mut states = 1;
    let mut shared_states = 0;
    // Per robot, the state (its count) in which its last request was refused.
    let mut refused_in: Vec<Option<usize>> = vec![None; c.n_robots()];
    loop {
        shared_states += usize::from(c.shared_areas() > 0);
        if let Some((k, d)) = check_state(ctx, &c) {
            return RunOutcome {
                states,
                shared_states,
                undecided,
                violation: Some((k, d, moves)),
            };
        }
        if c.all_done(ctx) {
            return RunOutcome {
                states,
                shared_states,
                undecided,
                violation: None,
            };
        }
        // Moves until one changes the state: a kind first (a crossing, a request), then which.
        // There is always a crossing (else the check above reports a deadlock), so this ends.
        let m = loop {
            let (cross, ask): (Vec<Move>, Vec<Move>) = open_moves(ctx, &c)
                .into_iter()
                .filter(|m| !matches!(m, Move::Ask(i) if refused_in[*i] == Some(states)))
                .partition(|m| matches!(m, Move::Cross(_)));
            let kind = if ask.is_empty() || (!cross.is_empty() && rng.bool()) {
                &cross
            } else {
                &ask
            };
            let m = kind[rng.usize(..kind.len())];
            match apply(ctx, &mut c, m) {
                Some(u) => {
                    undecided += u;
                    break m;
                }
                None => match m {
                    Move::Ask(i) => refused_in[i] = Some(states),
                    Move::Cross(i) => {
                        // Unreachable: `i` was movable. Report instead of looping.
                        return RunOutcome {
                            states,
                            shared_states,
                            undecided,
                            violation: Some((
                                ViolationKind::Deadlock,
                                format!("robot {i} could not cross"),
                                moves,
                            )),
                        };
                    }
                },
            }
        };
        moves.push(m);
        states += 1;
    }
}

/// Replays `moves` on the instance and renders the counterexample.
pub fn counterexample(
    map: &SemanticMap,
    inst: &Instance,
    params: ClaimParams,
    kind: ViolationKind,
    detail: String,
    moves: &[Move],
) -> Counterexample {
    let ctx = Ctx::new(map, inst.routes.clone(), params);
    let names = |v: &[AreaId]| {
        v.iter()
            .map(|a| map.area(*a).name.clone())
            .collect::<Vec<_>>()
    };
    let mut c = Claims::new(&ctx);
    policy::update(&ctx, &mut c);
    let initial_holdings = holdings(&ctx, &c);
    let mut trace = Vec::new();
    for &m in moves {
        if apply(&ctx, &mut c, m).is_none() {
            break;
        }
        let (Move::Cross(i) | Move::Ask(i)) = m;
        trace.push(TraceStep {
            robot: i,
            entered: map.area(ctx.table.route(i)[c.k(i)]).name.clone(),
            asked: matches!(m, Move::Ask(_)),
            holdings: holdings(&ctx, &c),
        });
    }
    Counterexample {
        kind,
        detail,
        starts: names(&inst.starts),
        goals: names(&inst.goals),
        routes: inst.routes.iter().map(|r| names(r)).collect(),
        initial_holdings,
        trace,
    }
}

/// Totals over many instances (the `claimnav verify --json` object).
#[derive(Debug, Clone, Default, Serialize)]
pub struct VerifyReport {
    pub mode: String,
    pub policy: String,
    pub robots: usize,
    /// Instances that passed the feasibility check and were verified.
    pub instances: u64,
    /// Instances the feasibility check rejected.
    pub rejected: u64,
    pub rejected_by_reason: std::collections::BTreeMap<String, u64>,
    pub safety_violations: u64,
    pub deadlocks: u64,
    pub states_explored: u64,
    /// Of those, states in which some area was held by two robots at once (one following the
    /// other): how much of the sharing rule the verification exercised.
    pub shared_states: u64,
    /// The policy's full-budget schedule searches that ran out of budget (a step not shown
    /// safe in time, so not granted), summed over every update verified; `null` in the
    /// lifelong modes, which do not count them yet.
    pub undecided: Option<u64>,
    pub seed: u64,
    pub elapsed_s: f64,
    /// Whether every planned instance was covered (`false`: stopped early, by
    /// [`Progress::stop`] or its deadline; the counts are then of what was covered).
    pub complete: bool,
    /// The instances (random mode) or start/goal combinations (exhaustive mode) planned.
    pub planned: u64,
    /// Lifelong modes: tasks per robot in every stream, and the tasks done over all streams.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tasks_per_robot: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tasks_done: Option<u64>,
    pub counterexample: Option<Counterexample>,
}

/// Shared with a verification while it runs: how far it got, and a way to stop it early.
#[derive(Debug, Default)]
pub struct Progress {
    /// Instances (random) or combinations (exhaustive) finished so far.
    pub done: std::sync::atomic::AtomicU64,
    /// Set to stop at the next instance; the report then covers what was done.
    pub stop: std::sync::atomic::AtomicBool,
    /// Stop by itself at this moment.
    pub deadline: Option<Instant>,
}

impl Progress {
    /// A progress that stops by itself after `max_s` seconds (if given).
    pub fn with_deadline(max_s: Option<f64>) -> Self {
        Self {
            deadline: max_s
                .map(|s| Instant::now() + std::time::Duration::from_secs_f64(s.max(0.0))),
            ..Self::default()
        }
    }

    pub(crate) fn stopped(&self) -> bool {
        use std::sync::atomic::Ordering::Relaxed;
        if self.stop.load(Relaxed) {
            return true;
        }
        if self.deadline.is_some_and(|d| Instant::now() >= d) {
            self.stop.store(true, Relaxed);
            return true;
        }
        false
    }

    pub(crate) fn tick(&self) {
        self.done.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    }
}

impl VerifyReport {
    fn merge(&mut self, o: Self) {
        self.instances += o.instances;
        self.rejected += o.rejected;
        for (k, v) in o.rejected_by_reason {
            *self.rejected_by_reason.entry(k).or_default() += v;
        }
        self.safety_violations += o.safety_violations;
        self.deadlocks += o.deadlocks;
        self.states_explored += o.states_explored;
        self.shared_states += o.shared_states;
        if let Some(u) = o.undecided {
            *self.undecided.get_or_insert(0) += u;
        }
        if let Some(t) = o.tasks_done {
            *self.tasks_done.get_or_insert(0) += t;
        }
        if self.counterexample.is_none() {
            self.counterexample = o.counterexample;
        }
    }

    /// Counts one verified instance; `true` when it failed and is the first to: its
    /// counterexample is then the caller's to fill in.
    pub(crate) fn tally(
        &mut self,
        states: usize,
        shared_states: usize,
        violation: Option<ViolationKind>,
    ) -> bool {
        self.instances += 1;
        self.states_explored += states as u64;
        self.shared_states += shared_states as u64;
        match violation {
            None => return false,
            Some(ViolationKind::Safety) => self.safety_violations += 1,
            Some(ViolationKind::Deadlock) => self.deadlocks += 1,
        }
        self.counterexample.is_none()
    }

    /// The end of a verification: what it was, and whether it covered every planned instance.
    pub(crate) fn close(
        &mut self,
        mode: &str,
        robots: usize,
        planned: u64,
        progress: &Progress,
        started: Instant,
    ) {
        self.mode = mode.into();
        self.robots = robots;
        self.planned = planned;
        self.complete = progress.done.load(std::sync::atomic::Ordering::Relaxed) >= planned;
        self.elapsed_s = started.elapsed().as_secs_f64();
    }

    fn record(&mut self, map: &SemanticMap, inst: &Instance, params: ClaimParams, out: RunOutcome) {
        *self.undecided.get_or_insert(0) += out.undecided as u64;
        let kind = out.violation.as_ref().map(|v| v.0);
        if self.tally(out.states, out.shared_states, kind)
            && let Some((kind, detail, moves)) = out.violation
        {
            self.counterexample = Some(counterexample(map, inst, params, kind, detail, &moves));
        }
    }

    fn reject(&mut self, r: &instance::Rejection) {
        self.rejected += 1;
        *self
            .rejected_by_reason
            .entry(r.kind().to_string())
            .or_default() += 1;
    }
}

fn threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Splits `0..total` over the cores; results merged in chunk order (deterministic).
pub(crate) fn parallel(total: u64, work: impl Fn(u64, u64) -> VerifyReport + Sync) -> VerifyReport {
    let n = threads() as u64;
    let chunk = total.div_ceil(n.max(1)).max(1);
    let parts: Vec<VerifyReport> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..n)
            .map(|t| {
                let work = &work;
                s.spawn(move || work(t * chunk, ((t + 1) * chunk).min(total)))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_default())
            .collect()
    });
    let mut total_report = VerifyReport::default();
    for p in parts {
        total_report.merge(p);
    }
    total_report
}

/// The `index`-th ordered tuple of `n` distinct elements of `0..m` (mixed radix, m·(m-1)·…).
fn nth_permutation(mut index: u64, m: usize, n: usize) -> Vec<usize> {
    let mut pool: Vec<usize> = (0..m).collect();
    let mut out = Vec::with_capacity(n);
    for t in 0..n {
        let radix = (m - t) as u64;
        let pick = (index % radix) as usize;
        index /= radix;
        out.push(pool.remove(pick));
    }
    out
}

fn permutations(m: usize, n: usize) -> u64 {
    (0..n)
        .map(|t| (m - t) as u64)
        .fold(1u64, |acc, x| acc.saturating_mul(x))
}

/// How many start/goal combinations [`verify_exhaustive`] would enumerate.
pub fn exhaustive_instance_count(n_candidates: usize, n_robots: usize) -> u64 {
    if n_candidates < n_robots {
        return 0;
    }
    let per = permutations(n_candidates, n_robots);
    per.saturating_mul(per)
}

/// Every combination of distinct start areas and distinct goal areas among `candidates`, each
/// checked for feasibility and explored exhaustively.
pub fn verify_exhaustive(
    map: &SemanticMap,
    candidates: &[AreaId],
    n_robots: usize,
    params: ClaimParams,
    progress: &Progress,
) -> VerifyReport {
    let started = Instant::now();
    if candidates.len() < n_robots {
        return VerifyReport {
            mode: "exhaustive".into(),
            robots: n_robots,
            complete: true,
            ..Default::default()
        };
    }
    let per = permutations(candidates.len(), n_robots);
    let total = per * per;
    let mut report = parallel(total, |lo, hi| {
        let mut r = VerifyReport::default();
        for idx in lo..hi {
            if progress.stopped() {
                break;
            }
            let s = nth_permutation(idx % per, candidates.len(), n_robots);
            let g = nth_permutation(idx / per, candidates.len(), n_robots);
            let starts: Vec<AreaId> = s.iter().map(|&x| candidates[x]).collect();
            let goals: Vec<AreaId> = g.iter().map(|&x| candidates[x]).collect();
            match instance::check(map, &starts, &goals, params.budget_states) {
                Err(rej) => r.reject(&rej),
                Ok(inst) => {
                    let ctx = Ctx::new(map, inst.routes.clone(), params);
                    let out = explore(&ctx);
                    r.record(map, &inst, params, out);
                }
            }
            progress.tick();
        }
        r
    });
    report.close("exhaustive", n_robots, total, progress, started);
    report
}

/// `instances` random feasible instances (drawn from `candidates`, rejected draws counted), each
/// with one random interleaving. Instance `t` uses the seed `seed + t`.
pub fn verify_random(
    map: &SemanticMap,
    candidates: &[AreaId],
    n_robots: usize,
    instances: u64,
    seed: u64,
    params: ClaimParams,
    progress: &Progress,
) -> VerifyReport {
    let started = Instant::now();
    let mut report = parallel(instances, |lo, hi| {
        let mut r = VerifyReport::default();
        for t in lo..hi {
            if progress.stopped() {
                break;
            }
            let mut rng = fastrand::Rng::with_seed(seed.wrapping_add(t));
            // Redraw until feasible; bounded so an impossible request terminates.
            for _attempt in 0..1000 {
                let Some((starts, goals)) = instance::draw(candidates, n_robots, &mut rng) else {
                    return r;
                };
                match instance::check(map, &starts, &goals, params.budget_states) {
                    Err(rej) => r.reject(&rej),
                    Ok(inst) => {
                        let ctx = Ctx::new(map, inst.routes.clone(), params);
                        let out = random_run(&ctx, &mut rng);
                        r.record(map, &inst, params, out);
                        break;
                    }
                }
            }
            progress.tick();
        }
        r
    });
    report.close("random", n_robots, instances, progress, started);
    report.seed = seed;
    report
}
