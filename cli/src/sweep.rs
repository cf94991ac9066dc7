//! `egtqc sweep`: every run of a grid (tasks × variants × seeds, see
//! [`egtqc_analysis::study`]) on a local pool of `egtqc train` processes, resumable.
//!
//! Each run is a child process — `egtqc train --config <run>/run.toml --out <run> --no-progress
//! [--resume]` — so a crash of one run does not take the sweep down and every run is exactly
//! what `egtqc train` does. Before a run starts, its resolved configuration (the grid applied to
//! the run file, `--threads` included) is written to `run.toml`; its output goes to
//! `train.log` and its pid to `sweep.pid` while it trains. A run whose `summary.json` has the
//! grid's steps is skipped; one with a checkpoint but no final summary is resumed with
//! `--resume` (bit-exact: the trainer guarantees it), after its metrics.jsonl is cut back to
//! the checkpoint's step so that the resumed run appends exactly what it recomputes; any other
//! run starts fresh. A resumed run keeps the thread count in its `run.toml`.

use std::collections::VecDeque;
use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use egtqc_analysis::study::{
    self, BaseRunFile, Grid, Point, RunState, SweepStatus, GRID_FILE, PID_FILE, RUN_FILE,
};
use egtqc_core::metrics::Record;
use egtqc_core::run_config::RunConfig;

use crate::train::positive_usize;

/// Arguments of `egtqc sweep`.
#[derive(Args)]
pub struct SweepArgs {
    /// Grid file (TOML): `[sweep]` with run_file, tasks, seeds, optional steps and `set`, and
    /// `[[sweep.variant]]` tables (name, algo, optional gamma and `set`).
    grid: PathBuf,
    /// Sweep folder: `grid.toml` and one run folder per point,
    /// `<task with ':' → '_'>/<variant>/seed<k>`.
    #[arg(long)]
    out: PathBuf,
    /// Runs trained at the same time (child processes).
    #[arg(long, default_value_t = 1, value_parser = positive_usize)]
    workers: usize,
    /// Threads of each run's matrix products (written into its run.toml).
    #[arg(long, default_value_t = 1, value_parser = positive_usize)]
    threads: usize,
    /// Print the plan (one line per run: name and done/resume/new) and exit.
    #[arg(long, conflicts_with = "status")]
    dry_run: bool,
    /// Print how many runs are done, running and left, with an estimate of the time left.
    #[arg(long)]
    status: bool,
    /// With --status: one JSON object.
    #[arg(long, requires = "status")]
    json: bool,
}

/// One run of the plan.
struct Planned {
    point: Point,
    dir: PathBuf,
    config: RunConfig,
    state: RunState,
    /// Why the state is not what the folder suggests.
    note: Option<String>,
}

/// Whether `pid` is a live `egtqc` process writing into `dir` (Linux: its command line names
/// the folder; elsewhere a pid file counts as live).
fn alive(pid: u32, dir: &Path) -> bool {
    if !Path::new("/proc/self").exists() {
        return true;
    }
    let Ok(cmdline) = fs::read(format!("/proc/{pid}/cmdline")) else {
        return false;
    };
    let dir = fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
    cmdline
        .split(|&b| b == 0)
        .any(|arg| Path::new(&*String::from_utf8_lossy(arg)) == dir)
}

/// Whether `pid` is a live `egtqc sweep` (Linux; elsewhere any recorded pid counts).
fn sweep_alive(pid: u32) -> bool {
    if !Path::new("/proc/self").exists() {
        return true;
    }
    fs::read(format!("/proc/{pid}/cmdline"))
        .is_ok_and(|c| c.split(|&b| b == 0).any(|arg| arg == b"sweep"))
}

/// The grid and the run file it starts from.
fn load(grid_path: &Path) -> Result<(Grid, BaseRunFile, String)> {
    let text = fs::read_to_string(grid_path)
        .with_context(|| format!("reading {}", grid_path.display()))?;
    let grid = Grid::parse(&text, &grid_path.display().to_string())?;
    let grid_dir = grid_path.parent().unwrap_or(Path::new("."));
    let base = BaseRunFile::resolve(&grid.run_file, grid_dir)?;
    Ok((grid, base, text))
}

