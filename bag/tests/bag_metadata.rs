//! metadata.yaml over yaml-rust2: the real rosbag2 files parse, ours read back equal and in
//! rosbag2's own layout, files written by the earlier serde_yaml-era writer still load, and
//! malformed ones give typed errors.

use egtqc_bag::metadata::{
    BagMetadata, FileInformation, Nanoseconds, Timestamp, TopicMetadata, TopicWithCount,
};
use egtqc_bag::{BagError, QosSummary};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/rosbag2")
        .join(name)
        .join("metadata.yaml")
}

fn read(name: &str) -> String {
    std::fs::read_to_string(fixture(name)).unwrap()
}

/// The QoS text rosbag2 stores, for the given depth / durability / infinite-or-zero times.
fn qos(depth: u32, durability: u8, infinite: bool) -> String {
    let zero = (0, 0);
    let t = if infinite {
        egtqc_bag::qos::INFINITE
    } else {
        zero
    };
    QosSummary {
        history: 3,
        depth,
        durability,
        deadline: t,
        lifespan: t,
        liveliness_lease_duration: t,
        ..QosSummary::default()
    }
    .to_yaml()
}

#[test]
fn rosbag2_fixture_files_parse() {
    // Version 4, keys sorted, QoS scalars folded over lines with `\` continuations.
    let talker = BagMetadata::parse(&read("jazzy_talker")).unwrap();
    assert_eq!(talker.version, 4);
    assert_eq!(talker.storage_identifier, "mcap");
    assert_eq!(talker.message_count, 20);
    assert_eq!(talker.duration.nanoseconds, 4_531_096_768);
    assert_eq!(
        talker.starting_time.nanoseconds_since_epoch,
        1_585_866_235_112_411_371
    );
    assert_eq!(talker.relative_file_paths, ["talker.mcap"]);
    assert!(talker.files.is_empty());
    assert_eq!(talker.custom_data, None);
    assert_eq!(talker.compression_format, "");
    let names: Vec<_> = talker
        .topics_with_message_count
        .iter()
        .map(|t| (t.topic_metadata.name.as_str(), t.message_count))
        .collect();
    assert_eq!(
        names,
        [("/topic", 10), ("/rosout", 10), ("/parameter_events", 0)]
    );
    let topic = &talker.topics_with_message_count[0].topic_metadata;
    assert_eq!(topic.type_name, "std_msgs/msg/String");
    assert_eq!(topic.serialization_format, "cdr");
    // The folded scalar unfolds to exactly the text rosbag2 wrote (no stray spaces).
    assert_eq!(topic.offered_qos_profiles, qos(0, 2, false));
    let rosout = &talker.topics_with_message_count[1].topic_metadata;
    assert!(
        rosout
            .offered_qos_profiles
            .contains("lifespan:\n    sec: 10\n    nsec: 0"),
        "{}",
        rosout.offered_qos_profiles
    );

    // Version 7: no ros_distro, empty type hashes.
    let cdr = BagMetadata::parse(&read("jazzy_cdr_test")).unwrap();
    assert_eq!(cdr.version, 7);
    assert_eq!(cdr.message_count, 7);
    assert_eq!(cdr.ros_distro, "");
    assert_eq!(cdr.files.len(), 1);
    assert_eq!(cdr.files[0].path, "cdr_test_0.mcap");
    assert_eq!(cdr.files[0].message_count, 7);
    assert_eq!(cdr.files[0].duration.nanoseconds, 151_137_181);
    let arrays = &cdr.topics_with_message_count[0];
    assert_eq!(arrays.topic_metadata.name, "/array_topic");
    assert_eq!(arrays.topic_metadata.type_description_hash, "");
    assert_eq!(arrays.message_count, 4);

    // Version 8, the layout we write.
    let events = BagMetadata::parse(&read("jazzy_bag_with_topics_and_service_events")).unwrap();
    assert_eq!(events.version, 8);
    assert_eq!(events.topics_with_message_count.len(), 5);
    assert_eq!(
        events.topics_with_message_count[1]
            .topic_metadata
            .type_description_hash,
        "RIHS01_5b9988a4805a06ae22dff12903a774ccda710e9514926b826ffc884e3a9a982e"
    );
    assert_eq!(
        events.topics_with_message_count[3]
            .topic_metadata
            .offered_qos_profiles,
        qos(0, 2, true)
    );
    assert_eq!(events.ros_distro, "");
}

