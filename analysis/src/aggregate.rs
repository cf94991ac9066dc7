//! What `egtqc report` computes, without I/O: runs' raw evaluations in, report.md's tables,
//! the `--json` object, the rows of results.csv and the figures out.
//!
//! It sits next to [`crate::stats`] (the statistics themselves) so that the rules that turn
//! evaluations into a run's score — which evaluation of a repeated step counts, how a run
//! outside a sweep is named, when two inputs are the same run — live with the definitions
//! they feed and are tested without files; the CLI only finds and reads the inputs and writes
//! what [`Report`] returns.
//!
//! A run's final score is the mean of its last K evaluations, each normalised per task
//! ([`Normalisation`]); the mean of the last few rather than the last alone smooths the
//! evaluation noise of a single checkpoint while staying at the end of training.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use egtqc_core::metrics::Record;
use egtqc_core::trainer::Provenance;
use serde::Serialize;
use thiserror::Error;

use crate::plot::{Figure, Mark, Series, XyPanel, YAxis};
use crate::results::ResultRow;
use crate::stats::{self, Analysis, Bootstrap, Normalisation, RunResult, Settings, StatsError};

/// Most bootstrap replicates per point of the IQM-vs-steps curves (fewer than the aggregates'
/// `reps`: one interval per evaluation step adds up).
const CURVE_REPS: usize = 1000;

/// Why the runs cannot be aggregated.
#[derive(Debug, Error)]
pub enum AggregateError {
    /// One run name (task, variant, seed) given twice with different evaluations.
    #[error(
        "{task} / {variant} / seed {seed} is given twice with different evaluations \
         ({first} and {second}); pass one of them"
    )]
    Conflict {
        /// Task.
        task: String,
        /// Variant.
        variant: String,
        /// Seed.
        seed: u64,
        /// Evaluations of the first.
        first: usize,
        /// Evaluations of the second.
        second: usize,
    },
    /// The statistics (no finite run, settings out of range).
    #[error(transparent)]
    Stats(#[from] StatsError),
}

/// One run's raw evaluations, as loaded from a run folder or a results.csv.
#[derive(Clone, Debug, PartialEq)]
pub struct RawRun {
    /// Task registry name.
    pub task: String,
    /// Variant name (the sweep's, or [`default_variant`]).
    pub variant: String,
    /// `eg-tqc` or `tqc` (or another learner's name).
    pub algo: String,
    /// The fixed discount of a TQC run.
    pub gamma: Option<f64>,
    /// Run seed.
    pub seed: u64,
    /// (step, raw score), by step, one per step.
    pub evals: Vec<(u64, f64)>,
    /// Evaluations record a success rate (the run is a goal task's).
    pub success: bool,
    /// Where the run was trained (its summary's, or its results.csv rows'); `None` for runs
    /// recorded before it was.
    pub provenance: Option<Provenance>,
}

impl RawRun {
    /// `task/variant/seedN`, as report.md lists a run it leaves out.
    pub fn name(&self) -> String {
        format!("{}/{}/seed{}", self.task, self.variant, self.seed)
    }

    /// The task's normalisation rule.
    pub fn normalisation(&self) -> Normalisation {
        Normalisation::for_task(&self.task, self.success)
    }

