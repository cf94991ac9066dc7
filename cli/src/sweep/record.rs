//! `<sweep>/results.csv`: every finished run's evaluations, written the moment the run ends
//! (not when the sweep does), so that a study's results survive the loss of the machine once
//! that one file is committed or copied away; `egtqc report` reads it like any results.csv.
//!
//! A run's rows are what `egtqc report` would write for it, provenance included
//! ([`egtqc_analysis::results`]). Recording a run replaces any rows it had (a run extended
//! to more steps is recorded again, whole); the other rows keep their order and the new ones
//! go at the end. The file is rewritten into a temporary file and renamed over the old one,
//! so it is whole whenever the machine stops, and writers take `results.csv.lock` first:
//! the tasks of a Slurm array record their runs into one folder at the same time.
//!
//! The file is also what a sweep on a fresh machine continues from ([`Records`]): with
//! `--results FILE` (a study's committed results) a run recorded there with the run file the
//! grid gives it now counts as done though its folder is gone.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use egtqc_analysis::aggregate::{default_variant, rows_of, runs_from_rows, RawRun};
use egtqc_analysis::results::{self, ResultRow};
use egtqc_core::run_config::RunConfig;
use egtqc_core::trainer::Provenance;

use super::grid::Point;

/// What to do with a run that already has rows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Existing {
    /// Its rows are replaced (a run that just finished).
    Replace,
    /// Its rows are kept (filling in runs that finished before the file was kept).
    Keep,
}

/// Whether `row` is an evaluation of `run`: the same task, variant and seed, a row without a
/// variant named as `egtqc report` names it.
fn of_run(row: &ResultRow, run: &RawRun) -> bool {
    let variant = match &row.variant {
        Some(v) if !v.is_empty() => v.clone(),
        _ => default_variant(&row.algo, row.gamma),
    };
    (&row.task, &variant, row.seed) == (&run.task, &run.variant, run.seed)
}

