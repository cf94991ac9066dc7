//! `egtqc-bag-dds record` and `play` against a real ROS 2 peer (rclpy on Fast DDS, from
//! `cargo xtask provision`), each test on its own domain, all on loopback.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

use egtqc_bag::{BagReader, BagWriter, QosSummary, WriterOptions};
use egtqc_msgs::{Float64MultiArray, Header, Observation, RosType, Time};
use egtqc_tests::{loopback_context, spawn_spinner, test_domain_id, RosPeer};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions};

/// Discovery between RustDDS and Fast DDS takes a few seconds; the most any step waits.
const DISCOVERY: Duration = Duration::from_secs(20);

fn peer(domain: u16) -> RosPeer {
    RosPeer::new(domain).unwrap_or_else(|e| panic!("{e}"))
}

/// A fresh, not yet existing folder under the target dir's tmp.
fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("bag_dds_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn bag_dds(domain: u16, args: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_egtqc-bag-dds"));
    cmd.args(args)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env(
            "RUST_LOG",
            "info,rustdds=error,rustdds::network::udp_listener=off,ros2_client=warn",
        )
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    cmd
}

/// Waits for `child` up to `limit`; kills it (and fails the test) past that.
fn wait(mut child: Child, limit: Duration) -> (ExitStatus, Output) {
    let deadline = Instant::now() + limit;
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "egtqc-bag-dds ran past {limit:?}\nstderr:\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    (out.status, out)
}

fn stamp(nanosec: u32) -> Header {
    Header {
        stamp: Time {
            sec: 1_765_000_000,
            nanosec,
        },
        frame_id: "world".into(),
    }
}

