//! Routes on the area topology: the shortest travel distance from one area to another through
//! interface midpoints, respecting one-way areas.
//!
//! The search runs over *(area, interface it was entered by)* states, because whether a one-way
//! lane may be left through an interface depends on where it was entered. The path through an
//! area is measured from its entry point (the start area's centroid, or the entry interface's
//! midpoint) to its exit point (the exit interface's midpoint, or the goal area's centroid); a
//! one-way area may only be traversed with a positive component of that leg along its direction.

use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::ops::Sub;

use serde::Serialize;

use crate::{AreaId, AreaSet, InterfaceId, SemanticMap, Vec2};

/// An ordered list of areas (paper: route `p_i`), with the interfaces crossed between them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Route {
    pub areas: Vec<AreaId>,
    /// `interfaces[k]` joins `areas[k]` and `areas[k + 1]`.
    pub interfaces: Vec<InterfaceId>,
    /// Travel distance through interface midpoints, metres.
    pub length_m: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RouteError {
    #[error(
        "no route from area \"{from}\" to area \"{to}\" (one-way areas or the topology forbid it)"
    )]
    Unreachable { from: String, to: String },
}

#[derive(PartialEq)]
struct Entry {
    cost_m: f64,
    node: usize,
}
impl Eq for Entry {}
impl Ord for Entry {
    fn cmp(&self, o: &Self) -> Ordering {
        // Min-heap on cost, ties by node index so the result is deterministic.
        o.cost_m
            .total_cmp(&self.cost_m)
            .then_with(|| o.node.cmp(&self.node))
    }
}
impl PartialOrd for Entry {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

impl SemanticMap {
    fn leg_allowed(&self, area: AreaId, from: Vec2, to: Vec2) -> bool {
        match self.area(area).one_way {
            None => true,
            Some(dir) => to.sub(from).dot(dir) > 1e-9,
        }
    }

    /// The shortest route from `start` to `goal` (centroid to centroid).
    pub fn route(&self, start: AreaId, goal: AreaId) -> Result<Route, RouteError> {
        let (sp, gp) = (self.area(start).centroid, self.area(goal).centroid);
        self.route_between(start, sp, goal, gp)
    }

    /// The shortest route from `start` to `goal` that enters no area of `avoid` (nor one
    /// whose sub- or super-area is in it): how a route is found around a closed area or a
    /// dead robot. `start` itself may be in `avoid` (a robot leaves the area it is in).
    pub fn route_avoiding(
        &self,
        start: AreaId,
        goal: AreaId,
        avoid: &AreaSet,
    ) -> Result<Route, RouteError> {
        let (sp, gp) = (self.area(start).centroid, self.area(goal).centroid);
        self.search(start, sp, goal, gp, Some(avoid))
    }

    /// The shortest route from point `start_m` in area `start` to point `goal_m` in `goal`.
    pub fn route_between(
        &self,
        start: AreaId,
        start_m: Vec2,
        goal: AreaId,
        goal_m: Vec2,
    ) -> Result<Route, RouteError> {
        self.search(start, start_m, goal, goal_m, None)
    }

