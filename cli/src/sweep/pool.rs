//! The local pool: `egtqc train` child processes, `workers` at a time, each writing into its
//! run folder (`run.toml`, `train.log`, the `sweep.pid` marker while it trains), and each
//! finished run's evaluations recorded in the sweep's `results.csv` at once ([`record`]). A
//! Slurm array task runs this same pool on its one run.
//!
//! SIGINT or SIGTERM to the sweep (Ctrl-C, `kill`, a batch system's preemption) is passed on
//! to the runs being trained ([`Stop`]): each stops as `egtqc train` does on a signal, at its
//! next episode end with a checkpoint there; no further run starts, and the sweep ends once
//! they have, so the same command resumes every one of them from where it stopped.

use std::collections::VecDeque;
use std::fs;
use std::io::Write as _;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use egtqc_core::trainer::TrainSummary;
use egtqc_summary::RunDir;
use signal_hook::consts::{SIGINT, SIGTERM};

use super::grid::run_file_text;
use super::layout::{RunState, LOG_FILE, PID_FILE, RUN_FILE};
use super::record::{self, Existing};
use super::{live, state_text, Planned};
use crate::report::{read_summary, run_of};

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
    /// Finished runs whose rows could not be written into results.csv.
    unrecorded: Vec<String>,
    /// Runs that ended stopped by the sweep's signal, with a checkpoint to resume from.
    stopped: Vec<String>,
}

/// The sweep's own SIGINT and SIGTERM, passed on to its runs once.
struct Stop {
    signalled: Arc<AtomicBool>,
    forwarded: bool,
}

impl Stop {
    /// Turns SIGINT and SIGTERM to this process into a request to stop (from now on).
    fn install() -> Result<Self> {
        let signalled = Arc::new(AtomicBool::new(false));
        for signal in [SIGINT, SIGTERM] {
            signal_hook::flag::register(signal, Arc::clone(&signalled))
                .context("installing the sweep's signal handlers")?;
        }
        Ok(Self {
            signalled,
            forwarded: false,
        })
    }

    fn requested(&self) -> bool {
        self.signalled.load(Ordering::Relaxed)
    }

    /// Asks every run of `active` to stop (SIGTERM: `egtqc train` checkpoints at its next
    /// episode end), the first time it is called after a signal came.
    #[allow(unsafe_code)]
    fn forward(&mut self, active: &[Active]) {
        if self.forwarded {
            return;
        }
        self.forwarded = true;
        eprintln!(
            "sweep: asked to stop; {} run(s) stop at their next episode end with a checkpoint, \
             no new run starts",
            active.len()
        );
        for a in active {
            let Ok(pid) = libc::pid_t::try_from(a.child.id()) else {
                continue;
            };
            // SAFETY: kill(2) only sends a signal; the pid is our own child's, not yet reaped.
            if unsafe { libc::kill(pid, libc::SIGTERM) } != 0 {
                eprintln!(
                    "[warning] {}: SIGTERM not delivered: {}",
                    a.job.point.name(),
                    std::io::Error::last_os_error()
                );
            }
        }
    }
}

/// Trains every run that is not done, `workers` at a time, and writes each finished run's
/// evaluations into `results` (a sweep's `results.csv`; none for a rerun) as it finishes.
/// Done runs that the file lacks (finished before it was kept) are written into it first.
pub fn execute(plan: &[Planned], workers: usize, results: Option<&Path>) -> Result<()> {
    let mut stop = Stop::install()?;
    let mut tally = Tally::default();
    if let Some(path) = results {
        record_done(plan, path, &mut tally);
    }
    let mut todo: VecDeque<&Planned> = plan.iter().filter(|p| p.state != RunState::Done).collect();
    tally.total = todo.len();
    eprintln!(
        "sweep: {} runs, {} done already, {} to train ({} at a time)",
        plan.len(),
        plan.len() - tally.total,
        tally.total,
        workers
    );
    let mut active: Vec<Active> = Vec::new();
    loop {
        if stop.requested() {
            stop.forward(&active);
            todo.clear();
        }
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
                Some(status) if stop.forwarded && !status.success() => {
                    stopped(active.swap_remove(i), &mut tally);
                }
                Some(status) => finish(active.swap_remove(i), status, &mut tally, results),
                None => i += 1,
            }
        }
    }
    if stop.requested() {
        bail!(
            "stopped by a signal: {} run(s) stopped with a checkpoint, {} not started{}; run \
             the same command again to resume them",
            tally.stopped.len(),
            tally.total - tally.started,
            if tally.failed.is_empty() {
                String::new()
            } else {
                format!(
                    ", {} failed:\n  {}",
                    tally.failed.len(),
                    tally.failed.join("\n  ")
                )
            }
        );
    }
    if !tally.failed.is_empty() {
        bail!(
            "{} of {} runs failed; run the same command again to resume them:\n  {}",
            tally.failed.len(),
            tally.total,
            tally.failed.join("\n  ")
        );
    }
    if !tally.unrecorded.is_empty() {
        bail!(
            "{} finished run(s) are not in results.csv; run the same command again to add \
             them:\n  {}",
            tally.unrecorded.len(),
            tally.unrecorded.join("\n  ")
        );
    }
    Ok(())
}

