//! The linear recovery scan: reads a damaged MCAP (no footer, torn tail, flipped bytes) record
//! by record, keeps every chunk whose CRC and compression check out, and tallies the rest.
//!
//! MCAP records are `opcode u8, length u64 LE, body`; a broken length desynchronises the scan,
//! so it then looks byte by byte for the next position that parses as an intact chunk (its
//! CRC makes a false match practically impossible) and reports the bytes it skipped.
//!
//! The scan copies no message out: it checks each chunk, notes where it lies and what it
//! holds ([`ScannedUnit`]), and [`super::BagReader::messages`] decodes the chunks again, one
//! at a time, while iterating. Memory stays bounded by one chunk whatever the file's size.

use super::error::BagWarning;
use super::records;
use mcap::records::{op, Record};
use std::borrow::Cow;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::io::Read;
use std::ops::Range;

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
    pub metadata: BTreeMap<String, String>,
}

/// How many messages of one channel a unit holds, and their log-time range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct ChannelSpan {
    pub count: u64,
    pub start: u64,
    pub end: u64,
}

impl ChannelSpan {
    fn new(log_time: u64) -> Self {
        Self {
            count: 1,
            start: log_time,
            end: log_time,
        }
    }

    fn add(&mut self, log_time: u64) {
        self.count += 1;
        self.start = self.start.min(log_time);
        self.end = self.end.max(log_time);
    }
}

/// An intact chunk, or a message record outside any chunk, as the scan found it.
#[derive(Debug, Clone)]
pub(crate) struct ScannedUnit {
    /// File offset of the record (its opcode).
    pub offset: usize,
    /// The record's body in the file.
    pub body: Range<usize>,
    /// A chunk (`true`) or a lone message record.
    pub chunk: bool,
    /// Its messages by channel (only channels the file defines, once the scan is done).
    pub channels: BTreeMap<u16, ChannelSpan>,
}

/// What the scan recovered, and what it could not.
#[derive(Debug, Default)]
pub(crate) struct Scan {
    pub schemas: HashMap<u16, RawSchema>,
    pub channels: HashMap<u16, RawChannel>,
    /// Every unit with messages of a known channel, in file order.
    pub units: Vec<ScannedUnit>,
    pub compression: BTreeSet<String>,
    pub chunks_read: u64,
    pub chunks_lost: u64,
    pub records_lost: u64,
    pub bytes_skipped: u64,
    pub warnings: Vec<BagWarning>,
}

/// Decompresses the chunk whose record body is `body`, checking its CRC, and hands each
/// record inside to `visit`; returns the chunk's compression. An error means the chunk is
/// unusable as a whole: records `visit` saw before it may be damaged too.
///
/// The chunk is unpacked here rather than by the mcap crate's chunk reader, which reserves
/// the header's `uncompressed_size` and each inner record's claimed length up front (a few
/// bytes could ask for gigabytes): the output grows only as the decompressor produces it,
/// up to the declared size, and every inner record is length-checked before it is parsed.
pub(crate) fn walk_chunk(body: &[u8], mut visit: impl FnMut(Record<'_>)) -> Result<String, String> {
    let (header, data) = match records::parse(op::CHUNK, body)? {
        Record::Chunk { header, data } => (header, data),
        _ => return Err("not a chunk".into()),
    };
    let records = decompress(&header, &data)?;
    let crc = header.uncompressed_crc;
    if crc != 0 && crc32fast::hash(&records) != crc {
        return Err(format!(
            "chunk CRC mismatch: the header says {crc:08x}, the records hash to {:08x}",
            crc32fast::hash(&records)
        ));
    }
    let mut pos = 0;
    while pos < records.len() {
        let (opcode, range) = record_at(&records, pos)
            .ok_or_else(|| format!("a record at {pos} of the chunk runs past its end"))?;
        pos = range.end;
        visit(records::parse(opcode, &records[range])?);
    }
    Ok(header.compression)
}

/// The records of a chunk: its data itself when uncompressed, else decompressed with the
/// output bounded by what the decompressor really produces (at most the declared size).
fn decompress<'a>(
    header: &mcap::records::ChunkHeader,
    data: &'a [u8],
) -> Result<Cow<'a, [u8]>, String> {
    let declared = header.uncompressed_size;
    let out = match header.compression.as_str() {
        "" => Cow::Borrowed(data),
        "zstd" => Cow::Owned(read_bounded(
            zstd::stream::read::Decoder::with_buffer(data).map_err(|e| e.to_string())?,
            declared,
        )?),
        "lz4" => Cow::Owned(read_bounded(
            lz4::Decoder::new(data).map_err(|e| e.to_string())?,
            declared,
        )?),
        other => return Err(format!("unsupported chunk compression `{other}`")),
    };
    if out.len() as u64 != declared {
        return Err(format!(
            "the chunk holds {} bytes of records, its header says {declared}",
            out.len()
        ));
    }
    Ok(out)
}

