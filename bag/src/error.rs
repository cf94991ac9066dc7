//! Typed errors and warnings of the bag layer.
//!
//! Errors stop an operation; warnings describe data a reader could not recover but read past
//! (a corrupt chunk, a missing metadata.yaml), so a damaged bag still yields what is intact.

use std::path::PathBuf;

/// Why a bag operation failed.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("bag folder {0} already exists and is not empty")]
    AlreadyExists(PathBuf),
    #[error("{0} holds no .mcap file")]
    NoMcapFile(PathBuf),
    #[error("{path} is not an MCAP file: {reason}")]
    NotMcap { path: PathBuf, reason: String },
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("schema of `{type_name}`: {source}")]
    Schema {
        type_name: String,
        #[source]
        source: egtqc_msgs::SchemaError,
    },
    #[error("topic `{0}` was already added")]
    DuplicateTopic(String),
    #[error("unknown topic id {0}")]
    UnknownTopic(u16),
    #[error("CDR encoding of `{type_name}`: {message}")]
    Encode { type_name: String, message: String },
    #[error("CDR decoding of `{type_name}`: {message}")]
    Decode { type_name: String, message: String },
    #[error("payload is not CDR: {0}")]
    Encapsulation(String),
    #[error("message of type `{actual}` decoded as `{requested}`")]
    TypeMismatch { requested: String, actual: String },
    #[error("metadata.yaml: {0}")]
    Metadata(String),
    #[error("the recorder's writer thread stopped: {0}")]
    RecorderStopped(String),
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
    MissingMetadata { folder: PathBuf },
    /// metadata.yaml exists but does not parse; the .mcap alone was used.
    BadMetadata { reason: String },
    /// The summary or footer is missing or unusable, so the file was scanned linearly.
    SummaryUnavailable { reason: String },
    /// A chunk whose bytes are damaged (CRC mismatch, bad compression); its messages are lost.
    ChunkLost {
        offset: u64,
        /// Messages the chunk's index said it held, when that index survived.
        messages: Option<u64>,
        reason: String,
    },
    /// Bytes the linear scan could not parse (a torn record at a crash, or damage that broke a
    /// record length) and skipped until the next intact chunk or the end of the file.
    BytesSkipped {
        offset: u64,
        length: u64,
        reason: String,
    },
    /// The linear scan's tally of what it lost.
    Recovered {
        chunks_read: u64,
        chunks_lost: u64,
        records_lost: u64,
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

pub type Result<T, E = BagError> = std::result::Result<T, E>;
