//! Writer → reader round trips of every egtqc_msgs type, the recorder, and real rosbag2 bags.

use egtqc_bag::{
    BagReader, BagWarning, BagWriter, QosSummary, Recorder, RecorderOptions, WriterOptions,
};
use egtqc_msgs::*;
use std::path::{Path, PathBuf};

mod common;
use common::tmp;

fn joint_state(i: u64) -> JointState {
    JointState {
        header: Header::new(Time::from_nanos(i * 1_000_000), "base"),
        name: (0..3).map(|j| format!("joint{j}")).collect(),
        position: vec![i as f64 * 0.1, -1.0, 2.5],
        velocity: vec![0.5; 3],
        effort: vec![],
    }
}

fn observation(i: u32) -> Observation {
    Observation {
        header: Header::new(Time::from_nanos(u64::from(i)), "sim"),
        observation: vec![f64::from(i), 1.0, -2.0],
        achieved_goal: vec![0.1, 0.2, 0.3],
        desired_goal: vec![0.4, 0.5, 0.6],
        applied_action: vec![0.25, -0.75],
        reward: -1.0,
        terminated: false,
        truncated: i == 9,
        episode: 3,
        step: i,
    }
}

#[test]
fn every_type_round_trips_typed_and_dynamic() {
    let dir = tmp("all-types");
    let mut w = BagWriter::create(&dir, WriterOptions::default()).unwrap();
    macro_rules! topic {
        ($ty:ty, $name:literal, $value:expr) => {{
            let id = w.add_topic::<$ty>($name, QosSummary::default()).unwrap();
            let value: $ty = $value;
            (id, value)
        }};
    }
    let js = topic!(JointState, "/joint_states", joint_state(7));
    let obs = topic!(Observation, "/obs", observation(4));
    let status = topic!(
        LearnerStatus,
        "/status",
        LearnerStatus {
            gamma_h: 0.97,
            alpha: 0.2,
            updates: 42,
            learning: true,
            ..Default::default()
        }
    );
    let arr = topic!(
        Float64MultiArray,
        "/cmd",
        Float64MultiArray {
            layout: MultiArrayLayout {
                dim: vec![MultiArrayDimension {
                    label: "x".into(),
                    size: 2,
                    stride: 2,
                }],
                data_offset: 1,
            },
            data: vec![1.0, f64::MAX],
        }
    );
    let clock = topic!(
        Clock,
        "/clock",
        Clock {
            clock: Time { sec: 5, nanosec: 6 }
        }
    );
    let diag = topic!(
        DiagnosticArray,
        "/diagnostics",
        DiagnosticArray {
            header: Header::default(),
            status: vec![DiagnosticStatus {
                level: DiagnosticLevel::Warn as u8,
                name: "n".into(),
                message: "ü".into(),
                hardware_id: String::new(),
                values: vec![KeyValue::new("a", 1)],
            }],
        }
    );
    let req = topic!(
        GetActionRequest,
        "/req",
        GetActionRequest {
            observation: vec![1.0],
            desired_goal: vec![],
            deterministic: true,
        }
    );
    let resp = topic!(
        GetActionResponse,
        "/resp",
        GetActionResponse {
            success: true,
            message: "ok".into(),
            action: vec![0.5],
            return_mean: 1.0,
            return_std: 0.1,
            return_atoms: vec![0.9, 1.1],
            policy_version: 3,
        }
    );
    let trig = topic!(TriggerRequest, "/trig", TriggerRequest::default());
    let trig_r = topic!(
        TriggerResponse,
        "/trig_r",
        TriggerResponse {
            success: false,
            message: "no".into(),
        }
    );
    let sb = topic!(SetBoolRequest, "/sb", SetBoolRequest { data: true });
    let sb_r = topic!(SetBoolResponse, "/sb_r", SetBoolResponse::default());
    let t = 1_700_000_000_000_000_000u64;
    w.write(js.0, t, &js.1).unwrap();
    w.write(obs.0, t + 1, &obs.1).unwrap();
    w.write(status.0, t + 2, &status.1).unwrap();
    w.write(arr.0, t + 3, &arr.1).unwrap();
    w.write(clock.0, t + 4, &clock.1).unwrap();
    w.write(diag.0, t + 5, &diag.1).unwrap();
    w.write(req.0, t + 6, &req.1).unwrap();
    w.write(resp.0, t + 7, &resp.1).unwrap();
    w.write(trig.0, t + 8, &trig.1).unwrap();
    w.write(trig_r.0, t + 9, &trig_r.1).unwrap();
    w.write(sb.0, t + 10, &sb.1).unwrap();
    w.write(sb_r.0, t + 11, &sb_r.1).unwrap();
    let summary = w.finish().unwrap();
    assert_eq!(summary.message_count, 12);
    assert!(dir.join("metadata.yaml").is_file());
    let name = dir.file_name().unwrap().to_string_lossy().into_owned();
    assert!(dir.join(format!("{name}_0.mcap")).is_file());

    let r = BagReader::open(&dir).unwrap();
    check_index_and_metadata(&r, t);

    let msgs: Vec<_> = r.messages(&[]).collect();
    assert_eq!(msgs.len(), 12);
    assert!(msgs.windows(2).all(|p| p[0].log_time <= p[1].log_time));
    assert_eq!(msgs[0].decode::<JointState>().unwrap(), js.1);
    assert_eq!(msgs[1].decode::<Observation>().unwrap(), obs.1);
    assert_eq!(msgs[2].decode::<LearnerStatus>().unwrap(), status.1);
    assert_eq!(msgs[3].decode::<Float64MultiArray>().unwrap(), arr.1);
    assert_eq!(msgs[4].decode::<Clock>().unwrap(), clock.1);
    assert_eq!(msgs[5].decode::<DiagnosticArray>().unwrap(), diag.1);
    assert_eq!(msgs[6].decode::<GetActionRequest>().unwrap(), req.1);
    assert_eq!(msgs[7].decode::<GetActionResponse>().unwrap(), resp.1);
    assert_eq!(msgs[8].decode::<TriggerRequest>().unwrap(), trig.1);
    assert_eq!(msgs[9].decode::<TriggerResponse>().unwrap(), trig_r.1);
    assert_eq!(msgs[10].decode::<SetBoolRequest>().unwrap(), sb.1);
    assert_eq!(msgs[11].decode::<SetBoolResponse>().unwrap(), sb_r.1);
    assert!(matches!(
        msgs[0].decode::<Observation>(),
        Err(egtqc_bag::BagError::TypeMismatch { .. })
    ));

    dynamic_decoding_agrees(&r);
}