/// Reads `reader` to its end or to `limit` bytes, growing the buffer as bytes arrive.
fn read_bounded(reader: impl Read, limit: u64) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let mut piece = [0u8; 16 * 1024];
    let mut reader = reader.take(limit);
    loop {
        match reader.read(&mut piece) {
            Ok(0) => return Ok(out),
            Ok(n) => out.extend_from_slice(&piece[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(format!("decompressing the chunk: {e}")),
        }
    }
}

fn raw_schema(header: mcap::records::SchemaHeader, data: &[u8]) -> (u16, RawSchema) {
    (
        header.id,
        RawSchema {
            name: header.name,
            encoding: header.encoding,
            data: data.to_vec(),
        },
    )
}

fn raw_channel(c: mcap::records::Channel) -> (u16, RawChannel) {
    (
        c.id,
        RawChannel {
            schema: c.schema_id,
            topic: c.topic,
            message_encoding: c.message_encoding,
            metadata: c.metadata,
        },
    )
}

/// What one intact chunk defines and holds.
#[derive(Default)]
struct ChunkContents {
    compression: String,
    schemas: Vec<(u16, RawSchema)>,
    channels: Vec<(u16, RawChannel)>,
    spans: BTreeMap<u16, ChannelSpan>,
}

fn read_chunk(body: &[u8]) -> Result<ChunkContents, String> {
    let mut out = ChunkContents::default();
    out.compression = walk_chunk(body, |record| match record {
        Record::Message { header, .. } => {
            out.spans
                .entry(header.channel_id)
                .and_modify(|s| s.add(header.log_time))
                .or_insert_with(|| ChannelSpan::new(header.log_time));
        }
        Record::Schema { header, data } => out.schemas.push(raw_schema(header, &data)),
        Record::Channel(c) => out.channels.push(raw_channel(c)),
        _ => {}
    })?;
    Ok(out)
}

/// `(opcode, body range)` of the record at `pos`, if its length fits in `buf`.
fn record_at(buf: &[u8], pos: usize) -> Option<(u8, Range<usize>)> {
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
/// `release` is called with each byte range the scan is done with (see
/// [`super::mapped::MappedFile::release`]).
pub(crate) fn scan(buf: &[u8], release: &dyn Fn(Range<usize>)) -> Scan {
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
            release(pos..next);
            lost_chunk = None;
            pos = next;
            continue;
        };
        let next = body.end;
        let range = body.clone();
        let body = &buf[body];
        match opcode {
            op::CHUNK => match read_chunk(body) {
                Ok(chunk) => {
                    s.chunks_read += 1;
                    s.compression.insert(chunk.compression);
                    s.schemas.extend(chunk.schemas);
                    s.channels.extend(chunk.channels);
                    if !chunk.spans.is_empty() {
                        s.units.push(ScannedUnit {
                            offset: pos,
                            body: range,
                            chunk: true,
                            channels: chunk.spans,
                        });
                    }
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
                    (lost_chunk, records::parse(opcode, body))
                {
                    let n = index.records.len() as u64;
                    s.records_lost += n;
                    if let Some(BagWarning::ChunkLost { messages, .. }) = s.warnings.get_mut(i) {
                        *messages = Some(messages.unwrap_or(0) + n);
                    }
                }
            }
            op::SCHEMA | op::CHANNEL | op::MESSAGE => match records::parse(opcode, body) {
                Ok(Record::Schema { header, data }) => {
                    let (id, schema) = raw_schema(header, &data);
                    s.schemas.insert(id, schema);
                }
                Ok(Record::Channel(c)) => {
                    let (id, channel) = raw_channel(c);
                    s.channels.insert(id, channel);
                }
                Ok(Record::Message { header, .. }) => s.units.push(ScannedUnit {
                    offset: pos,
                    body: range,
                    chunk: false,
                    channels: BTreeMap::from([(
                        header.channel_id,
                        ChannelSpan::new(header.log_time),
                    )]),
                }),
                _ => s.records_lost += 1,
            },
            // Past the data end lies the summary, whose repeated schemas and channels are
            // read above; only the footer ends the scan.
            op::FOOTER => break,
            _ => {}
        }
        if opcode == op::CHUNK {
            release(pos..next);
        }
        if opcode != op::MESSAGE_INDEX && opcode != op::CHUNK {
            lost_chunk = None;
        }
        pos = next;
    }
    // Messages whose channel definition was in a lost chunk cannot be interpreted.
    let channels = &s.channels;
    let mut unknown = 0;
    for unit in &mut s.units {
        unit.channels.retain(|id, span| {
            let known = channels.contains_key(id);
            if !known {
                unknown += span.count;
            }
            known
        });
    }
    s.units.retain(|u| !u.channels.is_empty());
    s.records_lost += unknown;
    s.warnings.push(BagWarning::Recovered {
        chunks_read: s.chunks_read,
        chunks_lost: s.chunks_lost,
        records_lost: s.records_lost,
        bytes_skipped: s.bytes_skipped,
    });
    s
}
