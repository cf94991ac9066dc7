//! [`BagWriter`]: a rosbag2 bag folder (`DIR/DIR_0.mcap` + `metadata.yaml`) with MCAP profile
//! `ros2`, `ros2msg` schemas and CDR messages, in zstd chunks.
//!
//! Crash safety: chunks are closed by this writer (not by the mcap crate's size trigger) when
//! they reach [`WriterOptions::chunk_size`] or get older than [`WriterOptions::flush_interval`],
//! and each closed chunk is flushed to the OS at once. A process killed mid-recording therefore
//! leaves every closed chunk on disk intact; only the open one is lost, and
//! [`super::BagReader`] recovers the rest by a linear scan. Topics are flushed in a chunk of
//! their own when added, so a later damaged chunk never takes the channel definitions with it.

use super::cdr;
use super::error::{BagError, Result};
use super::metadata::{
    BagMetadata, FileInformation, Nanoseconds, Timestamp, TopicMetadata, TopicWithCount,
    METADATA_VERSION,
};
use super::qos::QosSummary;
use egtqc_msgs::RosType;
use mcap::records::MessageHeader;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Bytes a message record adds to a chunk besides its payload (opcode, length, header).
const MESSAGE_RECORD_OVERHEAD: u64 = 1 + 8 + 2 + 4 + 8 + 8;

/// How a [`BagWriter`] chunks and compresses.
#[derive(Debug, Clone)]
pub struct WriterOptions {
    /// Close (and flush) a chunk once its uncompressed size reaches this many bytes.
    pub chunk_size: u64,
    /// Close (and flush) a chunk once it is this old, so a slow topic still reaches the disk.
    pub flush_interval: Duration,
    /// zstd chunks (`true`) or uncompressed ones.
    pub compress: bool,
    /// zstd level (0 is zstd's default, 3).
    pub compression_level: u32,
    /// Written to metadata.yaml's `ros_distro`.
    pub ros_distro: String,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            chunk_size: 1024 * 1024,
            flush_interval: Duration::from_secs(1),
            compress: true,
            compression_level: 0,
            ros_distro: "kilted".into(),
        }
    }
}

/// A topic's handle in one writer (its MCAP channel id).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TopicId(pub u16);

#[derive(Debug, Clone)]
struct Topic {
    name: String,
    type_name: String,
    qos_yaml: String,
    channel: u16,
    count: u64,
    sequence: u32,
}

/// What a finished bag holds.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WriteSummary {
    /// The bag folder.
    pub folder: PathBuf,
    /// Its `.mcap` file.
    pub mcap_path: PathBuf,
    /// Messages written.
    pub message_count: u64,
    /// `(topic, messages)` in the order the topics were added.
    pub topics: Vec<(String, u64)>,
    /// Chunks in the file.
    pub chunks: u64,
    /// Size of the `.mcap` in bytes.
    pub file_bytes: u64,
    /// Log time of the first message (0 when none).
    pub start_ns: u64,
    /// Log time of the last message (0 when none).
    pub end_ns: u64,
}

/// Writes one rosbag2 MCAP bag. Call [`BagWriter::finish`] to see its errors; dropping the
/// writer finishes the bag too (errors are logged).
pub struct BagWriter {
    folder: PathBuf,
    file_name: String,
    mcap_path: PathBuf,
    mcap: Option<mcap::Writer<BufWriter<File>>>,
    options: WriterOptions,
    topics: Vec<Topic>,
    by_channel: HashMap<u16, usize>,
    schemas: HashMap<String, u16>,
    chunk_bytes: u64,
    chunk_opened: Option<Instant>,
    chunks: u64,
    start_ns: Option<u64>,
    end_ns: u64,
    count: u64,
}

