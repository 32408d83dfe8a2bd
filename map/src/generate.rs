//! Maps at any size (`claimnav map generate`): a warehouse of parallel aisles between two
//! two-lane cross corridors, drawn from rectangles and written as an ordinary map file, so a
//! generated map passes the same loader and checks as a hand-drawn one (`docs/map-format.md`,
//! "Generated maps").
//!
//! The layout follows `scenarios/xl.toml` (which `scenarios/make_maps.py` draws): x east, y
//! north, metres; single lanes 0.8 m wide (two 0.3 m robots cannot pass in one), two-lane parts
//! 1.6 m wide super-areas with one-way lane sub-areas (right-hand traffic), junctions where no
//! robot may wait. Interfaces are the shared edges of linked rectangles; walls are the edges of
//! top-level areas no interface covers.

use std::fmt::Write as _;

use crate::Vec2;
use crate::geometry::uncovered;

/// Width of one lane, m.
pub const LANE_M: f64 = 0.8;
/// Depth of a dock (a station at an aisle's end), m.
const DOCK_DEPTH_M: f64 = 1.2;
/// Length of a cross-corridor segment between two junctions, m.
const CROSS_M: f64 = 2.0;
/// An aisle is cut into segments about this long (a robot holds one at a time), m.
const SEGMENT_M: f64 = 1.6;

/// What `claimnav map generate warehouse` draws.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Warehouse {
    /// Parallel north–south aisles, west to east.
    pub aisles: usize,
    /// Length of each aisle between its two junctions, m.
    pub aisle_length_m: f64,
    /// Docks (stations) at each end of each aisle, side by side along its junction.
    pub stations_per_aisle_end: usize,
    /// Aisles of two one-way lanes (northbound east, southbound west) instead of one lane with a
    /// parking pocket halfway.
    pub two_lane: bool,
}

/// Why a map could not be generated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GenerateError {
    #[error("--aisles must be 1 to {max}, got {got}")]
    Aisles { got: usize, max: usize },
    #[error("--aisle-length-m must be {min} to {max} m, got {got}")]
    AisleLength { got: f64, min: f64, max: f64 },
    #[error("--stations-per-aisle-end must be 1 to {max}, got {got}")]
    Stations { got: usize, max: usize },
}

impl Warehouse {
    pub const MAX_AISLES: usize = 500;
    pub const MAX_STATIONS_PER_END: usize = 8;
    pub const MIN_AISLE_M: f64 = 1.6;
    pub const MAX_AISLE_M: f64 = 200.0;

    fn check(&self) -> Result<(), GenerateError> {
        if !(1..=Self::MAX_AISLES).contains(&self.aisles) {
            return Err(GenerateError::Aisles {
                got: self.aisles,
                max: Self::MAX_AISLES,
            });
        }
        if !(Self::MIN_AISLE_M..=Self::MAX_AISLE_M).contains(&self.aisle_length_m) {
            return Err(GenerateError::AisleLength {
                got: self.aisle_length_m,
                min: Self::MIN_AISLE_M,
                max: Self::MAX_AISLE_M,
            });
        }
        if !(1..=Self::MAX_STATIONS_PER_END).contains(&self.stations_per_aisle_end) {
            return Err(GenerateError::Stations {
                got: self.stations_per_aisle_end,
                max: Self::MAX_STATIONS_PER_END,
            });
        }
        Ok(())
    }

    /// How many stations the map has.
    pub fn stations(&self) -> usize {
        self.aisles * (2 * self.stations_per_aisle_end + usize::from(!self.two_lane))
    }

