//! `/tf` and the markers in the bridge's bag, read back by rosbags with its own ROS 2 Kilted
//! types (`scene_bag.py`, from `.cache/venvs/bag`): once from the sans-IO core recorded
//! directly, compared value for value, and once from a short run of the bridge binary.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use egtqc_bag::QosSummary;
use egtqc_msgs::scene::{MarkerArray, TFMessage};
use egtqc_ros::Recording;
use serde_json::Value;
use sim_bridge::bridge::Bridge;
use sim_bridge::scene::{SceneFeed, MARKERS_TOPIC, TF_TOPIC, WORLD_FRAME};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `scene_bag.py BAG` as JSON.
fn read_back(bag: &Path) -> Value {
    let python = root().join(".cache/venvs/bag/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run `cargo xtask provision`",
        python.display()
    );
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scene_bag.py");
    let out = Command::new(python).arg(script).arg(bag).output().unwrap();
    assert!(
        out.status.success(),
        "scene_bag.py failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn tf_rows(msg: &TFMessage) -> Value {
    let rows: Vec<Value> = msg
        .transforms
        .iter()
        .map(|t| {
            let (v, q) = (t.transform.translation, t.transform.rotation);
            serde_json::json!([
                t.header.frame_id,
                t.child_frame_id,
                t.header.stamp.sec,
                t.header.stamp.nanosec,
                v.x,
                v.y,
                v.z,
                q.x,
                q.y,
                q.z,
                q.w
            ])
        })
        .collect();
    Value::Array(rows)
}

fn marker_rows(msg: &MarkerArray) -> Value {
    let rows: Vec<Value> = msg
        .markers
        .iter()
        .map(|m| {
            let (p, q, s, c) = (m.pose.position, m.pose.orientation, m.scale, m.color);
            serde_json::json!([
                m.ns,
                m.id,
                m.type_,
                m.action,
                m.header.frame_id,
                m.header.stamp.sec,
                m.header.stamp.nanosec,
                p.x,
                p.y,
                p.z,
                q.x,
                q.y,
                q.z,
                q.w,
                s.x,
                s.y,
                s.z,
                f64::from(c.r),
                f64::from(c.g),
                f64::from(c.b),
                f64::from(c.a),
                m.frame_locked
            ])
        })
        .collect();
    Value::Array(rows)
}

fn assert_schemas_and_latching(report: &Value) {
    for topic in [TF_TOPIC, MARKERS_TOPIC] {
        assert_eq!(
            report["schemas"][topic], true,
            "{topic}: {}",
            report["schemas"]
        );
    }
    assert_eq!(
        report["durability"][MARKERS_TOPIC],
        serde_json::json!([1]),
        "transient local"
    );
    assert_eq!(
        report["durability"][TF_TOPIC],
        serde_json::json!([2]),
        "volatile"
    );
}

#[test]
fn recorded_scene_decodes_as_computed() {
    let start = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("sim_bridge");
    let mut rec = Recording::create(&bag).unwrap();
    let tf_topic = rec.topic::<TFMessage>(TF_TOPIC).unwrap();
    let marker_topic = rec
        .topic_with_qos::<MarkerArray>(MARKERS_TOPIC, QosSummary::latched())
        .unwrap();
    let mut bridge = Bridge::new(egtqc_tasks::make("fetch:reach").unwrap(), 4);
    let mut feed = SceneFeed::for_task("fetch:reach").unwrap().unwrap();
    let (mut sent_tf, mut sent_markers) = (Vec::new(), Vec::new());
    let now = Instant::now();
    // 55 steps: the first episode's 50, then the next one with a new goal.
    for step in 0..=55 {
        if step > 0 {
            bridge.step(now, Duration::from_secs(1)).unwrap();
        }
        let state = bridge.env().snapshot().unwrap();
        let out = feed.update(&state, bridge.clock().clock).unwrap();
        rec.record(tf_topic, &out.tf);
        if let Some(m) = &out.markers {
            rec.record(marker_topic, m);
            sent_markers.push(m.clone());
        }
        sent_tf.push(out.tf);
    }
    rec.finish().unwrap();
    assert_eq!(
        sent_markers.len(),
        2,
        "at the start and for the second episode's goal"
    );

    let report = read_back(&bag);
    assert_schemas_and_latching(&report);
    let tf: Vec<Value> = sent_tf.iter().map(tf_rows).collect();
    let markers: Vec<Value> = sent_markers.iter().map(marker_rows).collect();
    assert_eq!(
        report["tf"],
        Value::Array(tf),
        "the /tf messages rosbags decodes"
    );
    assert_eq!(report["markers"], Value::Array(markers));
    let last = &report["tf"][55][0];
    assert_eq!(
        (&last[2], &last[3]),
        (&Value::from(2), &Value::from(200_000_000)),
        "55 × 40 ms"
    );
    println!("sans-IO bag test: {:?}", start.elapsed());
}

#[test]
fn the_bridge_records_tf_and_markers() {
    let start = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    // Domains 150..=199: the rclpy tests draw theirs from 1..=100.
    let domain = 150 + std::process::id() % 50;
    let out = Command::new(env!("CARGO_BIN_EXE_sim_bridge"))
        .args(["--task", "fetch:reach", "--duration", "2", "--record"])
        .arg(dir.path())
        .env("ROS_DOMAIN_ID", domain.to_string())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "sim_bridge failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = read_back(&dir.path().join("sim_bridge"));
    assert_schemas_and_latching(&report);
    let tf = report["tf"].as_array().unwrap();
    let joints = report["stamps"]["/joint_states"].as_array().unwrap();
    assert!(tf.len() >= 10, "{} /tf messages in 2 s at 25 Hz", tf.len());
    assert_eq!(tf.len(), joints.len(), "one /tf per joint state");
    for (msg, stamp) in tf.iter().zip(joints) {
        let rows = msg.as_array().unwrap();
        assert!(
            rows.iter().all(|r| r[2] == stamp[0] && r[3] == stamp[1]),
            "{stamp}"
        );
        // One parent per frame, all of them reaching the world.
        let parent: std::collections::HashMap<&str, &str> = rows
            .iter()
            .map(|r| (r[1].as_str().unwrap(), r[0].as_str().unwrap()))
            .collect();
        assert_eq!(parent.len(), rows.len());
        for &child in parent.keys() {
            let (mut f, mut hops) = (child, 0);
            while f != WORLD_FRAME {
                f = parent[f];
                hops += 1;
                assert!(hops <= rows.len(), "cycle through {child}");
            }
        }
    }
    let markers = report["markers"].as_array().unwrap();
    assert!(!markers.is_empty());
    assert!(markers[0]
        .as_array()
        .unwrap()
        .iter()
        .any(|m| m[0] == "goal"));
    println!("bridge bag test: {:?}", start.elapsed());
}
