//! Figures drawn with plotters: learning curves of training runs (evaluation return, mean ±
//! std over the runs of each algorithm, like the paper's Figure 3, and the γ_H trace), and the
//! generic x/y [`Figure`]s of `bag eval`'s report.
//!
//! Each figure renders to SVG (text as `<text>`, for browsers) or to PNG (plotters' bitmap
//! backend). Both lay text out with the DejaVu Sans subset embedded in the binary, which also
//! draws the PNG's glyphs: no system font is read.

mod bitmap;
mod chart;
mod figure;

use std::collections::BTreeMap;
use std::path::Path;

use egtqc_core::metrics::{read_records, Record};
use egtqc_core::trainer::TrainSummary;
use egtqc_summary::RunDir;
use plotters::coord::Shift;
use plotters::prelude::*;

pub use chart::{nice_ticks, PlotError, Ticks};
use chart::{Axes, Draw, LegendLayout};
pub use figure::{Figure, Mark, Series, XyPanel, YAxis};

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
fn run_label(summary: &TrainSummary) -> String {
    match summary.algo.as_str() {
        "tqc" => format!("tqc γ={}", summary.final_gamma),
        algo => algo.to_string(),
    }
}

/// Reads a run directory's `metrics.jsonl` and its legend group from `summary.json`, read as
/// the trainer's [`TrainSummary`] (falling back to the directory name for a run without one,
/// still training, and, with a warning, for a summary that does not read).
///
/// # Errors
/// The metrics file cannot be read.
pub fn load_run(dir: &Path) -> std::io::Result<RunCurves> {
    let run = RunDir::new(dir);
    let (records, _) = read_records(&run.metrics())?;
    let path = run.summary();
    let summary = std::fs::read_to_string(&path).ok().and_then(|s| {
        serde_json::from_str::<TrainSummary>(&s)
            .map_err(|e| {
                tracing::warn!(
                    "{}: not a run summary ({e}); labelled by its folder",
                    path.display()
                )
            })
            .ok()
    });
    let label = summary.as_ref().map(run_label).unwrap_or_else(|| {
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

/// The learning-curve figure: two panels and one legend below both.
struct LearningCurves<'a> {
    title: &'a str,
    /// Legend groups in label order, each with its runs.
    groups: Vec<(&'a str, Vec<&'a RunCurves>)>,
    legend: LegendLayout,
}

/// Figure width, pixels.
const WIDTH: u32 = 1060;
/// Title band height.
const TITLE_H: u32 = 34;
/// Panel height (caption, plot, tick and axis labels).
const PANEL_H: u32 = 380;
/// Free pixels left and right of the legend.
const INSET: u32 = 80;

impl<'a> LearningCurves<'a> {
    fn new(runs: &'a [RunCurves], title: &'a str) -> Self {
        let mut by_label: BTreeMap<&str, Vec<&RunCurves>> = BTreeMap::new();
        for r in runs {
            by_label.entry(&r.label).or_default().push(r);
        }
        let groups: Vec<(&str, Vec<&RunCurves>)> = by_label.into_iter().collect();
        let labels: Vec<String> = groups
            .iter()
            .map(|(label, rs)| {
                let n = rs.len();
                format!("{label} ({n} run{})", if n == 1 { "" } else { "s" })
            })
            .collect();
        Self {
            title,
            groups,
            legend: LegendLayout::new(&labels, WIDTH, INSET),
        }
    }

    /// Steps from 0 to the last one drawn (unpadded: the ticks fall on round step counts).
    fn x_range(&self) -> (f64, f64) {
        let last = self
            .groups
            .iter()
            .flat_map(|(_, rs)| rs.iter())
            .flat_map(|r| r.eval.iter().chain(&r.gamma).map(|p| p.0))
            .filter(|x| x.is_finite())
            .fold(0.0, f64::max);
        (0.0, if last > 0.0 { last } else { 1.0 })
    }

    fn draw_returns<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        bands: &[Band],
    ) -> Result<(), PlotError> {
        let y = chart::padded_range(
            bands
                .iter()
                .flat_map(|b| b.iter().flat_map(|&(_, m, sd)| [m - sd, m + sd])),
        );
        let axes = Axes {
            title: "evaluation return (mean ± std over seeds)",
            xlabel: "environment steps",
            ylabel: "return",
            x: self.x_range(),
            y,
            x_integer: true,
            y_integer: false,
            y_names: None,
        };
        let mut c = chart::panel(area, &axes)?;
        for (i, band) in bands.iter().enumerate().filter(|(_, b)| !b.is_empty()) {
            let color = chart::color(i);
            let outline: Vec<(f64, f64)> = band
                .iter()
                .map(|&(x, m, sd)| (x, m + sd))
                .chain(band.iter().rev().map(|&(x, m, sd)| (x, m - sd)))
                .collect();
            c.draw_series(std::iter::once(Polygon::new(
                outline,
                color.mix(0.18).filled(),
            )))
            .map_err(chart::draw_err)?;
            let mean = band.iter().map(|&(x, m, _)| (x, m));
            c.draw_series(LineSeries::new(mean, color.stroke_width(2)))
                .map_err(chart::draw_err)?;
        }
        Ok(())
    }

    fn draw_gamma<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
    ) -> Result<(), PlotError> {
        let runs = || {
            self.groups
                .iter()
                .enumerate()
                .flat_map(|(i, (_, rs))| rs.iter().map(move |r| (i, r)))
        };
        let axes = Axes {
            title: "discount γ_H",
            xlabel: "environment steps",
            ylabel: "γ_H",
            x: self.x_range(),
            y: chart::padded_range(runs().flat_map(|(_, r)| r.gamma.iter().map(|p| p.1))),
            x_integer: true,
            y_integer: false,
            y_names: None,
        };
        let mut c = chart::panel(area, &axes)?;
        for (i, r) in runs() {
            let pts = r
                .gamma
                .iter()
                .copied()
                .filter(|p| p.0.is_finite() && p.1.is_finite());
            c.draw_series(LineSeries::new(pts, chart::color(i).stroke_width(2)))
                .map_err(chart::draw_err)?;
        }
        Ok(())
    }
}

