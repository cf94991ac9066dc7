//! `egtqc bag info`: a bag's summary as a table (like `ros2 bag info`) or JSON.

use super::error::BagWarning;
use super::reader::{BagReader, TopicInfo};
use std::fmt;

/// What `bag info` shows.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BagInfo {
    /// The path given (folder or `.mcap`).
    pub path: String,
    /// The `.mcap` read.
    pub mcap_file: String,
    /// Its size in bytes.
    pub size_bytes: u64,
    /// The storage format (always `mcap`).
    pub storage: &'static str,
    /// The MCAP header's profile (`ros2`).
    pub profile: String,
    /// The library that wrote the file.
    pub library: String,
    /// Whether the summary was usable (false: recovered by the linear scan).
    pub indexed: bool,
    /// Whether a readable metadata.yaml was found.
    pub metadata_yaml: bool,
    /// Messages in the bag.
    pub message_count: u64,
    /// Log time of the first message.
    pub start_ns: u64,
    /// Log time of the last message.
    pub end_ns: u64,
    /// From the first to the last message, in seconds.
    pub duration_s: f64,
    /// Chunks in the file.
    pub chunk_count: u64,
    /// Chunk compressions (`zstd`, `lz4`, `none`).
    pub compression: Vec<String>,
    /// Every topic.
    pub topics: Vec<TopicInfo>,
    /// What opening the bag worked around.
    pub warnings: Vec<BagWarning>,
}

impl BagInfo {
    /// The summary of an opened bag; `path` is the path the user gave.
    pub fn from_reader(reader: &BagReader, path: &str) -> Self {
        let (start_ns, end_ns) = reader.time_range();
        let (profile, library) = reader.profile();
        Self {
            path: path.to_string(),
            mcap_file: reader.mcap_path().display().to_string(),
            size_bytes: reader.file_bytes(),
            storage: "mcap",
            profile: profile.into(),
            library: library.into(),
            indexed: reader.is_indexed(),
            metadata_yaml: reader.metadata().is_some(),
            message_count: reader.message_count(),
            start_ns,
            end_ns,
            duration_s: end_ns.saturating_sub(start_ns) as f64 * 1e-9,
            chunk_count: reader.chunk_count(),
            compression: reader
                .compression()
                .iter()
                .map(|c| {
                    if c.is_empty() {
                        "none".into()
                    } else {
                        c.clone()
                    }
                })
                .collect(),
            topics: reader.topics().iter().map(|t| (**t).clone()).collect(),
            warnings: reader.warnings().to_vec(),
        }
    }
}

fn stamp(ns: u64) -> String {
    format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
}

impl fmt::Display for BagInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "Files:             {}", self.mcap_file)?;
        writeln!(
            f,
            "Bag size:          {:.1} KiB ({} bytes)",
            self.size_bytes as f64 / 1024.0,
            self.size_bytes
        )?;
        writeln!(
            f,
            "Storage id:        {} (profile {:?}, written by {:?})",
            self.storage, self.profile, self.library
        )?;
        writeln!(f, "Duration:          {:.9}s", self.duration_s)?;
        writeln!(f, "Start:             {}", stamp(self.start_ns))?;
        writeln!(f, "End:               {}", stamp(self.end_ns))?;
        writeln!(f, "Messages:          {}", self.message_count)?;
        writeln!(
            f,
            "Chunks:            {} ({})",
            self.chunk_count,
            self.compression.join(", ")
        )?;
        writeln!(
            f,
            "Index:             {}",
            if self.indexed {
                "summary"
            } else {
                "linear scan (no usable summary)"
            }
        )?;
        let width = self.topics.iter().map(|t| t.name.len()).max().unwrap_or(0);
        for (i, t) in self.topics.iter().enumerate() {
            writeln!(
                f,
                "{} {:width$} | Type: {} | Count: {} | Serialization Format: {}",
                if i == 0 {
                    "Topic information:"
                } else {
                    "                  "
                },
                t.name,
                t.type_name,
                t.message_count,
                t.message_encoding
            )?;
        }
        for w in &self.warnings {
            writeln!(f, "Warning:           {w}")?;
        }
        Ok(())
    }
}
