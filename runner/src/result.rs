//! What a run reports, in process or over processes: the run's result, its per-step timing
//! samples and their statistics. A statistic of an empty sample is `None` (JSON `null`), never
//! a row of zeros.

use std::collections::BTreeMap;

use claimnav_coordinator::Blocked;
use claimnav_map::Vec2;
use serde::Serialize;

/// How robots are coordinated (paper, "Validation").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// The paper's method: a robot drives only into areas the claim policy granted it, with
    /// claimnav's same-direction following where the run's claim parameters allow it.
    Claim,
    /// The claim policy with every area held by one robot at a time (sharing off): the
    /// paper's rule, beside `claim` in the benchmark.
    Exclusive,
    /// No coordination: each robot plans as if alone, every interface of its route active.
    Never,
    /// The paper's earlier work: no claims; the robots of each coordinating group (grouped at
    /// their physical areas) are planned together in one MPC with robot–robot collision
    /// constraints, solved centrally.
    Joint,
}

impl Method {
    /// Whether robots drive on claims (else on their positions alone).
    pub fn uses_claims(self) -> bool {
        matches!(self, Self::Claim | Self::Exclusive)
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Claim => "claim",
            Self::Exclusive => "exclusive",
            Self::Never => "never",
            Self::Joint => "joint",
        }
    }
}

/// min / avg / median / p99 / max of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stats {
    pub min: f64,
    pub avg: f64,
    pub median: f64,
    pub p99: f64,
    pub max: f64,
}

impl Stats {
    /// The statistics of `xs`; `None` for an empty sample (nothing was measured).
    pub fn of(xs: &[f64]) -> Option<Self> {
        if xs.is_empty() {
            return None;
        }
        let mut v = xs.to_vec();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
        Some(Self {
            min: v[0],
            avg: v.iter().sum::<f64>() / v.len() as f64,
            median: at(0.5),
            p99: at(0.99),
            max: v[v.len() - 1],
        })
    }

    /// The statistics of every non-empty sample in `by_key`.
    pub fn of_each<K: Ord + Clone>(by_key: &BTreeMap<K, Vec<f64>>) -> BTreeMap<K, Self> {
        by_key
            .iter()
            .filter_map(|(k, v)| Some((k.clone(), Self::of(v)?)))
            .collect()
    }
}

/// A sample kept in fixed memory however long the run: exact count, sum, min and max, and
/// log-spaced bins (40 per decade, from 1 µ to 10⁷ of the unit) for the quantiles, which are
/// then within 3 % of the true value.
#[derive(Debug, Clone, PartialEq)]
pub struct Histogram {
    bins: Vec<u64>,
    count: u64,
    sum: f64,
    min: f64,
    max: f64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    const PER_DECADE: f64 = 40.0;
    const LOW: f64 = 1e-6;
    const DECADES: usize = 13;

    pub fn new() -> Self {
        Self {
            bins: vec![0; Self::DECADES * Self::PER_DECADE as usize + 2],
            count: 0,
            sum: 0.0,
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
        }
    }

    fn bin(x: f64) -> usize {
        if x < Self::LOW {
            return 0;
        }
        let b = ((x / Self::LOW).log10() * Self::PER_DECADE).floor() as usize + 1;
        b.min(Self::DECADES * Self::PER_DECADE as usize + 1)
    }

    /// The middle of bin `b` (geometric), clamped to what was seen.
    fn value(&self, b: usize) -> f64 {
        let mid = if b == 0 {
            0.0
        } else {
            Self::LOW * 10f64.powf((b as f64 - 0.5) / Self::PER_DECADE)
        };
        mid.clamp(self.min, self.max)
    }

    /// Adds `x`; a value that is not finite is not a measurement and is left out.
    pub fn add(&mut self, x: f64) {
        if !x.is_finite() {
            return;
        }
        self.bins[Self::bin(x.max(0.0))] += 1;
        self.count += 1;
        self.sum += x;
        self.min = self.min.min(x);
        self.max = self.max.max(x);
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    /// The `q`-quantile (0 ≤ q ≤ 1); `None` of an empty sample.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        if self.count == 0 {
            return None;
        }
        let rank = ((self.count - 1) as f64 * q.clamp(0.0, 1.0)).round() as u64;
        let mut seen = 0;
        for (b, &n) in self.bins.iter().enumerate() {
            seen += n;
            if seen > rank {
                return Some(self.value(b));
            }
        }
        Some(self.max)
    }

    /// min / avg / median / p99 / max, as [`Stats::of`] gives of a kept sample.
    pub fn stats(&self) -> Option<Stats> {
        Some(Stats {
            min: (self.count > 0).then_some(self.min)?,
            avg: self.sum / self.count as f64,
            median: self.quantile(0.5)?,
            p99: self.quantile(0.99)?,
            max: self.max,
        })
    }
}

