//! claimnav-protocol — the wire contract between claimnav's processes: every message type
//! ([`msg`]), every Zenoh key expression ([`keys`]) and the codec ([`codec`], postcard).
//!
//! Pure: no I/O, no transport. The process shells in `claimnav-runtime` put these bytes on
//! Zenoh; nothing else builds a key or encodes a message.
//!
//! The claim protocol keeps SPEC's safety rule across the network: a robot drives only into
//! areas of a [`msg::Grant`] it has received (grants are never revoked, and each carries the
//! coordinator's epoch (the run's random id and the coordinator's restart count) and a sequence number, so a stale or duplicated one is recognised and
//! ignored); an area becomes free only when its holder reports, in a [`msg::Progress`], that
//! it has left it.

pub mod acl;
pub mod codec;
pub mod keys;
pub mod msg;
pub mod ros;
pub mod task_api;

/// Bumped on any incompatible change of a message or a key; sent in [`msg::Hello`].
pub const PROTOCOL_VERSION: u16 = 9;
