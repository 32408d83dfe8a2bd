//! claimnav-sim — the simulated world (SPEC, "The simulator"): differential-drive robots whose
//! `(v, ω)` commands become wheel speeds under wheel speed and acceleration limits, integrated at
//! a fixed step (50 Hz by default, faster than the 5 Hz control rate); optional command latency
//! and pose noise; a command watchdog (no fresh command → brake to a stop, like a real base);
//! robot–robot and robot–wall contact detected with parry2d; a sim clock that only [`World::step`]
//! advances, so runs are reproducible; per-run contact metrics.
//!
//! Pure: no I/O, no wall clock, seeded randomness. Depends on `claimnav-map` only; must never
//! depend on `agent` or `coordinator` — nobody but the sim sees the simulated world, and a robot's
//! controller learns its pose only through [`World::observe`].

mod broad;

use std::collections::{BTreeSet, VecDeque};

use broad::{Aabb, Bins, Grid};

use claimnav_map::geometry::disc_in_union;
use claimnav_map::{BoundaryShape, SemanticMap, Vec2};
use parry2d_f64::math::{Pose, Vector};
use parry2d_f64::query;
use parry2d_f64::shape::{Ball, ConvexPolygon, Segment, Shape};
use serde::Serialize;

/// A planar pose in the map frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Pose2 {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
}

impl Pose2 {
    pub fn new(x_m: f64, y_m: f64, heading_rad: f64) -> Self {
        Self {
            x_m,
            y_m,
            heading_rad,
        }
    }
    pub fn position(&self) -> Vec2 {
        Vec2::new(self.x_m, self.y_m)
    }
}

/// A velocity command (what the agent's MPC sends), stamped with the sim time it was issued.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Command {
    pub v_mps: f64,
    pub omega_radps: f64,
    pub stamp_s: f64,
}

/// The robot base.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BaseParams {
    /// Robot disc radius, m (paper Table I `r_v`).
    pub radius_m: f64,
    /// Distance between the wheels, m.
    pub wheel_base_m: f64,
    /// Largest wheel surface speed, m/s.
    pub wheel_speed_max_mps: f64,
    /// Largest wheel acceleration, m/s² (also the braking rate of the watchdog).
    pub wheel_accel_max_mps2: f64,
    /// A command older than this is stale: the base brakes to a stop, s.
    pub watchdog_s: f64,
}

impl Default for BaseParams {
    fn default() -> Self {
        // A 0.3 m base that can do Table I's 0.5 m/s and 0.5 rad/s together.
        Self {
            radius_m: claimnav_map::robot::RADIUS_M,
            wheel_base_m: 0.25,
            wheel_speed_max_mps: 0.6,
            wheel_accel_max_mps2: 0.6,
            watchdog_s: 0.5,
        }
    }
}

/// The simulation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SimParams {
    /// Integration step, s (0.02 s = 50 Hz).
    pub dt_s: f64,
    /// Delay between a command's arrival and its effect, s.
    pub latency_s: f64,
    /// Standard deviation of the noise on observed positions, m, and headings, rad.
    pub pose_noise_m: f64,
    pub heading_noise_rad: f64,
    pub seed: u64,
    pub base: BaseParams,
}

impl Default for SimParams {
    fn default() -> Self {
        Self {
            dt_s: 0.02,
            latency_s: 0.0,
            pose_noise_m: 0.0,
            heading_noise_rad: 0.0,
            seed: 0,
            base: BaseParams::default(),
        }
    }
}

/// What a contact was with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(tag = "with", rename_all = "snake_case")]
pub enum ContactKind {
    /// Two robots' discs touch.
    Robot { other: usize },
    /// A robot's disc touches a boundary of the map (index into `map.boundaries`).
    Boundary { boundary: usize },
    /// A robot's disc leaves the drivable space (the union of all areas).
    OffMap,
}

/// The start of a contact (counted once, when it begins).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Contact {
    pub time_s: f64,
    pub robot: usize,
    pub kind: ContactKind,
}

/// Why a call was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("robot {0} does not exist")]
    UnknownRobot(usize),
    #[error("command for robot {robot} is not finite (v = {v_mps}, ω = {omega_radps})")]
    NonFiniteCommand {
        robot: usize,
        v_mps: f64,
        omega_radps: f64,
    },
}

