//! Controller configuration from claims (paper, "Controller Configuration").
//!
//! A robot holds the run `p[k..=h]` of its route. The interfaces between consecutive held areas
//! are *active*: the reference path goes through their midpoints. Every other edge of a held area
//! is a wall: a physical boundary, or an *inactive* interface (a virtual wall, so the robot
//! cannot drive into an area it does not hold). The path ends at the goal when the goal is held,
//! otherwise just short of the exit of the last held area, where the robot waits for its next
//! claim.

use claimnav_map::geometry::{convex_contains, uncovered};
use claimnav_map::{AreaId, BoundaryShape, InterfaceId, SemanticMap, Vec2};

use crate::mpc::Wall;

/// Whether a robot with its centre at `c` and radius `r` has crossed from area `here` into
/// `next`: its centre is in `next` and its disc entirely clear of `here`. Only then is `here`
/// released, so at every moment the disc lies in areas the robot holds.
pub fn has_crossed(map: &SemanticMap, here: AreaId, next: AreaId, c: Vec2, r: f64) -> bool {
    disc_clear_of(map, here, c, r) && convex_contains(&map.area(next).polygon, c)
}

/// Whether a disc at `c` of radius `r` lies entirely outside area `a`.
fn disc_clear_of(map: &SemanticMap, a: AreaId, c: Vec2, r: f64) -> bool {
    !claimnav_map::geometry::disc_touches(&map.area(a).polygon, c, r - 1e-9)
}

/// The route index a robot at `c` has reached from index `k`, crossing at most up to `limit`
/// (the last area it holds): past every area its disc has cleared, provided its centre lies
/// ahead, in `route[..=limit]`. Usually one area on; more when the robot was not observed for
/// a while (a lost pose at wall-clock pace, a paused agent).
pub fn advance_index(
    map: &SemanticMap,
    route: &[AreaId],
    k: usize,
    limit: usize,
    c: Vec2,
    r: f64,
) -> usize {
    let end = limit.min(route.len().saturating_sub(1));
    let mut j = k;
    while j < end && disc_clear_of(map, route[j], c, r) {
        j += 1;
    }
    let ahead = route[j.min(end)..=end]
        .iter()
        .any(|a| convex_contains(&map.area(*a).polygon, c));
    if j > k && ahead { j } else { k }
}

/// What the MPC needs for one control step, derived from the robot's claims.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    pub walls: Vec<Wall>,
    /// From the robot's position through the active interfaces to the target.
    pub path: Vec<Vec2>,
    /// Whether the path ends at the goal (else at the exit of the last held area).
    pub ends_at_goal: bool,
}

/// What a robot holds: `route[k..=held_to]`, where `interfaces[t]` joins `route[t]` and
/// `route[t + 1]`.
#[derive(Debug, Clone, Copy)]
pub struct Holding<'a> {
    pub route: &'a [AreaId],
    pub interfaces: &'a [InterfaceId],
    pub k: usize,
    pub held_to: usize,
}