#[test]
fn our_yaml_is_rosbag2s_layout_byte_for_byte() {
    // A version 8 file rosbag2 wrote comes out of parse → to_yaml unchanged (rosbag2 ends it
    // without a newline, we with one).
    let text = read("jazzy_bag_with_topics_and_service_events");
    let meta = BagMetadata::parse(&text).unwrap();
    assert_eq!(meta.to_yaml(), format!("{}\n", text.trim_end()));
    // The other layouts read back equal after a rewrite.
    for name in ["jazzy_talker", "jazzy_cdr_test"] {
        let meta = BagMetadata::parse(&read(name)).unwrap();
        assert_eq!(BagMetadata::parse(&meta.to_yaml()).unwrap(), meta, "{name}");
    }
}

#[test]
fn awkward_values_round_trip() {
    let strings = [
        "",
        "true",
        "False",
        "~",
        "null",
        "8",
        "-3",
        "0x1f",
        "1e5",
        ".inf",
        "2024-01-01",
        "a: b",
        "- x",
        "#not a comment",
        "  padded  ",
        "quote \" and \\ backslash",
        "tab\there",
        "bell \u{7} esc \u{1b}",
        "line\nbreak\n",
        "ünïcödé ✓",
        "'single'",
        "{flow}",
        "[seq]",
        "*alias",
        "&anchor",
        "!tag",
        "%directive",
        "@at",
        "`tick`",
        "key: value, more",
        "yes",
        "Null",
        "off",
        "del \u{7f}",
        "nel \u{85}",
        "ls \u{2028}",
        "\u{feff}bom",
        "nul \0",
        "/ok_1",
        "std_msgs/msg/String",
        "RIHS01_ab",
        "~/private",
        "inf",
        "nan",
    ];
    let meta = BagMetadata {
        version: 8,
        storage_identifier: "mcap".into(),
        duration: Nanoseconds { nanoseconds: -5 },
        starting_time: Timestamp {
            nanoseconds_since_epoch: i64::MAX,
        },
        message_count: u64::MAX,
        topics_with_message_count: strings
            .iter()
            .enumerate()
            .map(|(i, s)| TopicWithCount {
                topic_metadata: TopicMetadata {
                    name: (*s).into(),
                    type_name: (*s).into(),
                    serialization_format: (*s).into(),
                    offered_qos_profiles: (*s).into(),
                    type_description_hash: (*s).into(),
                },
                message_count: i as u64,
            })
            .collect(),
        compression_format: "true".into(),
        compression_mode: "".into(),
        relative_file_paths: strings.iter().map(|s| (*s).to_string()).collect(),
        files: vec![FileInformation {
            path: "1.5".into(),
            starting_time: Timestamp {
                nanoseconds_since_epoch: i64::MIN,
            },
            duration: Nanoseconds { nanoseconds: 0 },
            message_count: u64::MAX - 1,
        }],
        custom_data: Some(
            strings
                .iter()
                .filter(|s| !s.is_empty())
                .map(|s| (format!("k{s}"), (*s).to_string()))
                .collect(),
        ),
        ros_distro: "null".into(),
    };
    let yaml = meta.to_yaml();
    assert_eq!(BagMetadata::parse(&yaml).unwrap(), meta, "{yaml}");
    // Only printable characters reach the file (YAML readers reject raw controls), and
    // names written plain stay plain.
    assert!(
        yaml.chars()
            .all(|c| c == '\n'
                || !(c.is_control() || matches!(c, '\u{2028}' | '\u{2029}' | '\u{feff}'))),
        "{yaml}"
    );
    assert!(yaml.contains("\n        name: /ok_1\n"), "{yaml}");
    assert!(yaml.contains("\n        name: \"yes\"\n"), "{yaml}");
    // An empty custom_data map stays a map; None stays `~`.
    for custom_data in [Some(BTreeMap::new()), None] {
        let meta = BagMetadata {
            custom_data,
            ..meta.clone()
        };
        assert_eq!(BagMetadata::parse(&meta.to_yaml()).unwrap(), meta);
    }
}

/// The exact text the writer produced before this crate moved to yaml-rust2 (hand-written
/// lines, JSON-escaped quoted strings, `custom_data: ~`), as found in existing bags.
const OLD_WRITER_YAML: &str = r#"rosbag2_bagfile_information:
  version: 8
  storage_identifier: mcap
  duration:
    nanoseconds: 1099000000
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  message_count: 2
  topics_with_message_count:
    - topic_metadata:
        name: /joint_states
        type: sensor_msgs/msg/JointState
        serialization_format: cdr
        offered_qos_profiles: "- history: 1\n  depth: 10\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false"
        type_description_hash: ""
      message_count: 2
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - run_0.mcap
  files:
    - path: run_0.mcap
      starting_time:
        nanoseconds_since_epoch: 1700000000000000000
      duration:
        nanoseconds: 1099000000
      message_count: 2
  custom_data:
    note: "tab\there \u001b \"q\""
  ros_distro: kilted