    /// The map file's text.
    pub fn toml(&self) -> Result<String, GenerateError> {
        self.check()?;
        let mut m = Layout::default();
        let s = self.stations_per_aisle_end;
        // A junction is wide enough for its docks and for the aisle (and lanes) it joins.
        let jw = (s as f64 * LANE_M).max(2.0 * LANE_M);
        let step = jw + CROSS_M;
        let segs = ((self.aisle_length_m / SEGMENT_M).round() as usize).max(1);
        let seg_m = self.aisle_length_m / segs as f64;
        let (ys, yn) = (0.0, 2.0 * LANE_M + self.aisle_length_m);
        for k in 0..self.aisles {
            let x = k as f64 * step;
            let (j, kk) = (format!("J{k}"), format!("K{k}"));
            m.area(&j, [x, yn, x + jw, yn + 2.0 * LANE_M], Props::junction());
            m.area(&kk, [x, ys, x + jw, ys + 2.0 * LANE_M], Props::junction());
            // Docks north of the north junction and south of the south one, centred.
            let dx = x + 0.5 * (jw - s as f64 * LANE_M);
            for d in 0..s {
                let x0 = dx + d as f64 * LANE_M;
                let (n, sd) = (format!("N{k}_{d}"), format!("S{k}_{d}"));
                let top = yn + 2.0 * LANE_M;
                m.area(
                    &n,
                    [x0, top, x0 + LANE_M, top + DOCK_DEPTH_M],
                    Props::station(),
                );
                m.area(
                    &sd,
                    [x0, ys - DOCK_DEPTH_M, x0 + LANE_M, ys],
                    Props::station(),
                );
                m.link(&j, &n);
                m.link(&kk, &sd);
            }
            // The aisle, south to north, centred on its junctions.
            let y0 = ys + 2.0 * LANE_M;
            if self.two_lane {
                let ax = x + 0.5 * jw - LANE_M;
                let (mut prev_n, mut prev_s) = (kk.clone(), kk.clone());
                for g in 0..segs {
                    let (a0, a1) = (y0 + g as f64 * seg_m, y0 + (g + 1) as f64 * seg_m);
                    let id = format!("A{k}_{g}");
                    let (north, south) = (format!("{id}n"), format!("{id}s"));
                    m.area(&id, [ax, a0, ax + 2.0 * LANE_M, a1], Props::default());
                    m.area(
                        &south,
                        [ax, a0, ax + LANE_M, a1],
                        Props::lane(&id, (0.0, -1.0)),
                    );
                    m.area(
                        &north,
                        [ax + LANE_M, a0, ax + 2.0 * LANE_M, a1],
                        Props::lane(&id, (0.0, 1.0)),
                    );
                    m.link(&prev_n, &north);
                    m.link(&south, &prev_s);
                    (prev_n, prev_s) = (north, south);
                }
                m.link(&prev_n, &j);
                m.link(&j, &prev_s);
            } else {
                let ax = x + 0.5 * (jw - LANE_M);
                let mut prev = kk.clone();
                for g in 0..segs {
                    let (a0, a1) = (y0 + g as f64 * seg_m, y0 + (g + 1) as f64 * seg_m);
                    let id = format!("A{k}_{g}");
                    m.area(&id, [ax, a0, ax + LANE_M, a1], Props::default());
                    m.link(&prev, &id);
                    if g == segs / 2 {
                        // A pocket east of the middle segment: a place to wait off the lane.
                        let p = format!("P{k}");
                        m.area(
                            &p,
                            [ax + LANE_M, a0, ax + 2.0 * LANE_M, a1],
                            Props::station(),
                        );
                        m.link(&id, &p);
                    }
                    prev = id;
                }
                m.link(&prev, &j);
            }
        }
        // Two-lane cross corridors between neighbouring junctions, north and south.
        for k in 0..self.aisles.saturating_sub(1) {
            let (x0, x1) = (k as f64 * step + jw, (k + 1) as f64 * step);
            for (row, y, name) in [('J', yn, "NC"), ('K', ys, "SC")] {
                let id = format!("{name}{k}");
                let (east, west) = (format!("{id}e"), format!("{id}w"));
                m.area(&id, [x0, y, x1, y + 2.0 * LANE_M], Props::default());
                m.area(&east, [x0, y, x1, y + LANE_M], Props::lane(&id, (1.0, 0.0)));
                m.area(
                    &west,
                    [x0, y + LANE_M, x1, y + 2.0 * LANE_M],
                    Props::lane(&id, (-1.0, 0.0)),
                );
                let (left, right) = (format!("{row}{k}"), format!("{row}{}", k + 1));
                m.link(&left, &east);
                m.link(&east, &right);
                m.link(&right, &west);
                m.link(&west, &left);
            }
        }
        let comment = format!(
            "A generated warehouse: {} {} aisles of {} m between two two-lane cross corridors, \
             {} docks at each aisle end; {} stations.\n\
             claimnav map generate warehouse --aisles {} --aisle-length-m {} \
             --stations-per-aisle-end {}{}",
            self.aisles,
            if self.two_lane {
                "two-lane"
            } else {
                "single-lane"
            },
            self.aisle_length_m,
            s,
            self.stations(),
            self.aisles,
            self.aisle_length_m,
            s,
            if self.two_lane { " --two-lane" } else { "" },
        );
        let name = format!(
            "warehouse-{}x{}{}",
            self.aisles,
            self.aisle_length_m,
            if self.two_lane { "-two-lane" } else { "" }
        );
        Ok(m.toml(&name, &comment))
    }
}

