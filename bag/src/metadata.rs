//! rosbag2's `metadata.yaml`: parsed with a real YAML parser (yaml-rust2: rosbag2 and other
//! tools emit quoted scalars folded over lines, flow styles, either key order, optional fields
//! by version) and written through its emitter in the key order rosbag2 itself writes, so
//! `ros2 bag info` and rosbags accept our bags.

use super::error::{BagError, Result};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;
use yaml_rust2::parser::{Event, Parser};
use yaml_rust2::yaml::Hash;
use yaml_rust2::{Yaml, YamlLoader};

/// Deepest nesting of sequences and mappings a metadata.yaml may have (rosbag2 writes 5).
const MAX_DEPTH: usize = 256;

/// Checks what yaml-rust2's loader would choke on, with a pull parse that neither recurses
/// nor copies: nesting past [`MAX_DEPTH`] (its loader recurses once per level, and 20 000
/// nested `- ` overflowed the stack) and aliases expanding past about twice the text's size
/// in nodes (its loader copies each alias, so anchors listing anchors grow exponentially).
/// Found by review after the issue-17 fuzzing crashed the launch crate's YAML reader the
/// first way; a syntax error is reported as the loader would.
fn check_shape(text: &str) -> Result<()> {
    let budget = text.len().saturating_mul(2).saturating_add(1024);
    let mut parser = Parser::new_from_str(text);
    let (mut nodes, mut open) = (0usize, Vec::new());
    let mut sizes: HashMap<usize, usize> = HashMap::new();
    loop {
        let (event, _) = parser
            .next_token()
            .map_err(|e| BagError::Metadata(e.to_string()))?;
        match event {
            Event::StreamEnd => return Ok(()),
            Event::DocumentStart => sizes.clear(),
            Event::Scalar(_, _, anchor, _) => {
                nodes += 1;
                if anchor > 0 {
                    sizes.insert(anchor, 1);
                }
            }
            Event::SequenceStart(anchor, _) | Event::MappingStart(anchor, _) => {
                if open.len() >= MAX_DEPTH {
                    return Err(BagError::Metadata(format!(
                        "nested deeper than {MAX_DEPTH} levels"
                    )));
                }
                open.push((anchor, nodes));
                nodes += 1;
            }
            Event::SequenceEnd | Event::MappingEnd => {
                if let Some((anchor, start)) = open.pop() {
                    if anchor > 0 {
                        sizes.insert(anchor, nodes - start);
                    }
                }
            }
            Event::Alias(id) => nodes = nodes.saturating_add(*sizes.get(&id).unwrap_or(&1)),
            _ => {}
        }
        if nodes > budget {
            return Err(BagError::Metadata(format!(
                "aliases expand the file past {budget} nodes"
            )));
        }
    }
}

/// The metadata.yaml version we write (rosbag2 Jazzy and later).
pub const METADATA_VERSION: u32 = 8;

/// A duration (`{nanoseconds: N}`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Nanoseconds {
    /// The duration in nanoseconds.
    #[serde(default)]
    pub nanoseconds: i64,
}

/// A point in time (`{nanoseconds_since_epoch: N}`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Timestamp {
    /// Nanoseconds since the Unix epoch.
    #[serde(default)]
    pub nanoseconds_since_epoch: i64,
}

/// `topic_metadata` of one topic.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TopicMetadata {
    /// The topic name.
    pub name: String,
    /// `pkg/msg/Name`.
    #[serde(rename = "type")]
    pub type_name: String,
    /// `cdr` for every bag here.
    #[serde(default)]
    pub serialization_format: String,
    /// The QoS YAML text (older bags store a string, newer ones may store the list itself,
    /// which [`BagMetadata::parse`] turns back into its YAML text).
    #[serde(default)]
    pub offered_qos_profiles: String,
    /// `RIHS01_…` type hash (empty when unknown, or before metadata version 8).
    #[serde(default)]
    pub type_description_hash: String,
}

/// One entry of `topics_with_message_count`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TopicWithCount {
    /// The topic.
    pub topic_metadata: TopicMetadata,
    /// Its messages in the bag.
    #[serde(default)]
    pub message_count: u64,
}

/// One entry of `files`: a storage file of the bag.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FileInformation {
    /// Relative to the bag folder.
    pub path: String,
    /// Log time of its first message.
    #[serde(default)]
    pub starting_time: Timestamp,
    /// From its first to its last message.
    #[serde(default)]
    pub duration: Nanoseconds,
    /// Messages in the file.
    #[serde(default)]
    pub message_count: u64,
}

