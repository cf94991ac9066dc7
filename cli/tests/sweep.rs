//! `egtqc sweep` on a tiny pendulum grid (2 variants × 2 seeds, 800 steps, small networks):
//! every run is trained, a rerun skips them all, a run killed mid-way is resumed with
//! `--resume` and ends with the same checkpoint bytes as the uninterrupted run, and
//! `--dry-run`, `--status` and `egtqc report` read the folder.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

mod common;
use common::egtqc;
use common::text;

static GRID: std::sync::LazyLock<String> = std::sync::LazyLock::new(|| {
    common::tiny_grid("A tiny sweep for the tests.", "[0, 1]", 800, 200, 64)
});

const RUNS: [&str; 4] = [
    "pendulum/eg-tqc/seed0",
    "pendulum/tqc-0.98/seed0",
    "pendulum/eg-tqc/seed1",
    "pendulum/tqc-0.98/seed1",
];

/// A fresh folder under cargo's scratch directory.
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("sweep")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `egtqc sweep GRID --out DIR …` with the grid text written next to DIR.
fn sweep(grid: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "sweep",
        grid.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    egtqc(&args)
}

fn write_grid(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// The whole grid, uninterrupted, on two workers; shared by the tests. Returns (grid, out).
fn reference() -> &'static (PathBuf, PathBuf) {
    static REF: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    REF.get_or_init(|| {
        let dir = scratch("reference");
        let grid = write_grid(&dir, "grid.toml", &GRID);
        let out = dir.join("out");
        let started = Instant::now();
        let o = sweep(&grid, &out, &["--workers", "2", "--threads", "1"]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        eprintln!(
            "reference sweep in {:.1} s:\n{}",
            started.elapsed().as_secs_f64(),
            text(&o.stderr)
        );
        (grid, out)
    })
}

fn summary(run: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(run.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn a_sweep_trains_every_run_then_skips_them() {
    let (grid, out) = reference();
    assert_eq!(
        std::fs::read_to_string(out.join("grid.toml")).unwrap(),
        *GRID
    );
    for run in RUNS {
        let dir = out.join(run);
        assert_eq!(summary(&dir)["steps"], 800, "{run}");
        for file in [
            "run.toml",
            "train.log",
            "metrics.jsonl",
            "checkpoint/meta.json",
        ] {
            assert!(dir.join(file).is_file(), "{run}/{file}");
        }
        assert!(!dir.join("sweep.pid").exists(), "{run}");
    }
    let run_toml = std::fs::read_to_string(out.join(RUNS[1]).join("run.toml")).unwrap();
    assert!(run_toml.contains("mode = \"fixed\"") && run_toml.contains("gamma = 0.98"));
    assert!(run_toml.contains("threads = 1") && run_toml.contains("eval_interval = 200"));

    let before: Vec<Vec<u8>> = RUNS
        .iter()
        .map(|r| std::fs::read(out.join(r).join("summary.json")).unwrap())
        .collect();
    let o = sweep(grid, out, &["--workers", "2"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("4 runs, 4 done already, 0 to train"),
        "{}",
        text(&o.stderr)
    );
    for (r, b) in RUNS.iter().zip(&before) {
        assert_eq!(&std::fs::read(out.join(r).join("summary.json")).unwrap(), b);
    }

    let o = sweep(grid, out, &["--dry-run"]);
    let plan = text(&o.stdout);
    assert!(o.status.success(), "{}", text(&o.stderr));
    for run in RUNS {
        let line = plan
            .lines()
            .find(|l| l.starts_with(run))
            .unwrap_or_default();
        assert_eq!(line.split_whitespace().nth(1), Some("done"), "{plan}");
    }
    assert!(plan.contains("4 runs: 4 done, 0 resume, 0 new"), "{plan}");

    let o = sweep(grid, out, &["--status"]);
    let status = text(&o.stdout);
    assert!(
        status.contains("4 runs: 4 done, 0 running, 0 left"),
        "{status}"
    );
    assert!(status.contains("steps: 3200/3200 (100.0 %)"), "{status}");
    let o = sweep(grid, out, &["--status", "--json"]);
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (json["done"].as_u64(), json["left"].as_u64()),
        (Some(4), Some(0))
    );
    assert!(json["steps_per_s"].as_f64().unwrap() > 0.0);
    assert_eq!(json["runs"][0]["name"], RUNS[0]);
}

#[test]
fn a_grid_may_only_be_extended() {
    let (_, out) = reference();
    let dir = scratch("extended");
    let more = write_grid(
        &dir,
        "more.toml",
        &GRID.replace("seeds = [0, 1]", "seeds = [0, 1, 2]"),
    );
    let o = sweep(&more, out, &["--dry-run"]);
    let plan = text(&o.stdout);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(plan.contains("pendulum/eg-tqc/seed2    new"), "{plan}");
    assert!(plan.contains("6 runs: 4 done, 0 resume, 2 new"), "{plan}");
    // A dry run changes nothing.
    assert_eq!(
        std::fs::read_to_string(out.join("grid.toml")).unwrap(),
        *GRID
    );

    let other = write_grid(
        &dir,
        "other.toml",
        &GRID.replace("\"train.eval_episodes\" = 1", "\"train.eval_episodes\" = 2"),
    );
    let o = sweep(&other, out, &["--dry-run"]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("another grid"),
        "{}",
        text(&o.stderr)
    );

    let typo = write_grid(
        &dir,
        "typo.toml",
        &GRID.replace("steps = 800", "stesp = 800"),
    );
    let o = sweep(&typo, &dir.join("typo"), &["--dry-run"]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("stesp"), "{}", text(&o.stderr));
    let key = write_grid(
        &dir,
        "key.toml",
        &GRID.replace("\"train.eval_interval\"", "\"train.eval_intervl\""),
    );
    let o = sweep(&key, &dir.join("key"), &["--dry-run"]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("[sweep.set] `train.eval_intervl`"),
        "{}",
        text(&o.stderr)
    );
}

/// Eval records (step, mean return) of a run's metrics.
fn evals(run: &Path) -> Vec<(u64, f64)> {
    let metrics = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
    metrics
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v["kind"] == "eval")
        .map(|v| {
            (
                v["step"].as_u64().unwrap(),
                v["mean_return"].as_f64().unwrap(),
            )
        })
        .collect()
}

/// `kill SIG PID`; false when the process is gone.
fn signal(sig: &str, pid: &str) -> bool {
    Command::new("kill")
        .args([sig, pid])
        .stderr(Stdio::null())
        .status()
        .unwrap()
        .success()
}

/// Starts a one-run sweep and kills its run after the first checkpoint (checking `--status`
/// while the run is stopped); false if the run finished first.
fn kill_mid_way(grid: &Path, out: &Path) -> bool {
    let mut child = Command::new(env!("CARGO_BIN_EXE_egtqc"))
        .args([
            "sweep",
            grid.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let run = out.join(RUNS[0]);
    let started = Instant::now();
    while !run.join("checkpoint/meta.json").exists() {
        assert!(started.elapsed() < Duration::from_secs(60), "no checkpoint");
        std::thread::sleep(Duration::from_millis(2));
    }
    // The marker: `pid = N`, the host and, under Slurm, the job.
    let marker = std::fs::read_to_string(run.join("sweep.pid")).unwrap_or_default();
    let pid = marker
        .lines()
        .find_map(|l| l.strip_prefix("pid = "))
        .unwrap_or_default()
        .to_string();
    if !signal("-STOP", pid.trim()) {
        child.wait().unwrap();
        return false;
    }
    let o = sweep(grid, out, &["--status", "--json"]);
    let status: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    signal("-KILL", pid.trim());
    let o = child.wait_with_output().unwrap();
    if run.join("summary.json").exists() {
        return false;
    }
    assert_eq!(status["running"], 1, "{status}");
    assert!(
        status["runs"][0]["step"].as_u64().unwrap() >= 200,
        "{status}"
    );
    assert!(!o.status.success(), "the sweep reports the killed run");
    assert!(
        text(&o.stderr).contains("1 of 1 runs failed"),
        "{}",
        text(&o.stderr)
    );
    true
}

#[test]
fn a_killed_run_resumes_bit_exactly() {
    let (_, reference) = reference();
    let one_run = GRID.replace("seeds = [0, 1]", "seeds = [0]").replace(
        "[[sweep.variant]]\nname = \"tqc-0.98\"\nalgo = \"tqc\"\ngamma = 0.98\n",
        "",
    );
    for attempt in 0..3 {
        let dir = scratch(&format!("killed{attempt}"));
        let grid = write_grid(&dir, "grid.toml", &one_run);
        let out = dir.join("out");
        if !kill_mid_way(&grid, &out) {
            continue;
        }
        let run = out.join(RUNS[0]);
        let o = sweep(&grid, &out, &["--dry-run"]);
        let plan = text(&o.stdout);
        assert!(
            plan.contains("pendulum/eg-tqc/seed0  resume (from step"),
            "{plan}"
        );
        let o = sweep(&grid, &out, &["--status"]);
        assert!(
            text(&o.stdout).contains("0 running, 1 left (1 resumable)"),
            "{}",
            text(&o.stdout)
        );

        let o = sweep(&grid, &out, &[]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        assert!(
            text(&o.stderr).contains("(resume (from step"),
            "{}",
            text(&o.stderr)
        );
        let log = std::fs::read_to_string(run.join("train.log")).unwrap();
        assert!(log.contains("== egtqc sweep: resume (from step"), "{log}");
        let uninterrupted = reference.join(RUNS[0]);
        for file in ["model.safetensors", "replay.safetensors", "meta.json"] {
            assert!(
                std::fs::read(run.join("checkpoint").join(file)).unwrap()
                    == std::fs::read(uninterrupted.join("checkpoint").join(file)).unwrap(),
                "checkpoint/{file} differs from the uninterrupted run's"
            );
        }
        assert_eq!(evals(&run), evals(&uninterrupted));
        assert_eq!(summary(&run)["updates"], summary(&uninterrupted)["updates"]);
        return;
    }
    panic!("the run finished before it could be killed, three times");
}

#[test]
fn report_reads_the_sweep_and_its_results_csv() {
    let (_, out) = reference();
    let dir = scratch("report");
    let first = dir.join("from-sweep");
    let o = egtqc(&[
        "report",
        out.to_str().unwrap(),
        "--json",
        "--out",
        first.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let a: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(a["runs"].as_array().unwrap().len(), 4);
    assert_eq!(a["aggregates"].as_array().unwrap().len(), 8);
    let poi = &a["probability_of_improvement"][0];
    assert_eq!(
        (poi["variant"].as_str(), poi["over"].as_str()),
        (Some("eg-tqc"), Some("tqc-0.98"))
    );
    for run in a["runs"].as_array().unwrap() {
        let s = run["score"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&s), "{run}");
        assert_eq!(run["normalisation"], "pendulum");
    }
    for file in [
        "report.md",
        "results.csv",
        "aggregates.png",
        "profiles.png",
        "iqm_curves.png",
    ] {
        assert!(first.join(file).is_file(), "{file}");
    }
    let csv = std::fs::read_to_string(first.join("results.csv")).unwrap();
    assert!(
        csv.starts_with("task,algo,gamma,seed,step,score,variant\n"),
        "{csv}"
    );
    assert!(csv.contains("pendulum,tqc,0.98,1,800,"), "{csv}");
    assert_eq!(csv.lines().count(), 1 + 4 * 4);

    let second = dir.join("from-csv");
    let o = egtqc(&[
        "report",
        first.join("results.csv").to_str().unwrap(),
        "--json",
        "--out",
        second.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let b: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in [
        "runs",
        "aggregates",
        "probability_of_improvement",
        "curves",
        "profiles",
    ] {
        assert_eq!(a[key], b[key], "{key}");
    }
    // A single run folder of the sweep keeps its variant name.
    let o = egtqc(&[
        "report",
        out.join(RUNS[1]).to_str().unwrap(),
        "--json",
        "--out",
        dir.join("one").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let one: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(one["runs"][0]["variant"], "tqc-0.98");
}