"#;

#[test]
fn bags_written_by_the_old_writer_still_load() {
    let meta = BagMetadata::parse(OLD_WRITER_YAML).unwrap();
    assert_eq!(meta.version, 8);
    assert_eq!(meta.duration.nanoseconds, 1_099_000_000);
    assert_eq!(meta.relative_file_paths, ["run_0.mcap"]);
    assert_eq!(meta.files[0].message_count, 2);
    let t = &meta.topics_with_message_count[0];
    assert_eq!(t.topic_metadata.name, "/joint_states");
    assert_eq!(
        t.topic_metadata.offered_qos_profiles,
        QosSummary::default().to_yaml()
    );
    assert_eq!(
        meta.custom_data.as_ref().unwrap()["note"],
        "tab\there \u{1b} \"q\""
    );
    assert_eq!(meta.ros_distro, "kilted");
    let old_empty = OLD_WRITER_YAML.replace(
        "  custom_data:\n    note: \"tab\\there \\u001b \\\"q\\\"\"\n",
        "  custom_data: ~\n",
    );
    assert_eq!(BagMetadata::parse(&old_empty).unwrap().custom_data, None);
}

#[test]
fn qos_stored_as_a_list_and_flow_styles_parse() {
    // Newer rosbag2 releases store the QoS profiles as a YAML list, not a string; flow style
    // and unknown keys appear in hand-edited files.
    let text = "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n  \
                future_key: {a: 1}\n  relative_file_paths: [x_0.mcap]\n  \
                topics_with_message_count:\n  - message_count: 3\n    topic_metadata:\n      \
                name: /t\n      type: std_msgs/msg/String\n      offered_qos_profiles:\n      \
                - history: 1\n        depth: 10\n        deadline: {sec: 1, nsec: 2}\n";
    let meta = BagMetadata::parse(text).unwrap();
    assert_eq!(meta.version, 9);
    assert_eq!(meta.relative_file_paths, ["x_0.mcap"]);
    let t = &meta.topics_with_message_count[0];
    assert_eq!(t.message_count, 3);
    assert_eq!(
        t.topic_metadata.offered_qos_profiles,
        "- history: 1\n  depth: 10\n  deadline:\n    sec: 1\n    nsec: 2"
    );
    assert_eq!(t.topic_metadata.serialization_format, "");
}

#[test]
fn malformed_files_are_typed_errors() {
    let info = |body: &str| format!("rosbag2_bagfile_information:\n{body}");
    let bad = [
        String::new(),
        "rosbag2_bagfile_information: [1, 2".into(),
        "other: 1\n".into(),
        "- a list\n".into(),
        "rosbag2_bagfile_information: 3\n".into(),
        info("  storage_identifier: mcap\n"),
        info("  version: 8\n"),
        info("  version: eight\n  storage_identifier: mcap\n"),
        info("  version: -1\n  storage_identifier: mcap\n"),
        info("  version: 8\n  storage_identifier: mcap\n  message_count: -1\n"),
        info("  version: 8\n  storage_identifier: [mcap]\n"),
        info("  version: 8\n  storage_identifier: mcap\n  files: x\n"),
        info("  version: 8\n  storage_identifier: mcap\n  files:\n    - message_count: 1\n"),
        info("  version: 8\n  storage_identifier: mcap\n  topics_with_message_count:\n    - {}\n"),
        info("  version: 8\n  storage_identifier: mcap\n  custom_data: [1]\n"),
        info("  version: 8\n  storage_identifier: mcap\n  custom_data: {k: [1]}\n"),
    ];
    for text in &bad {
        match BagMetadata::parse(text) {
            Err(BagError::Metadata(reason)) => assert!(!reason.is_empty()),
            other => panic!("{text:?} gave {other:?}"),
        }
    }
    // The error names where it went wrong.
    let e = BagMetadata::parse(&info(
        "  version: 8\n  storage_identifier: mcap\n  topics_with_message_count:\n    - \
         topic_metadata: {name: /a}\n",
    ))
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("topics_with_message_count[0].topic_metadata") && e.contains("type"),
        "{e}"
    );
}
