//! Typed errors and warnings of the bag layer.
//!
//! Errors stop an operation; warnings describe data a reader could not recover but read past
//! (a corrupt chunk, a missing metadata.yaml), so a damaged bag still yields what is intact.

use std::path::PathBuf;

/// Why a bag operation failed.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// Reading or writing a file failed.
    #[error("{path}")]
    Io {
        /// The file (or `stdout`).
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// [`crate::BagWriter::create`] on a folder that holds files.
    #[error("bag folder {0} already exists and is not empty")]
    AlreadyExists(PathBuf),
    /// The bag folder has no `.mcap` file.
    #[error("{0} holds no .mcap file")]
    NoMcapFile(PathBuf),
    /// The file is empty or does not start with the MCAP magic.
    #[error("{path} is not an MCAP file: {reason}")]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// The mcap crate failed (writing, mostly: reading reports damage as warnings).
    #[error("MCAP")]
    Mcap(#[from] mcap::McapError),
    /// A type's `ros2msg` definition is not shipped or does not parse.
    #[error("schema of `{type_name}`")]
    Schema {
        /// `pkg/msg/Name`.
        type_name: String,
        /// Why.
        #[source]
        source: egtqc_msgs::SchemaError,
    },
    /// A topic name added twice to one writer.
    #[error("topic `{0}` was already added")]
    DuplicateTopic(String),
    /// A [`crate::TopicId`] this writer did not hand out.
    #[error("unknown topic id {0}")]
    UnknownTopic(u16),
    /// A message did not serialise.
    #[error("CDR encoding of `{type_name}`: {message}")]
    Encode {
        /// `pkg/msg/Name`.
        type_name: String,
        /// The encoder's message.
        message: String,
    },
    /// A payload did not match its type.
    #[error("CDR decoding of `{type_name}`: {message}")]
    Decode {
        /// `pkg/msg/Name`.
        type_name: String,
        /// The decoder's message.
        message: String,
    },
    /// A payload without a plain-CDR encapsulation header.
    #[error("payload is not CDR: {0}")]
    Encapsulation(String),
    /// [`crate::BagMessage::decode`] into a type other than the topic's.
    #[error("message of type `{actual}` decoded as `{requested}`")]
    TypeMismatch {
        /// The type asked for.
        requested: String,
        /// The topic's type.
        actual: String,
    },
    /// metadata.yaml is malformed or lacks required keys.
    #[error("metadata.yaml: {0}")]
    Metadata(String),
    /// The recorder's writer thread failed; the message says why.
    #[error("the recorder's writer thread stopped: {0}")]
    RecorderStopped(String),
    /// A write after [`crate::BagWriter::finish`].
    #[error("the bag was already finished")]
    Finished,
}

impl BagError {
    /// An I/O error on `path` (a file, or `"stdout"` for a stream).
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
}

/// A problem a reader worked around; the data it names is lost, the rest was read.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum BagWarning {
    /// The folder has no metadata.yaml (a recorder that never finished, or a copied .mcap).
    MissingMetadata {
        /// The bag folder.
        folder: PathBuf,
    },
    /// metadata.yaml exists but does not parse; the .mcap alone was used.
    BadMetadata {
        /// The parse error.
        reason: String,
    },
    /// The summary or footer is missing or unusable, so the file was scanned linearly.
    SummaryUnavailable {
        /// Why the summary was not used.
        reason: String,
    },
    /// A chunk whose bytes are damaged (CRC mismatch, bad compression); its messages are lost.
    ChunkLost {
        /// File offset of the chunk record.
        offset: u64,
        /// Messages the chunk's index said it held, when that index survived.
        messages: Option<u64>,
        /// The decoding error.
        reason: String,
    },
    /// Bytes the linear scan could not parse (a torn record at a crash, or damage that broke a
    /// record length) and skipped until the next intact chunk or the end of the file.
    BytesSkipped {
        /// File offset of the first byte skipped.
        offset: u64,
        /// Bytes skipped.
        length: u64,
        /// What was found there.
        reason: String,
    },
    /// The linear scan's tally of what it lost.
    Recovered {
        /// Intact chunks read.
        chunks_read: u64,
        /// Damaged chunks skipped.
        chunks_lost: u64,
        /// Records lost: in lost chunks (by their surviving indexes), unparsable, or of a
        /// channel whose definition was lost.
        records_lost: u64,
        /// Unparsable bytes skipped.
        bytes_skipped: u64,
    },
}

impl std::fmt::Display for BagWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::MissingMetadata { folder } => write!(
                f,
                "{} has no metadata.yaml; read the .mcap alone",
                folder.display()
            ),
            Self::BadMetadata { reason } => {
                write!(
                    f,
                    "metadata.yaml unreadable ({reason}); read the .mcap alone"
                )
            }
            Self::SummaryUnavailable { reason } => {
                write!(f, "no usable summary ({reason}); scanned the file linearly")
            }
            Self::ChunkLost {
                offset,
                messages,
                reason,
            } => {
                write!(f, "chunk at byte {offset} lost ({reason})")?;
                if let Some(n) = messages {
                    write!(f, ", {n} messages")?;
                }
                Ok(())
            }
            Self::BytesSkipped {
                offset,
                length,
                reason,
            } => write!(f, "skipped {length} bytes at {offset}: {reason}"),
            Self::Recovered {
                chunks_read,
                chunks_lost,
                records_lost,
                bytes_skipped,
            } => write!(
                f,
                "recovered {chunks_read} chunks; lost {chunks_lost} chunks, {records_lost} \
                 records and {bytes_skipped} unparsed bytes"
            ),
        }
    }
}

/// The bag layer's result type.
pub type Result<T, E = BagError> = std::result::Result<T, E>;