/// An area's properties beyond its rectangle.
#[derive(Debug, Clone, Default)]
struct Props {
    parent: Option<String>,
    no_wait: bool,
    station: bool,
    one_way: Option<(f64, f64)>,
}

impl Props {
    fn junction() -> Self {
        Self {
            no_wait: true,
            ..Self::default()
        }
    }
    fn station() -> Self {
        Self {
            station: true,
            ..Self::default()
        }
    }
    fn lane(parent: &str, dir: (f64, f64)) -> Self {
        Self {
            parent: Some(parent.to_string()),
            one_way: Some(dir),
            ..Self::default()
        }
    }
}

/// Axis-aligned rectangles [x0, y0, x1, y1] and the pairs of them that are joined.
#[derive(Debug, Default)]
struct Layout {
    areas: Vec<(String, [f64; 4], Props)>,
    links: Vec<(String, String)>,
}

const EPS: f64 = 1e-9;

impl Layout {
    fn area(&mut self, id: &str, r: [f64; 4], p: Props) {
        self.areas.push((id.to_string(), r, p));
    }

    fn link(&mut self, a: &str, b: &str) {
        self.links.push((a.to_string(), b.to_string()));
    }

    fn rect(&self, id: &str) -> Option<[f64; 4]> {
        self.areas.iter().find(|a| a.0 == id).map(|a| a.1)
    }

    /// The edge two rectangles share (None when they only touch at a corner or not at all).
    fn shared_edge(a: [f64; 4], b: [f64; 4]) -> Option<(Vec2, Vec2)> {
        for x in [a[0], a[2]] {
            if (x - b[0]).abs() < EPS || (x - b[2]).abs() < EPS {
                let (lo, hi) = (a[1].max(b[1]), a[3].min(b[3]));
                if hi - lo > EPS {
                    return Some((Vec2::new(x, lo), Vec2::new(x, hi)));
                }
            }
        }
        for y in [a[1], a[3]] {
            if (y - b[1]).abs() < EPS || (y - b[3]).abs() < EPS {
                let (lo, hi) = (a[0].max(b[0]), a[2].min(b[2]));
                if hi - lo > EPS {
                    return Some((Vec2::new(lo, y), Vec2::new(hi, y)));
                }
            }
        }
        None
    }

    fn interfaces(&self) -> Vec<(&str, &str, (Vec2, Vec2))> {
        self.links
            .iter()
            .filter_map(|(a, b)| {
                let e = Self::shared_edge(self.rect(a)?, self.rect(b)?)?;
                Some((a.as_str(), b.as_str(), e))
            })
            .collect()
    }

    /// The parts of top-level areas' edges that no interface covers, each once.
    fn walls(&self, interfaces: &[(&str, &str, (Vec2, Vec2))]) -> Vec<(&str, (Vec2, Vec2))> {
        let cuts: Vec<[Vec2; 2]> = interfaces.iter().map(|(_, _, (s, t))| [*s, *t]).collect();
        let mut out: Vec<(&str, (Vec2, Vec2))> = Vec::new();
        let mut seen = std::collections::HashSet::new();
        for (id, [x0, y0, x1, y1], p) in &self.areas {
            if p.parent.is_some() {
                continue;
            }
            let corners = [
                Vec2::new(*x0, *y0),
                Vec2::new(*x1, *y0),
                Vec2::new(*x1, *y1),
                Vec2::new(*x0, *y1),
            ];
            for e in 0..4 {
                for [s, t] in uncovered(corners[e], corners[(e + 1) % 4], &cuts) {
                    // An edge between two unlinked neighbours is one wall, named once (ends
                    // in micrometres, in either order).
                    let um = |p: Vec2| ((p.x * 1e6).round() as i64, (p.y * 1e6).round() as i64);
                    let key = if um(s) <= um(t) {
                        (um(s), um(t))
                    } else {
                        (um(t), um(s))
                    };
                    if seen.insert(key) {
                        out.push((id.as_str(), (s, t)));
                    }
                }
            }
        }
        out
    }

