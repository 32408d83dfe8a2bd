//! Reading and validating a map file (`docs/map-format.md`).
//!
//! Every problem is reported as a [`Diagnostic`] that names the file, the 1-based line of the
//! element and the element (`area "A3"`), and all problems of a file are reported together so a
//! person can fix them in one pass. Nothing in here panics on any input.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use serde::Deserialize;
use toml::Spanned;

use crate::geometry::{self, Vec2};
use crate::{
    Area, AreaId, Boundary, BoundaryShape, Event, Interface, InterfaceId, Objective, ObjectiveKind,
    SemanticMap,
};

/// Default speed limit of an area when the file gives none, m/s (paper Table I `v_max`).
pub const DEFAULT_SPEED_LIMIT_MPS: f64 = 0.5;

/// Sibling areas may share edges; an overlap larger than this is an error, m².
const OVERLAP_TOLERANCE_M2: f64 = 1e-6;

/// A boundary must come at least this close to each area it names, m.
pub const BOUNDARY_REACH_M: f64 = 0.5;

/// One located problem in a map file.
#[derive(Debug, Clone, PartialEq)]
pub struct Diagnostic {
    /// 1-based line in the file, when known.
    pub line: Option<usize>,
    /// The element, as `area "A3"`, when the problem belongs to one.
    pub element: Option<String>,
    pub message: String,
}

/// Why a map could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("{path}: cannot read the map file")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{}", render(path, diagnostics))]
    Invalid {
        path: String,
        diagnostics: Vec<Diagnostic>,
    },
}

impl MapError {
    /// The located problems (empty for a read error).
    pub fn diagnostics(&self) -> &[Diagnostic] {
        match self {
            Self::Read { .. } => &[],
            Self::Invalid { diagnostics, .. } => diagnostics,
        }
    }
}

