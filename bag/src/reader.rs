//! [`BagReader`]: opens a bag folder or a single `.mcap`, indexes it through the MCAP summary
//! and, when the summary is missing or damaged, through the linear recovery scan
//! ([`super::scan`]), so a crashed or corrupted recording still yields every intact chunk.
//!
//! The file is read into memory whole: bags here are training logs of at most a few hundred
//! MB, and one buffer keeps both paths (indexed and scanned) simple.

use super::cdr;
use super::dynamic::{MsgSchema, Value};
use super::error::{BagError, BagWarning, Result};
use super::metadata::BagMetadata;
use super::scan::{self, RawMessage, MAGIC};
use egtqc_msgs::RosType;
use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// One topic (MCAP channel) of a bag.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TopicInfo {
    pub channel_id: u16,
    pub name: String,
    /// `pkg/msg/Name` (the schema name).
    pub type_name: String,
    pub schema_encoding: String,
    /// The schema data as text (`ros2msg` for rosbag2 bags).
    #[serde(skip)]
    pub schema_text: String,
    pub message_encoding: String,
    /// `offered_qos_profiles` from the channel metadata (or metadata.yaml).
    #[serde(skip)]
    pub qos: String,
    pub message_count: u64,
}

/// One message, with its topic.
#[derive(Debug, Clone)]
pub struct BagMessage {
    pub topic: Arc<TopicInfo>,
    pub log_time: u64,
    pub publish_time: u64,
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

/// Messages in log-time order, plus what was lost while reading them.
#[derive(Debug)]
pub struct Messages {
    inner: std::vec::IntoIter<BagMessage>,
    warnings: Vec<BagWarning>,
}

impl Messages {
    /// Chunks that failed while reading (the indexed path finds damage only when it reads).
    pub fn warnings(&self) -> &[BagWarning] {
        &self.warnings
    }
}

impl Iterator for Messages {
    type Item = BagMessage;
    fn next(&mut self) -> Option<BagMessage> {
        self.inner.next()
    }
    fn size_hint(&self) -> (usize, Option<usize>) {
        self.inner.size_hint()
    }
}

impl ExactSizeIterator for Messages {}

enum Source {
    Indexed(Box<mcap::Summary>),
    Scanned(Vec<RawMessage>),
}

/// A readable bag (see the module docs).
pub struct BagReader {
    folder: Option<PathBuf>,
    mcap_path: PathBuf,
    bytes: Vec<u8>,
    metadata: Option<BagMetadata>,
    warnings: Vec<BagWarning>,
    topics: Vec<Arc<TopicInfo>>,
    source: Source,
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
        let bytes = std::fs::read(&mcap_path).map_err(|e| BagError::io(&mcap_path, e))?;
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
        let mut reader = Self {
            folder,
            mcap_path,
            bytes,
            metadata,
            warnings,
            topics: Vec::new(),
            source: Source::Scanned(Vec::new()),
            compression: BTreeSet::new(),
            chunk_count: 0,
            message_count: 0,
            start_ns: 0,
            end_ns: 0,
            profile: String::new(),
            library: String::new(),
        };
        reader.read_header();
        match mcap::Summary::read(&reader.bytes) {
            Ok(Some(summary)) if usable(&summary, reader.bytes.len()) => {
                reader.index_summary(summary)
            }
            Ok(Some(_)) => reader.index_scan("the summary has no chunk index for its messages"),
            Ok(None) => reader.index_scan("the file has no summary section"),
            Err(e) => reader.index_scan(&e.to_string()),
        }
        Ok(reader)
    }

    fn read_header(&mut self) {
        let Some(rest) = self.bytes.get(MAGIC.len()..) else {
            return;
        };
        if let Some(Ok(mcap::records::Record::Header(h))) =
            mcap::read::LinearReader::sans_magic(rest).next()
        {
            self.profile = h.profile;
            self.library = h.library;
        }
    }

    fn index_summary(&mut self, summary: mcap::Summary) {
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
                let (type_name, schema_encoding, schema_text) = match &c.schema {
                    Some(s) => (
                        s.name.clone(),
                        s.encoding.clone(),
                        String::from_utf8_lossy(&s.data).into_owned(),
                    ),
                    None => Default::default(),
                };
                Arc::new(TopicInfo {
                    channel_id: c.id,
                    name: c.topic.clone(),
                    type_name,
                    schema_encoding,
                    schema_text,
                    message_encoding: c.message_encoding.clone(),
                    qos: c
                        .metadata
                        .get("offered_qos_profiles")
                        .cloned()
                        .unwrap_or_default(),
                    message_count: counts.get(&c.id).copied().unwrap_or(0),
                })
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
        self.source = Source::Indexed(Box::new(summary));
    }

