//! `results.csv`: one row per evaluation of a run, the file `egtqc report` reads (a study's
//! committed results, `docs/study/results.csv`) and writes (`<out>/results.csv`, so a report
//! can be redone from it), and that `egtqc sweep` appends each finished run to.
//!
//! Reader and writer share [`ResultRow`], so the two cannot drift apart, and both go through
//! the `csv` crate: quoted fields (a task name with a comma) read back as written, and a
//! header without a needed column is an error naming it rather than rows of empty fields.
//!
//! After `variant` come the provenance columns `cpu, kernels, threads, commit,
//! run_file_hash` (the trainer's [`Provenance`]: a run repeats bit for bit only on the same
//! kernel class with the same thread count). They are written only when at least one row has
//! a provenance, so a table of older runs (the committed study files) is written exactly as
//! before they existed; read, they may be absent or empty (older files), but a row has either
//! all five or none.
//!
//! The written bytes are those of the hand-rolled writer this replaced, so committed files
//! regenerate unchanged: numbers in Rust's `Display` form (shortest round-trip, `1000` not
//! `1000.0`, so that a score reads back bit for bit), an empty `gamma` for EG-TQC, `\n` line
//! ends, fields quoted only when they hold a comma, a quote or a line break.

use std::io::{Read, Write};

use egtqc_core::trainer::Provenance;
use serde::Deserialize;
use thiserror::Error;

/// One evaluation of one run: a row of `results.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct ResultRow {
    /// Task registry name.
    pub task: String,
    /// `eg-tqc` or `tqc` (or another learner's name).
    pub algo: String,
    /// The fixed discount of a TQC run; empty for EG-TQC (γ_H is learned).
    pub gamma: Option<f64>,
    /// Run seed.
    pub seed: u64,
    /// Environment step of the evaluation.
    pub step: u64,
    /// Raw evaluation score: the success rate for goal tasks, else the mean return.
    pub score: f64,
    /// The variant's name in its sweep. Optional when reading (older files lack the column,
    /// and an empty field means the same): the reader of runs names it from `algo` and
    /// `gamma` then; always written.
    pub variant: Option<String>,
    /// Where the run was trained (the columns [`ResultRow::PROVENANCE`]); `None` for runs
    /// recorded before it was.
    pub provenance: Option<Provenance>,
}

