//! The discrete verifier for lifelong operation: robots take task after task from a
//! [`Dispatcher`], routes change as they do, and an adversary picks what happens next — a
//! robot that holds its next area crosses into it, or the dispatcher acts (arrivals, legs,
//! move-outs, new tasks). Same two requirements as for one instance: no area held by more
//! robots than it allows, and never a state where nobody can move while tasks are open and
//! the dispatcher can change nothing. A robot that waits long may be offered its next area at
//! any moment ([`crate::policy::nudge`]): the adversary chooses when.
//!
//! Every robot gets `tasks_per_robot` tasks (one station each, for it alone), all submitted at
//! the start: a robot's next task is taken while the others are under way.

use std::collections::HashSet;
use std::time::Instant;

use claimnav_map::{AreaId, SemanticMap};

use super::{Dispatcher, Fleet, TaskSpec};
use crate::policy::ClaimParams;
use crate::verify::{Counterexample, Progress, TraceStep, VerifyReport, ViolationKind};

/// One lifelong instance: where each robot starts and the stations of its tasks, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Stream {
    pub starts: Vec<AreaId>,
    pub tasks: Vec<Vec<AreaId>>,
}

/// A move of the adversary: robot `i` crosses, or the dispatcher acts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Move {
    Cross(usize),
    Dispatch,
    /// Robot `i`, which the adversary says has waited long, is offered its next area.
    Nudge(usize),
}

#[derive(Clone)]
struct State<'m> {
    fleet: Fleet<'m>,
    dispatch: Dispatcher,
    now_s: f64,
}

impl<'m> State<'m> {
    fn new(map: &'m SemanticMap, s: &Stream, params: ClaimParams) -> Option<Self> {
        let mut fleet = Fleet::new(map, &s.starts, params).ok()?;
        let mut dispatch = Dispatcher::new(s.starts.len());
        let depth = s.tasks.iter().map(Vec::len).max().unwrap_or(0);
        for t in 0..depth {
            for (i, tasks) in s.tasks.iter().enumerate() {
                let Some(&station) = tasks.get(t) else {
                    continue;
                };
                let spec = TaskSpec {
                    robot: Some(i),
                    ..TaskSpec::goto(station)
                };
                dispatch.submit(&fleet, spec, 0.0).ok()?;
            }
        }
        // The first dispatch happens before anyone moves: nothing to cross before it.
        dispatch.tick(&mut fleet, 0.0, |_| true);
        Some(Self {
            fleet,
            dispatch,
            now_s: 0.0,
        })
    }

    fn moves(&self) -> Vec<Move> {
        let c = self.fleet.claims();
        let mut out: Vec<Move> = (0..c.n_robots())
            .filter(|&i| c.can_move(i))
            .map(Move::Cross)
            .collect();
        out.push(Move::Dispatch);
        // A robot asks once it has waited at the end of its claims: when it holds nothing
        // ahead of the area it is in.
        out.extend(
            (0..c.n_robots())
                .filter(|&i| self.fleet.stuck(i))
                .map(Move::Nudge),
        );
        out
    }

    /// Applies `m`; `false` when it changed nothing (a dispatch with nothing to do).
    fn apply(&mut self, m: Move) -> bool {
        self.now_s += 1.0;
        match m {
            Move::Cross(i) => self.fleet.cross(i).is_ok(),
            Move::Nudge(i) => self.fleet.nudge(i),
            Move::Dispatch => {
                let before = self.key();
                self.dispatch.tick(&mut self.fleet, self.now_s, |_| true);
                self.key() != before
            }
        }
    }

    fn key(&self) -> Vec<u32> {
        let mut k = self.fleet.key();
        k.extend(self.dispatch.key());
        k
    }

    fn check(&self) -> Option<(ViolationKind, String)> {
        crate::verify::safety_of(self.fleet.ctx(), self.fleet.claims())
    }

