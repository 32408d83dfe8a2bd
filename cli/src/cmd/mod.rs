//! One module per subcommand: each turns its checked arguments into a call into a library
//! crate and prints the result.

pub mod bench;
pub mod certs;
pub mod lifelong;
pub mod map;
pub mod process;
pub mod sim;
pub mod task;
pub mod verify;