/// min / avg / median / p95 / max of a sample, and its size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    pub count: u64,
    pub min: f64,
    pub avg: f64,
    pub median: f64,
    pub p95: f64,
    pub max: f64,
}

impl Spread {
    pub fn of(h: &Histogram) -> Option<Self> {
        let s = h.stats()?;
        Some(Self {
            count: h.count(),
            min: s.min,
            avg: s.avg,
            median: s.median,
            p95: h.quantile(0.95)?,
            max: s.max,
        })
    }
}

/// The mean of a sample; `None` when it is empty.
pub fn mean(xs: &[f64]) -> Option<f64> {
    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
}

/// The raw per-step timing samples of a run, ms.
#[derive(Debug, Clone, Default)]
pub struct Samples {
    pub t_mpc_ms: Vec<f64>,
    pub t_total_ms: Vec<f64>,
    pub t_mpc_by_group_size_ms: BTreeMap<usize, Vec<f64>>,
    pub t_mpc_follower_ms: Vec<f64>,
}

/// Where a robot that did not reach its goal was left.
#[derive(Debug, Clone, Serialize)]
pub struct Unfinished {
    pub robot: usize,
    /// The area it was in (by the claims, or by its position for `never`/`joint`).
    pub area: String,
    /// The last area it held (its own area for `never`/`joint`).
    /// `None` where the reporter does not know (a distributed run's sim sees no claims).
    pub held_to: Option<String>,
    pub goal: String,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: Option<f64>,
    /// Its agent process was gone at the end (killed, or unreachable for a whole lease).
    pub agent_gone: bool,
    /// Whether its route ahead needs an area a gone agent's robot holds (`directly`), or one
    /// held by a robot so blocked (`behind`).
    pub blocked_by_gone_agent: Blocked,
}

/// What one run did.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    pub seed: u64,
    pub method: Method,
    pub robots: usize,
    pub starts: Vec<String>,
    pub goals: Vec<String>,
    /// Every robot reached its goal, with no collision, before the deadline.
    pub success: bool,
    pub robots_done: usize,
    /// Robot–robot contacts.
    pub collisions: usize,
    pub wall_contacts: usize,
    pub infeasible_solves: usize,
    pub capped_solves: usize,
    /// Sim steps in which some robot's disc was outside the areas it held (must be 0).
    pub left_held_areas: usize,
    /// Mean over control cycles of the size of the largest coordinating group `|F|`: the claim
    /// policy's groups (`claim`), the groups solved jointly (`joint`), 1 for `never` (nobody
    /// coordinates). `None` when no control cycle was observed.
    pub largest_group_mean: Option<f64>,
    /// MPC computation time per control step (wall clock), ms: one sample per robot step
    /// (`claim`, `never`) or per group solve (`joint`, whose one QP serves the whole group).
    /// `None` when no step solved a QP.
    pub t_mpc_ms: Option<Stats>,
    /// `t_mpc_ms` by the number of robots in the QP.
    pub t_mpc_by_group_size_ms: BTreeMap<usize, Stats>,
    /// Clarabel's own `solve_time` summed over the step's subproblems, ms (reads higher than
    /// `t_mpc_ms`, the wall clock around the whole step; kept for comparison).
    pub t_solver_ms: Option<Stats>,
    /// Configuration + MPC + the claim updates since the robot's last sample, on the same
    /// steps as `t_mpc_ms` (each step that solved a QP), ms, so `t_total_ms` ≥ `t_mpc_ms`
    /// sample by sample (`joint`: grouping + the members' configuration + the joint MPC, per
    /// group solve). Over processes the claim updates run in the coordinator and are not in
    /// it: they are the coordinator's own figure.
    pub t_total_ms: Option<Stats>,
    /// Sim time at which each robot arrived, s.
    pub arrival_s: Vec<Option<f64>>,
    /// Sim time until the last robot arrived, s (`None` unless every robot arrived).
    pub makespan_s: Option<f64>,
    /// The robots that did not arrive, and where they were left.
    pub unfinished: Vec<Unfinished>,
    /// Robots that did not arrive although their agent was alive and nothing they needed was
    /// held by a gone agent's robot: a deadlock or a stall (must be 0).
    pub stranded: usize,
    /// Each robot's task time driving alone on the same map, from the same start to the same
    /// goal, with the same controller: the free-flow lower bound of its `arrival_s`, s (`None`
    /// where not measured: over processes, or where it did not arrive alone either).
    pub t_solo_s: Vec<Option<f64>>,
    /// `100 × (mean T_1 / mean t_solo − 1)` over the robots that arrived both ways: how much
    /// coordination slowed the fleet against each robot driving alone (`None`: not measured).
    pub delay_pct: Option<f64>,
    /// Each robot's time spent stopped or braking at the end of its held areas for want of a
    /// grant, s ([`crate::waits`]; `None` where there are no grants: `never`, `joint`, or not
    /// measured: over processes).
    pub wait_s: Vec<Option<f64>>,
    /// The areas waited for, longest total wait first (empty where `wait_s` is not measured).
    pub waits: Vec<crate::waits::AreaWait>,
    /// Control steps in which some area was held by two robots at once (one following the
    /// other); `None` where there are no claims or it was not measured.
    pub shared_holds: Option<usize>,
    /// Requests granted to robots that had waited at the closed exit of what they held
    /// ([`claimnav_coordinator::asking`]); `None` where there are no claims or it was not
    /// measured.
    pub nudges: Option<u64>,
    /// `t_mpc_ms` of the steps in which the robot followed another (its QP kept behind a
    /// leader); `None` when no robot followed.
    pub t_mpc_follower_ms: Option<Stats>,
    /// Each robot's position at the start and where it ended, `[x_m, y_m]` (`None`: no
    /// position of it known).
    pub start_m: Vec<Option<[f64; 2]>>,
    pub end_m: Vec<Option<[f64; 2]>>,
    /// Every raw timing sample, for aggregating over runs.
    #[serde(skip)]
    pub samples: Samples,
    #[serde(skip)]
    pub trajectories: Vec<Vec<Vec2>>,
    #[serde(skip)]
    pub contact_points: Vec<Vec2>,
    /// The run step by step, when asked for (`RunConfig::record`).
    #[serde(skip)]
    pub recording: Option<claimnav_record::Recording>,
}