    /// Nobody can move, tasks are open, and the dispatcher can change nothing.
    fn stuck(&self) -> Option<String> {
        let c = self.fleet.claims();
        if self.dispatch.open() == 0 || (0..c.n_robots()).any(|i| c.can_move(i)) {
            return None;
        }
        let mut probe = self.clone();
        if probe.apply(Move::Dispatch) {
            return None;
        }
        let map = self.fleet.ctx().map;
        let waiting: Vec<String> = (0..c.n_robots())
            .map(|i| {
                let task = self
                    .dispatch
                    .task_of(i)
                    .and_then(|id| self.dispatch.task(id))
                    .map_or("no task".to_owned(), |t| {
                        format!("for \"{}\"", map.area(t.spec.stations[t.stop]).name)
                    });
                format!(
                    "robot {i} in \"{}\" ({task})",
                    map.area(self.fleet.area(i)).name
                )
            })
            .collect();
        Some(format!(
            "nobody can move and {} tasks are open: {}",
            self.dispatch.open(),
            waiting.join(", ")
        ))
    }

    fn done(&self) -> bool {
        self.dispatch.open() == 0
    }

    /// What a run that ended here found: its tasks done are the stream's less those open.
    fn outcome(
        &self,
        states: usize,
        shared_states: usize,
        total: usize,
        violation: Option<(ViolationKind, String, Vec<Move>)>,
    ) -> Outcome {
        Outcome {
            states,
            shared_states,
            tasks_done: total - self.dispatch.open(),
            violation,
        }
    }
}

/// What one lifelong exploration found.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub states: usize,
    /// States in which some area was held by two robots (one following the other).
    pub shared_states: usize,
    pub tasks_done: usize,
    pub violation: Option<(ViolationKind, String, Vec<Move>)>,
}

/// Follows one random interleaving of crossings and dispatches to the end of the stream.
pub fn random_run(
    map: &SemanticMap,
    s: &Stream,
    params: ClaimParams,
    rng: &mut fastrand::Rng,
) -> Option<Outcome> {
    let mut st = State::new(map, s, params)?;
    let total: usize = s.tasks.iter().map(Vec::len).sum();
    let mut trace = Vec::new();
    let mut states = 1;
    let mut shared_states = 0;
    // A bound far above any honest run: each task is a few dozen crossings and dispatches.
    let limit = 1000 * (total + 1) * s.starts.len().max(1);
    loop {
        shared_states += usize::from(st.fleet.claims().shared_areas() > 0);
        if let Some((k, d)) = st.check() {
            return Some(st.outcome(states, shared_states, total, Some((k, d, trace))));
        }
        if st.done() {
            return Some(st.outcome(states, shared_states, total, None));
        }
        let stuck = st.stuck().or_else(|| {
            (states > limit)
                .then(|| format!("no end after {limit} moves: robots keep moving, tasks stay open"))
        });
        if let Some(d) = stuck {
            let v = (ViolationKind::Deadlock, d, trace);
            return Some(st.outcome(states, shared_states, total, Some(v)));
        }
        // A kind of move first (a crossing, a dispatch, a long-waiting robot's request), then
        // which: robots outnumber the dispatcher, and every request is a schedule search.
        let moves = st.moves();
        let kinds: [Vec<Move>; 3] = [
            moves
                .iter()
                .copied()
                .filter(|m| matches!(m, Move::Cross(_)))
                .collect(),
            vec![Move::Dispatch],
            moves
                .iter()
                .copied()
                .filter(|m| matches!(m, Move::Nudge(_)))
                .collect(),
        ];
        let kinds: Vec<&Vec<Move>> = kinds.iter().filter(|k| !k.is_empty()).collect();
        let kind = kinds[rng.usize(..kinds.len())];
        let m = kind[rng.usize(..kind.len())];
        st.apply(m);
        trace.push(m);
        states += 1;
    }
}

