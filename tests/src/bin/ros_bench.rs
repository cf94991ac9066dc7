//! `ros_bench`: latency and timing of the ROS 2 side, printed as a table and written as JSON.
//!
//! - `get_action` round trip from a Rust ros2-client client (mio, no sleeps) and from rclpy
//!   (`peer.py bench-call`), against a running `egtqc_node` on loopback;
//! - single-observation inference inside the node's process (`Policy::decide`), i.e. the
//!   floor under both round trips;
//! - control-loop lateness of `sim_bridge` in real time at the task's rate, with and without
//!   recording the session (what recording costs the loop).
//!
//! `cargo xtask bench ros` runs it; it needs `cargo xtask provision` and the workspace
//! binaries.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use egtqc_core::rng::Rng;
use egtqc_msgs::{GetActionRequest, GetActionResponse};
use egtqc_node::policy::{Policy, Snapshot};
use egtqc_summary::BridgeSummary;
use egtqc_tests::nodes::{scratch, tiny_checkpoint, NodeProcess};
use egtqc_tests::{loopback_context, spawn_spinner, test_domain_id, RosPeer};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{Name, NodeName, NodeOptions, QosProfile, ServiceMapping, ServiceTypeName};
use rustdds::mio1::{Events, Interest, Poll, Token};
use serde_json::{json, Value};

struct Options {
    quick: bool,
    out: PathBuf,
}

fn parse() -> Options {
    let mut opts = Options {
        quick: false,
        out: PathBuf::from("target/bench/ros"),
    };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--quick" => opts.quick = true,
            "--out" => opts.out = PathBuf::from(args.next().expect("--out DIR")),
            other => panic!("unknown argument {other} (use --quick, --out DIR)"),
        }
    }
    opts
}

fn percentiles(mut v: Vec<f64>) -> Value {
    v.sort_by(f64::total_cmp);
    let pick = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    json!({"n": v.len(), "p50": pick(0.5), "p99": pick(0.99), "max": v[v.len() - 1],
           "mean": v.iter().sum::<f64>() / v.len() as f64})
}

/// µs per `Policy::decide` (deterministic, Pendulum-sized input, default 2×256 networks).
fn inference(checkpoint: &Path, n: usize) -> Value {
    let loaded = egtqc_node::load::load(checkpoint, None).expect("load checkpoint");
    let kept = loaded.checkpoint.meta.config.learner.kept_atoms();
    let mut policy = Policy::new(
        Snapshot::of(&loaded.checkpoint.learner, 1),
        loaded.spec(),
        loaded.goal_dim(),
        kept,
    );
    let mut rng = Rng::seed_from_u64(0);
    let obs = [0.3, -0.9, 0.1];
    let mut samples = Vec::with_capacity(n);
    for _ in 0..n {
        let t = Instant::now();
        let d = policy
            .decide(&obs, &[], true, &mut rng)
            .expect("valid request");
        samples.push(t.elapsed().as_secs_f64() * 1e6);
        std::hint::black_box(d);
    }
    percentiles(samples)
}

/// ms per `get_action` call from a Rust client: send, then wait on mio for the response.
fn rust_round_trip(domain: u16, n: usize) -> Value {
    let ctx = loopback_context(domain).expect("context");
    let mut node = ctx
        .new_node(
            NodeName::new("/bench", "rust_client").unwrap(),
            NodeOptions::new(),
        )
        .expect("node");
    let qos = QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 });
    let mut client = node
        .create_client::<GetActionRequest, GetActionResponse>(
            ServiceMapping::Enhanced,
            &Name::new("/egtqc_policy", "get_action").unwrap(),
            &ServiceTypeName::new("egtqc_msgs", "GetAction"),
            qos.clone(),
            qos,
        )
        .expect("client");
    let _spinner = spawn_spinner(&mut node).expect("spinner");
    let mut poll = Poll::new().expect("poll");
    poll.registry()
        .register(&mut client, Token(0), Interest::READABLE)
        .expect("register");
    let mut events = Events::with_capacity(8);
    let request = GetActionRequest {
        observation: vec![0.3, -0.9, 0.1],
        desired_goal: vec![],
        deterministic: true,
    };

    // One call: returns its duration, or None when no answer came within `limit`.
    let mut call = |limit: Duration| -> Option<f64> {
        let t = Instant::now();
        let id = client.send_request(request.clone()).ok()?;
        loop {
            while let Ok(Some((rid, resp))) = client.receive_response() {
                if rid == id {
                    assert!(resp.success, "{}", resp.message);
                    return Some(t.elapsed().as_secs_f64() * 1e3);
                }
            }
            let left = limit.checked_sub(t.elapsed())?;
            let _ = poll.poll(&mut events, Some(left.min(Duration::from_millis(50))));
        }
    };
    // Discovery: retry until the service answers (the first sample may wait for matching).
    let started = Instant::now();
    while call(Duration::from_millis(500)).is_none() {
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "get_action never answered"
        );
    }
    for _ in 0..50 {
        call(Duration::from_secs(2)).expect("warm-up call");
    }
    let samples: Vec<f64> = (0..n)
        .map(|_| call(Duration::from_secs(2)).expect("timed call"))
        .collect();
    percentiles(samples)
}

