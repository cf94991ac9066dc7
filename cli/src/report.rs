//! `egtqc report`: aggregate statistics of finished runs (the methods of Agarwal et al.,
//! NeurIPS 2021, as in rliable; definitions in [`egtqc_analysis::stats`]).
//!
//! Inputs are sweep folders, run folders (or any folder holding run folders), and
//! `results.csv` files with the columns `task, algo, gamma, seed, step, score` and an optional
//! `variant` (default: `eg-tqc`, or `tqc-<gamma>` for tqc). `score` is the raw evaluation
//! score: the success rate for goal tasks, else the mean return.
//!
//! A run's final score is the mean of its last K (`--last`, default 3) evaluations, each
//! normalised per task: DMC (`dmc:*`) return ÷ 1000, goal tasks (`fetch:*`, or any task whose
//! evaluations record a success rate) the success rate, pendulum (return + 1500) ÷ 1500
//! clipped to [0, 1], other tasks the raw score. The mean of the last three evaluations rather
//! than the last alone smooths the evaluation noise of a single checkpoint while staying at
//! the end of training. Runs without a final `summary.json` (unfinished) are left out and
//! listed.
//!
//! Written into `--out` (default: `<sweep>/report` for one sweep folder, else `report/`):
//! `report.md` (tables), `results.csv` (every evaluation of the runs used, so the report can
//! be redone from it), and figures as SVG and PNG: `aggregates` (IQM, median, mean and
//! optimality gap with their intervals), `profiles` (performance profiles) and `iqm_curves`
//! (IQM vs environment steps).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use egtqc_analysis::plot::{Figure, Mark, Series, XyPanel};
use egtqc_analysis::stats::{self, Analysis, Bootstrap, Normalisation, RunResult, Settings};
use egtqc_analysis::study::{GRID_FILE, RUN_FILE};
use egtqc_core::discount::DiscountConfig;
use egtqc_core::metrics::{read_records, Record};
use egtqc_core::run_config::RunConfig;
use serde::Serialize;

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

/// One run's raw evaluations, as loaded.
#[derive(Clone, Debug, PartialEq)]
struct RawRun {
    task: String,
    variant: String,
    algo: String,
    gamma: Option<f64>,
    seed: u64,
    /// (step, raw score), by step, one per step.
    evals: Vec<(u64, f64)>,
    /// Evaluations record a success rate.
    success: bool,
}

impl RawRun {
    fn name(&self) -> String {
        format!("{}/{}/seed{}", self.task, self.variant, self.seed)
    }

    fn normalisation(&self) -> Normalisation {
        Normalisation::for_task(&self.task, self.success)
    }

    /// Normalised results with the final score over the last `k` evaluations.
    fn result(&self, k: usize) -> RunResult {
        let n = self.normalisation();
        let curve: Vec<(u64, f64)> = self.evals.iter().map(|&(s, v)| (s, n.apply(v))).collect();
        let tail: Vec<f64> = curve[curve.len().saturating_sub(k)..]
            .iter()
            .map(|p| p.1)
            .collect();
        RunResult {
            task: self.task.clone(),
            variant: self.variant.clone(),
            algo: self.algo.clone(),
            seed: self.seed,
            score: stats::mean(&tail),
            curve,
        }
    }
}

/// The variant name of a run outside a sweep: `eg-tqc`, or `tqc-<γ>`.
fn default_variant(algo: &str, gamma: Option<f64>) -> String {
    match (algo, gamma) {
        ("tqc", Some(g)) => format!("tqc-{g}"),
        (a, _) => a.to_string(),
    }
}

/// Runs and the runs left out (name, why).
#[derive(Default)]
struct Loaded {
    runs: Vec<RawRun>,
    left_out: Vec<(String, String)>,
}

