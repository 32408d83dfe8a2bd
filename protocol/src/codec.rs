//! The codec: serde + postcard, in one place. A payload that does not decode is an error naming
//! the message type, never a panic.

use serde::Serialize;
use serde::de::DeserializeOwned;

/// A payload that could not be decoded.
#[derive(Debug, thiserror::Error)]
#[error("malformed {what} payload ({len} bytes): {source}")]
pub struct DecodeError {
    pub what: &'static str,
    pub len: usize,
    #[source]
    pub source: postcard::Error,
}

/// Encodes a message.
pub fn encode<T: Serialize>(msg: &T) -> Vec<u8> {
    // postcard fails only on types serde cannot describe (none of ours) or a full buffer (a
    // Vec grows): an empty payload would then be rejected by every decoder.
    postcard::to_allocvec(msg).unwrap_or_default()
}

/// Decodes a message of type `T`; trailing bytes are an error.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    let err = |source| DecodeError {
        what: std::any::type_name::<T>()
            .rsplit("::")
            .next()
            .unwrap_or("message"),
        len: bytes.len(),
        source,
    };
    let (msg, rest) = postcard::take_from_bytes::<T>(bytes).map_err(err)?;
    if rest.is_empty() {
        Ok(msg)
    } else {
        Err(err(postcard::Error::DeserializeBadEncoding))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::msg::{Grant, Pose};

    #[test]
    fn round_trip_and_malformed_input() {
        let g = Grant {
            epoch: crate::msg::Epoch {
                run: u128::MAX - 3,
                restart: 2,
            },
            seq: 17,
            step: 40,
            robot: 2,
            k: 1,
            held_to: 4,
            progress_seen: 9,
            leader: Some(crate::msg::Leader {
                robot: 1,
                heard: Some((39, [2.5, -1.0])),
            }),
            co_holders: vec![crate::msg::Leader {
                robot: 3,
                heard: None,
            }],
            route_version: 2,
            decision: 1,
        };
        assert_eq!(decode::<Grant>(&encode(&g)).unwrap(), g);
        let bytes = encode(&g);
        let e = decode::<Grant>(&bytes[..bytes.len() - 1]).unwrap_err();
        assert!(e.to_string().contains("malformed Grant"), "{e}");
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(decode::<Grant>(&longer).is_err(), "trailing bytes");
        assert!(decode::<Pose>(&[0xff; 3]).is_err());
    }
}
