//! Aggregate statistics of RL runs after Agarwal et al., "Deep Reinforcement Learning at the
//! Edge of the Statistical Precipice" (NeurIPS 2021), with the definitions of their rliable
//! library (1.2.0), which `cli/tests/report.rs` checks these against:
//!
//! - **IQM**: the interquartile mean of all run scores of all tasks, flattened:
//!   `scipy.stats.trim_mean(scores, 0.25, axis=None)`, i.e. sort the n scores, drop
//!   ⌊n/4⌋ from each end, average the rest.
//! - **Median** and **mean**: of the per-task mean scores. **Optimality gap**: 1 − the mean
//!   of min(score, 1) over all run scores.
//! - **Stratified bootstrap confidence intervals**: each replicate redraws, for every task
//!   separately, as many runs as it has, with replacement; the statistic of the replicate is
//!   computed as above; the interval is the (1 ± c)/2 percentiles of the replicates (linear
//!   interpolation, numpy's default). Replicates come from a seeded generator, one stream per
//!   (variant, statistic), so reports are deterministic and adding a variant does not change
//!   the others' intervals.
//! - **Probability of improvement** P(X > Y): per task the Mann–Whitney U statistic of X's runs
//!   against Y's divided by nₓ·n_y (each pair with x > y counts 1, a tie ½; identical run sets
//!   give ½), averaged over the tasks both have. Its interval resamples X and Y independently
//!   within each task.
//! - **Performance profile**: for each threshold τ the fraction of all run scores > τ.
//!
//! rliable needs as many runs on every task; here tasks may have different numbers of runs,
//! and the definitions above are used as written (IQM, optimality gap and profiles over the
//! flattened runs, median and mean over task means).

use std::collections::{BTreeMap, BTreeSet};

use egtqc_core::rng::Rng;
use serde::Serialize;
use thiserror::Error;

/// Why statistics cannot be computed.
#[derive(Debug, Error, PartialEq)]
pub enum StatsError {
    /// No finished run with a finite score.
    #[error("no runs with scores to aggregate")]
    NoRuns,
    /// Settings out of range.
    #[error("{0}")]
    Settings(String),
}

/// How a task's raw evaluation score becomes a normalised score (1 is expert-level).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Normalisation {
    /// Goal tasks (Fetch): the success rate, as it is.
    SuccessRate,
    /// DeepMind Control: return ÷ 1000 (the suite's maximum).
    DmcReturn,
    /// Pendulum: (return + 1500) ÷ 1500, clipped to [0, 1].
    Pendulum,
    /// Other tasks: the raw score.
    Raw,
}

impl Normalisation {
    /// The rule of `task`: success rate for goal tasks (`fetch:*`, or any task whose
    /// evaluations record a success rate), return ÷ 1000 for `dmc:*`, the pendulum rule for
    /// `pendulum`, the raw score otherwise.
    pub fn for_task(task: &str, has_success_rate: bool) -> Self {
        if has_success_rate || task.starts_with("fetch:") {
            Self::SuccessRate
        } else if task.starts_with("dmc:") {
            Self::DmcReturn
        } else if task == "pendulum" {
            Self::Pendulum
        } else {
            Self::Raw
        }
    }

    /// The normalised score of a raw one.
    pub fn apply(self, raw: f64) -> f64 {
        match self {
            Self::SuccessRate | Self::Raw => raw,
            Self::DmcReturn => raw / 1000.0,
            Self::Pendulum => ((raw + 1500.0) / 1500.0).clamp(0.0, 1.0),
        }
    }

    /// The rule in words, for reports.
    pub fn describe(self) -> &'static str {
        match self {
            Self::SuccessRate => "success rate",
            Self::DmcReturn => "return ÷ 1000",
            Self::Pendulum => "(return + 1500) ÷ 1500, clipped to [0, 1]",
            Self::Raw => "raw score (no normalisation known)",
        }
    }
}

