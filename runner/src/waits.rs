//! Where robots wait for grants: the breakdown that says which rule of the claim policy costs
//! the most (issue 11).
//!
//! A robot *waits* during a control step when it is not at its goal, does not hold its route
//! to the goal, is within [`WAIT_ZONE_M`] of the exit of its last held area and is slower than
//! [`WAIT_SPEED_FRACTION`] of its top speed: stopped, or braking for an interface it may not
//! cross yet. The wait is booked on the area it waits for (the next area of its route); an
//! *episode* is a maximal run of such steps for one robot and one area.

use std::collections::BTreeMap;

use claimnav_coordinator::{Claims, Ctx};
use claimnav_map::{AreaId, SemanticMap};
use serde::Serialize;

pub use claimnav_agent::config::{WAIT_SPEED_FRACTION, WAIT_ZONE_M, waiting_for};

/// Why the area waited for was not granted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WaitCause {
    /// Another robot holds it (or a sub-/super-area) and passes it the same way (same area
    /// before and after): the wait same-direction following removes.
    HeldSameWay,
    /// Another robot holds it, passes it another way (or ends its route there), and is still
    /// two or more areas short of it: a grant made long before it is used.
    HeldEarly,
    /// Another robot holds it, passes it another way (or ends there), and is in it or next to
    /// it.
    HeldOtherWay,
    /// Nobody holds it: the policy did not grant it (no free waiting place beyond it, the
    /// approach to an in-conflict goal, the head-on test, the schedule check).
    NotGranted,
}

/// Why robot `i`, waiting, was not granted its next area.
pub fn cause(ctx: &Ctx<'_>, claims: &Claims, i: usize) -> WaitCause {
    let t = claims.held_to(i) + 1;
    let Some(&area) = ctx.table.route(i).get(t) else {
        return WaitCause::NotGranted;
    };
    let others: Vec<usize> = claims.holders(ctx, area).filter(|&j| j != i).collect();
    if others.is_empty() {
        WaitCause::NotGranted
    } else if others.iter().all(|&j| claims.holds_same_way(ctx, j, i, t)) {
        WaitCause::HeldSameWay
    } else if others.iter().all(|&j| {
        let far = claims.k(j) + 2;
        (far..=claims.held_to(j)).any(|q| ctx.map.conflicts(ctx.table.route(j)[q], area))
            && !(claims.k(j)..far.min(claims.held_to(j) + 1))
                .any(|q| ctx.map.conflicts(ctx.table.route(j)[q], area))
    }) {
        WaitCause::HeldEarly
    } else {
        WaitCause::HeldOtherWay
    }
}

/// Wait time and episodes booked on one area.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AreaWait {
    pub area: String,
    pub wait_s: f64,
    pub episodes: usize,
    /// `wait_s` split by [`WaitCause`].
    pub held_same_way_s: f64,
    pub held_early_s: f64,
    pub held_other_way_s: f64,
    pub not_granted_s: f64,
}

impl AreaWait {
    fn new(area: String) -> Self {
        Self {
            area,
            wait_s: 0.0,
            episodes: 0,
            held_same_way_s: 0.0,
            held_early_s: 0.0,
            held_other_way_s: 0.0,
            not_granted_s: 0.0,
        }
    }

    fn add(&mut self, cause: WaitCause, dt_s: f64) {
        self.wait_s += dt_s;
        *match cause {
            WaitCause::HeldSameWay => &mut self.held_same_way_s,
            WaitCause::HeldEarly => &mut self.held_early_s,
            WaitCause::HeldOtherWay => &mut self.held_other_way_s,
            WaitCause::NotGranted => &mut self.not_granted_s,
        } += dt_s;
    }

    fn merge(&mut self, o: &Self) {
        self.wait_s += o.wait_s;
        self.episodes += o.episodes;
        self.held_same_way_s += o.held_same_way_s;
        self.held_early_s += o.held_early_s;
        self.held_other_way_s += o.held_other_way_s;
        self.not_granted_s += o.not_granted_s;
    }
}

/// Accumulates waits over a run.
#[derive(Debug, Clone)]
pub struct WaitLog {
    per_robot_s: Vec<f64>,
    current: Vec<Option<AreaId>>,
    by_area: BTreeMap<AreaId, AreaWait>,
}

impl WaitLog {
    pub fn new(robots: usize) -> Self {
        Self {
            per_robot_s: vec![0.0; robots],
            current: vec![None; robots],
            by_area: BTreeMap::new(),
        }
    }