impl BagWriter {
    /// Creates the bag folder `dir` (which must not exist, or be empty) and `dir/<name>_0.mcap`.
    ///
    /// # Errors
    /// [`BagError::AlreadyExists`] for a non-empty folder, [`BagError::Io`] when it cannot be
    /// created.
    pub fn create(dir: impl AsRef<Path>, options: WriterOptions) -> Result<Self> {
        let folder = dir.as_ref().to_path_buf();
        if folder.exists() {
            let mut entries = std::fs::read_dir(&folder).map_err(|e| BagError::io(&folder, e))?;
            if entries.next().is_some() {
                return Err(BagError::AlreadyExists(folder));
            }
        }
        std::fs::create_dir_all(&folder).map_err(|e| BagError::io(&folder, e))?;
        let stem = folder
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .filter(|n| !n.is_empty() && n != "." && n != "..")
            .unwrap_or_else(|| "bag".into());
        let file_name = format!("{stem}_0.mcap");
        let mcap_path = folder.join(&file_name);
        let file = File::create(&mcap_path).map_err(|e| BagError::io(&mcap_path, e))?;
        let write_options = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("egtqc ", env!("CARGO_PKG_VERSION")))
            .compression(options.compress.then_some(mcap::Compression::Zstd))
            .compression_level(options.compression_level)
            // No zstd worker threads: the recorder shares two cores with the control loop.
            .compression_threads(0)
            // Chunks are closed here, where each can be flushed (see the module docs).
            .chunk_size(None);
        let mcap = write_options.create(BufWriter::with_capacity(256 * 1024, file))?;
        Ok(Self {
            folder,
            file_name,
            mcap_path,
            mcap: Some(mcap),
            options,
            topics: Vec::new(),
            by_channel: HashMap::new(),
            schemas: HashMap::new(),
            chunk_bytes: 0,
            chunk_opened: None,
            chunks: 0,
            start_ns: None,
            end_ns: 0,
            count: 0,
        })
    }

    /// The bag folder.
    pub fn folder(&self) -> &Path {
        &self.folder
    }

    /// Adds a topic of type `T` with its schema from [`egtqc_msgs::schema_text`].
    ///
    /// # Errors
    /// [`BagError::DuplicateTopic`], [`BagError::Schema`] when the type's definition is not
    /// shipped, MCAP/I/O errors.
    pub fn add_topic<T: RosType>(&mut self, name: &str, qos: QosSummary) -> Result<TopicId> {
        let schema = egtqc_msgs::schema_text(T::TYPE_NAME).map_err(|source| BagError::Schema {
            type_name: T::TYPE_NAME.into(),
            source,
        })?;
        self.add_topic_raw(name, T::TYPE_NAME, &schema, &qos.to_yaml())
    }

    /// Adds a topic with an explicit type name, `ros2msg` schema text and QoS YAML (for
    /// types outside egtqc_msgs, e.g. when copying another bag).
    pub fn add_topic_raw(
        &mut self,
        name: &str,
        type_name: &str,
        schema_text: &str,
        qos_yaml: &str,
    ) -> Result<TopicId> {
        if self.topics.iter().any(|t| t.name == name) {
            return Err(BagError::DuplicateTopic(name.into()));
        }
        let mcap = self.mcap.as_mut().ok_or(BagError::Finished)?;
        let schema_id = match self.schemas.get(type_name) {
            Some(id) => *id,
            None => {
                let id = mcap.add_schema(type_name, "ros2msg", schema_text.as_bytes())?;
                self.schemas.insert(type_name.into(), id);
                id
            }
        };
        let metadata = BTreeMap::from([
            ("offered_qos_profiles".to_string(), qos_yaml.to_string()),
            ("topic_type_hash".to_string(), String::new()),
        ]);
        let channel = mcap.add_channel(schema_id, name, "cdr", &metadata)?;
        self.by_channel.insert(channel, self.topics.len());
        self.topics.push(Topic {
            name: name.into(),
            type_name: type_name.into(),
            qos_yaml: qos_yaml.into(),
            channel,
            count: 0,
            sequence: 0,
        });
        // Make the definitions durable on their own (see the module docs).
        self.close_chunk()?;
        Ok(TopicId(channel))
    }

    /// Serialises `msg` (CDR, little-endian) and writes it with `log_time_ns` as both log and
    /// publish time.
    pub fn write<T: RosType>(&mut self, topic: TopicId, log_time_ns: u64, msg: &T) -> Result<()> {
        let payload = cdr::encode(msg)?;
        self.write_serialized(topic, log_time_ns, &payload)
    }

    /// Writes an already serialised payload (encapsulation header + CDR body).
    pub fn write_serialized(
        &mut self,
        topic: TopicId,
        log_time_ns: u64,
        data: &[u8],
    ) -> Result<()> {
        let index = *self
            .by_channel
            .get(&topic.0)
            .ok_or(BagError::UnknownTopic(topic.0))?;
        let mcap = self.mcap.as_mut().ok_or(BagError::Finished)?;
        let t = &mut self.topics[index];
        let header = MessageHeader {
            channel_id: t.channel,
            sequence: t.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        mcap.write_to_known_channel(&header, data)?;
        t.sequence = t.sequence.wrapping_add(1);
        t.count += 1;
        self.count += 1;
        self.start_ns = Some(self.start_ns.map_or(log_time_ns, |s| s.min(log_time_ns)));
        self.end_ns = self.end_ns.max(log_time_ns);
        self.chunk_bytes += data.len() as u64 + MESSAGE_RECORD_OVERHEAD;
        let opened = *self.chunk_opened.get_or_insert_with(Instant::now);
        if self.chunk_bytes >= self.options.chunk_size
            || opened.elapsed() >= self.options.flush_interval
        {
            self.close_chunk()?;
        }
        Ok(())
    }

    /// Closes the open chunk if it is older than the flush interval; a recorder calls this
    /// while idle so a quiet topic still reaches the disk.
    pub fn flush_if_due(&mut self) -> Result<()> {
        match self.chunk_opened {
            Some(opened) if opened.elapsed() >= self.options.flush_interval => self.close_chunk(),
            _ => Ok(()),
        }
    }

    /// Closes the open chunk (if any) and flushes the file to the OS.
    pub fn close_chunk(&mut self) -> Result<()> {
        let mcap = self.mcap.as_mut().ok_or(BagError::Finished)?;
        mcap.flush()?;
        if self.chunk_opened.take().is_some() || self.chunk_bytes > 0 {
            self.chunks += 1;
        }
        self.chunk_bytes = 0;
        Ok(())
    }

    /// Messages written so far.
    pub fn message_count(&self) -> u64 {
        self.count
    }

    /// Writes the MCAP summary and footer, then metadata.yaml last: a bag with a metadata.yaml
    /// is complete.
    pub fn finish(mut self) -> Result<WriteSummary> {
        self.finish_inner()
    }

    fn finish_inner(&mut self) -> Result<WriteSummary> {
        let mut mcap = self.mcap.take().ok_or(BagError::Finished)?;
        let summary = mcap.finish()?;
        let chunks = summary
            .stats
            .as_ref()
            .map_or(self.chunks, |s| u64::from(s.chunk_count));
        let mut buffered = mcap.into_inner();
        std::io::Write::flush(&mut buffered).map_err(|e| BagError::io(&self.mcap_path, e))?;
        let file = buffered
            .into_inner()
            .map_err(|e| BagError::io(&self.mcap_path, e.into_error()))?;
        file.sync_all()
            .map_err(|e| BagError::io(&self.mcap_path, e))?;
        let file_bytes = std::fs::metadata(&self.mcap_path)
            .map_err(|e| BagError::io(&self.mcap_path, e))?
            .len();

        let start = self.start_ns.unwrap_or(0);
        let duration = self.end_ns.saturating_sub(start);
        let meta = BagMetadata {
            version: METADATA_VERSION,
            storage_identifier: "mcap".into(),
            duration: Nanoseconds {
                nanoseconds: duration as i64,
            },
            starting_time: Timestamp {
                nanoseconds_since_epoch: start as i64,
            },
            message_count: self.count,
            topics_with_message_count: self
                .topics
                .iter()
                .map(|t| TopicWithCount {
                    topic_metadata: TopicMetadata {
                        name: t.name.clone(),
                        type_name: t.type_name.clone(),
                        serialization_format: "cdr".into(),
                        offered_qos_profiles: t.qos_yaml.clone(),
                        type_description_hash: String::new(),
                    },
                    message_count: t.count,
                })
                .collect(),
            compression_format: String::new(),
            compression_mode: String::new(),
            relative_file_paths: vec![self.file_name.clone()],
            files: vec![FileInformation {
                path: self.file_name.clone(),
                starting_time: Timestamp {
                    nanoseconds_since_epoch: start as i64,
                },
                duration: Nanoseconds {
                    nanoseconds: duration as i64,
                },
                message_count: self.count,
            }],
            custom_data: None,
            ros_distro: self.options.ros_distro.clone(),
        };
        let meta_path = self.folder.join("metadata.yaml");
        std::fs::write(&meta_path, meta.to_yaml()).map_err(|e| BagError::io(&meta_path, e))?;
        Ok(WriteSummary {
            folder: self.folder.clone(),
            mcap_path: self.mcap_path.clone(),
            message_count: self.count,
            topics: self
                .topics
                .iter()
                .map(|t| (t.name.clone(), t.count))
                .collect(),
            chunks,
            file_bytes,
            start_ns: start,
            end_ns: self.end_ns,
        })
    }
}

impl Drop for BagWriter {
    fn drop(&mut self) {
        if self.mcap.is_some() {
            if let Err(e) = self.finish_inner() {
                tracing::warn!(folder = %self.folder.display(), "bag not finished cleanly: {e}");
            }
        }
    }
}
