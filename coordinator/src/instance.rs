//! Problem instances: start and goal areas per robot, routes, and the feasibility check that
//! rejects what the paper's assumptions exclude (shared start or goal area, no schedule).
//!
//! The benchmarks draw their instances through [`draw`] + [`check`], so every run they report
//! satisfies the same documented rule.

use claimnav_map::{AreaId, InterfaceId, SemanticMap};
use serde::Serialize;

use crate::feasibility::{self, Feasibility};
use crate::fleet::RouteTable;

/// A checked instance: robot `i` drives `routes[i]` from `starts[i]` to `goals[i]`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Instance {
    pub starts: Vec<AreaId>,
    pub goals: Vec<AreaId>,
    pub routes: Vec<Vec<AreaId>>,
}

/// Why an instance was rejected.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, thiserror::Error)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum Rejection {
    #[error("robots {a} and {b} start in conflicting areas \"{area_a}\" and \"{area_b}\"")]
    SharedStart {
        a: usize,
        b: usize,
        area_a: String,
        area_b: String,
    },
    #[error("robots {a} and {b} have conflicting goal areas \"{area_a}\" and \"{area_b}\"")]
    SharedGoal {
        a: usize,
        b: usize,
        area_a: String,
        area_b: String,
    },
    #[error("robot {robot}'s goal \"{area}\" does not allow waiting")]
    GoalNoWait { robot: usize, area: String },
    #[error("robot {robot}: {message}")]
    NoRoute { robot: usize, message: String },
    #[error("no area schedule brings every robot to its goal (exhaustive search)")]
    NoSchedule,
    #[error("no schedule found within the search budget of {budget_states} states")]
    Undecided { budget_states: usize },
}

impl Rejection {
    /// A short, stable name for counting rejections by reason.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::SharedStart { .. } => "shared_start",
            Self::SharedGoal { .. } => "shared_goal",
            Self::GoalNoWait { .. } => "goal_no_wait",
            Self::NoRoute { .. } => "no_route",
            Self::NoSchedule => "no_schedule",
            Self::Undecided { .. } => "undecided",
        }
    }
}

fn pairwise_conflict(map: &SemanticMap, areas: &[AreaId]) -> Option<(usize, usize)> {
    (0..areas.len())
        .flat_map(|a| (a + 1..areas.len()).map(move |b| (a, b)))
        .find(|&(a, b)| map.conflicts(areas[a], areas[b]))
}

/// The feasibility check: distinct (non-conflicting) starts and goals, goals where waiting is
/// allowed, a route for every robot, and an area schedule that brings all robots home
/// ([`feasibility::schedule_exists`], from the start positions).
pub fn check(
    map: &SemanticMap,
    starts: &[AreaId],
    goals: &[AreaId],
    budget_states: usize,
) -> Result<Instance, Rejection> {
    let name = |a: AreaId| map.area(a).name.clone();
    if let Some((a, b)) = pairwise_conflict(map, starts) {
        return Err(Rejection::SharedStart {
            a,
            b,
            area_a: name(starts[a]),
            area_b: name(starts[b]),
        });
    }
    if let Some((a, b)) = pairwise_conflict(map, goals) {
        return Err(Rejection::SharedGoal {
            a,
            b,
            area_a: name(goals[a]),
            area_b: name(goals[b]),
        });
    }
    if let Some(robot) = goals.iter().position(|g| !map.area(*g).wait_allowed) {
        return Err(Rejection::GoalNoWait {
            robot,
            area: name(goals[robot]),
        });
    }
    let mut routes = Vec::with_capacity(starts.len());
    for (robot, (s, g)) in starts.iter().zip(goals).enumerate() {
        match map.route(*s, *g) {
            Ok(r) => routes.push(r.areas),
            Err(e) => {
                return Err(Rejection::NoRoute {
                    robot,
                    message: e.to_string(),
                });
            }
        }
    }
    let table = RouteTable::new(map, routes);
    match feasibility::schedule_exists(map, &table, &vec![0; starts.len()], budget_states) {
        Feasibility::Feasible => {}
        Feasibility::Infeasible => return Err(Rejection::NoSchedule),
        Feasibility::Unknown => return Err(Rejection::Undecided { budget_states }),
    }
    let routes = (0..table.len()).map(|i| table.route(i).to_vec()).collect();
    Ok(Instance {
        starts: starts.to_vec(),
        goals: goals.to_vec(),
        routes,
    })
}

/// Random distinct start and goal areas for `n_robots`, drawn from `candidates` (usually the
/// map's stations). `None` when there are fewer candidates than robots.
pub fn draw(
    candidates: &[AreaId],
    n_robots: usize,
    rng: &mut fastrand::Rng,
) -> Option<(Vec<AreaId>, Vec<AreaId>)> {
    if candidates.len() < n_robots {
        return None;
    }
    let mut pick = || {
        let mut c = candidates.to_vec();
        rng.shuffle(&mut c);
        c.truncate(n_robots);
        c
    };
    let starts = pick();
    let goals = pick();
    Some((starts, goals))
}

