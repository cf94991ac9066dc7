//! rosbag2's `metadata.yaml`: parsed with a real YAML parser (rosbag2 and other tools emit
//! quoted scalars folded over lines, either key order, optional fields by version) and written
//! in the layout rosbag2 itself writes, so `ros2 bag info` and rosbags accept our bags.

use super::error::{BagError, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The metadata.yaml version we write (rosbag2 Jazzy and later).
pub const METADATA_VERSION: u32 = 8;

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Nanoseconds {
    #[serde(default)]
    pub nanoseconds: i64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Timestamp {
    #[serde(default)]
    pub nanoseconds_since_epoch: i64,
}

/// `topic_metadata` of one topic.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TopicMetadata {
    pub name: String,
    #[serde(rename = "type")]
    pub type_name: String,
    #[serde(default)]
    pub serialization_format: String,
    /// The QoS YAML text (older bags store a string, newer ones may store the list itself).
    #[serde(default, deserialize_with = "qos_text")]
    pub offered_qos_profiles: String,
    #[serde(default)]
    pub type_description_hash: String,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TopicWithCount {
    pub topic_metadata: TopicMetadata,
    #[serde(default)]
    pub message_count: u64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FileInformation {
    pub path: String,
    #[serde(default)]
    pub starting_time: Timestamp,
    #[serde(default)]
    pub duration: Nanoseconds,
    #[serde(default)]
    pub message_count: u64,
}

/// `rosbag2_bagfile_information`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BagMetadata {
    pub version: u32,
    pub storage_identifier: String,
    #[serde(default)]
    pub duration: Nanoseconds,
    #[serde(default)]
    pub starting_time: Timestamp,
    #[serde(default)]
    pub message_count: u64,
    #[serde(default)]
    pub topics_with_message_count: Vec<TopicWithCount>,
    #[serde(default)]
    pub compression_format: String,
    #[serde(default)]
    pub compression_mode: String,
    #[serde(default)]
    pub relative_file_paths: Vec<String>,
    #[serde(default)]
    pub files: Vec<FileInformation>,
    #[serde(default)]
    pub custom_data: Option<BTreeMap<String, String>>,
    #[serde(default)]
    pub ros_distro: String,
}

#[derive(Deserialize)]
struct MetadataFile {
    rosbag2_bagfile_information: BagMetadata,
}

fn qos_text<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<String, D::Error> {
    let value = serde_yaml::Value::deserialize(d)?;
    Ok(match value {
        serde_yaml::Value::String(s) => s,
        serde_yaml::Value::Null => String::new(),
        other => serde_yaml::to_string(&other)
            .map_err(serde::de::Error::custom)?
            .trim_end()
            .to_string(),
    })
}

impl BagMetadata {
    /// Parses metadata.yaml text.
    ///
    /// # Errors
    /// [`BagError::Metadata`] when the YAML is malformed or lacks the required keys.
    pub fn parse(text: &str) -> Result<Self> {
        serde_yaml::from_str::<MetadataFile>(text)
            .map(|f| f.rosbag2_bagfile_information)
            .map_err(|e| BagError::Metadata(e.to_string()))
    }

    /// The YAML rosbag2 writes: its key order, block style, QoS text as a quoted scalar.
    pub fn to_yaml(&self) -> String {
        // JSON string syntax is a valid YAML double-quoted scalar: escapes are the same.
        let q = |s: &str| serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into());
        let mut y = String::from("rosbag2_bagfile_information:\n");
        let mut line = |indent: usize, text: String| {
            y.push_str(&" ".repeat(indent));
            y.push_str(&text);
            y.push('\n');
        };
        line(2, format!("version: {}", self.version));
        line(
            2,
            format!("storage_identifier: {}", self.storage_identifier),
        );
        line(2, "duration:".into());
        line(4, format!("nanoseconds: {}", self.duration.nanoseconds));
        line(2, "starting_time:".into());
        line(
            4,
            format!(
                "nanoseconds_since_epoch: {}",
                self.starting_time.nanoseconds_since_epoch
            ),
        );
        line(2, format!("message_count: {}", self.message_count));
        if self.topics_with_message_count.is_empty() {
            line(2, "topics_with_message_count: []".into());
        } else {
            line(2, "topics_with_message_count:".into());
        }
        for t in &self.topics_with_message_count {
            let m = &t.topic_metadata;
            line(4, "- topic_metadata:".into());
            line(8, format!("name: {}", m.name));
            line(8, format!("type: {}", m.type_name));
            line(
                8,
                format!("serialization_format: {}", m.serialization_format),
            );
            line(
                8,
                format!("offered_qos_profiles: {}", q(&m.offered_qos_profiles)),
            );
            line(
                8,
                format!("type_description_hash: {}", q(&m.type_description_hash)),
            );
            line(6, format!("message_count: {}", t.message_count));
        }
        line(
            2,
            format!("compression_format: {}", q(&self.compression_format)),
        );
        line(
            2,
            format!("compression_mode: {}", q(&self.compression_mode)),
        );
        line(2, "relative_file_paths:".into());
        for p in &self.relative_file_paths {
            line(4, format!("- {p}"));
        }
        line(2, "files:".into());
        for f in &self.files {
            line(4, format!("- path: {}", f.path));
            line(6, "starting_time:".into());
            line(
                8,
                format!(
                    "nanoseconds_since_epoch: {}",
                    f.starting_time.nanoseconds_since_epoch
                ),
            );
            line(6, "duration:".into());
            line(8, format!("nanoseconds: {}", f.duration.nanoseconds));
            line(6, format!("message_count: {}", f.message_count));
        }
        match &self.custom_data {
            Some(map) if !map.is_empty() => {
                line(2, "custom_data:".into());
                for (k, v) in map {
                    line(4, format!("{k}: {}", q(v)));
                }
            }
            _ => line(2, "custom_data: ~".into()),
        }
        line(2, format!("ros_distro: {}", self.ros_distro));
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_yaml_parses_back_equal() {
        let meta = BagMetadata {
            version: METADATA_VERSION,
            storage_identifier: "mcap".into(),
            duration: Nanoseconds { nanoseconds: 5 },
            starting_time: Timestamp {
                nanoseconds_since_epoch: 1_700_000_000_000_000_000,
            },
            message_count: 3,
            topics_with_message_count: vec![TopicWithCount {
                topic_metadata: TopicMetadata {
                    name: "/a".into(),
                    type_name: "std_msgs/msg/Header".into(),
                    serialization_format: "cdr".into(),
                    offered_qos_profiles: super::super::QosSummary::default().to_yaml(),
                    type_description_hash: String::new(),
                },
                message_count: 3,
            }],
            relative_file_paths: vec!["b_0.mcap".into()],
            files: vec![FileInformation {
                path: "b_0.mcap".into(),
                message_count: 3,
                ..Default::default()
            }],
            custom_data: Some(BTreeMap::from([("k".to_string(), "v: x".to_string())])),
            ros_distro: "kilted".into(),
            ..Default::default()
        };
        assert_eq!(BagMetadata::parse(&meta.to_yaml()).unwrap(), meta);
    }

    #[test]
    fn malformed_yaml_is_a_typed_error() {
        assert!(matches!(
            BagMetadata::parse("rosbag2_bagfile_information: [1, 2"),
            Err(BagError::Metadata(_))
        ));
        assert!(matches!(
            BagMetadata::parse("other: 1\n"),
            Err(BagError::Metadata(_))
        ));
    }
}
