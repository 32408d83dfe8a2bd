//! claimnav-map — the semantic map of the paper ("Semantic World Model"): areas with
//! sub-/super-area nesting, boundaries, interfaces, objectives and events on interfaces, area
//! properties, `vp`/`barvp` closures and route planning on the area topology.
//!
//! This crate is the ground floor of the workspace: it must not depend on any other claimnav
//! crate, and it does no I/O beyond reading a map file in [`SemanticMap::load`]. The file format
//! is documented in `docs/map-format.md`.

mod area_set;
pub mod follow;
pub mod generate;
pub mod geometry;
mod load;
pub mod robot;
mod route;
pub mod svg;
pub mod synth;

pub use area_set::AreaSet;
pub use geometry::Vec2;
pub use load::{Diagnostic, MapError};
pub use route::{Route, RouteError};

use serde::Serialize;

/// Index of an [`Area`] in its [`SemanticMap`] (dense, in file order).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub struct AreaId(pub u32);

impl AreaId {
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// Index of an [`Interface`] in its [`SemanticMap`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub struct InterfaceId(pub u32);

impl InterfaceId {
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// Drivable space (paper: *Area*): a convex polygon in metres, counter-clockwise.
#[derive(Debug, Clone)]
pub struct Area {
    /// The id written in the map file (`S00`).
    pub name: String,
    /// Vertices in the map frame, metres, counter-clockwise.
    pub polygon: Vec<Vec2>,
    pub centroid: Vec2,
    /// The super-area this area is a sub-area of.
    pub parent: Option<AreaId>,
    /// Direct sub-areas.
    pub children: Vec<AreaId>,
    /// Speed limit inside the area, m/s.
    pub speed_limit_mps: f64,
    /// Whether a robot may stop and wait (park) here. Junctions usually may not.
    pub wait_allowed: bool,
    /// Whether this area is a station: a place robots start from and are sent to.
    pub station: bool,
    /// One-way lane: robots may only traverse the area with a positive component along this
    /// unit vector (a lane of a two-lane corridor).
    pub one_way: Option<Vec2>,
    /// At most one robot in this area and all its sub-areas together (a divider zone pair).
    pub single_robot: bool,
    /// Whether two robots passing through the same way (from the same area, to the same area)
    /// may hold it at once, one following the other (same-direction following). Every area
    /// allows it unless the map says `follow = false`, except those where holding excludes
    /// more than the area itself (sub-areas, a `single_robot` zone) or with two interfaces to
    /// one neighbour.
    pub follow: bool,
    /// How many robots may hold the area at once (`capacity = k` in the map file; 1 unless it
    /// says more): a hall, a wide station, a corridor cell two robots wide. Its holders come in
    /// one way or merge into it from different sides, and none leaves it into the area another
    /// comes from (never head-on, nor one in and one out through a door). Above 1 only on an
    /// area with no sub- or super-area, in no `single_robot` zone, that fits two robots side by
    /// side ([`load`]); robots holding it together keep apart by their controllers (each keeps
    /// off the others' discs), not by the claims. Such an area is not followed through
    /// (`follow` is false).
    pub capacity: u32,
    /// Interfaces that join this area to its neighbours, ascending.
    pub interfaces: Vec<InterfaceId>,
    /// 1-based line of the element in the map file.
    pub line: usize,
}

/// The shared edge between two areas (paper: *Interface*); joins them in the topology.
/// What an area is for, as pictures show it: the first of these that applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AreaKind {
    Station,
    /// Robots may not wait in it.
    NoWait,
    /// Part of a single-robot zone.
    SingleRobot,
    Plain,
}

impl Area {
    pub fn kind(&self) -> AreaKind {
        if self.station {
            AreaKind::Station
        } else if !self.wait_allowed {
            AreaKind::NoWait
        } else if self.single_robot {
            AreaKind::SingleRobot
        } else {
            AreaKind::Plain
        }
    }
}

#[derive(Debug, Clone)]
pub struct Interface {
    pub name: String,
    pub areas: [AreaId; 2],
    /// The shared edge piece, metres.
    pub segment: [Vec2; 2],
    pub line: usize,
}

impl Interface {
    pub fn midpoint(&self) -> Vec2 {
        self.segment[0].midpoint(self.segment[1])
    }
    /// The area on the other side of the interface from `a`, if `a` is one of its areas.
    pub fn other(&self, a: AreaId) -> Option<AreaId> {
        match self.areas {
            [x, y] if x == a => Some(y),
            [x, y] if y == a => Some(x),
            _ => None,
        }
    }
}

/// The shape of a boundary.
#[derive(Debug, Clone, PartialEq)]
pub enum BoundaryShape {
    Segment([Vec2; 2]),
    /// Convex, counter-clockwise.
    Polygon(Vec<Vec2>),
}

/// A wall or virtual limit of one or more areas (paper: *Boundary*); an MPC constraint.
#[derive(Debug, Clone)]
pub struct Boundary {
    pub name: String,
    pub areas: Vec<AreaId>,
    pub shape: BoundaryShape,
    /// A virtual limit (painted line, keep-out rule) rather than a physical wall.
    pub is_virtual: bool,
    pub line: usize,
}

/// What an objective on an interface asks of the controller (paper Fig. 3c: *hasObjective*).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectiveKind {
    /// Drive through the interface towards the next area.
    Traverse,
    /// Come to rest on the interface (a docking line, a hand-over point).
    Stop,
}

#[derive(Debug, Clone)]
pub struct Objective {
    pub name: String,
    pub interface: InterfaceId,
    pub kind: ObjectiveKind,
    pub weight: f64,
    pub line: usize,
}

