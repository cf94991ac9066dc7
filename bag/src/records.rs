//! Length checks on MCAP records before the `mcap` crate parses them.
//!
//! The mcap crate (0.26, through binrw) reserves the whole claimed length of a string before
//! reading it: a record whose topic, schema name or metadata key claims 0xffffffff bytes asks
//! the allocator for 4 GiB, whatever the record's real size (found by the issue-17 fuzzing).
//! So every record read from a file goes through [`check`] first, which walks the record's
//! layout (the MCAP spec's) and refuses any string, byte array, map or array whose length
//! runs past the end of the record. A record that passes holds every byte it claims, so the
//! crate's reservations are bounded by the record's size.

use mcap::records::{op, Record};

/// A cursor over one record body that checks every length against what is left.
struct Body<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl Body<'_> {
    fn left(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// Skips `n` bytes, failing if fewer are left.
    fn skip(&mut self, n: usize, what: &str) -> Result<(), String> {
        if n > self.left() {
            return Err(format!(
                "{what} claims {n} bytes, {} are left in the record",
                self.left()
            ));
        }
        self.pos += n;
        Ok(())
    }

    fn u32(&mut self, what: &str) -> Result<u32, String> {
        let at = self.pos;
        self.skip(4, what)?;
        Ok(u32::from_le_bytes(
            self.buf[at..at + 4].try_into().expect("4 bytes"),
        ))
    }

    fn u64(&mut self, what: &str) -> Result<u64, String> {
        let at = self.pos;
        self.skip(8, what)?;
        Ok(u64::from_le_bytes(
            self.buf[at..at + 8].try_into().expect("8 bytes"),
        ))
    }

    /// A `u32`-length-prefixed string or byte array.
    fn string(&mut self, what: &str) -> Result<(), String> {
        let n = self.u32(what)?;
        self.skip(n as usize, what)
    }

    /// A `u64`-length-prefixed byte array.
    fn bytes64(&mut self, what: &str) -> Result<(), String> {
        let n = self.u64(what)?;
        self.skip(usize::try_from(n).unwrap_or(usize::MAX), what)
    }

    /// A `u32`-byte-length-prefixed map or array; `entry` checks one entry inside it.
    fn group(
        &mut self,
        what: &str,
        mut entry: impl FnMut(&mut Body<'_>) -> Result<(), String>,
    ) -> Result<(), String> {
        let n = self.u32(what)? as usize;
        let start = self.pos;
        self.skip(n, what)?;
        let mut inner = Body {
            buf: &self.buf[start..start + n],
            pos: 0,
        };
        while inner.left() > 0 {
            entry(&mut inner)?;
        }
        Ok(())
    }

    fn string_map(&mut self, what: &str) -> Result<(), String> {
        self.group(what, |b| {
            b.string("a map key")?;
            b.string("a map value")
        })
    }
}

/// Checks that every length inside the body of a record with `opcode` fits in the body
/// (see the module docs); unknown opcodes pass (the crate skips them).
///
/// # Errors
/// What runs past the end, as text.
pub(crate) fn check(opcode: u8, body: &[u8]) -> Result<(), String> {
    let mut b = Body { buf: body, pos: 0 };
    match opcode {
        op::HEADER => {
            b.string("the profile")?;
            b.string("the library")?;
        }
        op::SCHEMA => {
            b.skip(2, "the schema id")?;
            b.string("the schema name")?;
            b.string("the schema encoding")?;
            b.string("the schema data")?;
        }
        op::CHANNEL => {
            b.skip(4, "the channel and schema ids")?;
            b.string("the topic")?;
            b.string("the message encoding")?;
            b.string_map("the channel metadata")?;
        }
        op::CHUNK => {
            b.skip(28, "the chunk header")?;
            b.string("the chunk compression")?;
            b.bytes64("the chunk records")?;
        }
        op::MESSAGE_INDEX => {
            b.skip(2, "the channel id")?;
            b.group("the message index", |e| e.skip(16, "an index entry"))?;
        }
        op::CHUNK_INDEX => {
            b.skip(32, "the chunk index")?;
            b.group("the message index offsets", |e| {
                e.skip(10, "an offset entry")
            })?;
            b.skip(8, "the message index length")?;
            b.string("the chunk compression")?;
            b.skip(16, "the chunk sizes")?;
        }
        op::ATTACHMENT => {
            b.skip(16, "the attachment times")?;
            b.string("the attachment name")?;
            b.string("the media type")?;
            b.bytes64("the attachment data")?;
        }
        op::ATTACHMENT_INDEX => {
            b.skip(40, "the attachment index")?;
            b.string("the attachment name")?;
            b.string("the media type")?;
        }
        op::STATISTICS => {
            b.skip(42, "the statistics")?;
            b.group("the channel message counts", |e| {
                e.skip(10, "a count entry")
            })?;
        }
        op::METADATA => {
            b.string("the metadata name")?;
            b.string_map("the metadata")?;
        }
        op::METADATA_INDEX => {
            b.skip(16, "the metadata index")?;
            b.string("the metadata name")?;
        }
        _ => {}
    }
    Ok(())
}

/// [`check`], then the mcap crate's parser.
///
/// # Errors
/// A length past the end of the record, or what the parser reports, as text.
pub(crate) fn parse(opcode: u8, body: &[u8]) -> Result<Record<'_>, String> {
    check(opcode, body)?;
    mcap::parse_record(opcode, body).map_err(|e| e.to_string())
}

