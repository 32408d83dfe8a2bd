//! Plane geometry for map validation and routing: points in metres, convex polygons.
//!
//! The map needs only a handful of exact, small predicates (convexity, self-intersection,
//! convex–convex overlap, "does this segment lie on that edge"), so they are written here rather
//! than pulling a collision library into the ground floor of the workspace. Collision and distance
//! queries for the controller and the simulator belong to parry2d in the crates above.

use std::ops::{Add, Sub};

use serde::{Deserialize, Serialize};

/// Tolerance for "lies on", "is inside" and collinearity tests, in metres.
pub const EPS_M: f64 = 1e-6;

/// A point or vector in the map frame, metres.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vec2 {
    pub x: f64,
    pub y: f64,
}

impl Vec2 {
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }
    pub fn scale(self, s: f64) -> Self {
        Self::new(self.x * s, self.y * s)
    }
    pub fn dot(self, o: Self) -> f64 {
        self.x * o.x + self.y * o.y
    }
    /// z-component of the 3D cross product.
    pub fn cross(self, o: Self) -> f64 {
        self.x * o.y - self.y * o.x
    }
    pub fn norm(self) -> f64 {
        self.dot(self).sqrt()
    }
    pub fn distance(self, o: Self) -> f64 {
        self.sub(o).norm()
    }
    pub fn midpoint(self, o: Self) -> Self {
        self.add(o).scale(0.5)
    }
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
}

impl Add for Vec2 {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self::new(self.x + o.x, self.y + o.y)
    }
}

impl Sub for Vec2 {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Self::new(self.x - o.x, self.y - o.y)
    }
}

/// Signed area (shoelace): positive for counter-clockwise vertex order.
pub fn signed_area(poly: &[Vec2]) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|i| poly[i].cross(poly[(i + 1) % n]))
        .sum::<f64>()
        * 0.5
}