/// The configuration for a robot at `position`; `goal_m` is the goal point in the last area;
/// `clearance_m` is how far short of an inactive exit the path stops (at most half way back to
/// the last held area's centroid).
pub fn configure(
    map: &SemanticMap,
    holding: Holding<'_>,
    position: Vec2,
    goal_m: Vec2,
    clearance_m: f64,
) -> ControllerConfig {
    let Holding {
        route,
        interfaces,
        k,
        held_to,
    } = holding;
    let last = route.len().saturating_sub(1);
    let held_to = held_to.min(last);
    let k = k.min(held_to);
    let held = &route[k..=held_to];
    let active: Vec<[Vec2; 2]> = interfaces[k..held_to.min(interfaces.len())]
        .iter()
        .map(|i| map.interface(*i).segment)
        .collect();
    let mut walls = Vec::new();
    for &a in held {
        let poly = &map.area(a).polygon;
        for e in 0..poly.len() {
            for piece in uncovered(poly[e], poly[(e + 1) % poly.len()], &active) {
                walls.push(Wall::Segment(piece));
            }
        }
    }
    for b in map
        .boundaries
        .iter()
        .filter(|b| b.areas.iter().any(|a| held.contains(a)))
    {
        match &b.shape {
            BoundaryShape::Segment(s) => walls.push(Wall::Segment(*s)),
            BoundaryShape::Polygon(p) => walls.push(Wall::Polygon(p.clone())),
        }
    }
    // The robot may already be across an interface while its disc still overlaps the area behind
    // (claims advance only when the disc is clear): route from the furthest held area its centre
    // is in, not back through the interface it has just passed.
    let from = (k..=held_to)
        .rev()
        .find(|&j| convex_contains(&map.area(route[j]).polygon, position))
        .unwrap_or(k);
    // The path's points: the robot, each active interface ahead (with the area it leads into),
    // the end.
    let mut points: Vec<PathPoint> = vec![(position, None)];
    let ahead_to = held_to.min(interfaces.len());
    points.extend((from..ahead_to).map(|j| {
        let i = interfaces[j];
        (
            map.interface(i).midpoint(),
            Some((i, route[j], route[j + 1])),
        )
    }));
    let ends_at_goal = held_to == last;
    if ends_at_goal {
        points.push((goal_m, None));
    } else if let Some(exit) = interfaces.get(held_to).map(|i| map.interface(*i)) {
        // Short of the exit: back from its midpoint towards the held area's centroid.
        let m = exit.midpoint();
        let inward = map.area(route[held_to]).centroid - m;
        let n = inward.norm();
        points.push((
            if n > 1e-9 {
                m + inward.scale(clearance_m.min(0.5 * n) / n)
            } else {
                m
            },
            None,
        ));
    }
    let path = clear_of_walls(map, &points, &walls);
    ControllerConfig {
        walls,
        path,
        ends_at_goal,
    }
}

/// A point of the path, and when it is an interface's midpoint: the interface, the area it
/// leads out of and the one it leads into.
type PathPoint = (Vec2, Option<(InterfaceId, AreaId, AreaId)>);

/// How far a leg of the path must keep from every wall, m: a robot's radius and 2 cm.
const LEG_CLEARANCE_M: f64 = claimnav_map::robot::RADIUS_M + 0.02;
/// How far into an area the path goes straight across an interface when a straight leg would
/// graze a wall, m.
const CROSS_DEPTH_M: f64 = 0.35;

/// The reference path through `points`. A leg from or to an interface's midpoint that would
/// run along a wall (from one dock to the one beside it through the junction they share, the
/// leg from midpoint to midpoint lies on the junction's edge and through the end of the wall
/// between the docks) is replaced by one that crosses the interface straight: a point
/// [`CROSS_DEPTH_M`] into the area on its far (or near) side, where that point lies in the area
/// (not before the first interface: the leg from the robot starts where the robot is).
/// Elsewhere the path is the points themselves (the straight legs the MPC has always tracked).
fn clear_of_walls(map: &SemanticMap, points: &[PathPoint], walls: &[Wall]) -> Vec<Vec2> {
    let grazes = |a: Vec2, b: Vec2| {
        walls.iter().any(|w| match w {
            Wall::Segment([c, d]) => {
                claimnav_map::geometry::segment_distance(a, b, *c, *d) < LEG_CLEARANCE_M
            }
            Wall::Polygon(p) => {
                claimnav_map::geometry::convex_distance(p, &[a, b]) < LEG_CLEARANCE_M
            }
        })
    };
    // The point `depth` straight across interface `i` into `area`, if it lies in that area.
    let across = |i: InterfaceId, area: AreaId| -> Option<Vec2> {
        let f = map.interface(i);
        let [a, b] = f.segment;
        let t = b - a;
        let len = t.norm();
        if len < 1e-9 {
            return None;
        }
        let m = f.midpoint();
        let mut n = Vec2::new(-t.y / len, t.x / len);
        if n.dot(map.area(area).centroid - m) < 0.0 {
            n = n.scale(-1.0);
        }
        let p = m + n.scale(CROSS_DEPTH_M);
        convex_contains(&map.area(area).polygon, p).then_some(p)
    };
    let mut path = Vec::with_capacity(points.len() + 4);
    for (j, &(p, via)) in points.iter().enumerate() {
        path.push(p);
        let Some(&(q, next_via)) = points.get(j + 1) else {
            break;
        };
        if !grazes(p, q) {
            continue;
        }
        if let Some((i, _, into)) = via {
            path.extend(across(i, into));
        }
        // Not on the first leg: the robot is where it is, and a point behind it would turn it
        // back.
        if let Some((i, out_of, _)) = next_via.filter(|_| j > 0) {
            path.extend(across(i, out_of));
        }
    }
    path
}