/// Checks every record in `buf[from..to]` (a run of `opcode u8, length u64, body`), as
/// the mcap crate's summary reader will parse them.
///
/// # Errors
/// A record that runs past `to`, or one that fails [`check`].
pub(crate) fn check_all(buf: &[u8], from: usize, to: usize) -> Result<(), String> {
    let to = to.min(buf.len());
    let mut pos = from;
    while pos < to {
        let header = buf
            .get(pos..pos + 9)
            .filter(|_| pos + 9 <= to)
            .ok_or_else(|| format!("a record header at {pos} runs past {to}"))?;
        let len = u64::from_le_bytes(header[1..9].try_into().expect("8 bytes"));
        let end = usize::try_from(len)
            .ok()
            .and_then(|l| (pos + 9).checked_add(l))
            .filter(|&e| e <= to)
            .ok_or_else(|| format!("the record at {pos} claims {len} bytes past {to}"))?;
        check(header[0], &buf[pos + 9..end]).map_err(|e| format!("record at {pos}: {e}"))?;
        pos = end;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn channel(topic_len: u32) -> Vec<u8> {
        let mut b = vec![1, 0, 1, 0];
        b.extend(topic_len.to_le_bytes());
        b.extend(b"/t");
        b.extend(3u32.to_le_bytes());
        b.extend(b"cdr");
        b.extend(0u32.to_le_bytes());
        b
    }

    #[test]
    fn real_records_pass() {
        let body = channel(2);
        check(op::CHANNEL, &body).unwrap();
        assert!(matches!(parse(op::CHANNEL, &body), Ok(Record::Channel(c)) if c.topic == "/t"));
    }

    /// The issue-17 fuzz case, minimised: a channel whose topic claims 0xffffffff bytes made
    /// the mcap crate reserve 4 GiB; it is now refused before the crate sees it.
    #[test]
    fn a_string_claiming_4_gib_is_refused() {
        let body = channel(u32::MAX);
        let err = parse(op::CHANNEL, &body).unwrap_err();
        assert!(err.contains("the topic claims 4294967295 bytes"), "{err}");
        let mut meta = channel(2);
        let n = meta.len();
        meta[n - 4..].copy_from_slice(&0x7fff_ffffu32.to_le_bytes());
        assert!(check(op::CHANNEL, &meta).unwrap_err().contains("metadata"));
        let mut map = channel(2);
        map.truncate(map.len() - 4);
        map.extend(8u32.to_le_bytes());
        map.extend(u32::MAX.to_le_bytes());
        map.extend(b"kkkk");
        assert!(check(op::CHANNEL, &map).unwrap_err().contains("map key"));
    }

    #[test]
    fn runs_of_records_are_checked_to_their_end() {
        let body = channel(2);
        let mut run = vec![op::CHANNEL];
        run.extend((body.len() as u64).to_le_bytes());
        run.extend(&body);
        check_all(&run, 0, run.len()).unwrap();
        assert!(check_all(&run, 0, run.len() - 1).is_err());
        run[1..9].copy_from_slice(&u64::MAX.to_le_bytes());
        assert!(check_all(&run, 0, run.len()).is_err());
    }
}
