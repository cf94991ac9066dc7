//! Writes an [`EvalReport`] as `report.md` (Markdown tables) plus figures as SVG and PNG.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::eval::EvalReport;
use crate::plot::{figure_svg, Mark, Series, XyPanel};
use crate::raster::{self, RasterError};

/// Why the report could not be written.
#[derive(Debug, Error)]
pub enum ReportError {
    /// The output folder or `report.md`.
    #[error("{path}: {source}")]
    Io {
        /// File or folder.
        path: PathBuf,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// A figure.
    #[error(transparent)]
    Raster(#[from] RasterError),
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
        ("LearnerStatus messages", s.status_messages.to_string()),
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
    let _ = writeln!(
        md,
        "\n## Episodes\n\n| episode | first step | length | return | discounted return | success | end |\n|---|---|---|---|---|---|---|"
    );
    for e in &r.episodes {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} |",
            e.episode,
            e.first_step,
            e.length,
            num(e.ret),
            opt_num(e.discounted_return),
            e.success.map_or("–", |b| if b { "yes" } else { "no" }),
            e.end
        );
    }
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
            "\n## Policy divergence\n\nCheckpoint `{}` ({} updates, γ_H {}): mean |a_policy − a_recorded| of the deterministic actor over {} transitions, task units.\n\n| dim | mean abs. difference |\n|---|---|",
            p.checkpoint,
            p.updates,
            num(p.gamma_h),
            dv.samples
        );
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

/// The figures of a report as (file stem, SVG).
pub fn figures(r: &EvalReport) -> Vec<(&'static str, String)> {
    let mut out = Vec::new();
    let returns = r
        .episodes
        .iter()
        .enumerate()
        .map(|(i, e)| (i as f64, e.ret))
        .collect();
    let lengths = r
        .episodes
        .iter()
        .enumerate()
        .map(|(i, e)| (i as f64, e.length as f64))
        .collect();
    let panel = |title: &str, xl: &str, yl: &str, series, diagonal| XyPanel {
        title: title.into(),
        xlabel: xl.into(),
        ylabel: yl.into(),
        series,
        diagonal,
    };
    let series = |label: &str, points, mark| Series {
        label: label.into(),
        points,
        mark,
    };
    out.push((
        "returns",
        figure_svg(
            &format!("episodes of {}", r.bag),
            &[
                panel(
                    "episode return",
                    "recorded episode",
                    "return",
                    vec![series("return", returns, Mark::LinePoints)],
                    false,
                ),
                panel(
                    "episode length",
                    "recorded episode",
                    "transitions",
                    vec![series("length", lengths, Mark::LinePoints)],
                    false,
                ),
            ],
        ),
    ));
    if !r.status.is_empty() {
        let pts = |f: fn(&crate::eval::StatusPoint) -> f64| {
            r.status.iter().map(|s| (s.t_s, f(s))).collect::<Vec<_>>()
        };
        out.push((
            "learner",
            figure_svg(
                "learner status",
                &[
                    panel(
                        "discount γ_H",
                        "time (s)",
                        "γ_H",
                        vec![series("γ_H", pts(|s| s.gamma_h), Mark::Line)],
                        false,
                    ),
                    panel(
                        "temperature α",
                        "time (s)",
                        "α",
                        vec![series("α", pts(|s| s.alpha), Mark::Line)],
                        false,
                    ),
                ],
            ),
        ));
    }
    if let Some(p) = &r.policy {
        out.push((
            "value",
            figure_svg(
                &format!(
                    "critic calibration (correlation {})",
                    num(p.calibration.correlation)
                ),
                &[panel(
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
            ),
        ));
    }
    out
}

/// Writes `dir/report.md` and the figures (`.svg` and `.png`); returns the files written.
///
/// # Errors
/// See [`ReportError`].
pub fn write_report(r: &EvalReport, dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let md_path = dir.join("report.md");
    std::fs::write(&md_path, markdown(r)).map_err(io(&md_path))?;
    let mut written = vec![md_path];
    for (stem, svg) in figures(r) {
        raster::write_svg_and_png(&svg, dir, stem)?;
        written.push(dir.join(format!("{stem}.svg")));
        written.push(dir.join(format!("{stem}.png")));
    }
    Ok(written)
}
