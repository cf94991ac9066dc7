//! `egtqc sweep` on a tiny pendulum grid (2 variants × 2 seeds, 800 steps, small networks):
//! every run is trained, a rerun skips them all, a run killed mid-way is resumed with
//! `--resume` and ends with the same checkpoint bytes as the uninterrupted run, and
//! `--dry-run`, `--status` and `egtqc report` read the folder. On a second grid (300 steps):
//! each run's provenance in its summary and its rows appended to the sweep's results.csv as
//! it finishes, `--rerun` repeating a run bit for bit from its folder or its rows, and the
//! report's line on runs of mixed CPU classes.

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

/// The header of a results.csv of runs that record their provenance.
const HEADER: &str =
    "task,algo,gamma,seed,step,score,variant,cpu,kernels,threads,commit,run_file_hash\n";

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
    // Every finished run's evaluations, in results.csv: 4 runs × 4 evaluations.
    let results = std::fs::read(out.join("results.csv")).unwrap();
    assert!(text(&results).starts_with(HEADER), "{}", text(&results));
    assert_eq!(text(&results).lines().count(), 1 + 4 * 4);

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
    assert_eq!(std::fs::read(out.join("results.csv")).unwrap(), results);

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
    // The runs record their provenance, so the report's copy has its columns.
    assert!(csv.starts_with(HEADER), "{csv}");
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

