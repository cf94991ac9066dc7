//! `autosave_bench`: what the policy node's autosave costs the control loop. sim_bridge runs
//! dmc:walker-walk in real time (40 Hz) and egtqc_node drives it, learning online, from a
//! checkpoint holding a realistic replay buffer; the benchmark subscribes to the commands
//! itself and measures the gaps between them, once without autosave and once autosaving
//! every few seconds, and the longest gap that overlaps a save (the saves' windows come from
//! the node's log, seen as it is written). Printed as a table and written as JSON.
//!
//! ```text
//! autosave_bench [--quick] [--out DIR] [--transitions N[,N…]] [--seconds S] [--every P]
//!                [--no-learning]
//! ```
//!
//! `--no-learning` serves without updates (transitions are still stored and saved), to tell
//! what the save itself costs the loop from what the learner's catching up after it does
//! (after a save it owes the updates of the transitions that waited, up to its backlog cap,
//! and runs them back to back).
//!
//! `cargo xtask bench autosave` runs it; it needs the workspace binaries.

use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use egtqc_msgs::Float64MultiArray;
use egtqc_summary::{BridgeSummary, PolicySummary};
use egtqc_tests::nodes::{scratch, train_checkpoint, NodeProcess};
use egtqc_tests::{loopback_context, spawn_spinner, test_domain_id};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions, QosProfile};
use rustdds::mio1::{Events, Interest, Poll, Token};
use serde_json::{json, Value};

const TASK: &str = "dmc:walker-walk";
/// The task's control period (40 Hz).
const PERIOD_MS: f64 = 25.0;

struct Options {
    out: PathBuf,
    transitions: Vec<u64>,
    seconds: u64,
    every: f64,
    learning: bool,
}

fn parse() -> Options {
    let mut opts = Options {
        out: PathBuf::from("target/bench/autosave"),
        transitions: vec![100_000, 1_000_000],
        seconds: 40,
        every: 5.0,
        learning: true,
    };
    let mut args = std::env::args().skip(1);
    let value = |name: &str, args: &mut dyn Iterator<Item = String>| {
        args.next()
            .unwrap_or_else(|| panic!("{name} needs a value"))
    };
    while let Some(a) = args.next() {
        match a.as_str() {
            "--quick" => {
                opts.transitions = vec![50_000];
                opts.seconds = 20;
            }
            "--out" => opts.out = PathBuf::from(value("--out", &mut args)),
            "--transitions" => {
                opts.transitions = value("--transitions", &mut args)
                    .split(',')
                    .map(|n| n.parse().expect("--transitions N[,N…]"))
                    .collect();
            }
            "--seconds" => opts.seconds = value("--seconds", &mut args).parse().expect("S"),
            "--every" => opts.every = value("--every", &mut args).parse().expect("P"),
            "--no-learning" => opts.learning = false,
            other => panic!(
                "unknown argument {other} (use --quick, --out DIR, --transitions N[,N…], \
                 --seconds S, --every P, --no-learning)"
            ),
        }
    }
    opts
}

/// A walker-walk checkpoint whose replay buffer holds `transitions` random-action steps
/// (no updates: collecting them takes seconds), with the shipped run file's learner.
fn checkpoint(dir: &Path, transitions: u64) -> PathBuf {
    std::fs::create_dir_all(dir).expect("run folder");
    let run_file = dir.join("run.toml");
    std::fs::write(
        &run_file,
        format!(
            "[train]\ntask = \"{TASK}\"\nsteps = {transitions}\nlearning_starts = {transitions}\n\
             eval_interval = {transitions}\neval_episodes = 1\nlog_interval = {transitions}\n\
             checkpoint_interval = 0\n"
        ),
    )
    .expect("run file");
    train_checkpoint(dir, &["--config".as_ref(), run_file.as_os_str()])
}

/// What one session measured.
struct Session {
    /// Arrival times of the commands, after the warm-up.
    arrivals: Vec<Instant>,
    /// The autosaves' windows, from the node's log: (start, end).
    saves: Vec<(Instant, Instant)>,
    policy: PolicySummary,
    bridge: BridgeSummary,
    peak_rss_kib: Option<u64>,
}

/// The node's stderr as it grows: new complete lines since the last look.
struct Tail {
    file: PathBuf,
    at: u64,
    partial: String,
}

impl Tail {
    fn lines(&mut self) -> Vec<String> {
        let Ok(mut f) = std::fs::File::open(&self.file) else {
            return Vec::new();
        };
        if f.seek(SeekFrom::Start(self.at)).is_err() {
            return Vec::new();
        }
        let mut text = String::new();
        let n = f.read_to_string(&mut text).unwrap_or(0);
        self.at += n as u64;
        self.partial.push_str(&text);
        let mut lines: Vec<String> = self.partial.split('\n').map(String::from).collect();
        self.partial = lines.pop().unwrap_or_default();
        lines
    }
}