/// How close to the exit of its last held area a robot must be to count as waiting there, m:
/// a full-speed braking distance (0.5 m/s at 0.5 m/s², 0.25 m), the path's clearance short of
/// the interface and 0.1 m.
pub const WAIT_ZONE_M: f64 = 0.25 + claimnav_map::robot::PATH_CLEARANCE_M + 0.1;

/// A robot slower than this fraction of its top speed near an exit it may not cross is
/// waiting (braking or stopped).
pub const WAIT_SPEED_FRACTION: f64 = 0.8;

/// The area a robot waits for this step, if it waits: it does not hold its route to the goal,
/// is within [`WAIT_ZONE_M`] of the exit of its last held area, or holds nothing beyond the
/// area it is in (a robot at a station whose next leg is not granted waits wherever it
/// stands), and is slower than [`WAIT_SPEED_FRACTION`] of its top speed (stopped, or braking
/// for an interface it may not cross yet). What the runs report as `wait_s` and `wait_pct`.
pub fn waiting_for(
    map: &SemanticMap,
    holding: Holding<'_>,
    position: Vec2,
    speed_mps: f64,
    v_max_mps: f64,
) -> Option<AreaId> {
    let next = *holding.route.get(holding.held_to + 1)?;
    let placed = holding.held_to == holding.k || near_closed_exit(map, holding, position);
    (placed && slow(speed_mps, v_max_mps)).then_some(next)
}

/// Whether a robot that does not hold its route to the goal is slower than
/// [`WAIT_SPEED_FRACTION`] of its top speed within [`WAIT_ZONE_M`] of the exit of its last held
/// area: stopped or braking at an interface it may not cross yet. The lifelong runner and the
/// lifelong coordinator process nudge a robot that has been so for `NUDGE_AFTER_S` (0.2 s) and
/// holds nothing ahead; a robot standing deeper in its area (at a station's centre) is not
/// nudged (nudging those too, as the coordinator process did until protocol 8, cost xl's 30
/// robots more than half their tasks in 600 s, or a stall, tried on top of `ea41dd4`:
/// docs/BENCHMARKS.md, "Lifelong operation").
pub fn at_closed_exit(
    map: &SemanticMap,
    holding: Holding<'_>,
    position: Vec2,
    speed_mps: f64,
    v_max_mps: f64,
) -> bool {
    near_closed_exit(map, holding, position) && slow(speed_mps, v_max_mps)
}

/// Within [`WAIT_ZONE_M`] of the exit of the last held area, when there is one to wait for.
fn near_closed_exit(map: &SemanticMap, holding: Holding<'_>, position: Vec2) -> bool {
    let h = holding.held_to;
    let (Some(_), Some(&exit)) = (holding.route.get(h + 1), holding.interfaces.get(h)) else {
        return false;
    };
    let seg = map.interface(exit).segment;
    claimnav_map::geometry::distance_to_segment(position, seg[0], seg[1]) <= WAIT_ZONE_M
}

/// Slower than [`WAIT_SPEED_FRACTION`] of the top speed.
fn slow(speed_mps: f64, v_max_mps: f64) -> bool {
    speed_mps.abs() < WAIT_SPEED_FRACTION * v_max_mps
}

#[cfg(test)]
mod tests {
    use super::*;

    const THREE: &str = r#"
[[area]]
id = "A"
polygon = [[0, 0], [1, 0], [1, 0.8], [0, 0.8]]
[[area]]
id = "B"
polygon = [[1, 0], [2, 0], [2, 0.8], [1, 0.8]]
[[area]]
id = "C"
polygon = [[2, 0], [3, 0], [3, 0.8], [2, 0.8]]
[[interface]]
id = "AB"
areas = ["A", "B"]
segment = [[1, 0], [1, 0.8]]
[[interface]]
id = "BC"
areas = ["B", "C"]
segment = [[2, 0], [2, 0.8]]
"#;

