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
    /// `visits[a]` = every `(robot, index)` with `p_robot[index] = a`, ascending.
    visits: Vec<Vec<(u32, u32)>>,
    /// `touching[b]` = every robot whose route has an area whose exclusive set contains area
    /// bit `b`, ascending: the robots a change at `b` can affect.
    touching: Vec<Vec<u32>>,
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
        let mut visits = vec![Vec::new(); n_areas];
        for (i, r) in routes.iter().enumerate() {
            for (k, a) in r.iter().enumerate() {
                visits[a.index()].push((i as u32, k as u32));
            }
        }
        let mut touching: Vec<Vec<u32>> = vec![Vec::new(); n_areas];
        for (i, r) in routes.iter().enumerate() {
            for a in r {
                for b in map.exclusive_areas(*a).iter().copied() {
                    let t = &mut touching[b.index()];
                    if t.last() != Some(&(i as u32)) {
                        t.push(i as u32);
                    }
                }
            }
        }
        Self {
            routes,
            suffix,
            visits,
            touching,
            n_areas,
        }
    }

    /// Robots whose route needs area bit `b` somewhere (see the field doc).
    pub fn touching(&self, b: AreaId) -> &[u32] {
        &self.touching[b.index()]
    }

    /// Every `(robot, index)` whose route has `area` at that index.
    pub fn visits(&self, area: AreaId) -> &[(u32, u32)] {
        &self.visits[area.index()]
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
    /// Built from the routes (remaining areas × their exclusive lists), not from the suffix
    /// bitsets: on a large map a bitset scan per robot dominates the schedule search.
    pub fn build(map: &SemanticMap, table: &RouteTable, positions: &[usize]) -> Self {
        let mut count = vec![0u32; table.n_areas()];
        let mut stamp = vec![u32::MAX; table.n_areas()];
        for (i, &k) in positions.iter().enumerate() {
            let route = table.route(i);
            for &a in route.get(k..).unwrap_or(&[]) {
                for &b in map.exclusive_areas(a) {
                    if stamp[b.index()] != i as u32 {
                        stamp[b.index()] = i as u32;
                        count[b.index()] += 1;
                    }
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
        map.exclusive_areas(area).iter().copied().any(|a| {
            let mine = u32::from(own.is_some_and(|s| s.contains(a)));
            self.count[a.index()] > mine
        })
    }
}