/// The index, time range, profile, compression, `metadata.yaml` and one topic's description
/// (what `ros2 bag info` shows) of a bag of 12 messages, one per type, logged at t … t + 11.
fn check_index_and_metadata(r: &BagReader, t: u64) {
    assert!(r.warnings().is_empty(), "{:?}", r.warnings());
    assert!(r.is_indexed());
    assert_eq!(r.message_count(), 12);
    assert_eq!(r.time_range(), (t, t + 11));
    assert_eq!(r.profile().0, "ros2");
    assert!(r.compression().contains("zstd"));
    let meta = r.metadata().unwrap();
    assert_eq!(meta.version, 8);
    assert_eq!(meta.message_count, 12);
    assert_eq!(meta.topics_with_message_count.len(), 12);
    let js_topic = r.topic("/joint_states").unwrap();
    assert_eq!(js_topic.type_name, "sensor_msgs/msg/JointState");
    assert_eq!(js_topic.schema_encoding, "ros2msg");
    assert_eq!(js_topic.message_encoding, "cdr");
    assert_eq!(js_topic.qos, QosSummary::default().to_yaml());
}

/// Dynamic decoding (by the schema in the bag, no Rust type) agrees with the typed values.
fn dynamic_decoding_agrees(r: &BagReader) {
    let decoded = r.decode_all(&[]).unwrap();
    assert_eq!(decoded.len(), 12);
    let json = decoded[1].2.to_json();
    assert_eq!(json["observation"], serde_json::json!([4.0, 1.0, -2.0]));
    assert_eq!(json["step"], 4);
    assert_eq!(json["header"]["frame_id"], "sim");
    assert_eq!(decoded[5].2.to_json()["status"][0]["message"], "ü");
    assert_eq!(
        decoded[8].2.to_json()["structure_needs_at_least_one_member"],
        0
    );
}