impl ResultRow {
    /// The header of a table without provenance, in the order of the fields.
    pub const COLUMNS: [&'static str; 7] =
        ["task", "algo", "gamma", "seed", "step", "score", "variant"];

    /// The provenance columns, written after [`ResultRow::COLUMNS`] when a row has one.
    pub const PROVENANCE: [&'static str; 5] =
        ["cpu", "kernels", "threads", "commit", "run_file_hash"];

    /// The columns a file must have; `variant` and the provenance may be absent.
    pub const REQUIRED: [&'static str; 6] = ["task", "algo", "gamma", "seed", "step", "score"];

    /// The row's fields as written: the first 7 of [`ResultRow::COLUMNS`], then the 5 of
    /// [`ResultRow::PROVENANCE`] (empty without one).
    fn fields(&self) -> [String; 12] {
        let opt = |v: Option<String>| v.unwrap_or_default();
        let p = self.provenance.as_ref();
        [
            self.task.clone(),
            self.algo.clone(),
            opt(self.gamma.map(|g| g.to_string())),
            self.seed.to_string(),
            self.step.to_string(),
            self.score.to_string(),
            opt(self.variant.clone()),
            opt(p.map(|p| p.cpu.clone())),
            opt(p.map(|p| p.kernels.clone())),
            opt(p.map(|p| p.threads.to_string())),
            opt(p.map(|p| p.commit.clone())),
            opt(p.map(|p| p.run_file_hash.clone())),
        ]
    }
}

/// A row as serde reads it from the csv crate, by header name: every column but the required
/// ones may be absent or empty. [`read_rows`] checks the provenance columns go together.
#[derive(Deserialize)]
struct Fields {
    task: String,
    algo: String,
    gamma: Option<f64>,
    seed: u64,
    step: u64,
    score: f64,
    #[serde(default)]
    variant: Option<String>,
    #[serde(default)]
    cpu: Option<String>,
    #[serde(default)]
    kernels: Option<String>,
    #[serde(default)]
    threads: Option<usize>,
    #[serde(default)]
    commit: Option<String>,
    #[serde(default)]
    run_file_hash: Option<String>,
}

impl Fields {
    /// The row, or the provenance columns that are empty while others are not.
    fn into_row(self) -> Result<ResultRow, Vec<&'static str>> {
        let provenance = match (
            self.cpu,
            self.kernels,
            self.threads,
            self.commit,
            self.run_file_hash,
        ) {
            (None, None, None, None, None) => None,
            (Some(cpu), Some(kernels), Some(threads), Some(commit), Some(run_file_hash)) => {
                Some(Provenance {
                    cpu,
                    kernels,
                    threads,
                    commit,
                    run_file_hash,
                })
            }
            (cpu, kernels, threads, commit, hash) => {
                let present = [
                    cpu.is_some(),
                    kernels.is_some(),
                    threads.is_some(),
                    commit.is_some(),
                    hash.is_some(),
                ];
                let missing = ResultRow::PROVENANCE
                    .into_iter()
                    .zip(present)
                    .filter(|(_, p)| !p)
                    .map(|(c, _)| c)
                    .collect();
                return Err(missing);
            }
        };
        Ok(ResultRow {
            task: self.task,
            algo: self.algo,
            gamma: self.gamma,
            seed: self.seed,
            step: self.step,
            score: self.score,
            variant: self.variant,
            provenance,
        })
    }
}

/// Why a results.csv could not be read or written. The caller names the file.
#[derive(Debug, Error)]
pub enum ResultsError {
    /// The header lacks columns the rows need.
    #[error(
        "no column {} (a results.csv has the columns task, algo, gamma, seed, step, score and \
         optionally variant, cpu, kernels, threads, commit, run_file_hash)",
        .missing.join(", ")
    )]
    MissingColumns {
        /// The missing ones, in [`ResultRow::REQUIRED`]'s order.
        missing: Vec<&'static str>,
    },
    /// A field that is not of its column's type (a seed that is not an integer, …).
    #[error("line {line}, column {column}: {reason}")]
    Field {
        /// 1-based line of the row.
        line: u64,
        /// The column's header.
        column: String,
        /// What is wrong with the field.
        reason: String,
    },
    /// A row with some provenance columns filled and others empty: half a record of where a
    /// run came from would pass for a whole one.
    #[error(
        "line {line}: no {} (the provenance columns cpu, kernels, threads, commit and \
         run_file_hash are filled together or left empty together)",
        .missing.join(", ")
    )]
    PartialProvenance {
        /// 1-based line of the row.
        line: u64,
        /// The empty ones, in [`ResultRow::PROVENANCE`]'s order.
        missing: Vec<&'static str>,
    },
    /// Reading or writing the CSV itself (I/O, invalid UTF-8).
    #[error("malformed CSV")]
    Csv(#[source] csv::Error),
}

/// The rows of a results.csv, in file order.
///
/// As the format was always read: fields are trimmed, blank lines skipped, columns found by
/// header name (other columns are ignored), a row shorter than the header has empty
/// trailing fields (so an old row without `variant` reads) and one longer than it is read
/// up to the header's length.
///
/// # Errors
/// A needed column is missing, a field does not parse, a row has part of a provenance, or
/// the bytes are not CSV.
pub fn read_rows(input: impl Read) -> Result<Vec<ResultRow>, ResultsError> {
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .flexible(true)
        .from_reader(input);
    let headers = reader.headers().map_err(ResultsError::Csv)?.clone();
    let missing: Vec<&'static str> = ResultRow::REQUIRED
        .into_iter()
        .filter(|c| !headers.iter().any(|h| h == *c))
        .collect();
    if !missing.is_empty() {
        return Err(ResultsError::MissingColumns { missing });
    }
    let mut rows = Vec::new();
    for record in reader.records() {
        let mut record = record.map_err(ResultsError::Csv)?;
        if record.iter().all(str::is_empty) {
            continue;
        }
        // serde reads a record field by header; a short one ends before the last columns.
        for _ in record.len()..headers.len() {
            record.push_field("");
        }
        let line = record.position().map_or(0, csv::Position::line);
        let fields: Fields = record
            .deserialize(Some(&headers))
            .map_err(|e| match e.kind() {
                csv::ErrorKind::Deserialize { err, .. } => ResultsError::Field {
                    line,
                    column: err
                        .field()
                        .and_then(|i| headers.get(i as usize))
                        .unwrap_or("?")
                        .to_string(),
                    reason: err.kind().to_string(),
                },
                _ => ResultsError::Csv(e),
            })?;
        let row = fields
            .into_row()
            .map_err(|missing| ResultsError::PartialProvenance { line, missing })?;
        rows.push(row);
    }
    Ok(rows)
}