/// `scipy.stats.trim_mean(values, proportion)`: the mean after dropping
/// ⌊proportion·n⌋ values from each end of the sorted values (NaN for no values).
pub fn trim_mean(values: &[f64], proportion: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let cut = (proportion * v.len() as f64) as usize;
    let kept = &v[cut.min(v.len())..v.len().saturating_sub(cut)];
    mean(kept)
}

/// The interquartile mean: [`trim_mean`] with 25 % cut from each end.
pub fn iqm(values: &[f64]) -> f64 {
    trim_mean(values, 0.25)
}

/// The arithmetic mean (NaN for no values).
pub fn mean(values: &[f64]) -> f64 {
    if values.is_empty() {
        f64::NAN
    } else {
        values.iter().sum::<f64>() / values.len() as f64
    }
}

/// The mean of each value with the up to `window - 1` before it (a trailing moving average;
/// the first values average what there is). `window` 0 is taken as 1.
pub fn trailing_mean(values: &[f64], window: usize) -> Vec<f64> {
    let window = window.max(1);
    (0..values.len())
        .map(|i| mean(&values[(i + 1).saturating_sub(window)..=i]))
        .collect()
}

/// The median (NaN for no values).
pub fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    percentile(&v, 0.5)
}

/// The `q`-quantile (q ∈ [0, 1]) of sorted values with numpy's default linear interpolation
/// (NaN for no values).
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    let n = sorted.len();
    if n == 0 {
        return f64::NAN;
    }
    let h = q.clamp(0.0, 1.0) * (n - 1) as f64;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(n - 1);
    let (a, b, t) = (sorted[lo], sorted[hi], h - lo as f64);
    // numpy's _lerp: from the nearer end, so that t = 1 gives b exactly.
    if t >= 0.5 {
        b - (b - a) * (1.0 - t)
    } else {
        a + (b - a) * t
    }
}

/// An aggregate statistic of run scores grouped by task (`tasks[t]` holds task t's runs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    /// Interquartile mean of all run scores.
    Iqm,
    /// Median of the task means.
    Median,
    /// Mean of the task means.
    Mean,
    /// 1 − mean of min(score, 1) over all run scores.
    OptimalityGap,
}

impl Metric {
    /// Every metric, in report order.
    pub const ALL: [Metric; 4] = [Self::Iqm, Self::Median, Self::Mean, Self::OptimalityGap];

    /// The JSON and table name (`iqm`, `median`, `mean`, `optimality_gap`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Iqm => "iqm",
            Self::Median => "median",
            Self::Mean => "mean",
            Self::OptimalityGap => "optimality_gap",
        }
    }

    /// The statistic of `tasks`.
    pub fn of(self, tasks: &[Vec<f64>]) -> f64 {
        let flat = || tasks.iter().flatten().copied().collect::<Vec<_>>();
        let task_means = || tasks.iter().map(|t| mean(t)).collect::<Vec<_>>();
        match self {
            Self::Iqm => iqm(&flat()),
            Self::Median => median(&task_means()),
            Self::Mean => mean(&task_means()),
            Self::OptimalityGap => {
                1.0 - mean(&flat().iter().map(|s| s.min(1.0)).collect::<Vec<_>>())
            }
        }
    }
}

/// P(X > Y) on one task: the Mann–Whitney U of `x` against `y` over nₓ·n_y (ties ½; ½ for
/// identical samples, as rliable).
pub fn improvement_on_task(x: &[f64], y: &[f64]) -> f64 {
    if x == y {
        return 0.5;
    }
    // Twice U, in integers, so that the ratio is exact.
    let twice_u: u64 = x
        .iter()
        .map(|a| {
            y.iter()
                .map(|b| match a.total_cmp(b) {
                    std::cmp::Ordering::Greater => 2,
                    std::cmp::Ordering::Equal => 1,
                    std::cmp::Ordering::Less => 0,
                })
                .sum::<u64>()
        })
        .sum();
    twice_u as f64 / (2 * x.len() * y.len()) as f64
}

