//! Writes an [`EvalReport`] as `report.md` (Markdown tables) plus figures as SVG and PNG.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::eval::{EpisodeRow, EvalReport};
use crate::plot::{Figure, Mark, PlotError, Series, XyPanel, YAxis};

/// Why the report could not be written.
#[derive(Debug, Error)]
pub enum ReportError {
    /// The output folder or `report.md`.
    #[error("{path}")]
    Io {
        /// File or folder.
        path: PathBuf,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// A figure.
    #[error(transparent)]
    Figure(#[from] PlotError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn num(v: f64) -> String {
    if v.is_nan() {
        "–".into()
    } else if v != 0.0 && (v.abs() >= 1e5 || v.abs() < 1e-3) {
        format!("{v:.3e}")
    } else {
        format!("{v:.4}")
    }
}

fn opt_num(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), num)
}

/// The Markdown text of a report.
pub fn markdown(r: &EvalReport) -> String {
    let s = &r.summary;
    let mut md = String::new();
    let _ = writeln!(md, "# Bag evaluation: `{}`\n", r.bag);
    if r.bags.len() > 1 {
        let _ = writeln!(
            md,
            "Union of {} bags: {}\n",
            r.bags.len(),
            r.bags.join(", ")
        );
    }
    let _ = writeln!(md, "## Summary\n\n| quantity | value |\n|---|---|");
    let rows: Vec<(&str, String)> = vec![
        ("task", r.task.clone().unwrap_or_else(|| "unknown".into())),
        ("observation messages", s.observations.to_string()),
        (
            "episodes (complete)",
            format!("{} ({})", s.episodes, s.complete_episodes),
        ),
        ("transitions", s.transitions.to_string()),
        (
            "mean return ± std",
            format!("{} ± {}", num(s.mean_return), num(s.std_return)),
        ),
        ("mean length", num(s.mean_length)),
        ("success rate", opt_num(s.success_rate)),
        ("success rule", r.success_rule.clone()),
        ("γ of discounted returns", opt_num(r.gamma)),
        ("LearnerStatus messages", status_count(r)),
    ];
    for (k, v) in rows {
        let _ = writeln!(md, "| {k} | {v} |");
    }
    if let Some(st) = &r.status_summary {
        let _ = writeln!(
            md,
            "| γ_H first → last | {} → {} |\n| α last | {} |\n| updates last | {} |",
            num(st.gamma_first),
            num(st.gamma_last),
            num(st.alpha_last),
            st.updates_last
        );
    }
    episode_table(&mut md, &r.episodes);
    let _ = writeln!(
        md,
        "\n## Applied actions (task units)\n\n| dim | count | mean | std | min | max |\n|---|---|---|---|---|---|"
    );
    for d in &r.actions {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} |",
            d.dim,
            d.count,
            num(d.mean),
            num(d.std),
            num(d.min),
            num(d.max)
        );
    }
    if let Some(p) = &r.policy {
        let dv = &p.divergence;
        let _ = writeln!(
            md,
            "\n## Policy divergence\n\nCheckpoint `{}` ({} updates, γ_H {}): mean |a_policy − a_recorded| of the deterministic actor over {} transitions, task units.",
            p.checkpoint,
            p.updates,
            num(p.gamma_h),
            dv.samples
        );
        if let Some(steps) = &p.policy_steps {
            let _ = writeln!(md, "A transition here is {steps}.");
        }
        let _ = writeln!(md, "\n| dim | mean abs. difference |\n|---|---|");
        for (i, v) in dv.per_dim.iter().enumerate() {
            let _ = writeln!(md, "| {i} | {} |", num(*v));
        }
        let _ = writeln!(md, "| all | {} (max {}) |", num(dv.overall), num(dv.max));
        let c = &p.calibration;
        let _ = writeln!(
            md,
            "\n## Value calibration\n\nPredicted: mean of the truncated atom pool of Z(s, a_recorded) (a soft, infinite-horizon estimate); actual: the recorded discounted return from that step with γ = {} (cut at the end of the recording).\n\n| quantity | value |\n|---|---|\n| samples | {} |\n| mean predicted | {} |\n| mean actual | {} |\n| mean error (pred − actual) | {} |\n| mean abs. error | {} |\n| correlation | {} |",
            num(c.gamma),
            c.samples,
            num(c.mean_predicted),
            num(c.mean_actual),
            num(c.mean_error),
            num(c.mean_abs_error),
            num(c.correlation)
        );
    }
    if !r.warnings.is_empty() {
        let _ = writeln!(md, "\n## Reader warnings\n");
        for w in &r.warnings {
            let _ = writeln!(md, "- {w}");
        }
    }
    let _ = writeln!(md, "\n## Figures\n");
    for (stem, what) in figure_list(r) {
        let _ = writeln!(md, "![{what}]({stem}.png) ([SVG]({stem}.svg))\n");
    }
    md
}

