//! Learning-curve figures as self-contained SVG: evaluation return (mean ± std over the runs of
//! each algorithm, like the paper's Figure 3) and the γ_H trace.
//!
//! SVG keeps the binary free of font and raster dependencies and opens in any browser.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use egtqc_core::metrics::{read_records, Record};

/// One run's curves.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunCurves {
    /// Legend group (the algorithm; for TQC with its fixed γ).
    pub label: String,
    /// (step, mean evaluation return).
    pub eval: Vec<(f64, f64)>,
    /// (step, γ_H).
    pub gamma: Vec<(f64, f64)>,
}

/// The legend group of a run from its `summary.json`: the algorithm, and for TQC its fixed γ
/// (runs with different fixed discounts are different curves, as in the paper's Figure 3).
fn run_label(summary: &serde_json::Value) -> Option<String> {
    let algo = summary["algo"].as_str()?;
    match (algo, summary["final_gamma"].as_f64()) {
        ("tqc", Some(gamma)) => Some(format!("tqc γ={gamma}")),
        _ => Some(algo.to_string()),
    }
}

/// Reads a run directory's `metrics.jsonl` and its legend group from `summary.json` (falling
/// back to the directory name).
///
/// # Errors
/// The metrics file cannot be read.
pub fn load_run(dir: &Path) -> std::io::Result<RunCurves> {
    let (records, _) = read_records(&dir.join("metrics.jsonl"))?;
    let label = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
        .and_then(|v| run_label(&v))
        .unwrap_or_else(|| {
            dir.file_name()
                .map_or("run".into(), |n| n.to_string_lossy().into_owned())
        });
    let mut curves = RunCurves {
        label,
        ..RunCurves::default()
    };
    for r in records {
        match r {
            Record::Eval(e) => curves.eval.push((e.step as f64, e.mean_return)),
            Record::Train(t) => curves.gamma.push((t.step as f64, t.gamma)),
        }
    }
    Ok(curves)
}

impl RunCurves {
    /// Drops the points after environment step `step` (to compare runs of different lengths
    /// over their common part).
    pub fn until(mut self, step: f64) -> Self {
        self.eval.retain(|&(x, _)| x <= step);
        self.gamma.retain(|&(x, _)| x <= step);
        self
    }
}

/// (step, mean, std) points of a band.
type Band = Vec<(f64, f64, f64)>;

/// Mean and standard deviation across runs at the steps all of them share.
fn mean_std(series: &[&[(f64, f64)]]) -> Band {
    let mut by_step: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    for s in series {
        for &(x, y) in *s {
            if y.is_finite() {
                by_step.entry(x as u64).or_default().push(y);
            }
        }
    }
    by_step
        .into_iter()
        .filter(|(_, ys)| ys.len() == series.len())
        .map(|(x, ys)| {
            let n = ys.len() as f64;
            let m = ys.iter().sum::<f64>() / n;
            let sd = (ys.iter().map(|y| (y - m).powi(2)).sum::<f64>() / n).sqrt();
            (x as f64, m, sd)
        })
        .collect()
}

const COLORS: [&str; 6] = [
    "#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b",
];

struct Panel {
    x0: f64,
    y0: f64,
    w: f64,
    h: f64,
    xr: (f64, f64),
    yr: (f64, f64),
}

impl Panel {
    fn px(&self, x: f64) -> f64 {
        self.x0 + (x - self.xr.0) / (self.xr.1 - self.xr.0).max(1e-12) * self.w
    }
    fn py(&self, y: f64) -> f64 {
        self.y0 + self.h - (y - self.yr.0) / (self.yr.1 - self.yr.0).max(1e-12) * self.h
    }

    fn frame(&self, svg: &mut String, title: &str, ylabel: &str, y_decimals: usize) {
        self.frame_with(svg, title, "environment steps", ylabel, 0, y_decimals);
    }