    /// A robot observed two areas on (a lost pose, a paused agent) is advanced to where it is;
    /// one whose disc still touches an area behind it is not advanced past that area.
    #[test]
    fn a_robot_seen_late_is_advanced_past_every_area_it_has_cleared() {
        let m = SemanticMap::from_toml_str(THREE, "three.toml").unwrap();
        let route = m.route(AreaId(0), AreaId(2)).unwrap().areas;
        let r = claimnav_map::robot::RADIUS_M;
        assert_eq!(advance_index(&m, &route, 0, 2, Vec2::new(0.5, 0.4), r), 0);
        assert_eq!(advance_index(&m, &route, 0, 2, Vec2::new(1.5, 0.4), r), 1);
        assert_eq!(advance_index(&m, &route, 0, 2, Vec2::new(2.5, 0.4), r), 2);
        // Not beyond what it holds.
        assert_eq!(advance_index(&m, &route, 0, 1, Vec2::new(2.5, 0.4), r), 0);
        // Its disc still over A: A is not released, whatever lies ahead.
        assert_eq!(advance_index(&m, &route, 0, 2, Vec2::new(1.1, 0.4), r), 0);
        // In C but its disc still over B: it has left A, not B.
        assert_eq!(advance_index(&m, &route, 0, 2, Vec2::new(2.1, 0.4), r), 1);
    }

    /// A robot waits when it is slow near the exit of the last area it holds, or when it holds
    /// nothing beyond its own area wherever it stands in it (at a station's centre, say).
    #[test]
    fn a_robot_holding_nothing_ahead_waits_wherever_it_stands() {
        let m = SemanticMap::from_toml_str(THREE, "three.toml").unwrap();
        let r = m.route(AreaId(0), AreaId(2)).unwrap();
        let hold = |k, held_to| Holding {
            route: &r.areas,
            interfaces: &r.interfaces,
            k,
            held_to,
        };
        let v_max = 0.5;
        let far_in_a = Vec2::new(0.2, 0.4);
        // Holding only A, at rest far from A's exit: it waits for B.
        assert_eq!(
            waiting_for(&m, hold(0, 0), far_in_a, 0.0, v_max),
            Some(AreaId(1))
        );
        // …but not while it drives at speed.
        assert_eq!(waiting_for(&m, hold(0, 0), far_in_a, 0.45, v_max), None);
        // Holding A and B, far from B's exit (BC at x = 2): not waiting, even at rest.
        assert_eq!(waiting_for(&m, hold(0, 1), far_in_a, 0.0, v_max), None);
        // In B near BC, holding A and B: braking for C.
        assert_eq!(
            waiting_for(&m, hold(0, 1), Vec2::new(1.7, 0.4), 0.1, v_max),
            Some(AreaId(2))
        );
        // Holding its route to the goal: never waiting.
        assert_eq!(waiting_for(&m, hold(0, 2), far_in_a, 0.0, v_max), None);
    }

    #[test]
    fn active_interfaces_open_and_the_inactive_exit_is_a_wall() {
        let m = SemanticMap::from_toml_str(THREE, "three.toml").unwrap();
        let r = m.route(AreaId(0), AreaId(2)).unwrap();
        // Holding A and B: AB is active (no wall there), BC is a wall, path stops short of BC.
        let wall_at = |c: &ControllerConfig, x: f64| {
            c.walls.iter().any(|w| matches!(w, Wall::Segment([a, b]) if (a.x - x).abs() < 1e-9 && (b.x - x).abs() < 1e-9))
        };
        let hold = |held_to| Holding {
            route: &r.areas,
            interfaces: &r.interfaces,
            k: 0,
            held_to,
        };
        let c = configure(&m, hold(1), Vec2::new(0.5, 0.4), Vec2::new(2.5, 0.4), 0.3);
        assert!(
            !wall_at(&c, 1.0),
            "the active interface AB must not be a wall"
        );
        assert!(wall_at(&c, 2.0), "the inactive interface BC must be a wall");
        assert!(wall_at(&c, 0.0), "the outer edge of A is a wall");
        assert!(!c.ends_at_goal);
        let end = *c.path.last().unwrap();
        // 0.3 m short of BC, capped at half the 0.5 m back to B's centroid.
        assert!(
            (end.x - 1.75).abs() < 1e-9 && (end.y - 0.4).abs() < 1e-9,
            "{end:?}"
        );
        // Holding everything: the path runs to the goal through both interface midpoints.
        let c = configure(&m, hold(2), Vec2::new(0.5, 0.4), Vec2::new(2.5, 0.4), 0.3);
        assert!(c.ends_at_goal && !wall_at(&c, 2.0));
        assert_eq!(
            c.path,
            vec![
                Vec2::new(0.5, 0.4),
                Vec2::new(1.0, 0.4),
                Vec2::new(2.0, 0.4),
                Vec2::new(2.5, 0.4)
            ]
        );
        // Already across AB (centre in B) though still holding A: the path does not go back to AB.
        let c = configure(&m, hold(2), Vec2::new(1.1, 0.4), Vec2::new(2.5, 0.4), 0.3);
        assert_eq!(
            c.path,
            vec![
                Vec2::new(1.1, 0.4),
                Vec2::new(2.0, 0.4),
                Vec2::new(2.5, 0.4)
            ]
        );
    }