#[test]
fn topic_filter_and_time_order_across_chunks() {
    let dir = tmp("filter");
    let options = WriterOptions {
        chunk_size: 2048,
        ..Default::default()
    };
    let mut w = BagWriter::create(&dir, options).unwrap();
    let a = w
        .add_topic::<JointState>("/a", QosSummary::sensor_data())
        .unwrap();
    let b = w
        .add_topic::<Observation>("/b", QosSummary::latched())
        .unwrap();
    for i in 0..300u64 {
        // Out of order on purpose: the reader sorts by log time.
        let t = 1_000 + (i * 7919) % 300;
        w.write(a, t * 10, &joint_state(t)).unwrap();
        w.write(b, t * 10 + 5, &observation(t as u32)).unwrap();
    }
    let s = w.finish().unwrap();
    assert!(s.chunks > 5, "{} chunks", s.chunks);
    let r = BagReader::open(&dir).unwrap();
    assert!(r.chunk_count() > 5);
    let only_b: Vec<_> = r.messages(&["/b"]).collect();
    assert_eq!(only_b.len(), 300);
    assert!(only_b.iter().all(|m| m.topic.name == "/b"));
    let times: Vec<u64> = r.messages(&[]).map(|m| m.log_time).collect();
    assert_eq!(times.len(), 600);
    assert!(times.windows(2).all(|p| p[0] < p[1]));
    assert_eq!(r.topic("/a").unwrap().message_count, 300);
}

/// The merge of chunks while streaming gives exactly a stable sort by log time of the
/// messages in file order (ties in file order), with stragglers far in the past and many
/// equal times across chunk boundaries; on the indexed path and the recovery scan alike.
#[test]
fn streamed_order_is_a_stable_sort_of_the_file() {
    let dir = tmp("order");
    let options = WriterOptions {
        chunk_size: 1024,
        ..Default::default()
    };
    let mut w = BagWriter::create(&dir, options).unwrap();
    let a = w.add_topic::<Clock>("/a", QosSummary::default()).unwrap();
    let b = w.add_topic::<Clock>("/b", QosSummary::default()).unwrap();
    let mut written = Vec::new();
    let mut seqs = [0u32; 2];
    let mut x = 0x2545_f491_4f6c_dd1du64;
    for i in 0..3000u64 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let t = if x.is_multiple_of(40) {
            x % 5_000
        } else {
            10_000 + i / 4 * 10 + (x >> 32) % 30
        };
        let k = (x >> 8) as usize & 1;
        let clock = Clock {
            clock: Time::from_nanos(i),
        };
        w.write([a, b][k], t, &clock).unwrap();
        written.push((t, ["/a", "/b"][k].to_string(), seqs[k], i));
        seqs[k] += 1;
    }
    let s = w.finish().unwrap();
    assert!(s.chunks > 20, "{} chunks", s.chunks);
    let mut expected = written.clone();
    expected.sort_by_key(|m| m.0);
    let read = |r: &BagReader, topics: &[&str]| -> Vec<(u64, String, u32, u64)> {
        r.messages(topics)
            .map(|m| {
                let c: Clock = m.decode().unwrap();
                (
                    m.log_time,
                    m.topic.name.clone(),
                    m.sequence,
                    c.clock.as_nanos(),
                )
            })
            .collect()
    };
    let only_b: Vec<_> = expected.iter().filter(|m| m.1 == "/b").cloned().collect();
    let r = BagReader::open(&dir).unwrap();
    assert!(r.is_indexed());
    assert_eq!(read(&r, &[]), expected);
    assert_eq!(read(&r, &["/b"]), only_b);
    assert_eq!(r.time_range(), (expected[0].0, expected[2999].0));
    drop(r);
    // The same file without its summary.
    let cut = dir.join("cut.mcap");
    let bytes = std::fs::read(&s.mcap_path).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() - 40]).unwrap();
    let r = BagReader::open(&cut).unwrap();
    assert!(!r.is_indexed());
    assert_eq!(r.message_count(), 3000);
    assert_eq!(r.time_range(), (expected[0].0, expected[2999].0));
    assert_eq!(read(&r, &[]), expected);
    assert_eq!(read(&r, &["/b"]), only_b);
    assert_eq!(
        r.topic("/a").unwrap().message_count,
        3000 - only_b.len() as u64
    );
}

#[test]
fn readers_and_iterators_are_send_and_sync() {
    fn send_sync<T: Send + Sync + 'static>() {}
    send_sync::<BagReader>();
    send_sync::<egtqc_bag::Messages>();
    send_sync::<egtqc_bag::BagMessage>();
}

