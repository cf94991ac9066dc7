//! Generic figures of x/y panels side by side, each with its own legend: the plots of
//! `bag eval`'s report.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::chart::{self, Axes, Draw, LegendLayout, PlotError};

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

/// What a panel's y axis shows.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum YAxis {
    /// A linear axis over the data, padded, with round ticks.
    #[default]
    Values,
    /// A rate: always [0, 1], whatever the data (a lone tick "1" says nothing when every
    /// episode succeeded).
    Rate,
    /// One row per name, the first at the top: series place their points at y = 0, −1, −2, …
    /// and the axis names them (variants of a study, not their indices).
    Categories(Vec<String>),
}

/// One panel of a [`Figure`].
#[derive(Clone, Debug, PartialEq)]
pub struct XyPanel {
    /// Panel title.
    pub title: String,
    /// X axis label.
    pub xlabel: String,
    /// Y axis label.
    pub ylabel: String,
    /// Drawn in order, coloured from one palette.
    pub series: Vec<Series>,
    /// Draw the y = x line (predicted-vs-actual plots), with equal axis ranges.
    pub diagonal: bool,
    /// The y axis' kind.
    pub y_axis: YAxis,
}

/// Panels side by side under a title, each with its legend below it. An axis whose values
/// are all whole numbers (episode indices, lengths) gets whole-number ticks only.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// Figure title.
    pub title: String,
    /// Left to right.
    pub panels: Vec<XyPanel>,
}

/// Width of one panel's column, pixels.
const PANEL_W: u32 = 540;
/// Height of a panel (caption, plot and tick labels), pixels.
const PANEL_H: u32 = 380;
/// Height of the figure title band.
const TITLE_H: u32 = 34;
/// Free pixels left and right of a legend.
const INSET: u32 = 80;
/// The y range of a rate: [0, 1] with room for the markers at both ends.
const RATE_RANGE: (f64, f64) = (-0.03, 1.03);

impl Figure {
    /// The figure as SVG text.
    ///
    /// # Errors
    /// [`PlotError`] from the drawing backend.
    pub fn svg(&self) -> Result<String, PlotError> {
        chart::render_svg(self)
    }

    /// The figure as PNG bytes (same size as the SVG; text drawn with the embedded font).
    ///
    /// # Errors
    /// [`PlotError`] from the drawing backend or the encoder.
    pub fn png(&self) -> Result<Vec<u8>, PlotError> {
        chart::render_png(self)
    }

    /// Writes `stem.svg` and `stem.png` into `dir`.
    ///
    /// # Errors
    /// See [`Figure::svg`], [`Figure::png`]; [`PlotError::Io`] when a file cannot be written.
    pub fn write_svg_and_png(&self, dir: &Path, stem: &str) -> Result<(), PlotError> {
        chart::write(&dir.join(format!("{stem}.svg")), self.svg()?.as_bytes())?;
        chart::write(&dir.join(format!("{stem}.png")), &self.png()?)
    }

    fn legends(&self) -> Vec<LegendLayout> {
        self.panels
            .iter()
            .map(|p| {
                let labels: Vec<String> = p.series.iter().map(|s| s.label.clone()).collect();
                LegendLayout::new(&labels, PANEL_W, INSET)
            })
            .collect()
    }
}

/// Finite points of a series.
fn finite(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    points
        .iter()
        .copied()
        .filter(|q| q.0.is_finite() && q.1.is_finite())
        .collect()
}

/// Whether every finite value is a whole number (and there is one).
fn integers(values: impl Iterator<Item = f64>) -> bool {
    let mut any = false;
    for v in values.filter(|v| v.is_finite()) {
        if v.fract() != 0.0 {
            return false;
        }
        any = true;
    }
    any
}

impl Draw for Figure {
    fn size(&self) -> (u32, u32) {
        let n = self.panels.len().max(1) as u32;
        let legend = self.legends().iter().map(LegendLayout::height).max();
        (PANEL_W * n, TITLE_H + PANEL_H + legend.unwrap_or(0) + 8)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError> {
        let (w, _) = self.size();
        let title = chart::fit_text(&self.title, 17.0, w.saturating_sub(20));
        let title_style = chart::text(17.0).pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Center,
            plotters::style::text_anchor::VPos::Center,
        ));
        root.draw(&Text::new(
            title,
            (w as i32 / 2, TITLE_H as i32 / 2 + 2),
            title_style,
        ))
        .map_err(chart::draw_err)?;
        let body = root.margin(TITLE_H, 0, 0, 0);
        let columns = body.split_evenly((1, self.panels.len().max(1)));
        for ((p, column), legend) in self.panels.iter().zip(&columns).zip(self.legends()) {
            let (plot, below) = column.split_vertically(PANEL_H);
            draw_panel(p, &plot)?;
            let colors: Vec<RGBColor> = (0..p.series.len()).map(chart::color).collect();
            legend.draw(&below, &colors, INSET)?;
        }
        Ok(())
    }
}