impl Draw for LearningCurves<'_> {
    fn size(&self) -> (u32, u32) {
        (WIDTH, TITLE_H + PANEL_H + self.legend.height() + 8)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError> {
        let title = chart::fit_text(self.title, 17.0, WIDTH - 20);
        let style = chart::text(17.0).pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Center,
            plotters::style::text_anchor::VPos::Center,
        ));
        root.draw(&Text::new(
            title,
            (WIDTH as i32 / 2, TITLE_H as i32 / 2 + 2),
            style,
        ))
        .map_err(chart::draw_err)?;
        let (panels, legend) = root.margin(TITLE_H, 0, 0, 0).split_vertically(PANEL_H);
        let (left, right) = panels.split_horizontally(WIDTH / 2);
        let bands: Vec<Band> = self
            .groups
            .iter()
            .map(|(_, rs)| mean_std(&rs.iter().map(|r| &r.eval[..]).collect::<Vec<_>>()))
            .collect();
        self.draw_returns(&left, &bands)?;
        self.draw_gamma(&right)?;
        let colors: Vec<RGBColor> = (0..self.groups.len()).map(chart::color).collect();
        self.legend.draw(&legend, &colors, INSET)
    }
}

/// The two learning-curve panels for `runs` (grouped by label) as SVG text.
///
/// # Errors
/// [`PlotError`] from the drawing backend.
pub fn learning_curves_svg(runs: &[RunCurves], title: &str) -> Result<String, PlotError> {
    chart::render_svg(&LearningCurves::new(runs, title))
}

/// The same figure as [`learning_curves_svg`], as PNG bytes.
///
/// # Errors
/// [`PlotError`] from the drawing backend or the encoder.
pub fn learning_curves_png(runs: &[RunCurves], title: &str) -> Result<Vec<u8>, PlotError> {
    chart::render_png(&LearningCurves::new(runs, title))
}

