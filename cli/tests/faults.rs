//! SIGKILL at chosen moments: `egtqc train` and `egtqc sweep` are killed at ten points each,
//! drawn by a seeded RNG across the run — while it updates, in the middle of an evaluation,
//! and after every stage of a checkpoint save — and each time continued (`--resume`, or the
//! sweep run again); the final checkpoint must equal the uninterrupted run's byte for byte,
//! file by file, and after every kill the last complete checkpoint must load.
//!
//! A signal cannot be timed from outside to land between two renames of a save, so the run is
//! asked to wait there (the hidden `EGTQC_FAULT_*` hooks: `egtqc_core::checkpoint::fault`,
//! `cli/src/fault.rs`) and killed when its log says it is waiting; kills during updates come a
//! moment after a round the run marks, while it keeps computing. The uninterrupted runs use no
//! hook at all, so the comparison also shows the hooks change no byte.
//!
//! `EGTQC_FAULT_SEED` picks another draw of the kill points (the default is fixed).

use std::collections::BTreeMap;
use std::fs;
use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

use egtqc_core::checkpoint;

mod common;
use common::{text, tiny_grid};

/// What a paused or marking process logs (`egtqc_core::checkpoint::fault::MARKER`).
const MARKER: &str = "egtqc-fault: paused at";
/// How long a run may take to reach its kill point.
const REACH: Duration = Duration::from_secs(60);
/// Steps, and the checkpoint and evaluation intervals of the runs.
const STEPS: u64 = 1200;
const SAVE_EVERY: u64 = 200;
const EVAL_EVERY: u64 = 300;
/// The stages of a save, in order (`egtqc_core::checkpoint::SaveStage`).
const STAGES: [&str; 5] = [
    "ModelWritten",
    "ReplayWritten",
    "MetaWritten",
    "OldSetAside",
    "NewInPlace",
];

/// SplitMix64: the test's own seeded draws.
struct Draw(u64);

impl Draw {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `lo..=hi`.
    fn range(&mut self, lo: u64, hi: u64) -> u64 {
        lo + self.next() % (hi - lo + 1)
    }

    /// `items`, shuffled.
    fn shuffled<T>(&mut self, mut items: Vec<T>) -> Vec<T> {
        for i in (1..items.len()).rev() {
            items.swap(i, self.next() as usize % (i + 1));
        }
        items
    }
}

/// Where a run is killed.
#[derive(Clone, Debug)]
enum Point {
    /// `delay_us` after the round that reaches `round`: while the run collects and updates.
    Update { round: u64, delay_us: u64 },
    /// In the evaluation at `step`, before its episode's step `at`.
    Eval { step: u64, at: u64 },
    /// In the save of the checkpoint at `step`, after `stage`.
    Save { step: u64, stage: &'static str },
}

impl Point {
    /// Its place in the run: evaluations come before the round's end, saves after it.
    fn position(&self) -> f64 {
        match *self {
            Point::Update { round, .. } => round as f64 + 0.5,
            Point::Eval { step, .. } => step as f64 - 0.5,
            Point::Save { step, stage } => {
                let i = STAGES.iter().position(|s| *s == stage).unwrap();
                step as f64 + 0.6 + 0.05 * i as f64
            }
        }
    }

    /// The hook that gets a run there, for a process starting at step `from`, in a run whose
    /// `--out` contains `within`.
    fn hook(&self, from: u64, within: &str) -> (&'static str, String) {
        match *self {
            Point::Update { round, .. } => ("EGTQC_FAULT_ROUND_MARK", format!("{round}@{within}")),
            Point::Eval { step, at } => {
                // One episode per evaluation: the n-th evaluation of the process.
                let n = step / EVAL_EVERY - from / EVAL_EVERY;
                ("EGTQC_FAULT_EVAL_PAUSE", format!("{n}:{at}@{within}"))
            }
            Point::Save { step, stage } => {
                let n = step / SAVE_EVERY - from / SAVE_EVERY;
                ("EGTQC_FAULT_SAVE_PAUSE", format!("{stage}:{n}@{within}"))
            }
        }
    }

    /// The text the run logs when it is there.
    fn marker(&self) -> String {
        match *self {
            Point::Update { round, .. } => format!("{MARKER} round {round} "),
            Point::Eval { at, .. } => format!("step {at}"),
            Point::Save { stage, .. } => format!("after {stage}"),
        }
    }

