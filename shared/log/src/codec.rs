//! The one place that knows the wire/log codec (bincode 2, serde mode, standard config).
//! Swap the codec here and nothing else changes.

use serde::Serialize;
use serde::de::DeserializeOwned;

/// Encoding or decoding failed.
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    /// Could not encode.
    #[error("encode: {0}")]
    Encode(#[from] bincode::error::EncodeError),
    /// Could not decode.
    #[error("decode: {0}")]
    Decode(#[from] bincode::error::DecodeError),
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_little_endian().with_fixed_int_encoding()
}

/// Encodes `value`, appending to `out`; returns the bytes written.
pub fn encode_into<T: Serialize>(value: &T, out: &mut Vec<u8>) -> Result<usize, CodecError> {
    let before = out.len();
    bincode::serde::encode_into_std_write(value, out, config())?;
    Ok(out.len() - before)
}

/// Decodes one value from the front of `bytes`; returns it and the bytes consumed.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<(T, usize), CodecError> {
    Ok(bincode::serde::decode_from_slice(bytes, config())?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        let v = (42u64, vec![1.5f64, -0.0, f64::MIN_POSITIVE], "f1".to_string());
        let mut buf = Vec::new();
        let n = encode_into(&v, &mut buf).unwrap();
        let (back, used): ((u64, Vec<f64>, String), usize) = decode(&buf).unwrap();
        assert_eq!(n, used);
        assert_eq!(back.1[1].to_bits(), (-0.0f64).to_bits());
        assert_eq!(back, v);
        assert!(decode::<(u64, Vec<f64>, String)>(&buf[..n - 1]).is_err());
    }
}
