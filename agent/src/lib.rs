//! claimnav-agent — one robot's controller: the MPC of the paper's "MPC Formulation" (Table I),
//! solved by sequential convex programming on Clarabel ([`mpc`]), configured from the robot's
//! claims ([`config`]).
//!
//! Pure: no I/O, no clock (solve times are measured by the solver). Depends on `claimnav-map`
//! only; must never depend on `coordinator` or `sim` — a robot learns its claims only through
//! messages and its pose only through its sensors.

pub mod config;
pub mod mpc;

pub use config::{ControllerConfig, Holding, configure};
pub use mpc::{
    GroupMpc, Mpc, MpcError, MpcInput, MpcOutput, MpcParams, MpcStatus, StepDetail, Wall,
    co_holder_wall, disc_wall, leader_wall,
};
