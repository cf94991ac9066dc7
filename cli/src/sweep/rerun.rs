//! `egtqc sweep GRID --out DIR --rerun NAME`: trains one run of the grid again, in a fresh
//! temporary folder, and checks that every evaluation score repeats its record bit for bit.
//!
//! A run is bit-reproducible on the CPU class that made it, with its thread count
//! (ARCHITECTURE.md, invariants); this is how a committed result is checked, and how one finds
//! out whether a machine can extend a study without mixing classes. The record is the run's
//! folder in DIR when it finished there, else its rows of `DIR/results.csv` (what a study
//! commits); the rerun takes the thread count the record names, and trains exactly as the
//! sweep's pool does (one `egtqc train` child on the grid's configuration), so nothing in
//! DIR is touched (with `--results FILE` the rows are FILE's). Before training it says what
//! may make the scores differ anyway: another kernel class or CPU model than the record's, a
//! run file hash other than the recorded one (the grid or its run file changed), another
//! commit.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use egtqc_analysis::aggregate::RawRun;
use egtqc_core::nn::matmul::kernel_class;
use egtqc_core::run_config::RunConfig;
use egtqc_summary::RunDir;

use super::grid::{BaseRunFile, Grid, Point};
use super::layout::{RunState, RUN_FILE};
use super::record;
use super::{point_named, pool, Planned, SweepArgs};
use crate::provenance;

/// What a run recorded: its evaluations and provenance, where they were read, and the
/// `train.threads` of its run.toml where its folder has one.
struct Record {
    run: RawRun,
    source: PathBuf,
    run_file_threads: Option<usize>,
}

impl Record {
    /// The record of `point` in the sweep folder `out`: its run folder if finished, else its
    /// rows of the results file `csv`.
    fn find(out: &Path, csv: PathBuf, point: &Point) -> Result<Self> {
        let dir = out.join(point.rel_dir());
        if RunDir::new(&dir).summary().is_file() {
            if let Ok(run) = crate::report::load_run(&dir)? {
                let run_file_threads = RunConfig::load(&dir.join(RUN_FILE))
                    .ok()
                    .map(|c| c.train.threads);
                return Ok(Self {
                    run,
                    source: dir,
                    run_file_threads,
                });
            }
        }
        let run = record::Records::read(&csv)?
            .of(point)
            .cloned()
            .ok_or_else(|| {
                anyhow!(
                    "no record of {}: {} holds no finished run and {} no rows of it",
                    point.name(),
                    dir.display(),
                    csv.display()
                )
            })?;
        Ok(Self {
            run,
            source: csv,
            run_file_threads: None,
        })
    }

    /// The `train.threads` to rerun with and the configuration it gives. The provenance
    /// records the learner's count after clamping to the batch, which the run file's may
    /// exceed (and the run file hash covers the run file's), so the count whose configuration
    /// has the recorded hash wins; then the run.toml's, the provenance's, and `fallback`.
    fn config(
        &self,
        grid: &Grid,
        base: &BaseRunFile,
        point: &Point,
        fallback: usize,
    ) -> Result<(usize, RunConfig)> {
        let recorded = self.run.provenance.as_ref();
        let learner = recorded.map(|p| p.threads);
        let candidates = self
            .run_file_threads
            .into_iter()
            .chain(learner)
            .chain(1..=256);
        let config = |threads| grid.config(base, point, threads);
        if let Some(p) = recorded {
            if let Some(found) = record::recorded_config(p, candidates, config)? {
                return Ok(found);
            }
        }
        let threads = self.run_file_threads.or(learner).unwrap_or(fallback);
        Ok((threads, config(threads)?))
    }
}

/// The first evaluation where a rerun parts from its record: a step whose scores differ in
/// any bit, or that one of the two lacks.
#[derive(Debug, PartialEq)]
struct Difference {
    step: u64,
    recorded: Option<f64>,
    rerun: Option<f64>,
    /// Evaluations identical before it.
    matched: usize,
}

/// Compares two (step, score) series sorted by step, bit for bit.
fn first_difference(recorded: &[(u64, f64)], rerun: &[(u64, f64)]) -> Option<Difference> {
    let (mut i, mut j) = (0, 0);
    while i < recorded.len() || j < rerun.len() {
        let (a, b) = (recorded.get(i), rerun.get(j));
        let step = match (a, b) {
            (Some(a), Some(b)) => a.0.min(b.0),
            (Some(a), None) => a.0,
            (None, Some(b)) => b.0,
            (None, None) => unreachable!("the loop runs while one has evaluations left"),
        };
        let a = a.filter(|a| a.0 == step).map(|a| a.1);
        let b = b.filter(|b| b.0 == step).map(|b| b.1);
        if a.map(f64::to_bits) != b.map(f64::to_bits) {
            return Some(Difference {
                step,
                recorded: a,
                rerun: b,
                matched: i,
            });
        }
        i += 1;
        j += 1;
    }
    None
}