/// Visits every state reachable by any interleaving (depth-first, memoised).
pub fn explore(map: &SemanticMap, s: &Stream, params: ClaimParams) -> Option<Outcome> {
    let init = State::new(map, s, params)?;
    let total: usize = s.tasks.iter().map(Vec::len).sum();
    let mut seen: HashSet<Vec<u32>> = HashSet::new();
    seen.insert(init.key());
    let mut stack = vec![(init, Vec::new())];
    let mut states = 1;
    let mut shared_states = 0;
    while let Some((st, trace)) = stack.pop() {
        shared_states += usize::from(st.fleet.claims().shared_areas() > 0);
        let fail = st
            .check()
            .or_else(|| st.stuck().map(|d| (ViolationKind::Deadlock, d)));
        if let Some((k, d)) = fail {
            return Some(st.outcome(states, shared_states, total, Some((k, d, trace))));
        }
        if st.done() {
            continue;
        }
        for m in st.moves() {
            let mut next = st.clone();
            if !next.apply(m) {
                continue;
            }
            if seen.insert(next.key()) {
                states += 1;
                let mut t = trace.clone();
                t.push(m);
                stack.push((next, t));
            }
        }
    }
    Some(Outcome {
        states,
        shared_states,
        tasks_done: total,
        violation: None,
    })
}

/// The counterexample of a failed stream: its starts and tasks, and the moves to the failure
/// (a dispatch shown as robot `n`, "dispatcher").
fn counterexample(
    map: &SemanticMap,
    s: &Stream,
    params: ClaimParams,
    kind: ViolationKind,
    detail: String,
    moves: &[Move],
) -> Option<Counterexample> {
    let name = |a: AreaId| map.area(a).name.clone();
    let mut st = State::new(map, s, params)?;
    let holdings = |st: &State<'_>| {
        let (ctx, c) = (st.fleet.ctx(), st.fleet.claims());
        (0..c.n_robots())
            .map(|i| c.held(ctx, i).iter().map(|a| name(*a)).collect())
            .collect::<Vec<Vec<String>>>()
    };
    let initial_holdings = holdings(&st);
    let trace = moves
        .iter()
        .map(|&m| {
            st.apply(m);
            let (robot, entered) = match m {
                Move::Cross(i) => (i, name(st.fleet.area(i))),
                Move::Dispatch => (s.starts.len(), "(dispatcher)".to_owned()),
                Move::Nudge(i) => (i, format!("(offered {})", name(st.fleet.goal(i)))),
            };
            TraceStep {
                robot,
                entered,
                asked: matches!(m, Move::Nudge(_)),
                holdings: holdings(&st),
            }
        })
        .collect();
    Some(Counterexample {
        kind,
        detail,
        starts: s.starts.iter().map(|a| name(*a)).collect(),
        goals: s
            .tasks
            .iter()
            .map(|t| t.iter().map(|a| name(*a)).collect::<Vec<_>>().join(" → "))
            .collect(),
        routes: Vec::new(),
        initial_holdings,
        trace,
    })
}

fn record(
    r: &mut VerifyReport,
    map: &SemanticMap,
    s: &Stream,
    params: ClaimParams,
    out: Option<Outcome>,
) {
    let Some(out) = out else {
        r.rejected += 1;
        *r.rejected_by_reason
            .entry("shared_start".to_owned())
            .or_default() += 1;
        return;
    };
    *r.tasks_done.get_or_insert(0) += out.tasks_done as u64;
    let kind = out.violation.as_ref().map(|v| v.0);
    if r.tally(out.states, out.shared_states, kind)
        && let Some((kind, detail, moves)) = out.violation
    {
        r.counterexample = counterexample(map, s, params, kind, detail, &moves);
    }
}

/// Draws a stream: distinct starts, and `k` task stations per robot (never the station it
/// is at before the task).
pub fn draw(
    candidates: &[AreaId],
    robots: usize,
    k: usize,
    rng: &mut fastrand::Rng,
) -> Option<Stream> {
    if candidates.len() < robots.max(2) {
        return None;
    }
    let mut c = candidates.to_vec();
    rng.shuffle(&mut c);
    let starts = c[..robots].to_vec();
    let tasks = starts
        .iter()
        .map(|&s| {
            let mut at = s;
            (0..k)
                .map(|_| {
                    let others: Vec<AreaId> =
                        candidates.iter().copied().filter(|&a| a != at).collect();
                    at = others[rng.usize(..others.len())];
                    at
                })
                .collect()
        })
        .collect();
    Some(Stream { starts, tasks })
}

