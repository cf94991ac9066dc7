//! `egtqc sweep`: every run of a grid (tasks × variants × seeds, see [`grid`]; the sweep
//! folder's layout in [`layout`]) on a local pool of `egtqc train` processes or, with `--slurm`,
//! as one Slurm job array ([`slurm`]); resumable either way.
//!
//! Each run is a child process — `egtqc train --config <run>/run.toml --out <run> --no-progress
//! [--resume]` — so a crash of one run does not take the sweep down and every run is exactly
//! what `egtqc train` does. Before a run starts, its resolved configuration (the grid applied to
//! the run file, `--threads` included) is written to `run.toml`; its output goes to
//! `train.log` and its marker (pid, host, Slurm job) to `sweep.pid` while it trains. A run
//! whose `summary.json` has the grid's steps is skipped; one with a checkpoint but no final
//! summary is resumed with `--resume` (bit-exact: the trainer guarantees it; it cuts the
//! run's metrics.jsonl back to the checkpoint's step, so the resumed run appends exactly what
//! it recomputes); any other run starts fresh. A resumed run keeps the thread count in its
//! `run.toml`. A Slurm array task runs the same pool on its one run (the hidden `--run NAME`).
//!
//! Each run that finishes has its evaluations written into `DIR/results.csv` at once
//! ([`record`]: the rows `egtqc report` would write for it, with where it was trained — CPU,
//! kernel class, threads, commit, run file hash — from its summary), so that committing that
//! one file keeps a study's results when the machine and its run folders are lost; done runs
//! the file lacks are added when a sweep starts. With `--results FILE` the runs are recorded
//! in FILE instead (a study's committed results, `docs/study/<grid>.results.csv`), and a run
//! FILE records with the run file the grid gives it is done though its folder is gone: a
//! fresh clone on a new machine continues a study from what was committed, training only the
//! rest. `--rerun NAME` ([`rerun`]) trains one run again and checks that it repeats its
//! record bit for bit.

pub(crate) mod grid;
pub(crate) mod layout;
mod live;
mod pool;
mod record;
mod rerun;
mod slurm;
mod status;

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use egtqc_core::run_config::RunConfig;
use egtqc_summary::RunDir;

use grid::{same_run, BaseRunFile, Grid, Point};
use layout::{
    probe_run, RunMarker, RunState, GRID_FILE, LOCK_FILE, PID_FILE, RESULTS_FILE, RUN_FILE,
};
use record::Records;

use crate::train::positive_usize;

/// Arguments of `egtqc sweep`.
#[derive(Args)]
#[command(
    after_long_help = "On a cluster, --slurm submits the runs that are not done as one \
Slurm job array (sbatch --array, one run per task, --cpus-per-task = --threads) instead of \
training them here; the sweep folder and the egtqc binary must be on a file system the \
compute nodes share. Each task trains, resumes or skips its run exactly as a local worker \
does, so submitting again resumes the same way. Slurm's output of each task goes to \
DIR/slurm/<job>_<task>.out, the run's own to its train.log; --status reads the run folders \
wherever they were trained.