/// Writes the learning curves to `path`: PNG when it ends in `.png`, SVG otherwise.
///
/// # Errors
/// See [`learning_curves_svg`]; [`PlotError::Io`] when the file cannot be written.
pub fn write_learning_curves(
    runs: &[RunCurves],
    title: &str,
    path: &Path,
) -> Result<(), PlotError> {
    let bytes = if path.extension().is_some_and(|e| e == "png") {
        learning_curves_png(runs, title)?
    } else {
        learning_curves_svg(runs, title)?.into_bytes()
    };
    chart::write(path, &bytes)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The text of every `<text>` element of an SVG, with its `x`, `y` and `text-anchor`.
    pub(crate) fn texts(svg: &str) -> Vec<(f64, f64, String, String)> {
        let attr = |tag: &str, name: &str| -> String {
            let key = format!(" {name}=\"");
            tag.find(&key).map_or(String::new(), |i| {
                let rest = &tag[i + key.len()..];
                rest[..rest.find('"').unwrap()].to_string()
            })
        };
        svg.split("<text")
            .skip(1)
            .map(|part| {
                let (tag, rest) = part.split_once('>').unwrap();
                let body = rest.split("</text>").next().unwrap().trim().to_string();
                let num = |n: &str| attr(tag, n).parse::<f64>().unwrap_or(f64::NAN);
                (num("x"), num("y"), attr(tag, "text-anchor"), body)
            })
            .collect()
    }

    /// The texts that read as tick values.
    pub(crate) fn tick_labels(svg: &str) -> Vec<String> {
        texts(svg)
            .into_iter()
            .filter(|t| tick_value(&t.3).is_some())
            .map(|t| t.3)
            .collect()
    }

    fn tick_value(s: &str) -> Option<f64> {
        let (num, unit) = match s.strip_suffix('k') {
            Some(n) => (n, 1e3),
            None => s.strip_suffix('M').map_or((s, 1.0), |n| (n, 1e6)),
        };
        num.parse::<f64>().ok().map(|v| v * unit)
    }

    /// Tick values of each axis of an SVG: y labels share their x (anchored at the end), x
    /// labels their y (centred).
    fn axes_ticks(svg: &str) -> Vec<Vec<f64>> {
        let mut axes: BTreeMap<(bool, i64), Vec<f64>> = BTreeMap::new();
        for (x, y, anchor, body) in texts(svg) {
            if let Some(v) = tick_value(&body) {
                // (x labels: y, and which panel.)
                let key = if anchor == "end" {
                    (true, x as i64)
                } else {
                    (false, y as i64 * 2 + i64::from(x > f64::from(WIDTH / 2)))
                };
                axes.entry(key).or_default().push(v);
            }
        }
        axes.into_values().collect()
    }

    /// PNG bytes → (width, height, RGB pixels).
    pub(crate) fn decode(png: &[u8]) -> (u32, u32, Vec<u8>) {
        let mut reader = png::Decoder::new(std::io::Cursor::new(png))
            .read_info()
            .unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgb);
        buf.truncate(info.buffer_size());
        (info.width, info.height, buf)
    }

    fn run(label: &str, y: f64) -> RunCurves {
        RunCurves {
            label: label.into(),
            eval: vec![
                (0.0, y - 3.1),
                (1000.0, y),
                (2000.0, y + 10.7),
                (3000.0, y + 31.3),
            ],
            gamma: vec![(0.0, 0.99), (1500.0, 0.9837), (3000.0, 0.9712)],
        }
    }

    #[test]
    fn mean_and_std_use_only_steps_shared_by_all_runs() {
        let a = [(0.0, 1.0), (10.0, 3.0)];
        let b = [(0.0, 3.0), (10.0, 3.0), (20.0, 9.0)];
        let s = mean_std(&[&a, &b]);
        assert_eq!(s, vec![(0.0, 2.0, 1.0), (10.0, 3.0, 0.0)]);
    }

    /// A summary as the trainer writes it (only `algo` and `final_gamma` matter here).
    fn summary(algo: &str, final_gamma: f64) -> TrainSummary {
        let json = serde_json::json!({
            "task": "pendulum", "algo": algo, "seed": 0, "steps": 100, "updates": 0,
            "wall_s": 1.0, "final_eval_mean_return": -1.0, "best_eval_mean_return": -1.0,
            "final_gamma": final_gamma, "final_alpha": 0.1,
        });
        serde_json::from_value(json).expect("a trainer's summary")
    }

    #[test]
    fn tqc_runs_are_grouped_by_their_fixed_gamma() {
        assert_eq!(run_label(&summary("tqc", 0.97)), "tqc γ=0.97");
        assert_eq!(run_label(&summary("eg-tqc", 0.9712)), "eg-tqc");
    }

    /// A run folder whose summary.json is not the trainer's (a key missing) is labelled by its
    /// folder, as one still training is.
    #[test]
    fn a_summary_that_does_not_read_falls_back_to_the_folder() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("my-run");
        std::fs::create_dir(&dir).unwrap();
        let run = RunDir::new(&dir);
        std::fs::write(run.metrics(), "").unwrap();
        std::fs::write(run.summary(), r#"{"algo": "tqc"}"#).unwrap();
        assert_eq!(load_run(&dir).unwrap().label, "my-run");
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
    fn svg_has_one_band_per_algorithm_and_a_legend() {
        let svg = learning_curves_svg(
            &[
                run("eg-tqc", -200.0),
                run("eg-tqc", -180.0),
                run("tqc γ=0.99", -300.0),
            ],
            "t",
        )
        .unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert_eq!(svg.matches("<polygon").count(), 2);
        assert!(svg.contains("eg-tqc (2 runs)") && svg.contains("tqc γ=0.99 (1 run)"));
        assert!(svg.contains("discount γ_H"));
    }

    #[test]
    fn the_ticks_in_the_svg_are_round() {
        let runs = [
            run("eg-tqc", -1234.5),
            run("eg-tqc", -1201.25),
            run("tqc γ=0.97", -987.6),
        ];
        let svg = learning_curves_svg(&runs, "t").unwrap();
        let axes = axes_ticks(&svg);
        // Two panels, two axes each.
        assert_eq!(axes.len(), 4, "{axes:?}");
        for ticks in &axes {
            assert!(ticks.len() >= 3, "{ticks:?}");
            let step = ticks[1] - ticks[0];
            let mantissa = step / 10f64.powf(step.log10().floor());
            assert!(
                [1.0, 2.0, 2.5, 5.0]
                    .iter()
                    .any(|m| (m - mantissa).abs() < 1e-6),
                "step {step} of {ticks:?}"
            );
            for w in ticks.windows(2) {
                assert!((w[1] - w[0] - step).abs() < step * 1e-6, "{ticks:?}");
            }
            for v in ticks {
                let k = v / step;
                assert!(
                    (k - k.round()).abs() < 1e-6,
                    "{v} is not a multiple of {step}"
                );
            }
        }
        // The step axes run 0, 500, …, 3000 steps.
        assert!(
            axes.iter().any(|t| t[..3] == [0.0, 500.0, 1000.0]),
            "{axes:?}"
        );
    }

    #[test]
    fn the_figure_grows_to_hold_every_legend_entry() {
        let runs: Vec<RunCurves> = (0..6)
            .map(|i| RunCurves {
                label: format!("tqc γ=0.9{i}"),
                ..run("", -100.0 * i as f64)
            })
            .collect();
        let one = LearningCurves::new(&runs[..1], "t");
        let six = LearningCurves::new(&runs, "t");
        assert!(
            six.legend.rows >= 2 && six.size().1 > one.size().1,
            "{:?}",
            six.legend
        );
        let svg = learning_curves_svg(&runs, "t").unwrap();
        let (_, h) = six.size();
        for i in 0..6 {
            let label = format!("tqc γ=0.9{i} (1 run)");
            let t = texts(&svg)
                .into_iter()
                .find(|t| t.3 == label)
                .expect(&label);
            assert!(
                t.1 > (TITLE_H + PANEL_H) as f64 && t.1 + 10.0 < h as f64,
                "{t:?}"
            );
        }
    }

    #[test]
    fn png_is_the_svg_figure_with_text() {
        let runs = [run("eg-tqc", -200.0), run("tqc γ=0.99", -300.0)];
        let png = learning_curves_png(&runs, "EG-TQC vs TQC").unwrap();
        let (w, h, rgb) = decode(&png);
        assert_eq!((w, h), LearningCurves::new(&runs, "").size());
        let svg = learning_curves_svg(&runs, "EG-TQC vs TQC").unwrap();
        assert!(
            svg.contains(&format!("width=\"{w}\" height=\"{h}\"")),
            "{}",
            &svg[..120]
        );
        // Band colours and dark text both occur.
        let px = |p: &[u8]| (p[0], p[1], p[2]);
        assert!(rgb.chunks(3).any(|p| px(p) == (0xd6, 0x27, 0x28)));
        assert!(
            rgb.chunks(3)
                .filter(|p| p[0] < 80 && p[1] < 80 && p[2] < 80)
                .count()
                > 2000
        );
    }
}