    fn frame_with(
        &self,
        svg: &mut String,
        title: &str,
        xlabel: &str,
        ylabel: &str,
        x_decimals: usize,
        y_decimals: usize,
    ) {
        let _ = write!(
            svg,
            r##"<rect x="{}" y="{}" width="{}" height="{}" fill="none" stroke="#444"/>"##,
            self.x0, self.y0, self.w, self.h
        );
        let _ = write!(
            svg,
            r##"<text x="{}" y="{}" font-size="15" text-anchor="middle">{title}</text>"##,
            self.x0 + self.w / 2.0,
            self.y0 - 10.0
        );
        let _ = write!(
            svg,
            r##"<text x="{}" y="{}" font-size="12" text-anchor="middle" transform="rotate(-90 {} {})">{ylabel}</text>"##,
            self.x0 - 58.0,
            self.y0 + self.h / 2.0,
            self.x0 - 58.0,
            self.y0 + self.h / 2.0
        );
        let _ = write!(
            svg,
            r##"<text x="{}" y="{}" font-size="12" text-anchor="middle">{xlabel}</text>"##,
            self.x0 + self.w / 2.0,
            self.y0 + self.h + 36.0
        );
        for i in 0..=4 {
            let f = i as f64 / 4.0;
            let x = self.xr.0 + f * (self.xr.1 - self.xr.0);
            let y = self.yr.0 + f * (self.yr.1 - self.yr.0);
            let _ = write!(
                svg,
                r##"<text x="{:.1}" y="{:.1}" font-size="11" text-anchor="middle">{:.*}</text>"##,
                self.px(x),
                self.y0 + self.h + 16.0,
                x_decimals,
                x
            );
            let _ = write!(
                svg,
                r##"<text x="{:.1}" y="{:.1}" font-size="11" text-anchor="end">{:.*}</text><line x1="{:.1}" x2="{:.1}" y1="{:.1}" y2="{:.1}" stroke="#ddd"/>"##,
                self.x0 - 6.0,
                self.py(y) + 4.0,
                y_decimals,
                y,
                self.x0,
                self.x0 + self.w,
                self.py(y),
                self.py(y)
            );
        }
    }

    fn band(&self, svg: &mut String, pts: &[(f64, f64, f64)], color: &str) {
        if pts.is_empty() {
            return;
        }
        let mut d = String::new();
        for (i, &(x, m, s)) in pts.iter().enumerate() {
            let _ = write!(
                d,
                "{}{:.1},{:.1} ",
                if i == 0 { "M" } else { "L" },
                self.px(x),
                self.py(m + s)
            );
        }
        for &(x, m, s) in pts.iter().rev() {
            let _ = write!(d, "L{:.1},{:.1} ", self.px(x), self.py(m - s));
        }
        let _ = write!(
            svg,
            r##"<path d="{d}Z" fill="{color}" fill-opacity="0.18" stroke="none"/>"##
        );
        self.line(
            svg,
            &pts.iter().map(|&(x, m, _)| (x, m)).collect::<Vec<_>>(),
            color,
            2.0,
        );
    }

    fn line(&self, svg: &mut String, pts: &[(f64, f64)], color: &str, width: f64) {
        let d: String = pts
            .iter()
            .enumerate()
            .map(|(i, &(x, y))| {
                format!(
                    "{}{:.1},{:.1} ",
                    if i == 0 { "M" } else { "L" },
                    self.px(x),
                    self.py(y)
                )
            })
            .collect();
        let _ = write!(
            svg,
            r##"<path d="{d}" fill="none" stroke="{color}" stroke-width="{width}"/>"##
        );
    }

    fn points(&self, svg: &mut String, pts: &[(f64, f64)], color: &str) {
        for &(x, y) in pts.iter().filter(|p| p.0.is_finite() && p.1.is_finite()) {
            let _ = write!(
                svg,
                r##"<circle cx="{:.1}" cy="{:.1}" r="2.5" fill="{color}" fill-opacity="0.7"/>"##,
                self.px(x),
                self.py(y)
            );
        }
    }
}

/// How a [`Series`] is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mark {
    /// A polyline through the points in order.
    Line,
    /// One dot per point (scatter).
    Points,
    /// Both.
    LinePoints,
}

/// One labelled set of (x, y) points.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Points (non-finite ones are skipped).
    pub points: Vec<(f64, f64)>,
    /// Style.
    pub mark: Mark,
}

/// One panel of a [`figure_svg`].
#[derive(Clone, Debug, PartialEq)]
pub struct XyPanel {
    /// Panel title.
    pub title: String,
    /// Axis labels.
    pub xlabel: String,
    /// Axis labels.
    pub ylabel: String,
    /// Drawn in order, coloured from one palette.
    pub series: Vec<Series>,
    /// Draw the y = x line (predicted-vs-actual plots), with equal axis ranges.
    pub diagonal: bool,
}

/// Tick decimals that keep a span's ticks distinct.
fn decimals(r: (f64, f64)) -> usize {
    let span = (r.1 - r.0).abs();
    if span >= 20.0 {
        0
    } else if span >= 2.0 {
        1
    } else if span >= 0.02 {
        3
    } else {
        5
    }
}