/// Something that happens when a robot crosses an interface (paper Fig. 3c: *hasEvent*), e.g. a
/// door-open request. The name is passed through to whoever listens.
#[derive(Debug, Clone)]
pub struct Event {
    pub name: String,
    pub interface: InterfaceId,
    pub event: String,
    pub line: usize,
}

/// The semantic map (paper Definition 1), validated: every reference resolves, polygons are
/// convex, interfaces lie on both areas' edges, siblings do not overlap, nesting is a forest,
/// the topology is connected.
#[derive(Debug, Clone)]
pub struct SemanticMap {
    pub name: String,
    pub areas: Vec<Area>,
    pub interfaces: Vec<Interface>,
    pub boundaries: Vec<Boundary>,
    pub objectives: Vec<Objective>,
    pub events: Vec<Event>,
    vp: Vec<AreaSet>,
    barvp: Vec<AreaSet>,
    exclusive: Vec<AreaSet>,
    /// The same sets as sorted lists: they hold one to a few areas, and iterating a bitset of a
    /// large map walks every word.
    exclusive_list: Vec<Vec<AreaId>>,
}

impl SemanticMap {
    pub fn area(&self, id: AreaId) -> &Area {
        &self.areas[id.index()]
    }

    pub fn interface(&self, id: InterfaceId) -> &Interface {
        &self.interfaces[id.index()]
    }

    pub fn area_ids(&self) -> impl Iterator<Item = AreaId> + '_ {
        (0..self.areas.len() as u32).map(AreaId)
    }

    /// The area with the id `name` written in the file.
    pub fn area_by_name(&self, name: &str) -> Option<AreaId> {
        self.areas
            .iter()
            .position(|a| a.name == name)
            .map(|i| AreaId(i as u32))
    }

    /// Paper `vp(A)`: the area with all its sub-areas, transitively.
    pub fn vp(&self, a: AreaId) -> &AreaSet {
        &self.vp[a.index()]
    }

    /// Paper `barvp(A)`: the area with all its super-areas.
    pub fn barvp(&self, a: AreaId) -> &AreaSet {
        &self.barvp[a.index()]
    }

    /// What holding `a` excludes others from: `vp(A)`, widened to `vp(Z)` when `A` lies in a
    /// `single_robot` super-area `Z` (the outermost such). Two areas can be held by two robots at
    /// once exactly when their exclusive sets are disjoint.
    pub fn exclusive_set(&self, a: AreaId) -> &AreaSet {
        &self.exclusive[a.index()]
    }

    /// The union of the exclusive sets of `areas`: what holding all of them excludes others from.
    pub fn exclusive_union<'a>(&self, areas: impl IntoIterator<Item = &'a AreaId>) -> AreaSet {
        let mut s = AreaSet::with_capacity(self.areas.len());
        for a in areas {
            s.union_with(self.exclusive_set(*a));
        }
        s
    }

    /// [`Self::exclusive_set`] as an ascending list (cheap to iterate on large maps).
    pub fn exclusive_areas(&self, a: AreaId) -> &[AreaId] {
        &self.exclusive_list[a.index()]
    }

    /// Whether two robots may not hold `a` and `b` at the same time.
    pub fn conflicts(&self, a: AreaId, b: AreaId) -> bool {
        self.exclusive[a.index()].intersects(&self.exclusive[b.index()])
    }

    /// Areas robots are sent to (stations), ascending.
    pub fn stations(&self) -> Vec<AreaId> {
        self.area_ids().filter(|a| self.area(*a).station).collect()
    }

    /// Interfaces joining `a` and `b`, ascending.
    pub fn interfaces_between(
        &self,
        a: AreaId,
        b: AreaId,
    ) -> impl Iterator<Item = InterfaceId> + '_ {
        self.area(a)
            .interfaces
            .iter()
            .copied()
            .filter(move |i| self.interface(*i).other(a) == Some(b))
    }

    /// Axis-aligned bounds of all areas, `(min, max)`.
    pub fn bounds(&self) -> (Vec2, Vec2) {
        let mut lo = Vec2::new(f64::INFINITY, f64::INFINITY);
        let mut hi = Vec2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in self.areas.iter().flat_map(|a| &a.polygon) {
            lo = Vec2::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Vec2::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        (lo, hi)
    }

    /// Builds the closures from the validated element lists.
    fn with_closures(
        name: String,
        areas: Vec<Area>,
        interfaces: Vec<Interface>,
        boundaries: Vec<Boundary>,
        objectives: Vec<Objective>,
        events: Vec<Event>,
    ) -> Self {
        let n = areas.len();
        let ancestors = |mut a: AreaId| {
            let mut v = vec![a];
            while let Some(p) = areas[a.index()].parent {
                v.push(p);
                a = p;
            }
            v
        };
        let mut vp = vec![AreaSet::with_capacity(n); n];
        let mut barvp = vec![AreaSet::with_capacity(n); n];
        for a in (0..n as u32).map(AreaId) {
            for anc in ancestors(a) {
                barvp[a.index()].insert(anc);
                vp[anc.index()].insert(a);
            }
        }
        let exclusive = (0..n as u32)
            .map(AreaId)
            .map(|a| {
                let top = ancestors(a)
                    .into_iter()
                    .rev()
                    .find(|z| areas[z.index()].single_robot)
                    .unwrap_or(a);
                vp[top.index()].clone()
            })
            .collect::<Vec<AreaSet>>();
        let exclusive_list = exclusive.iter().map(|s| s.iter().collect()).collect();
        Self {
            exclusive_list,
            name,
            areas,
            interfaces,
            boundaries,
            objectives,
            events,
            vp,
            barvp,
            exclusive,
        }
    }
}
