//! The 4-byte CDR encapsulation header rosbag2 stores in front of every message body.
//!
//! Bytes 0–1 name the representation (`00 01` little-endian plain CDR, `00 00` big-endian),
//! bytes 2–3 are options (padding counts) we ignore. CDR alignment counts from the byte after
//! this header, so bodies are encoded and decoded as a separate slice.

use super::error::{BagError, Result};
use byteorder::{BigEndian, LittleEndian};
use egtqc_msgs::RosType;

/// Header of a little-endian plain-CDR payload, what rosbag2 and every ROS 2 RMW write.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Byte order of a payload, from its encapsulation header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endianness {
    /// `00 01`: little-endian (what ROS 2 writes).
    Little,
    /// `00 00`: big-endian.
    Big,
}

/// Splits `payload` into its byte order and the CDR body after the header.
///
/// # Errors
/// [`BagError::Encapsulation`] for a payload shorter than 4 bytes or with a representation
/// other than plain CDR (`00 00` / `00 01`).
pub fn split(payload: &[u8]) -> Result<(Endianness, &[u8])> {
    let Some((header, body)) = payload.split_first_chunk::<4>() else {
        return Err(BagError::Encapsulation(format!(
            "{} bytes, shorter than the 4-byte header",
            payload.len()
        )));
    };
    match [header[0], header[1]] {
        [0x00, 0x01] => Ok((Endianness::Little, body)),
        [0x00, 0x00] => Ok((Endianness::Big, body)),
        other => Err(BagError::Encapsulation(format!(
            "representation {:02x} {:02x} is not plain CDR",
            other[0], other[1]
        ))),
    }
}

/// Encodes `msg` as header + little-endian CDR body, appending to `out` (cleared first), so a
/// caller can reuse one buffer.
///
/// # Errors
/// [`BagError::Encode`] when serde rejects the value.
pub fn encode_into<T: RosType>(msg: &T, out: &mut Vec<u8>) -> Result<()> {
    out.clear();
    out.extend_from_slice(&CDR_LE_HEADER);
    // The serializer counts alignment from its own first byte, i.e. after the header.
    cdr_encoding::to_writer::<T, LittleEndian, _>(&mut *out, msg).map_err(|e| BagError::Encode {
        type_name: T::TYPE_NAME.to_string(),
        message: e.to_string(),
    })
}

/// [`encode_into`] into a fresh buffer.
pub fn encode<T: RosType>(msg: &T) -> Result<Vec<u8>> {
    let mut out = Vec::with_capacity(64);
    encode_into(msg, &mut out)?;
    Ok(out)
}

/// Decodes a payload (header + body) of either byte order.
///
/// # Errors
/// [`BagError::Encapsulation`] for a bad header, [`BagError::Decode`] for a body that does not
/// match `T`.
pub fn decode<T: RosType>(payload: &[u8]) -> Result<T> {
    let (order, body) = split(payload)?;
    let result = match order {
        Endianness::Little => cdr_encoding::from_bytes::<T, LittleEndian>(body),
        Endianness::Big => cdr_encoding::from_bytes::<T, BigEndian>(body),
    };
    result
        .map(|(value, _)| value)
        .map_err(|e| BagError::Decode {
            type_name: T::TYPE_NAME.to_string(),
            message: e.to_string(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_msgs::{Header, JointState, Time};

    #[test]
    fn header_then_body_aligned_after_it() {
        let msg = JointState {
            header: Header::new(Time { sec: 3, nanosec: 4 }, "f"),
            name: vec!["j".into()],
            position: vec![1.5],
            ..Default::default()
        };
        let bytes = encode(&msg).unwrap();
        assert_eq!(bytes[..4], CDR_LE_HEADER);
        // sec, nanosec, frame_id "f\0" (len 2) then name count: body offset 8+4+2 = 14 → pad to 16.
        assert_eq!(&bytes[4..8], &3i32.to_le_bytes());
        assert_eq!(&bytes[12..16], &2u32.to_le_bytes());
        assert_eq!(&bytes[16..18], b"f\0");
        assert_eq!(&bytes[20..24], &1u32.to_le_bytes());
        assert_eq!(decode::<JointState>(&bytes).unwrap(), msg);
    }

    #[test]
    fn big_endian_payloads_decode() {
        let msg = Time { sec: 7, nanosec: 9 };
        let mut be = vec![0, 0, 0, 0];
        be.extend(cdr_encoding::to_vec::<Time, BigEndian>(&msg).unwrap());
        assert_eq!(decode::<Time>(&be).unwrap(), msg);
    }

    #[test]
    fn bad_headers_are_typed_errors() {
        assert!(matches!(split(&[0, 1]), Err(BagError::Encapsulation(_))));
        assert!(matches!(
            decode::<Time>(&[0, 7, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8]),
            Err(BagError::Encapsulation(_))
        ));
        assert!(matches!(
            decode::<Time>(&[0, 1, 0, 0, 1]),
            Err(BagError::Decode { .. })
        ));
    }
}