/// `rosbag2_bagfile_information`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BagMetadata {
    /// The metadata format version (rosbag2 writes 4 to 9 depending on the release).
    pub version: u32,
    /// The storage plugin (`mcap`, or `sqlite3`).
    pub storage_identifier: String,
    /// From the first to the last message.
    #[serde(default)]
    pub duration: Nanoseconds,
    /// Log time of the first message.
    #[serde(default)]
    pub starting_time: Timestamp,
    /// Messages in the bag.
    #[serde(default)]
    pub message_count: u64,
    /// Every topic, with its message count.
    #[serde(default)]
    pub topics_with_message_count: Vec<TopicWithCount>,
    /// Whole-file compression (`zstd`), empty for none (our chunks compress inside the MCAP).
    #[serde(default)]
    pub compression_format: String,
    /// `FILE`, `MESSAGE`, or empty.
    #[serde(default)]
    pub compression_mode: String,
    /// The storage files, relative to the bag folder.
    #[serde(default)]
    pub relative_file_paths: Vec<String>,
    /// Per-file details (metadata version 5 and later).
    #[serde(default)]
    pub files: Vec<FileInformation>,
    /// User key/value pairs (`~` in the file when absent).
    #[serde(default)]
    pub custom_data: Option<BTreeMap<String, String>>,
    /// The ROS distribution that wrote the bag.
    #[serde(default)]
    pub ros_distro: String,
}

/// A failed read of `path` (the dotted key path, for the error message).
fn bad(path: &str, what: &str) -> BagError {
    BagError::Metadata(format!("{path}: {what}"))
}

/// The value of `key` in the mapping `map`; `None` when absent or `~`.
fn field<'a>(map: &'a Yaml, key: &str) -> Option<&'a Yaml> {
    map.as_hash()?
        .get(&Yaml::String(key.to_string()))
        .filter(|v| !v.is_null())
}

/// A scalar as text: plain scalars that YAML resolved to a number or a boolean come back as
/// written (`name: 1` is the string `1` here).
fn scalar_text(value: &Yaml) -> Option<String> {
    match value {
        Yaml::String(s) | Yaml::Real(s) => Some(s.clone()),
        Yaml::Integer(i) => Some(i.to_string()),
        Yaml::Boolean(b) => Some(b.to_string()),
        Yaml::Null => Some(String::new()),
        _ => None,
    }
}

/// YAML text of a node (a QoS list stored as a list, not as a string).
fn yaml_text(value: &Yaml) -> String {
    let mut out = String::new();
    emit_value(&mut out, value, 0, true);
    out
}

/// Plain scalars we write unquoted: the characters of ROS names, types, hashes and file
/// names, starting with a letter, `/` or `_`, and not a word some YAML reader takes for a
/// boolean or null. Everything else is double-quoted.
fn plain_ok(s: &str) -> bool {
    const WORDS: [&str; 25] = [
        "true", "True", "TRUE", "false", "False", "FALSE", "null", "Null", "NULL", "y", "Y", "yes",
        "Yes", "YES", "n", "N", "no", "No", "NO", "on", "On", "ON", "off", "Off", "OFF",
    ];
    s.starts_with(|c: char| c.is_ascii_alphabetic() || c == '/' || c == '_')
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '/' | '.' | '-' | '~' | '+'))
        && !WORDS.contains(&s)
        && matches!(Yaml::from_str(s), Yaml::String(_))
}

/// `s` as a YAML scalar: plain when [`plain_ok`], else double-quoted with every character
/// YAML does not allow raw (C0 and C1 controls, DEL, U+2028/9, the BOM) escaped the way JSON
/// escapes them, which is also valid YAML.
fn emit_string(out: &mut String, s: &str) {
    if plain_ok(s) {
        out.push_str(s);
        return;
    }
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\t' => out.push_str("\\t"),
            '\r' => out.push_str("\\r"),
            '\0'..='\u{1f}' | '\u{7f}'..='\u{9f}' | '\u{2028}' | '\u{2029}' | '\u{feff}' => {
                let _ = write!(out, "\\u{:04x}", u32::from(c));
            }
            c => out.push(c),
        }
    }
    out.push('"');
}

