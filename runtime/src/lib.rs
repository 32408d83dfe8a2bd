//! claimnav-runtime — the process shells: the coordinator, one agent per robot and the sim, each
//! a thin loop that moves [`claimnav_protocol`] messages over Zenoh around its pure core
//! (`claimnav-coordinator`, `claimnav-agent`, `claimnav-sim`). Each shell uses only its own core.
//!
//! A run is lockstep on the sim clock: at each control step the sim publishes every robot's
//! pose; each agent reports its progress (the area it is in, whether it has arrived) to the
//! coordinator; the coordinator applies the step's crossings in robot order, runs the claim
//! update and answers every robot with a grant (at wall-clock pace it answers each report as
//! it comes instead); each agent configures its MPC from its grant,
//! solves and sends its command; the sim integrates one control period. Every message is
//! resent until it is answered (a lost pose, progress or grant delays the step, never breaks
//! it), and stale or duplicated messages are recognised by their step and sequence numbers.

pub mod agent;
pub mod certs;
pub mod coordinator;
pub mod error;
pub mod faults;
pub mod hostile;
pub mod impostor;
pub mod launch;
pub mod lifelong;
pub mod monitor;
pub mod recorder;
pub mod ros;
pub mod sim;
pub mod task_client;
#[cfg(test)]
mod test_maps;
pub mod transport;

pub use error::{Error, Result};
pub use transport::Transport;