#[test]
fn recorder_records_from_the_caller_and_counts_drops() {
    let dir = tmp("recorder");
    let rec = Recorder::create(&dir, RecorderOptions::default()).unwrap();
    let js = rec
        .add_topic::<JointState>("/joint_states", QosSummary::default())
        .unwrap();
    let obs = rec
        .add_topic::<Observation>("/obs", QosSummary::default())
        .unwrap();
    assert!(matches!(
        rec.add_topic::<JointState>("/joint_states", QosSummary::default()),
        Err(egtqc_bag::BagError::DuplicateTopic(_))
    ));
    for i in 0..1000u64 {
        rec.record(js, i, &joint_state(i)).unwrap();
        if i % 10 == 0 {
            rec.record(obs, i, &observation(i as u32)).unwrap();
        }
    }
    let stats = rec.finish().unwrap();
    let written = stats.bag.message_count;
    assert_eq!(written + stats.dropped, 1100);
    let r = BagReader::open(&dir).unwrap();
    assert_eq!(r.message_count(), written);
    let first = r.messages(&["/joint_states"]).next().unwrap();
    assert_eq!(
        first.decode::<JointState>().unwrap(),
        joint_state(first.log_time)
    );

    // A one-slot queue with a slow consumer must drop rather than block.
    let dir = tmp("recorder-drop");
    let rec = Recorder::create(
        &dir,
        RecorderOptions {
            queue_capacity: 1,
            ..Default::default()
        },
    )
    .unwrap();
    let js = rec
        .add_topic::<JointState>("/j", QosSummary::default())
        .unwrap();
    let big = JointState {
        position: vec![0.0; 20_000],
        ..joint_state(0)
    };
    for i in 0..2000 {
        rec.record(js, i, &big).unwrap();
    }
    let dropped = rec.dropped();
    drop(rec); // finishes on drop
    let r = BagReader::open(&dir).unwrap();
    assert!(r.warnings().is_empty());
    assert_eq!(r.message_count() + dropped, 2000);
}

/// The real rosbag2 bags shipped with the tests (see `tests/fixtures/rosbag2/README.md`).
fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/rosbag2")
}

#[test]
fn every_message_of_every_rosbag2_fixture_decodes() {
    let root = fixtures();
    let expected = [
        ("jazzy_talker", 20),
        ("jazzy_cdr_test", 7),
        ("jazzy_bag_with_topics_and_service_events", 10),
    ];
    for (name, count) in expected {
        let dir = root.join(name);
        let r = BagReader::open(&dir).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(r.warnings().is_empty(), "{name}: {:?}", r.warnings());
        let meta = r.metadata().unwrap();
        assert_eq!(meta.message_count, count, "{name}");
        assert_eq!(r.message_count(), count, "{name}");
        for t in &meta.topics_with_message_count {
            let topic = r.topic(&t.topic_metadata.name);
            let n = topic.map_or(0, |t| t.message_count);
            assert_eq!(n, t.message_count, "{name} {}", t.topic_metadata.name);
        }
        let decoded = r.decode_all(&[]).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(decoded.len() as u64, count, "{name}");
    }
    // Known values: the talker's strings and the cdr_test BasicTypes.
    let r = BagReader::open(root.join("jazzy_talker")).unwrap();
    let chatter = r.decode_all(&["/topic"]).unwrap();
    let first = chatter[0].2.to_json();
    assert!(
        first["data"]
            .as_str()
            .unwrap()
            .starts_with("Hello, world! "),
        "{first}"
    );
    let r = BagReader::open(root.join("jazzy_cdr_test")).unwrap();
    let basic = r.decode_all(&["/test_topic"]).unwrap();
    let v = basic[0].2.to_json();
    assert!(v["bool_value"].is_boolean(), "{v}");
    assert!(v["float64_value"].is_number(), "{v}");
    let arrays = r.decode_all(&["/array_topic"]).unwrap();
    let a = arrays[0].2.to_json();
    assert_eq!(a["string_values"].as_array().unwrap().len(), 3, "{a}");
    assert_eq!(a["basic_types_values"].as_array().unwrap().len(), 3, "{a}");
    let r = BagReader::open(root.join("jazzy_bag_with_topics_and_service_events")).unwrap();
    let events = r.decode_all(&["/test_service1/_service_event"]).unwrap();
    assert_eq!(events.len(), 4);
    for (_, _, e) in &events {
        let e = e.to_json();
        assert!(e["info"]["event_type"].as_u64().unwrap() <= 3, "{e}");
        assert_eq!(e["info"]["client_gid"].as_array().unwrap().len(), 16, "{e}");
        let halves =
            e["request"].as_array().unwrap().len() + e["response"].as_array().unwrap().len();
        assert_eq!(halves, 1, "{e}");
    }
    // A single .mcap opens too, with its folder's metadata.
    let file = root.join("jazzy_talker/talker.mcap");
    let r = BagReader::open(&file).unwrap();
    assert_eq!(r.message_count(), 20);
    assert!(!r
        .warnings()
        .iter()
        .any(|w| matches!(w, BagWarning::MissingMetadata { .. })));
}
