//! The linear recovery scan: reads a damaged MCAP (no footer, torn tail, flipped bytes) record
//! by record, keeps every chunk whose CRC and compression check out, and tallies the rest.
//!
//! MCAP records are `opcode u8, length u64 LE, body`; a broken length desynchronises the scan,
//! so it then looks byte by byte for the next position that parses as an intact chunk (its
//! CRC makes a false match practically impossible) and reports the bytes it skipped.

use super::error::BagWarning;
use mcap::read::ChunkReader;
use mcap::records::{op, Record};
use std::collections::{BTreeSet, HashMap};

pub(crate) const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// A message copied out of a chunk, before its channel is resolved.
#[derive(Debug, Clone)]
pub(crate) struct RawMessage {
    pub channel: u16,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: Vec<u8>,
}

#[derive(Debug, Clone)]
pub(crate) struct RawSchema {
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

#[derive(Debug, Clone)]
pub(crate) struct RawChannel {
    pub schema: u16,
    pub topic: String,
    pub message_encoding: String,
    pub metadata: std::collections::BTreeMap<String, String>,
}

/// What the scan recovered, and what it could not.
#[derive(Debug, Default)]
pub(crate) struct Scan {
    pub schemas: HashMap<u16, RawSchema>,
    pub channels: HashMap<u16, RawChannel>,
    pub messages: Vec<RawMessage>,
    pub compression: BTreeSet<String>,
    pub chunks_read: u64,
    pub chunks_lost: u64,
    pub records_lost: u64,
    pub bytes_skipped: u64,
    pub warnings: Vec<BagWarning>,
}

/// Records of one chunk, or why it is unreadable.
type ChunkRecords = (
    Vec<RawMessage>,
    Vec<(u16, RawSchema)>,
    Vec<(u16, RawChannel)>,
);

fn read_chunk(body: &[u8]) -> Result<(String, ChunkRecords), String> {
    let (header, data) = match mcap::parse_record(op::CHUNK, body) {
        Ok(Record::Chunk { header, data }) => (header, data),
        Ok(_) => return Err("not a chunk".into()),
        Err(e) => return Err(e.to_string()),
    };
    let compression = header.compression.clone();
    let reader = ChunkReader::new(header, &data).map_err(|e| e.to_string())?;
    let mut out: ChunkRecords = Default::default();
    for record in reader {
        match record.map_err(|e| e.to_string())? {
            Record::Message { header, data } => out.0.push(RawMessage {
                channel: header.channel_id,
                sequence: header.sequence,
                log_time: header.log_time,
                publish_time: header.publish_time,
                data: data.into_owned(),
            }),
            Record::Schema { header, data } => out.1.push((
                header.id,
                RawSchema {
                    name: header.name,
                    encoding: header.encoding,
                    data: data.into_owned(),
                },
            )),
            Record::Channel(c) => out.2.push((
                c.id,
                RawChannel {
                    schema: c.schema_id,
                    topic: c.topic,
                    message_encoding: c.message_encoding,
                    metadata: c.metadata,
                },
            )),
            _ => {}
        }
    }
    Ok((compression, out))
}

/// `(opcode, body range)` of the record at `pos`, if its length fits in `buf`.
fn record_at(buf: &[u8], pos: usize) -> Option<(u8, std::ops::Range<usize>)> {
    let header = buf.get(pos..pos.checked_add(9)?)?;
    let opcode = header[0];
    let len = u64::from_le_bytes(header[1..9].try_into().ok()?);
    let start = pos + 9;
    let end = start.checked_add(usize::try_from(len).ok()?)?;
    (end <= buf.len()).then_some((opcode, start..end))
}

/// The next position after `from` holding an intact chunk.
fn resync(buf: &[u8], from: usize) -> Option<usize> {
    (from..buf.len().saturating_sub(9)).find(|&p| {
        buf[p] == op::CHUNK
            && record_at(buf, p).is_some_and(|(_, body)| read_chunk(&buf[body]).is_ok())
    })
}

/// Scans `buf` (a whole file starting with the MCAP magic) to its data end or footer.
pub(crate) fn scan(buf: &[u8]) -> Scan {
    let mut s = Scan::default();
    let mut pos = MAGIC.len();
    // Index into `warnings` of the last lost chunk, whose message indexes follow it.
    let mut lost_chunk: Option<usize> = None;
    while pos < buf.len() {
        // Only the spec's opcodes count: junk after a damaged length rarely starts with one.
        let Some((opcode, body)) =
            record_at(buf, pos).filter(|(o, _)| (op::HEADER..=op::DATA_END).contains(o))
        else {
            let (next, reason) = match resync(buf, pos + 1) {
                Some(next) => (next, "unparsable record"),
                None => (
                    buf.len(),
                    "incomplete or unparsable record up to the end of the file",
                ),
            };
            let length = (next - pos) as u64;
            s.bytes_skipped += length;
            s.warnings.push(BagWarning::BytesSkipped {
                offset: pos as u64,
                length,
                reason: reason.into(),
            });
            lost_chunk = None;
            pos = next;
            continue;
        };
        let next = body.end;
        let body = &buf[body];
        match opcode {
            op::CHUNK => match read_chunk(body) {
                Ok((compression, (messages, schemas, channels))) => {
                    s.chunks_read += 1;
                    s.compression.insert(compression);
                    s.schemas.extend(schemas);
                    s.channels.extend(channels);
                    s.messages.extend(messages);
                    lost_chunk = None;
                }
                Err(reason) => {
                    s.chunks_lost += 1;
                    lost_chunk = Some(s.warnings.len());
                    s.warnings.push(BagWarning::ChunkLost {
                        offset: pos as u64,
                        messages: None,
                        reason,
                    });
                }
            },
            op::MESSAGE_INDEX => {
                if let (Some(i), Ok(Record::MessageIndex(index))) =
                    (lost_chunk, mcap::parse_record(opcode, body))
                {
                    let n = index.records.len() as u64;
                    s.records_lost += n;
                    if let Some(BagWarning::ChunkLost { messages, .. }) = s.warnings.get_mut(i) {
                        *messages = Some(messages.unwrap_or(0) + n);
                    }
                }
            }
            op::SCHEMA | op::CHANNEL | op::MESSAGE => match mcap::parse_record(opcode, body) {
                Ok(Record::Schema { header, data }) => {
                    s.schemas.insert(
                        header.id,
                        RawSchema {
                            name: header.name,
                            encoding: header.encoding,
                            data: data.into_owned(),
                        },
                    );
                }
                Ok(Record::Channel(c)) => {
                    s.channels.insert(
                        c.id,
                        RawChannel {
                            schema: c.schema_id,
                            topic: c.topic,
                            message_encoding: c.message_encoding,
                            metadata: c.metadata,
                        },
                    );
                }
                Ok(Record::Message { header, data }) => s.messages.push(RawMessage {
                    channel: header.channel_id,
                    sequence: header.sequence,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data: data.into_owned(),
                }),
                _ => s.records_lost += 1,
            },
            // Past the data end lies the summary, whose repeated schemas and channels are
            // read above; only the footer ends the scan.
            op::FOOTER => break,
            _ => {}
        }
        if opcode != op::MESSAGE_INDEX && opcode != op::CHUNK {
            lost_chunk = None;
        }
        pos = next;
    }
    // Messages whose channel definition was in a lost chunk cannot be interpreted.
    let before = s.messages.len();
    let channels = &s.channels;
    s.messages.retain(|m| channels.contains_key(&m.channel));
    s.records_lost += (before - s.messages.len()) as u64;
    s.warnings.push(BagWarning::Recovered {
        chunks_read: s.chunks_read,
        chunks_lost: s.chunks_lost,
        records_lost: s.records_lost,
        bytes_skipped: s.bytes_skipped,
    });
    s
}