/// The narrowest width of convex polygon `poly`, m: over its edges, the farthest any vertex
/// lies from that edge's line, the least of those (0 for fewer than three vertices).
pub fn min_width(poly: &[Vec2]) -> f64 {
    if poly.len() < 3 {
        return 0.0;
    }
    (0..poly.len())
        .map(|e| {
            let (a, b) = (poly[e], poly[(e + 1) % poly.len()]);
            poly.iter()
                .map(|&p| distance_to_line(p, a, b))
                .fold(0.0, f64::max)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Distance from `p` to the line through `a` and `b` (to `a` if they coincide), m.
fn distance_to_line(p: Vec2, a: Vec2, b: Vec2) -> f64 {
    let d = b - a;
    let len = d.norm();
    if len < 1e-12 {
        return p.distance(a);
    }
    (d.x * (p.y - a.y) - d.y * (p.x - a.x)).abs() / len
}

/// Area centroid of a simple polygon (falls back to the vertex mean for degenerate input).
pub fn centroid(poly: &[Vec2]) -> Vec2 {
    let a = signed_area(poly);
    let n = poly.len();
    if a.abs() < EPS_M * EPS_M || n == 0 {
        let s = poly.iter().fold(Vec2::default(), |s, p| s.add(*p));
        return s.scale(1.0 / n.max(1) as f64);
    }
    let mut c = Vec2::default();
    for i in 0..n {
        let (p, q) = (poly[i], poly[(i + 1) % n]);
        let w = p.cross(q);
        c = c.add(p.add(q).scale(w));
    }
    c.scale(1.0 / (6.0 * a))
}

/// What is wrong with a polygon that must be convex and simple.
#[derive(Debug, Clone, PartialEq)]
pub enum PolygonDefect {
    TooFewVertices(usize),
    NonFinite { vertex: usize },
    RepeatedVertex { vertex: usize },
    ZeroArea,
    SelfIntersecting { edge_a: usize, edge_b: usize },
    NonConvex { vertex: usize },
}

impl std::fmt::Display for PolygonDefect {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::TooFewVertices(n) => write!(f, "polygon has {n} vertices, needs at least 3"),
            Self::NonFinite { vertex } => {
                write!(f, "polygon vertex {vertex} is not a finite number")
            }
            Self::RepeatedVertex { vertex } => {
                write!(f, "polygon vertex {vertex} repeats the previous vertex")
            }
            Self::ZeroArea => write!(f, "polygon has zero area"),
            Self::SelfIntersecting { edge_a, edge_b } => {
                write!(
                    f,
                    "polygon is self-intersecting (edges {edge_a} and {edge_b} cross)"
                )
            }
            Self::NonConvex { vertex } => {
                write!(f, "polygon is not convex (reflex turn at vertex {vertex})")
            }
        }
    }
}

/// Whether the move `p → q` passes through the segment `a–b`: `p` strictly on one side of its
/// line, `q` on the other side or on it, at a point of the segment. Parity of such crossings
/// tells on which side of a wall a trajectory is.
pub fn move_crosses_segment(p: Vec2, q: Vec2, a: Vec2, b: Vec2) -> bool {
    let d = b - a;
    let (sp, sq) = (d.cross(p - a), d.cross(q - a));
    if !((sp > 0.0 && sq <= 0.0) || (sp < 0.0 && sq >= 0.0)) {
        return false;
    }
    let x = p + (q - p).scale(sp / (sp - sq));
    let u = (x - a).dot(d) / d.dot(d).max(1e-18);
    (0.0..=1.0).contains(&u)
}

fn segments_cross(p1: Vec2, p2: Vec2, q1: Vec2, q2: Vec2) -> bool {
    let d1 = q2.sub(q1).cross(p1.sub(q1));
    let d2 = q2.sub(q1).cross(p2.sub(q1));
    let d3 = p2.sub(p1).cross(q1.sub(p1));
    let d4 = p2.sub(p1).cross(q2.sub(p1));
    if ((d1 > EPS_M && d2 < -EPS_M) || (d1 < -EPS_M && d2 > EPS_M))
        && ((d3 > EPS_M && d4 < -EPS_M) || (d3 < -EPS_M && d4 > EPS_M))
    {
        return true;
    }
    // Touching or collinear overlap counts as intersection for non-adjacent edges.
    on_segment(p1, q1, q2)
        || on_segment(p2, q1, q2)
        || on_segment(q1, p1, p2)
        || on_segment(q2, p1, p2)
}

/// Distance between a convex polygon `poly` and a convex shape `other` (a polygon, or a
/// segment given as its two end points), metres; 0 when they touch or overlap.
pub fn convex_distance(poly: &[Vec2], other: &[Vec2]) -> f64 {
    let edges = |s: &[Vec2]| -> Vec<(Vec2, Vec2)> {
        match s.len() {
            0 | 1 => Vec::new(),
            2 => vec![(s[0], s[1])],
            n => (0..n).map(|i| (s[i], s[(i + 1) % n])).collect(),
        }
    };
    let (ep, eo) = (edges(poly), edges(other));
    let inside = other.iter().any(|&q| convex_contains(poly, q))
        || (other.len() > 2 && poly.iter().any(|&p| convex_contains(other, p)));
    if inside
        || ep
            .iter()
            .any(|&(a, b)| eo.iter().any(|&(c, d)| segments_cross(a, b, c, d)))
    {
        return 0.0;
    }
    let from = |pts: &[Vec2], es: &[(Vec2, Vec2)]| {
        pts.iter()
            .flat_map(|&p| es.iter().map(move |&(a, b)| distance_to_segment(p, a, b)))
            .fold(f64::INFINITY, f64::min)
    };
    from(poly, &eo).min(from(other, &ep))
}

/// Pieces of the edge `a`–`b` not covered by any of `cuts` (segments lying on it).
pub fn uncovered(a: Vec2, b: Vec2, cuts: &[[Vec2; 2]]) -> Vec<[Vec2; 2]> {
    let d = b - a;
    let len2 = d.dot(d);
    if len2 < 1e-18 {
        return vec![];
    }
    let on_edge = |p: Vec2| d.cross(p - a).abs() / len2.sqrt() < 1e-6;
    let mut intervals: Vec<(f64, f64)> = cuts
        .iter()
        .filter(|c| on_edge(c[0]) && on_edge(c[1]))
        .map(|c| {
            let (t0, t1) = ((c[0] - a).dot(d) / len2, (c[1] - a).dot(d) / len2);
            (t0.min(t1).max(0.0), t0.max(t1).min(1.0))
        })
        .filter(|(lo, hi)| hi > lo)
        .collect();
    intervals.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut out = Vec::new();
    let mut t = 0.0;
    for (lo, hi) in intervals {
        if lo > t + 1e-9 {
            out.push([a + d.scale(t), a + d.scale(lo)]);
        }
        t = t.max(hi);
    }
    if t < 1.0 - 1e-9 {
        out.push([a + d.scale(t), b]);
    }
    out
}

/// Distance between the closed segments `p1`–`p2` and `q1`–`q2`, metres; 0 when they touch.
pub fn segment_distance(p1: Vec2, p2: Vec2, q1: Vec2, q2: Vec2) -> f64 {
    if segments_cross(p1, p2, q1, q2) {
        return 0.0;
    }
    distance_to_segment(p1, q1, q2)
        .min(distance_to_segment(p2, q1, q2))
        .min(distance_to_segment(q1, p1, p2))
        .min(distance_to_segment(q2, p1, p2))
}

/// Distance from `p` to the closed segment `a`–`b`, metres.
pub fn distance_to_segment(p: Vec2, a: Vec2, b: Vec2) -> f64 {
    let d = b - a;
    let len2 = d.dot(d);
    let t = if len2 > 0.0 {
        ((p - a).dot(d) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    p.distance(a + d.scale(t))
}

/// Whether `p` lies on the closed segment `a`–`b` (within [`EPS_M`]).
pub fn on_segment(p: Vec2, a: Vec2, b: Vec2) -> bool {
    let ab = b.sub(a);
    let len = ab.norm();
    if len < EPS_M {
        return p.distance(a) < EPS_M;
    }
    let dist_line = ab.cross(p.sub(a)).abs() / len;
    let t = ab.dot(p.sub(a)) / (len * len);
    dist_line < EPS_M && t > -EPS_M / len && t < 1.0 + EPS_M / len
}

/// Checks that `poly` is a simple convex polygon (either orientation).
pub fn check_convex(poly: &[Vec2]) -> Result<(), PolygonDefect> {
    let n = poly.len();
    if n < 3 {
        return Err(PolygonDefect::TooFewVertices(n));
    }
    if let Some(vertex) = poly.iter().position(|p| !p.is_finite()) {
        return Err(PolygonDefect::NonFinite { vertex });
    }
    for i in 0..n {
        if poly[i].distance(poly[(i + 1) % n]) < EPS_M {
            return Err(PolygonDefect::RepeatedVertex {
                vertex: (i + 1) % n,
            });
        }
    }
    // Self-intersection first: a bow-tie is "self-intersecting", not merely "non-convex".
    for a in 0..n {
        for b in (a + 2)..n {
            if a == 0 && b == n - 1 {
                continue; // adjacent through the wrap-around
            }
            if segments_cross(poly[a], poly[(a + 1) % n], poly[b], poly[(b + 1) % n]) {
                return Err(PolygonDefect::SelfIntersecting {
                    edge_a: a,
                    edge_b: b,
                });
            }
        }
    }
    let area = signed_area(poly);
    if area.abs() < EPS_M {
        return Err(PolygonDefect::ZeroArea);
    }
    let sign = area.signum();
    for i in 0..n {
        let (p, q, r) = (poly[(i + n - 1) % n], poly[i], poly[(i + 1) % n]);
        let turn = q.sub(p).cross(r.sub(q));
        if turn * sign < -EPS_M {
            return Err(PolygonDefect::NonConvex { vertex: i });
        }
    }
    Ok(())
}

/// Returns the polygon in counter-clockwise order.
pub fn to_ccw(mut poly: Vec<Vec2>) -> Vec<Vec2> {
    if signed_area(&poly) < 0.0 {
        poly.reverse();
    }
    poly
}

/// Whether a disc at `c` of radius `r` overlaps the convex polygon (its centre inside, or
/// closer than `r` to an edge).
pub fn disc_touches(poly: &[Vec2], c: Vec2, r: f64) -> bool {
    convex_contains(poly, c)
        || (0..poly.len()).any(|i| distance_to_segment(c, poly[i], poly[(i + 1) % poly.len()]) < r)
}

/// Whether `p` is inside or on the convex counter-clockwise polygon `poly` (tolerance [`EPS_M`]).
pub fn convex_contains(poly: &[Vec2], p: Vec2) -> bool {
    let n = poly.len();
    (0..n).all(|i| {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        let e = b.sub(a);
        e.cross(p.sub(a)) / e.norm().max(EPS_M) > -EPS_M
    })
}

/// Intersection of two convex counter-clockwise polygons (Sutherland–Hodgman).
pub fn convex_intersection(subject: &[Vec2], clip: &[Vec2]) -> Vec<Vec2> {
    let mut out: Vec<Vec2> = subject.to_vec();
    let n = clip.len();
    for i in 0..n {
        if out.is_empty() {
            break;
        }
        let (a, b) = (clip[i], clip[(i + 1) % n]);
        let e = b.sub(a);
        let inside = |p: Vec2| e.cross(p.sub(a)) >= 0.0;
        let input = std::mem::take(&mut out);
        let m = input.len();
        for j in 0..m {
            let (p, q) = (input[j], input[(j + 1) % m]);
            let (pin, qin) = (inside(p), inside(q));
            if pin {
                out.push(p);
            }
            if pin != qin {
                let dp = e.cross(p.sub(a));
                let dq = e.cross(q.sub(a));
                let t = dp / (dp - dq);
                out.push(p.add(q.sub(p).scale(t)));
            }
        }
    }
    out
}

/// Area of overlap of two convex counter-clockwise polygons, m².
pub fn convex_overlap_area(a: &[Vec2], b: &[Vec2]) -> f64 {
    let i = convex_intersection(a, b);
    if i.len() < 3 {
        0.0
    } else {
        signed_area(&i).abs()
    }
}

/// Whether the segment `s0`–`s1` lies on one edge of the polygon.
pub fn segment_on_boundary(poly: &[Vec2], s0: Vec2, s1: Vec2) -> bool {
    let n = poly.len();
    (0..n).any(|i| {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        on_segment(s0, a, b) && on_segment(s1, a, b)
    })
}

/// An angle in (-π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let w = (a + std::f64::consts::PI).rem_euclid(t) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI { w + t } else { w }
}

/// Whether a disc of radius `r` at `c` lies in the union of the convex counter-clockwise
/// `polygons`: its centre and eight points on a slightly inset rim each lie in one of them
/// (touching an edge is not leaving).
pub fn disc_in_union<'a>(
    polygons: impl Iterator<Item = &'a [Vec2]> + Clone,
    c: Vec2,
    r: f64,
) -> bool {
    let inside = |p: Vec2| polygons.clone().any(|poly| convex_contains(poly, p));
    let r = r * 0.98;
    inside(c)
        && (0..8).all(|k| {
            let a = k as f64 * std::f64::consts::FRAC_PI_4;
            inside(Vec2::new(c.x + r * a.cos(), c.y + r * a.sin()))
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64) -> Vec2 {
        Vec2::new(x, y)
    }

    #[test]
    fn angles_wrap_into_minus_pi_to_pi() {
        use std::f64::consts::PI;
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-12);
        assert!((wrap_angle(2.0 * PI + 0.25) - 0.25).abs() < 1e-12);
    }

    #[test]
    fn a_disc_is_in_a_union_only_when_all_of_it_is() {
        let a = vec![v(0., 0.), v(1., 0.), v(1., 1.), v(0., 1.)];
        let b = vec![v(1., 0.), v(2., 0.), v(2., 1.), v(1., 1.)];
        let both = [a.as_slice(), b.as_slice()];
        assert!(
            disc_in_union(both.iter().copied(), v(1.0, 0.5), 0.3),
            "straddling two areas of the union"
        );
        assert!(!disc_in_union(
            [a.as_slice()].iter().copied(),
            v(1.0, 0.5),
            0.3
        ));
        assert!(
            !disc_in_union(both.iter().copied(), v(1.0, 0.9), 0.3),
            "sticking out of the top"
        );
    }

    #[test]
    fn square_is_convex_in_both_orientations() {
        let sq = vec![v(0., 0.), v(1., 0.), v(1., 1.), v(0., 1.)];
        assert_eq!(check_convex(&sq), Ok(()));
        let mut cw = sq.clone();
        cw.reverse();
        assert_eq!(check_convex(&cw), Ok(()));
    }

    #[test]
    fn a_move_crosses_a_segment_only_through_it() {
        let (a, b) = (Vec2::new(0.0, 0.0), Vec2::new(2.0, 0.0));
        let cross = |p: (f64, f64), q: (f64, f64)| {
            move_crosses_segment(Vec2::new(p.0, p.1), Vec2::new(q.0, q.1), a, b)
        };
        assert!(cross((1.0, 1.0), (1.0, -1.0)));
        assert!(cross((1.0, -1.0), (1.5, 0.5)), "either direction");
        assert!(cross((1.0, 1.0), (1.0, 0.0)), "onto the segment");
        assert!(
            !cross((1.0, 0.0), (1.0, -1.0)),
            "from on it: counted once, by the move onto it"
        );
        assert!(!cross((3.0, 1.0), (3.0, -1.0)), "past its end");
        assert!(!cross((1.0, 1.0), (1.0, 0.5)), "same side");
    }

    #[test]
    fn bow_tie_is_self_intersecting_and_l_is_non_convex() {
        let bow = vec![v(0., 0.), v(1., 1.), v(1., 0.), v(0., 1.)];
        assert!(matches!(
            check_convex(&bow),
            Err(PolygonDefect::SelfIntersecting { .. })
        ));
        let l = vec![
            v(0., 0.),
            v(2., 0.),
            v(2., 1.),
            v(1., 1.),
            v(1., 2.),
            v(0., 2.),
        ];
        assert_eq!(
            check_convex(&l),
            Err(PolygonDefect::NonConvex { vertex: 3 })
        );
    }

    #[test]
    fn overlap_of_touching_squares_is_zero_and_of_shifted_is_positive() {
        let a = vec![v(0., 0.), v(1., 0.), v(1., 1.), v(0., 1.)];
        let b = vec![v(1., 0.), v(2., 0.), v(2., 1.), v(1., 1.)];
        assert!(convex_overlap_area(&a, &b) < 1e-9);
        let c = vec![v(0.5, 0.5), v(1.5, 0.5), v(1.5, 1.5), v(0.5, 1.5)];
        assert!((convex_overlap_area(&a, &c) - 0.25).abs() < 1e-9);
    }

    #[test]
    fn interface_segment_must_lie_on_one_edge() {
        let a = vec![v(0., 0.), v(1., 0.), v(1., 1.), v(0., 1.)];
        assert!(segment_on_boundary(&a, v(1., 0.2), v(1., 0.8)));
        assert!(!segment_on_boundary(&a, v(0.9, 0.2), v(0.9, 0.8)));
        assert!(!segment_on_boundary(&a, v(1., 0.5), v(0.5, 1.)));
    }
}
