//! Our bags read by two independent Python readers (rosbags' AnyReader with our types
//! registered from the bag's schema text, and mcap_ros2), from `.cache/venvs/bag`.

use egtqc_bag::QosSummary;
use egtqc_msgs::{Header, JointState, LearnerStatus, Observation, Time};
use std::path::{Path, PathBuf};

mod common;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn python() -> PathBuf {
    let python = root().join(".cache/venvs/bag/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run `cargo xtask provision`",
        python.display()
    );
    python
}

#[test]
fn rosbags_and_mcap_ros2_read_our_bags() {
    let python = python();
    let dir = common::tmp("py");
    let mut w = common::small_chunk_writer(&dir);
    let js = w
        .add_topic::<JointState>("/joint_states", QosSummary::default())
        .unwrap();
    let obs = w
        .add_topic::<Observation>("/sim_bridge/observation", QosSummary::default())
        .unwrap();
    let st = w
        .add_topic::<LearnerStatus>("/egtqc_policy/status", QosSummary::latched())
        .unwrap();
    let t0 = 1_700_000_000_000_000_000u64;
    for i in 0..500u64 {
        let t = t0 + i * 1_000_000;
        w.write(
            js,
            t,
            &JointState {
                header: Header::new(Time::from_nanos(t), "base"),
                name: vec!["a".into(), "b".into()],
                position: vec![i as f64, -(i as f64)],
                velocity: vec![0.5, 0.25],
                effort: vec![],
            },
        )
        .unwrap();
        if i % 5 == 0 {
            w.write(
                obs,
                t + 1,
                &Observation {
                    header: Header::new(Time::from_nanos(t), "sim"),
                    observation: vec![1.0, 2.0, 3.0],
                    desired_goal: vec![0.5],
                    applied_action: vec![0.1, -0.1],
                    reward: -1.0,
                    episode: 2,
                    step: (i / 5) as u32,
                    ..Default::default()
                },
            )
            .unwrap();
        }
        if i % 50 == 0 {
            w.write(
                st,
                t + 2,
                &LearnerStatus {
                    gamma_h: 0.99,
                    alpha: 0.1,
                    updates: i,
                    ..Default::default()
                },
            )
            .unwrap();
        }
    }
    w.finish().unwrap();

    let script = root().join("tools/bag_check/check_bag.py");
    let out = std::process::Command::new(&python)
        .arg(&script)
        .arg(dir.as_os_str())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "check_bag.py failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for reader in ["rosbags", "mcap_ros2"] {
        let r = &report[reader];
        assert_eq!(r["counts"]["/joint_states"], 500, "{reader}: {r}");
        assert_eq!(r["counts"]["/sim_bridge/observation"], 100, "{reader}: {r}");
        assert_eq!(r["counts"]["/egtqc_policy/status"], 10, "{reader}: {r}");
        assert_eq!(
            r["first"]["/joint_states"]["position"],
            serde_json::json!([0.0, -0.0]),
            "{reader}"
        );
        assert_eq!(
            r["first"]["/sim_bridge/observation"]["reward"], -1.0,
            "{reader}"
        );
        assert_eq!(
            r["first"]["/sim_bridge/observation"]["episode"], 2,
            "{reader}"
        );
        assert_eq!(
            r["first"]["/egtqc_policy/status"]["gamma_h"], 0.99,
            "{reader}"
        );
    }
}

/// Our metadata.yaml as another YAML implementation reads it: ruamel.yaml (what rosbags
/// uses), on values that need quoting or escaping.
#[test]
fn ruamel_reads_our_metadata_yaml() {
    use egtqc_bag::metadata::{TopicMetadata, TopicWithCount};
    use egtqc_bag::BagMetadata;
    let python = python();
    let strings = [
        "/plain_topic",
        "",
        "true",
        "yes",
        "Null",
        "8",
        "1e5",
        "2024-01-01",
        "a: b # c",
        "- x",
        "quote \" backslash \\",
        "tab\t nl\n cr\r",
        "bell \u{7} esc \u{1b} del \u{7f} nel \u{85}",
        "ls \u{2028} ps \u{2029} bom \u{feff}",
        "ünïcödé ✓",
    ];
    let meta = BagMetadata {
        version: 8,
        storage_identifier: "mcap".into(),
        message_count: u64::MAX,
        topics_with_message_count: strings
            .iter()
            .map(|s| TopicWithCount {
                topic_metadata: TopicMetadata {
                    name: (*s).into(),
                    type_name: "std_msgs/msg/String".into(),
                    serialization_format: "cdr".into(),
                    offered_qos_profiles: (*s).into(),
                    type_description_hash: String::new(),
                },
                message_count: 1,
            })
            .collect(),
        custom_data: Some(
            strings
                .iter()
                .map(|s| (format!("k{s}"), (*s).into()))
                .collect(),
        ),
        ros_distro: "kilted".into(),
        ..Default::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("metadata.yaml");
    std::fs::write(&path, meta.to_yaml()).unwrap();
    let script = "import json, sys\nfrom ruamel.yaml import YAML\n\
                  with open(sys.argv[1], encoding='utf-8') as f:\n    \
                  print(json.dumps(YAML(typ='safe').load(f), default=str))\n";
    let out = std::process::Command::new(&python)
        .args(["-c", script])
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "ruamel failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stderr),
        meta.to_yaml()
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let info = &v["rosbag2_bagfile_information"];
    assert_eq!(info["version"], 8);
    assert_eq!(info["message_count"], u64::MAX);
    assert_eq!(info["compression_format"], "");
    assert_eq!(info["ros_distro"], "kilted");
    for (i, s) in strings.iter().enumerate() {
        let t = &info["topics_with_message_count"][i]["topic_metadata"];
        assert_eq!(t["name"], *s, "{i}");
        assert_eq!(t["offered_qos_profiles"], *s, "{i}");
        assert_eq!(info["custom_data"][format!("k{s}")], *s, "{i}");
    }
}