#[derive(Debug, Clone)]
struct Robot {
    pose: Pose2,
    wheel_left_mps: f64,
    wheel_right_mps: f64,
    /// Commands received and not yet in effect (latency), oldest first: (effective time, command).
    pending: VecDeque<(f64, Command)>,
    active: Option<Command>,
    distance_m: f64,
}

enum WallShape {
    Segment(Segment),
    Polygon(ConvexPolygon),
}

impl WallShape {
    fn shape(&self) -> &dyn Shape {
        match self {
            Self::Segment(s) => s,
            Self::Polygon(p) => p,
        }
    }
}

/// Where to look for contacts: walls and areas binned once, robots every tick ([`broad`]).
#[derive(Debug, Clone)]
struct BroadPhase {
    walls: Grid,
    areas: Grid,
    robots: Bins,
    scratch: Vec<u32>,
}

impl BroadPhase {
    fn new(map: &SemanticMap, radius_m: f64) -> Self {
        let wall_boxes: Vec<Aabb> = map
            .boundaries
            .iter()
            .map(|b| match &b.shape {
                BoundaryShape::Segment(s) => Aabb::of_points(s.iter().copied()),
                BoundaryShape::Polygon(p) => Aabb::of_points(p.iter().copied()),
            })
            .map(|b| b.unwrap_or(Aabb::around(Vec2::new(0.0, 0.0), 0.0)))
            .collect();
        let area_boxes: Vec<Aabb> = map
            .areas
            .iter()
            .map(|a| {
                Aabb::of_points(a.polygon.iter().copied()).unwrap_or(Aabb::around(a.centroid, 0.0))
            })
            .collect();
        let bounds = Aabb::of_points(
            wall_boxes
                .iter()
                .chain(&area_boxes)
                .flat_map(|b| [b.min, b.max]),
        )
        .unwrap_or(Aabb::around(Vec2::new(0.0, 0.0), 1.0));
        // Robots closer than the pair test's reach (two radii and 5 cm) lie in neighbouring
        // cells; the same cells bin walls and areas.
        let cell_m = (2.0 * radius_m + 0.05).max(0.5);
        let walls = Grid::new(bounds, cell_m, &wall_boxes);
        Self {
            robots: Bins::new(&walls),
            areas: Grid::new(bounds, cell_m, &area_boxes),
            walls,
            scratch: Vec::new(),
        }
    }
}

/// Per-run contact figures.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Metrics {
    pub robot_robot_contacts: usize,
    pub robot_wall_contacts: usize,
    pub off_map_contacts: usize,
    /// Distance driven by each robot, m.
    pub distance_m: Vec<f64>,
}

/// The simulated world: robots, walls, the sim clock.
pub struct World<'m> {
    map: &'m SemanticMap,
    params: SimParams,
    robots: Vec<Robot>,
    walls: Vec<WallShape>,
    time_s: f64,
    rng: fastrand::Rng,
    /// Contacts in progress, to count each only when it begins.
    touching: BTreeSet<(usize, ContactKind)>,
    contacts: Vec<Contact>,
    broad: BroadPhase,
}

impl std::fmt::Debug for World<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("time_s", &self.time_s)
            .field("robots", &self.robots)
            .finish_non_exhaustive()
    }
}

fn v(p: Vec2) -> Vector {
    Vector::new(p.x, p.y)
}

