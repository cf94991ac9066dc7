//! `results.csv`: one row per evaluation of a run, the file `egtqc report` reads (a study's
//! committed results, `docs/study/results.csv`) and writes (`<out>/results.csv`, so a report
//! can be redone from it).
//!
//! Reader and writer share [`ResultRow`], so the two cannot drift apart, and both go through
//! the `csv` crate: quoted fields (a task name with a comma) read back as written, and a
//! header without a needed column is an error naming it rather than rows of empty fields.
//!
//! The written bytes are those of the hand-rolled writer this replaced, so committed files
//! regenerate unchanged: numbers in Rust's `Display` form (shortest round-trip, `1000` not
//! `1000.0`), an empty `gamma` for EG-TQC, `\n` line ends, fields quoted only when they hold
//! a comma, a quote or a line break.

use std::io::{Read, Write};

use serde::{Deserialize, Serialize, Serializer};
use thiserror::Error;

/// One evaluation of one run: a row of `results.csv`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResultRow {
    /// Task registry name.
    pub task: String,
    /// `eg-tqc` or `tqc` (or another learner's name).
    pub algo: String,
    /// The fixed discount of a TQC run; empty for EG-TQC (γ_H is learned).
    #[serde(serialize_with = "display_opt")]
    pub gamma: Option<f64>,
    /// Run seed.
    pub seed: u64,
    /// Environment step of the evaluation.
    pub step: u64,
    /// Raw evaluation score: the success rate for goal tasks, else the mean return.
    #[serde(serialize_with = "display")]
    pub score: f64,
    /// The variant's name in its sweep. Optional when reading (older files lack the column,
    /// and an empty field means the same): the reader of runs names it from `algo` and
    /// `gamma` then; always written.
    #[serde(default)]
    pub variant: Option<String>,
}

impl ResultRow {
    /// The header, in the order of the fields (a test checks it against serde's).
    pub const COLUMNS: [&'static str; 7] =
        ["task", "algo", "gamma", "seed", "step", "score", "variant"];

    /// The columns a file must have; `variant` may be absent.
    pub const REQUIRED: [&'static str; 6] = ["task", "algo", "gamma", "seed", "step", "score"];
}

/// Why a results.csv could not be read or written. The caller names the file.
#[derive(Debug, Error)]
pub enum ResultsError {
    /// The header lacks columns the rows need.
    #[error(
        "no column {} (a results.csv has the columns task, algo, gamma, seed, step, score and \
         optionally variant)",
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
    /// Reading or writing the CSV itself (I/O, invalid UTF-8).
    #[error("malformed CSV")]
    Csv(#[source] csv::Error),
}

/// Serialises a number as `Display` writes it (the `csv` crate's own float format, ryu's,
/// writes `1000.0` where the committed files have `1000`).
fn display<S: Serializer>(value: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(value)
}

/// [`display`] of a present value; an absent one is an empty field.
fn display_opt<S: Serializer>(value: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
    match value {
        Some(v) => s.collect_str(v),
        None => s.serialize_none(),
    }
}

/// The rows of a results.csv, in file order.
///
/// As the format was always read: fields are trimmed, blank lines skipped, columns found by
/// header name (other columns are ignored), a row shorter than the header has empty
/// trailing fields (so an old row without `variant` reads) and one longer than it is read
/// up to the header's length.
///
/// # Errors
/// A needed column is missing, a field does not parse, or the bytes are not CSV.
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
        let row = record.deserialize(Some(&headers)).map_err(|e| {
            let line = record.position().map_or(0, csv::Position::line);
            match e.kind() {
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
            }
        })?;
        rows.push(row);
    }
    Ok(rows)
}

/// Writes `rows` with the header [`ResultRow::COLUMNS`] (also when there are none).
///
/// # Errors
/// Writing to `out` fails.
pub fn write_rows(out: impl Write, rows: &[ResultRow]) -> Result<(), ResultsError> {
    // The header is written by hand so that an empty table still has one; serde would write
    // it only with the first row.
    let mut writer = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(out);
    writer
        .write_record(ResultRow::COLUMNS)
        .map_err(ResultsError::Csv)?;
    for row in rows {
        writer.serialize(row).map_err(ResultsError::Csv)?;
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
    fn the_header_is_serdes_field_order() {
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(row("t", None, 1.0, "v")).unwrap();
        let bytes = w.into_inner().unwrap();
        let header = String::from_utf8(bytes).unwrap();
        assert_eq!(
            header.lines().next(),
            Some(ResultRow::COLUMNS.join(",").as_str())
        );
        assert!(ResultRow::COLUMNS.starts_with(&ResultRow::REQUIRED));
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
             seed, step, score and optionally variant)"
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