fn emit_scalar(out: &mut String, value: &Yaml) {
    match value {
        Yaml::String(s) => emit_string(out, s),
        Yaml::Integer(i) => out.push_str(&i.to_string()),
        Yaml::Real(s) => out.push_str(s),
        Yaml::Boolean(b) => out.push_str(if *b { "true" } else { "false" }),
        // Collections are not scalars; as keys (never written here) they degrade to null.
        _ => out.push('~'),
    }
}

fn newline(out: &mut String, indent: usize) {
    out.push('\n');
    out.extend(std::iter::repeat_n(' ', indent));
}

/// Writes `value` in block style, the layout rosbag2 (yaml-cpp) writes: mapping entries at
/// `indent`, sequence items two further in, a mapping inside a sequence item starting on the
/// item's line. `inline` means the first entry continues the current line.
fn emit_value(out: &mut String, value: &Yaml, indent: usize, inline: bool) {
    match value {
        Yaml::Hash(h) if !h.is_empty() => {
            for (i, (k, v)) in h.iter().enumerate() {
                if i > 0 || !inline {
                    newline(out, indent);
                }
                emit_scalar(out, k);
                out.push(':');
                emit_child(out, v, indent);
            }
        }
        Yaml::Array(a) if !a.is_empty() => {
            for (i, item) in a.iter().enumerate() {
                if i > 0 || !inline {
                    newline(out, indent);
                }
                // A mapping or sequence item starts on the dash's line (compact notation).
                out.push_str("- ");
                emit_value(out, item, indent + 2, true);
            }
        }
        Yaml::Hash(_) => out.push_str("{}"),
        Yaml::Array(_) => out.push_str("[]"),
        scalar => emit_scalar(out, scalar),
    }
}

/// The value of a mapping entry whose key was written at `indent`.
fn emit_child(out: &mut String, value: &Yaml, indent: usize) {
    match value {
        Yaml::Hash(h) if !h.is_empty() => emit_value(out, value, indent + 2, false),
        Yaml::Array(a) if !a.is_empty() => emit_value(out, value, indent + 2, false),
        _ => {
            out.push(' ');
            emit_value(out, value, indent, true);
        }
    }
}

/// One mapping of the file, with its key path for error messages.
struct Node<'a> {
    yaml: &'a Yaml,
    path: String,
}

impl<'a> Node<'a> {
    fn new(yaml: &'a Yaml, path: String) -> Result<Self> {
        if yaml.as_hash().is_none() {
            return Err(bad(&path, "expected a mapping"));
        }
        Ok(Self { yaml, path })
    }

    fn key_path(&self, key: &str) -> String {
        format!("{}.{key}", self.path)
    }

    fn required(&self, key: &str) -> Result<&'a Yaml> {
        field(self.yaml, key).ok_or_else(|| bad(&self.path, &format!("missing `{key}`")))
    }

    fn child(&self, key: &str) -> Result<Option<Node<'a>>> {
        field(self.yaml, key)
            .map(|v| Node::new(v, self.key_path(key)))
            .transpose()
    }

    fn text_of(&self, key: &str, value: &Yaml) -> Result<String> {
        scalar_text(value).ok_or_else(|| bad(&self.key_path(key), "expected a string"))
    }

    fn text(&self, key: &str) -> Result<String> {
        field(self.yaml, key).map_or(Ok(String::new()), |v| self.text_of(key, v))
    }

    fn required_text(&self, key: &str) -> Result<String> {
        self.text_of(key, self.required(key)?)
    }

    fn int_of<T: TryFrom<i64> + std::str::FromStr>(&self, key: &str, value: &Yaml) -> Result<T> {
        let parsed = match value {
            Yaml::Integer(i) => T::try_from(*i).ok(),
            // Beyond i64 (a u64 count), or quoted.
            Yaml::Real(s) | Yaml::String(s) => s.trim().parse().ok(),
            _ => None,
        };
        parsed.ok_or_else(|| {
            bad(
                &self.key_path(key),
                &format!("expected an integer in range, got {value:?}"),
            )
        })
    }

    fn int<T: TryFrom<i64> + std::str::FromStr + Default>(&self, key: &str) -> Result<T> {
        field(self.yaml, key).map_or(Ok(T::default()), |v| self.int_of(key, v))
    }

    fn required_int<T: TryFrom<i64> + std::str::FromStr>(&self, key: &str) -> Result<T> {
        self.int_of(key, self.required(key)?)
    }

    /// A sequence (absent or `~`: empty).
    fn list(&self, key: &str) -> Result<Vec<(String, &'a Yaml)>> {
        match field(self.yaml, key) {
            None => Ok(Vec::new()),
            Some(Yaml::Array(items)) => Ok(items
                .iter()
                .enumerate()
                .map(|(i, item)| (format!("{}[{i}]", self.key_path(key)), item))
                .collect()),
            Some(_) => Err(bad(&self.key_path(key), "expected a sequence")),
        }
    }

    fn nanoseconds(&self, key: &str) -> Result<Nanoseconds> {
        Ok(match self.child(key)? {
            Some(n) => Nanoseconds {
                nanoseconds: n.int("nanoseconds")?,
            },
            None => Nanoseconds::default(),
        })
    }

    fn timestamp(&self, key: &str) -> Result<Timestamp> {
        Ok(match self.child(key)? {
            Some(n) => Timestamp {
                nanoseconds_since_epoch: n.int("nanoseconds_since_epoch")?,
            },
            None => Timestamp::default(),
        })
    }
}