/// `[x_m, y_m]`.
pub type Point = [f64; 2];

/// Each trajectory's first and last position: [`RunResult::start_m`], [`RunResult::end_m`].
pub fn ends(trajectories: &[Vec<Vec2>]) -> (Vec<Option<Point>>, Vec<Option<Point>>) {
    let at = |p: Option<&Vec2>| p.map(|p| [p.x, p.y]);
    trajectories
        .iter()
        .map(|t| (at(t.first()), at(t.last())))
        .unzip()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    /// Nothing measured is `null`, never a row of zeros or a group size of 1.
    #[test]
    fn a_histogram_keeps_extremes_exact_and_quantiles_within_its_bins() {
        let mut h = Histogram::new();
        assert_eq!(h.stats(), None, "nothing measured is no statistic");
        for i in 1..=1000 {
            h.add(f64::from(i) * 0.01);
        }
        h.add(f64::NAN);
        let s = h.stats().unwrap();
        assert_eq!((h.count(), s.min, s.max), (1000, 0.01, 10.0));
        assert!((s.avg - 5.005).abs() < 1e-9);
        for (q, exact) in [(0.5, 5.0), (0.99, 9.9)] {
            let got = h.quantile(q).unwrap();
            assert!((got / exact - 1.0).abs() < 0.03, "q{q}: {got} vs {exact}");
        }
    }

    #[test]
    fn an_empty_sample_is_null_not_zero() {
        assert_eq!(Stats::of(&[]), None);
        assert_eq!(mean(&[]), None);
        let v = serde_json::to_value(Stats::of(&[])).unwrap();
        assert!(v.is_null());
        let s = Stats::of(&[3.0, 1.0, 2.0]).unwrap();
        assert_eq!((s.min, s.median, s.max, s.avg), (1.0, 2.0, 3.0, 2.0));
        let mut by = BTreeMap::new();
        by.insert(1, vec![]);
        by.insert(2, vec![5.0]);
        assert_eq!(Stats::of_each(&by).keys().copied().collect::<Vec<_>>(), [2]);
    }

    /// A summary of no run reports no percentage and no timing.
    #[test]
    fn a_summary_of_no_run_is_null() {
        let s = crate::bench::Summary::of("s1", Method::Claim, 3, &[]);
        let v = serde_json::to_value(&s).unwrap();
        for key in [
            "success_pct",
            "collision_pct",
            "infeasible_pct",
            "largest_group_mean",
            "t_mpc_ms",
            "t_total_ms",
            "t_task_s",
        ] {
            assert!(v[key].is_null(), "{key}: {}", v[key]);
        }
    }
}