/// Writes the done runs of `plan` that `path` has no rows of into it.
fn record_done(plan: &[Planned], path: &Path, tally: &mut Tally) {
    let mut runs = Vec::new();
    // A run done only by its record has no folder to read; its rows are there already.
    for job in plan
        .iter()
        .filter(|p| p.state == RunState::Done && !p.recorded_only)
    {
        match crate::report::load_run(&job.dir) {
            Ok(Ok(run)) => runs.push(run),
            Ok(Err(why)) => unrecorded(tally, job, &why),
            Err(e) => unrecorded(tally, job, &format!("{e:#}")),
        }
    }
    if runs.is_empty() {
        return;
    }
    match record::record(path, &runs, Existing::Keep) {
        Ok(0) => {}
        Ok(n) => eprintln!(
            "sweep: {n} done run(s) added to {} (finished before it was kept)",
            path.display()
        ),
        Err(e) => {
            for run in &runs {
                tally.unrecorded.push(format!("{}: {e:#}", run.name()));
            }
            eprintln!("[warning] {e:#}");
        }
    }
}

fn unrecorded(tally: &mut Tally, job: &Planned, why: &str) {
    eprintln!(
        "[warning] {}: not written into results.csv: {why}",
        job.point.name()
    );
    tally
        .unrecorded
        .push(format!("{}: {why}", job.point.name()));
}

/// Trains `job` alone, as one worker of the pool would, and waits for it; nothing is
/// recorded beyond its folder (`egtqc sweep --rerun`).
pub fn train_alone(job: &Planned) -> Result<TrainSummary> {
    let mut active = start(job)?;
    let status = active.child.wait().context("waiting for egtqc train")?;
    let _ = fs::remove_file(job.dir.join(PID_FILE));
    finished(job, status).map_err(|why| anyhow!(why))
}

fn fail(tally: &mut Tally, job: &Planned, why: &str) {
    eprintln!("[failed] {}: {why}", job.point.name());
    tally.failed.push(format!("{}: {why}", job.point.name()));
}

/// Prepares the run folder and starts `egtqc train` on it.
fn start(job: &Planned) -> Result<Active<'_>> {
    let dir = &job.dir;
    let run = RunDir::new(dir);
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    // A summary of fewer steps (the grid's steps were raised) no longer describes the run.
    let _ = fs::remove_file(run.summary());
    // A resumed run's metrics are cut back to its checkpoint by `egtqc train --resume`
    // itself (`MetricsWriter::resume`).
    let run_file = dir.join(RUN_FILE);
    fs::write(
        &run_file,
        run_file_text(&job.config, &run_file.display().to_string())?,
    )?;
    let log_path = dir.join(LOG_FILE);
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
    // Whole or absent for whoever reads it, here or on another host.
    let marker = dir.join(PID_FILE);
    let tmp = marker.with_extension("pid.tmp");
    fs::write(&tmp, live::marker_for(child.id()).to_text())?;
    fs::rename(&tmp, &marker)?;
    Ok(Active {
        job,
        child,
        started: Instant::now(),
    })
}

/// The summary of a run whose `egtqc train` ended with `status`, if it trained all its steps;
/// else why not.
fn finished(job: &Planned, status: ExitStatus) -> std::result::Result<TrainSummary, String> {
    let log = job.dir.join(LOG_FILE);
    if !status.success() {
        return Err(format!(
            "egtqc train ended with {status} (log: {})",
            log.display()
        ));
    }
    match read_summary(&job.dir) {
        Ok(Ok(s)) if s.steps == job.config.train.steps => Ok(s),
        Ok(Ok(s)) => Err(format!(
            "egtqc train ended after {} of {} steps (log: {})",
            s.steps,
            job.config.train.steps,
            log.display()
        )),
        Ok(Err(why)) => Err(format!("{why} (log: {})", log.display())),
        Err(e) => Err(format!("{e:#}")),
    }
}

/// A run that ended after the sweep passed a signal on to it: stopped, resumable from the
/// checkpoint it wrote.
fn stopped(a: Active<'_>, tally: &mut Tally) {
    let job = a.job;
    let _ = fs::remove_file(job.dir.join(PID_FILE));
    let at = egtqc_core::checkpoint::load_meta(&RunDir::new(&job.dir).checkpoint())
        .ok()
        .and_then(|m| m.progress)
        .map_or_else(
            || "no checkpoint".to_string(),
            |p| format!("checkpoint at step {}", p.step),
        );
    eprintln!("[stopped] {}: {at}", job.point.name());
    tally.stopped.push(job.point.name());
}

/// Records a run that ended: the tally, and its evaluations in `results`.
fn finish(a: Active<'_>, status: ExitStatus, tally: &mut Tally, results: Option<&Path>) {
    let job = a.job;
    let _ = fs::remove_file(job.dir.join(PID_FILE));
    let summary = match finished(job, status) {
        Ok(summary) => summary,
        Err(why) => return fail(tally, job, &why),
    };
    tally.finished += 1;
    eprintln!(
        "[{}/{} finished] {} in {:.1} s: final evaluation return {:.2}",
        tally.finished,
        tally.total,
        job.point.name(),
        a.started.elapsed().as_secs_f64(),
        summary.final_eval_mean_return
    );
    let Some(path) = results else { return };
    match run_of(&job.dir, summary) {
        Ok(Ok(run)) => {
            if let Err(e) = record::record(path, &[run], Existing::Replace) {
                unrecorded(tally, job, &format!("{e:#}"));
            }
        }
        Ok(Err(why)) => unrecorded(tally, job, &why),
        Err(e) => unrecorded(tally, job, &format!("{e:#}")),
    }
}