/// "12", or "12 (3 before the learner's first update)" when the trace leaves some out.
fn status_count(r: &EvalReport) -> String {
    let n = r.summary.status_messages;
    let before = match &r.status_summary {
        Some(st) => st.before_first_update,
        None => n,
    };
    match before {
        0 => n.to_string(),
        b if b == n => format!("{n} (all before the learner's first update)"),
        b => format!("{n} ({b} before the learner's first update)"),
    }
}

/// The episodes table: when each began in the session (and after how many learner updates,
/// where the session has the learner's status), its length, returns, success and end.
fn episode_table(md: &mut String, rows: &[EpisodeRow]) {
    let updates = rows.iter().any(|e| e.updates_at_start.is_some());
    let human = rows.iter().any(|e| e.interventions.is_some());
    let _ = writeln!(
        md,
        "\n## Episodes\n\n| episode | start (s) |{} length | return | discounted return | success | end |{}\n|---|---|{}---|---|---|---|---|{}",
        if updates { " learner updates at start | policy version |" } else { "" },
        if human { " human steps |" } else { "" },
        if updates { "---|---|" } else { "" },
        if human { "---|" } else { "" }
    );
    for e in rows {
        // A run recorded from mid-episode says from which step.
        let episode = match e.first_step {
            0 => e.episode.to_string(),
            s => format!("{} (from step {s})", e.episode),
        };
        let at_start = match (updates, e.updates_at_start) {
            (false, _) => String::new(),
            (true, u) => {
                let show = |v: Option<u64>| v.map_or("–".into(), |v| v.to_string());
                format!(" {} | {} |", show(u), show(e.policy_version_at_start))
            }
        };
        let human_steps = match (human, e.interventions) {
            (false, _) => String::new(),
            (true, n) => format!(" {} |", n.map_or("–".into(), |n| n.to_string())),
        };
        let _ = writeln!(
            md,
            "| {episode} | {:.2} |{at_start} {} | {} | {} | {} | {} |{human_steps}",
            e.start_s,
            e.length,
            num(e.ret),
            opt_num(e.discounted_return),
            e.success.map_or("–", |b| if b { "yes" } else { "no" }),
            e.end
        );
    }
}

fn figure_list(r: &EvalReport) -> Vec<(&'static str, &'static str)> {
    let mut v = vec![("returns", "episode returns")];
    if !r.status.is_empty() {
        v.push(("learner", "γ_H and α"));
    }
    if r.policy.is_some() {
        v.push(("value", "predicted vs actual return"));
    }
    v
}

/// The figures of a report as (file stem, figure). The learner's figure starts at its first
/// update (see [`crate::eval::status_trace`]).
pub fn figures(r: &EvalReport) -> Vec<(&'static str, Figure)> {
    let panel = |title: &str, xl: &str, yl: &str, series, diagonal| XyPanel {
        title: title.into(),
        xlabel: xl.into(),
        ylabel: yl.into(),
        series,
        diagonal,
        y_axis: YAxis::Values,
    };
    let series = |label: &str, points, mark| Series {
        label: label.into(),
        points,
        mark,
    };
    let mut out = vec![("returns", episodes_figure(r))];
    if !r.status.is_empty() {
        let pts = |f: fn(&crate::eval::StatusPoint) -> f64| {
            r.status.iter().map(|s| (s.t_s, f(s))).collect::<Vec<_>>()
        };
        out.push((
            "learner",
            Figure {
                title: "learner status (from its first update)".into(),
                panels: vec![
                    panel(
                        "discount γ_H",
                        "time in the session (s)",
                        "γ_H",
                        vec![series("γ_H", pts(|s| s.gamma_h), Mark::Line)],
                        false,
                    ),
                    panel(
                        "temperature α",
                        "time in the session (s)",
                        "α",
                        vec![series("α", pts(|s| s.alpha), Mark::Line)],
                        false,
                    ),
                ],
            },
        ));
    }
    if let Some(p) = &r.policy {
        out.push((
            "value",
            Figure {
                title: format!(
                    "critic calibration (correlation {})",
                    num(p.calibration.correlation)
                ),
                panels: vec![panel(
                    "predicted vs actual discounted return",
                    "actual return",
                    "predicted return",
                    vec![series(
                        "transitions",
                        p.calibration.points.clone(),
                        Mark::Points,
                    )],
                    true,
                )],
            },
        ));
    }
    out
}

