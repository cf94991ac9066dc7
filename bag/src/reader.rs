//! [`BagReader`]: opens a bag folder or a single `.mcap`, indexes it through the MCAP summary
//! and, when the summary is missing or damaged, through the linear recovery scan
//! (`scan.rs`), so a crashed or corrupted recording still yields every intact chunk.
//!
//! The file is memory-mapped (`mapped.rs`), never read whole. Opening a bag with a
//! summary reads only the summary; the recovery scan walks the file once to check its chunks
//! but copies no message out. [`BagReader::messages`] then decodes one chunk at a time while
//! it iterates, merging chunks whose time ranges overlap, and hands each chunk's pages back
//! once decoded: memory stays bounded by the chunks open at once, not by the bag's size.

use super::cdr;
use super::dynamic::{MsgSchema, Value};
use super::error::{BagError, BagWarning, Result};
use super::mapped::MappedFile;
use super::metadata::BagMetadata;
use super::records;
use super::scan::{self, RawMessage, MAGIC};
use egtqc_msgs::RosType;
use mcap::records::{op, Record};
use std::cmp::{Ordering, Reverse};
use std::collections::{BTreeSet, BinaryHeap, HashMap, VecDeque};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

/// One topic (MCAP channel) of a bag.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TopicInfo {
    /// The MCAP channel id.
    pub channel_id: u16,
    /// The topic name (`/ns/topic`).
    pub name: String,
    /// `pkg/msg/Name` (the schema name).
    pub type_name: String,
    /// The schema encoding (`ros2msg` for rosbag2 bags).
    pub schema_encoding: String,
    /// The schema data as text (`ros2msg` for rosbag2 bags).
    #[serde(skip)]
    pub schema_text: String,
    /// The message encoding (`cdr`).
    pub message_encoding: String,
    /// `offered_qos_profiles` from the channel metadata (or metadata.yaml).
    #[serde(skip)]
    pub qos: String,
    /// Messages of this topic, from the summary statistics or counted by the scan.
    pub message_count: u64,
}

/// One message, with its topic.
#[derive(Debug, Clone)]
pub struct BagMessage {
    /// The topic it was recorded on.
    pub topic: Arc<TopicInfo>,
    /// Log time (ns since the epoch), the order [`BagReader::messages`] yields in.
    pub log_time: u64,
    /// Publish time (ns since the epoch).
    pub publish_time: u64,
    /// The per-channel sequence number the writer gave it.
    pub sequence: u32,
    /// Encapsulation header + CDR body.
    pub data: Vec<u8>,
}

impl BagMessage {
    /// Decodes into `T`, checking the topic's type and the encapsulation header.
    ///
    /// # Errors
    /// [`BagError::TypeMismatch`], [`BagError::Encapsulation`], [`BagError::Decode`].
    pub fn decode<T: RosType>(&self) -> Result<T> {
        if self.topic.type_name != T::TYPE_NAME {
            return Err(BagError::TypeMismatch {
                requested: T::TYPE_NAME.into(),
                actual: self.topic.type_name.clone(),
            });
        }
        cdr::decode(&self.data)
    }
}

/// A piece of the file [`Messages`] decodes at once: a chunk, or a message record outside
/// any chunk.
struct Unit {
    /// File offset of the record (ties between equal log times go in file order).
    offset: u64,
    /// The record's body in the file.
    body: Range<usize>,
    chunk: bool,
    /// The earliest log time in it (from the chunk index, or found by the scan).
    start: u64,
    /// The channels it has messages of, when known (`None`: any).
    channels: Option<Vec<u16>>,
    /// Its entry in the summary's chunk indexes (indexed bags).
    index: Option<usize>,
    /// Whether it decodes: set by the scan, or by the first reader that decodes it.
    status: OnceLock<std::result::Result<(), String>>,
}

/// The mapped file and its units, shared by the reader and every [`Messages`].
#[derive(Default)]
struct Body {
    file: MappedFile,
    /// Sorted by `(start, offset)`.
    units: Vec<Unit>,
    /// The summary of an indexed bag (for the message counts of a lost chunk).
    summary: Option<mcap::Summary>,
}