/// sim_bridge alone in real time for `seconds`: its own lateness summary.
fn bridge_timing(
    domain: u16,
    task: &str,
    seconds: u64,
    record: Option<&Path>,
    logs: &Path,
) -> BridgeSummary {
    let duration = seconds.to_string();
    let mut args = vec!["--task", task, "--duration", &duration];
    let rec;
    if let Some(dir) = record {
        rec = dir.to_string_lossy().into_owned();
        args.extend(["--record", &rec]);
    }
    let bridge = NodeProcess::spawn("sim_bridge", &args, domain, logs);
    let exit = bridge.wait(Duration::from_secs(seconds + 30));
    assert!(exit.status.success(), "{exit:?}");
    exit.bridge_summary()
}

fn main() {
    let opts = parse();
    let tmp = scratch("ros-bench");
    let dir = tmp.path();
    let calls = if opts.quick { 200 } else { 2000 };
    let seconds = if opts.quick { 6 } else { 20 };
    println!("ros_bench: training a small checkpoint ...");
    let checkpoint = tiny_checkpoint(&dir.join("train"));

    println!("ros_bench: in-process inference ...");
    let infer = inference(&checkpoint, calls * 10);

    let domain = test_domain_id(91);
    let ckpt = checkpoint.to_string_lossy().into_owned();
    let node = NodeProcess::spawn(
        "egtqc_node",
        &[
            "--checkpoint",
            &ckpt,
            "--duration",
            "600",
            "--ros-args",
            "-p",
            "learning:=false",
            "-p",
            "watchdog_timeout:=1000.0",
        ],
        domain,
        dir,
    );
    println!("ros_bench: get_action from Rust ({calls} calls) ...");
    let rust = rust_round_trip(domain, calls);
    println!("ros_bench: get_action from rclpy ...");
    let peer = RosPeer::for_test(domain);
    let request =
        json!({"observation": [0.3, -0.9, 0.1], "desired_goal": [], "deterministic": true});
    let py_calls = (calls / 4).max(100).to_string();
    let lines = peer
        .run(
            &[
                "bench-call",
                "/egtqc_policy/get_action",
                "egtqc_msgs/srv/GetAction",
                &request.to_string(),
                "--count",
                &py_calls,
            ],
            Duration::from_secs(120),
        )
        .unwrap_or_else(|e| panic!("{e}"));
    let rclpy = lines
        .into_iter()
        .find(|l| l["kind"] == "latency")
        .expect("latency line");
    drop(node);

    println!("ros_bench: sim_bridge loop timing, fetch:reach at 25 Hz, {seconds} s each ...");
    let plain = bridge_timing(test_domain_id(92), "fetch:reach", seconds, None, dir);
    let recorded = bridge_timing(
        test_domain_id(93),
        "fetch:reach",
        seconds,
        Some(&dir.join("rec")),
        dir,
    );

    let results = json!({
        "inference_us": infer,
        "get_action_rust_ms": rust,
        "get_action_rclpy_ms": rclpy,
        "bridge_plain": plain,
        "bridge_recording": recorded,
        "quick": opts.quick,
    });
    let row = |name: &str, v: &Value, unit: &str, p50: &str, p99: &str| {
        format!(
            "| {name} | {:.3} {unit} | {:.3} {unit} | {:.3} {unit} |",
            v[p50].as_f64().unwrap_or(f64::NAN),
            v[p99].as_f64().unwrap_or(f64::NAN),
            v["max"]
                .as_f64()
                .or(v["max_ms"].as_f64())
                .unwrap_or(f64::NAN)
        )
    };
    // The bridge's lateness from its summary's fields, not looked up by key.
    let lateness = |name: &str, s: &BridgeSummary| {
        let t = &s.timing;
        format!(
            "| {name} | {:.3} µs | {:.3} µs | {:.3} µs |",
            t.p50_us, t.p99_us, t.max_us
        )
    };
    let table = [
        "| measurement | p50 | p99 | max |".to_string(),
        "|---|---:|---:|---:|".to_string(),
        row(
            "Policy::decide in-process",
            &results["inference_us"],
            "µs",
            "p50",
            "p99",
        ),
        row(
            "get_action round trip, Rust client",
            &results["get_action_rust_ms"],
            "ms",
            "p50",
            "p99",
        ),
        row(
            "get_action round trip, rclpy client",
            &results["get_action_rclpy_ms"],
            "ms",
            "p50_ms",
            "p99_ms",
        ),
        lateness("sim_bridge tick lateness, no recording", &plain),
        lateness("sim_bridge tick lateness, recording", &recorded),
    ]
    .join("\n");
    println!("\n{table}\n");
    println!(
        "recorded {} messages while stepping ({} dropped)",
        recorded.recorded_messages, recorded.recording_dropped
    );
    std::fs::create_dir_all(&opts.out).expect("out dir");
    std::fs::write(
        opts.out.join("ros.json"),
        serde_json::to_string_pretty(&results).unwrap(),
    )
    .expect("write json");
    std::fs::write(opts.out.join("ros.md"), format!("{table}\n")).expect("write table");
    println!("results: {}", opts.out.join("ros.json").display());
}