/// Refuses a grid that is not the folder's grid, extended.
fn check_folder(grid: &Grid, out: &Path) -> Result<()> {
    let path = out.join(GRID_FILE);
    if path.exists() {
        let old = Grid::load(&path)?;
        grid.check_extends(&old)
            .with_context(|| format!("{} holds another grid", path.display()))?;
    }
    Ok(())
}

/// Every run with its configuration and state.
fn plan(grid: &Grid, base: &BaseRunFile, out: &Path, threads: usize) -> Result<Vec<Planned>> {
    grid.points()
        .into_iter()
        .map(|point| {
            let dir = out.join(point.rel_dir());
            let probe = study::probe_run(&dir, alive);
            let mut config = grid.config(base, &point, threads)?;
            let mut state = probe
                .state(config.train.steps)
                .map_err(|e| anyhow!("{}: {e}", point.name()))?;
            let mut note = None;
            if let RunState::Resume { .. } = state {
                // A save cut short leaves tensors that the sidecar's checksums do not match.
                if let Err(e) = egtqc_core::checkpoint::load(&dir.join("checkpoint")) {
                    note = Some(format!("checkpoint unreadable ({e}); starting over"));
                    state = RunState::New;
                }
            }
            if let Some(stored) = &probe.run_file {
                if !study::same_run(stored, &config) {
                    bail!(
                        "{}: its {RUN_FILE} differs from what the grid and the run file give \
                         now (was the run file edited?); use another --out",
                        point.name()
                    );
                }
                if state != RunState::New {
                    // The checkpoint was written with these threads; resume needs the same.
                    config.train.threads = stored.train.threads;
                }
            }
            Ok(Planned {
                point,
                dir,
                config,
                state,
                note,
            })
        })
        .collect()
}

/// Runs `egtqc sweep`.
pub fn run(args: SweepArgs) -> Result<()> {
    let (grid, base, text) = load(&args.grid)?;
    if args.status {
        return print_status(&grid, &base, &args);
    }
    check_folder(&grid, &args.out)?;
    if args.dry_run {
        let plan = plan(&grid, &base, &args.out, args.threads)?;
        print_plan(&plan);
        return Ok(());
    }
    fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let out = fs::canonicalize(&args.out)?;
    let _lock = Lock::take(&out)?;
    let plan = plan(&grid, &base, &out, args.threads)?;
    if let Some(p) = plan.iter().find(|p| p.state == RunState::Running) {
        bail!(
            "{} is being trained by another process (see its {PID_FILE})",
            p.point.name()
        );
    }
    fs::write(out.join(GRID_FILE), text)?;
    execute(&plan, args.workers)?;
    println!(
        "sweep: all {} runs of {} are done",
        plan.len(),
        args.out.display()
    );
    Ok(())
}

fn state_text(state: RunState) -> String {
    match state {
        RunState::Resume { from } => format!("resume (from step {from})"),
        s => s.label().to_string(),
    }
}

fn print_plan(plan: &[Planned]) {
    let width = plan.iter().map(|p| p.point.name().len()).max().unwrap_or(0);
    for p in plan {
        let note = p
            .note
            .as_deref()
            .map(|n| format!(": {n}"))
            .unwrap_or_default();
        println!(
            "{:width$}  {}{note}",
            p.point.name(),
            state_text(p.state),
            width = width
        );
    }
    let count = |f: fn(&RunState) -> bool| plan.iter().filter(|p| f(&p.state)).count();
    println!(
        "{} runs: {} done, {} resume, {} new, {} running",
        plan.len(),
        count(|s| *s == RunState::Done),
        count(|s| matches!(s, RunState::Resume { .. })),
        count(|s| *s == RunState::New),
        count(|s| *s == RunState::Running),
    );
}

/// `--status`: where the runs of the grid stand in `--out`.
fn print_status(grid: &Grid, base: &BaseRunFile, args: &SweepArgs) -> Result<()> {
    let runs = grid
        .points()
        .into_iter()
        .map(|point| {
            let target = grid.config(base, &point, args.threads)?.train.steps;
            let probe = study::probe_run(&args.out.join(point.rel_dir()), alive);
            Ok((point.name(), probe, target))
        })
        .collect::<Result<Vec<_>>>()?;
    let status = study::summarize(&runs);
    if args.json {
        println!("{}", serde_json::to_string(&status)?);
        return Ok(());
    }
    print!("{}", status_text(&args.out, &status));
    Ok(())
}