impl Body {
    fn lost(&self, unit: &Unit, reason: &str) -> BagWarning {
        let bytes = self.file.bytes();
        let messages = unit
            .index
            .zip(self.summary.as_ref())
            .and_then(|(i, summary)| {
                let index = summary.chunk_indexes.get(i)?;
                // The mcap crate trusts these offsets (it slices at them unchecked).
                let intact = |&offset: &u64| message_index_at(bytes, offset);
                if !index.message_index_offsets.values().all(intact) {
                    return None;
                }
                let indexes = summary.read_message_indexes(bytes, index).ok()?;
                Some(indexes.values().map(|v| v.len() as u64).sum())
            });
        BagWarning::ChunkLost {
            offset: unit.offset,
            messages,
            reason: reason.to_string(),
        }
    }

    /// Decodes `unit`, keeping the messages `keep` accepts, in log-time order (stable).
    fn decode(
        &self,
        unit: &Unit,
        keep: impl Fn(u16) -> bool,
    ) -> std::result::Result<Vec<RawMessage>, String> {
        let body = self
            .file
            .bytes()
            .get(unit.body.clone())
            .ok_or("the record lies past the end of the file")?;
        let mut out = Vec::new();
        let mut take = |record: Record<'_>| {
            if let Record::Message { header, data } = record {
                if keep(header.channel_id) {
                    out.push(RawMessage {
                        channel: header.channel_id,
                        sequence: header.sequence,
                        log_time: header.log_time,
                        publish_time: header.publish_time,
                        data: data.into_owned(),
                    });
                }
            }
        };
        if unit.chunk {
            let result = scan::walk_chunk(body, &mut take);
            self.file.release(unit.body.clone());
            result?;
        } else {
            take(records::parse(op::MESSAGE, body)?);
        }
        out.sort_by_key(|m| m.log_time);
        Ok(out)
    }

    /// Whether `unit` decodes, checked once per reader.
    fn status<'u>(&self, unit: &'u Unit) -> &'u std::result::Result<(), String> {
        unit.status
            .get_or_init(|| self.decode(unit, |_| false).map(drop))
    }
}

/// Messages of one loaded unit, ordered in the merge by their next message.
struct Loaded {
    /// `(log time of the front message, unit offset)`.
    key: (u64, u64),
    messages: VecDeque<RawMessage>,
}

impl PartialEq for Loaded {
    fn eq(&self, other: &Self) -> bool {
        self.key == other.key
    }
}
impl Eq for Loaded {}
impl PartialOrd for Loaded {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Loaded {
    fn cmp(&self, other: &Self) -> Ordering {
        self.key.cmp(&other.key)
    }
}

/// Messages in log-time order (equal times in file order), decoded chunk by chunk while
/// iterating, plus what was lost while reading them.
pub struct Messages {
    body: Arc<Body>,
    /// The topics asked for, by channel id.
    topics: HashMap<u16, Arc<TopicInfo>>,
    /// Indexes into `body.units` of the units to read, in `(start, offset)` order.
    order: Vec<usize>,
    /// The first unit of `order` not yet loaded.
    next_unit: usize,
    heap: BinaryHeap<Reverse<Loaded>>,
    /// Messages loaded and not yet yielded.
    pending: usize,
    /// Chunks lost so far.
    found: Vec<BagWarning>,
    /// Every chunk lost, once [`Messages::warnings`] checked the units not yet loaded.
    checked: OnceLock<Vec<BagWarning>>,
}

impl std::fmt::Debug for Messages {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Messages")
            .field("topics", &self.topics.len())
            .field("units_left", &(self.order.len() - self.next_unit))
            .field("pending", &self.pending)
            .field("warnings", &self.found)
            .finish_non_exhaustive()
    }
}