/// Escapes text for an SVG text node.
fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Panels side by side (420×300 each) with a title and one legend per panel: the generic
/// figure behind `bag eval`'s plots.
pub fn figure_svg(title: &str, panels: &[XyPanel]) -> String {
    let n = panels.len().max(1);
    let legend_rows = panels.iter().map(|p| p.series.len()).max().unwrap_or(0);
    let width = 520 * n + 40;
    let height = 400 + 18 * legend_rows;
    let mut svg = String::new();
    let _ = write!(
        svg,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" font-family="sans-serif"><rect width="100%" height="100%" fill="white"/>"##
    );
    let _ = write!(
        svg,
        r##"<text x="{}" y="22" font-size="17" text-anchor="middle">{}</text>"##,
        width / 2,
        esc(title)
    );
    for (i, p) in panels.iter().enumerate() {
        let pts = || p.series.iter().flat_map(|s| s.points.iter());
        let (mut xr, mut yr) = (range(pts().map(|q| q.0)), range(pts().map(|q| q.1)));
        if p.diagonal {
            let both = (xr.0.min(yr.0), xr.1.max(yr.1));
            (xr, yr) = (both, both);
        }
        let panel = Panel {
            x0: 80.0 + 520.0 * i as f64,
            y0: 50.0,
            w: 420.0,
            h: 300.0,
            xr,
            yr,
        };
        panel.frame_with(
            &mut svg,
            &esc(&p.title),
            &esc(&p.xlabel),
            &esc(&p.ylabel),
            decimals(xr),
            decimals(yr),
        );
        if p.diagonal {
            panel.line(&mut svg, &[(xr.0, xr.0), (xr.1, xr.1)], "#888", 1.0);
        }
        for (j, s) in p.series.iter().enumerate() {
            let color = COLORS[j % COLORS.len()];
            let finite: Vec<(f64, f64)> = s
                .points
                .iter()
                .copied()
                .filter(|q| q.0.is_finite() && q.1.is_finite())
                .collect();
            if matches!(s.mark, Mark::Line | Mark::LinePoints) && finite.len() > 1 {
                panel.line(&mut svg, &finite, color, 1.6);
            }
            if matches!(s.mark, Mark::Points | Mark::LinePoints) {
                panel.points(&mut svg, &finite, color);
            }
            let ly = 395.0 + 18.0 * j as f64;
            let _ = write!(
                svg,
                r##"<rect x="{}" y="{}" width="14" height="10" fill="{color}"/><text x="{}" y="{}" font-size="12">{}</text>"##,
                panel.x0,
                ly - 9.0,
                panel.x0 + 20.0,
                ly,
                esc(&s.label)
            );
        }
    }
    svg.push_str("</svg>\n");
    svg
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad, hi + pad)
}