/// The duration an autosave log line reports (`autosave 3 to DIR in 0.123 s: …`).
fn save_seconds(line: &str) -> Option<f64> {
    let (_, after) = line.split_once(" in ")?;
    let (secs, _) = after.split_once(" s: ")?;
    line.contains("autosave ").then(|| secs.parse().ok())?
}

/// `VmHWM` (peak resident memory) of process `pid` in KiB.
fn peak_rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// Runs the bridge and the node (autosaving every `every` seconds when given) for `seconds`
/// of measurement and returns what it saw.
fn session(domain: u16, ckpt: &Path, every: Option<f64>, opts: &Options, logs: &Path) -> Session {
    let seconds = opts.seconds;
    let limit = (seconds + 60).to_string();
    let bridge = NodeProcess::spawn(
        "sim_bridge",
        &["--task", TASK, "--duration", &limit],
        domain,
        logs,
    );
    let ckpt_arg = ckpt.display().to_string();
    let auto = format!("autosave_dir:={}", logs.join("autosave").display());
    let secs = format!("autosave_seconds:={}", every.unwrap_or(0.0));
    let node = NodeProcess::spawn(
        "egtqc_node",
        &[
            "--checkpoint",
            &ckpt_arg,
            "--task",
            TASK,
            "--duration",
            &limit,
            "--ros-args",
            "-p",
            "save_on_exit:=false",
            "-p",
            &auto,
            "-p",
            &secs,
            "-p",
            if opts.learning {
                "learning:=true"
            } else {
                "learning:=false"
            },
        ],
        domain,
        logs,
    );
    let mut tail = Tail {
        file: logs.join("egtqc_node.stderr"),
        at: 0,
        partial: String::new(),
    };

    let ctx = loopback_context(domain).expect("context");
    let mut probe = ctx
        .new_node(
            NodeName::new("/bench", "command_probe").unwrap(),
            NodeOptions::new(),
        )
        .expect("node");
    let qos = QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 });
    let topic = probe
        .create_topic(
            &Name::parse("/sim_bridge/commands").unwrap(),
            MessageTypeName::new("std_msgs", "Float64MultiArray"),
            &qos,
        )
        .expect("topic");
    let mut sub = probe
        .create_subscription::<Float64MultiArray>(&topic, None)
        .expect("subscription");
    let _spinner = spawn_spinner(&mut probe).expect("spinner");
    let mut poll = Poll::new().expect("poll");
    poll.registry()
        .register(&mut sub, Token(0), Interest::READABLE)
        .expect("register");
    let mut events = Events::with_capacity(8);

    let started = Instant::now();
    let mut first = None;
    let mut arrivals = Vec::new();
    let mut saves = Vec::new();
    loop {
        let _ = poll.poll(&mut events, Some(Duration::from_millis(5)));
        while let Ok(Some(_)) = sub.take() {
            let now = Instant::now();
            let since = *first.get_or_insert(now);
            // Three seconds of warm-up: discovery, the first updates.
            if now.duration_since(since) > Duration::from_secs(3) {
                arrivals.push(now);
            }
        }
        for line in tail.lines() {
            if let Some(s) = save_seconds(&line) {
                let end = Instant::now();
                saves.push((end - Duration::from_secs_f64(s), end));
            }
        }
        match first {
            Some(f) if f.elapsed() > Duration::from_secs(seconds + 3) => break,
            None if started.elapsed() > Duration::from_secs(90) => {
                panic!("no command in 90 s:\n{}", node.logs())
            }
            _ => {}
        }
    }
    let peak_rss_kib = node.pid().and_then(peak_rss_kib);
    let node = node.terminate(Duration::from_secs(60));
    let bridge = bridge.terminate(Duration::from_secs(30));
    Session {
        arrivals,
        saves,
        policy: node.policy_summary(),
        bridge: bridge.bridge_summary(),
        peak_rss_kib,
    }
}

/// The gaps between successive commands, in ms, each with its end points.
fn gaps(arrivals: &[Instant]) -> Vec<(f64, Instant, Instant)> {
    arrivals
        .windows(2)
        .map(|w| ((w[1] - w[0]).as_secs_f64() * 1e3, w[0], w[1]))
        .collect()
}