impl Messages {
    /// Chunks that failed while reading: the indexed path finds damage only when it decodes a
    /// chunk. Complete at any time: called before the iteration has loaded every chunk, it
    /// first checks the chunks still to come (decompressing each once more, unless a reader
    /// of the same [`BagReader`] already did), so the iteration loses exactly the chunks
    /// listed. Called after the iteration it costs nothing.
    pub fn warnings(&self) -> &[BagWarning] {
        if let Some(all) = self.checked.get() {
            return all;
        }
        if self.next_unit >= self.order.len() {
            return &self.found;
        }
        self.checked.get_or_init(|| {
            let mut all = self.found.clone();
            for &u in &self.order[self.next_unit..] {
                let unit = &self.body.units[u];
                if let Err(reason) = self.body.status(unit) {
                    all.push(self.body.lost(unit, reason));
                }
            }
            all
        })
    }

    fn warn(&mut self, warning: BagWarning) {
        match self.checked.get_mut() {
            Some(all) => all.push(warning),
            None => self.found.push(warning),
        }
    }

    /// Decodes the unit `u` into the merge.
    fn load(&mut self, u: usize) {
        let body = self.body.clone();
        let unit = &body.units[u];
        if let Some(Err(reason)) = unit.status.get() {
            // Known to be lost: `checked` lists it already, `found` not yet.
            if self.checked.get().is_none() {
                let warning = body.lost(unit, reason);
                self.found.push(warning);
            }
            return;
        }
        let topics = &self.topics;
        match body.decode(unit, |id| topics.contains_key(&id)) {
            Ok(messages) => {
                let _ = unit.status.set(Ok(()));
                if let Some(first) = messages.first() {
                    self.pending += messages.len();
                    self.heap.push(Reverse(Loaded {
                        key: (first.log_time, unit.offset),
                        messages: messages.into(),
                    }));
                }
            }
            Err(reason) => {
                let warning = body.lost(unit, &reason);
                let _ = unit.status.set(Err(reason));
                self.warn(warning);
            }
        }
    }
}

impl Iterator for Messages {
    type Item = BagMessage;

    fn next(&mut self) -> Option<BagMessage> {
        loop {
            // Load every unit that may hold a message before the earliest one loaded: units
            // not yet loaded start no earlier than the next one in `order`.
            while let Some(&u) = self.order.get(self.next_unit) {
                let start = self.body.units[u].start;
                if matches!(self.heap.peek(), Some(Reverse(top)) if top.key.0 < start) {
                    break;
                }
                self.next_unit += 1;
                self.load(u);
            }
            let Reverse(mut top) = self.heap.pop()?;
            let m = top.messages.pop_front()?;
            self.pending -= 1;
            if let Some(front) = top.messages.front() {
                top.key.0 = front.log_time;
                self.heap.push(Reverse(top));
            }
            if let Some(topic) = self.topics.get(&m.channel) {
                return Some(BagMessage {
                    topic: topic.clone(),
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                    sequence: m.sequence,
                    data: m.data,
                });
            }
        }
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let done = self.next_unit >= self.order.len();
        (self.pending, done.then_some(self.pending))
    }
}

/// A readable bag (see the module docs).
pub struct BagReader {
    folder: Option<PathBuf>,
    mcap_path: PathBuf,
    body: Arc<Body>,
    indexed: bool,
    metadata: Option<BagMetadata>,
    warnings: Vec<BagWarning>,
    topics: Vec<Arc<TopicInfo>>,
    compression: BTreeSet<String>,
    chunk_count: u64,
    message_count: u64,
    start_ns: u64,
    end_ns: u64,
    profile: String,
    library: String,
}

fn read_metadata(folder: &Path, warnings: &mut Vec<BagWarning>) -> Option<BagMetadata> {
    let path = folder.join("metadata.yaml");
    match std::fs::read_to_string(&path) {
        Ok(text) => match BagMetadata::parse(&text) {
            Ok(m) => Some(m),
            Err(e) => {
                warnings.push(BagWarning::BadMetadata {
                    reason: e.to_string(),
                });
                None
            }
        },
        Err(_) => {
            warnings.push(BagWarning::MissingMetadata {
                folder: folder.to_path_buf(),
            });
            None
        }
    }
}