/// The probability of improvement of X over Y: [`improvement_on_task`] averaged over the
/// tasks (`x[t]` and `y[t]` are the runs of task t).
pub fn probability_of_improvement(x: &[Vec<f64>], y: &[Vec<f64>]) -> f64 {
    mean(
        &x.iter()
            .zip(y)
            .map(|(a, b)| improvement_on_task(a, b))
            .collect::<Vec<_>>(),
    )
}

/// For each threshold τ, the fraction of `scores` above τ (rliable's score distribution).
pub fn performance_profile(scores: &[f64], taus: &[f64]) -> Vec<f64> {
    taus.iter()
        .map(|&tau| scores.iter().filter(|&&s| s > tau).count() as f64 / scores.len().max(1) as f64)
        .collect()
}

/// A point estimate with its confidence interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Interval {
    /// On the data.
    pub estimate: f64,
    /// Lower end.
    pub ci_low: f64,
    /// Upper end.
    pub ci_high: f64,
}

/// FNV-1a 64 of a text: the bootstrap stream of a (variant, statistic) key.
fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Percentile confidence intervals from a stratified bootstrap (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bootstrap {
    /// Replicates.
    pub reps: usize,
    /// Coverage, e.g. 0.95.
    pub confidence: f64,
    /// Seed of every stream.
    pub seed: u64,
}

impl Bootstrap {
    fn rng(&self, key: &str) -> Rng {
        Rng::seed_from_u64(self.seed ^ fnv1a(key))
    }

    /// Redraws each task's runs with replacement into `out`.
    fn resample(tasks: &[Vec<f64>], rng: &mut Rng, out: &mut [Vec<f64>]) {
        for (t, o) in tasks.iter().zip(out.iter_mut()) {
            o.clear();
            o.extend((0..t.len()).map(|_| t[rng.below(t.len() as u64) as usize]));
        }
    }

    fn interval_of(&self, estimate: f64, mut replicates: Vec<f64>) -> Interval {
        replicates.sort_by(f64::total_cmp);
        let alpha = (1.0 - self.confidence) / 2.0;
        Interval {
            estimate,
            ci_low: percentile(&replicates, alpha),
            ci_high: percentile(&replicates, 1.0 - alpha),
        }
    }

    /// `stat` of `tasks` with its interval; `key` picks the random stream.
    pub fn interval(
        &self,
        key: &str,
        tasks: &[Vec<f64>],
        stat: impl Fn(&[Vec<f64>]) -> f64,
    ) -> Interval {
        let mut rng = self.rng(key);
        let mut draw = vec![Vec::new(); tasks.len()];
        let reps = (0..self.reps)
            .map(|_| {
                Self::resample(tasks, &mut rng, &mut draw);
                stat(&draw)
            })
            .collect();
        self.interval_of(stat(tasks), reps)
    }

    /// `stat` of two score sets, resampled independently, with its interval.
    pub fn interval2(
        &self,
        key: &str,
        x: &[Vec<f64>],
        y: &[Vec<f64>],
        stat: impl Fn(&[Vec<f64>], &[Vec<f64>]) -> f64,
    ) -> Interval {
        let mut rng = self.rng(key);
        let (mut dx, mut dy) = (vec![Vec::new(); x.len()], vec![Vec::new(); y.len()]);
        let reps = (0..self.reps)
            .map(|_| {
                Self::resample(x, &mut rng, &mut dx);
                Self::resample(y, &mut rng, &mut dy);
                stat(&dx, &dy)
            })
            .collect();
        self.interval_of(stat(x, y), reps)
    }
}

/// One run's normalised results.
#[derive(Clone, Debug, PartialEq)]
pub struct RunResult {
    /// Task registry name.
    pub task: String,
    /// Variant name.
    pub variant: String,
    /// `eg-tqc` or `tqc` (or another learner's name).
    pub algo: String,
    /// Seed.
    pub seed: u64,
    /// Final score (normalised).
    pub score: f64,
    /// (step, normalised evaluation score), by step.
    pub curve: Vec<(u64, f64)>,
}

/// Settings of [`analyse`].
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    /// Confidence intervals.
    pub bootstrap: Bootstrap,
    /// Thresholds of the performance profiles.
    pub taus: Vec<f64>,
    /// Most replicates per point of the IQM-vs-steps curves.
    pub curve_reps: usize,
}