SIGINT or SIGTERM to a local sweep (Ctrl-C, kill PID) stops every run it trains at the run's \
next episode end with a checkpoint there and starts no new one; the same command resumes them.

  egtqc sweep grid.toml --out /scratch/study --slurm --threads 2 \\
      --slurm-arg partition=cpu --slurm-arg time=2-00:00:00 --slurm-arg mem=8G
  egtqc sweep grid.toml --out /scratch/study --slurm --dry-run   # the script, not submitted
  egtqc sweep grid.toml --out /scratch/study --status"
)]
pub struct SweepArgs {
    /// Grid file (TOML): `[sweep]` with run_file, tasks, seeds, optional steps and `set`, and
    /// `[[sweep.variant]]` tables (name, algo, optional gamma and `set`).
    grid: PathBuf,
    /// Sweep folder: `grid.toml` and one run folder per point,
    /// `<task with ':' → '_'>/<variant>/seed<k>`.
    #[arg(long)]
    out: PathBuf,
    /// Runs trained at the same time (child processes; default 1). With --slurm: array tasks
    /// running at once (`--array=…%N`; default: as many as Slurm gives).
    #[arg(long, value_parser = positive_usize)]
    workers: Option<usize>,
    /// The results file (default DIR/results.csv): each finished run's evaluations are
    /// written into it at once, and a run it records with the run file the grid gives it now
    /// (its run file hash: the steps included) counts as done though its folder is gone, so a
    /// sweep on a new machine continues a study from the committed file
    /// (`--results docs/study/<grid>.results.csv`).
    #[arg(long, value_name = "FILE")]
    results: Option<PathBuf>,
    /// Threads of each run's matrix products (written into its run.toml); with --slurm also
    /// each array task's --cpus-per-task.
    #[arg(long, default_value_t = 1, value_parser = positive_usize)]
    threads: usize,
    /// Print the plan (one line per run: name and done/resume/new) and exit; with --slurm,
    /// print the sbatch script instead of submitting it.
    #[arg(long, conflicts_with = "status")]
    dry_run: bool,
    /// Print how many runs are done, running and left, with an estimate of the time left.
    #[arg(long)]
    status: bool,
    /// With --status: one JSON object.
    #[arg(long, requires = "status")]
    json: bool,
    /// Submit the runs that are not done as one Slurm job array (`sbatch --array`, one run
    /// per task) instead of training them here; prints the job id and where the logs go.
    #[arg(long, conflicts_with = "status")]
    slurm: bool,
    /// With --slurm: an sbatch option for the array, `KEY=VALUE` or `KEY`
    /// (`partition=gpu`, `time=1-00:00:00`, `account=proj`, `mem=8G`, `exclusive`); repeatable.
    #[arg(long, value_name = "KEY=VALUE", requires = "slurm")]
    slurm_arg: Vec<slurm::SlurmArg>,
    /// Train only the run NAME (`<task>/<variant>/seed<k>`) of the grid, as one worker of the
    /// pool: what each Slurm array task runs.
    #[arg(long, value_name = "NAME", hide = true, conflicts_with_all = ["status", "dry_run", "slurm"])]
    run: Option<String>,
    /// Train the run NAME (`<task>/<variant>/seed<k>`) again in a fresh temporary folder,
    /// with the thread count of its record (the one that gives its recorded run file hash,
    /// else its run.toml's or its provenance's; --threads where none says), and compare every evaluation score with the record in --out (the run
    /// folder if finished, else the run's rows of DIR/results.csv): prints "identical" when
    /// all match bit for bit, else the first differing step with both values, and fails.
    /// Warns first when this machine's kernel class differs from the recorded one (then
    /// differences are expected). Writes nothing into --out.
    #[arg(long, value_name = "NAME", conflicts_with_all = ["status", "dry_run", "slurm", "run", "workers"])]
    rerun: Option<String>,
}

/// One run of the plan.
struct Planned {
    point: Point,
    dir: PathBuf,
    config: RunConfig,
    state: RunState,
    /// Why the state is not what the folder suggests.
    note: Option<String>,
    /// Done by its record in the results file; its folder holds no finished run.
    recorded_only: bool,
}

impl SweepArgs {
    /// The results file: `--results`, else `DIR/results.csv` of the sweep folder `out`.
    fn results_file(&self, out: &Path) -> PathBuf {
        self.results
            .clone()
            .unwrap_or_else(|| out.join(RESULTS_FILE))
    }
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

/// Where a plan reads a sweep's state: its folder, the results file's records, and whether
/// the process of a run's marker is training it.
struct Sources<'a> {
    out: &'a Path,
    records: Records,
    /// The results file the records were read from, as the plan names it.
    results: PathBuf,
    alive: &'a dyn Fn(&RunMarker, &Path) -> bool,
}

impl<'a> Sources<'a> {
    /// The sweep folder `out` and the records of the results file `results`.
    fn read(
        out: &'a Path,
        results: PathBuf,
        alive: &'a dyn Fn(&RunMarker, &Path) -> bool,
    ) -> Result<Self> {
        Ok(Self {
            out,
            records: Records::read(&results)?,
            results,
            alive,
        })
    }
}

/// The runs `points` with their configuration and state.
fn plan(
    grid: &Grid,
    base: &BaseRunFile,
    from: &Sources,
    threads: usize,
    points: Vec<Point>,
) -> Result<Vec<Planned>> {
    points
        .into_iter()
        .map(|point| {
            let dir = from.out.join(point.rel_dir());
            let mut probe = probe_run(&dir, from.alive);
            probe.recorded = from
                .records
                .hold(&point, threads, |t| Ok(grid.config(base, &point, t)?))?;
            let mut config = grid.config(base, &point, threads)?;
            let mut state = probe
                .state(config.train.steps)
                .map_err(|e| anyhow!("{}: {e}", point.name()))?;
            let recorded_only =
                state == RunState::Done && probe.summary_steps != Some(config.train.steps);
            let mut note = recorded_only.then(|| format!("recorded in {}", from.results.display()));
            if let RunState::Resume { .. } = state {
                // A save cut short leaves tensors that the sidecar's checksums do not match.
                if let Err(e) = egtqc_core::checkpoint::load(&RunDir::new(&dir).checkpoint()) {
                    let e = anyhow::Error::from(e);
                    note = Some(format!("checkpoint unreadable ({e:#}); starting over"));
                    state = RunState::New;
                }
            }
            if let Some(stored) = &probe.run_file {
                if !same_run(stored, &config) {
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
                recorded_only,
            })
        })
        .collect()
}