/// Warns about what may make the rerun differ from `record` though the code is right.
fn warn_up_front(name: &str, record: &Record, config: &RunConfig) {
    let here = kernel_class();
    let cpu = provenance::cpu_model().unwrap_or_else(|| "unknown".into());
    let Some(p) = &record.run.provenance else {
        eprintln!(
            "note: the record of {name} does not say which CPU trained it (written before runs \
             recorded it); on another kernel class than this machine's ({here}) its scores \
             differ"
        );
        return;
    };
    if p.kernels != here {
        eprintln!(
            "warning: {name} was trained on {} ({}), this machine runs {here} ({cpu}): \
             differences are expected (another kernel class sums in another order; \
             ARCHITECTURE.md, invariants)",
            p.kernels, p.cpu
        );
    } else if p.cpu != cpu {
        eprintln!(
            "note: {name} was trained on another CPU model of this kernel class ({}; here \
             {cpu}); gemm's cache blocking follows the CPU's caches, so differences are possible",
            p.cpu
        );
    }
    let hash = config.file_hash().unwrap_or_else(|| "unknown".into());
    if p.run_file_hash != hash {
        eprintln!(
            "warning: the grid and its run file now give {name} another configuration than \
             the recorded one (run file hash {hash}, recorded {}): the scores may differ for \
             that reason",
            p.run_file_hash
        );
    }
    let commit = provenance::commit().unwrap_or_else(|| "unknown".into());
    if p.commit != commit {
        eprintln!(
            "note: {name} was trained by commit {}, this binary is {commit}",
            p.commit
        );
    }
}

/// Runs `egtqc sweep … --rerun NAME`.
pub fn rerun(args: &SweepArgs, grid: &Grid, base: &BaseRunFile, name: &str) -> Result<()> {
    let point = point_named(grid, &args.grid, name)?;
    let record = Record::find(&args.out, args.results_file(&args.out), &point)?;
    let (threads, config) = record.config(grid, base, &point, args.threads)?;
    warn_up_front(name, &record, &config);
    let tmp = tempfile::Builder::new()
        .prefix("egtqc-rerun-")
        .tempdir()
        .context("creating a temporary folder")?;
    let job = Planned {
        dir: tmp.path().join(point.rel_dir()),
        point,
        config,
        state: RunState::New,
        recorded_only: false,
        note: None,
    };
    eprintln!(
        "rerun: {name} with {threads} thread(s) in {} (record: {})",
        job.dir.display(),
        record.source.display()
    );
    pool::train_alone(&job).with_context(|| format!("rerunning {name}"))?;
    let rerun =
        crate::report::load_run(&job.dir)?.map_err(|why| anyhow!("the rerun of {name}: {why}"))?;
    let Some(d) = first_difference(&record.run.evals, &rerun.evals) else {
        println!(
            "identical: all {} evaluations of {name} repeat {} bit for bit ({}, {threads} \
             thread(s))",
            rerun.evals.len(),
            record.source.display(),
            kernel_class()
        );
        return Ok(());
    };
    let value = |v: Option<f64>| v.map_or_else(|| "none".to_string(), |v| v.to_string());
    println!(
        "differs at step {}: recorded {}, rerun {} ({} evaluation(s) identical before it)",
        d.step,
        value(d.recorded),
        value(d.rerun),
        d.matched
    );
    let kept = tmp.keep();
    bail!(
        "the rerun of {name} differs from {} (the rerun is kept in {})",
        record.source.display(),
        kept.display()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_difference_is_found_bit_for_bit() {
        let a = [(100, -900.0), (200, -300.5), (300, -150.25)];
        assert_eq!(first_difference(&a, &a), None);
        let next = f64::from_bits((-300.5f64).to_bits() + 1);
        let b = [(100, -900.0), (200, next), (300, -150.25)];
        assert_eq!(
            first_difference(&a, &b),
            Some(Difference {
                step: 200,
                recorded: Some(-300.5),
                rerun: Some(next),
                matched: 1
            })
        );
        // A step only one of them has.
        assert_eq!(
            first_difference(&a, &a[..2]).map(|d| (d.step, d.rerun)),
            Some((300, None))
        );
        let c = [(100, -900.0), (250, 1.0)];
        assert_eq!(
            first_difference(&a, &c).map(|d| (d.step, d.recorded, d.rerun)),
            Some((200, Some(-300.5), None))
        );
        // +0 and −0 compare equal as numbers, not as bits.
        assert!(first_difference(&[(1, 0.0)], &[(1, -0.0)]).is_some());
    }
}
