//! Walls as parry shapes, and the separating half-plane each gives a nominal position.

#[allow(clippy::wildcard_imports)]
use super::*;

/// A wall as a parry shape, built once per control step.
pub(super) enum WallShape {
    Segment(Segment, [Vec2; 2]),
    Polygon(ConvexPolygon),
}

impl WallShape {
    pub(super) fn new(wall: &Wall) -> Option<Self> {
        let v = |q: &Vec2| Vector::new(q.x, q.y);
        Some(match wall {
            Wall::Segment([a, b]) => Self::Segment(Segment::new(v(a), v(b)), [*a, *b]),
            Wall::Polygon(poly) => Self::Polygon(ConvexPolygon::from_convex_polyline(
                poly.iter().map(v).collect(),
            )?),
        })
    }

    /// The separating half-plane for a nominal position `p`: (signed distance, a point on the
    /// boundary line, unit normal pointing to the free side). `tunnelled` says the nominal
    /// trajectory has passed through this segment wall an odd number of times: `p` is on its
    /// wrong side, and the half-plane through the closest point would point further away from
    /// the free side; the segment's own line, normal back to the free side, is used instead.
    pub(super) fn halfplane(&self, p: Vec2, tunnelled: bool) -> Option<(f64, Vec2, Vec2)> {
        if let (Self::Segment(_, [a, b]), true) = (self, tunnelled) {
            let d = *b - *a;
            let len = d.norm();
            if len < 1e-12 {
                return None;
            }
            let mut n = Vec2::new(-d.y, d.x).scale(1.0 / len);
            let side = n.dot(p - *a);
            if side > 0.0 {
                n = n.scale(-1.0);
            }
            return Some((-side.abs(), *a, n));
        }
        let (c, inside) = self.closest(p);
        let d = if inside { c - p } else { p - c };
        let len = d.norm();
        (len > 1e-9).then(|| (if inside { -len } else { len }, c, d.scale(1.0 / len)))
    }

    /// Point of the wall closest to `p`, and whether `p` lies inside it.
    pub(super) fn closest(&self, p: Vec2) -> (Vec2, bool) {
        let pt = Vector::new(p.x, p.y);
        let proj = match self {
            Self::Segment(s, _) => s.project_point(&Pose::identity(), pt, false),
            Self::Polygon(c) => c.project_point(&Pose::identity(), pt, false),
        };
        (Vec2::new(proj.point.x, proj.point.y), proj.is_inside)
    }
}

/// How much further than touching a follower keeps from its leader's disc where it can, m:
/// the leader's disc is widened by this (the last control period's motion and pose noise).
pub const FOLLOW_MARGIN_M: f64 = claimnav_map::robot::FOOTPRINT_MARGIN_M;

/// The wall a leader at `leader` makes for the robot following it, now at `follower`: the
/// leader's disc, widened by [`FOLLOW_MARGIN_M`] but never so far that the follower's present
/// position is already inside it (a follower just granted the area may stand closer; it then
/// may not close in, and never touches). The leader only moves forward, away from the follower
/// (speeds are never negative), so a plan that keeps off where the leader is now keeps off the
/// leader: a stale position is only more cautious.
pub fn leader_wall(follower: Vec2, leader: Vec2) -> Wall {
    widened_disc_wall(follower, leader, FOLLOW_MARGIN_M)
}

/// The disc of the robot at `other`, widened by `margin_m` but never so far that the robot at
/// `me` is already inside it (nor narrower than the disc itself).
fn widened_disc_wall(me: Vec2, other: Vec2, margin_m: f64) -> Wall {
    let r = claimnav_map::robot::RADIUS_M;
    let now = me.distance(other) - r - 0.005;
    disc_wall(other, (r + margin_m).min(now).max(r))
}

/// How much further than touching a robot keeps from one it holds an area with room for
/// several together with, m: the other's disc is widened by this where it can be (the other
/// moves too, and each robot plans around where the other was last measured).
pub const CO_HOLDER_MARGIN_M: f64 = 0.07;

/// The wall robot `other` makes for a robot now at `me` that holds an area with room for
/// several together with it: the other's disc, widened by [`CO_HOLDER_MARGIN_M`] but never so
/// far that `me` is already inside it (as [`leader_wall`]). Unlike a leader, the other may come
/// towards `me`: what keeps two robots that meet head-on apart is that each keeps to the right
/// of its way through such an area (the reference path, `config::KEEP_RIGHT_M`) and plans, every
/// control period, around where the other was last measured.
pub fn co_holder_wall(me: Vec2, other: Vec2) -> Wall {
    widened_disc_wall(me, other, CO_HOLDER_MARGIN_M)
}

/// The wall a stopped robot at `c` makes for others: the octagon around its disc of radius `r`.
pub fn disc_wall(c: Vec2, r: f64) -> Wall {
    let rv = r / (std::f64::consts::PI / 8.0).cos();
    Wall::Polygon(
        (0..8)
            .map(|i| {
                let a = std::f64::consts::PI / 8.0 + i as f64 * std::f64::consts::FRAC_PI_4;
                Vec2::new(c.x + rv * a.cos(), c.y + rv * a.sin())
            })
            .collect(),
    )
}