/// One panel: frame, optional diagonal, then each series.
fn draw_panel<DB: DrawingBackend>(
    p: &XyPanel,
    area: &DrawingArea<DB, Shift>,
) -> Result<(), PlotError> {
    let pts = || p.series.iter().flat_map(|s| s.points.iter());
    let (mut x, mut y) = (
        chart::padded_range(pts().map(|q| q.0)),
        chart::padded_range(pts().map(|q| q.1)),
    );
    if p.diagonal {
        let both = (x.0.min(y.0), x.1.max(y.1));
        (x, y) = (both, both);
    }
    let names = match &p.y_axis {
        YAxis::Values => None,
        YAxis::Rate => {
            y = RATE_RANGE;
            None
        }
        YAxis::Categories(names) => {
            y = (-(names.len() as f64) + 0.5, 0.5);
            Some(names.as_slice())
        }
    };
    let (mut x_integer, mut y_integer) =
        (integers(pts().map(|q| q.0)), integers(pts().map(|q| q.1)));
    if p.diagonal {
        // One scale for both axes.
        (x_integer, y_integer) = (x_integer && y_integer, x_integer && y_integer);
    }
    if p.y_axis == YAxis::Rate {
        // 0/1 outcomes are whole numbers, yet a rate's ticks are fractions.
        y_integer = false;
    }
    let axes = Axes {
        title: &p.title,
        xlabel: &p.xlabel,
        ylabel: &p.ylabel,
        x,
        y,
        x_integer,
        y_integer,
        y_names: names,
    };
    let mut chart = chart::panel(area, &axes)?;
    if p.diagonal {
        chart
            .draw_series(LineSeries::new(
                [(x.0, x.0), (x.1, x.1)],
                RGBColor(0x88, 0x88, 0x88),
            ))
            .map_err(chart::draw_err)?;
    }
    for (j, s) in p.series.iter().enumerate() {
        let color = chart::color(j);
        let points = finite(&s.points);
        if matches!(s.mark, Mark::Line | Mark::LinePoints) && points.len() > 1 {
            chart
                .draw_series(LineSeries::new(
                    points.iter().copied(),
                    color.stroke_width(2),
                ))
                .map_err(chart::draw_err)?;
        }
        if matches!(s.mark, Mark::Points | Mark::LinePoints) {
            let dot = color.mix(0.7).filled();
            chart
                .draw_series(points.iter().map(|&q| Circle::new(q, 3, dot)))
                .map_err(chart::draw_err)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_panels() -> Figure {
        Figure {
            title: "a & b".into(),
            panels: vec![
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
                    y_axis: YAxis::Values,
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
                    y_axis: YAxis::Values,
                },
            ],
        }
    }

    #[test]
    fn a_category_axis_names_its_rows_and_a_rate_axis_spans_zero_to_one() {
        let row = |label: &str, y: f64| Series {
            label: label.into(),
            points: vec![(0.2, y), (0.4, y)],
            mark: Mark::LinePoints,
        };
        let figure = |y_axis, series| Figure {
            title: "t".into(),
            panels: vec![XyPanel {
                title: "p".into(),
                xlabel: "score".into(),
                ylabel: "variant".into(),
                series,
                diagonal: false,
                y_axis,
            }],
        };
        let names = vec!["eg-tqc".to_string(), "tqc-0.97".to_string()];
        let svg = figure(
            YAxis::Categories(names),
            vec![row("first", 0.0), row("second", -1.0)],
        )
        .svg()
        .unwrap();
        let label = |svg: &str, text: &str| svg.contains(&format!(">\n{text}\n</text>"));
        assert!(label(&svg, "eg-tqc") && label(&svg, "tqc-0.97"), "{svg}");
        assert!(!label(&svg, "-1"), "row indices are not labels");
        // Every episode a success: the axis still reads 0 … 1, not a lone "1".
        let svg = figure(YAxis::Rate, vec![row("success", 1.0)])
            .svg()
            .unwrap();
        assert!(
            label(&svg, "0") && label(&svg, "0.4") && label(&svg, "1.0"),
            "{svg}"
        );
    }

    #[test]
    fn figure_draws_every_series_and_escapes_labels() {
        let svg = two_panels().svg().unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("a &amp; b") && svg.contains("&lt;ep&gt;"));
        // 2 finite dots in the first panel, 2 in the second; NaN skipped.
        assert_eq!(svg.matches("<circle").count(), 4);
        assert!(svg.contains(r#"width="1080""#), "{}", &svg[..200]);
        // Episode indices and whole returns are counts: whole-number ticks only, though
        // the padded range -0.1..2.1 would hold 0.5 steps.
        let mut first = two_panels();
        first.panels.truncate(1);
        let ticks = super::super::tests::tick_labels(&first.svg().unwrap());
        assert_eq!(ticks, ["1", "2", "3", "0", "1", "2"]);
    }

    #[test]
    fn png_has_the_svg_size_and_text_pixels() {
        let fig = two_panels();
        let png = fig.png().unwrap();
        let (w, h, rgb) = super::super::tests::decode(&png);
        assert_eq!((w, h), fig.size());
        // Text is drawn: the title row holds dark anti-aliased glyph pixels.
        let title_row = &rgb[(17 * w as usize) * 3..(18 * w as usize) * 3];
        assert!(title_row.chunks(3).any(|p| p[0] < 100), "no title glyphs");
    }
}
