//! Drawing a map as SVG so a person can check it at a glance: areas (stations in green, areas
//! where waiting is not allowed in amber), sub-areas dashed, one-way arrows, interfaces in blue,
//! boundaries in black, labels at centroids.
//!
//! [`Canvas`] is the drawing surface; callers above this crate add their own layers (robot
//! trajectories) with its primitives before [`Canvas::finish`].

use std::fmt::Write as _;
use std::ops::{Add, Sub};

use crate::{BoundaryShape, SemanticMap, Vec2};

/// Pixels per metre.
const PX_PER_M: f64 = 120.0;
const MARGIN_M: f64 = 0.4;

/// An SVG document in map coordinates (metres, y up); converts to pixels (y down) on output.
#[derive(Debug)]
pub struct Canvas {
    lo: Vec2,
    hi: Vec2,
    body: String,
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

impl Canvas {
    /// A canvas covering the map's bounds (plus a margin).
    pub fn for_map(map: &SemanticMap) -> Self {
        let (lo, hi) = map.bounds();
        let m = Vec2::new(MARGIN_M, MARGIN_M);
        Self {
            lo: lo.sub(m),
            hi: hi.add(m),
            body: String::new(),
        }
    }

    /// Extends the drawing below the map by `m` metres: room for a caption.
    pub fn grow_bottom(&mut self, m: f64) {
        self.lo.y -= m.max(0.0);
    }

    fn px(&self, p: Vec2) -> (f64, f64) {
        ((p.x - self.lo.x) * PX_PER_M, (self.hi.y - p.y) * PX_PER_M)
    }

    fn points(&self, pts: &[Vec2]) -> String {
        pts.iter()
            .map(|p| {
                let (x, y) = self.px(*p);
                format!("{x:.1},{y:.1}")
            })
            .collect::<Vec<_>>()
            .join(" ")
    }

    /// A closed polygon; `extra` is raw SVG attributes (`stroke-dasharray="4 3"`).
    pub fn polygon(&mut self, pts: &[Vec2], fill: &str, stroke: &str, width_px: f64, extra: &str) {
        let _ = writeln!(
            self.body,
            r#"<polygon points="{}" fill="{fill}" stroke="{stroke}" stroke-width="{width_px}" {extra}/>"#,
            self.points(pts)
        );
    }

    /// An open polyline.
    pub fn polyline(&mut self, pts: &[Vec2], stroke: &str, width_px: f64, extra: &str) {
        let _ = writeln!(
            self.body,
            r#"<polyline points="{}" fill="none" stroke="{stroke}" stroke-width="{width_px}" stroke-linejoin="round" {extra}/>"#,
            self.points(pts)
        );
    }

    /// A circle of radius `r_m` metres.
    pub fn circle(&mut self, c: Vec2, r_m: f64, fill: &str, stroke: &str) {
        let (x, y) = self.px(c);
        let _ = writeln!(
            self.body,
            r#"<circle cx="{x:.1}" cy="{y:.1}" r="{:.1}" fill="{fill}" stroke="{stroke}"/>"#,
            r_m * PX_PER_M
        );
    }

    /// Text centred at `at`.
    pub fn text(&mut self, at: Vec2, text: &str, size_px: f64, fill: &str) {
        let (x, y) = self.px(at);
        let _ = writeln!(
            self.body,
            r#"<text x="{x:.1}" y="{:.1}" font-size="{size_px}" font-family="sans-serif" text-anchor="middle" fill="{fill}">{}</text>"#,
            y + size_px * 0.35,
            esc(text)
        );
    }

    /// An arrow from `from` to `to` (metres).
    pub fn arrow(&mut self, from: Vec2, to: Vec2, stroke: &str) {
        let d = to.sub(from);
        let len = d.norm().max(1e-9);
        let u = d.scale(1.0 / len);
        let n = Vec2::new(-u.y, u.x);
        let head = len.min(0.3) * 0.35;
        let back = to.sub(u.scale(head));
        self.polyline(&[from, to], stroke, 2.0, "");
        self.polygon(
            &[
                to,
                back.add(n.scale(head * 0.6)),
                back.sub(n.scale(head * 0.6)),
            ],
            stroke,
            stroke,
            1.0,
            "",
        );
    }

