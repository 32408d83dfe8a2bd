//! The robot every part of claimnav assumes, in one place: its body (paper Table I: `r_v`,
//! `r_soft`) and the rule that says it is at its goal. The simulator's base, the MPC, the
//! crossing rule, the coordinator's footprint of a silent robot, the safety monitor and both
//! runners read these; none writes its own.

use crate::Vec2;

/// The robot's disc radius `r_v` (a hard constraint of the MPC), m.
pub const RADIUS_M: f64 = 0.15;

/// The enlarged radius `r_soft` the MPC keeps from walls where it can (a soft constraint), m.
pub const SOFT_RADIUS_M: f64 = 0.19;

/// How far short of an inactive exit (a virtual wall) the robot's path ends: the soft radius
/// plus 5 cm, so that a robot waiting for a grant stops clear of the interface, m.
pub const PATH_CLEARANCE_M: f64 = SOFT_RADIUS_M + 0.05;

/// Where a robot whose agent cannot say is taken to be: every area its disc, enlarged by this
/// margin for pose noise and the last period's motion, touches, m.
pub const FOOTPRINT_MARGIN_M: f64 = 0.05;

/// A robot is at its goal once it is this close to the goal point…
pub const ARRIVAL_DISTANCE_M: f64 = 0.15;

/// …and slower than this, m/s.
pub const ARRIVAL_SPEED_MPS: f64 = 0.05;

/// Whether a robot at `position` moving at `speed_mps` has arrived at `goal`.
pub fn at_goal(position: Vec2, speed_mps: f64, goal: Vec2) -> bool {
    position.distance(goal) < ARRIVAL_DISTANCE_M && speed_mps.abs() < ARRIVAL_SPEED_MPS
}