/// An aggregate of one variant over its tasks.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Aggregate {
    /// Variant.
    pub variant: String,
    /// [`Metric::name`].
    pub metric: &'static str,
    /// Value and interval.
    #[serde(flatten)]
    pub interval: Interval,
}

/// The probability that a run of `variant` beats a run of `over` on the same task.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Improvement {
    /// X.
    pub variant: String,
    /// Y.
    pub over: String,
    /// Tasks both have.
    pub tasks: usize,
    /// Value and interval.
    #[serde(flatten)]
    pub interval: Interval,
}

/// A variant's performance profile.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Profile {
    /// Variant.
    pub variant: String,
    /// Fraction of runs with score > τ, for each τ of [`Settings::taus`].
    pub fractions: Vec<f64>,
}

/// The IQM of a variant's runs at one evaluation step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CurvePoint {
    /// Environment step.
    pub step: u64,
    /// IQM and interval.
    #[serde(flatten)]
    pub interval: Interval,
}

/// A variant's IQM at the evaluation steps all its runs share.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Curve {
    /// Variant.
    pub variant: String,
    /// By step.
    pub points: Vec<CurvePoint>,
}

/// A variant's runs on one task.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaskSummary {
    /// Task.
    pub task: String,
    /// Variant.
    pub variant: String,
    /// Runs.
    pub runs: usize,
    /// Mean score.
    pub mean: f64,
    /// Standard deviation of the scores (n − 1; 0 for one run).
    pub std: f64,
}

/// Everything [`analyse`] finds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Analysis {
    /// Tasks, sorted.
    pub tasks: Vec<String>,
    /// Variants, in order of first appearance.
    pub variants: Vec<String>,
    /// Every [`Metric`] of every variant over all its tasks.
    pub aggregates: Vec<Aggregate>,
    /// Each EG-TQC variant over each fixed-γ (TQC) variant.
    pub improvements: Vec<Improvement>,
    /// Thresholds of [`Analysis::profiles`].
    pub taus: Vec<f64>,
    /// Performance profiles.
    pub profiles: Vec<Profile>,
    /// IQM-vs-steps curves.
    pub curves: Vec<Curve>,
    /// Per task and variant.
    pub per_task: Vec<TaskSummary>,
}

/// The runs of each variant grouped by task: variant → task → runs.
type Grouped<'a> = BTreeMap<&'a str, BTreeMap<&'a str, Vec<&'a RunResult>>>;

fn scores(by_task: &BTreeMap<&str, Vec<&RunResult>>, tasks: &[&str]) -> Vec<Vec<f64>> {
    tasks
        .iter()
        .map(|t| by_task[t].iter().map(|r| r.score).collect())
        .collect()
}

fn std_dev(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return 0.0;
    }
    let m = mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

