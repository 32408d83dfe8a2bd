//! claimnav's runner: the cores composed in one process. It owns the in-process closed loop
//! ([`closed_loop`]: the coordinator core, one agent core per robot and the simulator in
//! lockstep on the sim clock; methods `claim`, `never`, `joint`), the paper's benchmark
//! ([`bench`]), the result type every run reports through, in process or over processes
//! ([`result`]), and pictures of runs ([`draw`]).
//!
//! It stands on `map`, `coordinator`, `agent` and `sim`, and must not depend on `protocol`,
//! `runtime` or any I/O beyond what the caller hands it: no files, no network, no clock but
//! the sim's (solve *times* are measured, trajectories are not affected by them).

pub mod bench;
pub mod closed_loop;
pub mod draw;
pub mod lifelong;
pub mod result;
pub mod waits;

pub use closed_loop::{RunConfig, RunError, run, run_instance};
pub use result::{Method, RunResult, Stats};