/// `egtqc sweep GRID --out OUT --rerun NAME`, its temporary folders under `tmp`: (success,
/// stdout, stderr).
fn rerun(grid: &Path, out: &Path, name: &str, tmp: &Path) -> (bool, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_egtqc"))
        .args([
            "sweep",
            grid.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args(["--rerun", name])
        .env("RUST_LOG", "warn")
        .env("TMPDIR", tmp)
        .output()
        .unwrap();
    (o.status.success(), text(&o.stdout), text(&o.stderr))
}

/// Replaces every `from` by `to` in the lines of `path` that contain `line_has`.
fn edit_lines(path: &Path, line_has: &str, from: &str, to: &str) {
    let csv = std::fs::read_to_string(path).unwrap();
    let edited: String = csv
        .lines()
        .map(|l| {
            let l = if l.contains(line_has) {
                l.replace(from, to)
            } else {
                l.to_string()
            };
            l + "\n"
        })
        .collect();
    assert_ne!(edited, csv, "no line has {line_has:?} and {from:?}");
    std::fs::write(path, edited).unwrap();
}

#[test]
fn runs_record_their_provenance_at_once_and_rerun_bit_for_bit() {
    // Batches of 32 give the learner at most 2 shards: --threads 3 is clamped to 2.
    let grid_text = common::tiny_grid("Provenance and reruns.", "[0]", 300, 100, 32);
    let dir = scratch("provenance");
    let grid = write_grid(&dir, "grid.toml", &grid_text);
    let out = dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    let (eg, tqc) = ("pendulum/eg-tqc/seed0", "pendulum/tqc-0.98/seed0");

    // One run alone (as a Slurm array task runs it): its rows are in results.csv at once.
    let o = sweep(&grid, &out, &["--threads", "3", "--run", eg]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let csv_path = out.join("results.csv");
    let first = std::fs::read_to_string(&csv_path).unwrap();
    assert!(first.starts_with(HEADER), "{first}");
    assert_eq!(first.lines().count(), 1 + 3, "{first}");
    assert!(first.contains("pendulum,eg-tqc,,0,300,"), "{first}");

    let summary = summary(&out.join(eg));
    let p = &summary["provenance"];
    assert_eq!(p["threads"], 2, "{summary}");
    let hash = p["run_file_hash"].as_str().unwrap();
    assert!(
        hash.len() == 16 && hash.bytes().all(|b| b.is_ascii_hexdigit()),
        "{hash}"
    );
    let run_file = egtqc_core::run_config::RunConfig::load(&out.join(eg).join("run.toml")).unwrap();
    assert_eq!(run_file.train.threads, 3);
    assert_eq!(run_file.file_hash().as_deref(), Some(hash));
    assert_eq!(p["kernels"], egtqc_core::nn::matmul::kernel_class());
    for key in ["cpu", "commit"] {
        assert!(!p[key].as_str().unwrap().is_empty(), "{summary}");
    }
    let kernels = p["kernels"].as_str().unwrap().to_string();
    let rows = egtqc_analysis::results::read_rows(first.as_bytes()).unwrap();
    for row in &rows {
        let recorded = row.provenance.as_ref().unwrap();
        assert_eq!((recorded.threads, &recorded.kernels), (2, &kernels));
        assert_eq!(recorded.run_file_hash, hash);
    }

    // The whole grid: the other run is appended, the first one's rows stay as they were.
    let o = sweep(&grid, &out, &["--threads", "3"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let both = std::fs::read_to_string(&csv_path).unwrap();
    assert!(both.starts_with(&first), "{both}");
    assert_eq!(both.lines().count(), 1 + 2 * 3, "{both}");

    // A rerun from the run folder, then from results.csv alone (the folder lost).
    let (ok, stdout, stderr) = rerun(&grid, &out, eg, &dir);
    assert!(ok, "{stderr}");
    assert!(
        stdout.starts_with("identical: all 3 evaluations"),
        "{stdout}"
    );
    assert!(stderr.contains("with 3 thread(s)"), "{stderr}");
    assert!(!stderr.contains("warning"), "{stderr}");
    let kept = dir.join("lost");
    std::fs::rename(out.join("pendulum"), &kept).unwrap();
    let (ok, stdout, stderr) = rerun(&grid, &out, eg, &dir);
    assert!(ok, "{stderr}");
    assert!(
        stdout.starts_with("identical: all 3 evaluations"),
        "{stdout}"
    );
    // The run file's 3 threads are found through the recorded hash, not the learner's 2.
    assert!(stderr.contains("with 3 thread(s)"), "{stderr}");
    assert!(!stderr.contains("warning"), "{stderr}");

    // A record edited by one digit: the first differing step and both values.
    let line = both
        .lines()
        .find(|l| l.contains("pendulum,eg-tqc,,0,200,"))
        .unwrap();
    let score = line.split(',').nth(5).unwrap().to_string();
    let other = format!("{}", score.parse::<f64>().unwrap() + 0.5);
    edit_lines(&csv_path, "pendulum,eg-tqc,,0,200,", &score, &other);
    let (ok, stdout, stderr) = rerun(&grid, &out, eg, &dir);
    assert!(!ok);
    assert!(
        stdout.contains(&format!(
            "differs at step 200: recorded {other}, rerun {score} (1 evaluation(s) identical"
        )),
        "{stdout}"
    );
    assert!(stderr.contains("differs from"), "{stderr}");
    std::fs::write(&csv_path, &both).unwrap();

    // Rows of another kernel class: the rerun warns first, the report names both classes.
    edit_lines(&csv_path, "tqc-0.98", &kernels, "x86-64-v2 (SSE4.2)");
    let (ok, stdout, stderr) = rerun(&grid, &out, tqc, &dir);
    assert!(ok, "{stderr}");
    assert!(stdout.starts_with("identical"), "{stdout}");
    assert!(
        stderr.contains("was trained on x86-64-v2 (SSE4.2)")
            && stderr.contains("differences are expected"),
        "{stderr}"
    );
    let report = dir.join("report");
    let o = egtqc(&[
        "report",
        csv_path.to_str().unwrap(),
        "--out",
        report.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("warning: the runs come from 2 CPU classes"),
        "{}",
        text(&o.stderr)
    );
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    let line = md
        .lines()
        .find(|l| l.starts_with("**Mixed CPU classes:**"))
        .unwrap_or_else(|| panic!("{md}"));
    assert!(
        line.contains(&format!("1 run on {kernels} ("))
            && line.contains("1 run on x86-64-v2 (SSE4.2) (")
            && line.contains("not bit-comparable")
            && line.contains("the statistics still pool them"),
        "{line}"
    );
    // The report's own results.csv keeps the provenance it read.
    let written = std::fs::read_to_string(report.join("results.csv")).unwrap();
    assert!(written.starts_with(HEADER) && written.contains("x86-64-v2 (SSE4.2)"));
}

#[test]
fn a_fresh_machine_continues_a_study_from_its_committed_results() {
    let (grid, reference_out) = reference();
    let dir = scratch("committed");
    // What a study commits: the results file, here without one run (still training when the
    // machine was lost, say); the run folders are gone.
    let reference_rows = std::fs::read_to_string(reference_out.join("results.csv")).unwrap();
    let lost = ",tqc-0.98,";
    let committed: String = reference_rows
        .lines()
        .filter(|l| !(l.starts_with("pendulum,tqc,0.98,1,") && l.contains(lost)))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_eq!(committed.lines().count(), 1 + 3 * 4);
    let csv = dir.join("committed.csv");
    std::fs::write(&csv, &committed).unwrap();
    let out = dir.join("out");
    let with_results = |extra: &[&str]| {
        let mut args = vec!["--results", csv.to_str().unwrap()];
        args.extend_from_slice(extra);
        sweep(grid, &out, &args)
    };

    let o = with_results(&["--dry-run"]);
    let plan = text(&o.stdout);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(plan.contains("4 runs: 3 done, 0 resume, 1 new"), "{plan}");
    assert!(
        plan.contains(&format!("done: recorded in {}", csv.display())),
        "{plan}"
    );
    let status = text(&with_results(&["--status"]).stdout);
    assert!(
        status.contains("4 runs: 3 done, 0 running, 1 left"),
        "{status}"
    );

    // The sweep trains only the lost run, and records it in the committed file: the rows
    // are the reference's, bit for bit (same binary, grid and threads).
    let o = with_results(&["--threads", "1"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("4 runs, 3 done already, 1 to train"),
        "{}",
        text(&o.stderr)
    );
    assert!(out.join("pendulum/tqc-0.98/seed1/summary.json").is_file());
    assert!(!out.join("pendulum/eg-tqc/seed0").exists());
    assert!(!out.join("results.csv").exists());
    let sorted = |s: &str| {
        let mut lines: Vec<String> = s.lines().map(str::to_string).collect();
        lines.sort();
        lines
    };
    let now = std::fs::read_to_string(&csv).unwrap();
    assert!(now.starts_with(&committed), "the committed rows stay first");
    assert_eq!(sorted(&now), sorted(&reference_rows));

    // A record proves a run done only for the run file it was trained with: with the steps
    // raised, the grid's runs are new again.
    let longer = write_grid(
        &dir,
        "longer.toml",
        &common::tiny_grid("A tiny sweep for the tests.", "[0, 1]", 1000, 200, 64),
    );
    let o = sweep(
        &longer,
        &dir.join("out-longer"),
        &["--results", csv.to_str().unwrap(), "--dry-run"],
    );
    assert!(
        text(&o.stdout).contains("4 runs: 0 done, 0 resume, 4 new"),
        "{}",
        text(&o.stdout)
    );
}
