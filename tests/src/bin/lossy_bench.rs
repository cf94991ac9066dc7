//! `lossy_bench`: the two nodes over a lossy, slow network. sim_bridge runs fetch:reach in real
//! time and egtqc_node serves the zoo's fetch-reach policy to it, learning online; both run
//! with the user-space impairment `libegtqc_lossy_net.so` preloaded (`tools/lossy_net/`: this
//! sandbox's kernel has no netem), once without it as the baseline and then at 5 % and 20 %
//! loss, 20 ± 5 ms delay, and 5 % loss with 20 ± 5 ms delay. Each run reports what the
//! bridge published, what the node received and learned, the gaps in the stream, the
//! commands each side counted, both watchdogs, whether the learner's numbers stayed finite
//! and what the shim dropped; printed as a Markdown table and written as JSON.
//!
//! ```text
//! lossy_bench [--quick] [--out DIR] [--seconds S] [--checkpoint DIR] [--shim PATH]
//! ```
//!
//! Every topic the two nodes use for the loop is reliable (`egtqc_ros::qos`), so the bench's
//! own subscriber (not impaired itself, but hearing the impaired senders) checks the
//! observation stream message by message: every `(episode, step)` must follow the one
//! before, from the first it hears to the bridge's last. The node is started first and the
//! bridge ends by itself (`--duration`), so the node hears the stream to its end.
//!
//! `cargo xtask bench lossy` runs it; it needs the workspace binaries and the shim
//! (`cargo build --release -p egtqc_lossy_net`).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use egtqc_msgs::{DiagnosticArray, Float64MultiArray, Observation};
use egtqc_summary::{BridgeSummary, PolicySummary};
use egtqc_tests::nodes::{binary, scratch, NodeProcess};
use egtqc_tests::{loopback_context, spawn_spinner, test_domain_id, workspace_root};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{MessageTypeName, Name, Node, NodeName, NodeOptions, QosProfile, Subscription};
use rustdds::mio1::{Events, Interest, Poll, Token};
use serde::de::DeserializeOwned;
use serde_json::{json, Value};

const TASK: &str = "fetch:reach";
/// fetch:reach's episodes: step 0 after the reset, then 50 steps (time limit).
const EPISODE_MESSAGES: u64 = 51;

/// One network condition.
#[derive(Clone, Copy)]
struct Condition {
    label: &'static str,
    /// `None`: the shim is not loaded at all (the baseline).
    shim: Option<(f64, f64, f64)>,
}

const CONDITIONS: [Condition; 5] = [
    Condition {
        label: "no shim",
        shim: None,
    },
    Condition {
        label: "5 % loss",
        shim: Some((0.05, 0.0, 0.0)),
    },
    Condition {
        label: "20 % loss",
        shim: Some((0.20, 0.0, 0.0)),
    },
    Condition {
        label: "20 ± 5 ms",
        shim: Some((0.0, 20.0, 5.0)),
    },
    Condition {
        label: "5 % + 20 ± 5 ms",
        shim: Some((0.05, 20.0, 5.0)),
    },
];

struct Options {
    out: PathBuf,
    seconds: u64,
    checkpoint: PathBuf,
    shim: PathBuf,
}

fn parse() -> Options {
    let release = binary("sim_bridge");
    let mut opts = Options {
        out: PathBuf::from("target/bench/lossy"),
        seconds: 60,
        checkpoint: workspace_root().join("zoo/fetch-reach/checkpoint"),
        shim: release.with_file_name("libegtqc_lossy_net.so"),
    };
    let mut args = std::env::args().skip(1);
    let value = |name: &str, args: &mut dyn Iterator<Item = String>| {
        args.next()
            .unwrap_or_else(|| panic!("{name} needs a value"))
    };
    while let Some(a) = args.next() {
        match a.as_str() {
            "--quick" => opts.seconds = 20,
            "--out" => opts.out = PathBuf::from(value("--out", &mut args)),
            "--seconds" => opts.seconds = value("--seconds", &mut args).parse().expect("S"),
            "--checkpoint" => opts.checkpoint = PathBuf::from(value("--checkpoint", &mut args)),
            "--shim" => opts.shim = PathBuf::from(value("--shim", &mut args)),
            other => panic!(
                "unknown argument {other} (use --quick, --out DIR, --seconds S, \
                 --checkpoint DIR, --shim PATH)"
            ),
        }
    }
    assert!(
        opts.shim.is_file(),
        "{} is missing: `cargo build --release -p egtqc_lossy_net`",
        opts.shim.display()
    );
    opts
}