/// The bag's `.mcap`: the one metadata.yaml names, else the first in the folder.
fn find_mcap(folder: &Path, metadata: Option<&BagMetadata>) -> Result<PathBuf> {
    if let Some(m) = metadata {
        for rel in &m.relative_file_paths {
            let p = folder.join(rel);
            if p.is_file() && rel.ends_with(".mcap") {
                return Ok(p);
            }
        }
    }
    let entries = std::fs::read_dir(folder).map_err(|e| BagError::io(folder, e))?;
    let mut found: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    found.sort();
    found
        .into_iter()
        .next()
        .ok_or_else(|| BagError::NoMcapFile(folder.to_path_buf()))
}

/// `TopicInfo` of a channel, with its schema resolved.
fn topic_info(
    channel_id: u16,
    topic: &str,
    message_encoding: &str,
    schema: Option<(&str, &str, &[u8])>,
    qos: String,
    message_count: u64,
) -> Arc<TopicInfo> {
    let (type_name, schema_encoding, schema_text) = match schema {
        Some((name, encoding, data)) => (
            name.to_string(),
            encoding.to_string(),
            String::from_utf8_lossy(data).into_owned(),
        ),
        None => Default::default(),
    };
    Arc::new(TopicInfo {
        channel_id,
        name: topic.to_string(),
        type_name,
        schema_encoding,
        schema_text,
        message_encoding: message_encoding.to_string(),
        qos,
        message_count,
    })
}