fn summarize(s: &Session) -> Value {
    let g = gaps(&s.arrivals);
    let mut ms: Vec<f64> = g.iter().map(|x| x.0).collect();
    ms.sort_by(f64::total_cmp);
    let pick = |q: f64| ms.get(((ms.len().max(1) - 1) as f64 * q).round() as usize);
    let during: Vec<f64> = g
        .iter()
        .filter(|(_, a, b)| s.saves.iter().any(|(from, to)| a < to && b > from))
        .map(|x| x.0)
        .collect();
    let late = ms.iter().filter(|&&x| x > 2.0 * PERIOD_MS).count();
    // Each gap over two periods, with where it ended relative to the nearest save's end (ms;
    // negative: before that save ended), to tell a save's doing from the machine's.
    let long: Vec<Value> = g
        .iter()
        .filter(|x| x.0 > 2.0 * PERIOD_MS)
        .map(|(gap, _, end)| {
            let offset = s
                .saves
                .iter()
                .map(|(_, to)| {
                    if end >= to {
                        (*end - *to).as_secs_f64() * 1e3
                    } else {
                        -(*to - *end).as_secs_f64() * 1e3
                    }
                })
                .min_by(|a, b| a.abs().total_cmp(&b.abs()));
            json!({"gap_ms": gap, "from_nearest_save_end_ms": offset})
        })
        .collect();
    let a = &s.policy.learner.autosave;
    json!({
        "commands": s.arrivals.len(),
        "gap_p50_ms": pick(0.5),
        "gap_p99_ms": pick(0.99),
        "gap_max_ms": ms.last(),
        "gaps_over_2_periods": late,
        "long_gaps": long,
        "gaps_during_saves": during.len(),
        "gap_max_during_save_ms": during.iter().copied().reduce(f64::max),
        "autosaves": a.autosaves,
        "autosave_failures": a.autosave_failures,
        "longest_autosave_s": a.longest_autosave_seconds,
        "last_autosave_s": a.last_autosave_seconds,
        "updates": s.policy.learner.updates,
        "buffer_size": s.policy.learner.buffer_size,
        "bridge_steps": s.bridge.steps,
        "bridge_watchdog_steps": s.bridge.watchdog_steps,
        "node_peak_rss_mib": s.peak_rss_kib.map(|k| k as f64 / 1024.0),
    })
}

fn ms(v: &Value) -> String {
    v.as_f64().map_or("–".into(), |x| format!("{x:.1} ms"))
}

fn row(buffer: u64, label: &str, v: &Value) -> String {
    format!(
        "| {buffer} | {label} | {} | {} | {} | {} | {} | {} | {} | {} |",
        v["commands"],
        ms(&v["gap_p50_ms"]),
        ms(&v["gap_p99_ms"]),
        ms(&v["gap_max_ms"]),
        ms(&v["gap_max_during_save_ms"]),
        v["autosaves"],
        v["longest_autosave_s"]
            .as_f64()
            .map_or("–".into(), |x| format!("{x:.3} s")),
        v["node_peak_rss_mib"]
            .as_f64()
            .map_or("–".into(), |x| format!("{x:.0} MiB")),
    )
}

fn main() {
    let opts = parse();
    let tmp = scratch("autosave-bench");
    let dir = tmp.path();
    let mut results = Vec::new();
    let mut rows = vec![
        "| buffer | autosave | commands | p50 gap | p99 gap | longest gap | longest gap during a save | autosaves | longest save | node peak RSS |".to_string(),
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|".to_string(),
    ];
    for (k, &n) in opts.transitions.iter().enumerate() {
        println!("autosave_bench: collecting {n} transitions of {TASK} ...");
        let ckpt = checkpoint(&dir.join(format!("train-{n}")), n);
        let replay = std::fs::metadata(ckpt.join("replay.safetensors")).map_or(0, |m| m.len());
        println!(
            "autosave_bench: replay file {:.1} MiB",
            replay as f64 / (1 << 20) as f64
        );
        let every = format!("every {} s", opts.every);
        for (j, (label, period)) in [("off", None), (every.as_str(), Some(opts.every))]
            .into_iter()
            .enumerate()
        {
            println!(
                "autosave_bench: {n} transitions, autosave {label}, {} s ...",
                opts.seconds
            );
            let logs = dir.join(format!("session-{n}-{j}"));
            let domain = test_domain_id(95 + (2 * k + j) as u16);
            let s = session(domain, &ckpt, period, &opts, &logs);
            let v = summarize(&s);
            rows.push(row(n, label, &v));
            results.push(json!({
                "transitions": n,
                "replay_file_bytes": replay,
                "autosave": label,
                "result": v,
            }));
        }
    }
    let table = rows.join("\n");
    println!("\n{table}\n");
    let learning = if opts.learning {
        "learning online at 1 update per transition"
    } else {
        "not learning (transitions stored)"
    };
    println!(
        "{TASK} in real time ({PERIOD_MS} ms control period), {learning}; gaps measured by a \
         subscriber to /sim_bridge/commands after 3 s of warm-up."
    );
    std::fs::create_dir_all(&opts.out).expect("out dir");
    let json = json!({"task": TASK, "seconds": opts.seconds, "every": opts.every,
                      "learning": opts.learning, "runs": results});
    std::fs::write(
        opts.out.join("autosave.json"),
        serde_json::to_string_pretty(&json).unwrap(),
    )
    .expect("write json");
    std::fs::write(opts.out.join("autosave.md"), format!("{table}\n")).expect("write table");
    println!("results: {}", opts.out.join("autosave.json").display());
}