/// Draws the two panels for `runs` (grouped by label) and returns the SVG text.
pub fn learning_curves_svg(runs: &[RunCurves], title: &str) -> String {
    let mut groups: BTreeMap<&str, Vec<&RunCurves>> = BTreeMap::new();
    for r in runs {
        groups.entry(&r.label).or_default().push(r);
    }
    let stats: Vec<(&str, Band)> = groups
        .iter()
        .map(|(label, rs)| {
            (
                *label,
                mean_std(&rs.iter().map(|r| &r.eval[..]).collect::<Vec<_>>()),
            )
        })
        .collect();
    let all_x = runs
        .iter()
        .flat_map(|r| r.eval.iter().chain(&r.gamma).map(|p| p.0));
    // From 0 to the last step, unpadded, so that the ticks fall on round step counts.
    let last = all_x.filter(|x| x.is_finite()).fold(0.0, f64::max);
    let xr = (0.0, if last > 0.0 { last } else { 1.0 });
    let ret = Panel {
        x0: 80.0,
        y0: 50.0,
        w: 420.0,
        h: 300.0,
        xr,
        yr: range(
            stats
                .iter()
                .flat_map(|(_, s)| s.iter().flat_map(|&(_, m, sd)| [m - sd, m + sd])),
        ),
    };
    let gam = Panel {
        x0: 600.0,
        y0: 50.0,
        w: 420.0,
        h: 300.0,
        xr,
        yr: range(runs.iter().flat_map(|r| r.gamma.iter().map(|p| p.1))),
    };
    // The legend starts under the panels, one line per group.
    let height = 440.0_f64.max(395.0 + 18.0 * groups.len() as f64);
    let mut svg = String::new();
    let _ = write!(
        svg,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="1060" height="{height}" font-family="sans-serif"><rect width="100%" height="100%" fill="white"/>"##
    );
    let _ = write!(
        svg,
        r##"<text x="530" y="22" font-size="17" text-anchor="middle">{title}</text>"##
    );
    ret.frame(
        &mut svg,
        "evaluation return (mean ± std over seeds)",
        "return",
        0,
    );
    gam.frame(&mut svg, "discount γ_H", "γ", 4);
    for (i, ((label, s), rs)) in stats.iter().zip(groups.values()).enumerate() {
        let color = COLORS[i % COLORS.len()];
        ret.band(&mut svg, s, color);
        for r in rs {
            gam.line(&mut svg, &r.gamma, color, 1.2);
        }
        let ly = 395.0 + 18.0 * i as f64;
        let _ = write!(
            svg,
            r##"<rect x="80" y="{}" width="14" height="10" fill="{color}"/><text x="100" y="{}" font-size="12">{label} ({} runs)</text>"##,
            ly - 9.0,
            ly,
            rs.len()
        );
    }
    svg.push_str("</svg>\n");
    svg
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_std_use_only_steps_shared_by_all_runs() {
        let a = [(0.0, 1.0), (10.0, 3.0)];
        let b = [(0.0, 3.0), (10.0, 3.0), (20.0, 9.0)];
        let s = mean_std(&[&a, &b]);
        assert_eq!(s, vec![(0.0, 2.0, 1.0), (10.0, 3.0, 0.0)]);
    }

    #[test]
    fn tqc_runs_are_grouped_by_their_fixed_gamma() {
        let tqc = serde_json::json!({"algo": "tqc", "final_gamma": 0.97});
        let eg = serde_json::json!({"algo": "eg-tqc", "final_gamma": 0.9712});
        assert_eq!(run_label(&tqc).as_deref(), Some("tqc γ=0.97"));
        assert_eq!(run_label(&eg).as_deref(), Some("eg-tqc"));
        assert_eq!(run_label(&serde_json::json!({})), None);
    }

    #[test]
    fn the_figure_grows_to_hold_every_legend_entry() {
        let runs: Vec<RunCurves> = (0..5)
            .map(|i| RunCurves {
                label: format!("algo {i}"),
                eval: vec![(0.0, 1.0), (100.0, 2.0)],
                gamma: vec![(0.0, 0.98)],
            })
            .collect();
        let svg = learning_curves_svg(&runs, "t");
        // The last entry's baseline is at 395 + 18 * 4 = 467, with a line of margin below.
        assert!(svg.contains(r#"height="485""#), "{}", &svg[..200]);
        assert!(svg.contains("algo 4 (1 runs)"));
        // Ticks on round steps: 0, 25, 50, 75, 100.
        assert!(svg.contains(">25</text>") && svg.contains(">100</text>"));
    }

    #[test]
    fn until_keeps_the_common_part() {
        let run = RunCurves {
            label: "x".into(),
            eval: vec![(1.0, 1.0), (2.0, 2.0), (3.0, 3.0)],
            gamma: vec![(1.0, 0.98), (3.0, 0.97)],
        }
        .until(2.0);
        assert_eq!(run.eval, [(1.0, 1.0), (2.0, 2.0)]);
        assert_eq!(run.gamma, [(1.0, 0.98)]);
    }

    #[test]
    fn figure_draws_every_series_and_escapes_labels() {
        let svg = figure_svg(
            "a & b",
            &[
                XyPanel {
                    title: "returns".into(),
                    xlabel: "episode".into(),
                    ylabel: "return".into(),
                    series: vec![Series {
                        label: "<ep>".into(),
                        points: vec![(0.0, 1.0), (1.0, f64::NAN), (2.0, 3.0)],
                        mark: Mark::LinePoints,
                    }],
                    diagonal: false,
                },
                XyPanel {
                    title: "calibration".into(),
                    xlabel: "actual".into(),
                    ylabel: "predicted".into(),
                    series: vec![Series {
                        label: "Z".into(),
                        points: vec![(0.0, 0.5), (1.0, 1.5)],
                        mark: Mark::Points,
                    }],
                    diagonal: true,
                },
            ],
        );
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("a &amp; b") && svg.contains("&lt;ep&gt;"));
        // 2 finite dots in the first panel, 2 in the second; NaN skipped.
        assert_eq!(svg.matches("<circle").count(), 4);
        assert!(svg.contains(r#"width="1080""#));
    }

    #[test]
    fn svg_has_one_band_per_algorithm_and_a_legend() {
        let run = |label: &str, y: f64| RunCurves {
            label: label.into(),
            eval: vec![(1000.0, y), (2000.0, y + 10.0)],
            gamma: vec![(1000.0, 0.98), (2000.0, 0.979)],
        };
        let svg = learning_curves_svg(
            &[
                run("eg-tqc", -200.0),
                run("eg-tqc", -180.0),
                run("tqc", -300.0),
            ],
            "t",
        );
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert_eq!(svg.matches("fill-opacity").count(), 2);
        assert!(svg.contains("eg-tqc (2 runs)") && svg.contains("tqc (1 runs)"));
    }
}