    /// The SVG document.
    pub fn finish(self) -> String {
        let w = (self.hi.x - self.lo.x) * PX_PER_M;
        let h = (self.hi.y - self.lo.y) * PX_PER_M;
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w:.0}\" height=\"{h:.0}\" viewBox=\"0 0 {w:.0} {h:.0}\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n{}</svg>\n",
            self.body
        )
    }
}

/// Draws every element of the map onto `canvas`.
pub fn draw_map(canvas: &mut Canvas, map: &SemanticMap) {
    // Super-areas first, then deeper sub-areas on top.
    let depth = |mut a: crate::AreaId| {
        let mut d = 0;
        while let Some(p) = map.area(a).parent {
            d += 1;
            a = p;
        }
        d
    };
    let mut order: Vec<_> = map.area_ids().collect();
    order.sort_by_key(|a| (depth(*a), *a));
    for &id in &order {
        let a = map.area(id);
        let fill = match a.kind() {
            crate::AreaKind::Station => "#cdebc5",
            crate::AreaKind::NoWait => "#f6ddb0",
            crate::AreaKind::SingleRobot => "#f3c9c9",
            crate::AreaKind::Plain => "#e6e6e6",
        };
        if a.parent.is_some() {
            canvas.polygon(
                &a.polygon,
                fill,
                "#666",
                1.0,
                r#"stroke-dasharray="5 3" fill-opacity="0.8""#,
            );
        } else if !a.children.is_empty() {
            canvas.polygon(&a.polygon, fill, "#444", 2.0, "");
        } else {
            canvas.polygon(&a.polygon, fill, "#888", 1.0, "");
        }
        if let Some(dir) = a.one_way {
            let c = a.centroid;
            // Beside the label, to the right of the direction of travel.
            let side = Vec2::new(dir.y, -dir.x).scale(0.15);
            canvas.arrow(
                c.sub(dir.scale(0.3)).add(side),
                c.add(dir.scale(0.3)).add(side),
                "#555",
            );
        }
    }
    for b in &map.boundaries {
        let stroke = if b.is_virtual {
            r#"stroke-dasharray="2 2""#
        } else {
            ""
        };
        match &b.shape {
            BoundaryShape::Segment(s) => canvas.polyline(s, "#111", 4.0, stroke),
            BoundaryShape::Polygon(p) => canvas.polygon(p, "#555", "#111", 1.0, stroke),
        }
    }
    for i in &map.interfaces {
        canvas.polyline(&i.segment, "#1f6fd1", 3.0, r#"stroke-opacity="0.85""#);
    }
    for &id in &order {
        let a = map.area(id);
        if a.children.is_empty() {
            canvas.text(a.centroid, &a.name, 11.0, "#222");
        } else {
            // Super-area labels go to the top-left corner, clear of their sub-areas' labels.
            let lo_x = a.polygon.iter().map(|p| p.x).fold(f64::INFINITY, f64::min);
            let hi_y = a
                .polygon
                .iter()
                .map(|p| p.y)
                .fold(f64::NEG_INFINITY, f64::max);
            canvas.text(Vec2::new(lo_x + 0.22, hi_y - 0.12), &a.name, 12.0, "#000");
        }
    }
    canvas.text(
        Vec2::new(canvas.lo.x + 0.5 * (canvas.hi.x - canvas.lo.x), canvas.hi.y - MARGIN_M * 0.45),
        &format!("{} — green: station, amber: no waiting, red: single robot, blue: interface, dashed: sub-area", map.name),
        11.0,
        "#333",
    );
}

/// The map alone, as an SVG document.
pub fn render_map(map: &SemanticMap) -> String {
    let mut c = Canvas::for_map(map);
    draw_map(&mut c, map);
    c.finish()
}
