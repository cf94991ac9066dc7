//! `cargo xtask fuzz [--cases N] [--seed S] [FILTER]`: the decoder fuzz tests
//! (`fuzz/tests/fuzz/`, see the `egtqc_fuzz` crate) in release with N cases per target
//! (default 100 000), then a table of what each target ran, from the report lines the
//! runner appends to `target/fuzz/report.jsonl`. Failing inputs are saved, minimised, in
//! `target/fuzz/failures/`; the table is also written to `target/fuzz/report.md`.

use std::time::Instant;

use serde::Deserialize;

use crate::table;
use crate::util::{self, Error, Result};

pub fn run_cli(args: &[String]) -> Result<()> {
    let mut cases: u64 = 100_000;
    let mut seed: Option<String> = None;
    let mut filter: Option<String> = None;
    let mut it = args.iter();
    while let Some(arg) = it.next() {
        // `--name value` or `--name=value`.
        let (name, inline) = match arg.strip_prefix("--") {
            Some(flag) => match flag.split_once('=') {
                Some((n, v)) => (Some(n), Some(v.to_string())),
                None => (Some(flag), None),
            },
            None => (None, None),
        };
        let mut value = || inline.clone().or_else(|| it.next().cloned());
        match name {
            Some("cases") => cases = number("cases", value())?,
            Some("seed") => {
                seed = Some(value().ok_or_else(|| Error::usage("--seed needs a value"))?)
            }
            Some(other) => return Err(Error::usage(format!("fuzz: unknown option --{other}"))),
            None if filter.is_none() => filter = Some(arg.clone()),
            None => return Err(Error::usage(format!("fuzz: unexpected `{arg}`"))),
        }
    }
    run(cases, seed.as_deref(), filter.as_deref())
}

fn number(name: &str, v: Option<String>) -> Result<u64> {
    let v = v.ok_or_else(|| Error::usage(format!("--{name} needs a value")))?;
    v.replace('_', "")
        .parse()
        .map_err(|_| Error::usage(format!("--{name} {v} is not a whole number")))
}

fn run(cases: u64, seed: Option<&str>, filter: Option<&str>) -> Result<()> {
    let dir = util::target_dir().join("fuzz");
    util::create_dir_all(&dir)?;
    let report = dir.join("report.jsonl");
    let _ = std::fs::remove_file(&report);
    util::header(&format!("fuzz: {cases} cases per target (release)"));
    let mut c = util::cargo();
    c.args([
        "test",
        "--release",
        "-p",
        "egtqc_fuzz",
        "--test",
        "fuzz",
        "--",
    ]);
    c.args(filter);
    c.env("EGTQC_FUZZ_CASES", cases.to_string())
        .env("EGTQC_FUZZ_REPORT", &report)
        .env("EGTQC_FUZZ_OUT", dir.join("failures"));
    if let Some(s) = seed {
        c.env("EGTQC_FUZZ_SEED", s);
    }
    let start = Instant::now();
    let result = util::run(&mut c);
    let seconds = start.elapsed().as_secs_f64();
    let text = std::fs::read_to_string(&report).unwrap_or_default();
    let rows = rows(&text)?;
    let md = render(&rows, cases, seconds);
    print!("\n{md}");
    util::write(&dir.join("report.md"), &md)?;
    println!("(also in {})", util::rel(&dir.join("report.md")));
    result
}

/// One target's report line, as the fuzz runner (`egtqc_fuzz`'s `run.rs`) writes it. Every
/// field must be there: a key renamed on the runner's side fails the read instead of showing
/// as 0 in the table.
#[derive(Debug, Deserialize)]
struct Row {
    target: String,
    cases: f64,
    ok: f64,
    rejected: f64,
    failures: f64,
    #[serde(rename = "largest_alloc")]
    largest: f64,
    #[serde(rename = "peak_alloc")]
    peak: f64,
    seconds: f64,
}

fn rows(text: &str) -> Result<Vec<Row>> {
    let mut out: Vec<Row> = Vec::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let row = serde_json::from_str(line)
            .map_err(|e| Error::new(format!("fuzz report line {line:?}: {e}")))?;
        out.push(row);
    }
    out.sort_by(|a, b| a.target.cmp(&b.target));
    Ok(out)
}

fn render(rows: &[Row], cases: u64, seconds: f64) -> String {
    let kib = |b: f64| format!("{:.0}", b / 1024.0);
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                r.target.clone(),
                format!("{:.0}", r.cases),
                format!("{:.0}", r.ok),
                format!("{:.0}", r.rejected),
                format!("{:.0}", r.failures),
                kib(r.largest),
                kib(r.peak),
                format!("{:.1}", r.seconds),
                table::num(r.cases / r.seconds.max(1e-9)),
            ]
        })
        .collect();
    let total: f64 = rows.iter().map(|r| r.cases).sum();
    let failed: f64 = rows.iter().map(|r| r.failures).sum();
    let mut md = table::markdown(
        &[
            "target",
            "cases",
            "accepted",
            "rejected",
            "failed",
            "largest alloc (KiB)",
            "peak live (KiB)",
            "time (s)",
            "cases/s",
        ],
        &body,
    );
    md.push_str(&format!(
        "\n{} targets, {total:.0} cases ({cases} per target requested), {failed:.0} failed, \
         {} wall (2 test threads)\n",
        rows.len(),
        util::format_duration(seconds)
    ));
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_lines_become_a_table() {
        let text = "{\"target\":\"cdr/x\",\"cases\":10,\"ok\":4,\"rejected\":6,\"failures\":0,\
                    \"largest_alloc\":2048,\"peak_alloc\":4096,\"seconds\":0.5,\"seed\":1}\n";
        let parsed = rows(text).unwrap();
        assert_eq!(parsed.len(), 1);
        let md = render(&parsed, 10, 1.0);
        assert!(md.contains("| cdr/x "), "{md}");
        assert!(md.contains("1 targets, 10 cases"), "{md}");
        assert!(rows("not json").is_err());
        let renamed = text.replace("\"peak_alloc\"", "\"peak\"");
        let e = rows(&renamed).err().unwrap().msg;
        assert!(e.contains("missing field `peak_alloc`"), "{e}");
    }
}