impl<'m> World<'m> {
    /// A world with one robot at each of `starts`, at rest, at sim time 0.
    pub fn new(map: &'m SemanticMap, starts: &[Pose2], params: SimParams) -> Self {
        let walls = map
            .boundaries
            .iter()
            .map(|b| match &b.shape {
                BoundaryShape::Segment([a, c]) => WallShape::Segment(Segment::new(v(*a), v(*c))),
                BoundaryShape::Polygon(p) => {
                    match ConvexPolygon::from_convex_polyline(p.iter().map(|q| v(*q)).collect()) {
                        Some(poly) => WallShape::Polygon(poly),
                        // The loader guarantees convexity; a polygon parry still rejects (near-collinear
                        // vertices) is kept as its first edge rather than dropped.
                        None => WallShape::Segment(Segment::new(v(p[0]), v(p[1 % p.len()]))),
                    }
                }
            })
            .collect();
        let robots = starts
            .iter()
            .map(|&pose| Robot {
                pose,
                wheel_left_mps: 0.0,
                wheel_right_mps: 0.0,
                pending: VecDeque::new(),
                active: None,
                distance_m: 0.0,
            })
            .collect();
        Self {
            map,
            params,
            robots,
            walls,
            time_s: 0.0,
            rng: fastrand::Rng::with_seed(params.seed),
            touching: BTreeSet::new(),
            contacts: Vec::new(),
            broad: BroadPhase::new(map, params.base.radius_m),
        }
    }

