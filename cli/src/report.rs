//! `egtqc report`: aggregate statistics of finished runs (the methods of Agarwal et al.,
//! NeurIPS 2021, as in rliable; definitions in [`egtqc_analysis::stats`]).
//!
//! Inputs are sweep folders, run folders (or any folder holding run folders), and
//! `results.csv` files ([`egtqc_analysis::results`]) with the columns `task, algo, gamma,
//! seed, step, score`, an optional `variant` (default: `eg-tqc`, or `tqc-<gamma>` for tqc)
//! and the optional provenance columns `cpu, kernels, threads, commit, run_file_hash`.
//! `score` is the raw evaluation score: the success rate for goal tasks, else the mean return.
//! A run folder's provenance is its summary's.
//!
//! A run's final score is the mean of its last K (`--last`, default 3) evaluations, each
//! normalised per task: DMC (`dmc:*`) return ÷ 1000, goal tasks (`fetch:*`, or any task whose
//! evaluations record a success rate) the success rate, pendulum (return + 1500) ÷ 1500
//! clipped to [0, 1], other tasks the raw score. Runs without a final `summary.json`
//! (unfinished) are left out and listed; a `summary.json` that does not read as the trainer's
//! [`TrainSummary`] is an error.
//!
//! Written into `--out` (default: `<sweep>/report` for one sweep folder, else `report/`):
//! `report.md` (tables), `results.csv` (every evaluation of the runs used, so the report can
//! be redone from it), and figures as SVG and PNG: `aggregates` (IQM, median, mean and
//! optimality gap with their intervals), `profiles` (performance profiles) and `iqm_curves`
//! (IQM vs environment steps).
//!
//! Runs of more than one CPU class (kernel class or CPU model, from their provenance) are
//! still pooled, with a warning on stderr and a line in report.md saying which class trained
//! how many runs: they are not bit-comparable (ARCHITECTURE.md, invariants).
//!
//! This module only finds and reads the inputs and writes the outputs; what is computed from
//! them is [`egtqc_analysis::aggregate`], without I/O.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use egtqc_analysis::aggregate::{self, LeftOut, RawRun, Report, ReportSettings};
use egtqc_analysis::results;
use egtqc_core::discount::DiscountConfig;
use egtqc_core::metrics::read_records;
use egtqc_core::run_config::RunConfig;
use egtqc_core::trainer::TrainSummary;
use egtqc_summary::RunDir;

use crate::sweep::layout::{GRID_FILE, RUN_FILE};
use crate::train::positive_usize;

/// Arguments of `egtqc report`.
#[derive(Args)]
pub struct ReportArgs {
    /// Sweep folders, run folders (or folders of run folders) and results.csv files.
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Print the results as one JSON object on stdout.
    #[arg(long)]
    json: bool,
    /// Folder for report.md, results.csv and the figures (default: `<sweep>/report` for a
    /// single sweep folder, else `report`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// A run's final score is the mean of its last K evaluations.
    #[arg(long, default_value_t = 3, value_parser = positive_usize)]
    last: usize,
    /// Bootstrap replicates of each confidence interval.
    #[arg(long, default_value_t = 2000, value_parser = positive_usize)]
    reps: usize,
    /// Seed of the bootstrap.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Coverage of the confidence intervals.
    #[arg(long, default_value_t = 0.95)]
    confidence: f64,
}

/// Runs and the runs left out.
#[derive(Default)]
struct Loaded {
    runs: Vec<RawRun>,
    left_out: Vec<LeftOut>,
}

