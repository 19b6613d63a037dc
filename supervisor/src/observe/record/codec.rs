//! The one place that names the serialisation library (bincode 2, serde mode), so it can
//! be swapped without touching the rest of the recording code.
//!
//! Used for the small structured records of a recording: the file header, each tick's
//! counters, events and the end record. The robots' truth is laid out by hand in
//! [`super::format`] (columns, deltas), not through this codec.

use serde::de::DeserializeOwned;
use serde::Serialize;

/// The most bytes one decode may claim (strings and sequences inside a record). Every
/// record of a recording is far smaller; a corrupt length is refused before allocating.
const LIMIT: usize = 4 << 20;

fn config() -> impl bincode::config::Config {
    bincode::config::standard()
        .with_little_endian()
        .with_variable_int_encoding()
        .with_limit::<LIMIT>()
}

/// A value that could not be encoded or decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct CodecError(pub String);

/// Appends the encoding of `v` to `out`.
pub fn encode<T: Serialize>(v: &T, out: &mut Vec<u8>) -> Result<(), CodecError> {
    bincode::serde::encode_into_std_write(v, out, config())
        .map(|_| ())
        .map_err(|e| CodecError(format!("encoding: {e}")))
}

/// Decodes a value that must fill `bytes` exactly.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, CodecError> {
    let (v, used) = bincode::serde::decode_from_slice(bytes, config())
        .map_err(|e| CodecError(format!("decoding: {e}")))?;
    if used != bytes.len() {
        return Err(CodecError(format!(
            "decoding: {} trailing bytes after the record",
            bytes.len() - used
        )));
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, serde::Serialize, serde::Deserialize)]
    struct R {
        a: u64,
        s: String,
        v: Vec<u32>,
        o: Option<f64>,
    }

    #[test]
    fn round_trip_and_refusals() {
        let r = R {
            a: 1 << 40,
            s: "hé".into(),
            v: vec![1, 2, 3],
            o: Some(-0.5),
        };
        let mut b = vec![];
        encode(&r, &mut b).unwrap();
        assert_eq!(decode::<R>(&b).unwrap(), r);
        let mut longer = b.clone();
        longer.push(0);
        assert!(decode::<R>(&longer).is_err(), "trailing bytes");
        assert!(decode::<R>(&b[..b.len() - 1]).is_err(), "short");
        // A huge claimed string length is refused, not allocated.
        let huge = [0u8, 0xfd, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x7f];
        assert!(decode::<R>(&huge).is_err());
    }
}
