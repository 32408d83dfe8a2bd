//! The process shells' one error type: what stopped a process, naming the failing input or
//! the peer that did not answer. A message that fails to decode or validate is not an error
//! (it is dropped and counted); an error ends the process.

use std::time::Duration;

/// Why a process (or the launcher) stopped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Zenoh refused an operation (opening the session, declaring, putting, querying).
    #[error("zenoh: {what}: {reason}")]
    Zenoh { what: String, reason: String },
    /// A peer did not answer in time.
    #[error("{what} within {after:?}{hint}")]
    Timeout {
        what: String,
        after: Duration,
        /// What to check (a missing link, a wrong fleet name), with its leading separator.
        hint: String,
    },
    /// A peer said something that cannot be acted on (another protocol version, a task that
    /// does not fit the map, holdings that overlap).
    #[error("{0}")]
    Protocol(String),
    /// A fleet name that cannot be part of a key.
    #[error(transparent)]
    Fleet(#[from] claimnav_protocol::keys::BadFleet),
    #[error(transparent)]
    Map(#[from] claimnav_map::MapError),
    #[error(transparent)]
    Draw(#[from] claimnav_coordinator::instance::DrawError),
    #[error(transparent)]
    Mpc(#[from] claimnav_agent::MpcError),
    #[error(transparent)]
    Sim(#[from] claimnav_sim::SimError),
    #[error("{what}: {source}")]
    Decode {
        what: String,
        #[source]
        source: claimnav_protocol::codec::DecodeError,
    },
    #[error("{what}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
    /// A command-line value the launcher cannot use (a malformed process fault).
    #[error("{0}")]
    Argument(String),
    /// The launcher could not carry a run through (a process failed, the run hung, the
    /// safety monitor did not start).
    #[error("{0}")]
    Run(String),
}

impl Error {
    /// A Zenoh failure while doing `what`.
    pub fn zenoh(what: impl std::fmt::Display, reason: impl std::fmt::Display) -> Self {
        Self::Zenoh {
            what: what.to_string(),
            reason: reason.to_string(),
        }
    }

    /// An I/O failure while doing `what`.
    pub fn io(what: impl std::fmt::Display) -> impl FnOnce(std::io::Error) -> Self {
        let what = what.to_string();
        move |source| Self::Io { what, source }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
