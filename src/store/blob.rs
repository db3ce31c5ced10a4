//! Compact sample storage: a channel is a BLOB of little-endian IEEE-754 f64, 8 bytes per
//! sample. Exact (no decimal round trip) and byte-comparable, so a re-upload can be checked
//! against the stored cycle without decoding.

/// Encodes samples as little-endian f64 bytes.
pub fn encode_f64s(values: &[f64]) -> Vec<u8> {
    let mut out = Vec::with_capacity(values.len() * 8);
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Decodes little-endian f64 bytes; `None` if the length is not a multiple of 8.
pub fn decode_f64s(bytes: &[u8]) -> Option<Vec<f64>> {
    if !bytes.len().is_multiple_of(8) {
        return None;
    }
    Some(
        bytes
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_exactly() {
        let v = [0.0, -0.0, 1.5, f64::MIN_POSITIVE, 1e300, -7.3227];
        let b = encode_f64s(&v);
        assert_eq!(b.len(), 48);
        let back = decode_f64s(&b).unwrap();
        assert_eq!(
            back.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            v.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
        assert!(decode_f64s(&b[..7]).is_none());
    }
}