/// Seconds as `1h 02m`, `3m 05s` or `12 s`.
fn duration(s: f64) -> String {
    let s = s.round() as u64;
    match s {
        0..=59 => format!("{s} s"),
        60..=3599 => format!("{}m {:02}s", s / 60, s % 60),
        _ => format!("{}h {:02}m", s / 3600, (s % 3600) / 60),
    }
}

/// The text of `--status`.
fn status_text(out: &Path, s: &SweepStatus) -> String {
    let mut text = format!(
        "{}: {} runs: {} done, {} running, {} left ({} resumable)\n",
        out.display(),
        s.total,
        s.done,
        s.running,
        s.left,
        s.resumable
    );
    let pct = 100.0 * s.steps_done as f64 / s.steps_total.max(1) as f64;
    text += &format!("steps: {}/{} ({pct:.1} %)", s.steps_done, s.steps_total);
    match (s.steps_per_s, s.eta_s) {
        (_, Some(eta)) if s.left + s.running == 0 => text += &format!("; ETA {}", duration(eta)),
        (Some(rate), Some(eta)) => {
            text += &format!(
                "; {rate:.0} steps/s per run × {} running; ETA {}",
                s.running.max(1),
                duration(eta)
            )
        }
        _ => text += "; ETA unknown (no run has logged its speed yet)",
    }
    text.push('\n');
    for r in s.runs.iter().filter(|r| r.state == "running") {
        text += &format!("running  {}  {}/{}\n", r.name, r.step, r.target);
    }
    text
}

/// `DIR/sweep.lock`: one sweep per folder at a time.
struct Lock(PathBuf);

impl Lock {
    fn take(out: &Path) -> Result<Self> {
        let path = out.join("sweep.lock");
        if let Some(pid) = fs::read_to_string(&path)
            .ok()
            .and_then(|s| s.trim().parse::<u32>().ok())
        {
            if pid != std::process::id() && sweep_alive(pid) {
                bail!(
                    "another sweep (pid {pid}) is running into {}",
                    out.display()
                );
            }
        }
        fs::write(&path, std::process::id().to_string())?;
        Ok(Self(path))
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        let _ = fs::remove_file(&self.0);
    }
}

/// A run being trained.
struct Active<'a> {
    job: &'a Planned,
    child: Child,
    started: Instant,
}

/// Counts of the pool, for the progress lines.
#[derive(Default)]
struct Tally {
    total: usize,
    started: usize,
    finished: usize,
    failed: Vec<String>,
}

/// Trains every run that is not done, `workers` at a time.
fn execute(plan: &[Planned], workers: usize) -> Result<()> {
    let mut todo: VecDeque<&Planned> = plan.iter().filter(|p| p.state != RunState::Done).collect();
    let mut tally = Tally {
        total: todo.len(),
        ..Tally::default()
    };
    eprintln!(
        "sweep: {} runs, {} done already, {} to train ({} at a time)",
        plan.len(),
        plan.len() - tally.total,
        tally.total,
        workers
    );
    let mut active: Vec<Active> = Vec::new();
    loop {
        while active.len() < workers {
            let Some(job) = todo.pop_front() else { break };
            tally.started += 1;
            if let Some(note) = &job.note {
                eprintln!("{}: {note}", job.point.name());
            }
            match start(job) {
                Ok(a) => {
                    eprintln!(
                        "[{}/{} started] {} ({})",
                        tally.started,
                        tally.total,
                        job.point.name(),
                        state_text(job.state)
                    );
                    active.push(a);
                }
                Err(e) => fail(&mut tally, job, &format!("{e:#}")),
            }
        }
        if active.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
        let mut i = 0;
        while i < active.len() {
            match active[i].child.try_wait()? {
                Some(status) => finish(active.swap_remove(i), status, &mut tally),
                None => i += 1,
            }
        }
    }
    if !tally.failed.is_empty() {
        bail!(
            "{} of {} runs failed; run the same command again to resume them:\n  {}",
            tally.failed.len(),
            tally.total,
            tally.failed.join("\n  ")
        );
    }
    Ok(())
}

fn fail(tally: &mut Tally, job: &Planned, why: &str) {
    eprintln!("[failed] {}: {why}", job.point.name());
    tally.failed.push(format!("{}: {why}", job.point.name()));
}