    /// The sim clock, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    pub fn n_robots(&self) -> usize {
        self.robots.len()
    }

    /// The true pose (for metrics and drawings; controllers use [`World::observe`]).
    pub fn pose(&self, robot: usize) -> Result<Pose2, SimError> {
        self.robots
            .get(robot)
            .map(|r| r.pose)
            .ok_or(SimError::UnknownRobot(robot))
    }

    /// Linear and angular velocity of the base, m/s and rad/s.
    /// Whether the robot is at `goal` by the arrival rule every runner applies
    /// ([`claimnav_map::robot::at_goal`]: close to the goal point and nearly stopped), from
    /// its true pose and speed. An unknown robot is not.
    pub fn at_goal(&self, robot: usize, goal: Vec2) -> bool {
        match (self.pose(robot), self.velocity(robot)) {
            (Ok(p), Ok((v, _))) => claimnav_map::robot::at_goal(p.position(), v, goal),
            _ => false,
        }
    }

    pub fn velocity(&self, robot: usize) -> Result<(f64, f64), SimError> {
        let r = self
            .robots
            .get(robot)
            .ok_or(SimError::UnknownRobot(robot))?;
        let b = self.params.base.wheel_base_m;
        Ok((
            0.5 * (r.wheel_left_mps + r.wheel_right_mps),
            (r.wheel_right_mps - r.wheel_left_mps) / b,
        ))
    }

    /// The pose as a sensor reports it (with the configured noise).
    pub fn observe(&mut self, robot: usize) -> Result<Pose2, SimError> {
        let p = self.pose(robot)?;
        let (sm, sh) = (self.params.pose_noise_m, self.params.heading_noise_rad);
        Ok(Pose2::new(
            p.x_m + sm * gaussian(&mut self.rng),
            p.y_m + sm * gaussian(&mut self.rng),
            p.heading_rad + sh * gaussian(&mut self.rng),
        ))
    }

    /// A command arrives now; it takes effect after the configured latency.
    pub fn command(&mut self, robot: usize, cmd: Command) -> Result<(), SimError> {
        if !(cmd.v_mps.is_finite() && cmd.omega_radps.is_finite() && cmd.stamp_s.is_finite()) {
            return Err(SimError::NonFiniteCommand {
                robot,
                v_mps: cmd.v_mps,
                omega_radps: cmd.omega_radps,
            });
        }
        let at = self.time_s + self.params.latency_s;
        let r = self
            .robots
            .get_mut(robot)
            .ok_or(SimError::UnknownRobot(robot))?;
        r.pending.push_back((at, cmd));
        Ok(())
    }

    /// Advances the world by one step; returns the contacts that began in it.
    pub fn step(&mut self) -> Vec<Contact> {
        let dt = self.params.dt_s;
        let base = self.params.base;
        self.time_s += dt;
        let now = self.time_s;
        for r in &mut self.robots {
            while r.pending.front().is_some_and(|(at, _)| *at <= now + 1e-12) {
                r.active = r.pending.pop_front().map(|(_, c)| c);
            }
            // The watchdog: a missing or stale command means stop.
            let (v_cmd, w_cmd) = match r.active {
                Some(c) if now - c.stamp_s <= base.watchdog_s + 1e-12 => (c.v_mps, c.omega_radps),
                _ => (0.0, 0.0),
            };
            let half = 0.5 * base.wheel_base_m;
            let clamp = |x: f64| x.clamp(-base.wheel_speed_max_mps, base.wheel_speed_max_mps);
            let (tl, tr) = (clamp(v_cmd - w_cmd * half), clamp(v_cmd + w_cmd * half));
            let dv = base.wheel_accel_max_mps2 * dt;
            r.wheel_left_mps += (tl - r.wheel_left_mps).clamp(-dv, dv);
            r.wheel_right_mps += (tr - r.wheel_right_mps).clamp(-dv, dv);
            let v_mps = 0.5 * (r.wheel_left_mps + r.wheel_right_mps);
            let w_radps = (r.wheel_right_mps - r.wheel_left_mps) / base.wheel_base_m;
            // Midpoint integration of the unicycle.
            let mid = r.pose.heading_rad + 0.5 * w_radps * dt;
            r.pose.x_m += v_mps * mid.cos() * dt;
            r.pose.y_m += v_mps * mid.sin() * dt;
            r.pose.heading_rad = wrap_angle(r.pose.heading_rad + w_radps * dt);
            r.distance_m += v_mps.abs() * dt;
        }
        self.detect_contacts()
    }

    fn detect_contacts(&mut self) -> Vec<Contact> {
        let now_touching = self.touching_now();
        let began: Vec<Contact> = now_touching
            .difference(&self.touching)
            .map(|&(robot, kind)| Contact {
                time_s: self.time_s,
                robot,
                kind,
            })
            .collect();
        self.contacts.extend(began.iter().copied());
        self.touching = now_touching;
        began
    }

    /// Every contact in the current poses: robot pairs in neighbouring cells, walls and areas
    /// binned near each robot ([`broad`]), each candidate decided exactly (parry, the on-map
    /// rule). The same set as testing everything against everything.
    fn touching_now(&mut self) -> BTreeSet<(usize, ContactKind)> {
        let radius_m = self.params.base.radius_m;
        let ball = Ball::new(radius_m);
        let b = &mut self.broad;
        b.robots
            .fill(&b.walls, self.robots.iter().map(|r| r.pose.position()));
        let mut now = BTreeSet::new();
        let r2 = 2.0 * radius_m;
        for (i, ri) in self.robots.iter().enumerate() {
            let pi = ri.pose.position();
            let at_i = Pose::translation(pi.x, pi.y);
            for cell in b.walls.neighbourhood(b.walls.cell_of(pi)) {
                for j in b.robots.in_cell(cell).filter(|&j| j > i) {
                    let pj = self.robots[j].pose.position();
                    // Cheap reject before asking parry.
                    if pi.distance(pj) > r2 + 0.05 {
                        continue;
                    }
                    if query::distance(&at_i, &ball, &Pose::translation(pj.x, pj.y), &ball)
                        .is_ok_and(|d| d.distance <= 0.0)
                    {
                        now.insert((i, ContactKind::Robot { other: j }));
                    }
                }
            }
            let reach = Aabb::around(pi, radius_m + 1e-9);
            b.walls.query(reach, &mut b.scratch);
            for &w in &b.scratch {
                let w = w as usize;
                if query::distance(&at_i, &ball, &Pose::identity(), self.walls[w].shape())
                    .is_ok_and(|d| d.distance <= 0.0)
                {
                    now.insert((i, ContactKind::Boundary { boundary: w }));
                }
            }
            // Only areas whose boxes meet the disc's can hold any of the points the on-map rule
            // tests (all lie in the disc).
            b.areas.query(reach, &mut b.scratch);
            let areas = &self.map.areas;
            let candidates = b
                .scratch
                .iter()
                .map(|&a| areas[a as usize].polygon.as_slice());
            if !disc_in_union(candidates, pi, radius_m) {
                now.insert((i, ContactKind::OffMap));
            }
        }
        now
    }

    /// Every contact that began so far, in time order.
    pub fn contacts(&self) -> &[Contact] {
        &self.contacts
    }

    /// Each robot–robot contact as (robot, sample index) in a trajectory sampled every
    /// `sample_dt_s` from time 0: where to mark it on a drawing.
    pub fn robot_contact_samples(&self, sample_dt_s: f64) -> Vec<(usize, usize)> {
        self.contacts
            .iter()
            .filter(|c| matches!(c.kind, ContactKind::Robot { .. }))
            .map(|c| (c.robot, (c.time_s / sample_dt_s).round() as usize))
            .collect()
    }

    pub fn metrics(&self) -> Metrics {
        let count =
            |f: fn(&ContactKind) -> bool| self.contacts.iter().filter(|c| f(&c.kind)).count();
        Metrics {
            robot_robot_contacts: count(|k| matches!(k, ContactKind::Robot { .. })),
            robot_wall_contacts: count(|k| matches!(k, ContactKind::Boundary { .. })),
            off_map_contacts: count(|k| matches!(k, ContactKind::OffMap)),
            distance_m: self.robots.iter().map(|r| r.distance_m).collect(),
        }
    }
}