    /// Normalised results with the final score over the last `k` evaluations.
    pub fn result(&self, k: usize) -> RunResult {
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

/// The variant name of a run outside a sweep: `tqc-<γ>` for TQC (runs with different fixed
/// discounts are different variants), else the algorithm's name.
pub fn default_variant(algo: &str, gamma: Option<f64>) -> String {
    match (algo, gamma) {
        ("tqc", Some(g)) => format!("tqc-{g}"),
        (a, _) => a.to_string(),
    }
}

/// A run's (step, raw score) evaluations from its metrics records, by step, and whether they
/// record a success rate (then the score is the success rate, else the mean return). A
/// resumed run may repeat steps; the last record of a step wins, as it is the one the resumed
/// run went on from.
pub fn evaluations(records: impl IntoIterator<Item = Record>) -> (Vec<(u64, f64)>, bool) {
    let mut evals: BTreeMap<u64, f64> = BTreeMap::new();
    let mut success = false;
    for r in records {
        if let Record::Eval(e) = r {
            success |= e.success_rate.is_some();
            evals.insert(e.step, e.success_rate.unwrap_or(e.mean_return));
        }
    }
    (evals.into_iter().collect(), success)
}

/// The runs of a results.csv's rows, sorted by (task, variant, seed). A row without a variant
/// gets [`default_variant`]; a run's algorithm, γ and provenance are its first row's; of rows
/// repeating a step the first counts.
pub fn runs_from_rows(rows: impl IntoIterator<Item = ResultRow>) -> Vec<RawRun> {
    let mut runs: BTreeMap<(String, String, u64), RawRun> = BTreeMap::new();
    for row in rows {
        let variant = match row.variant {
            Some(v) if !v.is_empty() => v,
            _ => default_variant(&row.algo, row.gamma),
        };
        let run = runs
            .entry((row.task.clone(), variant.clone(), row.seed))
            .or_insert_with(|| RawRun {
                task: row.task,
                variant,
                algo: row.algo,
                gamma: row.gamma,
                seed: row.seed,
                evals: Vec::new(),
                success: false,
                provenance: row.provenance,
            });
        run.evals.push((row.step, row.score));
    }
    let mut runs: Vec<RawRun> = runs.into_values().collect();
    for r in &mut runs {
        r.evals.sort_by_key(|e| e.0);
        r.evals.dedup_by_key(|e| e.0);
    }
    runs
}

/// The rows of results.csv for `runs`: every evaluation, in order, with the variant named, so
/// that [`runs_from_rows`] gives the runs back.
pub fn rows_of(runs: &[RawRun]) -> Vec<ResultRow> {
    runs.iter()
        .flat_map(|r| {
            r.evals.iter().map(|&(step, score)| ResultRow {
                task: r.task.clone(),
                algo: r.algo.clone(),
                gamma: r.gamma,
                seed: r.seed,
                step,
                score,
                variant: Some(r.variant.clone()),
                provenance: r.provenance.clone(),
            })
        })
        .collect()
}

/// `runs` sorted by (task, variant, seed), each once: a run given twice with the same
/// evaluations (in a results.csv and as its folder, when new runs are merged into a committed
/// CSV) counts once, not as two seeds, with the first provenance either of them records; two
/// different runs under one name are an error rather than a silent pick.
///
/// # Errors
/// [`AggregateError::Conflict`].
pub fn merge_duplicates(mut runs: Vec<RawRun>) -> Result<Vec<RawRun>, AggregateError> {
    runs.sort_by(|a, b| (&a.task, &a.variant, a.seed).cmp(&(&b.task, &b.variant, b.seed)));
    let mut out: Vec<RawRun> = Vec::with_capacity(runs.len());
    for run in runs {
        if let Some(last) = out.last_mut() {
            if (&last.task, &last.variant, last.seed) == (&run.task, &run.variant, run.seed) {
                if last.evals != run.evals {
                    return Err(AggregateError::Conflict {
                        first: last.evals.len(),
                        second: run.evals.len(),
                        task: run.task,
                        variant: run.variant,
                        seed: run.seed,
                    });
                }
                if last.provenance.is_none() {
                    last.provenance = run.provenance;
                }
                continue;
            }
        }
        out.push(run);
    }
    Ok(out)
}

/// The runs of one CPU class: the micro-kernel class and CPU model that trained them.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CpuClass {
    /// [`Provenance::kernels`].
    pub kernels: String,
    /// [`Provenance::cpu`].
    pub cpu: String,
    /// Runs of the report from it.
    pub runs: usize,
}

/// The report's settings, as `--json` echoes them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ReportSettings {
    /// A run's final score is the mean of its last `last` evaluations.
    pub last: usize,
    /// Bootstrap replicates of each confidence interval.
    pub reps: usize,
    /// Seed of the bootstrap.
    pub seed: u64,
    /// Coverage of the confidence intervals.
    pub confidence: f64,
}

/// A run the report leaves out, and why (report.md's last section).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LeftOut {
    /// The run's folder or name.
    pub run: String,
    /// Why.
    pub why: String,
}

/// Everything `egtqc report` writes, computed.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// Settings.
    pub settings: ReportSettings,
    /// The runs used (finite score), sorted by (task, variant, seed).
    pub runs: Vec<RawRun>,
    /// Their normalised results, one per run of [`Report::runs`].
    pub results: Vec<RunResult>,
    /// The statistics.
    pub analysis: Analysis,
    /// Runs left out: those the caller could not use, then those without a finite score.
    pub left_out: Vec<LeftOut>,
}