/// `instances` random streams, one random interleaving each; stream `t` uses seed `seed + t`.
#[allow(clippy::too_many_arguments)]
pub fn verify_random(
    map: &SemanticMap,
    candidates: &[AreaId],
    robots: usize,
    tasks_per_robot: usize,
    instances: u64,
    seed: u64,
    params: ClaimParams,
    progress: &Progress,
) -> VerifyReport {
    let started = Instant::now();
    let mut report = crate::verify::parallel(instances, |lo, hi| {
        let mut r = VerifyReport::default();
        for t in lo..hi {
            if progress.stopped() {
                break;
            }
            let mut rng = fastrand::Rng::with_seed(seed.wrapping_add(t));
            let Some(s) = draw(candidates, robots, tasks_per_robot, &mut rng) else {
                return r;
            };
            let out = random_run(map, &s, params, &mut rng);
            record(&mut r, map, &s, params, out);
            progress.tick();
        }
        r
    });
    report.close("lifelong_random", robots, instances, progress, started);
    report.tasks_per_robot = Some(tasks_per_robot);
    report.seed = seed;
    report
}

/// How many streams [`verify_exhaustive`] enumerates: distinct starts, then every station
/// sequence (each station differs from the one before).
pub fn exhaustive_count(n_candidates: usize, robots: usize, tasks_per_robot: usize) -> u64 {
    if n_candidates < robots.max(2) {
        return 0;
    }
    let starts = (0..robots)
        .map(|t| (n_candidates - t) as u64)
        .fold(1u64, u64::saturating_mul);
    let per_robot = ((n_candidates - 1) as u64).saturating_pow(tasks_per_robot as u32);
    starts.saturating_mul(per_robot.saturating_pow(robots as u32))
}

/// Every stream of `robots` robots with `tasks_per_robot` tasks each on `candidates`, every
/// interleaving of each.
pub fn verify_exhaustive(
    map: &SemanticMap,
    candidates: &[AreaId],
    robots: usize,
    tasks_per_robot: usize,
    params: ClaimParams,
    progress: &Progress,
) -> VerifyReport {
    let started = Instant::now();
    let total = exhaustive_count(candidates.len(), robots, tasks_per_robot);
    let m = candidates.len();
    let mut report = crate::verify::parallel(total, |lo, hi| {
        let mut r = VerifyReport::default();
        for idx in lo..hi {
            if progress.stopped() {
                break;
            }
            let s = nth_stream(candidates, robots, tasks_per_robot, idx, m);
            let out = explore(map, &s, params);
            record(&mut r, map, &s, params, out);
            progress.tick();
        }
        r
    });
    report.close("lifelong_exhaustive", robots, total, progress, started);
    report.tasks_per_robot = Some(tasks_per_robot);
    report
}

/// The `idx`-th stream in mixed radix: distinct starts, then per robot and task the choice
/// among the `m − 1` stations other than the one before.
fn nth_stream(candidates: &[AreaId], robots: usize, k: usize, mut idx: u64, m: usize) -> Stream {
    let mut pool: Vec<usize> = (0..m).collect();
    let mut starts = Vec::with_capacity(robots);
    for t in 0..robots {
        let radix = (m - t) as u64;
        starts.push(pool.remove((idx % radix) as usize));
        idx /= radix;
    }
    let tasks = starts
        .iter()
        .map(|&s| {
            let mut at = s;
            (0..k)
                .map(|_| {
                    let pick = (idx % (m as u64 - 1)) as usize;
                    idx /= m as u64 - 1;
                    at = if pick >= at { pick + 1 } else { pick };
                    candidates[at]
                })
                .collect()
        })
        .collect();
    Stream {
        starts: starts.into_iter().map(|s| candidates[s]).collect(),
        tasks,
    }
}