/// Collects every run folder (one with metrics.jsonl) at or below `dir`.
fn run_folders(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) -> Result<()> {
    if dir.join("metrics.jsonl").is_file() {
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

/// A run folder's identity and evaluations; `Err` says why it is left out.
fn load_run(dir: &Path) -> Result<std::result::Result<RawRun, String>> {
    let config = RunConfig::load(&dir.join(RUN_FILE)).ok().or_else(|| {
        egtqc_core::checkpoint::load_meta(&dir.join("checkpoint"))
            .ok()
            .map(|m| m.config)
    });
    let summary: Option<serde_json::Value> = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok());
    let Some(summary) = summary else {
        return Ok(Err("not finished (no summary.json)".into()));
    };
    let steps = summary["steps"].as_u64().unwrap_or(0);
    let (task, algo, seed, gamma) = match &config {
        Some(c) if c.train.steps > steps => {
            return Ok(Err(format!(
                "not finished ({steps} of {} steps)",
                c.train.steps
            )))
        }
        Some(c) => {
            let gamma = match c.learner.discount {
                DiscountConfig::Fixed { gamma } => Some(gamma),
                DiscountConfig::EntropyGuided(_) => None,
            };
            (
                c.train.task.clone(),
                c.algo().name().to_string(),
                c.train.seed,
                gamma,
            )
        }
        None => (
            summary["task"].as_str().unwrap_or("?").to_string(),
            summary["algo"].as_str().unwrap_or("?").to_string(),
            summary["seed"].as_u64().unwrap_or(0),
            (summary["algo"] == "tqc")
                .then(|| summary["final_gamma"].as_f64())
                .flatten(),
        ),
    };
    let path = dir.join("metrics.jsonl");
    let (records, _) =
        read_records(&path).with_context(|| format!("reading {}", path.display()))?;
    // A resumed run may repeat steps; the last record of a step wins.
    let mut evals: BTreeMap<u64, f64> = BTreeMap::new();
    let mut success = false;
    for r in records {
        if let Record::Eval(e) = r {
            success |= e.success_rate.is_some();
            evals.insert(e.step, e.success_rate.unwrap_or(e.mean_return));
        }
    }
    let in_sweep = dir
        .ancestors()
        .nth(3)
        .is_some_and(|d| d.join(GRID_FILE).is_file());
    let variant = match dir.parent().and_then(|p| p.file_name()) {
        Some(v) if in_sweep => v.to_string_lossy().into_owned(),
        _ => default_variant(&algo, gamma),
    };
    Ok(Ok(RawRun {
        task,
        variant,
        algo,
        gamma,
        seed,
        evals: evals.into_iter().collect(),
        success,
    }))
}

/// Splits a CSV line (fields may be double-quoted, `""` inside quotes is a quote).
fn split_csv(line: &str) -> Vec<String> {
    let mut fields = vec![String::new()];
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                chars.next();
                fields.last_mut().expect("one field").push('"');
            }
            ('"', _) => quoted = !quoted,
            (',', false) => fields.push(String::new()),
            (c, _) => fields.last_mut().expect("one field").push(c),
        }
    }
    fields.iter().map(|f| f.trim().to_string()).collect()
}

/// A CSV field, quoted when it must be.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The runs of a results.csv.
fn load_csv(path: &Path) -> Result<Vec<RawRun>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header = split_csv(lines.next().unwrap_or_default());
    let col = |name: &str| header.iter().position(|h| h == name);
    let cols = ["task", "algo", "gamma", "seed", "step", "score"].map(col);
    let [Some(task), Some(algo), Some(gamma), Some(seed), Some(step), Some(score)] = cols else {
        bail!(
            "{}: needs the columns task, algo, gamma, seed, step, score (and optionally variant)",
            path.display()
        );
    };
    let variant = col("variant");
    let mut runs: BTreeMap<(String, String, u64), RawRun> = BTreeMap::new();
    for (i, line) in lines.enumerate() {
        let f = split_csv(line);
        let get = |c: usize| f.get(c).map(String::as_str).unwrap_or("");
        let at = || format!("{} line {}", path.display(), i + 2);
        let g = match get(gamma) {
            "" => None,
            s => Some(s.parse::<f64>().with_context(at)?),
        };
        let v = match variant.map(get) {
            Some(v) if !v.is_empty() => v.to_string(),
            _ => default_variant(get(algo), g),
        };
        let seed_v: u64 = get(seed).parse().with_context(at)?;
        let run = runs
            .entry((get(task).to_string(), v.clone(), seed_v))
            .or_insert_with(|| RawRun {
                task: get(task).to_string(),
                variant: v,
                algo: get(algo).to_string(),
                gamma: g,
                seed: seed_v,
                evals: Vec::new(),
                success: false,
            });
        run.evals.push((
            get(step).parse().with_context(at)?,
            get(score).parse().with_context(at)?,
        ));
    }
    let mut runs: Vec<RawRun> = runs.into_values().collect();
    for r in &mut runs {
        r.evals.sort_by_key(|e| e.0);
        r.evals.dedup_by_key(|e| e.0);
    }
    Ok(runs)
}