    /// The step of the last complete checkpoint once the run is killed here (`None`: no
    /// checkpoint yet), when that is certain.
    fn checkpoint_after(&self) -> Option<Option<u64>> {
        match *self {
            Point::Save {
                step,
                stage: "NewInPlace",
            } => Some(Some(step)),
            Point::Save { step, .. } => Some((step > SAVE_EVERY).then(|| step - SAVE_EVERY)),
            // The checkpoint of the evaluation's own step comes after it.
            Point::Eval { step, .. } => {
                Some(Some((step - 1) / SAVE_EVERY * SAVE_EVERY).filter(|s| *s > 0))
            }
            Point::Update { .. } => None,
        }
    }

    fn label(&self) -> String {
        match *self {
            Point::Update { round, delay_us } => format!("updates, {delay_us} µs after {round}"),
            Point::Eval { step, at } => format!("evaluation at {step}, episode step {at}"),
            Point::Save { step, stage } => format!("save at {step}, after {stage}"),
        }
    }
}

/// Ten kill points of one run: the five stages of a save on five of its checkpoints, two
/// evaluations, three moments of updating well away from the other points.
fn draw_points(draw: &mut Draw) -> Vec<Point> {
    let saves: Vec<u64> = (1..=STEPS / SAVE_EVERY).map(|k| k * SAVE_EVERY).collect();
    let evals: Vec<u64> = (1..=STEPS / EVAL_EVERY).map(|k| k * EVAL_EVERY).collect();
    let mut points: Vec<Point> = draw
        .shuffled(saves)
        .into_iter()
        .zip(draw.shuffled(STAGES.to_vec()))
        .map(|(step, stage)| Point::Save { step, stage })
        .collect();
    for step in draw.shuffled(evals).into_iter().take(2) {
        let at = draw.range(1, 200);
        points.push(Point::Eval { step, at });
    }
    // Rounds 3-30 steps into a hundred: every other point is on a multiple of 100, so a kill
    // that comes late still lands in updates, before the next point.
    let mut hundreds = draw.shuffled((1..STEPS / 100).collect::<Vec<_>>());
    hundreds.truncate(3);
    for h in hundreds {
        let round = h * 100 + draw.range(3, 30);
        points.push(Point::Update {
            round,
            delay_us: draw.range(0, 2000),
        });
    }
    points.sort_by(|a, b| a.position().total_cmp(&b.position()));
    points
}

fn seed() -> u64 {
    std::env::var("EGTQC_FAULT_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(17)
}

/// Small networks so a run takes a fraction of a second; EG-TQC, ring buffer wrapping.
fn run_file() -> String {
    format!(
        r#"[train]
task = "pendulum"
steps = {STEPS}
seed = 5
threads = 1
learning_starts = 100
eval_interval = {EVAL_EVERY}
eval_episodes = 1
log_interval = 100
checkpoint_interval = {SAVE_EVERY}
buffer_size = 1000

[learner]
actor_hidden = [64, 64]
critic_hidden = [64, 64]
batch_size = 64
atoms = 5
actor_lr = 1e-3
critic_lr = 1e-3
alpha_lr = 1e-3

[learner.discount]
mode = "entropy-guided"
gamma_min = 0.97
gamma_max = 0.99
omega = 0.9
eta = 1e-8
"#
    )
}

/// A process killed at a point: its log lines arrive on `lines`.
struct Victim {
    child: Child,
    lines: Receiver<String>,
}

impl Victim {
    /// Starts `cmd` in its own process group, its stderr read line by line.
    fn start(mut cmd: Command) -> Self {
        cmd.stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .env("RUST_LOG", "warn")
            .process_group(0);
        let mut child = cmd.spawn().expect("egtqc starts");
        let stderr = child.stderr.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self { child, lines }
    }

    /// Waits for a marker line containing `text` on stderr or, when given, in the file
    /// `log` past `offset`.
    fn wait_for(&mut self, text: &str, log: Option<(&Path, u64)>) -> Result<(), String> {
        let started = Instant::now();
        let mut seen = String::new();
        while started.elapsed() < REACH {
            if let Some((path, offset)) = log {
                let new = read_from(path, offset);
                if new.lines().any(|l| l.contains(MARKER) && l.contains(text)) {
                    return Ok(());
                }
                // The process's own stderr, for the message should it end early.
                seen.extend(self.lines.try_iter().map(|l| l + "\n"));
                std::thread::sleep(Duration::from_millis(1));
            } else {
                match self.lines.recv_timeout(Duration::from_millis(20)) {
                    Ok(line) if line.contains(MARKER) && line.contains(text) => return Ok(()),
                    Ok(line) => seen.push_str(&(line + "\n")),
                    Err(_) => {}
                }
            }
            if let Ok(Some(status)) = self.child.try_wait() {
                // The reader thread ends with the pipe; what it still holds comes first.
                while let Ok(line) = self.lines.recv_timeout(Duration::from_secs(1)) {
                    seen.push_str(&(line + "\n"));
                }
                return Err(format!("ended ({status}) before `{text}`:\n{seen}"));
            }
        }
        Err(format!("did not reach `{text}` in {REACH:?}:\n{seen}"))
    }

    /// SIGKILL to the whole process group (a sweep and its run), then reaped.
    fn kill(mut self) {
        let group = format!("-{}", self.child.id());
        let killed = Command::new("kill")
            .args(["-KILL", "--", &group])
            .status()
            .expect("kill runs");
        assert!(killed.success(), "kill -KILL -- {group}");
        let status = self.child.wait().unwrap();
        assert!(!status.success(), "killed, not exited: {status}");
        wait_until_gone(self.child.id());
    }
}

/// Waits (at most 10 s) until no process of the group `pgid` is still running. The sweep is
/// reaped by `kill`, but the run it started is not our child: until the kernel has finished
/// it, its `/proc` entry still names the run folder, and a sweep started at once would take
/// the run for one another process trains (as it should for a live one).
fn wait_until_gone(pgid: u32) {
    let started = Instant::now();
    let running = || {
        fs::read_dir("/proc")
            .into_iter()
            .flatten()
            .flatten()
            .any(|e| {
                let stat = fs::read_to_string(e.path().join("stat")).unwrap_or_default();
                // `pid (comm) state ppid pgrp ...`: the fields after the last ')'.
                let fields: Vec<&str> = stat
                    .rsplit_once(')')
                    .map_or(vec![], |(_, rest)| rest.split_whitespace().collect());
                fields.len() > 2 && fields[2] == pgid.to_string() && fields[0] != "Z"
            })
    };
    while running() && started.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn read_from(path: &Path, offset: u64) -> String {
    let mut bytes = Vec::new();
    if let Ok(mut f) = fs::File::open(path) {
        let _ = f.read_to_end(&mut bytes);
    }
    text(&bytes[(offset as usize).min(bytes.len())..])
}

/// The step of the checkpoint in `dir` that loads (the previous one if a save was cut
/// short), `None` without one. Panics when a checkpoint is there but does not load.
fn loadable_step(dir: &Path) -> Option<u64> {
    let meta = checkpoint::load_meta(dir).ok()?;
    checkpoint::load(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    meta.progress.map(|p| p.step)
}

/// Every file under `dir`, by relative path.
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    for entry in fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if path.is_dir() {
            for (k, v) in files(&path) {
                out.insert(format!("{name}/{k}"), v);
            }
        } else {
            out.insert(name, fs::read(&path).unwrap());
        }
    }
    out
}

/// `a` and `b` hold the same files with the same bytes.
fn assert_same_files(a: &Path, b: &Path) {
    let (fa, fb) = (files(a), files(b));
    assert_eq!(
        fa.keys().collect::<Vec<_>>(),
        fb.keys().collect::<Vec<_>>(),
        "{} and {} hold different files",
        a.display(),
        b.display()
    );
    for (name, bytes) in &fa {
        assert!(
            *bytes == fb[name],
            "{name} differs between {} and {}",
            a.display(),
            b.display()
        );
    }
}

/// No staging or set-aside folder is left beside the checkpoint of `run`.
fn assert_no_leftovers(run: &Path) {
    let left: Vec<String> = fs::read_dir(run)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("checkpoint."))
        .collect();
    assert!(left.is_empty(), "{}: {left:?}", run.display());
}

/// Kills the runs `start` makes at every point, checking after each kill that the last
/// complete checkpoint of `run` loads. `start(resume_from)` starts a process that works on
/// `run`; `log` is where that process logs when it is not its stderr. Returns one line per
/// kill for the report.
fn kill_at_points(
    points: &[Point],
    run: &Path,
    log: Option<&Path>,
    within: &str,
    start: &dyn Fn(Option<u64>, (&'static str, String)) -> Victim,
) -> Vec<String> {
    let mut report = Vec::new();
    for point in points {
        let from = loadable_step(&run.join("checkpoint"));
        assert!(
            point.position() > from.unwrap_or(0) as f64,
            "{} lies before the checkpoint at {from:?} the run resumes from (a kill landed late)",
            point.label()
        );
        let offset = log.map(|l| (l, fs::metadata(l).map_or(0, |m| m.len())));
        let mut victim = start(from, point.hook(from.unwrap_or(0), within));
        victim
            .wait_for(&point.marker(), offset)
            .unwrap_or_else(|e| panic!("{}: {e}", point.label()));
        if let Point::Update { delay_us, .. } = point {
            std::thread::sleep(Duration::from_micros(*delay_us));
        }
        victim.kill();
        let after = loadable_step(&run.join("checkpoint"));
        if let Some(expected) = point.checkpoint_after() {
            assert_eq!(
                after,
                expected,
                "checkpoint after a kill at {}",
                point.label()
            );
        }
        report.push(format!(
            "{:<40} resumed from {:>5} → checkpoint {:>5}",
            point.label(),
            from.map_or("start".into(), |s| s.to_string()),
            after.map_or("none".into(), |s| s.to_string())
        ));
    }
    report
}

fn egtqc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_egtqc"))
}

fn train(run_file: &Path, out: &Path, resume: bool) -> Command {
    let mut cmd = egtqc();
    cmd.arg("train")
        .arg("--config")
        .arg(run_file)
        .arg("--out")
        .arg(out)
        .arg("--no-progress");
    if resume {
        cmd.arg("--resume");
    }
    cmd
}

fn scratch(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("egtqc-faults-{name}-"))
        .tempdir()
        .unwrap()
}

#[test]
fn train_killed_ten_times_ends_with_the_uninterrupted_checkpoint() {
    let started = Instant::now();
    let tmp = scratch("train");
    let run_path = tmp.path().join("run.toml");
    fs::write(&run_path, run_file()).unwrap();
    let straight = tmp.path().join("straight");
    let o = train(&run_path, &straight, false).output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let straight_s = started.elapsed().as_secs_f64();

    let killed = tmp.path().join("killed");
    let points = draw_points(&mut Draw(seed()));
    let start = |from: Option<u64>, (var, value): (&'static str, String)| {
        let mut cmd = train(&run_path, &killed, from.is_some());
        cmd.env(var, value);
        Victim::start(cmd)
    };
    let within = killed.to_string_lossy().into_owned();
    let report = kill_at_points(&points, &killed, None, &within, &start);
    let from = loadable_step(&killed.join("checkpoint"));
    let o = train(&run_path, &killed, from.is_some()).output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));

    assert_same_files(&straight.join("checkpoint"), &killed.join("checkpoint"));
    assert_no_leftovers(&killed);
    // `--resume` cut the metrics back to each checkpoint: nothing missing, nothing twice.
    assert_eq!(
        untimed_metrics(&straight),
        untimed_metrics(&killed),
        "metrics"
    );
    let summary: serde_json::Value =
        serde_json::from_slice(&fs::read(killed.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"], STEPS);
    eprintln!(
        "egtqc train: {} kills (seed {}), uninterrupted run {straight_s:.1} s, all {:.1} s\n  {}",
        report.len(),
        seed(),
        started.elapsed().as_secs_f64(),
        report.join("\n  ")
    );
    assert_eq!(report.len(), 10);
}

/// SIGTERM and SIGINT (a batch system's preemption, Ctrl-C) are not kills: `egtqc train`
/// stops at the episode end after the signal with a checkpoint there and says so, and resumed
/// from it ends with the uninterrupted run's checkpoint, file for file. The signalled run is
/// given far more steps than it reaches (a signal cannot be late), and both are resumed or
/// run to `STEPS` (`--steps`, which a resume may change).
#[test]
fn a_signal_stops_train_at_an_episode_end_with_a_checkpoint_that_resumes_bit_for_bit() {
    let tmp = scratch("signal");
    let run_path = tmp.path().join("run.toml");
    let long = run_file().replacen(&format!("steps = {STEPS}"), "steps = 100000", 1);
    fs::write(&run_path, long).unwrap();
    let straight = tmp.path().join("straight");
    let o = train(&run_path, &straight, false)
        .args(["--steps", &STEPS.to_string()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    for signal in ["TERM", "INT"] {
        let stopped = tmp.path().join(format!("stopped-{signal}"));
        let within = stopped.to_string_lossy().into_owned();
        let mut cmd = train(&run_path, &stopped, false);
        cmd.env("EGTQC_FAULT_ROUND_MARK", format!("250@{within}"));
        let mut run = Victim::start(cmd);
        run.wait_for(&format!("{MARKER} round 250 "), None)
            .unwrap_or_else(|e| panic!("{e}"));
        let sent = Command::new("kill")
            .args([&format!("-{signal}"), &run.child.id().to_string()])
            .status()
            .unwrap();
        assert!(sent.success());
        let status = run.child.wait().unwrap();
        let said: String = run.lines.iter().collect::<Vec<_>>().join("\n");
        assert_eq!(
            status.code(),
            Some(130),
            "SIG{signal}: a stopped run exits 130, neither done nor failed:\n{said}"
        );
        assert!(!said.contains("Error"), "a stop is not an error:\n{said}");
        let step = said
            .split("stopped at step ")
            .nth(1)
            .and_then(|rest| rest.split(' ').next())
            .and_then(|n| n.parse::<u64>().ok())
            .unwrap_or_else(|| panic!("SIG{signal}: no stop message:\n{said}"));
        // Pendulum's episodes are 200 steps: the first episode end after round 250.
        assert!(
            step.is_multiple_of(200) && step > 250 && step < STEPS,
            "{step}: {said}"
        );
        assert!(said.contains("--resume"), "{said}");
        assert_eq!(loadable_step(&stopped.join("checkpoint")), Some(step));
        assert!(!stopped.join("summary.json").exists());
        let o = train(&run_path, &stopped, true)
            .args(["--steps", &STEPS.to_string()])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", text(&o.stderr));
        assert_same_files(&straight.join("checkpoint"), &stopped.join("checkpoint"));
        eprintln!("SIG{signal} after round 250: stopped at step {step}, resumed to {STEPS}");
    }
}

/// A run's metrics lines as JSON, without their timings (wall time, steps per second).
fn untimed_metrics(run: &Path) -> Vec<serde_json::Value> {
    let path = run.join("metrics.jsonl");
    let text = fs::read_to_string(&path).unwrap();
    text.lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l)
                .unwrap_or_else(|e| panic!("{}: a cut line {l:?}: {e}", path.display()));
            let o = v.as_object_mut().unwrap();
            o.remove("wall_s");
            o.remove("steps_per_s");
            v
        })
        .collect()
}