impl Report {
    /// Merges duplicates ([`merge_duplicates`]), scores every run, leaves out those without a
    /// finite score and analyses the rest.
    ///
    /// # Errors
    /// Conflicting duplicates, no run with a finite score, or settings out of range.
    pub fn new(
        runs: Vec<RawRun>,
        mut left_out: Vec<LeftOut>,
        settings: ReportSettings,
    ) -> Result<Self, AggregateError> {
        let mut results = Vec::new();
        let mut used = Vec::new();
        for run in merge_duplicates(runs)? {
            let r = run.result(settings.last);
            if r.score.is_finite() {
                results.push(r);
                used.push(run);
            } else {
                left_out.push(LeftOut {
                    run: run.name(),
                    why: "no finite evaluation".into(),
                });
            }
        }
        let stats_settings = Settings {
            bootstrap: Bootstrap {
                reps: settings.reps,
                confidence: settings.confidence,
                seed: settings.seed,
            },
            taus: taus(&results),
            curve_reps: CURVE_REPS,
        };
        let analysis = stats::analyse(&results, &stats_settings)?;
        Ok(Self {
            settings,
            runs: used,
            results,
            analysis,
            left_out,
        })
    }

    /// results.csv's rows: every evaluation of the runs used.
    pub fn rows(&self) -> Vec<ResultRow> {
        rows_of(&self.runs)
    }

    /// The CPU classes of the runs used, by (kernels, CPU model), with their run counts, and
    /// how many runs record none.
    pub fn cpu_classes(&self) -> (Vec<CpuClass>, usize) {
        let mut classes: BTreeMap<(&str, &str), usize> = BTreeMap::new();
        let mut unrecorded = 0;
        for run in &self.runs {
            match &run.provenance {
                Some(p) => *classes.entry((&p.kernels, &p.cpu)).or_default() += 1,
                None => unrecorded += 1,
            }
        }
        let classes = classes
            .into_iter()
            .map(|((kernels, cpu), runs)| CpuClass {
                kernels: kernels.into(),
                cpu: cpu.into(),
                runs,
            })
            .collect();
        (classes, unrecorded)
    }

    /// When the runs record more than one kernel class or CPU model: which class trained how
    /// many runs, and that such runs are not bit-comparable while the statistics pool them
    /// (report.md says it; the CLI warns). `None` for one class, or none recorded: a report of
    /// older runs reads as before.
    pub fn mixed_cpu_classes(&self) -> Option<String> {
        let (classes, unrecorded) = self.cpu_classes();
        if classes.len() < 2 {
            return None;
        }
        let runs = |n: usize| {
            if n == 1 {
                "1 run".to_string()
            } else {
                format!("{n} runs")
            }
        };
        let listed: Vec<String> = classes
            .iter()
            .map(|c| format!("{} on {} ({})", runs(c.runs), c.kernels, c.cpu))
            .collect();
        let unrecorded = match unrecorded {
            0 => String::new(),
            n => format!("; {} without a record of their CPU", runs(n)),
        };
        Some(format!(
            "the runs come from {} CPU classes: {}{unrecorded}. Runs of different classes are \
             not bit-comparable (another kernel class sums in another order, another CPU model \
             may block the products differently), so each repeats only on its own; the \
             statistics still pool them.",
            classes.len(),
            listed.join(", "),
        ))
    }

    /// The `--json` object.
    ///
    /// # Errors
    /// serde_json's (none for these types).
    pub fn to_json(&self) -> serde_json::Result<String> {
        let a = &self.analysis;
        serde_json::to_string(&JsonReport {
            settings: self.settings,
            runs: self
                .runs
                .iter()
                .zip(&self.results)
                .map(|(raw, r)| JsonRun {
                    task: &r.task,
                    variant: &r.variant,
                    algo: &r.algo,
                    seed: r.seed,
                    score: r.score,
                    normalisation: raw.normalisation(),
                })
                .collect(),
            aggregates: &a.aggregates,
            probability_of_improvement: &a.improvements,
            taus: &a.taus,
            profiles: &a.profiles,
            curves: &a.curves,
            per_task: &a.per_task,
            left_out: &self.left_out,
        })
    }

