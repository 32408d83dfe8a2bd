//! Where a lifelong run's tasks come from, and where its robots start: one rule for the
//! in-process run (`claimnav sim --lifelong`) and the coordinator process (`claimnav run
//! --lifelong`), so both draw the same stream from the same seed.

use claimnav_map::{AreaId, SemanticMap};

use super::{Dispatcher, Fleet, TaskSpec};
use crate::instance::{self, DrawError};

/// A task the run submits at a time of its own (a task file's line).
#[derive(Debug, Clone, PartialEq)]
pub struct Planned {
    pub at_s: f64,
    pub spec: TaskSpec,
}

impl From<super::file::FileTask> for Planned {
    fn from(t: super::file::FileTask) -> Self {
        Self {
            at_s: t.at_s,
            spec: t.spec,
        }
    }
}

/// Where a lifelong run's tasks come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Tasks {
    /// A random station for any robot each time a robot is free (drawn with the run's seed),
    /// with this dwell.
    Random { dwell_s: f64 },
    /// The tasks given, each submitted at its time; patrols among them run until the end.
    /// Empty: only the tasks submitted from outside (the coordinator's task API).
    Listed(Vec<Planned>),
}

/// Distinct start stations for `robots` (no two conflicting), drawn with `seed`.
pub fn draw_starts(map: &SemanticMap, robots: usize, seed: u64) -> Result<Vec<AreaId>, DrawError> {
    let candidates = instance::candidate_areas(map);
    if candidates.len() < robots {
        return Err(DrawError::TooFewStations {
            stations: candidates.len(),
            robots,
        });
    }
    let mut rng = fastrand::Rng::with_seed(seed);
    for _ in 0..1000 {
        let mut c = candidates.clone();
        rng.shuffle(&mut c);
        c.truncate(robots);
        if (0..robots).all(|a| (a + 1..robots).all(|b| !map.conflicts(c[a], c[b]))) {
            return Ok(c);
        }
    }
    Err(DrawError::NoFeasibleInstance {
        robots,
        attempts: 1000,
        seed,
    })
}

/// What one [`Source::feed`] submitted.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Fed {
    pub submitted: u64,
    /// Planned tasks the dispatcher refused (a task file checked against the map is not).
    pub refused: u64,
    /// Free robots for which no station was open (random tasks): none they can reach, or
    /// all taken.
    pub starved: Vec<usize>,
}

/// The task stream of a run: planned tasks at their times, or a random station for each free
/// robot.
#[derive(Debug)]
pub struct Source {
    planned: std::iter::Peekable<std::vec::IntoIter<Planned>>,
    random_dwell_s: Option<f64>,
    rng: fastrand::Rng,
    stations: Vec<AreaId>,
    /// When each robot last became free (its task done, or out of the way), s.
    free_since_s: Vec<f64>,
    was_free: Vec<bool>,
}

impl Source {
    pub fn new(map: &SemanticMap, robots: usize, tasks: &Tasks, seed: u64) -> Self {
        let (mut planned, random_dwell_s) = match tasks {
            Tasks::Listed(v) => (v.clone(), None),
            Tasks::Random { dwell_s } => (Vec::new(), Some(*dwell_s)),
        };
        planned.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        Self {
            planned: planned.into_iter().peekable(),
            random_dwell_s,
            rng: fastrand::Rng::with_seed(seed ^ 0x7A5C_5EED),
            stations: instance::candidate_areas(map),
            free_since_s: vec![0.0; robots],
            was_free: vec![true; robots],
        }
    }

    /// Submits what is due at `now_s`: the planned tasks whose time has come, then (random
    /// tasks) a station for each robot that is free and has nothing queued for it — one no
    /// other robot is bound for, no open task wants, and it can reach; of those one nobody
    /// stands at if there is one, else one a robot is leaving — the robot free the longest
    /// first (stations can run short: in robot order the high ids would find none, and idle).
    pub fn feed(&mut self, fleet: &Fleet<'_>, dispatch: &mut Dispatcher, now_s: f64) -> Fed {
        let map = fleet.map;
        let n = fleet.n_robots();
        let mut fed = Fed::default();
        while let Some(p) = self.planned.next_if(|p| p.at_s <= now_s) {
            match dispatch.submit(fleet, p.spec, now_s) {
                Ok(_) => fed.submitted += 1,
                Err(_) => fed.refused += 1,
            }
        }
        if let Some(dwell_s) = self.random_dwell_s {
            let mut free: Vec<usize> = (0..n).filter(|&i| dispatch.is_free(i)).collect();
            free.sort_by(|&a, &b| {
                self.free_since_s[a]
                    .total_cmp(&self.free_since_s[b])
                    .then(a.cmp(&b))
            });
            for i in free {
                if !dispatch.is_free(i) || dispatch.open_tasks().any(|t| t.spec.robot == Some(i)) {
                    continue;
                }
                // Stations no other robot is bound for (or stays at) and no open task wants,
                // that it can reach from where it will stand: closed areas (a robot that will
                // not move again) may cut the map in parts.
                let wanted: Vec<AreaId> = self
                    .stations
                    .iter()
                    .copied()
                    .filter(|&s| {
                        (0..n).all(|j| !map.conflicts(s, fleet.goal(j)))
                            && !dispatch.open_tasks().any(|t| t.spec.stations.contains(&s))
                    })
                    .filter(|&s| {
                        !fleet.has_closed()
                            || fleet.route_avoiding_closed(fleet.goal(i), s).is_some()
                    })
                    .collect();
                // Of those, the ones nobody stands at; when there is none, one a robot is
                // leaving (it waits for that robot to get out, not for one to arrive
                // somewhere: with nearly as many robots as stations, a station is free only
                // while its robot is on its way, and every other robot would be idle then).
                let empty: Vec<AreaId> = wanted
                    .iter()
                    .copied()
                    .filter(|&s| (0..n).all(|j| !map.conflicts(s, fleet.area(j))))
                    .collect();
                let open = if empty.is_empty() { wanted } else { empty };
                if open.is_empty() {
                    fed.starved.push(i);
                    continue;
                }
                let spec = TaskSpec {
                    dwell_s,
                    robot: Some(i),
                    ..TaskSpec::goto(open[self.rng.usize(..open.len())])
                };
                if dispatch.submit(fleet, spec, now_s).is_ok() {
                    fed.submitted += 1;
                }
            }
        }
        for i in 0..n {
            let free = dispatch.is_free(i);
            if free && !self.was_free[i] {
                self.free_since_s[i] = now_s;
            }
            self.was_free[i] = free;
        }
        fed
    }
}