/// One `/diagnostics` status of a node, the counters this bench follows.
#[derive(Clone, Copy, Default)]
struct Sample {
    at: Option<Instant>,
    /// The bridge's `commands_accepted`, the node's `observations`.
    traffic: u64,
    /// The bridge's `watchdog_steps`, the node's `watchdog_events`.
    watchdog: u64,
    /// The node's `stream_gaps` (0 for the bridge).
    gaps: u64,
}

/// What the bench's own subscriber heard of the observation stream, the commands and the
/// nodes' diagnostics.
#[derive(Default)]
struct Heard {
    observations: u64,
    /// Messages that did not follow the one before (a loss, a reorder, a repeat).
    breaks: u64,
    first: Option<(u32, u32)>,
    last: Option<(u32, u32)>,
    last_at: Option<Instant>,
    longest_silence: Duration,
    commands: u64,
    last_command_at: Option<Instant>,
    longest_command_gap: Duration,
    /// The bridge's and the node's diagnostics, in the order heard.
    bridge_diag: Vec<Sample>,
    node_diag: Vec<Sample>,
}
/// The position of `(episode, step)` in the bridge's stream (0: the first observation).
fn ordinal((episode, step): (u32, u32)) -> u64 {
    u64::from(episode) * EPISODE_MESSAGES + u64::from(step)
}

impl Heard {
    fn observation(&mut self, msg: &Observation, now: Instant) {
        let at = (msg.episode, msg.step);
        if let Some(prev) = self.last {
            let next = at == (prev.0, prev.1 + 1) || at == (prev.0 + 1, 0);
            self.breaks += u64::from(!next);
        }
        if let Some(t) = self.last_at {
            self.longest_silence = self.longest_silence.max(now - t);
        }
        self.first.get_or_insert(at);
        self.last = Some(at);
        self.last_at = Some(now);
        self.observations += 1;
    }

    fn command(&mut self, now: Instant) {
        if let Some(t) = self.last_command_at {
            self.longest_command_gap = self.longest_command_gap.max(now - t);
        }
        self.last_command_at = Some(now);
        self.commands += 1;
    }

    fn diagnostics(&mut self, msg: &DiagnosticArray, now: Instant) {
        for status in &msg.status {
            let get = |key: &str| {
                status
                    .values
                    .iter()
                    .find(|kv| kv.key == key)
                    .and_then(|kv| kv.value.parse::<u64>().ok())
            };
            if let (Some(gaps), Some(obs), Some(w)) = (
                get("stream_gaps"),
                get("observations"),
                get("watchdog_events"),
            ) {
                self.node_diag.push(Sample {
                    at: Some(now),
                    traffic: obs,
                    watchdog: w,
                    gaps,
                });
            } else if let (Some(acc), Some(w)) = (get("commands_accepted"), get("watchdog_steps")) {
                self.bridge_diag.push(Sample {
                    at: Some(now),
                    traffic: acc,
                    watchdog: w,
                    gaps: 0,
                });
            }
        }
    }
}

/// How a counter grew while the loop ran: from the first sample with traffic (the start-up,
/// discovery included, lies before it) to the last one heard before `end` (the bridge's exit;
/// `None`: the last heard). `None` without such samples.
fn in_loop(samples: &[Sample], end: Option<Instant>, pick: fn(&Sample) -> u64) -> Option<u64> {
    let first = samples.iter().find(|s| s.traffic > 0)?;
    let last = samples
        .iter()
        .rev()
        .find(|s| end.is_none_or(|e| s.at.is_some_and(|a| a <= e)))?;
    Some(pick(last).saturating_sub(pick(first)))
}

/// The bench's subscriber: reliable, as the nodes' own readers are.
struct Probe {
    _node: Node,
    observations: Subscription<Observation>,
    commands: Subscription<Float64MultiArray>,
    diagnostics: Subscription<DiagnosticArray>,
    poll: Poll,
}