/// The rows of `path`; none if it does not exist.
pub fn read(path: &Path) -> Result<Vec<ResultRow>> {
    match fs::read(path) {
        Ok(bytes) => {
            results::read_rows(&bytes[..]).with_context(|| format!("reading {}", path.display()))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

/// The runs a results file records, as a sweep consults them: a run recorded with the run
/// file the grid gives it is done. The run file hash covers every setting, the steps
/// included, so a run of a grid whose steps were raised, or whose run file changed, is not;
/// a row without provenance (recorded before it was kept) proves nothing either.
#[derive(Debug, Default)]
pub struct Records(Vec<RawRun>);

impl Records {
    /// The runs of the results file at `path`; none if it does not exist.
    ///
    /// # Errors
    /// Reading it, or a malformed file.
    pub fn read(path: &Path) -> Result<Self> {
        Ok(Self(runs_from_rows(read(path)?)))
    }

    /// The recorded run of `point`, if the file has rows of it.
    pub fn of(&self, point: &Point) -> Option<&RawRun> {
        self.0
            .iter()
            .find(|r| (&r.task, &r.variant, r.seed) == (&point.task, &point.variant, point.seed))
    }

    /// Whether `point`'s run is recorded as trained with the configuration `config` gives
    /// for a thread count: the one its provenance records, else `threads` (the sweep's).
    ///
    /// # Errors
    /// What `config` fails with.
    pub fn hold(
        &self,
        point: &Point,
        threads: usize,
        config: impl Fn(usize) -> Result<RunConfig>,
    ) -> Result<bool> {
        let Some(provenance) = self.of(point).and_then(|r| r.provenance.as_ref()) else {
            return Ok(false);
        };
        let candidates = [provenance.threads, threads];
        Ok(recorded_config(provenance, candidates, config)?.is_some())
    }
}

/// The first of the thread counts `candidates` whose configuration (what `config` gives for
/// it) has the run file hash `provenance` records, with that configuration. The hash covers
/// the run file's `train.threads`, which the provenance's learner count (clamped to the
/// batch) may differ from, so the counts are tried rather than read.
///
/// # Errors
/// What `config` fails with.
pub fn recorded_config<E>(
    provenance: &Provenance,
    candidates: impl IntoIterator<Item = usize>,
    config: impl Fn(usize) -> Result<RunConfig, E>,
) -> Result<Option<(usize, RunConfig)>, E> {
    for threads in candidates {
        let c = config(threads)?;
        if c.file_hash().as_deref() == Some(provenance.run_file_hash.as_str()) {
            return Ok(Some((threads, c)));
        }
    }
    Ok(None)
}

/// Writes the evaluations of `runs` into the results.csv at `path` (created with its header
/// if missing); returns how many runs were written (with [`Existing::Keep`], those that had no
/// rows yet). Nothing is rewritten when there is nothing to add.
///
/// # Errors
/// The lock, reading the present file (malformed, say: it is not overwritten) or writing.
pub fn record(path: &Path, runs: &[RawRun], existing: Existing) -> Result<usize> {
    let lock_path = PathBuf::from(format!("{}.lock", path.display()));
    let lock = fs::File::create(&lock_path)
        .with_context(|| format!("creating {}", lock_path.display()))?;
    lock.lock()
        .with_context(|| format!("locking {}", lock_path.display()))?;
    let mut rows = read(path)?;
    let new: Vec<RawRun> = runs
        .iter()
        .filter(|run| existing == Existing::Replace || !rows.iter().any(|r| of_run(r, run)))
        .cloned()
        .collect();
    if new.is_empty() {
        return Ok(0);
    }
    rows.retain(|r| !new.iter().any(|run| of_run(r, run)));
    rows.extend(rows_of(&new));
    let tmp = PathBuf::from(format!("{}.tmp-{}", path.display(), std::process::id()));
    fs::write(&tmp, results::to_bytes(&rows))
        .with_context(|| format!("writing {}", tmp.display()))?;
    fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(new.len())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::layout::RESULTS_FILE;

    fn run(variant: &str, seed: u64, evals: &[(u64, f64)]) -> RawRun {
        RawRun {
            task: "pendulum".into(),
            variant: variant.into(),
            algo: "eg-tqc".into(),
            gamma: None,
            seed,
            evals: evals.to_vec(),
            success: false,
            provenance: Some(Provenance {
                cpu: "AMD EPYC".into(),
                kernels: "x86-64-v3 (AVX2, FMA)".into(),
                threads: 1,
                commit: "a9caf74d0e1f".into(),
                run_file_hash: "85944171f73967e8".into(),
            }),
        }
    }

    #[test]
    fn runs_are_appended_replaced_or_kept() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(RESULTS_FILE);
        let a = run("eg-tqc", 0, &[(100, -900.0), (200, -300.5)]);
        let b = run("eg-tqc", 1, &[(100, -800.0)]);
        assert_eq!(
            record(&path, std::slice::from_ref(&a), Existing::Replace).unwrap(),
            1
        );
        assert_eq!(
            record(&path, std::slice::from_ref(&b), Existing::Replace).unwrap(),
            1
        );
        let text = fs::read_to_string(&path).unwrap();
        assert!(text.starts_with(
            "task,algo,gamma,seed,step,score,variant,cpu,kernels,threads,commit,run_file_hash\n"
        ));
        assert_eq!(read(&path).unwrap(), rows_of(&[a.clone(), b.clone()]));

        // Kept: a run with rows is left alone, and nothing is rewritten.
        let a_other = run("eg-tqc", 0, &[(100, 1.0)]);
        assert_eq!(
            record(&path, std::slice::from_ref(&a_other), Existing::Keep).unwrap(),
            0
        );
        assert_eq!(fs::read_to_string(&path).unwrap(), text);
        // Replaced: its old rows go, the new ones come last.
        assert_eq!(
            record(&path, std::slice::from_ref(&a_other), Existing::Replace).unwrap(),
            1
        );
        assert_eq!(read(&path).unwrap(), rows_of(&[b, a_other]));
        assert!(!dir.path().read_dir().unwrap().any(|e| e
            .unwrap()
            .file_name()
            .to_string_lossy()
            .contains(".tmp-")));
    }

    #[test]
    fn a_malformed_file_is_not_overwritten() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(RESULTS_FILE);
        fs::write(&path, "task,seed\nx,0\n").unwrap();
        let e = record(&path, &[run("eg-tqc", 0, &[(1, 1.0)])], Existing::Replace).unwrap_err();
        assert!(format!("{e:#}").contains("no column algo"), "{e:#}");
        assert_eq!(fs::read_to_string(&path).unwrap(), "task,seed\nx,0\n");
    }
}