    fn search(
        &self,
        start: AreaId,
        start_m: Vec2,
        goal: AreaId,
        goal_m: Vec2,
        avoid: Option<&AreaSet>,
    ) -> Result<Route, RouteError> {
        let avoided = |a: AreaId| avoid.is_some_and(|s| s.intersects(self.exclusive_set(a)));
        if start != goal && avoided(goal) {
            return Err(RouteError::Unreachable {
                from: self.area(start).name.clone(),
                to: self.area(goal).name.clone(),
            });
        }
        if start == goal {
            return Ok(Route {
                areas: vec![start],
                interfaces: vec![],
                length_m: start_m.distance(goal_m),
            });
        }
        // Node 0: in `start` at `start_m`. Node 1 + 2i + s: entered interfaces[i].areas[s] via i.
        let n_nodes = 1 + 2 * self.interfaces.len();
        let node_area = |n: usize| {
            if n == 0 {
                start
            } else {
                self.interfaces[(n - 1) / 2].areas[(n - 1) % 2]
            }
        };
        let node_point = |n: usize| {
            if n == 0 {
                start_m
            } else {
                self.interfaces[(n - 1) / 2].midpoint()
            }
        };
        let mut dist = vec![f64::INFINITY; n_nodes];
        let mut prev = vec![usize::MAX; n_nodes];
        let mut heap = BinaryHeap::new();
        dist[0] = 0.0;
        heap.push(Entry {
            cost_m: 0.0,
            node: 0,
        });
        let mut best: Option<(f64, usize)> = None;
        while let Some(Entry { cost_m, node }) = heap.pop() {
            if cost_m > dist[node] {
                continue;
            }
            if best.is_some_and(|(b, _)| cost_m >= b) {
                break;
            }
            let area = node_area(node);
            let here = node_point(node);
            if area == goal && self.leg_allowed(area, here, goal_m) {
                let total = cost_m + here.distance(goal_m);
                if best.is_none_or(|(b, _)| total < b) {
                    best = Some((total, node));
                }
            }
            // Never back out through the interface just entered by: such a detour (into a
            // dead end and out again) is never shorter, a route without it exists and is as
            // legal (two legs along a one-way direction make one), and on a tie it would send
            // a robot into a dock and back, holding both for nothing.
            let entered_by = (node > 0).then(|| InterfaceId(((node - 1) / 2) as u32));
            for &iface in &self.area(area).interfaces {
                if Some(iface) == entered_by {
                    continue;
                }
                let itf = self.interface(iface);
                let exit = itf.midpoint();
                if !self.leg_allowed(area, here, exit) {
                    continue;
                }
                let Some(next_area) = itf.other(area) else {
                    continue;
                };
                if avoided(next_area) {
                    continue;
                }
                let side = usize::from(itf.areas[1] == next_area);
                let next = 1 + 2 * iface.index() + side;
                let c = cost_m + here.distance(exit);
                if c < dist[next] {
                    dist[next] = c;
                    prev[next] = node;
                    heap.push(Entry {
                        cost_m: c,
                        node: next,
                    });
                }
            }
        }
        let Some((length_m, mut node)) = best else {
            return Err(RouteError::Unreachable {
                from: self.area(start).name.clone(),
                to: self.area(goal).name.clone(),
            });
        };
        let mut areas = vec![node_area(node)];
        let mut interfaces = Vec::new();
        while node != 0 {
            interfaces.push(InterfaceId(((node - 1) / 2) as u32));
            node = prev[node];
            areas.push(node_area(node));
        }
        areas.reverse();
        interfaces.reverse();
        Ok(Route {
            areas,
            interfaces,
            length_m,
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::SemanticMap;

    /// Two one-way lanes between W and E: eastbound through L0, westbound through L1.
    const LANES: &str = r#"
[[area]]
id = "W"
polygon = [[0, 0], [1, 0], [1, 2], [0, 2]]
[[area]]
id = "C"
polygon = [[1, 0], [3, 0], [3, 2], [1, 2]]
[[area]]
id = "L0"
parent = "C"
one_way = [1, 0]
polygon = [[1, 0], [3, 0], [3, 1], [1, 1]]
[[area]]
id = "L1"
parent = "C"
one_way = [-1, 0]
polygon = [[1, 1], [3, 1], [3, 2], [1, 2]]
[[area]]
id = "E"
polygon = [[3, 0], [4, 0], [4, 2], [3, 2]]
[[interface]]
id = "w0"
areas = ["W", "L0"]
segment = [[1, 0], [1, 1]]
[[interface]]
id = "w1"
areas = ["W", "L1"]
segment = [[1, 1], [1, 2]]
[[interface]]
id = "e0"
areas = ["L0", "E"]
segment = [[3, 0], [3, 1]]
[[interface]]
id = "e1"
areas = ["L1", "E"]
segment = [[3, 1], [3, 2]]
"#;

    #[test]
    fn routes_respect_one_way_lanes_in_both_directions() {
        let m = SemanticMap::from_toml_str(LANES, "lanes.toml").unwrap();
        let n = |s| m.area_by_name(s).unwrap();
        let east = m.route(n("W"), n("E")).unwrap();
        assert_eq!(east.areas, vec![n("W"), n("L0"), n("E")]);
        let west = m.route(n("E"), n("W")).unwrap();
        assert_eq!(west.areas, vec![n("E"), n("L1"), n("W")]);
        // A robot in the eastbound lane cannot be routed back west through it.
        assert!(m.route(n("L0"), n("W")).unwrap().areas.contains(&n("L1")));
        assert!(m.vp(n("C")).contains(n("L0")) && m.barvp(n("L1")).contains(n("C")));
        assert!(m.conflicts(n("C"), n("L1")) && !m.conflicts(n("L0"), n("L1")));
    }

    /// Three docks on one junction, in a row: from the first dock to the third, the detour into
    /// the middle dock and out again (as long, its legs on one line) is never taken, and no
    /// route enters an area twice.
    #[test]
    fn a_route_never_backs_out_of_a_dead_end_it_entered() {
        let text = crate::generate::Warehouse {
            aisles: 2,
            aisle_length_m: 1.6,
            stations_per_aisle_end: 3,
            two_lane: true,
        }
        .toml()
        .unwrap();
        let m = SemanticMap::from_toml_str(&text, "generated").unwrap();
        let n = |s| m.area_by_name(s).unwrap();
        let r = m.route(n("S0_0"), n("S0_2")).unwrap();
        assert_eq!(r.areas, vec![n("S0_0"), n("K0"), n("S0_2")]);
        for a in m.stations() {
            for b in m.stations() {
                let r = m.route(a, b).unwrap();
                let mut seen = r.areas.clone();
                seen.sort();
                seen.dedup();
                assert_eq!(seen.len(), r.areas.len(), "{r:?} enters an area twice");
            }
        }
    }
}