/// Whether [`write_rows`] writes the provenance columns for `rows`: when one of them has a
/// provenance.
pub fn has_provenance(rows: &[ResultRow]) -> bool {
    rows.iter().any(|r| r.provenance.is_some())
}

/// Writes `rows` with the header [`ResultRow::COLUMNS`] (also when there are none), followed
/// by [`ResultRow::PROVENANCE`] when [`has_provenance`].
///
/// # Errors
/// Writing to `out` fails.
pub fn write_rows(out: impl Write, rows: &[ResultRow]) -> Result<(), ResultsError> {
    let width = if has_provenance(rows) {
        ResultRow::COLUMNS.len() + ResultRow::PROVENANCE.len()
    } else {
        ResultRow::COLUMNS.len()
    };
    // Records are written field by field rather than through serde, whose rows could not
    // leave out the provenance columns of a table that has none.
    let mut writer = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(out);
    let header = ResultRow::COLUMNS.into_iter().chain(ResultRow::PROVENANCE);
    writer
        .write_record(header.take(width))
        .map_err(ResultsError::Csv)?;
    for row in rows {
        writer
            .write_record(&row.fields()[..width])
            .map_err(ResultsError::Csv)?;
    }
    writer
        .flush()
        .map_err(|e| ResultsError::Csv(csv::Error::from(e)))
}