/// Prepares the run folder and starts `egtqc train` on it.
fn start(job: &Planned) -> Result<Active<'_>> {
    let dir = &job.dir;
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    // A summary of fewer steps (the grid's steps were raised) no longer describes the run.
    let _ = fs::remove_file(dir.join("summary.json"));
    if let RunState::Resume { from } = job.state {
        trim_metrics(&dir.join("metrics.jsonl"), from)?;
    }
    let run_file = dir.join(RUN_FILE);
    fs::write(
        &run_file,
        study::run_file_text(&job.config, &run_file.display().to_string())?,
    )?;
    let log_path = dir.join("train.log");
    let mut log = fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .with_context(|| format!("opening {}", log_path.display()))?;
    writeln!(log, "== egtqc sweep: {} ==", state_text(job.state))?;
    let mut cmd = Command::new(std::env::current_exe().context("locating the egtqc binary")?);
    cmd.arg("train")
        .arg("--config")
        .arg(&run_file)
        .arg("--out")
        .arg(dir)
        .arg("--no-progress")
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log);
    if matches!(job.state, RunState::Resume { .. }) {
        cmd.arg("--resume");
    }
    let child = cmd.spawn().context("starting egtqc train")?;
    fs::write(dir.join(PID_FILE), child.id().to_string())?;
    Ok(Active {
        job,
        child,
        started: Instant::now(),
    })
}

/// Records a run that ended.
fn finish(a: Active<'_>, status: ExitStatus, tally: &mut Tally) {
    let job = a.job;
    let _ = fs::remove_file(job.dir.join(PID_FILE));
    let log = job.dir.join("train.log");
    let summary = fs::read_to_string(job.dir.join("summary.json"))
        .ok()
        .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok());
    let steps = summary.as_ref().and_then(|s| s["steps"].as_u64());
    if !status.success() || steps != Some(job.config.train.steps) {
        let why = format!("egtqc train ended with {status} (log: {})", log.display());
        fail(tally, job, &why);
        return;
    }
    tally.finished += 1;
    let eval = summary
        .as_ref()
        .and_then(|s| s["final_eval_mean_return"].as_f64())
        .unwrap_or(f64::NAN);
    eprintln!(
        "[{}/{} finished] {} in {:.1} s: final evaluation return {eval:.2}",
        tally.finished,
        tally.total,
        job.point.name(),
        a.started.elapsed().as_secs_f64()
    );
}

/// Drops the metrics lines after `step` (written after the checkpoint a resumed run starts
/// from, which it writes again) and lines that do not parse (cut by a crash).
fn trim_metrics(path: &Path, step: u64) -> Result<()> {
    let Ok(text) = fs::read_to_string(path) else {
        return Ok(());
    };
    let kept: String = text
        .lines()
        .filter(|l| match serde_json::from_str::<Record>(l) {
            Ok(Record::Train(t)) => t.step <= step,
            Ok(Record::Eval(e)) => e.step <= step,
            Err(_) => false,
        })
        .flat_map(|l| [l, "\n"])
        .collect();
    let tmp = path.with_extension("jsonl.tmp");
    fs::write(&tmp, kept)?;
    fs::rename(&tmp, path).with_context(|| format!("rewriting {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_naturally() {
        assert_eq!(duration(12.4), "12 s");
        assert_eq!(duration(185.0), "3m 05s");
        assert_eq!(duration(3720.0), "1h 02m");
    }

    #[test]
    fn metrics_are_cut_back_to_the_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.jsonl");
        let line = |kind: &str, step: u64| {
            let r = match kind {
                "eval" => Record::Eval(egtqc_core::metrics::EvalRecord {
                    step,
                    ..Default::default()
                }),
                _ => Record::Train(egtqc_core::metrics::TrainRecord {
                    step,
                    ..Default::default()
                }),
            };
            serde_json::to_string(&r).unwrap()
        };
        let text = [line("train", 100), line("eval", 200), line("train", 300)].join("\n")
            + "\n{\"kind\":\"tra";
        fs::write(&path, text).unwrap();
        trim_metrics(&path, 200).unwrap();
        let kept = fs::read_to_string(&path).unwrap();
        assert_eq!(
            kept,
            format!("{}\n{}\n", line("train", 100), line("eval", 200))
        );
    }
}