/// Refuses a plan with a run that another process is training.
fn refuse_running(plan: &[Planned]) -> Result<()> {
    match plan.iter().find(|p| p.state == RunState::Running) {
        Some(p) => bail!(
            "{} is being trained by another process (see its {PID_FILE})",
            p.point.name()
        ),
        None => Ok(()),
    }
}

/// Runs `egtqc sweep`.
pub fn run(args: SweepArgs) -> Result<()> {
    let (grid, base, text) = load(&args.grid)?;
    if args.status {
        let records = Records::read(&args.results_file(&args.out))?;
        return status::print(&grid, &base, &args.out, &records, args.threads, args.json);
    }
    check_folder(&grid, &args.out)?;
    if let Some(name) = &args.run {
        return run_one(&args, &grid, &base, name);
    }
    if let Some(name) = &args.rerun {
        return rerun::rerun(&args, &grid, &base, name);
    }
    if args.slurm {
        return slurm::submit(&args, &grid, &base, &text);
    }
    let live = live::Liveness::here();
    let alive = |m: &RunMarker, d: &Path| live.alive(m, d);
    if args.dry_run {
        let from = Sources::read(&args.out, args.results_file(&args.out), &alive)?;
        print_plan(&plan(&grid, &base, &from, args.threads, grid.points())?);
        return Ok(());
    }
    fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let out = fs::canonicalize(&args.out)?;
    let _lock = Lock::take(&out)?;
    if let Some(queue) = slurm::Queue::of(&out) {
        queue.check(false)?;
    }
    let from = Sources::read(&out, args.results_file(&out), &alive)?;
    let plan = plan(&grid, &base, &from, args.threads, grid.points())?;
    refuse_running(&plan)?;
    fs::write(out.join(GRID_FILE), text)?;
    pool::execute(&plan, args.workers.unwrap_or(1), Some(&from.results))?;
    println!(
        "sweep: all {} runs of {} are done",
        plan.len(),
        args.out.display()
    );
    Ok(())
}

/// `--run NAME`: trains (resumes, or skips if done) the one run NAME with the pool's code,
/// without the folder's lock (the tasks of an array run side by side).
fn run_one(args: &SweepArgs, grid: &Grid, base: &BaseRunFile, name: &str) -> Result<()> {
    let out = fs::canonicalize(&args.out)
        .with_context(|| format!("the sweep folder {}", args.out.display()))?;
    let point = point_named(grid, &args.grid, name)?;
    let live = live::Liveness::here();
    // A marker of this very Slurm task is left from its earlier attempt (a requeued task).
    let own = live::slurm_job_of_env(|k| std::env::var(k).ok().filter(|v| !v.is_empty()));
    let alive = |m: &RunMarker, d: &Path| {
        (own.is_none() || m.slurm_job != own || m.is_on(&live::this_host())) && live.alive(m, d)
    };
    let from = Sources::read(&out, args.results_file(&out), &alive)?;
    let plan = plan(grid, base, &from, args.threads, vec![point])?;
    refuse_running(&plan)?;
    pool::execute(&plan, 1, Some(&from.results))
}

/// The point of `grid` (read from `grid_path`) whose name is `name`: its folder's
/// (`dmc_walker-walk/eg-tqc/seed0`) or, as `egtqc report` names runs, with the task's own name
/// (`dmc:walker-walk/eg-tqc/seed0`).
fn point_named(grid: &Grid, grid_path: &Path, name: &str) -> Result<Point> {
    grid.points()
        .into_iter()
        .find(|p| p.name() == name || format!("{}/{}/seed{}", p.task, p.variant, p.seed) == name)
        .ok_or_else(|| anyhow!("the grid {} has no run {name}", grid_path.display()))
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

/// `DIR/sweep.lock`: one sweep per folder at a time.
struct Lock(PathBuf);

impl Lock {
    fn take(out: &Path) -> Result<Self> {
        let path = out.join(LOCK_FILE);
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