/// Episodes over the session's time: return (each episode and its moving mean), success
/// rate or length, and, where the learner's status was recorded, the policy version each
/// episode started under — what an online-adaptation session is judged by.
fn episodes_figure(r: &EvalReport) -> Figure {
    let at = |f: &dyn Fn(&EpisodeRow) -> f64| -> Vec<(f64, f64)> {
        r.episodes.iter().map(|e| (e.start_s, f(e))).collect()
    };
    let moving = |points: &[(f64, f64)]| -> Vec<(f64, f64)> {
        let ys: Vec<f64> = points.iter().map(|p| p.1).collect();
        let means = crate::stats::trailing_mean(&ys, MOVING_WINDOW);
        points.iter().zip(means).map(|(p, m)| (p.0, m)).collect()
    };
    let series = |label: String, points, mark| Series {
        label,
        points,
        mark,
    };
    let panel = |title: &str, ylabel: &str, series| XyPanel {
        title: title.into(),
        xlabel: "episode start, time in the session (s)".into(),
        ylabel: ylabel.into(),
        series,
        diagonal: false,
        y_axis: YAxis::Values,
    };
    let returns = at(&|e| e.ret);
    let moving_label = format!("mean of the last {MOVING_WINDOW}");
    let mut panels = vec![panel(
        "episode return",
        "return",
        vec![
            series("episode".into(), returns.clone(), Mark::Points),
            series(moving_label.clone(), moving(&returns), Mark::Line),
        ],
    )];
    if r.episodes.iter().all(|e| e.success.is_some()) && !r.episodes.is_empty() {
        let success = at(&|e| f64::from(u8::from(e.success == Some(true))));
        panels.push(XyPanel {
            y_axis: YAxis::Rate,
            ..panel(
                "success",
                "success rate",
                vec![series(moving_label, moving(&success), Mark::LinePoints)],
            )
        });
    } else {
        panels.push(panel(
            "episode length",
            "transitions",
            vec![series(
                "length".into(),
                at(&|e| e.length as f64),
                Mark::LinePoints,
            )],
        ));
    }
    if r.episodes
        .iter()
        .any(|e| e.policy_version_at_start.is_some())
    {
        let version = r
            .episodes
            .iter()
            .filter_map(|e| e.policy_version_at_start.map(|v| (e.start_s, v as f64)));
        panels.push(panel(
            "policy serving at the episode's start",
            "policy version",
            vec![series(
                "version".into(),
                version.collect(),
                Mark::LinePoints,
            )],
        ));
    }
    Figure {
        title: format!("episodes of {}", r.bag),
        panels,
    }
}

/// Episodes in the moving mean of the episodes figure.
pub const MOVING_WINDOW: usize = 10;