const SWEEP_RUNS: [&str; 2] = ["pendulum/eg-tqc/seed0", "pendulum/tqc-0.98/seed0"];

fn sweep(grid: &Path, out: &Path) -> Command {
    let mut cmd = egtqc();
    cmd.arg("sweep")
        .arg(grid)
        .arg("--out")
        .arg(out)
        .args(["--workers", "1", "--threads", "1"]);
    cmd
}

/// The sweep's two runs, one after the other, are killed five times each (sweep and run
/// together, as when the machine goes down), and the sweep is started again after each kill.
#[test]
fn sweep_killed_ten_times_ends_with_the_uninterrupted_checkpoints() {
    let started = Instant::now();
    let tmp = scratch("sweep");
    let grid = tmp.path().join("grid.toml");
    let mut text_ = tiny_grid("Killed and resumed.", "[0]", STEPS, SAVE_EVERY, 64);
    // Evaluations on their own interval, so they fall apart from the checkpoints.
    text_ = text_.replace(
        &format!("\"train.eval_interval\" = {SAVE_EVERY}"),
        &format!("\"train.eval_interval\" = {EVAL_EVERY}"),
    );
    fs::write(&grid, &text_).unwrap();
    let straight = tmp.path().join("straight");
    let o = sweep(&grid, &straight).output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let straight_s = started.elapsed().as_secs_f64();

    let out = tmp.path().join("killed");
    let mut draw = Draw(seed() ^ 0x5eed);
    let mut report = Vec::new();
    for name in SWEEP_RUNS {
        // Five of each run's ten points, all five save stages across the two runs.
        let points: Vec<Point> = draw_points(&mut draw)
            .into_iter()
            .enumerate()
            .filter(|(i, _)| i % 2 == usize::from(name.contains("tqc-0.98")))
            .map(|(_, p)| p)
            .collect();
        let run = out.join(name);
        let variant = format!("/{}/", name.split('/').nth(1).unwrap());
        let start = |_: Option<u64>, (var, value): (&'static str, String)| {
            let mut cmd = sweep(&grid, &out);
            cmd.env(var, value);
            Victim::start(cmd)
        };
        let log = run.join("train.log");
        let lines = kill_at_points(&points, &run, Some(&log), &variant, &start);
        report.extend(lines.into_iter().map(|l| format!("{name}: {l}")));
    }
    let o = sweep(&grid, &out).output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));

    for name in SWEEP_RUNS {
        let (a, b) = (straight.join(name), out.join(name));
        assert_same_files(&a.join("checkpoint"), &b.join("checkpoint"));
        assert_no_leftovers(&b);
        // The resumed sweep cut each run's metrics back to its checkpoint: nothing is
        // missing and nothing is there twice.
        assert_eq!(untimed_metrics(&a), untimed_metrics(&b), "{name} metrics");
    }
    eprintln!(
        "egtqc sweep: {} kills (seed {}), uninterrupted sweep {straight_s:.1} s, all {:.1} s\n  {}",
        report.len(),
        seed(),
        started.elapsed().as_secs_f64(),
        report.join("\n  ")
    );
    assert_eq!(report.len(), 10);
}