/// Every run of the inputs.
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
                Err(why) => loaded.left_out.push((dir.display().to_string(), why)),
            }
        }
    }
    loaded
        .runs
        .sort_by(|a, b| (&a.task, &a.variant, a.seed).cmp(&(&b.task, &b.variant, b.seed)));
    loaded.runs = merge_duplicates(std::mem::take(&mut loaded.runs))?;
    Ok(loaded)
}

/// Runs sorted by (task, variant, seed), each once: a run given twice with the same
/// evaluations (in a results.csv and as its folder, when new runs are merged into a committed
/// CSV) counts once, not as two seeds; two different runs under one name are an error rather
/// than a silent pick.
fn merge_duplicates(runs: Vec<RawRun>) -> Result<Vec<RawRun>> {
    let mut out: Vec<RawRun> = Vec::with_capacity(runs.len());
    for run in runs {
        if let Some(last) = out.last() {
            if (&last.task, &last.variant, last.seed) == (&run.task, &run.variant, run.seed) {
                if last.evals != run.evals {
                    bail!(
                        "{} / {} / seed {} is given twice with different evaluations \
                         ({} and {}); pass one of them",
                        run.task,
                        run.variant,
                        run.seed,
                        last.evals.len(),
                        run.evals.len()
                    );
                }
                continue;
            }
        }
        out.push(run);
    }
    Ok(out)
}

/// results.csv of the runs.
fn results_csv(runs: &[RawRun]) -> String {
    let mut csv = String::from("task,algo,gamma,seed,step,score,variant\n");
    for r in runs {
        let gamma = r.gamma.map(|g| g.to_string()).unwrap_or_default();
        for (step, score) in &r.evals {
            let _ = writeln!(
                csv,
                "{},{},{gamma},{},{step},{score},{}",
                csv_field(&r.task),
                csv_field(&r.algo),
                r.seed,
                csv_field(&r.variant)
            );
        }
    }
    csv
}

/// The `--json` object.
#[derive(Serialize)]
struct JsonReport<'a> {
    settings: JsonSettings,
    runs: Vec<JsonRun<'a>>,
    aggregates: &'a [stats::Aggregate],
    probability_of_improvement: &'a [stats::Improvement],
    taus: &'a [f64],
    profiles: &'a [stats::Profile],
    curves: &'a [stats::Curve],
    per_task: &'a [stats::TaskSummary],
    left_out: Vec<JsonLeftOut<'a>>,
}

#[derive(Serialize)]
struct JsonSettings {
    last: usize,
    reps: usize,
    seed: u64,
    confidence: f64,
}

#[derive(Serialize)]
struct JsonRun<'a> {
    task: &'a str,
    variant: &'a str,
    algo: &'a str,
    seed: u64,
    score: f64,
    normalisation: Normalisation,
}

#[derive(Serialize)]
struct JsonLeftOut<'a> {
    run: &'a str,
    why: &'a str,
}

/// Thresholds from min(0, lowest score) to max(1, highest score), 101 of them.
fn taus(results: &[RunResult]) -> Vec<f64> {
    let scores = results.iter().map(|r| r.score).filter(|s| s.is_finite());
    let lo = scores.clone().fold(0.0, f64::min);
    let hi = scores.fold(1.0, f64::max);
    (0..=100)
        .map(|i| lo + (hi - lo) * f64::from(i) / 100.0)
        .collect()
}