    /// Two docks side by side on one junction: the straight leg between the two interfaces'
    /// midpoints runs along the junction's edge and through the end of the wall between the
    /// docks. The path crosses each interface straight instead, and no leg of it comes within a
    /// robot's radius of a wall.
    #[test]
    fn from_dock_to_the_next_dock_the_path_keeps_off_the_wall_between_them() {
        let text = claimnav_map::generate::Warehouse {
            aisles: 2,
            aisle_length_m: 1.6,
            stations_per_aisle_end: 2,
            two_lane: false,
        }
        .toml()
        .unwrap();
        let m = SemanticMap::from_toml_str(&text, "generated").unwrap();
        let id = |n: &str| m.area_by_name(n).unwrap();
        let r = m.route(id("N0_0"), id("N0_1")).unwrap();
        let start = m.area(id("N0_0")).centroid;
        let goal = m.area(id("N0_1")).centroid;
        let holding = Holding {
            route: &r.areas,
            interfaces: &r.interfaces,
            k: 0,
            held_to: r.areas.len() - 1,
        };
        let c = configure(&m, holding, start, goal, 0.1);
        assert!(
            c.path.len() > 4,
            "waypoints straight across both interfaces: {:?}",
            c.path
        );
        let radius = claimnav_map::robot::RADIUS_M;
        for leg in c.path.windows(2) {
            for w in &c.walls {
                if let Wall::Segment([a, b]) = w {
                    let d = claimnav_map::geometry::segment_distance(leg[0], leg[1], *a, *b);
                    assert!(
                        d > radius,
                        "leg {leg:?} passes {d:.3} m from wall {a:?}–{b:?}"
                    );
                }
            }
        }
        // A straight corridor keeps its straight path: no extra points.
        let m3 = SemanticMap::from_toml_str(THREE, "three.toml").unwrap();
        let r3 = m3.route(AreaId(0), AreaId(2)).unwrap();
        let holding = Holding {
            route: &r3.areas,
            interfaces: &r3.interfaces,
            k: 0,
            held_to: 2,
        };
        let c3 = configure(&m3, holding, Vec2::new(0.5, 0.4), Vec2::new(2.5, 0.4), 0.1);
        assert_eq!(c3.path.len(), 4, "{:?}", c3.path);
    }
}

/// One control step's MPC input, owned: the measured state and the configuration for holding
/// `route[k..=held_to]`, at the lowest speed limit of the held areas.
#[derive(Debug, Clone, PartialEq)]
pub struct StepInput {
    pub state: [f64; 4],
    pub conf: ControllerConfig,
    pub speed_limit_mps: f64,
    /// The robots this one follows through a shared area, as walls
    /// ([`crate::mpc::leader_wall`]); empty unless the caller adds them.
    pub leaders: Vec<Wall>,
}

impl StepInput {
    /// Configures the step of a robot in `state` (`[x_m, y_m, heading_rad, v_mps]`).
    pub fn new(
        map: &SemanticMap,
        holding: Holding<'_>,
        state: [f64; 4],
        goal: Vec2,
        clearance_m: f64,
    ) -> Self {
        let conf = configure(
            map,
            holding,
            Vec2::new(state[0], state[1]),
            goal,
            clearance_m,
        );
        let speed_limit_mps = holding.route[holding.k..=holding.held_to]
            .iter()
            .map(|a| map.area(*a).speed_limit_mps)
            .fold(f64::INFINITY, f64::min);
        Self {
            state,
            conf,
            speed_limit_mps,
            leaders: Vec::new(),
        }
    }

    pub fn input(&self) -> crate::mpc::MpcInput<'_> {
        crate::mpc::MpcInput {
            state: self.state,
            path: &self.conf.path,
            speed_limit_mps: std::slice::from_ref(&self.speed_limit_mps),
            walls: &self.conf.walls,
            leaders: &self.leaders,
        }
    }
}