impl BagReader {
    /// Opens a bag folder (with or without metadata.yaml) or a single `.mcap` file.
    ///
    /// # Errors
    /// [`BagError::NoMcapFile`] for a folder without one, [`BagError::NotMcap`] for an empty
    /// file or one without the MCAP magic, [`BagError::Io`]. Damage past the magic is not an
    /// error: see [`BagReader::warnings`].
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let mut warnings = Vec::new();
        let (folder, metadata, mcap_path) = if path.is_dir() {
            let metadata = read_metadata(path, &mut warnings);
            let mcap = find_mcap(path, metadata.as_ref())?;
            (Some(path.to_path_buf()), metadata, mcap)
        } else {
            let parent = path.parent().filter(|p| p.join("metadata.yaml").is_file());
            let metadata = parent.and_then(|p| read_metadata(p, &mut Vec::new()));
            (parent.map(Path::to_path_buf), metadata, path.to_path_buf())
        };
        let file = MappedFile::open(&mcap_path).map_err(|e| BagError::io(&mcap_path, e))?;
        let bytes = file.bytes();
        if !bytes.starts_with(MAGIC) {
            let reason = if bytes.is_empty() {
                "the file is empty".to_string()
            } else {
                "it does not start with the MCAP magic".to_string()
            };
            return Err(BagError::NotMcap {
                path: mcap_path,
                reason,
            });
        }
        let (profile, library) = read_header(bytes);
        let mut reader = Self {
            folder,
            mcap_path,
            body: Arc::default(),
            indexed: false,
            metadata,
            warnings,
            topics: Vec::new(),
            compression: BTreeSet::new(),
            chunk_count: 0,
            message_count: 0,
            start_ns: 0,
            end_ns: 0,
            profile,
            library,
        };
        let len = bytes.len();
        // The mcap crate's summary reader trusts the lengths inside the summary's records.
        let summary = summary_section_intact(bytes)
            .and_then(|()| mcap::Summary::read(bytes).map_err(|e| e.to_string()));
        let body = match summary {
            Ok(Some(summary)) if usable(&summary, len) => reader.index_summary(file, summary),
            Ok(Some(_)) => {
                reader.index_scan(file, "the summary has no chunk index for its messages")
            }
            Ok(None) => reader.index_scan(file, "the file has no summary section"),
            Err(reason) => reader.index_scan(file, &reason),
        };
        reader.body = Arc::new(body);
        Ok(reader)
    }

    fn index_summary(&mut self, file: MappedFile, summary: mcap::Summary) -> Body {
        let counts = summary
            .stats
            .as_ref()
            .map(|s| s.channel_message_counts.clone())
            .unwrap_or_default();
        let mut channels: Vec<_> = summary.channels.values().cloned().collect();
        channels.sort_by_key(|c| c.id);
        self.topics = channels
            .iter()
            .map(|c| {
                topic_info(
                    c.id,
                    &c.topic,
                    &c.message_encoding,
                    c.schema
                        .as_ref()
                        .map(|s| (s.name.as_str(), s.encoding.as_str(), &s.data[..])),
                    c.metadata
                        .get("offered_qos_profiles")
                        .cloned()
                        .unwrap_or_default(),
                    counts.get(&c.id).copied().unwrap_or(0),
                )
            })
            .collect();
        if let Some(stats) = &summary.stats {
            self.message_count = stats.message_count;
            self.start_ns = stats.message_start_time;
            self.end_ns = stats.message_end_time;
        }
        self.chunk_count = summary.chunk_indexes.len() as u64;
        self.compression = summary
            .chunk_indexes
            .iter()
            .map(|c| c.compression.clone())
            .collect();
        // `usable` checked that every chunk lies inside the file.
        let mut units: Vec<Unit> = summary
            .chunk_indexes
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let start = c.chunk_start_offset as usize;
                Unit {
                    offset: c.chunk_start_offset,
                    body: start + 9..start + c.chunk_length as usize,
                    chunk: true,
                    start: c.message_start_time,
                    channels: (!c.message_index_offsets.is_empty())
                        .then(|| c.message_index_offsets.keys().copied().collect()),
                    index: Some(i),
                    status: OnceLock::new(),
                }
            })
            .collect();
        units.sort_by_key(|u| (u.start, u.offset));
        self.indexed = true;
        Body {
            file,
            units,
            summary: Some(summary),
        }
    }

    fn index_scan(&mut self, file: MappedFile, reason: &str) -> Body {
        self.warnings.push(BagWarning::SummaryUnavailable {
            reason: reason.to_string(),
        });
        let mut s = scan::scan(file.bytes(), &|range| file.release(range));
        let mut counts: HashMap<u16, u64> = HashMap::new();
        let (mut start, mut end) = (u64::MAX, 0);
        for unit in &s.units {
            for (id, span) in &unit.channels {
                *counts.entry(*id).or_default() += span.count;
                start = start.min(span.start);
                end = end.max(span.end);
            }
        }
        let mut ids: Vec<u16> = s.channels.keys().copied().collect();
        ids.sort_unstable();
        // Channels the metadata.yaml knows keep its QoS text when the channel lacks one.
        let meta_qos = |topic: &str| {
            self.metadata.as_ref().and_then(|m| {
                m.topics_with_message_count
                    .iter()
                    .find(|t| t.topic_metadata.name == topic)
                    .map(|t| t.topic_metadata.offered_qos_profiles.clone())
            })
        };
        self.topics = ids
            .iter()
            .filter_map(|id| {
                let c = s.channels.get(id)?;
                let schema = s.schemas.get(&c.schema);
                Some(topic_info(
                    *id,
                    &c.topic,
                    &c.message_encoding,
                    schema.map(|s| (s.name.as_str(), s.encoding.as_str(), &s.data[..])),
                    c.metadata
                        .get("offered_qos_profiles")
                        .cloned()
                        .or_else(|| meta_qos(&c.topic))
                        .unwrap_or_default(),
                    counts.get(id).copied().unwrap_or(0),
                ))
            })
            .collect();
        self.message_count = counts.values().sum();
        (self.start_ns, self.end_ns) = if self.message_count == 0 {
            (0, 0)
        } else {
            (start, end)
        };
        self.chunk_count = s.chunks_read;
        self.compression = std::mem::take(&mut s.compression);
        self.warnings.append(&mut s.warnings);
        let mut units: Vec<Unit> = s
            .units
            .into_iter()
            .map(|u| Unit {
                offset: u.offset as u64,
                body: u.body,
                chunk: u.chunk,
                start: u.channels.values().map(|s| s.start).min().unwrap_or(0),
                channels: Some(u.channels.keys().copied().collect()),
                index: None,
                // The scan decoded it already.
                status: OnceLock::from(Ok(())),
            })
            .collect();
        units.sort_by_key(|u| (u.start, u.offset));
        Body {
            file,
            units,
            summary: None,
        }
    }

    /// The bag folder, when there is one.
    pub fn folder(&self) -> Option<&Path> {
        self.folder.as_deref()
    }

    /// The `.mcap` file read.
    pub fn mcap_path(&self) -> &Path {
        &self.mcap_path
    }

    /// Size of the `.mcap` in bytes.
    pub fn file_bytes(&self) -> u64 {
        self.body.file.bytes().len() as u64
    }

    /// The parsed metadata.yaml, when the bag folder has a readable one.
    pub fn metadata(&self) -> Option<&BagMetadata> {
        self.metadata.as_ref()
    }

    /// What opening the bag worked around (empty for a healthy, finished bag).
    pub fn warnings(&self) -> &[BagWarning] {
        &self.warnings
    }

    /// Whether the summary was usable (false: the linear scan recovered the data).
    pub fn is_indexed(&self) -> bool {
        self.indexed
    }

    /// Every topic, by channel id.
    pub fn topics(&self) -> &[Arc<TopicInfo>] {
        &self.topics
    }

    /// The topic named `name`.
    pub fn topic(&self, name: &str) -> Option<&Arc<TopicInfo>> {
        self.topics.iter().find(|t| t.name == name)
    }

    /// Messages in the bag (from the summary statistics, or counted by the scan).
    pub fn message_count(&self) -> u64 {
        self.message_count
    }

    /// Log time of the first and last message (0, 0 for an empty bag).
    pub fn time_range(&self) -> (u64, u64) {
        (self.start_ns, self.end_ns)
    }

    /// Chunk compressions in use (`zstd`, `lz4`, or `""` for none).
    pub fn compression(&self) -> &BTreeSet<String> {
        &self.compression
    }

    /// Chunks in the summary, or intact chunks the scan found.
    pub fn chunk_count(&self) -> u64 {
        self.chunk_count
    }

    /// The MCAP header's profile (`ros2`) and writing library.
    pub fn profile(&self) -> (&str, &str) {
        (&self.profile, &self.library)
    }

    /// A dynamic decoder for `topic`'s schema.
    ///
    /// # Errors
    /// [`BagError::Schema`] / [`BagError::Decode`] when the schema text does not parse.
    pub fn schema(&self, topic: &TopicInfo) -> Result<MsgSchema> {
        MsgSchema::parse(&topic.type_name, &topic.schema_text)
    }

    /// Every message, in log-time order (equal times in file order); `topics` (if not empty)
    /// keeps only those topics. Chunks are decoded one at a time as the iterator reaches
    /// them; damaged ones are skipped and listed in [`Messages::warnings`].
    pub fn messages(&self, topics: &[&str]) -> Messages {
        let wanted: HashMap<u16, Arc<TopicInfo>> = self
            .topics
            .iter()
            .filter(|t| topics.is_empty() || topics.contains(&t.name.as_str()))
            .map(|t| (t.channel_id, t.clone()))
            .collect();
        let order = if wanted.is_empty() {
            Vec::new()
        } else {
            (0..self.body.units.len())
                .filter(|&u| {
                    self.body.units[u]
                        .channels
                        .as_ref()
                        .is_none_or(|ids| ids.iter().any(|id| wanted.contains_key(id)))
                })
                .collect()
        };
        Messages {
            body: self.body.clone(),
            topics: wanted,
            order,
            next_unit: 0,
            heap: BinaryHeap::new(),
            pending: 0,
            found: Vec::new(),
            checked: OnceLock::new(),
        }
    }

    /// Decodes every message of `topics` (all if empty) through its schema.
    ///
    /// # Errors
    /// [`BagError::Schema`] when a topic's schema does not parse, [`BagError::Decode`] when a
    /// message does not match it.
    pub fn decode_all(&self, topics: &[&str]) -> Result<Vec<(Arc<TopicInfo>, u64, Value)>> {
        let mut schemas: HashMap<u16, MsgSchema> = HashMap::new();
        let mut out = Vec::new();
        for m in self.messages(topics) {
            let schema = match schemas.entry(m.topic.channel_id) {
                std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
                std::collections::hash_map::Entry::Vacant(e) => e.insert(self.schema(&m.topic)?),
            };
            let value = schema.decode(&m.data)?;
            out.push((m.topic, m.log_time, value));
        }
        Ok(out)
    }
}