/// Aggregates, probabilities of improvement, profiles, curves and per-task summaries of runs
/// with finite scores.
///
/// # Errors
/// No runs, or settings out of range (no replicates, coverage outside (0, 1)).
pub fn analyse(runs: &[RunResult], settings: &Settings) -> Result<Analysis, StatsError> {
    let b = settings.bootstrap;
    if b.reps == 0 || !(b.confidence > 0.0 && b.confidence < 1.0) {
        return Err(StatsError::Settings(
            "the bootstrap needs at least one replicate and a coverage in (0, 1)".into(),
        ));
    }
    let runs: Vec<&RunResult> = runs.iter().filter(|r| r.score.is_finite()).collect();
    if runs.is_empty() {
        return Err(StatsError::NoRuns);
    }
    let mut variants: Vec<String> = Vec::new();
    let mut grouped: Grouped = BTreeMap::new();
    for r in &runs {
        if !variants.contains(&r.variant) {
            variants.push(r.variant.clone());
        }
        grouped
            .entry(&r.variant)
            .or_default()
            .entry(&r.task)
            .or_default()
            .push(r);
    }
    let tasks: BTreeSet<&str> = runs.iter().map(|r| r.task.as_str()).collect();
    let mut analysis = Analysis {
        tasks: tasks.iter().map(|t| t.to_string()).collect(),
        variants: variants.clone(),
        aggregates: Vec::new(),
        improvements: improvements(&runs, &variants, &grouped, &b),
        taus: settings.taus.clone(),
        profiles: Vec::new(),
        curves: Vec::new(),
        per_task: Vec::new(),
    };
    for v in &variants {
        let by_task = &grouped[v.as_str()];
        let task_names: Vec<&str> = by_task.keys().copied().collect();
        let s = scores(by_task, &task_names);
        for m in Metric::ALL {
            analysis.aggregates.push(Aggregate {
                variant: v.clone(),
                metric: m.name(),
                interval: b.interval(&format!("{v}/{}", m.name()), &s, |t| m.of(t)),
            });
        }
        let flat: Vec<f64> = s.iter().flatten().copied().collect();
        analysis.profiles.push(Profile {
            variant: v.clone(),
            fractions: performance_profile(&flat, &settings.taus),
        });
        let curve_bootstrap = Bootstrap {
            reps: b.reps.min(settings.curve_reps.max(1)),
            ..b
        };
        analysis.curves.push(curve(v, by_task, &curve_bootstrap));
        for (t, runs) in by_task {
            let v_scores: Vec<f64> = runs.iter().map(|r| r.score).collect();
            analysis.per_task.push(TaskSummary {
                task: t.to_string(),
                variant: v.clone(),
                runs: runs.len(),
                mean: mean(&v_scores),
                std: std_dev(&v_scores),
            });
        }
    }
    Ok(analysis)
}

/// P(X > Y) with its interval for every eg-tqc variant X and tqc variant Y, over the tasks
/// both have.
fn improvements(
    runs: &[&RunResult],
    variants: &[String],
    grouped: &Grouped,
    b: &Bootstrap,
) -> Vec<Improvement> {
    let algo = |v: &str| {
        runs.iter()
            .find(|r| r.variant == v)
            .map(|r| r.algo.as_str())
    };
    let mut out = Vec::new();
    for x in variants.iter().filter(|v| algo(v) == Some("eg-tqc")) {
        for y in variants.iter().filter(|v| algo(v) == Some("tqc")) {
            let (gx, gy) = (&grouped[x.as_str()], &grouped[y.as_str()]);
            let common: Vec<&str> = gx.keys().filter(|t| gy.contains_key(*t)).copied().collect();
            if common.is_empty() {
                continue;
            }
            let (sx, sy) = (scores(gx, &common), scores(gy, &common));
            out.push(Improvement {
                variant: x.clone(),
                over: y.clone(),
                tasks: common.len(),
                interval: b.interval2(&format!("{x}>{y}"), &sx, &sy, probability_of_improvement),
            });
        }
    }
    out
}