    fn toml(&self, name: &str, comment: &str) -> String {
        let f = |v: f64| {
            // Millimetres are enough; `+ 0.0` turns -0 into 0.
            let r = (v * 1000.0).round() / 1000.0 + 0.0;
            format!("{r}")
        };
        let pt = |p: Vec2| format!("[{}, {}]", f(p.x), f(p.y));
        let mut t = String::new();
        for l in comment.lines() {
            let _ = writeln!(t, "# {l}");
        }
        let _ = writeln!(t, "\nname = \"{name}\"\n");
        for (id, [x0, y0, x1, y1], p) in &self.areas {
            let _ = writeln!(t, "[[area]]\nid = \"{id}\"");
            let _ = writeln!(
                t,
                "polygon = [[{}, {}], [{}, {}], [{}, {}], [{}, {}]]",
                f(*x0),
                f(*y0),
                f(*x1),
                f(*y0),
                f(*x1),
                f(*y1),
                f(*x0),
                f(*y1)
            );
            if let Some(parent) = &p.parent {
                let _ = writeln!(t, "parent = \"{parent}\"");
            }
            if p.no_wait {
                t.push_str("wait = false\n");
            }
            if p.station {
                t.push_str("station = true\n");
            }
            if let Some((dx, dy)) = p.one_way {
                let _ = writeln!(t, "one_way = [{}, {}]", f(dx), f(dy));
            }
            t.push('\n');
        }
        let interfaces = self.interfaces();
        for (a, b, (s, e)) in &interfaces {
            let _ = writeln!(
                t,
                "[[interface]]\nid = \"I_{a}_{b}\"\nareas = [\"{a}\", \"{b}\"]\nsegment = [{}, {}]\n",
                pt(*s),
                pt(*e)
            );
        }
        for (i, (a, (s, e))) in self.walls(&interfaces).iter().enumerate() {
            let _ = writeln!(
                t,
                "[[boundary]]\nid = \"wall{i}\"\nareas = [\"{a}\"]\nsegment = [{}, {}]\n",
                pt(*s),
                pt(*e)
            );
        }
        t
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed setup should panic

    use super::*;
    use crate::SemanticMap;

    fn load(w: &Warehouse) -> SemanticMap {
        let text = w.toml().unwrap();
        SemanticMap::from_toml_str(&text, "generated").unwrap_or_else(|e| panic!("{e}\n{text}"))
    }

    #[test]
    fn generated_warehouses_load_with_the_stations_they_promise() {
        for two_lane in [false, true] {
            for (aisles, len, s) in [(1, 1.6, 1), (3, 4.8, 2), (7, 6.4, 3), (20, 10.0, 4)] {
                let w = Warehouse {
                    aisles,
                    aisle_length_m: len,
                    stations_per_aisle_end: s,
                    two_lane,
                };
                let m = load(&w);
                assert_eq!(m.stations().len(), w.stations(), "{w:?}");
                // Every station reaches every other one (the loader checks connectivity; one
                // route across the whole map as well).
                let st = m.stations();
                let (a, b) = (st[0], st[st.len() - 1]);
                assert!(m.route(a, b).is_ok(), "{w:?}: no route {a:?} → {b:?}");
                assert!(!m.boundaries.is_empty());
            }
        }
    }

    #[test]
    fn bad_sizes_are_refused_with_the_flag_named() {
        let ok = Warehouse {
            aisles: 2,
            aisle_length_m: 3.2,
            stations_per_aisle_end: 2,
            two_lane: false,
        };
        let e = Warehouse { aisles: 0, ..ok }.toml().unwrap_err();
        assert!(e.to_string().contains("--aisles"), "{e}");
        let e = Warehouse {
            aisle_length_m: f64::NAN,
            ..ok
        }
        .toml()
        .unwrap_err();
        assert!(e.to_string().contains("--aisle-length-m"), "{e}");
        let e = Warehouse {
            stations_per_aisle_end: 9,
            ..ok
        }
        .toml()
        .unwrap_err();
        assert!(e.to_string().contains("--stations-per-aisle-end"), "{e}");
    }
}