    fn index_scan(&mut self, reason: &str) {
        self.warnings.push(BagWarning::SummaryUnavailable {
            reason: reason.to_string(),
        });
        let mut s = scan::scan(&self.bytes);
        let mut counts: HashMap<u16, u64> = HashMap::new();
        for m in &s.messages {
            *counts.entry(m.channel).or_default() += 1;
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
                Some(Arc::new(TopicInfo {
                    channel_id: *id,
                    name: c.topic.clone(),
                    type_name: schema.map(|s| s.name.clone()).unwrap_or_default(),
                    schema_encoding: schema.map(|s| s.encoding.clone()).unwrap_or_default(),
                    schema_text: schema
                        .map(|s| String::from_utf8_lossy(&s.data).into_owned())
                        .unwrap_or_default(),
                    message_encoding: c.message_encoding.clone(),
                    qos: c
                        .metadata
                        .get("offered_qos_profiles")
                        .cloned()
                        .or_else(|| meta_qos(&c.topic))
                        .unwrap_or_default(),
                    message_count: counts.get(id).copied().unwrap_or(0),
                }))
            })
            .collect();
        // Stable: equal log times keep their file order.
        s.messages.sort_by_key(|m| m.log_time);
        self.message_count = s.messages.len() as u64;
        self.start_ns = s.messages.first().map_or(0, |m| m.log_time);
        self.end_ns = s.messages.last().map_or(0, |m| m.log_time);
        self.chunk_count = s.chunks_read;
        self.compression = std::mem::take(&mut s.compression);
        self.warnings.append(&mut s.warnings);
        self.source = Source::Scanned(s.messages);
    }

    /// The bag folder, when there is one.
    pub fn folder(&self) -> Option<&Path> {
        self.folder.as_deref()
    }

    pub fn mcap_path(&self) -> &Path {
        &self.mcap_path
    }

    /// Size of the `.mcap` in bytes.
    pub fn file_bytes(&self) -> u64 {
        self.bytes.len() as u64
    }

    pub fn metadata(&self) -> Option<&BagMetadata> {
        self.metadata.as_ref()
    }

    /// What opening the bag worked around (empty for a healthy, finished bag).
    pub fn warnings(&self) -> &[BagWarning] {
        &self.warnings
    }

    /// Whether the summary was usable (false: the linear scan recovered the data).
    pub fn is_indexed(&self) -> bool {
        matches!(self.source, Source::Indexed(_))
    }

    pub fn topics(&self) -> &[Arc<TopicInfo>] {
        &self.topics
    }

    pub fn topic(&self, name: &str) -> Option<&Arc<TopicInfo>> {
        self.topics.iter().find(|t| t.name == name)
    }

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

    /// Every message, in log-time order; `topics` (if not empty) keeps only those topics.
    /// Damaged chunks found while reading are skipped and listed in [`Messages::warnings`].
    pub fn messages(&self, topics: &[&str]) -> Messages {
        let wanted: Option<HashMap<u16, Arc<TopicInfo>>> = (!topics.is_empty()).then(|| {
            self.topics
                .iter()
                .filter(|t| topics.contains(&t.name.as_str()))
                .map(|t| (t.channel_id, t.clone()))
                .collect()
        });
        let by_id: HashMap<u16, Arc<TopicInfo>> = self
            .topics
            .iter()
            .map(|t| (t.channel_id, t.clone()))
            .collect();
        let lookup = |id: u16| match &wanted {
            Some(w) => w.get(&id).cloned(),
            None => by_id.get(&id).cloned(),
        };
        let mut out = Vec::new();
        let mut warnings = Vec::new();
        match &self.source {
            Source::Scanned(raw) => {
                for m in raw {
                    if let Some(topic) = lookup(m.channel) {
                        out.push(BagMessage {
                            topic,
                            log_time: m.log_time,
                            publish_time: m.publish_time,
                            sequence: m.sequence,
                            data: m.data.clone(),
                        });
                    }
                }
            }
            Source::Indexed(summary) => {
                let mut chunks: Vec<_> = summary.chunk_indexes.iter().collect();
                chunks.sort_by_key(|c| (c.message_start_time, c.chunk_start_offset));
                for index in chunks {
                    let relevant = match &wanted {
                        Some(w) if !index.message_index_offsets.is_empty() => index
                            .message_index_offsets
                            .keys()
                            .any(|id| w.contains_key(id)),
                        _ => true,
                    };
                    if !relevant {
                        continue;
                    }
                    match read_indexed_chunk(summary, &self.bytes, index) {
                        Ok(messages) => {
                            for m in messages {
                                if let Some(topic) = lookup(m.channel) {
                                    out.push(BagMessage {
                                        topic,
                                        log_time: m.log_time,
                                        publish_time: m.publish_time,
                                        sequence: m.sequence,
                                        data: m.data,
                                    });
                                }
                            }
                        }
                        Err(reason) => warnings.push(BagWarning::ChunkLost {
                            offset: index.chunk_start_offset,
                            messages: summary
                                .read_message_indexes(&self.bytes, index)
                                .ok()
                                .map(|m| m.values().map(|v| v.len() as u64).sum()),
                            reason,
                        }),
                    }
                }
                out.sort_by_key(|m| m.log_time);
            }
        }
        Messages {
            inner: out.into_iter(),
            warnings,
        }
    }

    /// Decodes every message of `topics` (all if empty) through its schema.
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

/// A summary whose chunk indexes point inside the file and cover its messages.
fn usable(summary: &mcap::Summary, len: usize) -> bool {
    let in_file = summary
        .chunk_indexes
        .iter()
        .all(|c| c.chunk_start_offset.saturating_add(c.chunk_length) <= len as u64);
    let covered = !summary.chunk_indexes.is_empty()
        || summary.stats.as_ref().is_none_or(|s| s.message_count == 0);
    in_file && covered
}

fn read_indexed_chunk(
    summary: &mcap::Summary,
    bytes: &[u8],
    index: &mcap::records::ChunkIndex,
) -> std::result::Result<Vec<RawMessage>, String> {
    let stream = summary
        .stream_chunk(bytes, index)
        .map_err(|e| e.to_string())?;
    let mut out = Vec::new();
    for m in stream {
        let m = m.map_err(|e| e.to_string())?;
        out.push(RawMessage {
            channel: m.channel.id,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
            data: m.data.into_owned(),
        });
    }
    Ok(out)
}