pub use claimnav_map::geometry::wrap_angle;

/// A standard normal sample (Box–Muller) from the seeded generator.
fn gaussian(rng: &mut fastrand::Rng) -> f64 {
    let u1 = rng.f64().max(f64::MIN_POSITIVE);
    let u2 = rng.f64();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed setup should panic

    use super::*;

    /// The contacts as the sim found them before the broad phase: every robot pair, every wall,
    /// every area.
    fn touching_everything(w: &World<'_>) -> BTreeSet<(usize, ContactKind)> {
        let r = w.params.base.radius_m;
        let ball = Ball::new(r);
        let at = |p: Pose2| Pose::translation(p.x_m, p.y_m);
        let mut now = BTreeSet::new();
        for (i, ri) in w.robots.iter().enumerate() {
            for (j, rj) in w.robots.iter().enumerate().skip(i + 1) {
                if query::distance(&at(ri.pose), &ball, &at(rj.pose), &ball)
                    .is_ok_and(|d| d.distance <= 0.0)
                {
                    now.insert((i, ContactKind::Robot { other: j }));
                }
            }
            for (k, wall) in w.walls.iter().enumerate() {
                if query::distance(&at(ri.pose), &ball, &Pose::identity(), wall.shape())
                    .is_ok_and(|d| d.distance <= 0.0)
                {
                    now.insert((i, ContactKind::Boundary { boundary: k }));
                }
            }
            let all = w.map.areas.iter().map(|a| a.polygon.as_slice());
            if !disc_in_union(all, ri.pose.position(), r) {
                now.insert((i, ContactKind::OffMap));
            }
        }
        now
    }

    #[test]
    fn the_broad_phase_finds_exactly_the_contacts_of_testing_everything() {
        let map =
            SemanticMap::from_toml_str(include_str!("../../scenarios/s4.toml"), "s4.toml").unwrap();
        let mut rng = fastrand::Rng::with_seed(16);
        let (mut robot, mut wall, mut off) = (0, 0, 0);
        for round in 0..200 {
            // Robots anywhere in and a little beyond the map, half of them in clumps so that
            // pairs touch.
            let n = 1 + rng.usize(..120);
            let mut starts: Vec<Pose2> = Vec::new();
            while starts.len() < n {
                let p = if starts.len() % 2 == 1 && rng.bool() {
                    let q = starts[rng.usize(..starts.len())];
                    Pose2::new(
                        q.x_m + rng.f64() * 0.7 - 0.35,
                        q.y_m + rng.f64() * 0.7 - 0.35,
                        0.0,
                    )
                } else {
                    Pose2::new(rng.f64() * 18.0 - 1.5, rng.f64() * 13.0 - 2.5, 0.0)
                };
                starts.push(p);
            }
            let mut w = World::new(&map, &starts, SimParams::default());
            let expected = touching_everything(&w);
            assert_eq!(w.touching_now(), expected, "round {round}: {n} robots");
            for (_, k) in &expected {
                match k {
                    ContactKind::Robot { .. } => robot += 1,
                    ContactKind::Boundary { .. } => wall += 1,
                    ContactKind::OffMap => off += 1,
                }
            }
        }
        assert!(
            robot > 100 && wall > 100 && off > 100,
            "every kind of contact must be exercised: {robot} robot, {wall} wall, {off} off-map"
        );
    }
}