fn subscription<M: DeserializeOwned + 'static>(
    node: &mut Node,
    topic: &str,
    (package, name): (&str, &str),
    poll: &Poll,
    token: usize,
) -> Subscription<M> {
    let qos = QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 100 });
    let topic = node
        .create_topic(
            &Name::parse(topic).expect("topic name"),
            MessageTypeName::new(package, name),
            &qos,
        )
        .expect("topic");
    let mut sub = node
        .create_subscription::<M>(&topic, None)
        .expect("subscription");
    poll.registry()
        .register(&mut sub, Token(token), Interest::READABLE)
        .expect("register");
    sub
}

impl Probe {
    fn new(domain: u16) -> Self {
        let ctx = loopback_context(domain).expect("context");
        let mut node = ctx
            .new_node(
                NodeName::new("/bench", "lossy_probe").unwrap(),
                NodeOptions::new(),
            )
            .expect("node");
        let poll = Poll::new().expect("poll");
        let observations = subscription(
            &mut node,
            "/sim_bridge/observation",
            ("egtqc_msgs", "Observation"),
            &poll,
            0,
        );
        let commands = subscription(
            &mut node,
            "/sim_bridge/commands",
            ("std_msgs", "Float64MultiArray"),
            &poll,
            1,
        );
        let diagnostics = subscription(
            &mut node,
            "/diagnostics",
            ("diagnostic_msgs", "DiagnosticArray"),
            &poll,
            2,
        );
        // The spinner thread ends with the node.
        let _ = spawn_spinner(&mut node).expect("spinner");
        Self {
            _node: node,
            observations,
            commands,
            diagnostics,
            poll,
        }
    }

    /// Takes what arrived within `wait`.
    fn listen(&mut self, heard: &mut Heard, events: &mut Events, wait: Duration) {
        let _ = self.poll.poll(events, Some(wait));
        let now = Instant::now();
        while let Ok(Some((msg, _))) = self.observations.take() {
            heard.observation(&msg, now);
        }
        while let Ok(Some(_)) = self.commands.take() {
            heard.command(now);
        }
        while let Ok(Some((msg, _))) = self.diagnostics.take() {
            heard.diagnostics(&msg, now);
        }
    }
}

/// What one condition's run gave.
struct Run {
    heard: Heard,
    /// When the bridge was seen to have exited.
    bridge_end: Instant,
    policy: PolicySummary,
    bridge: BridgeSummary,
    clean_exits: bool,
    /// The shim's reports, per process: (datagrams, dropped), summed over its lines.
    shim_bridge: (u64, u64),
    shim_node: (u64, u64),
}

/// Sums `datagrams` and `dropped` over the report lines in `path` (none: no shim).
fn shim_counts(path: &Path) -> (u64, u64) {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    text.lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .fold((0, 0), |(d, x), v| {
            (
                d + v["datagrams"].as_u64().unwrap_or(0),
                x + v["dropped"].as_u64().unwrap_or(0),
            )
        })
}

/// The shim's variables for one process (none for the baseline).
fn shim_env(c: Condition, opts: &Options, seed: u64, report: &Path) -> Vec<(String, String)> {
    let Some((loss, delay, jitter)) = c.shim else {
        return Vec::new();
    };
    vec![
        ("LD_PRELOAD".into(), opts.shim.display().to_string()),
        ("EGTQC_LOSSY_LOSS".into(), loss.to_string()),
        ("EGTQC_LOSSY_DELAY_MS".into(), delay.to_string()),
        ("EGTQC_LOSSY_JITTER_MS".into(), jitter.to_string()),
        ("EGTQC_LOSSY_SEED".into(), seed.to_string()),
        ("EGTQC_LOSSY_REPORT".into(), report.display().to_string()),
    ]
}

fn borrowed(env: &[(String, String)]) -> Vec<(&str, &str)> {
    env.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect()
}