/// Runs `egtqc report`.
pub fn run(args: ReportArgs) -> Result<()> {
    if !(args.confidence > 0.0 && args.confidence < 1.0) {
        bail!("--confidence must lie in (0, 1)");
    }
    let mut loaded = load(&args.inputs)?;
    let mut results = Vec::new();
    let mut used = Vec::new();
    for run in std::mem::take(&mut loaded.runs) {
        let r = run.result(args.last);
        if r.score.is_finite() {
            results.push(r);
            used.push(run);
        } else {
            loaded
                .left_out
                .push((run.name(), "no finite evaluation".into()));
        }
    }
    let settings = Settings {
        bootstrap: Bootstrap {
            reps: args.reps,
            confidence: args.confidence,
            seed: args.seed,
        },
        taus: taus(&results),
        curve_reps: 1000,
    };
    let analysis = stats::analyse(&results, &settings)?;
    let out = match (&args.out, &args.inputs[..]) {
        (Some(o), _) => o.clone(),
        (None, [one]) if one.join(GRID_FILE).is_file() => one.join("report"),
        _ => PathBuf::from("report"),
    };
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    std::fs::write(out.join("results.csv"), results_csv(&used))?;
    let md = markdown(&args, &used, &analysis, &loaded.left_out);
    std::fs::write(out.join("report.md"), &md)?;
    write_figures(&analysis, &out)?;
    if args.json {
        let json = JsonReport {
            settings: JsonSettings {
                last: args.last,
                reps: args.reps,
                seed: args.seed,
                confidence: args.confidence,
            },
            runs: used
                .iter()
                .zip(&results)
                .map(|(raw, r)| JsonRun {
                    task: &r.task,
                    variant: &r.variant,
                    algo: &r.algo,
                    seed: r.seed,
                    score: r.score,
                    normalisation: raw.normalisation(),
                })
                .collect(),
            aggregates: &analysis.aggregates,
            probability_of_improvement: &analysis.improvements,
            taus: &analysis.taus,
            profiles: &analysis.profiles,
            curves: &analysis.curves,
            per_task: &analysis.per_task,
            left_out: loaded
                .left_out
                .iter()
                .map(|(run, why)| JsonLeftOut { run, why })
                .collect(),
        };
        println!("{}", serde_json::to_string(&json)?);
    } else {
        print!("{}", tables(&analysis));
        println!("wrote {}", out.join("report.md").display());
    }
    Ok(())
}

fn ci(i: &stats::Interval) -> String {
    format!("{:.3} [{:.3}, {:.3}]", i.estimate, i.ci_low, i.ci_high)
}

/// The aggregate and improvement tables (markdown).
fn tables(a: &Analysis) -> String {
    let mut md =
        String::from("| variant | IQM | median | mean | optimality gap |\n|---|---|---|---|---|\n");
    for v in &a.variants {
        let cell = |m: &str| {
            a.aggregates
                .iter()
                .find(|g| &g.variant == v && g.metric == m)
                .map_or_else(String::new, |g| ci(&g.interval))
        };
        let _ = writeln!(
            md,
            "| {v} | {} | {} | {} | {} |",
            cell("iqm"),
            cell("median"),
            cell("mean"),
            cell("optimality_gap")
        );
    }
    if !a.improvements.is_empty() {
        md += "\n| P(X > Y) | X | Y | tasks |\n|---|---|---|---|\n";
        for i in &a.improvements {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} |",
                ci(&i.interval),
                i.variant,
                i.over,
                i.tasks
            );
        }
    }
    md
}

/// report.md.
fn markdown(
    args: &ReportArgs,
    runs: &[RawRun],
    a: &Analysis,
    left_out: &[(String, String)],
) -> String {
    let mut md = String::from("# EG-TQC vs TQC: aggregate results\n\n");
    let _ = writeln!(
        md,
        "{} run(s) of {} variant(s) on {} task(s). A run's score is the mean of its last {} \
         evaluations, normalised per task; intervals are {:.0} % percentile intervals of a \
         stratified bootstrap ({} replicates, seed {}), after Agarwal et al. (NeurIPS 2021) \
         and rliable.\n",
        runs.len(),
        a.variants.len(),
        a.tasks.len(),
        args.last,
        100.0 * args.confidence,
        args.reps,
        args.seed
    );
    md += "## Aggregates over all tasks\n\n";
    md += &tables(a);
    md += "\n## Per task (normalised score, mean ± std over seeds)\n\n| task | normalisation | variant | runs | score |\n|---|---|---|---|---|\n";
    for t in &a.per_task {
        let norm = runs
            .iter()
            .find(|r| r.task == t.task)
            .map_or("", |r| r.normalisation().describe());
        let _ = writeln!(
            md,
            "| {} | {norm} | {} | {} | {:.3} ± {:.3} |",
            t.task, t.variant, t.runs, t.mean, t.std
        );
    }
    md += "\n## Figures\n\n![aggregates](aggregates.png)\n\n![performance profiles](profiles.png)\n\n![IQM vs steps](iqm_curves.png)\n";
    if !left_out.is_empty() {
        md += "\n## Left out\n\n";
        for (run, why) in left_out {
            let _ = writeln!(md, "- {run}: {why}");
        }
    }
    md
}