    /// The aggregate and improvement tables (markdown), which the CLI also prints.
    pub fn tables(&self) -> String {
        let a = &self.analysis;
        let mut md = String::from(
            "| variant | IQM | median | mean | optimality gap |\n|---|---|---|---|---|\n",
        );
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
    pub fn markdown(&self) -> String {
        let (a, s) = (&self.analysis, &self.settings);
        let mut md = String::from("# EG-TQC vs TQC: aggregate results\n\n");
        let _ = writeln!(
            md,
            "{} run(s) of {} variant(s) on {} task(s). A run's score is the mean of its last {} \
             evaluations, normalised per task; intervals are {:.0} % percentile intervals of a \
             stratified bootstrap ({} replicates, seed {}), after Agarwal et al. (NeurIPS 2021) \
             and rliable.\n",
            self.runs.len(),
            a.variants.len(),
            a.tasks.len(),
            s.last,
            100.0 * s.confidence,
            s.reps,
            s.seed
        );
        if let Some(mixed) = self.mixed_cpu_classes() {
            let _ = writeln!(md, "**Mixed CPU classes:** {mixed}\n");
        }
        md += "## Aggregates over all tasks\n\n";
        md += &self.tables();
        md += "\n## Per task (normalised score, mean ± std over seeds)\n\n| task | normalisation | variant | runs | score |\n|---|---|---|---|---|\n";
        for t in &a.per_task {
            let norm = self
                .runs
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
        if !self.left_out.is_empty() {
            md += "\n## Left out\n\n";
            for l in &self.left_out {
                let _ = writeln!(md, "- {}: {}", l.run, l.why);
            }
        }
        md
    }

    /// The figures with their file stems: `aggregates` (IQM, median and optimality gap with
    /// their intervals), `profiles` (performance profiles) and `iqm_curves` (IQM vs steps).
    pub fn figures(&self) -> [(Figure, &'static str); 3] {
        let a = &self.analysis;
        let aggregates = Figure {
            title: "Aggregate scores with 95 % stratified-bootstrap intervals".into(),
            panels: vec![
                interval_panel(a, "iqm", "IQM"),
                interval_panel(a, "median", "median"),
                interval_panel(a, "optimality_gap", "optimality gap"),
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
                y_axis: YAxis::Rate,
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
                y_axis: YAxis::Values,
            }],
        };
        [
            (aggregates, "aggregates"),
            (profiles, "profiles"),
            (curves, "iqm_curves"),
        ]
    }
}

/// The `--json` object.
#[derive(Serialize)]
struct JsonReport<'a> {
    settings: ReportSettings,
    runs: Vec<JsonRun<'a>>,
    aggregates: &'a [stats::Aggregate],
    probability_of_improvement: &'a [stats::Improvement],
    taus: &'a [f64],
    profiles: &'a [stats::Profile],
    curves: &'a [stats::Curve],
    per_task: &'a [stats::TaskSummary],
    left_out: &'a [LeftOut],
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

/// Thresholds from min(0, lowest score) to max(1, highest score), 101 of them: the profiles
/// span every score, and at least [0, 1].
fn taus(results: &[RunResult]) -> Vec<f64> {
    let scores = results.iter().map(|r| r.score).filter(|s| s.is_finite());
    let lo = scores.clone().fold(0.0, f64::min);
    let hi = scores.fold(1.0, f64::max);
    (0..=100)
        .map(|i| lo + (hi - lo) * f64::from(i) / 100.0)
        .collect()
}

fn ci(i: &stats::Interval) -> String {
    format!("{:.3} [{:.3}, {:.3}]", i.estimate, i.ci_low, i.ci_high)
}

/// One panel of the aggregates figure: each variant's `metric` as a point with its interval,
/// one row per variant, named on the axis.
fn interval_panel(a: &Analysis, metric: &str, title: &str) -> XyPanel {
    XyPanel {
        title: title.into(),
        xlabel: "normalised score".into(),
        ylabel: "variant".into(),
        y_axis: YAxis::Categories(a.variants.clone()),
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
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(seed: u64, score: f64) -> RawRun {
        RawRun {
            task: "dmc:walker-walk".into(),
            variant: "eg-tqc".into(),
            algo: "eg-tqc".into(),
            gamma: None,
            seed,
            evals: vec![(10_000, 30.5), (20_000, score)],
            success: false,
            provenance: None,
        }
    }

    #[test]
    fn a_run_given_twice_counts_once_and_conflicting_twins_are_refused() {
        let merged = merge_duplicates(vec![run(1, 40.0), run(0, 27.5), run(0, 27.5)]).unwrap();
        assert_eq!(merged, [run(0, 27.5), run(1, 40.0)]);
        let e = merge_duplicates(vec![run(0, 27.5), run(0, 28.0)]).unwrap_err();
        assert!(e.to_string().contains("seed 0 is given twice"), "{e}");
    }

    fn provenance(kernels: &str, cpu: &str) -> Provenance {
        Provenance {
            cpu: cpu.into(),
            kernels: kernels.into(),
            threads: 1,
            commit: "a9caf74d0e1f".into(),
            run_file_hash: "85944171f73967e8".into(),
        }
    }

    #[test]
    fn a_twin_with_a_provenance_lends_it_to_one_without() {
        let recorded = RawRun {
            provenance: Some(provenance("x86-64-v3 (AVX2, FMA)", "AMD EPYC")),
            ..run(0, 27.5)
        };
        let merged = merge_duplicates(vec![run(0, 27.5), recorded.clone()]).unwrap();
        assert_eq!(merged, [recorded]);
    }

    #[test]
    fn mixed_cpu_classes_are_named_with_their_runs() {
        let settings = ReportSettings {
            last: 1,
            reps: 10,
            seed: 0,
            confidence: 0.95,
        };
        let v3 = Some(provenance("x86-64-v3 (AVX2, FMA)", "AMD EPYC"));
        let v4 = Some(provenance("x86-64-v4 (AVX-512)", "Intel Xeon"));
        let with = |seed, provenance: &Option<Provenance>| RawRun {
            provenance: provenance.clone(),
            ..run(seed, 30.0 + seed as f64)
        };
        let one_class = vec![with(0, &v3), with(1, &v3), with(2, &None)];
        let report = Report::new(one_class, Vec::new(), settings).unwrap();
        assert_eq!(report.mixed_cpu_classes(), None);
        assert!(!report.markdown().contains("Mixed CPU classes"));

        let mixed = vec![with(0, &v3), with(1, &v4), with(2, &v3), with(3, &None)];
        let report = Report::new(mixed, Vec::new(), settings).unwrap();
        let (classes, unrecorded) = report.cpu_classes();
        assert_eq!(
            (
                classes.iter().map(|c| c.runs).collect::<Vec<_>>(),
                unrecorded
            ),
            (vec![2, 1], 1)
        );
        let line = report.mixed_cpu_classes().unwrap();
        assert!(
            line.starts_with(
                "the runs come from 2 CPU classes: 2 runs on x86-64-v3 (AVX2, FMA) (AMD EPYC), \
                 1 run on x86-64-v4 (AVX-512) (Intel Xeon); 1 run without a record of their CPU. \
                 Runs of different classes are not bit-comparable"
            ),
            "{line}"
        );
        assert!(report
            .markdown()
            .contains(&format!("**Mixed CPU classes:** {line}\n")));
    }

    #[test]
    fn the_final_score_averages_the_last_evaluations() {
        let run = RawRun {
            task: "dmc:a".into(),
            evals: vec![(1, 100.0), (2, 200.0), (3, 400.0), (4, 600.0)],
            ..run(0, 0.0)
        };
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(run.result(3).score, 0.4));
        assert!(close(run.result(1).score, 0.6));
        assert!(close(run.result(10).score, 0.325));
        assert_eq!(default_variant("tqc", Some(0.99)), "tqc-0.99");
        assert_eq!(default_variant("eg-tqc", None), "eg-tqc");
    }

    #[test]
    fn rows_group_into_runs_and_back() {
        let row = |variant: Option<&str>, gamma, step, score| ResultRow {
            task: "pendulum".into(),
            algo: "tqc".into(),
            gamma,
            seed: 1,
            step,
            score,
            variant: variant.map(str::to_string),
            provenance: None,
        };
        let runs = runs_from_rows([
            row(None, Some(0.98), 2000, -300.0),
            row(None, Some(0.98), 1000, -900.0),
            // A repeated step: the first row counts.
            row(None, Some(0.98), 1000, -800.0),
            row(Some("tqc-tuned"), Some(0.97), 1000, -700.0),
        ]);
        assert_eq!(runs.len(), 2);
        assert_eq!(
            (runs[0].variant.as_str(), &runs[0].evals[..]),
            ("tqc-0.98", &[(1000, -900.0), (2000, -300.0)][..])
        );
        assert_eq!(runs[1].variant, "tqc-tuned");
        assert_eq!(runs_from_rows(rows_of(&runs)), runs);
    }

    #[test]
    fn the_last_record_of_a_repeated_step_wins() {
        let eval = |step, mean_return, success_rate| {
            Record::Eval(egtqc_core::metrics::EvalRecord {
                step,
                mean_return,
                success_rate,
                ..Default::default()
            })
        };
        let (evals, success) =
            evaluations([eval(2, 5.0, None), eval(1, 1.0, None), eval(2, 7.0, None)]);
        assert_eq!((evals, success), (vec![(1, 1.0), (2, 7.0)], false));
        let (evals, success) = evaluations([eval(1, -10.0, Some(0.5))]);
        assert_eq!((evals, success), (vec![(1, 0.5)], true));
    }
}