/// Runs the node, then the bridge for `opts.seconds`, under condition `c`.
fn run(k: usize, c: Condition, opts: &Options, logs: &Path) -> Run {
    let domain = test_domain_id(120 + k as u16);
    let mut probe = Probe::new(domain);
    let ckpt = opts.checkpoint.display().to_string();
    let limit = (opts.seconds + 120).to_string();
    let autosave = format!("autosave_dir:={}", logs.join("autosave").display());
    let online = format!("save_directory:={}", logs.join("online").display());
    let node_env = shim_env(
        c,
        opts,
        2000 + k as u64,
        &logs.join("egtqc_node.lossy.jsonl"),
    );
    #[rustfmt::skip]
    let node_args = [
        "--checkpoint", &ckpt, "--task", TASK, "--duration", &limit, "--ros-args",
        "-p", "save_on_exit:=false", "-p", "autosave_seconds:=0.0", "-p", &autosave,
        "-p", &online, "-p", "learning:=true",
    ];
    let node =
        NodeProcess::spawn_with_env("egtqc_node", &node_args, &borrowed(&node_env), domain, logs);
    // The node loads its checkpoint and joins the domain before the bridge starts.
    let mut heard = Heard::default();
    let mut events = Events::with_capacity(16);
    let start = Instant::now() + Duration::from_secs(3);
    while Instant::now() < start {
        probe.listen(&mut heard, &mut events, Duration::from_millis(20));
    }
    let bridge_env = shim_env(
        c,
        opts,
        1000 + k as u64,
        &logs.join("sim_bridge.lossy.jsonl"),
    );
    let seconds = opts.seconds.to_string();
    let mut bridge = NodeProcess::spawn_with_env(
        "sim_bridge",
        &["--task", TASK, "--duration", &seconds],
        &borrowed(&bridge_env),
        domain,
        logs,
    );
    let deadline = Instant::now() + Duration::from_secs(opts.seconds + 60);
    while bridge.running() && Instant::now() < deadline {
        probe.listen(&mut heard, &mut events, Duration::from_millis(5));
    }
    let bridge = bridge.wait(Duration::from_secs(30));
    let bridge_end = Instant::now();
    // What is still on its way (retransmissions, held datagrams) and the node's diagnostics
    // after the stream ended.
    let drain = Instant::now() + Duration::from_secs(4);
    while Instant::now() < drain {
        probe.listen(&mut heard, &mut events, Duration::from_millis(5));
    }
    let node = node.terminate(Duration::from_secs(60));
    Run {
        clean_exits: bridge.status.success() && node.status.success(),
        policy: node.policy_summary(),
        bridge: bridge.bridge_summary(),
        heard,
        bridge_end,
        shim_bridge: shim_counts(&logs.join("sim_bridge.lossy.jsonl")),
        shim_node: shim_counts(&logs.join("egtqc_node.lossy.jsonl")),
    }
}

/// Observations the bridge published: the first on activation, one per step, and the first
/// of each episode after the first.
fn published(b: &BridgeSummary) -> u64 {
    1 + b.steps + b.episodes
}

fn summarize(c: Condition, r: &Run) -> Value {
    let h = &r.heard;
    let p = &r.policy;
    let b = &r.bridge;
    // From the first observation the probe heard to the bridge's last: each one heard?
    let span = h
        .first
        .map_or(0, |f| published(b).saturating_sub(ordinal(f)));
    // Not heard between the first and the last heard (lost for good inside the stream), and
    // after the last heard (the bridge exited before it could repair them).
    let inside = h.first.zip(h.last).map_or(0, |(f, l)| {
        (ordinal(l) + 1)
            .saturating_sub(ordinal(f))
            .saturating_sub(h.observations)
    });
    let tail = h
        .last
        .map_or(0, |l| published(b).saturating_sub(ordinal(l) + 1));
    let end = Some(r.bridge_end);
    let ms = |d: Duration| (d.as_secs_f64() * 1e3 * 10.0).round() / 10.0;
    let (loss, delay, jitter) = c.shim.unwrap_or_default();
    json!({
        "condition": c.label,
        "shim": c.shim.is_some(),
        "loss": loss, "delay_ms": delay, "jitter_ms": jitter,
        "probe_missing_inside": inside,
        "probe_missing_tail": tail,
        "bridge_watchdog_steps_in_loop": in_loop(&h.bridge_diag, None, |s| s.watchdog),
        "node_watchdog_events_in_loop": in_loop(&h.node_diag, end, |s| s.watchdog),
        "node_stream_gaps_in_loop": in_loop(&h.node_diag, end, |s| s.gaps),
        "node_stream_gaps": h.node_diag.last().map(|s| s.gaps),
        "bridge_steps": b.steps,
        "bridge_published_observations": published(b),
        "bridge_publish_failures": b.publish_failures,
        "bridge_commands_accepted": b.commands_accepted,
        "bridge_commands_rejected": b.commands_rejected,
        "bridge_malformed": b.malformed,
        "bridge_watchdog_steps": b.watchdog_steps,
        "bridge_overruns": b.timing.overruns,
        "probe_observations": h.observations,
        "probe_expected_observations": span,
        "probe_breaks": h.breaks,
        "probe_longest_silence_ms": ms(h.longest_silence),
        "probe_commands": h.commands,
        "probe_longest_command_gap_ms": ms(h.longest_command_gap),
        "node_observations": p.counters.observations,
        "node_rejected_observations": p.counters.rejected_observations,
        "node_commands": p.counters.commands,
        "node_safe_commands": p.counters.safe_commands,
        "node_watchdog_events": p.counters.watchdog_events,
        "transitions": p.learner.transitions,
        "dropped_transitions": p.learner.dropped_transitions,
        "updates": p.learner.updates,
        "gamma_h": p.learner.gamma_h,
        "alpha": p.learner.alpha,
        "learner_finite": p.learner.gamma_h.is_finite() && p.learner.alpha.is_finite(),
        "clean_exits": r.clean_exits,
        "shim_bridge_datagrams": r.shim_bridge.0,
        "shim_bridge_dropped": r.shim_bridge.1,
        "shim_node_datagrams": r.shim_node.0,
        "shim_node_dropped": r.shim_node.1,
    })
}

