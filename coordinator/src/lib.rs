//! claimnav-coordinator — the discrete core: conflict sets, coordinating groups, the claim policy
//! (paper Algorithm 1, with the departures documented in [`policy`]), the feasibility check and
//! the discrete verifier.
//!
//! Pure and deterministic: no I/O, no async, no clocks except the verifier's elapsed-time figure.
//! Depends on `claimnav-map` only; must never depend on `agent`, `sim` or a process shell. The
//! coordinator *process* (Zenoh) is a thin shell around [`policy::update`].

pub mod asking;
pub mod feasibility;
pub mod fleet;
pub mod instance;
pub mod lifelong;
pub mod policy;
pub mod verify;

pub use feasibility::{Feasibility, schedule_exists};
pub use instance::{Instance, Rejection};
pub use policy::{
    Blocked, ClaimParams, Claims, Ctx, PolicyVariant, RestoreError, SafetyViolation, UpdateReport,
    nudge, update,
};