/// Collects every run folder (one with metrics.jsonl) at or below `dir`.
fn run_folders(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) -> Result<()> {
    if RunDir::new(dir).metrics().is_file() {
        out.push(dir.to_path_buf());
        return Ok(());
    }
    if depth == 0 {
        return Ok(());
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    entries.sort();
    for e in entries {
        run_folders(&e, depth - 1, out)?;
    }
    Ok(())
}

/// A finished run's `summary.json`, or why the run is left out.
///
/// The trainer writes it last, so a missing file is a run still going (and a truncated one,
/// a run caught while writing it). Anything else that does not read as a [`TrainSummary`] —
/// a key missing or renamed, a value of the wrong type — is an error naming the file and the
/// key: read with defaults it would pass as a run of 0 steps or of task "?".
pub(crate) fn read_summary(dir: &Path) -> Result<std::result::Result<TrainSummary, String>> {
    let path = RunDir::new(dir).summary();
    let text = match std::fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Ok(Err("not finished (no summary.json)".into()))
        }
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    match serde_json::from_str(&text) {
        Ok(summary) => Ok(Ok(summary)),
        Err(e) if e.is_eof() => Ok(Err("not finished (summary.json is incomplete)".into())),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

/// A run folder's identity, evaluations and provenance; `Err` says why it is left out.
pub(crate) fn load_run(dir: &Path) -> Result<std::result::Result<RawRun, String>> {
    match read_summary(dir)? {
        Ok(summary) => run_of(dir, summary),
        Err(why) => Ok(Err(why)),
    }
}

/// [`load_run`] of a folder whose summary was read already.
pub(crate) fn run_of(
    dir: &Path,
    summary: TrainSummary,
) -> Result<std::result::Result<RawRun, String>> {
    let run = RunDir::new(dir);
    let config = RunConfig::load(&dir.join(RUN_FILE)).ok().or_else(|| {
        egtqc_core::checkpoint::load_meta(&run.checkpoint())
            .ok()
            .map(|m| m.config)
    });
    let provenance = summary.provenance.clone();
    let (task, algo, seed, gamma) = match config {
        Some(c) if c.train.steps > summary.steps => {
            return Ok(Err(format!(
                "not finished ({} of {} steps)",
                summary.steps, c.train.steps
            )))
        }
        Some(c) => {
            let gamma = match c.learner.discount {
                DiscountConfig::Fixed { gamma } => Some(gamma),
                DiscountConfig::EntropyGuided(_) => None,
            };
            let algo = c.algo().name().to_string();
            (c.train.task, algo, c.train.seed, gamma)
        }
        // No run file and no checkpoint: the summary says what the run was.
        None => {
            let gamma = (summary.algo == "tqc").then_some(summary.final_gamma);
            (summary.task, summary.algo, summary.seed, gamma)
        }
    };
    let path = run.metrics();
    let (records, _) =
        read_records(&path).with_context(|| format!("reading {}", path.display()))?;
    let (evals, success) = aggregate::evaluations(records);
    let in_sweep = dir
        .ancestors()
        .nth(3)
        .is_some_and(|d| d.join(GRID_FILE).is_file());
    let variant = match dir.parent().and_then(|p| p.file_name()) {
        Some(v) if in_sweep => v.to_string_lossy().into_owned(),
        _ => aggregate::default_variant(&algo, gamma),
    };
    Ok(Ok(RawRun {
        task,
        variant,
        algo,
        gamma,
        seed,
        evals,
        success,
        provenance,
    }))
}

/// The runs of a results.csv.
fn load_csv(path: &Path) -> Result<Vec<RawRun>> {
    let file = std::fs::File::open(path).with_context(|| format!("reading {}", path.display()))?;
    let rows = results::read_rows(file).with_context(|| format!("reading {}", path.display()))?;
    Ok(aggregate::runs_from_rows(rows))
}

/// Every run of the inputs, in input order (the report sorts and merges them).
fn load(inputs: &[PathBuf]) -> Result<Loaded> {
    let mut loaded = Loaded::default();
    for input in inputs {
        if input.is_file() {
            loaded.runs.extend(load_csv(input)?);
            continue;
        }
        if !input.is_dir() {
            bail!("{} is neither a folder nor a results.csv", input.display());
        }
        let mut dirs = Vec::new();
        run_folders(input, 4, &mut dirs)?;
        if dirs.is_empty() {
            bail!(
                "{} holds no run folder (none with metrics.jsonl)",
                input.display()
            );
        }
        for dir in dirs {
            match load_run(&dir)? {
                Ok(run) => loaded.runs.push(run),
                Err(why) => loaded.left_out.push(LeftOut {
                    run: dir.display().to_string(),
                    why,
                }),
            }
        }
    }
    Ok(loaded)
}

/// Runs `egtqc report`.
pub fn run(args: ReportArgs) -> Result<()> {
    if !(args.confidence > 0.0 && args.confidence < 1.0) {
        bail!("--confidence must lie in (0, 1)");
    }
    let loaded = load(&args.inputs)?;
    let settings = ReportSettings {
        last: args.last,
        reps: args.reps,
        seed: args.seed,
        confidence: args.confidence,
    };
    let report = Report::new(loaded.runs, loaded.left_out, settings)?;
    if let Some(mixed) = report.mixed_cpu_classes() {
        eprintln!("warning: {mixed}");
    }
    let out = match (&args.out, &args.inputs[..]) {
        (Some(o), _) => o.clone(),
        (None, [one]) if one.join(GRID_FILE).is_file() => one.join("report"),
        _ => PathBuf::from("report"),
    };
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let csv = out.join("results.csv");
    std::fs::write(&csv, results::to_bytes(&report.rows()))
        .with_context(|| format!("writing {}", csv.display()))?;
    let md = out.join("report.md");
    std::fs::write(&md, report.markdown()).with_context(|| format!("writing {}", md.display()))?;
    for (fig, stem) in report.figures() {
        fig.write_svg_and_png(&out, stem)
            .with_context(|| format!("drawing {stem}"))?;
    }
    if args.json {
        println!("{}", report.to_json()?);
    } else {
        print!("{}", report.tables());
        println!("wrote {}", md.display());
    }
    Ok(())
}
