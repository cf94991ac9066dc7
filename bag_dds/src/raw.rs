//! Raw CDR samples: the bytes of a DDS sample exactly as they travel, without a Rust type.
//!
//! A bag recorder must store messages of types it has never seen, and a player must send
//! them back verbatim. ros2-client's `Subscription`/`Publisher` always run samples through
//! serde's CDR (de)serializer, which needs the type, so both sides here sit one level lower,
//! on RustDDS's `no_key` reader/writer with adapters that copy bytes instead of decoding.
//!
//! RustDDS splits a sample's serialized payload into its representation identifier (the
//! first two bytes of the 4-byte encapsulation header) and the body after the header. A bag
//! (rosbag2, MCAP `cdr` encoding) stores the header *and* the body, so [`RawCdr`] keeps both
//! halves and joins them in [`RawCdr::to_payload`]. The two option bytes of the header are
//! not passed through by RustDDS; they are written as zero, which is what ROS 2 readers
//! expect (they only carry optional padding hints).

use std::convert::Infallible;

use rustdds::bytes::Bytes;
use rustdds::no_key::{Decode, DefaultDecoder, DeserializerAdapter, SerializerAdapter};
use rustdds::RepresentationIdentifier;

/// Encapsulation header length (representation identifier + options).
pub const HEADER_LEN: usize = 4;

/// The encodings the recorder accepts: classic CDR and XCDR2 (plain and delimited), either
/// byte order. Parameter-list encodings are DDS-internal (discovery) and not ROS payloads.
const RECORDABLE: [RepresentationIdentifier; 6] = [
    RepresentationIdentifier::CDR_LE,
    RepresentationIdentifier::CDR_BE,
    RepresentationIdentifier::XCDR2_LE,
    RepresentationIdentifier::XCDR2_BE,
    RepresentationIdentifier::D_CDR2_LE,
    RepresentationIdentifier::D_CDR2_BE,
];

/// One sample: its representation identifier and its CDR body (after the header).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawCdr {
    /// The representation identifier, the first two header bytes (e.g. `[0, 1]` for CDR_LE).
    pub encoding: [u8; 2],
    /// The serialized message after the 4-byte encapsulation header.
    pub body: Bytes,
}

/// Why a stored payload cannot be sent as a sample.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RawError {
    /// The payload cannot even hold the encapsulation header; holds its length in bytes.
    #[error("payload of {0} bytes is shorter than the 4-byte CDR encapsulation header")]
    TooShort(usize),
}

impl RawCdr {
    /// Splits a bag payload (encapsulation header + body) into identifier and body.
    ///
    /// # Errors
    /// [`RawError::TooShort`] for fewer than 4 bytes.
    pub fn from_payload(payload: &[u8]) -> Result<Self, RawError> {
        if payload.len() < HEADER_LEN {
            return Err(RawError::TooShort(payload.len()));
        }
        Ok(Self {
            encoding: [payload[0], payload[1]],
            body: Bytes::copy_from_slice(&payload[HEADER_LEN..]),
        })
    }

    /// The payload as rosbag2 stores it: header (options zero) followed by the body.
    pub fn to_payload(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_LEN + self.body.len());
        out.extend_from_slice(&self.encoding);
        out.extend_from_slice(&[0, 0]);
        out.extend_from_slice(&self.body);
        out
    }

    /// Whether the body is little-endian classic CDR (what [`RawLeWriterAdapter`] sends).
    pub fn is_cdr_le(&self) -> bool {
        self.encoding == RepresentationIdentifier::CDR_LE.to_bytes()
    }

    /// Whether the body is big-endian classic CDR (what [`RawBeWriterAdapter`] sends).
    pub fn is_cdr_be(&self) -> bool {
        self.encoding == RepresentationIdentifier::CDR_BE.to_bytes()
    }
}

/// Reader adapter: keeps the bytes instead of deserializing them.
pub struct RawReaderAdapter;

/// The (trivial) decoder of [`RawReaderAdapter`]: copies the body, remembers the encoding.
#[derive(Clone, Copy)]
pub struct RawDecoder;

impl DeserializerAdapter<RawCdr> for RawReaderAdapter {
    type Error = Infallible;
    type Decoded = RawCdr;

    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &RECORDABLE
    }

    fn transform_decoded(decoded: RawCdr) -> RawCdr {
        decoded
    }
}

impl DefaultDecoder<RawCdr> for RawReaderAdapter {
    type Decoder = RawDecoder;
    const DECODER: RawDecoder = RawDecoder;
}

impl<'de> Decode<'de, RawCdr> for RawDecoder {
    type Error = Infallible;

    fn decode_bytes(
        self,
        input_bytes: &'de [u8],
        encoding: RepresentationIdentifier,
    ) -> Result<RawCdr, Infallible> {
        Ok(RawCdr {
            encoding: encoding.to_bytes(),
            body: Bytes::copy_from_slice(input_bytes),
        })
    }
}

/// Writer adapter for little-endian CDR bodies: RustDDS writes the header (its
/// representation identifier is fixed per writer type, hence one adapter per byte order).
pub struct RawLeWriterAdapter;

/// As [`RawLeWriterAdapter`], big-endian.
pub struct RawBeWriterAdapter;

impl SerializerAdapter<RawCdr> for RawLeWriterAdapter {
    type Error = Infallible;

    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }

    fn to_bytes(value: &RawCdr) -> Result<Bytes, Infallible> {
        Ok(value.body.clone())
    }
}

impl SerializerAdapter<RawCdr> for RawBeWriterAdapter {
    type Error = Infallible;

    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_BE
    }

    fn to_bytes(value: &RawCdr) -> Result<Bytes, Infallible> {
        Ok(value.body.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn payload_round_trips_through_header_and_body() {
        let payload = [0u8, 1, 0, 0, 7, 0, 0, 0, 1, 2, 3];
        let raw = RawCdr::from_payload(&payload).unwrap();
        assert!(raw.is_cdr_le());
        assert!(!raw.is_cdr_be());
        assert_eq!(&raw.body[..], &payload[4..]);
        assert_eq!(raw.to_payload(), payload);
        assert_eq!(RawCdr::from_payload(&[0, 1]), Err(RawError::TooShort(2)));
    }

    #[test]
    fn decoder_keeps_encoding_and_bytes() {
        let raw = RawDecoder
            .decode_bytes(&[9, 8, 7], RepresentationIdentifier::CDR_BE)
            .unwrap();
        assert!(raw.is_cdr_be());
        assert_eq!(raw.to_payload(), vec![0, 0, 0, 0, 9, 8, 7]);
        let sent = RawBeWriterAdapter::to_bytes(&raw).unwrap();
        assert_eq!(&sent[..], &[9, 8, 7]);
    }
}