/// [`write_rows`] into memory.
pub fn to_bytes(rows: &[ResultRow]) -> Vec<u8> {
    let mut bytes = Vec::new();
    write_rows(&mut bytes, rows).expect("writing into memory cannot fail");
    bytes
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(task: &str, gamma: Option<f64>, score: f64, variant: &str) -> ResultRow {
        ResultRow {
            task: task.into(),
            algo: if gamma.is_some() { "tqc" } else { "eg-tqc" }.into(),
            gamma,
            seed: 3,
            step: 20_000,
            score,
            variant: Some(variant.into()),
            provenance: None,
        }
    }

    fn provenance(kernels: &str) -> Provenance {
        Provenance {
            cpu: "AMD EPYC 9R14, 96-Core".into(),
            kernels: kernels.into(),
            threads: 1,
            commit: "a9caf74d0e1f-dirty".into(),
            run_file_hash: "85944171f73967e8".into(),
        }
    }

    #[test]
    fn the_bytes_are_those_of_the_committed_files() {
        let rows = [
            row("dmc:walker-run", None, 29.541064547589848, "eg-tqc"),
            row("pendulum", Some(0.98), 1000.0, "tqc-0.98"),
            row("a,b", Some(0.5), -1e-7, "say \"hi\""),
        ];
        assert_eq!(
            String::from_utf8(to_bytes(&rows)).unwrap(),
            "task,algo,gamma,seed,step,score,variant\n\
             dmc:walker-run,eg-tqc,,3,20000,29.541064547589848,eg-tqc\n\
             pendulum,tqc,0.98,3,20000,1000,tqc-0.98\n\
             \"a,b\",tqc,0.5,3,20000,-0.0000001,\"say \"\"hi\"\"\"\n"
        );
        assert_eq!(read_rows(&to_bytes(&rows)[..]).unwrap(), rows);
        assert_eq!(to_bytes(&[]), b"task,algo,gamma,seed,step,score,variant\n");
    }

    #[test]
    fn provenance_columns_are_written_only_for_tables_that_have_one() {
        let old = row("pendulum", None, -150.5, "eg-tqc");
        let new = ResultRow {
            provenance: Some(provenance("x86-64-v3 (AVX2, FMA)")),
            ..row("pendulum", Some(0.98), -120.25, "tqc-0.98")
        };
        let rows = [old.clone(), new.clone()];
        let text = String::from_utf8(to_bytes(&rows)).unwrap();
        assert_eq!(
            text,
            "task,algo,gamma,seed,step,score,variant,cpu,kernels,threads,commit,run_file_hash\n\
             pendulum,eg-tqc,,3,20000,-150.5,eg-tqc,,,,,\n\
             pendulum,tqc,0.98,3,20000,-120.25,tqc-0.98,\"AMD EPYC 9R14, 96-Core\",\
             \"x86-64-v3 (AVX2, FMA)\",1,a9caf74d0e1f-dirty,85944171f73967e8\n"
        );
        assert_eq!(read_rows(text.as_bytes()).unwrap(), rows);
        assert!(has_provenance(&rows) && !has_provenance(std::slice::from_ref(&old)));
        assert_eq!(
            to_bytes(&[old]),
            b"task,algo,gamma,seed,step,score,variant\npendulum,eg-tqc,,3,20000,-150.5,eg-tqc\n"
        );
        // A score reads back bit for bit (what `egtqc sweep --rerun` compares).
        let exact = ResultRow {
            score: 0.1 + 0.2,
            ..new
        };
        let back = read_rows(&to_bytes(std::slice::from_ref(&exact))[..]).unwrap();
        assert_eq!(back[0].score.to_bits(), exact.score.to_bits());
    }

    #[test]
    fn half_a_provenance_is_refused() {
        let text =
            "task,algo,gamma,seed,step,score,variant,cpu,kernels,threads,commit,run_file_hash\n\
                    pendulum,eg-tqc,,0,200,-1,eg-tqc,AMD EPYC,x86-64-v4 (AVX-512),,,abc\n";
        let e = read_rows(text.as_bytes()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "line 2: no threads, commit (the provenance columns cpu, kernels, threads, commit \
             and run_file_hash are filled together or left empty together)"
        );
        let e = read_rows("task,algo,gamma,seed,step,score,threads\nx,tqc,,0,1,1,two\n".as_bytes())
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "line 2, column threads: invalid digit found in string"
        );
    }

    #[test]
    fn quoted_trimmed_short_and_blank_rows_read() {
        let text = "step, score ,task,algo,gamma,seed,extra,variant\n\
                    \n\
                    1000, 0.5 ,\"fetch:reach, shifted\",tqc, 0.99 ,2,x,\" v \",longer\n\
                    \x20\x20\n\
                    2000,0.75,\"say \"\"hi\"\"\",eg-tqc,,0\n";
        let rows = read_rows(text.as_bytes()).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].task, "fetch:reach, shifted");
        assert_eq!(
            (rows[0].gamma, rows[0].seed, rows[0].step, rows[0].score),
            (Some(0.99), 2, 1000, 0.5)
        );
        assert_eq!(rows[0].variant.as_deref(), Some("v"));
        assert_eq!(rows[1].task, "say \"hi\"");
        assert_eq!((rows[1].gamma, rows[1].variant.as_deref()), (None, None));
    }

    #[test]
    fn missing_columns_and_bad_fields_are_named() {
        let e = read_rows("task,seed,score\nx,0,1\n".as_bytes()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "no column algo, gamma, step (a results.csv has the columns task, algo, gamma, \
             seed, step, score and optionally variant, cpu, kernels, threads, commit, \
             run_file_hash)"
        );
        assert!(matches!(
            read_rows(&b""[..]),
            Err(ResultsError::MissingColumns { .. })
        ));
        let e = read_rows(
            "task,algo,gamma,seed,step,score\nx,tqc,,0,1000,1\nx,tqc,,zero,2000,1\n".as_bytes(),
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "line 3, column seed: invalid digit found in string"
        );
    }
}