    /// Books one control step of `dt_s` for robot `i`, waiting for an area, and why (or not
    /// waiting).
    pub fn observe(
        &mut self,
        map: &SemanticMap,
        i: usize,
        wait: Option<(AreaId, WaitCause)>,
        dt_s: f64,
    ) {
        let area = wait.map(|(a, _)| a);
        if let Some((a, cause)) = wait {
            self.per_robot_s[i] += dt_s;
            let e = self
                .by_area
                .entry(a)
                .or_insert_with(|| AreaWait::new(map.area(a).name.clone()));
            e.add(cause, dt_s);
            if self.current[i] != Some(a) {
                e.episodes += 1;
            }
        }
        self.current[i] = area;
    }

    /// Each robot's total wait, s, and the areas waited for, longest first.
    pub fn finish(self) -> (Vec<f64>, Vec<AreaWait>) {
        let mut areas: Vec<AreaWait> = self.by_area.into_values().collect();
        sort_longest_first(&mut areas);
        (self.per_robot_s, areas)
    }
}

/// Wait per robot by cause, s (the mean over robots of each cause's time).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ByCause {
    pub held_same_way_s: f64,
    pub held_early_s: f64,
    pub held_other_way_s: f64,
    pub not_granted_s: f64,
}

impl ByCause {
    /// The per-robot means of `areas` (the merged waits of runs with `robots` robots in all);
    /// `None` for no robot.
    pub fn per_robot(areas: &[AreaWait], robots: usize) -> Option<Self> {
        (robots > 0).then(|| {
            let sum = |f: fn(&AreaWait) -> f64| areas.iter().map(f).sum::<f64>() / robots as f64;
            Self {
                held_same_way_s: sum(|w| w.held_same_way_s),
                held_early_s: sum(|w| w.held_early_s),
                held_other_way_s: sum(|w| w.held_other_way_s),
                not_granted_s: sum(|w| w.not_granted_s),
            }
        })
    }
}

/// Longest wait first; ties by area name, so the order is reproducible.
pub fn sort_longest_first(areas: &mut [AreaWait]) {
    areas.sort_by(|a, b| b.wait_s.total_cmp(&a.wait_s).then(a.area.cmp(&b.area)));
}

/// The first `n` of `areas` (longest first) for a table: `area wait_s (episodes), …`.
pub fn longest(areas: &[AreaWait], n: usize) -> String {
    let top: Vec<String> = areas
        .iter()
        .take(n)
        .map(|w| format!("{} {:.0} ({})", w.area, w.wait_s, w.episodes))
        .collect();
    top.join(", ")
}

/// The per-area waits of several runs added up, longest first.
pub fn merge<'a>(runs: impl IntoIterator<Item = &'a [AreaWait]>) -> Vec<AreaWait> {
    let mut by: BTreeMap<&str, AreaWait> = BTreeMap::new();
    for run in runs {
        for w in run {
            by.entry(w.area.as_str())
                .or_insert_with(|| AreaWait::new(w.area.clone()))
                .merge(w);
        }
    }
    let mut out: Vec<AreaWait> = by.into_values().collect();
    sort_longest_first(&mut out);
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    /// One robot waits twice for one area and once for another: two episodes, summed times.
    #[test]
    fn waits_are_booked_per_area_and_episode() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/s1.toml");
        let map = SemanticMap::load(path).unwrap();
        let (j, e1) = (
            map.area_by_name("J").unwrap(),
            map.area_by_name("E1").unwrap(),
        );
        let mut log = WaitLog::new(2);
        let (same, other) = (WaitCause::HeldSameWay, WaitCause::HeldOtherWay);
        for wait in [
            Some((j, same)),
            Some((j, other)),
            None,
            Some((j, same)),
            Some((e1, same)),
        ] {
            log.observe(&map, 0, wait, 0.2);
        }
        log.observe(&map, 1, None, 0.2);
        let (per_robot, areas) = log.finish();
        assert!((areas[0].held_same_way_s - 0.4).abs() < 1e-9);
        assert!((areas[0].held_other_way_s - 0.2).abs() < 1e-9);
        assert!((per_robot[0] - 0.8).abs() < 1e-9 && per_robot[1] == 0.0);
        assert_eq!(areas[0].area, "J");
        assert_eq!(areas[0].episodes, 2);
        assert!((areas[0].wait_s - 0.6).abs() < 1e-9);
        assert_eq!((areas[1].area.as_str(), areas[1].episodes), ("E1", 1));
    }
}