/// Writes `dir/report.md` and the figures (`.svg` and `.png`); returns the files written.
///
/// # Errors
/// See [`ReportError`].
pub fn write_report(r: &EvalReport, dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let md_path = dir.join("report.md");
    std::fs::write(&md_path, markdown(r)).map_err(io(&md_path))?;
    let mut written = vec![md_path];
    for (stem, figure) in figures(r) {
        figure.write_svg_and_png(dir, stem)?;
        written.push(dir.join(format!("{stem}.svg")));
        written.push(dir.join(format!("{stem}.png")));
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::{
        Calibration, DimStats, Divergence, PolicyReport, StatusPoint, StatusSummary, Summary,
    };

    fn row(episode: u32, first_step: u32, start_s: f64, ret: f64) -> EpisodeRow {
        EpisodeRow {
            episode,
            first_step,
            start_s,
            updates_at_start: Some(u64::from(episode) * 200),
            policy_version_at_start: Some(u64::from(episode) * 4 + 1),
            length: 150,
            ret,
            discounted_return: Some(ret / 10.0),
            success: None,
            end: "truncated",
            interventions: None,
        }
    }

    /// A session of 8 episodes and 6 statuses, the first before the learner's first update.
    fn report() -> EvalReport {
        let status: Vec<StatusPoint> = (1..6u32)
            .map(|i| StatusPoint {
                t_s: 0.5 * f64::from(i),
                gamma_h: 0.99 - 0.001 * f64::from(i),
                alpha: 0.5 / f64::from(i + 1),
                entropy: 0.0,
                updates: 100 * u64::from(i),
            })
            .collect();
        let points: Vec<(f64, f64)> = (0..40)
            .map(|i| (-f64::from(i) * 3.0, -f64::from(i) * 2.7 - 5.0))
            .collect();
        EvalReport {
            bag: "/rec/session".into(),
            bags: vec!["/rec/session".into()],
            task: Some("pendulum".into()),
            success_rule: "none (not a goal task)".into(),
            gamma: Some(0.9),
            summary: Summary {
                observations: 1208,
                episodes: 8,
                complete_episodes: 7,
                transitions: 1200,
                mean_return: -800.0,
                std_return: 120.0,
                mean_length: 150.0,
                success_rate: None,
                status_messages: 6,
            },
            episodes: (0..8)
                .map(|i| {
                    row(
                        i,
                        u32::from(i == 0) * 12,
                        7.5 * f64::from(i),
                        -1200.0 + 90.0 * f64::from(i),
                    )
                })
                .collect(),
            actions: vec![DimStats {
                dim: 0,
                count: 1200,
                mean: 0.1,
                std: 1.2,
                min: -2.0,
                max: 2.0,
            }],
            status_summary: Some(StatusSummary {
                count: 5,
                before_first_update: 1,
                gamma_first: 0.989,
                gamma_last: 0.985,
                alpha_last: 0.5 / 6.0,
                updates_last: 500,
            }),
            status,
            policy: Some(PolicyReport {
                checkpoint: "/runs/a/checkpoint".into(),
                updates: 500,
                gamma_h: 0.985,
                policy_steps: None,
                divergence: Divergence {
                    samples: 40,
                    per_dim: vec![0.3],
                    overall: 0.3,
                    max: 1.1,
                },
                calibration: Calibration {
                    gamma: 0.9,
                    samples: 40,
                    mean_predicted: -57.7,
                    mean_actual: -58.5,
                    mean_error: 0.8,
                    mean_abs_error: 4.0,
                    correlation: 0.99,
                    points,
                },
            }),
            warnings: Vec::new(),
        }
    }

    #[test]
    fn tables_start_at_the_first_update_and_every_column_means_something() {
        let md = markdown(&report());
        assert!(
            md.contains("| LearnerStatus messages | 6 (1 before the learner's first update) |"),
            "{md}"
        );
        assert!(
            md.contains("| γ_H first → last | 0.9890 → 0.9850 |"),
            "{md}"
        );
        assert!(
            md.contains(
                "| episode | start (s) | learner updates at start | policy version | length |"
            ),
            "{md}"
        );
        assert!(
            md.contains("| 0 (from step 12) | 0.00 | 0 | 1 | 150 |"),
            "{md}"
        );
        assert!(md.contains("| 3 | 22.50 | 600 | 13 | 150 |"), "{md}");
        // Without a status trace the updates column goes.
        let mut r = report();
        for e in &mut r.episodes {
            e.updates_at_start = None;
        }
        assert!(markdown(&r).contains("| episode | start (s) | length |"));
    }

    #[test]
    fn report_writes_markdown_and_every_figure() {
        let dir = tempfile::tempdir().unwrap();
        let files = write_report(&report(), dir.path()).unwrap();
        let names: Vec<String> = files
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            [
                "report.md",
                "returns.svg",
                "returns.png",
                "learner.svg",
                "learner.png",
                "value.svg",
                "value.png"
            ]
        );
        let learner = std::fs::read_to_string(dir.path().join("learner.svg")).unwrap();
        assert!(learner.contains("learner status (from its first update)"));
        // The γ_H axis spans the trace (0.985..0.989), not 0..0.99.
        let ticks = crate::plot::tests::tick_labels(&learner);
        assert!(
            ticks.iter().any(|t| t == "0.986") && !ticks.iter().any(|t| t == "0.2"),
            "{ticks:?}"
        );
        let (w, h, _) =
            crate::plot::tests::decode(&std::fs::read(dir.path().join("value.png")).unwrap());
        let svg = std::fs::read_to_string(dir.path().join("value.svg")).unwrap();
        assert!(svg.contains(&format!("width=\"{w}\" height=\"{h}\"")));
    }
}