/// rclpy publishes std_msgs/Float64MultiArray and egtqc_msgs/Observation; `record` (started
/// before the publishers, stopped by SIGTERM) captures both, and the bag decodes to exactly
/// what was published, with the types taken from the DDS graph.
#[test]
fn record_captures_what_rclpy_publishes() {
    let domain = test_domain_id(1);
    let peer = peer(domain);
    let dir = scratch("record");
    let bag = dir.join("capture");
    std::fs::create_dir_all(&dir).unwrap();
    let recorder = bag_dds(
        domain,
        &[
            "record",
            "-o",
            bag.to_str().unwrap(),
            "--duration",
            "120",
            "/bagtest/command",
            "bagtest/observation",
        ],
    )
    .spawn()
    .unwrap();

    let command = Float64MultiArray::from_vec(vec![1.5, -2.25, 1e-300]);
    let obs = Observation {
        header: stamp(987_654_321),
        observation: vec![0.1, -2.5, std::f64::consts::PI],
        achieved_goal: vec![1.0, 2.0, 3.0],
        desired_goal: vec![-1.0, 0.0, 0.5],
        applied_action: vec![0.25, -0.75],
        reward: -1.0 / 3.0,
        terminated: false,
        truncated: true,
        episode: 42,
        step: 999,
    };
    let publish = |topic: &'static str, type_name: &'static str, msg: serde_json::Value, n| {
        let peer = peer.clone();
        std::thread::spawn(move || peer.publish(topic, type_name, &msg, 20.0, n, DISCOVERY))
    };
    let cmd_pub = publish(
        "/bagtest/command",
        Float64MultiArray::TYPE_NAME,
        serde_json::to_value(&command).unwrap(),
        5,
    );
    let obs_pub = publish(
        "/bagtest/observation",
        Observation::TYPE_NAME,
        serde_json::to_value(&obs).unwrap(),
        3,
    );
    cmd_pub.join().unwrap().unwrap_or_else(|e| panic!("{e}"));
    obs_pub.join().unwrap().unwrap_or_else(|e| panic!("{e}"));

    // SIGTERM, as `egtqc launch` or systemd would stop it: the bag must still be complete.
    let killed = Command::new("kill")
        .args(["-TERM", &recorder.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let (status, out) = wait(recorder, Duration::from_secs(20));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(status.success(), "record failed: {status}\n{stderr}");
    assert!(bag.join("metadata.yaml").is_file(), "{stderr}");

    let reader = BagReader::open(&bag).unwrap();
    assert!(reader.metadata().is_some());
    let cmd_topic = reader.topic("/bagtest/command").expect("command topic");
    assert_eq!(cmd_topic.type_name, Float64MultiArray::TYPE_NAME);
    assert!(!cmd_topic.schema_text.is_empty());
    let obs_topic = reader
        .topic("/bagtest/observation")
        .expect("observation topic");
    assert_eq!(obs_topic.type_name, Observation::TYPE_NAME);

    let commands: Vec<Float64MultiArray> = reader
        .messages(&["/bagtest/command"])
        .map(|m| m.decode().unwrap())
        .collect();
    assert_eq!(commands, vec![command; 5], "{stderr}");
    let observations: Vec<Observation> = reader
        .messages(&["/bagtest/observation"])
        .map(|m| m.decode().unwrap())
        .collect();
    assert_eq!(observations, vec![obs.clone(); 3], "{stderr}");
    // Schema-driven decoding (what `egtqc bag echo` uses) reads the recorded bytes too.
    let schema = reader.schema(obs_topic).unwrap();
    let first = reader.messages(&["/bagtest/observation"]).next().unwrap();
    let json = schema.decode(&first.data).unwrap().to_json();
    assert_eq!(json["episode"], serde_json::json!(42), "{json}");

    // The Fast DDS payloads play back as they came: rclpy decodes the replayed Observation.
    let echo = peer
        .start_echo("/bagtest/observation", Observation::TYPE_NAME, 3, DISCOVERY)
        .unwrap();
    let player = bag_dds(
        domain,
        &[
            "play",
            bag.to_str().unwrap(),
            "--topics",
            "/bagtest/observation",
            "--wait-for-subscribers",
            "1",
            "--wait-timeout",
            "20",
        ],
    )
    .spawn()
    .unwrap();
    let (status, out) = wait(player, Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(status.success(), "play failed: {status}\n{stderr}");
    let echoed = RosPeer::messages(echo, DISCOVERY + Duration::from_secs(15))
        .unwrap_or_else(|e| panic!("{e}"));
    let expected = serde_json::to_value(&obs).unwrap();
    assert_eq!(echoed, vec![expected; 3], "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Writes a bag of `n` Float64MultiArray messages `[i]`, `gap` apart.
fn write_bag(bag: &Path, topic: &str, n: usize, gap: Duration) {
    let mut writer = BagWriter::create(bag, WriterOptions::default()).unwrap();
    let id = writer
        .add_topic::<Float64MultiArray>(topic, QosSummary::default())
        .unwrap();
    let t0 = 1_765_000_000_000_000_000u64;
    for i in 0..n {
        let t = t0 + gap.as_nanos() as u64 * i as u64;
        writer
            .write(id, t, &Float64MultiArray::from_vec(vec![i as f64]))
            .unwrap();
    }
    writer.finish().unwrap();
}

/// `play` of a bag written by BagWriter: rclpy `echo` gets every message, in order, and a
/// Rust subscriber sees them at the recorded pace scaled by `--rate`.
#[test]
fn play_republishes_in_order_at_the_recorded_pace() {
    let domain = test_domain_id(2);
    let peer = peer(domain);
    let dir = scratch("play");
    std::fs::create_dir_all(&dir).unwrap();
    let bag = dir.join("source");
    let topic = "/bagplay/command";
    let n = 6;
    let gap = Duration::from_millis(300);
    write_bag(&bag, topic, n, gap);

    // A Rust subscriber, to time arrivals (echo reports values, not times).
    let ctx = loopback_context(domain).unwrap();
    let mut node = ctx
        .new_node(
            NodeName::new("/egtqc_test", "bag_play_timing").unwrap(),
            NodeOptions::new(),
        )
        .unwrap();
    spawn_spinner(&mut node).unwrap();
    let ros_topic = node
        .create_topic(
            &Name::parse(topic).unwrap(),
            MessageTypeName::new("std_msgs", "Float64MultiArray"),
            &egtqc_ros::qos::default_profile(),
        )
        .unwrap();
    let sub = node
        .create_subscription::<Float64MultiArray>(&ros_topic, None)
        .unwrap();

    let echo = peer
        .start_echo(topic, Float64MultiArray::TYPE_NAME, n, DISCOVERY)
        .unwrap();
    let player = bag_dds(
        domain,
        &[
            "play",
            bag.to_str().unwrap(),
            "--rate",
            "2",
            // The rclpy echo and the Rust timing subscriber.
            "--wait-for-subscribers",
            "2",
            "--wait-timeout",
            "20",
            "--delay",
            "0.5",
        ],
    )
    .spawn()
    .unwrap();

    let mut arrivals: Vec<(f64, Instant)> = Vec::new();
    let deadline = Instant::now() + DISCOVERY + Duration::from_secs(10);
    while arrivals.len() < n && Instant::now() < deadline {
        match sub.take().unwrap() {
            Some((msg, _)) => arrivals.push((msg.data[0], Instant::now())),
            None => std::thread::sleep(Duration::from_millis(1)),
        }
    }
    let (status, out) = wait(player, Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(status.success(), "play failed: {status}\n{stderr}");
    assert!(
        String::from_utf8_lossy(&out.stdout).contains(&format!("published {n} messages")),
        "{}\n{stderr}",
        String::from_utf8_lossy(&out.stdout)
    );

    let echoed = RosPeer::messages(echo, DISCOVERY + Duration::from_secs(15))
        .unwrap_or_else(|e| panic!("{e}"));
    let values: Vec<f64> = echoed
        .iter()
        .map(|m| m["data"][0].as_f64().unwrap())
        .collect();
    let expected: Vec<f64> = (0..n).map(|i| i as f64).collect();
    assert_eq!(values, expected, "{stderr}");

    let got: Vec<f64> = arrivals.iter().map(|(v, _)| *v).collect();
    assert_eq!(got, expected, "{stderr}");
    // --rate 2: 300 ms recorded gaps arrive ~150 ms apart.
    let expected_gap = gap.as_secs_f64() / 2.0;
    let gaps: Vec<f64> = arrivals
        .windows(2)
        .map(|w| (w[1].1 - w[0].1).as_secs_f64())
        .collect();
    let span = (arrivals[n - 1].1 - arrivals[0].1).as_secs_f64();
    let expected_span = expected_gap * (n - 1) as f64;
    eprintln!("play --rate 2: span {span:.3} s (expected {expected_span:.3} s), gaps {gaps:.3?}");
    assert!(
        (span - expected_span).abs() < 0.25 * expected_span,
        "span {span:.3} s, expected {expected_span:.3} s; gaps {gaps:?}"
    );
    assert!(
        gaps.iter().all(|g| *g > 0.4 * expected_gap),
        "messages bunched: gaps {gaps:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn signal(child: &Child, name: &str) {
    let sent = Command::new("kill")
        .args([&format!("-{name}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
}

/// `record --all` keeps polling discovery: a topic whose publisher starts seconds after
/// the recorder is recorded too, and a type egtqc_msgs does not ship (std_msgs/String) is
/// kept byte for byte with an empty schema. SIGINT finishes the bag.
#[test]
fn record_all_picks_up_late_topics_of_unshipped_types() {
    let domain = test_domain_id(3);
    let peer = peer(domain);
    let dir = scratch("late");
    std::fs::create_dir_all(&dir).unwrap();
    let bag = dir.join("all");
    let recorder = bag_dds(
        domain,
        &[
            "record",
            "--all",
            "-o",
            bag.to_str().unwrap(),
            "--duration",
            "120",
        ],
    )
    .spawn()
    .unwrap();
    // Several discovery polls go by without the topic.
    std::thread::sleep(Duration::from_millis(2500));
    peer.publish(
        "/bagtest/late",
        "std_msgs/msg/String",
        &serde_json::json!({"data": "hello bag"}),
        10.0,
        3,
        DISCOVERY,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    signal(&recorder, "INT");
    let (status, out) = wait(recorder, Duration::from_secs(20));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(status.success(), "record failed: {status}\n{stderr}");

    let reader = BagReader::open(&bag).unwrap();
    assert!(reader.metadata().is_some());
    let late = reader.topic("/bagtest/late").expect("late topic recorded");
    assert_eq!(late.type_name, "std_msgs/msg/String");
    assert_eq!(late.schema_text, "", "unshipped type gets an empty schema");
    assert!(stderr.contains("empty schema"), "{stderr}");
    let payloads: Vec<Vec<u8>> = reader
        .messages(&["/bagtest/late"])
        .map(|m| m.data)
        .collect();
    assert_eq!(payloads.len(), 3, "{stderr}");
    for p in payloads {
        // CDR_LE header, then the string: u32 length with the NUL, bytes, NUL.
        assert_eq!(&p[..2], &[0, 1]);
        assert_eq!(u32::from_le_bytes(p[4..8].try_into().unwrap()), 10);
        assert_eq!(&p[8..18], b"hello bag\0");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// No peer needed: `--duration` ends an empty recording cleanly (a complete, empty bag),
/// `play --loop` runs passes until SIGINT, and an unknown `--topics` name is refused with
/// the topics the bag has.
#[test]
fn duration_loop_and_topic_selection() {
    let domain = test_domain_id(4);
    let dir = scratch("cli");
    std::fs::create_dir_all(&dir).unwrap();

    let empty = dir.join("empty");
    let started = Instant::now();
    let rec = bag_dds(
        domain,
        &[
            "record",
            "-o",
            empty.to_str().unwrap(),
            "--duration",
            "1",
            "/nobody",
        ],
    )
    .spawn()
    .unwrap();
    let (status, out) = wait(rec, Duration::from_secs(20));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(status.success(), "{stderr}");
    assert!(started.elapsed() >= Duration::from_secs(1));
    let reader = BagReader::open(&empty).unwrap();
    assert!(reader.metadata().is_some());
    assert_eq!(reader.message_count(), 0);
    assert!(
        stderr.contains("/nobody"),
        "missing topic is reported: {stderr}"
    );

    let bag = dir.join("short");
    write_bag(&bag, "/bagloop/command", 3, Duration::from_millis(100));
    let player = bag_dds(domain, &["play", bag.to_str().unwrap(), "--loop"])
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    signal(&player, "INT");
    let (status, out) = wait(player, Duration::from_secs(20));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let passes: u64 = stdout
        .split(", ")
        .find_map(|part| part.strip_suffix(" passes)\n"))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no pass count in {stdout:?}"));
    assert!(passes >= 3, "{stdout}");

    for rate in ["0", "1e9", "NaN"] {
        let bad = bag_dds(domain, &["play", bag.to_str().unwrap(), "--rate", rate])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&bad.stderr);
        assert!(!bad.status.success());
        assert!(stderr.contains("--rate must be"), "{stderr}");
    }

    let refused = bag_dds(
        domain,
        &["play", bag.to_str().unwrap(), "--topics", "/elsewhere"],
    )
    .output()
    .unwrap();
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success());
    assert!(
        stderr.contains("/elsewhere") && stderr.contains("/bagloop/command"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