fn topic_with_count(node: &Node<'_>) -> Result<TopicWithCount> {
    let m = Node::new(
        node.required("topic_metadata")?,
        node.key_path("topic_metadata"),
    )?;
    let offered_qos_profiles = match field(m.yaml, "offered_qos_profiles") {
        None => String::new(),
        Some(v @ (Yaml::Array(_) | Yaml::Hash(_))) => yaml_text(v),
        Some(v) => m.text_of("offered_qos_profiles", v)?,
    };
    Ok(TopicWithCount {
        topic_metadata: TopicMetadata {
            name: m.required_text("name")?,
            type_name: m.required_text("type")?,
            serialization_format: m.text("serialization_format")?,
            offered_qos_profiles,
            type_description_hash: m.text("type_description_hash")?,
        },
        message_count: node.int("message_count")?,
    })
}

fn file_information(node: &Node<'_>) -> Result<FileInformation> {
    Ok(FileInformation {
        path: node.required_text("path")?,
        starting_time: node.timestamp("starting_time")?,
        duration: node.nanoseconds("duration")?,
        message_count: node.int("message_count")?,
    })
}

/// `key: value` pairs in order, as a YAML mapping.
fn mapping<const N: usize>(entries: [(&str, Yaml); N]) -> Yaml {
    let mut hash = Hash::new();
    for (k, v) in entries {
        hash.insert(Yaml::String(k.to_string()), v);
    }
    Yaml::Hash(hash)
}

fn string(s: &str) -> Yaml {
    Yaml::String(s.to_string())
}

fn signed(v: i64) -> Yaml {
    Yaml::Integer(v)
}

/// YAML integers are i64; a larger count is written as its digits all the same.
fn unsigned(v: u64) -> Yaml {
    i64::try_from(v).map_or_else(|_| Yaml::Real(v.to_string()), Yaml::Integer)
}

fn nanoseconds(n: &Nanoseconds) -> Yaml {
    mapping([("nanoseconds", signed(n.nanoseconds))])
}

fn timestamp(t: &Timestamp) -> Yaml {
    mapping([("nanoseconds_since_epoch", signed(t.nanoseconds_since_epoch))])
}

impl BagMetadata {
    /// Parses metadata.yaml text. Unknown keys are ignored; absent optional ones default.
    ///
    /// # Errors
    /// [`BagError::Metadata`] when the YAML is malformed, lacks a required key (`version`,
    /// `storage_identifier`, a topic's `name` and `type`, a file's `path`) or holds a value of
    /// the wrong kind.
    pub fn parse(text: &str) -> Result<Self> {
        check_shape(text)?;
        let docs =
            YamlLoader::load_from_str(text).map_err(|e| BagError::Metadata(e.to_string()))?;
        let root = docs
            .first()
            .ok_or_else(|| BagError::Metadata("the file is empty".into()))?;
        let root = Node::new(root, "metadata.yaml".into())?;
        let info = Node::new(
            root.required("rosbag2_bagfile_information")?,
            "rosbag2_bagfile_information".into(),
        )?;
        let topics_with_message_count = info
            .list("topics_with_message_count")?
            .into_iter()
            .map(|(path, item)| topic_with_count(&Node::new(item, path)?))
            .collect::<Result<_>>()?;
        let relative_file_paths = info
            .list("relative_file_paths")?
            .into_iter()
            .map(|(path, item)| scalar_text(item).ok_or_else(|| bad(&path, "expected a string")))
            .collect::<Result<_>>()?;
        let files = info
            .list("files")?
            .into_iter()
            .map(|(path, item)| file_information(&Node::new(item, path)?))
            .collect::<Result<_>>()?;
        let custom_data = info
            .child("custom_data")?
            .map(|node| {
                let hash = node.yaml.as_hash().into_iter().flatten();
                hash.map(|(k, v)| {
                    let key =
                        scalar_text(k).ok_or_else(|| bad(&node.path, "expected string keys"))?;
                    let value = node.text_of(&key, v)?;
                    Ok((key, value))
                })
                .collect::<Result<BTreeMap<_, _>>>()
            })
            .transpose()?;
        Ok(Self {
            version: info.required_int("version")?,
            storage_identifier: info.required_text("storage_identifier")?,
            duration: info.nanoseconds("duration")?,
            starting_time: info.timestamp("starting_time")?,
            message_count: info.int("message_count")?,
            topics_with_message_count,
            compression_format: info.text("compression_format")?,
            compression_mode: info.text("compression_mode")?,
            relative_file_paths,
            files,
            custom_data,
            ros_distro: info.text("ros_distro")?,
        })
    }