/// The MCAP header's profile and library (empty when the header does not parse).
fn read_header(bytes: &[u8]) -> (String, String) {
    let Some(rest) = bytes.get(MAGIC.len()..) else {
        return Default::default();
    };
    if records::check_all(rest, 0, first_record_end(rest)).is_err() {
        return Default::default();
    }
    match mcap::read::LinearReader::sans_magic(rest).next() {
        Some(Ok(Record::Header(h))) => (h.profile, h.library),
        _ => Default::default(),
    }
}

/// Where the first record of `rest` ends (0 when its header does not fit).
fn first_record_end(rest: &[u8]) -> usize {
    rest.get(1..9)
        .and_then(|l| usize::try_from(u64::from_le_bytes(l.try_into().ok()?)).ok())
        .and_then(|l| l.checked_add(9))
        .unwrap_or(0)
}

/// Footer record (opcode, length, 20-byte body) and the closing magic.
const FOOTER_AND_MAGIC: usize = 1 + 8 + 20 + 8;

/// Checks what the mcap crate's summary reader will parse: the records from the footer's
/// `summary_start` to the footer must each hold every byte they claim (see `records.rs`),
/// and none may be a chunk (a summary has none; a `summary_start` pointing into the data
/// section would have the reader unpack chunks unchecked). A file without a footer or with
/// `summary_start` 0 passes: the reader then finds no summary and the scan takes over.
fn summary_section_intact(bytes: &[u8]) -> std::result::Result<(), String> {
    let Some(footer) = bytes.len().checked_sub(FOOTER_AND_MAGIC) else {
        return Ok(());
    };
    let start = u64::from_le_bytes(bytes[footer + 9..footer + 17].try_into().expect("8 bytes"));
    if start == 0 || bytes[footer] != op::FOOTER {
        return Ok(());
    }
    let start = usize::try_from(start)
        .ok()
        .filter(|&s| (MAGIC.len()..=footer).contains(&s))
        .ok_or_else(|| format!("the footer's summary start {start} lies outside the file"))?;
    records::check_all(bytes, start, footer)?;
    let mut pos = start;
    while pos < footer {
        if bytes[pos] == op::CHUNK {
            return Err(format!("the summary section holds a chunk at {pos}"));
        }
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().expect("8 bytes"));
        pos += 9 + len as usize; // check_all checked that it fits
    }
    Ok(())
}

/// Whether a message index record that the mcap crate can parse starts at `offset`.
fn message_index_at(bytes: &[u8], offset: u64) -> bool {
    let Some(rest) = usize::try_from(offset).ok().and_then(|o| bytes.get(o..)) else {
        return false;
    };
    let end = first_record_end(rest);
    rest.first() == Some(&op::MESSAGE_INDEX)
        && end <= rest.len()
        && records::check_all(rest, 0, end).is_ok()
}

/// A summary whose chunk indexes point inside the file and cover its messages.
fn usable(summary: &mcap::Summary, len: usize) -> bool {
    let in_file = summary.chunk_indexes.iter().all(|c| {
        c.chunk_length >= 9
            && c.chunk_start_offset
                .checked_add(c.chunk_length)
                .is_some_and(|end| end <= len as u64)
    });
    let covered = !summary.chunk_indexes.is_empty()
        || summary.stats.as_ref().is_none_or(|s| s.message_count == 0);
    in_file && covered
}