/// aggregates, profiles and iqm_curves (SVG and PNG).
fn write_figures(a: &Analysis, out: &Path) -> Result<()> {
    let interval_panel = |metric: &str, title: &str| XyPanel {
        title: title.into(),
        xlabel: "normalised score".into(),
        ylabel: "variant".into(),
        series: a
            .variants
            .iter()
            .enumerate()
            .filter_map(|(k, v)| {
                let g = a
                    .aggregates
                    .iter()
                    .find(|g| &g.variant == v && g.metric == metric)?;
                let y = -(k as f64);
                let i = g.interval;
                Some(Series {
                    label: v.clone(),
                    points: vec![(i.ci_low, y), (i.estimate, y), (i.ci_high, y)],
                    mark: Mark::LinePoints,
                })
            })
            .collect(),
        diagonal: false,
    };
    let aggregates = Figure {
        title: "Aggregate scores with 95 % stratified-bootstrap intervals".into(),
        panels: vec![
            interval_panel("iqm", "IQM"),
            interval_panel("median", "median"),
            interval_panel("optimality_gap", "optimality gap"),
        ],
    };
    let profiles = Figure {
        title: "Performance profiles".into(),
        panels: vec![XyPanel {
            title: "fraction of runs with score > τ".into(),
            xlabel: "normalised score τ".into(),
            ylabel: "fraction of runs".into(),
            series: a
                .profiles
                .iter()
                .map(|p| Series {
                    label: p.variant.clone(),
                    points: a
                        .taus
                        .iter()
                        .copied()
                        .zip(p.fractions.iter().copied())
                        .collect(),
                    mark: Mark::Line,
                })
                .collect(),
            diagonal: false,
        }],
    };
    let curves = Figure {
        title: "IQM of the normalised score over training".into(),
        panels: vec![XyPanel {
            title: "IQM over runs and tasks".into(),
            xlabel: "environment steps".into(),
            ylabel: "IQM normalised score".into(),
            series: a
                .curves
                .iter()
                .map(|c| Series {
                    label: c.variant.clone(),
                    points: c
                        .points
                        .iter()
                        .map(|p| (p.step as f64, p.interval.estimate))
                        .collect(),
                    mark: Mark::LinePoints,
                })
                .collect(),
            diagonal: false,
        }],
    };
    for (fig, stem) in [
        (aggregates, "aggregates"),
        (profiles, "profiles"),
        (curves, "iqm_curves"),
    ] {
        fig.write_svg_and_png(out, stem)
            .with_context(|| format!("drawing {stem}"))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_given_twice_counts_once_and_conflicting_twins_are_refused() {
        let run = |seed, score| RawRun {
            task: "dmc:walker-walk".into(),
            variant: "eg-tqc".into(),
            algo: "eg-tqc".into(),
            gamma: None,
            seed,
            evals: vec![(10_000, 30.5), (20_000, score)],
            success: false,
        };
        let merged = merge_duplicates(vec![run(0, 27.5), run(0, 27.5), run(1, 40.0)]).unwrap();
        assert_eq!(merged, [run(0, 27.5), run(1, 40.0)]);
        let e = merge_duplicates(vec![run(0, 27.5), run(0, 28.0)]).unwrap_err();
        assert!(e.to_string().contains("seed 0 is given twice"), "{e}");
    }

    #[test]
    fn csv_fields_round_trip() {
        assert_eq!(split_csv("a, \"b,c\" ,\"d\"\"e\""), ["a", "b,c", "d\"e"]);
        assert_eq!(csv_field("x,y"), "\"x,y\"");
        assert_eq!(split_csv(&csv_field("q\"r,s")), ["q\"r,s"]);
    }

    #[test]
    fn the_final_score_averages_the_last_evaluations() {
        let run = RawRun {
            task: "dmc:a".into(),
            variant: "eg-tqc".into(),
            algo: "eg-tqc".into(),
            gamma: None,
            seed: 0,
            evals: vec![(1, 100.0), (2, 200.0), (3, 400.0), (4, 600.0)],
            success: false,
        };
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(run.result(3).score, 0.4));
        assert!(close(run.result(1).score, 0.6));
        assert!(close(run.result(10).score, 0.325));
        assert_eq!(default_variant("tqc", Some(0.99)), "tqc-0.99");
        assert_eq!(default_variant("eg-tqc", None), "eg-tqc");
    }
}