fn render(path: &str, diagnostics: &[Diagnostic]) -> String {
    diagnostics
        .iter()
        .map(|d| {
            let mut s = path.to_string();
            if let Some(l) = d.line {
                s.push_str(&format!(":{l}"));
            }
            s.push_str(": ");
            if let Some(e) = &d.element {
                s.push_str(e);
                s.push_str(": ");
            }
            s.push_str(&d.message);
            s
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMap {
    name: Option<String>,
    #[serde(default)]
    area: Vec<Spanned<RawArea>>,
    #[serde(default)]
    interface: Vec<Spanned<RawInterface>>,
    #[serde(default)]
    boundary: Vec<Spanned<RawBoundary>>,
    #[serde(default)]
    objective: Vec<Spanned<RawObjective>>,
    #[serde(default)]
    event: Vec<Spanned<RawEvent>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawArea {
    id: String,
    polygon: Vec<[f64; 2]>,
    parent: Option<String>,
    speed_limit_mps: Option<f64>,
    wait: Option<bool>,
    station: Option<bool>,
    one_way: Option<[f64; 2]>,
    single_robot: Option<bool>,
    follow: Option<bool>,
    capacity: Option<u32>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInterface {
    id: String,
    areas: [String; 2],
    segment: [[f64; 2]; 2],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBoundary {
    id: String,
    areas: Vec<String>,
    segment: Option<[[f64; 2]; 2]>,
    polygon: Option<Vec<[f64; 2]>>,
    #[serde(rename = "virtual")]
    is_virtual: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObjective {
    id: String,
    interface: String,
    kind: String,
    weight: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEvent {
    id: String,
    interface: String,
    event: String,
}

/// Every element kind has an id.
trait HasId {
    fn id(&self) -> &str;
}

macro_rules! has_id {
    ($($t:ty),*) => { $(impl HasId for $t { fn id(&self) -> &str { &self.id } })* };
}
has_id!(RawArea, RawInterface, RawBoundary, RawObjective, RawEvent);

/// `(id, line)` of each element of one kind.
fn ids_of<T: HasId>(elements: &[Spanned<T>], lines: &Lines) -> Vec<(String, usize)> {
    elements
        .iter()
        .map(|e| (e.get_ref().id().to_string(), lines.line(e.span().start)))
        .collect()
}

fn v(p: [f64; 2]) -> Vec2 {
    Vec2::new(p[0], p[1])
}

/// Byte offset → 1-based line.
struct Lines(Vec<usize>);

impl Lines {
    fn new(text: &str) -> Self {
        Self(text.match_indices('\n').map(|(i, _)| i).collect())
    }
    fn line(&self, offset: usize) -> usize {
        self.0.partition_point(|&nl| nl < offset) + 1
    }
}

struct Diags {
    list: Vec<Diagnostic>,
}

impl Diags {
    fn at(&mut self, line: usize, element: String, message: impl Into<String>) {
        self.list.push(Diagnostic {
            line: Some(line),
            element: Some(element),
            message: message.into(),
        });
    }
}

impl SemanticMap {
    /// Reads and validates a map file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, MapError> {
        let path = path.as_ref();
        let label = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| MapError::Read {
            path: label.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &label)
    }

    /// Parses and validates map text; `label` names the source in diagnostics.
    pub fn from_toml_str(text: &str, label: &str) -> Result<Self, MapError> {
        let invalid = |diagnostics| MapError::Invalid {
            path: label.to_string(),
            diagnostics,
        };
        let lines = Lines::new(text);
        let raw: RawMap = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| lines.line(s.start));
            let message = e.message().trim().to_string();
            invalid(vec![Diagnostic {
                line,
                element: None,
                message,
            }])
        })?;
        build(raw, &lines).map_err(invalid)
    }
}

fn build(raw: RawMap, lines: &Lines) -> Result<SemanticMap, Vec<Diagnostic>> {
    let mut d = Diags { list: Vec::new() };
    let line_of = |s: &std::ops::Range<usize>| lines.line(s.start);

    // Duplicate ids, across every kind of element (an id names one thing in the map).
    let mut seen: HashMap<String, (String, usize)> = HashMap::new();
    let mut all_ids: Vec<(&str, String, usize)> = Vec::new();
    let mut add_ids = |kind: &'static str, ids: Vec<(String, usize)>| {
        all_ids.extend(ids.into_iter().map(|(id, line)| (kind, id, line)));
    };
    add_ids("area", ids_of(&raw.area, lines));
    add_ids("interface", ids_of(&raw.interface, lines));
    add_ids("boundary", ids_of(&raw.boundary, lines));
    add_ids("objective", ids_of(&raw.objective, lines));
    add_ids("event", ids_of(&raw.event, lines));
    for (kind, id, line) in &all_ids {
        if id.trim().is_empty() {
            d.at(*line, format!("{kind} \"\""), "id is empty");
            continue;
        }
        if let Some((k0, l0)) = seen.get(id) {
            d.at(
                *line,
                format!("{kind} \"{id}\""),
                format!("duplicate id: {k0} \"{id}\" at line {l0} has it already"),
            );
        } else {
            seen.insert(id.clone(), (kind.to_string(), *line));
        }
    }

    if raw.area.is_empty() {
        d.list.push(Diagnostic {
            line: None,
            element: None,
            message: "the map has no [[area]]".into(),
        });
        return Err(d.list);
    }

    let area_index: HashMap<&str, AreaId> = raw
        .area
        .iter()
        .enumerate()
        .map(|(i, a)| (a.get_ref().id.as_str(), AreaId(i as u32)))
        .rev() // the first of duplicates wins
        .collect();

    // Areas: polygon, properties, parent references.
    let mut areas: Vec<Area> = Vec::with_capacity(raw.area.len());
    let mut polygon_ok = vec![true; raw.area.len()];
    for (i, sa) in raw.area.iter().enumerate() {
        let line = line_of(&sa.span());
        let a = sa.get_ref();
        let el = format!("area \"{}\"", a.id);
        let poly: Vec<Vec2> = a.polygon.iter().copied().map(v).collect();
        if let Err(defect) = geometry::check_convex(&poly) {
            d.at(line, el.clone(), defect.to_string());
            polygon_ok[i] = false;
        }
        let speed = a.speed_limit_mps.unwrap_or(DEFAULT_SPEED_LIMIT_MPS);
        if !(speed.is_finite() && speed > 0.0) {
            d.at(
                line,
                el.clone(),
                format!("speed_limit_mps must be a positive number, got {speed}"),
            );
        }
        if a.station == Some(true) && a.wait == Some(false) {
            d.at(
                line,
                el.clone(),
                "a station must allow waiting (robots start, stop and end their tasks there): drop `wait = false` or `station = true`",
            );
        }
        let one_way = match a.one_way.map(v) {
            Some(dir) if !(dir.is_finite() && dir.norm() > geometry::EPS_M) => {
                d.at(
                    line,
                    el.clone(),
                    "one_way must be a non-zero direction vector [dx, dy]",
                );
                None
            }
            Some(dir) => Some(dir.scale(1.0 / dir.norm())),
            None => None,
        };
        let parent = match &a.parent {
            None => None,
            Some(p) => match area_index.get(p.as_str()) {
                Some(&pid) if pid.index() == i => {
                    d.at(line, el.clone(), "area is its own parent");
                    None
                }
                Some(&pid) => Some(pid),
                None => {
                    d.at(line, el.clone(), format!("unknown parent area \"{p}\""));
                    None
                }
            },
        };
        let polygon = if polygon_ok[i] {
            geometry::to_ccw(poly)
        } else {
            poly
        };
        areas.push(Area {
            name: a.id.clone(),
            centroid: geometry::centroid(&polygon),
            polygon,
            parent,
            children: Vec::new(),
            speed_limit_mps: speed,
            wait_allowed: a.wait.unwrap_or(true),
            station: a.station.unwrap_or(false),
            one_way,
            single_robot: a.single_robot.unwrap_or(false),
            // Settled once nesting and interfaces are known (see `settle_following`).
            follow: a.follow.unwrap_or(true),
            // Checked once nesting is known (see `settle_capacity`).
            capacity: a.capacity.unwrap_or(1),
            interfaces: Vec::new(),
            line,
        });
    }

    // Nesting must be a forest: follow each parent chain, a revisit is a cycle.
    let mut in_cycle = vec![false; areas.len()];
    for start in 0..areas.len() {
        let mut steps = 0;
        let mut cur = areas[start].parent;
        while let Some(p) = cur {
            steps += 1;
            if p.index() == start {
                in_cycle[start] = true;
                let a = &areas[start];
                d.at(
                    a.line,
                    format!("area \"{}\"", a.name),
                    "cycle in the sub-area nesting (following parent leads back here)",
                );
                break;
            }
            if steps > areas.len() {
                break; // a cycle further up the chain, reported at its own members
            }
            cur = areas[p.index()].parent;
        }
    }
    if in_cycle.iter().any(|c| *c) {
        // Break the cycles so the rest of validation (and closures) terminate.
        for (i, c) in in_cycle.iter().enumerate() {
            if *c {
                areas[i].parent = None;
            }
        }
    }
    for i in 0..areas.len() {
        if let Some(p) = areas[i].parent {
            areas[p.index()].children.push(AreaId(i as u32));
        }
    }

    // Sub-areas lie inside their super-area; siblings do not overlap.
    for (i, a) in areas.iter().enumerate() {
        if let Some(p) = a.parent
            && polygon_ok[i]
            && polygon_ok[p.index()]
        {
            let sup = &areas[p.index()];
            if let Some(k) = a
                .polygon
                .iter()
                .position(|q| !geometry::convex_contains(&sup.polygon, *q))
            {
                d.at(
                    a.line,
                    format!("area \"{}\"", a.name),
                    format!("vertex {k} lies outside its super-area \"{}\"", sup.name),
                );
            }
        }
    }
    let mut sibling_groups: BTreeMap<Option<AreaId>, Vec<usize>> = BTreeMap::new();
    for (i, a) in areas.iter().enumerate() {
        if !in_cycle[i] {
            sibling_groups.entry(a.parent).or_default().push(i);
        }
    }
    for group in sibling_groups.values() {
        for (gi, &i) in group.iter().enumerate() {
            for &j in &group[gi + 1..] {
                if !(polygon_ok[i] && polygon_ok[j]) {
                    continue;
                }
                let overlap = geometry::convex_overlap_area(&areas[i].polygon, &areas[j].polygon);
                if overlap > OVERLAP_TOLERANCE_M2 {
                    let b = &areas[j];
                    d.at(
                        b.line,
                        format!("area \"{}\"", b.name),
                        format!(
                            "overlaps sibling area \"{}\" by {overlap:.3} m²",
                            areas[i].name
                        ),
                    );
                }
            }
        }
    }

    let is_ancestor = |areas: &[Area], anc: AreaId, mut a: AreaId| {
        let mut steps = 0;
        while let Some(p) = areas[a.index()].parent {
            if p == anc || steps > areas.len() {
                return p == anc;
            }
            a = p;
            steps += 1;
        }
        false
    };

    // Interfaces: both areas known, distinct, not nested, segment on an edge of each.
    let mut interfaces: Vec<Interface> = Vec::new();
    let mut interface_index: HashMap<&str, InterfaceId> = HashMap::new();
    for si in &raw.interface {
        let line = line_of(&si.span());
        let r = si.get_ref();
        let el = format!("interface \"{}\"", r.id);
        let ids: Vec<Option<AreaId>> = r
            .areas
            .iter()
            .map(|n| area_index.get(n.as_str()).copied())
            .collect();
        for (n, id) in r.areas.iter().zip(&ids) {
            if id.is_none() {
                d.at(line, el.clone(), format!("unknown area \"{n}\""));
            }
        }
        let (Some(a), Some(b)) = (ids[0], ids[1]) else {
            continue;
        };
        let seg = [v(r.segment[0]), v(r.segment[1])];
        if !(seg[0].is_finite() && seg[1].is_finite()) || seg[0].distance(seg[1]) < geometry::EPS_M
        {
            d.at(line, el.clone(), "segment has zero length or is not finite");
            continue;
        }
        if a == b {
            d.at(
                line,
                el.clone(),
                format!("joins area \"{}\" to itself", r.areas[0]),
            );
            continue;
        }
        if is_ancestor(&areas, a, b) || is_ancestor(&areas, b, a) {
            d.at(
                line,
                el.clone(),
                format!(
                    "joins \"{}\" and \"{}\", but one is a sub-area of the other",
                    r.areas[0], r.areas[1]
                ),
            );
            continue;
        }
        for id in [a, b] {
            let area = &areas[id.index()];
            if polygon_ok[id.index()]
                && !geometry::segment_on_boundary(&area.polygon, seg[0], seg[1])
            {
                d.at(
                    line,
                    el.clone(),
                    format!("segment does not lie on an edge of area \"{}\"", area.name),
                );
            }
        }
        let id = InterfaceId(interfaces.len() as u32);
        interface_index.entry(r.id.as_str()).or_insert(id);
        areas[a.index()].interfaces.push(id);
        areas[b.index()].interfaces.push(id);
        interfaces.push(Interface {
            name: r.id.clone(),
            areas: [a, b],
            segment: seg,
            line,
        });
    }

    // Boundaries.
    let mut boundaries = Vec::new();
    for sb in &raw.boundary {
        let line = line_of(&sb.span());
        let r = sb.get_ref();
        let el = format!("boundary \"{}\"", r.id);
        let mut ids = Vec::new();
        for n in &r.areas {
            match area_index.get(n.as_str()) {
                Some(id) => ids.push(*id),
                None => d.at(line, el.clone(), format!("unknown area \"{n}\"")),
            }
        }
        if r.areas.is_empty() {
            d.at(
                line,
                el.clone(),
                "areas is empty: a boundary limits at least one area",
            );
        }
        let shape = match (&r.segment, &r.polygon) {
            (Some(s), None) => {
                let s = [v(s[0]), v(s[1])];
                if !(s[0].is_finite() && s[1].is_finite()) || s[0].distance(s[1]) < geometry::EPS_M
                {
                    d.at(line, el.clone(), "segment has zero length or is not finite");
                    continue;
                }
                BoundaryShape::Segment(s)
            }
            (None, Some(p)) => {
                let poly: Vec<Vec2> = p.iter().copied().map(v).collect();
                if let Err(defect) = geometry::check_convex(&poly) {
                    d.at(line, el.clone(), defect.to_string());
                    continue;
                }
                let poly = geometry::to_ccw(poly);
                // What the simulator and the MPC build from it: refused here rather than lost
                // there.
                let points = poly
                    .iter()
                    .map(|q| parry2d_f64::math::Vector::new(q.x, q.y))
                    .collect();
                if parry2d_f64::shape::ConvexPolygon::from_convex_polyline(points).is_none() {
                    d.at(
                        line,
                        el.clone(),
                        "polygon is too thin for the collision checker (its vertices are nearly on one line): make it a segment",
                    );
                    continue;
                }
                BoundaryShape::Polygon(poly)
            }
            _ => {
                d.at(
                    line,
                    el.clone(),
                    "give exactly one of `segment` or `polygon`",
                );
                continue;
            }
        };
        // A boundary limits the areas it names: one far from them is a typo (a wrong area or
        // wrong coordinates), and as a wall it would constrain nothing.
        let shape_pts: Vec<Vec2> = match &shape {
            BoundaryShape::Segment(s) => s.to_vec(),
            BoundaryShape::Polygon(p) => p.clone(),
        };
        for id in &ids {
            let area = &areas[id.index()];
            let gap = geometry::convex_distance(&area.polygon, &shape_pts);
            if gap > BOUNDARY_REACH_M {
                d.at(
                    line,
                    el.clone(),
                    format!(
                        "lies {gap:.2} m from area \"{}\", which it names: a boundary must touch (or come within {BOUNDARY_REACH_M} m of) each of its areas",
                        area.name
                    ),
                );
            }
        }
        boundaries.push(Boundary {
            name: r.id.clone(),
            areas: ids,
            shape,
            is_virtual: r.is_virtual.unwrap_or(false),
            line,
        });
    }

    let resolve_interface =
        |d: &mut Diags, line, el: &str, name: &str| match interface_index.get(name) {
            Some(i) => Some(*i),
            None => {
                d.at(
                    line,
                    el.to_string(),
                    format!("unknown interface \"{name}\""),
                );
                None
            }
        };
    let mut objectives = Vec::new();
    for so in &raw.objective {
        let line = line_of(&so.span());
        let r = so.get_ref();
        let el = format!("objective \"{}\"", r.id);
        let kind = match r.kind.as_str() {
            "traverse" => Some(ObjectiveKind::Traverse),
            "stop" => Some(ObjectiveKind::Stop),
            other => {
                d.at(
                    line,
                    el.clone(),
                    format!("unknown kind \"{other}\" (expected \"traverse\" or \"stop\")"),
                );
                None
            }
        };
        let weight = r.weight.unwrap_or(1.0);
        if !(weight.is_finite() && weight >= 0.0) {
            d.at(
                line,
                el.clone(),
                format!("weight must be a non-negative number, got {weight}"),
            );
        }
        if let (Some(interface), Some(kind)) =
            (resolve_interface(&mut d, line, &el, &r.interface), kind)
        {
            objectives.push(Objective {
                name: r.id.clone(),
                interface,
                kind,
                weight,
                line,
            });
        }
    }
    let mut events = Vec::new();
    for se in &raw.event {
        let line = line_of(&se.span());
        let r = se.get_ref();
        let el = format!("event \"{}\"", r.id);
        if let Some(interface) = resolve_interface(&mut d, line, &el, &r.interface) {
            events.push(Event {
                name: r.id.clone(),
                interface,
                event: r.event.clone(),
                line,
            });
        }
    }

    // Connectivity: interfaces and nesting join areas; one component is required. Skipped when
    // references are already broken: a dangling interface would only add a knock-on report.
    if !d.list.is_empty() {
        d.list.sort_by_key(|x| x.line);
        return Err(d.list);
    }
    let mut uf: Vec<usize> = (0..areas.len()).collect();
    fn find(uf: &mut [usize], mut x: usize) -> usize {
        while uf[x] != x {
            uf[x] = uf[uf[x]];
            x = uf[x];
        }
        x
    }
    let join = |uf: &mut Vec<usize>, a: usize, b: usize| {
        let (ra, rb) = (find(uf, a), find(uf, b));
        if ra != rb {
            uf[ra.max(rb)] = ra.min(rb);
        }
    };
    for i in &interfaces {
        join(&mut uf, i.areas[0].index(), i.areas[1].index());
    }
    for (i, a) in areas.iter().enumerate() {
        if let Some(p) = a.parent {
            join(&mut uf, i, p.index());
        }
    }
    let root0 = find(&mut uf, 0);
    let cut_off: Vec<usize> = (0..areas.len())
        .filter(|&i| find(&mut uf, i) != root0)
        .collect();
    if let Some(&first) = cut_off.first() {
        let a = &areas[first];
        let names: Vec<&str> = cut_off
            .iter()
            .take(5)
            .map(|&i| areas[i].name.as_str())
            .collect();
        d.at(
            a.line,
            format!("area \"{}\"", a.name),
            format!(
                "the topology is disconnected: no chain of interfaces joins {} to area \"{}\"",
                if cut_off.len() == 1 {
                    "it".to_string()
                } else {
                    format!(
                        "{} areas ({}{})",
                        cut_off.len(),
                        names.join(", "),
                        if cut_off.len() > 5 { ", …" } else { "" }
                    )
                },
                areas[0].name
            ),
        );
    }

    let requested: Vec<Option<bool>> = raw.area.iter().map(|a| a.get_ref().follow).collect();
    settle_following(&mut areas, &interfaces, &requested, &mut d);
    settle_capacity(&mut areas, &requested, &mut d);

    if !d.list.is_empty() {
        d.list.sort_by_key(|x| x.line);
        return Err(d.list);
    }
    let name = raw.name.unwrap_or_else(|| "unnamed".into());
    Ok(SemanticMap::with_closures(
        name, areas, interfaces, boundaries, objectives, events,
    ))
}

/// Which areas allow same-direction following. An area may be shared by a robot and the one
/// following it only if holding it excludes nothing else (no sub-areas, in no `single_robot`
/// zone) and it has one interface to each neighbour (robots that come from the same area and go
/// to the same area then pass through the same two interfaces). Such areas allow following
/// unless the map says `follow = false`; `follow = true` on any other area is an error.
fn settle_following(
    areas: &mut [Area],
    interfaces: &[Interface],
    requested: &[Option<bool>],
    d: &mut Diags,
) {
    for i in 0..areas.len() {
        let why_not = {
            let a = &areas[i];
            let in_zone = in_single_robot_zone(areas, i);
            let has_children = areas.iter().any(|b| b.parent.map(AreaId::index) == Some(i));
            let mut neighbours: Vec<AreaId> = a
                .interfaces
                .iter()
                .filter_map(|f| interfaces.get(f.index()))
                .filter_map(|f| f.other(AreaId(i as u32)))
                .collect();
            let all = neighbours.len();
            neighbours.sort_unstable();
            neighbours.dedup();
            if has_children {
                Some("it has sub-areas")
            } else if in_zone {
                Some("it lies in a single_robot zone")
            } else if neighbours.len() < all {
                Some("it has two interfaces to one neighbour")
            } else {
                None
            }
        };
        let a = &mut areas[i];
        match (requested.get(i).copied().flatten(), why_not) {
            (Some(true), Some(why)) => d.at(
                a.line,
                format!("area \"{}\"", a.name),
                format!("follow = true, but robots cannot share this area: {why} (drop `follow`)"),
            ),
            (req, why) => a.follow = req.unwrap_or(true) && why.is_none(),
        }
    }
}

/// Whether area `i` or one of its super-areas is a `single_robot` zone.
fn in_single_robot_zone(areas: &[Area], i: usize) -> bool {
    let mut zone = Some(i);
    let mut steps = 0;
    while let Some(z) = zone {
        if areas[z].single_robot {
            return true;
        }
        zone = areas[z].parent.map(AreaId::index);
        steps += 1;
        if steps > areas.len() {
            break; // a nesting cycle, reported elsewhere
        }
    }
    false
}

/// The most robots one area may declare room for.
pub const MAX_CAPACITY: u32 = 16;

/// Which areas hold more than one robot (`capacity = k`, k ≥ 2). Robots holding one together
/// keep apart by their controllers, so the area must be one whose holding excludes nothing
/// else (no sub-areas, no super-area, in no `single_robot` zone: the claims then count its
/// holders alone) and must fit two robots' soft discs side by side across its narrowest width
/// and `k` of them (as squares) in its area. Such an area is not followed through: a `follow =
/// true` there is an error, and `follow` is set false.
fn settle_capacity(areas: &mut [Area], requested_follow: &[Option<bool>], d: &mut Diags) {
    let r = crate::robot::SOFT_RADIUS_M;
    for i in 0..areas.len() {
        let k = areas[i].capacity;
        if k == 1 {
            continue;
        }
        let a = &areas[i];
        let width = geometry::min_width(&a.polygon);
        let area_m2 = geometry::signed_area(&a.polygon).abs();
        let why_not = if k == 0 {
            Some("no robot could ever enter it (capacity must be at least 1)".to_string())
        } else if k > MAX_CAPACITY {
            Some(format!("at most {MAX_CAPACITY} robots may share one area"))
        } else if a.parent.is_some() {
            Some("it is a sub-area (its holders would be counted against its super-area)".into())
        } else if areas.iter().any(|b| b.parent.map(AreaId::index) == Some(i)) {
            Some("it has sub-areas".into())
        } else if in_single_robot_zone(areas, i) {
            Some("it is a single_robot zone".into())
        } else if width < 4.0 * r {
            Some(format!(
                "it is {width:.2} m across at its narrowest, and two robots side by side need {:.2} m",
                4.0 * r
            ))
        } else if area_m2 < f64::from(k) * (2.0 * r).powi(2) {
            Some(format!(
                "its {area_m2:.2} m² cannot hold {k} robots ({:.2} m² each)",
                (2.0 * r).powi(2)
            ))
        } else if requested_follow.get(i).copied().flatten() == Some(true) {
            Some("robots holding it together keep off each other's discs, so it is not followed through (drop `follow`)".into())
        } else {
            None
        };
        match why_not {
            Some(why) => d.at(
                a.line,
                format!("area \"{}\"", a.name),
                format!("capacity = {k}, but {why}"),
            ),
            None => areas[i].follow = false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO: &str = r#"
name = "two"
[[area]]
id = "A"
polygon = [[0, 0], [1, 0], [1, 1], [0, 1]]
[[area]]
id = "B"
polygon = [[1, 0], [2, 0], [2, 1], [1, 1]]
[[interface]]
id = "I"
areas = ["A", "B"]
segment = [[1, 0], [1, 1]]
"#;

    #[test]
    fn a_valid_map_loads() {
        let m = SemanticMap::from_toml_str(TWO, "two.toml").unwrap();
        assert_eq!(m.areas.len(), 2);
        assert_eq!(m.interfaces.len(), 1);
        assert_eq!(m.area(AreaId(0)).interfaces, vec![InterfaceId(0)]);
    }

    #[test]
    fn an_error_names_the_file_line_and_element() {
        let bad = TWO.replace("areas = [\"A\", \"B\"]", "areas = [\"A\", \"Q\"]");
        let err = SemanticMap::from_toml_str(&bad, "two.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("two.toml:9: interface \"I\": unknown area \"Q\""),
            "{err}"
        );
    }

    /// Leaf areas allow following by default; `follow = false` forbids it; `follow = true` on an
    /// area whose holding excludes more than itself is an error naming its line.
    #[test]
    fn following_is_allowed_where_holding_excludes_only_the_area() {
        let m = SemanticMap::from_toml_str(TWO, "two.toml").unwrap();
        assert!(m.areas.iter().all(|a| a.follow));
        let off = TWO.replacen("id = \"B\"", "id = \"B\"\nfollow = false", 1);
        let m = SemanticMap::from_toml_str(&off, "two.toml").unwrap();
        assert!(m.area(AreaId(0)).follow && !m.area(AreaId(1)).follow);
        let nested = format!(
            "{TWO}[[area]]\nid = \"A1\"\nparent = \"A\"\npolygon = [[0, 0], [0.5, 0], [0.5, 1], [0, 1]]\n"
        );
        let m = SemanticMap::from_toml_str(&nested, "two.toml").unwrap();
        assert!(!m.area(AreaId(0)).follow, "a super-area is not shared");
        assert!(m.area(AreaId(2)).follow, "its leaf is");
        let bad = nested.replacen("id = \"A\"", "id = \"A\"\nfollow = true", 1);
        let err = SemanticMap::from_toml_str(&bad, "two.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("two.toml:3: area \"A\": follow = true, but robots cannot share this area: it has sub-areas"),
            "{err}"
        );
    }

    /// `capacity = k` loads on a leaf area wide enough for two robots side by side (and not
    /// followed through); a narrow one, a nested one or `follow = true` beside it is an error
    /// naming its line and why.
    #[test]
    fn capacity_needs_a_lone_area_two_robots_wide() {
        let wide = TWO.replacen("id = \"B\"", "id = \"B\"\ncapacity = 2", 1);
        let m = SemanticMap::from_toml_str(&wide, "two.toml").unwrap();
        assert_eq!(
            (m.area(AreaId(0)).capacity, m.area(AreaId(1)).capacity),
            (1, 2)
        );
        assert!(m.area(AreaId(0)).follow && !m.area(AreaId(1)).follow);
        let err = |text: &str| {
            SemanticMap::from_toml_str(text, "two.toml")
                .unwrap_err()
                .to_string()
        };
        let narrow = wide.replace(
            "[[1, 0], [2, 0], [2, 1], [1, 1]]",
            "[[1, 0], [1.7, 0], [1.7, 1], [1, 1]]",
        );
        let e = err(&narrow);
        assert!(
            e.starts_with("two.toml:6: area \"B\": capacity = 2, but it is 0.70 m across at its narrowest, and two robots side by side need 0.76 m"),
            "{e}"
        );
        let crowded = TWO.replacen("id = \"B\"", "id = \"B\"\ncapacity = 7", 1);
        assert!(err(&crowded).contains("capacity = 7, but its 1.00 m² cannot hold 7 robots"));
        let zero = TWO.replacen("id = \"B\"", "id = \"B\"\ncapacity = 0", 1);
        assert!(err(&zero).contains("capacity = 0, but no robot could ever enter it"));
        let nested = format!(
            "{wide}[[area]]\nid = \"B1\"\nparent = \"B\"\npolygon = [[1, 0], [1.5, 0], [1.5, 1], [1, 1]]\n"
        );
        assert!(err(&nested).contains("area \"B\": capacity = 2, but it has sub-areas"));
        let follow = wide.replacen("capacity = 2", "capacity = 2\nfollow = true", 1);
        assert!(
            err(&follow)
                .contains("capacity = 2, but robots holding it together keep off each other")
        );
    }

    #[test]
    fn syntax_errors_carry_a_line() {
        let bad = TWO.replace("segment = [[1, 0], [1, 1]]", "segment = [[1, 0], [1, 1]");
        let err = SemanticMap::from_toml_str(&bad, "two.toml").unwrap_err();
        assert_eq!(err.diagnostics()[0].line, Some(12), "{err}");
    }
}

#[cfg(test)]
mod fuzz {
    use proptest::prelude::*;

    use crate::SemanticMap;

    /// The format's worked example (docs/map-format.md): every kind of element.
    const VALID: &str = include_str!("../../docs/example-map.toml");

    proptest! {
        #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

        /// Arbitrary text never panics the loader; an error always names the file.
        #[test]
        fn arbitrary_text_gives_a_result_not_a_panic(text in "\\PC{0,400}") {
            if let Err(e) = SemanticMap::from_toml_str(&text, "fuzz.toml") {
                prop_assert!(e.to_string().starts_with("fuzz.toml"));
            }
        }

        /// A valid map with bytes overwritten (numbers, brackets, names broken) never panics.
        #[test]
        fn mutated_maps_give_a_result_not_a_panic(edits in proptest::collection::vec((any::<prop::sample::Index>(), prop::sample::select(vec!['0', '9', '-', '.', '[', ']', '"', ',', 'x', '\n', '='])), 1..8)) {
            let mut bytes: Vec<char> = VALID.chars().collect();
            for (at, ch) in edits {
                let i = at.index(bytes.len());
                bytes[i] = ch;
            }
            let text: String = bytes.into_iter().collect();
            if let Err(e) = SemanticMap::from_toml_str(&text, "fuzz.toml") {
                prop_assert!(!e.diagnostics().is_empty());
            }
        }
    }
}
