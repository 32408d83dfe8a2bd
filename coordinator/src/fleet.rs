//! Per-instance static data: each robot's route and the suffix unions of its exclusive sets, and
//! the per-area coverage counts that answer "does area X meet another robot's remaining route?"
//! in time independent of the fleet size.

use claimnav_map::{AreaId, AreaSet, SemanticMap};

/// Routes of all robots of one instance (paper `p_i`), with precomputed suffix unions.
#[derive(Debug, Clone)]
pub struct RouteTable {
    routes: Vec<Vec<AreaId>>,
    /// `suffix[i][k]` = ∪ exclusive_set(p_i[t]) for t ≥ k: what robot i still needs from index k.
    suffix: Vec<Vec<AreaSet>>,
    n_areas: usize,
}

impl RouteTable {
    /// `routes[i]` must be non-empty.
    pub fn new(map: &SemanticMap, routes: Vec<Vec<AreaId>>) -> Self {
        let n_areas = map.areas.len();
        let suffix = routes
            .iter()
            .map(|r| {
                let mut out = vec![AreaSet::with_capacity(n_areas); r.len()];
                let mut acc = AreaSet::with_capacity(n_areas);
                for (k, a) in r.iter().enumerate().rev() {
                    acc.union_with(map.exclusive_set(*a));
                    out[k] = acc.clone();
                }
                out
            })
            .collect();
        Self {
            routes,
            suffix,
            n_areas,
        }
    }

    pub fn len(&self) -> usize {
        self.routes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.routes.is_empty()
    }

    pub fn route(&self, i: usize) -> &[AreaId] {
        &self.routes[i]
    }

    /// Index of the goal (last area) of robot `i`.
    pub fn last(&self, i: usize) -> usize {
        self.routes[i].len() - 1
    }

    /// What robot `i` still needs from index `k` on (empty past the end).
    pub fn remaining(&self, i: usize, k: usize) -> Option<&AreaSet> {
        self.suffix[i].get(k)
    }

    pub fn n_areas(&self) -> usize {
        self.n_areas
    }
}

/// For each area, how many robots' remaining routes (from the given positions) need it.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Coverage {
    count: Vec<u32>,
}

impl Coverage {
    pub fn build(table: &RouteTable, positions: &[usize]) -> Self {
        let mut count = vec![0u32; table.n_areas()];
        for (i, &k) in positions.iter().enumerate() {
            if let Some(s) = table.remaining(i, k) {
                for a in s.iter() {
                    count[a.index()] += 1;
                }
            }
        }
        Self { count }
    }

    /// Robot `i` moved from index `from` to `to` (> from): it no longer needs what only lay behind.
    pub fn advance(&mut self, table: &RouteTable, i: usize, from: usize, to: usize) {
        let (Some(old), new) = (table.remaining(i, from), table.remaining(i, to)) else {
            return;
        };
        for a in old.iter() {
            if !new.is_some_and(|n| n.contains(a)) {
                self.count[a.index()] -= 1;
            }
        }
    }

    /// Whether `area` meets the remaining route of any robot other than `i` (which is at `k_i`):
    /// paper `vp(area) ∩ C_ij ≠ ∅` for some `j`.
    pub fn meets_others(
        &self,
        map: &SemanticMap,
        table: &RouteTable,
        i: usize,
        k_i: usize,
        area: AreaId,
    ) -> bool {
        let own = table.remaining(i, k_i);
        map.exclusive_set(area).iter().any(|a| {
            let mine = u32::from(own.is_some_and(|s| s.contains(a)));
            self.count[a.index()] > mine
        })
    }
}