/// The IQM (with interval) at each evaluation step that every run of the variant has.
fn curve(variant: &str, by_task: &BTreeMap<&str, Vec<&RunResult>>, b: &Bootstrap) -> Curve {
    let all: Vec<&RunResult> = by_task.values().flatten().copied().collect();
    let mut steps: Option<BTreeSet<u64>> = None;
    for r in &all {
        let s: BTreeSet<u64> = r.curve.iter().map(|p| p.0).collect();
        steps = Some(match steps {
            None => s,
            Some(prev) => prev.intersection(&s).copied().collect(),
        });
    }
    let at = |r: &RunResult, step: u64| {
        r.curve
            .iter()
            .find(|p| p.0 == step)
            .map_or(f64::NAN, |p| p.1)
    };
    let points = steps
        .unwrap_or_default()
        .into_iter()
        .map(|step| {
            let s: Vec<Vec<f64>> = by_task
                .values()
                .map(|runs| runs.iter().map(|r| at(r, step)).collect())
                .collect();
            let key = format!("{variant}/iqm@{step}");
            CurvePoint {
                step,
                interval: b.interval(&key, &s, |t| Metric::Iqm.of(t)),
            }
        })
        .collect();
    Curve {
        variant: variant.to_string(),
        points,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trailing_mean_averages_what_there_is() {
        let m = trailing_mean(&[1.0, 3.0, 5.0, 7.0], 2);
        assert_eq!(m, [1.0, 2.0, 4.0, 6.0]);
        assert_eq!(trailing_mean(&[2.0, 4.0], 0), [2.0, 4.0]);
        assert!(trailing_mean(&[], 3).is_empty());
    }

    #[test]
    fn iqm_is_scipys_quarter_trimmed_mean() {
        assert_eq!(iqm(&[1.0, 2.0, 3.0, 4.0]), 2.5);
        // n = 10: two cut from each end.
        let v: Vec<f64> = (0..10).map(f64::from).rev().collect();
        assert_eq!(iqm(&v), (2.0 + 3.0 + 4.0 + 5.0 + 6.0 + 7.0) / 6.0);
        // n = 3: ⌊0.75⌋ = 0 cut.
        assert_eq!(iqm(&[0.0, 1.0, 100.0]), 101.0 / 3.0);
        assert!(iqm(&[]).is_nan());
    }

    #[test]
    fn percentiles_interpolate_like_numpy() {
        let v = [1.0, 2.0, 4.0, 8.0];
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert_eq!(percentile(&v, 1.0), 8.0);
        assert_eq!(percentile(&v, 0.5), 3.0);
        assert!((percentile(&v, 0.025) - 1.075).abs() < 1e-15);
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
    }

    #[test]
    fn improvement_counts_ties_as_half() {
        assert_eq!(improvement_on_task(&[2.0, 3.0], &[1.0, 2.0]), 0.875);
        assert_eq!(improvement_on_task(&[1.0, 2.0], &[1.0, 2.0]), 0.5);
        assert_eq!(improvement_on_task(&[0.0], &[1.0, 2.0]), 0.0);
        let x = vec![vec![2.0, 3.0], vec![0.0]];
        let y = vec![vec![1.0, 2.0], vec![1.0]];
        assert_eq!(probability_of_improvement(&x, &y), 0.4375);
    }

    #[test]
    fn metrics_follow_rliable() {
        let tasks = vec![vec![0.0, 0.5, 1.0, 2.0], vec![0.2, 0.4, 0.6, 0.8]];
        assert_eq!(Metric::Mean.of(&tasks), (0.875 + 0.5) / 2.0);
        assert_eq!(Metric::Median.of(&tasks), (0.875 + 0.5) / 2.0);
        // Flattened: 0, .2, .4, .5, .6, .8, 1, 2 → drop 2 per end → .4 .5 .6 .8.
        assert!((Metric::Iqm.of(&tasks) - 0.575).abs() < 1e-15);
        let capped_mean = (0.0 + 0.5 + 1.0 + 1.0 + 0.2 + 0.4 + 0.6 + 0.8) / 8.0;
        assert!((Metric::OptimalityGap.of(&tasks) - (1.0 - capped_mean)).abs() < 1e-15);
        assert_eq!(
            performance_profile(&[0.1, 0.5, 0.9], &[0.0, 0.5, 1.0]),
            [1.0, 1.0 / 3.0, 0.0]
        );
    }

    #[test]
    fn normalisation_per_task() {
        let n = Normalisation::for_task;
        assert_eq!(n("dmc:walker-walk", false).apply(512.0), 0.512);
        assert_eq!(n("fetch:reach", false).apply(0.7), 0.7);
        assert_eq!(n("pendulum", false).apply(-150.0), 0.9);
        assert_eq!(n("pendulum", false).apply(-1700.0), 0.0);
        assert_eq!(n("other", true), Normalisation::SuccessRate);
        assert_eq!(n("other", false).apply(-3.0), -3.0);
    }

    #[test]
    fn bootstrap_is_deterministic_and_exact_where_resampling_cannot_vary() {
        let b = Bootstrap {
            reps: 500,
            confidence: 0.95,
            seed: 3,
        };
        // One run per task: every replicate is the data itself.
        let one = vec![vec![0.3], vec![0.9], vec![0.1]];
        let i = b.interval("k", &one, |t| Metric::Iqm.of(t));
        assert_eq!((i.ci_low, i.ci_high), (i.estimate, i.estimate));
        let spread = vec![vec![0.0, 1.0, 0.5, 0.2], vec![0.3, 0.9, 0.4]];
        let a = b.interval("k", &spread, |t| Metric::Iqm.of(t));
        assert_eq!(a, b.interval("k", &spread, |t| Metric::Iqm.of(t)));
        assert!(a.ci_low <= a.estimate && a.estimate <= a.ci_high && a.ci_low < a.ci_high);
        let p = b.interval2("p", &spread, &spread, probability_of_improvement);
        assert_eq!(p.estimate, 0.5);
        assert!(p.ci_low < 0.5 && p.ci_high > 0.5);
    }

    fn run(task: &str, variant: &str, algo: &str, seed: u64, score: f64) -> RunResult {
        RunResult {
            task: task.into(),
            variant: variant.into(),
            algo: algo.into(),
            seed,
            score,
            curve: vec![(100, score / 2.0), (200, score)],
        }
    }

    #[test]
    fn analysis_compares_eg_tqc_with_every_fixed_gamma() {
        let mut runs = Vec::new();
        for seed in 0..3 {
            for task in ["dmc:a", "dmc:b"] {
                let s = 0.25 * seed as f64;
                runs.push(run(task, "eg-tqc", "eg-tqc", seed, 0.5 + s));
                runs.push(run(task, "tqc-0.99", "tqc", seed, s - 0.5));
                runs.push(run(task, "tqc-0.97", "tqc", seed, 0.75 + s));
            }
        }
        let settings = Settings {
            bootstrap: Bootstrap {
                reps: 200,
                confidence: 0.95,
                seed: 0,
            },
            taus: vec![0.0, 0.5, 1.0],
            curve_reps: 50,
        };
        let a = analyse(&runs, &settings).unwrap();
        assert_eq!(a.variants, ["eg-tqc", "tqc-0.99", "tqc-0.97"]);
        assert_eq!(a.aggregates.len(), 12);
        assert_eq!(a.improvements.len(), 2);
        // eg-tqc's 0.5, 0.75, 1 against −0.5, −0.25, 0: always better.
        assert_eq!(a.improvements[0].interval.estimate, 1.0);
        // Against 0.75, 1, 1.25: 0.75 ties once (½), 1 beats 0.75 and ties 1 (1½): 2 of 9.
        assert!((a.improvements[1].interval.estimate - 2.0 / 9.0).abs() < 1e-15);
        assert_eq!(a.curves[0].points.len(), 2);
        assert_eq!(a.curves[0].points[1].step, 200);
        assert_eq!(a.per_task.len(), 6);
        assert_eq!(analyse(&[], &settings), Err(StatsError::NoRuns));
    }
}