/// SIGTERM to a sweep alone (its pid, as `kill` or a batch system's preemption sends it) is
/// passed on to the run it trains: the run stops at its next episode end with a checkpoint,
/// the next run does not start, the sweep says so and fails, and the same command resumes
/// both to the uninterrupted sweep's files.
#[test]
fn a_signalled_sweep_stops_its_run_with_a_checkpoint_and_resumes_it() {
    let tmp = scratch("sweep-signal");
    let grid = tmp.path().join("grid.toml");
    let grid_text = tiny_grid("Stopped and resumed.", "[0]", STEPS, SAVE_EVERY, 64);
    fs::write(&grid, grid_text).unwrap();
    let straight = tmp.path().join("straight");
    let o = sweep(&grid, &straight).output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));

    let out = tmp.path().join("stopped");
    let run = out.join(SWEEP_RUNS[0]);
    let mut cmd = sweep(&grid, &out);
    cmd.env("EGTQC_FAULT_ROUND_MARK", "250@/eg-tqc/");
    let mut sweeping = Victim::start(cmd);
    sweeping
        .wait_for("round 250 ", Some((&run.join("train.log"), 0)))
        .unwrap_or_else(|e| panic!("{e}"));
    let sent = Command::new("kill")
        .args(["-TERM", &sweeping.child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let status = sweeping.child.wait().unwrap();
    let said: String = sweeping.lines.iter().map(|l| l + "\n").collect::<String>();
    assert!(!status.success(), "a stopped sweep is not done:\n{said}");
    assert!(
        said.contains("stopped by a signal: 1 run(s) stopped with a checkpoint, 1 not started"),
        "{said}"
    );
    let step = loadable_step(&run.join("checkpoint")).expect("a checkpoint");
    // Pendulum's episodes are 200 steps: the first episode end after round 250.
    assert!(
        step.is_multiple_of(200) && step > 250 && step < STEPS,
        "{step}: {said}"
    );
    assert!(
        said.contains(&format!("checkpoint at step {step}")),
        "{said}"
    );
    assert!(!run.join("summary.json").exists() && !run.join("sweep.pid").exists());
    assert!(
        !out.join(SWEEP_RUNS[1]).exists(),
        "the second run did not start"
    );

    let o = sweep(&grid, &out).output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    for name in SWEEP_RUNS {
        let (a, b) = (straight.join(name), out.join(name));
        assert_same_files(&a.join("checkpoint"), &b.join("checkpoint"));
        assert_eq!(untimed_metrics(&a), untimed_metrics(&b), "{name} metrics");
    }
    eprintln!("SIGTERM to the sweep after round 250: its run stopped at step {step}, resumed");
}