/// Why no instance could be drawn.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DrawError {
    #[error(
        "the map has {stations} stations for {robots} robots: each needs its own start and goal"
    )]
    TooFewStations { stations: usize, robots: usize },
    #[error("no feasible instance of {robots} robots drawn in {attempts} attempts (seed {seed})")]
    NoFeasibleInstance {
        robots: usize,
        attempts: usize,
        seed: u64,
    },
    /// The feasibility check passed but the route could not be found again (never expected:
    /// both search the same topology). An error, never a route of the start area alone.
    #[error("robot {robot}: no route from \"{from}\" to \"{to}\": {why}")]
    NoRoute {
        robot: usize,
        from: String,
        to: String,
        why: String,
    },
}

/// A drawn instance ready to run: the checked instance, each robot's route with its
/// interfaces, start pose (`[x_m, y_m, heading_rad]`: the start area's centroid, facing the
/// first interface) and goal point (the goal area's centroid).
#[derive(Debug, Clone, PartialEq)]
pub struct Drawn {
    pub instance: Instance,
    pub routes: Vec<(Vec<AreaId>, Vec<InterfaceId>)>,
    pub start_poses: Vec<[f64; 3]>,
    pub goal_points: Vec<[f64; 2]>,
}

/// Draws random distinct start and goal stations for `robots` with `seed` until the instance
/// passes [`check`] (and no robot's goal is its own start). Same seed, same instance: the
/// in-process runner and the coordinator process draw through this one function.
pub fn draw_feasible(
    map: &SemanticMap,
    robots: usize,
    seed: u64,
    budget_states: usize,
) -> Result<Drawn, DrawError> {
    let stations = candidate_areas(map);
    if stations.len() < robots {
        return Err(DrawError::TooFewStations {
            stations: stations.len(),
            robots,
        });
    }
    let mut rng = fastrand::Rng::with_seed(seed);
    const ATTEMPTS: usize = 1000;
    let instance = (0..ATTEMPTS)
        .find_map(|_| {
            let (s, g) = draw(&stations, robots, &mut rng)?;
            // Every robot has somewhere to go: its goal is not its start.
            if s.iter().zip(&g).any(|(a, b)| a == b) {
                return None;
            }
            check(map, &s, &g, budget_states).ok()
        })
        .ok_or(DrawError::NoFeasibleInstance {
            robots,
            attempts: ATTEMPTS,
            seed,
        })?;
    Drawn::of(map, instance)
}

impl Drawn {
    /// A checked instance ready to run: its routes, start poses and goal points.
    pub fn of(map: &SemanticMap, instance: Instance) -> Result<Self, DrawError> {
        let routes: Vec<(Vec<AreaId>, Vec<InterfaceId>)> = instance
            .starts
            .iter()
            .zip(&instance.goals)
            .enumerate()
            .map(|(robot, (s, g))| {
                map.route(*s, *g)
                    .map(|r| (r.areas, r.interfaces))
                    .map_err(|e| DrawError::NoRoute {
                        robot,
                        from: map.area(*s).name.clone(),
                        to: map.area(*g).name.clone(),
                        why: e.to_string(),
                    })
            })
            .collect::<Result<_, _>>()?;
        let start_poses = routes
            .iter()
            .map(|(areas, ifaces)| start_pose(map, areas[0], ifaces.first().copied()))
            .collect();
        let goal_points = instance
            .goals
            .iter()
            .map(|g| {
                let c = map.area(*g).centroid;
                [c.x, c.y]
            })
            .collect();
        Ok(Drawn {
            instance,
            routes,
            start_poses,
            goal_points,
        })
    }
}

/// Where a robot starts a route in `area`: `[x_m, y_m, heading_rad]`, the area's centroid,
/// facing the route's first interface (east when it has none).
pub fn start_pose(map: &SemanticMap, area: AreaId, first: Option<InterfaceId>) -> [f64; 3] {
    let c = map.area(area).centroid;
    let toward = first.map_or(c, |i| map.interface(i).midpoint());
    let d = toward - c;
    [c.x, c.y, if d.norm() > 1e-9 { d.y.atan2(d.x) } else { 0.0 }]
}

/// Areas robots may start from and be sent to: the stations, or every area that allows waiting
/// when the map marks no station.
pub fn candidate_areas(map: &SemanticMap) -> Vec<AreaId> {
    let stations = map.stations();
    if !stations.is_empty() {
        return stations;
    }
    wait_areas(map)
}

/// Every area a robot can drive into and wait in (allows waiting and has an interface).
pub fn wait_areas(map: &SemanticMap) -> Vec<AreaId> {
    map.area_ids()
        .filter(|a| map.area(*a).wait_allowed && !map.area(*a).interfaces.is_empty())
        .collect()
}