    /// The YAML rosbag2 writes: its key order, block style, the QoS text as a double-quoted
    /// scalar; strings that would read back as another type (`""`, `true`, `8`) are quoted.
    pub fn to_yaml(&self) -> String {
        let topics = self
            .topics_with_message_count
            .iter()
            .map(|t| {
                let m = &t.topic_metadata;
                mapping([
                    (
                        "topic_metadata",
                        mapping([
                            ("name", string(&m.name)),
                            ("type", string(&m.type_name)),
                            ("serialization_format", string(&m.serialization_format)),
                            ("offered_qos_profiles", string(&m.offered_qos_profiles)),
                            ("type_description_hash", string(&m.type_description_hash)),
                        ]),
                    ),
                    ("message_count", unsigned(t.message_count)),
                ])
            })
            .collect();
        let files = self
            .files
            .iter()
            .map(|f| {
                mapping([
                    ("path", string(&f.path)),
                    ("starting_time", timestamp(&f.starting_time)),
                    ("duration", nanoseconds(&f.duration)),
                    ("message_count", unsigned(f.message_count)),
                ])
            })
            .collect();
        let custom_data = match &self.custom_data {
            Some(map) => {
                let mut hash = Hash::new();
                for (k, v) in map {
                    hash.insert(string(k), string(v));
                }
                Yaml::Hash(hash)
            }
            None => Yaml::Null,
        };
        let doc = mapping([(
            "rosbag2_bagfile_information",
            mapping([
                ("version", unsigned(u64::from(self.version))),
                ("storage_identifier", string(&self.storage_identifier)),
                ("duration", nanoseconds(&self.duration)),
                ("starting_time", timestamp(&self.starting_time)),
                ("message_count", unsigned(self.message_count)),
                ("topics_with_message_count", Yaml::Array(topics)),
                ("compression_format", string(&self.compression_format)),
                ("compression_mode", string(&self.compression_mode)),
                (
                    "relative_file_paths",
                    Yaml::Array(self.relative_file_paths.iter().map(|p| string(p)).collect()),
                ),
                ("files", Yaml::Array(files)),
                ("custom_data", custom_data),
                ("ros_distro", string(&self.ros_distro)),
            ]),
        )]);
        let mut out = String::new();
        emit_value(&mut out, &doc, 0, true);
        out.push('\n');
        out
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

    /// Found by review while fuzzing (issue 17): a metadata.yaml of 20 000 nested `- ` (40 kB) overflowed
    /// the stack in yaml-rust2's loader, and anchors listing anchors (billion laughs) made it
    /// copy 10^10 nodes. Both are now typed errors, before the loader runs.
    #[test]
    fn hostile_shapes_are_refused_before_loading() {
        let deep = format!("{}1\n", "- ".repeat(20_000));
        let err = BagMetadata::parse(&deep).unwrap_err().to_string();
        assert!(err.contains("nested deeper than 256"), "{err}");
        let mut laughs = String::from("a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n");
        for i in 1..10 {
            let refs = vec![format!("*a{}", i - 1); 10].join(", ");
            laughs.push_str(&format!("a{i}: &a{i} [{refs}]\n"));
        }
        let err = BagMetadata::parse(&laughs).unwrap_err().to_string();
        assert!(err.contains("aliases expand"), "{err}");
    }
}