const HEADER: &str =
    "| network | bridge published obs | probe heard / expected (missing inside, at the end) | \
    longest obs silence | node obs | transitions | node stream gaps (in loop) | \
    node commands (+ zero) | bridge accepted | bridge watchdog steps (in loop) | \
    node watchdog events (in loop) | updates | γ_H, α finite | shim dropped: bridge / node |\n\
    |---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|";

/// A value of the summary as a cell (`–` for none).
fn cell(v: &Value) -> String {
    match v {
        Value::Null => "–".into(),
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn row(v: &Value) -> String {
    let dropped = |who: &str| {
        let d = v[format!("shim_{who}_dropped")].as_u64().unwrap_or(0);
        let n = v[format!("shim_{who}_datagrams")].as_u64().unwrap_or(0);
        format!("{d} of {n} ({:.1} %)", 100.0 * d as f64 / n.max(1) as f64)
    };
    let shim = if v["shim"].as_bool() == Some(true) {
        format!("{} / {}", dropped("bridge"), dropped("node"))
    } else {
        "–".into()
    };
    let c = |k: &str| cell(&v[k]);
    format!(
        "| {} | {} | {} / {} ({}, {}) | {} ms | {} | {} | {} ({}) | {} (+{}) | {} | {} ({}) | {} ({}) | {} | {} | {} |",
        c("condition"),
        c("bridge_published_observations"),
        c("probe_observations"),
        c("probe_expected_observations"),
        c("probe_missing_inside"),
        c("probe_missing_tail"),
        c("probe_longest_silence_ms"),
        c("node_observations"),
        c("transitions"),
        c("node_stream_gaps"),
        c("node_stream_gaps_in_loop"),
        c("node_commands"),
        c("node_safe_commands"),
        c("bridge_commands_accepted"),
        c("bridge_watchdog_steps"),
        c("bridge_watchdog_steps_in_loop"),
        c("node_watchdog_events"),
        c("node_watchdog_events_in_loop"),
        c("updates"),
        if v["learner_finite"].as_bool() == Some(true) {
            "yes"
        } else {
            "NO"
        },
        shim,
    )
}

fn main() {
    let opts = parse();
    let tmp = scratch("lossy-bench");
    let mut results = Vec::new();
    let mut rows = vec![HEADER.to_string()];
    for (k, c) in CONDITIONS.iter().enumerate() {
        println!(
            "lossy_bench: {TASK} in real time, {} for {} s ...",
            c.label, opts.seconds
        );
        let logs = tmp.path().join(format!("run-{k}"));
        let r = run(k, *c, &opts, &logs);
        let v = summarize(*c, &r);
        println!("{v}");
        rows.push(row(&v));
        results.push(v);
    }
    let table = rows.join("\n");
    println!("\n{table}\n");
    std::fs::create_dir_all(&opts.out).expect("out dir");
    let json = json!({"task": TASK, "seconds": opts.seconds,
                      "checkpoint": opts.checkpoint.display().to_string(), "runs": results});
    std::fs::write(
        opts.out.join("lossy.json"),
        serde_json::to_string_pretty(&json).unwrap(),
    )
    .expect("write json");
    std::fs::write(opts.out.join("lossy.md"), format!("{table}\n")).expect("write table");
    println!("results: {}", opts.out.join("lossy.json").display());
}
