//! Run metrics as JSON lines: one object per record, flushed as written, so a crashed or
//! running job can be plotted at any time.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};

/// Aggregated training statistics over one logging window.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainRecord {
    /// Environment steps so far.
    pub step: u64,
    /// Gradient steps so far.
    pub updates: u64,
    /// Episodes finished so far.
    pub episodes: u64,
    /// Mean return of the episodes that ended in this window.
    pub episode_return: Option<f64>,
    /// γ_H at the end of the window.
    pub gamma: f64,
    /// Discount velocity at the end of the window.
    pub velocity: f64,
    /// Mean J(α) over the window's updates.
    pub j_alpha: f64,
    /// α at the end of the window.
    pub alpha: f64,
    /// Mean policy entropy estimate −log π over the window.
    pub entropy: f64,
    /// Mean critic loss.
    pub critic_loss: f64,
    /// Mean actor loss.
    pub actor_loss: f64,
    /// Transitions in the replay buffer.
    pub buffer: usize,
    /// Environment steps per second in this window.
    pub steps_per_s: f64,
    /// Seconds since the run (or its resumption) started.
    pub wall_s: f64,
}

/// One deterministic evaluation.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EvalRecord {
    /// Environment steps so far.
    pub step: u64,
    /// Mean undiscounted return.
    pub mean_return: f64,
    /// Standard deviation of the returns.
    pub std_return: f64,
    /// Fraction of episodes whose last step reached the goal (goal tasks only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub success_rate: Option<f64>,
    /// Episodes evaluated.
    pub episodes: usize,
    /// γ_H at evaluation time.
    pub gamma: f64,
    /// α at evaluation time.
    pub alpha: f64,
    /// Seconds since the run (or its resumption) started.
    pub wall_s: f64,
}

/// A metrics line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Record {
    /// Training window.
    Train(TrainRecord),
    /// Evaluation.
    Eval(EvalRecord),
}

/// Appends records to a JSONL file.
#[derive(Debug)]
pub struct MetricsWriter {
    out: BufWriter<File>,
}

/// What [`MetricsWriter::resume`] reads of a line: its step, nothing else. A window without
/// updates writes its NaN losses as `null`, which a whole [`Record`] does not read back, and
/// such a line (the first one of every run) must be kept all the same.
#[derive(Deserialize)]
struct Stamp {
    step: u64,
}

impl MetricsWriter {
    /// Creates the file, replacing one that is there.
    ///
    /// # Errors
    /// File system errors.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        Self::open(path, false)
    }

    /// Continues the file of a run resumed from its checkpoint at `step`: the lines after
    /// `step` (written after that checkpoint, which the resumed run writes again, bit for
    /// bit) and lines that do not parse (cut by a crash) are dropped first, so the file ends
    /// as the uninterrupted run's does.
    ///
    /// # Errors
    /// File system errors.
    pub fn resume(path: &Path, step: u64) -> std::io::Result<Self> {
        match std::fs::read_to_string(path) {
            Ok(text) => {
                let kept: String = text
                    .lines()
                    .filter(|l| serde_json::from_str::<Stamp>(l).is_ok_and(|s| s.step <= step))
                    .flat_map(|l| [l, "\n"])
                    .collect();
                let tmp = path.with_extension("jsonl.tmp");
                std::fs::write(&tmp, kept)?;
                std::fs::rename(&tmp, path)?;
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e),
        }
        Self::open(path, true)
    }

    fn open(path: &Path, append: bool) -> std::io::Result<Self> {
        let file = OpenOptions::new()
            .create(true)
            .write(true)
            .append(append)
            .truncate(!append)
            .open(path)?;
        Ok(Self {
            out: BufWriter::new(file),
        })
    }

    /// Writes one record and flushes it.
    ///
    /// # Errors
    /// File system errors.
    pub fn write(&mut self, record: &Record) -> std::io::Result<()> {
        serde_json::to_writer(&mut self.out, record)?;
        self.out.write_all(b"\n")?;
        self.out.flush()
    }
}

/// Reads every record of a metrics file, skipping lines that do not parse (a line cut by a
/// crash, say) and reporting how many were skipped.
///
/// # Errors
/// The file cannot be read.
pub fn read_records(path: &Path) -> std::io::Result<(Vec<Record>, usize)> {
    let text = std::fs::read_to_string(path)?;
    let mut skipped = 0;
    let records = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .filter_map(|l| {
            let r = serde_json::from_str(l).ok();
            skipped += usize::from(r.is_none());
            r
        })
        .collect();
    Ok((records, skipped))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_are_cut_back_to_the_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.jsonl");
        let line = |kind: &str, step: u64| {
            let r = match kind {
                "eval" => Record::Eval(EvalRecord {
                    step,
                    ..Default::default()
                }),
                _ => Record::Train(TrainRecord {
                    step,
                    ..Default::default()
                }),
            };
            serde_json::to_string(&r).unwrap()
        };
        // The first window of a run has no updates: NaN losses, written as `null`.
        let first = serde_json::to_string(&Record::Train(TrainRecord {
            step: 50,
            critic_loss: f64::NAN,
            ..Default::default()
        }))
        .unwrap();
        assert!(first.contains("null"), "{first}");
        let text = [
            first.clone(),
            line("train", 100),
            line("eval", 200),
            line("train", 300),
        ]
        .join("\n")
            + "\n{\"kind\":\"tra";
        std::fs::write(&path, text).unwrap();
        drop(MetricsWriter::resume(&path, 200).unwrap());
        let kept = std::fs::read_to_string(&path).unwrap();
        assert_eq!(
            kept,
            format!("{first}\n{}\n{}\n", line("train", 100), line("eval", 200))
        );
    }
}
