//! Our bags read by two independent Python readers (rosbags' AnyReader with our types
//! registered from the bag's schema text, and mcap_ros2), from `.cache/venvs/bag`.

use egtqc_bag::{BagWriter, QosSummary, WriterOptions};
use egtqc_msgs::{Header, JointState, LearnerStatus, Observation, Time};
use std::path::{Path, PathBuf};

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
    let dir = std::env::temp_dir().join(format!("egtqc-bag-py-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut w = BagWriter::create(
        &dir,
        WriterOptions {
            chunk_size: 4096,
            ..Default::default()
        },
    )
    .unwrap();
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
        .arg(&dir)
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
    std::fs::remove_dir_all(&dir).unwrap();
}
