//! What every figure shares: the embedded font, round axis ticks, one panel's axes, legends
//! that wrap into rows, and the two outputs (SVG text, PNG bytes).

use std::sync::OnceLock;

use std::ops::Range;

use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use thiserror::Error;

/// Why a figure could not be drawn or written.
#[derive(Debug, Error)]
pub enum PlotError {
    /// The embedded font did not load (a broken build).
    #[error("the embedded figure font does not parse")]
    Font,
    /// Drawing failed in the plotting backend.
    #[error("drawing: {0}")]
    Draw(String),
    /// PNG encoding failed.
    #[error("PNG encoding: {0}")]
    Encode(String),
    /// Writing a file failed.
    #[error("{path}")]
    Io {
        /// File.
        path: std::path::PathBuf,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
}

/// DejaVu Sans, cut down to Latin, Greek, punctuation, arrows and math (see fonts/README.md).
pub(crate) const FONT: &[u8] = include_bytes!("../../fonts/DejaVuSans-subset.ttf");

/// The family every text of a figure asks for; the SVG names it for the viewer too.
pub(crate) const FAMILY: &str = "sans-serif";

/// Registers the embedded font as [`FAMILY`] (once per process): text layout for both
/// outputs and the glyphs of the PNG come from it, never from the system.
pub(crate) fn font_ready() -> Result<(), PlotError> {
    static READY: OnceLock<bool> = OnceLock::new();
    let ok = *READY
        .get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    if ok {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}

/// Text style of a figure: the embedded family at `size` (plotters' size: the font's
/// ascent-to-descent height in pixels).
pub(crate) fn text(size: f64) -> TextStyle<'static> {
    (FAMILY, size).into_font().into()
}

/// Width in pixels of `s` drawn at `size`.
pub(crate) fn text_width(s: &str, size: f64) -> u32 {
    (FAMILY, size)
        .into_font()
        .box_size(s)
        .map_or(s.chars().count() as u32 * size as u32 / 2, |(w, _)| w)
}

/// `s`, or its start with "…" when it is wider than `max` pixels at `size`.
pub(crate) fn fit_text(s: &str, size: f64, max: u32) -> String {
    if text_width(s, size) <= max {
        return s.to_string();
    }
    let chars: Vec<char> = s.chars().collect();
    let mut n = chars.len();
    while n > 0 {
        n -= 1;
        let t: String = chars[..n].iter().chain(['…'].iter()).collect();
        if text_width(&t, size) <= max {
            return t;
        }
    }
    "…".into()
}

/// Series colours (matplotlib's "tab10", red first as in the paper's figures; all ten, so
/// that a figure of three seeds in three roles plus its reference lines repeats none).
pub(crate) const PALETTE: [RGBColor; 10] = [
    RGBColor(0xd6, 0x27, 0x28),
    RGBColor(0x1f, 0x77, 0xb4),
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0x94, 0x67, 0xbd),
    RGBColor(0xff, 0x7f, 0x0e),
    RGBColor(0x8c, 0x56, 0x4b),
    RGBColor(0xe3, 0x77, 0xc2),
    RGBColor(0x17, 0xbe, 0xcf),
    RGBColor(0x7f, 0x7f, 0x7f),
    RGBColor(0xbc, 0xbd, 0x22),
];

/// The colour of series `i`.
pub(crate) fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Axis ticks: `values` are the multiples of `step` within a range.
#[derive(Clone, Debug, PartialEq)]
pub struct Ticks {
    /// 1, 2, 2.5 or 5 × 10^k.
    pub step: f64,
    /// Decimals that write every value of this step exactly (0 for 10, 1 for 0.5, 2 for 0.25).
    pub decimals: usize,
    /// Increasing, each a whole multiple of `step`, rounded to `decimals`.
    pub values: Vec<f64>,
}

impl Ticks {
    /// The text of tick `v`: as many decimals as the step needs, large magnitudes with a k or
    /// M suffix (250000 → "250k", 1500000 → "1.5M"), zero as "0".
    pub fn label(&self, v: f64) -> String {
        let top = self.values.iter().fold(0.0f64, |m, t| m.max(t.abs()));
        let (shift, suffix) = if top >= 1e6 {
            (6, "M")
        } else if top >= 1e4 {
            (3, "k")
        } else {
            (0, "")
        };
        if v.abs() < self.step * 1e-6 {
            return "0".into();
        }
        let (mantissa, exp) = split_step(self.step);
        let e = exp - shift;
        let decimals = ((-e).max(0) + i32::from(mantissa == 2.5 && e <= 0)) as usize;
        // + 0.0 turns a rounded −0 into 0.
        format!("{:.*}{suffix}", decimals, v / 10f64.powi(shift) + 0.0)
    }
}

/// `step` as mantissa (1, 2, 2.5 or 5) × 10^exponent.
fn split_step(step: f64) -> (f64, i32) {
    let exp = step.log10().floor() as i32;
    let m = step / 10f64.powi(exp);
    let mantissa = [1.0, 2.0, 2.5, 5.0, 10.0]
        .into_iter()
        .min_by(|a, b| (a - m).abs().total_cmp(&(b - m).abs()))
        .unwrap_or(1.0);
    if mantissa == 10.0 {
        (1.0, exp + 1)
    } else {
        (mantissa, exp)
    }
}

/// At most `max_ticks` round ticks in `lo..=hi`: the smallest step of 1, 2, 2.5 or 5 ×
/// 10^k that needs no more (0, 0.25, 0.5, … or 0, 10, 20, …; never 0.214).
pub fn nice_ticks(lo: f64, hi: f64, max_ticks: usize) -> Ticks {
    nice_ticks_from(lo, hi, max_ticks, 0.0)
}

/// [`nice_ticks`] with a smallest step (1 for counts: no tick between two episodes).
pub(crate) fn nice_ticks_from(lo: f64, hi: f64, max_ticks: usize, min_step: f64) -> Ticks {
    let max_ticks = max_ticks.max(2);
    let (lo, hi) = if lo <= hi { (lo, hi) } else { (hi, lo) };
    let span = hi - lo;
    if !(span > 0.0 && span.is_finite()) {
        let v = if lo.is_finite() { lo } else { 0.0 };
        return Ticks {
            step: 1.0,
            decimals: 0,
            values: vec![v],
        };
    }
    let count = |step: f64| (hi / step + 1e-9).floor() - (lo / step - 1e-9).ceil() + 1.0;
    let mut exp = (span / max_ticks as f64).log10().floor() as i32 - 1;
    let (mantissa, step) = 'search: loop {
        for m in [1.0, 2.0, 2.5, 5.0] {
            let step = m * 10f64.powi(exp);
            if step >= min_step && count(step) <= max_ticks as f64 {
                break 'search (m, step);
            }
        }
        exp += 1;
    };
    let decimals = ((-exp).max(0) + i32::from(mantissa == 2.5 && exp <= 0)) as usize;
    let first = (lo / step - 1e-9).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    let scale = 10f64.powi(decimals as i32);
    let values = (first..=last)
        .map(|k| ((k as f64 * step * scale).round() / scale) + 0.0)
        .collect();
    Ticks {
        step,
        decimals,
        values,
    }
}

/// The range of `values` (finite ones) with 5 % of room each side; a constant gets ± 2 % of
/// its size (± 1 at zero), nothing at all gives (0, 1).
pub(crate) fn padded_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    if span <= 1e-12 * hi.abs().max(1.0) {
        let pad = if hi.abs() > 0.0 { hi.abs() * 0.02 } else { 1.0 };
        return (lo - pad, hi + pad);
    }
    (lo - span * 0.05, hi + span * 0.05)
}

/// One panel's frame: title, axis labels, ranges, and whether an axis counts (integer ticks).
pub(crate) struct Axes<'s> {
    /// Panel title.
    pub title: &'s str,
    /// X axis label.
    pub xlabel: &'s str,
    /// Y axis label.
    pub ylabel: &'s str,
    /// X range.
    pub x: (f64, f64),
    /// Y range.
    pub y: (f64, f64),
    /// X values are counts: ticks at whole numbers only.
    pub x_integer: bool,
    /// Y values are counts.
    pub y_integer: bool,
    /// Names of the rows at y = 0, −1, −2, … (a category axis): its ticks, labelled by name.
    pub y_names: Option<&'s [String]>,
}

impl Axes<'_> {
    /// The y ticks: one per named row, or round values over the range.
    fn y_ticks(&self) -> Ticks {
        match self.y_names {
            Some(names) => Ticks {
                step: 1.0,
                decimals: 0,
                values: (0..names.len()).rev().map(|k| -(k as f64)).collect(),
            },
            None => nice_ticks_from(
                self.y.0,
                self.y.1,
                TICKS,
                f64::from(u8::from(self.y_integer)),
            ),
        }
    }

    /// The text of y tick `v`.
    fn y_label(&self, ticks: &Ticks, v: f64) -> String {
        match self.y_names {
            Some(names) => {
                let row = (-v).round();
                if row >= 0.0 {
                    names.get(row as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            }
            None => ticks.label(v),
        }
    }
}

/// A linear f64 axis whose ticks (and grid lines) are exactly the given [`Ticks`] values.
pub(crate) struct TickedAxis {
    linear: RangedCoordf64,
    ticks: Vec<f64>,
}

impl TickedAxis {
    fn new((lo, hi): (f64, f64), ticks: &Ticks) -> Self {
        Self {
            linear: (lo..hi).into(),
            ticks: ticks.values.clone(),
        }
    }
}

impl Ranged for TickedAxis {
    // Labels come from the panel's formatter ([`Ticks::label`]).
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.linear.map(value, limit)
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        // Bold points only: no light grid between the ticks.
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }

    fn range(&self) -> Range<f64> {
        self.linear.range()
    }
}

/// The coordinates of a panel: f64 on both axes, ticks at our round values.
pub(crate) type Coords = Cartesian2d<TickedAxis, TickedAxis>;

/// Most ticks per axis (a 430-pixel axis holds seven labels like "0.9875" with room).
const TICKS: usize = 7;

/// Most `Result`s of plotters carry backend-specific errors; figures only report them.
pub(crate) fn draw_err(e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw(e.to_string())
}

/// Width of the y label area: the widest tick label, the tick mark and the rotated axis label.
fn y_label_area(labels: &[String]) -> u32 {
    let widest = labels.iter().map(|l| text_width(l, LABEL_TEXT)).max();
    widest.unwrap_or(0) + 40
}

/// Tick label text size.
const LABEL_TEXT: f64 = 12.5;

/// Draws a panel's frame, grid, ticks and labels into `area` and returns its chart for the
/// series.
pub(crate) fn panel<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    axes: &Axes,
) -> Result<ChartContext<'a, DB, Coords>, PlotError> {
    let xt = nice_ticks_from(
        axes.x.0,
        axes.x.1,
        TICKS,
        f64::from(u8::from(axes.x_integer)),
    );
    let yt = axes.y_ticks();
    let y_labels: Vec<String> = yt.values.iter().map(|&v| axes.y_label(&yt, v)).collect();
    let width = area.dim_in_pixel().0.saturating_sub(40);
    let mut chart = ChartBuilder::on(area)
        .caption(fit_text(axes.title, 16.0, width), text(16.0))
        .margin_top(6)
        .margin_left(8)
        .margin_right(24)
        .margin_bottom(6)
        .x_label_area_size(42)
        .y_label_area_size(y_label_area(&y_labels))
        .build_cartesian_2d(TickedAxis::new(axes.x, &xt), TickedAxis::new(axes.y, &yt))
        .map_err(draw_err)?;
    let (xf, yf) = (|v: &f64| xt.label(*v), |v: &f64| axes.y_label(&yt, *v));
    chart
        .configure_mesh()
        .bold_line_style(RGBColor(0xe2, 0xe2, 0xe2))
        .light_line_style(TRANSPARENT)
        .axis_style(RGBColor(0x44, 0x44, 0x44))
        .label_style(text(LABEL_TEXT))
        .axis_desc_style(text(13.5))
        .x_desc(axes.xlabel)
        .y_desc(axes.ylabel)
        .x_label_formatter(&xf)
        .y_label_formatter(&yf)
        .draw()
        .map_err(draw_err)?;
    let frame = [(axes.x.0, axes.y.1), (axes.x.1, axes.y.0)];
    chart
        .plotting_area()
        .draw(&Rectangle::new(
            frame,
            RGBColor(0x44, 0x44, 0x44).stroke_width(1),
        ))
        .map_err(draw_err)?;
    Ok(chart)
}

/// Pixels of a legend row.
const LEGEND_ROW: u32 = 22;
/// Legend text size.
const LEGEND_TEXT: f64 = 13.5;
/// Colour swatch width plus the gap to its text.
const SWATCH: u32 = 22;

/// Where the entries of a legend go inside a band `width` pixels wide: as many columns as
/// fit (each as wide as its widest entry), filled row by row; a label too wide for the band
/// is shortened with "…".
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct LegendLayout {
    /// The labels as drawn.
    pub labels: Vec<String>,
    /// Columns.
    pub cols: usize,
    /// Rows.
    pub rows: usize,
    /// Left edge of each column, relative to the band's inset.
    pub col_x: Vec<u32>,
}

/// Pixels between the end of an entry's text and the next column.
const LEGEND_GAP: u32 = 28;

impl LegendLayout {
    /// Lays out `labels` in a band of `width` pixels with `inset` pixels kept free each side.
    pub fn new(labels: &[String], width: u32, inset: u32) -> Self {
        let usable = width.saturating_sub(2 * inset).max(SWATCH + 20);
        let labels: Vec<String> = labels
            .iter()
            .map(|l| fit_text(l, LEGEND_TEXT, usable - SWATCH))
            .collect();
        let widths: Vec<u32> = labels
            .iter()
            .map(|l| SWATCH + text_width(l, LEGEND_TEXT))
            .collect();
        // The most columns whose entries fit side by side.
        let col_widths = |cols: usize| -> Vec<u32> {
            let mut w = vec![0; cols];
            for (i, &e) in widths.iter().enumerate() {
                w[i % cols] = w[i % cols].max(e);
            }
            w
        };
        let fits = |w: &[u32]| w.iter().sum::<u32>() + LEGEND_GAP * (w.len() as u32 - 1) <= usable;
        let cols = (1..=labels.len().max(1))
            .rev()
            .find(|&c| fits(&col_widths(c)))
            .unwrap_or(1);
        let col_x = col_widths(cols)
            .iter()
            .scan(0, |x, w| {
                let left = *x;
                *x += w + LEGEND_GAP;
                Some(left)
            })
            .collect();
        Self {
            rows: labels.len().div_ceil(cols),
            labels,
            cols,
            col_x,
        }
    }

    /// Height of the band: the rows and a margin above and below.
    pub fn height(&self) -> u32 {
        if self.rows == 0 {
            0
        } else {
            self.rows as u32 * LEGEND_ROW + 16
        }
    }

    /// Top-left corner of entry `i`'s swatch, relative to the band.
    pub fn origin(&self, i: usize, inset: u32) -> (i32, i32) {
        let (row, col) = (i / self.cols, i % self.cols);
        (
            (inset + self.col_x[col]) as i32,
            (8 + row as u32 * LEGEND_ROW) as i32,
        )
    }

    /// Draws the entries (entry `i` in `colors[i]`) into `area`, a band as wide as laid out.
    pub fn draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        colors: &[RGBColor],
        inset: u32,
    ) -> Result<(), PlotError> {
        let style = text(LEGEND_TEXT).pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Left,
            plotters::style::text_anchor::VPos::Center,
        ));
        for (i, (label, c)) in self.labels.iter().zip(colors).enumerate() {
            let (x, y) = self.origin(i, inset);
            let mid = y + LEGEND_ROW as i32 / 2;
            area.draw(&Rectangle::new(
                [(x, mid - 5), (x + 14, mid + 5)],
                c.filled(),
            ))
            .map_err(draw_err)?;
            area.draw(&Text::new(
                label.clone(),
                (x + SWATCH as i32, mid),
                style.clone(),
            ))
            .map_err(draw_err)?;
        }
        Ok(())
    }
}

/// A figure that plotters can draw on either backend.
pub(crate) trait Draw {
    /// Pixels (SVG units).
    fn size(&self) -> (u32, u32);
    /// Draws everything onto `root` (already white).
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError>;
}

/// The figure as SVG text (text as `<text>` in [`FAMILY`], laid out with the embedded font).
pub(crate) fn render_svg(fig: &impl Draw) -> Result<String, PlotError> {
    font_ready()?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, fig.size()).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        fig.draw(&root)?;
        root.present().map_err(draw_err)?;
    }
    Ok(svg)
}

/// The figure as PNG bytes (RGB, one pixel per SVG unit; glyphs from the embedded font).
pub(crate) fn render_png(fig: &impl Draw) -> Result<Vec<u8>, PlotError> {
    font_ready()?;
    let (w, h) = fig.size();
    let mut rgb = vec![0u8; w as usize * h as usize * 3];
    {
        let bitmap = BitMapBackend::with_buffer(&mut rgb, (w, h));
        let root = super::bitmap::TextBitmap(bitmap).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        fig.draw(&root)?;
        root.present().map_err(draw_err)?;
    }
    let mut png = Vec::new();
    let mut encoder = png::Encoder::new(&mut png, w, h);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let enc = |e: png::EncodingError| PlotError::Encode(e.to_string());
    let mut writer = encoder.write_header().map_err(enc)?;
    writer.write_image_data(&rgb).map_err(enc)?;
    writer.finish().map_err(enc)?;
    Ok(png)
}

/// Writes `bytes` to `path`.
pub(crate) fn write(path: &std::path::Path, bytes: &[u8]) -> Result<(), PlotError> {
    std::fs::write(path, bytes).map_err(|source| PlotError::Io {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Whether `v` is a whole multiple of `step`.
    fn multiple(v: f64, step: f64) -> bool {
        let k = v / step;
        (k - k.round()).abs() < 1e-6
    }

    #[test]
    fn ticks_are_round_multiples_inside_the_range() {
        for (lo, hi, n, step) in [
            (0.0, 1.0, 6, 0.2),
            (-0.048, 0.214, 6, 0.05),
            (0.0, 3000.0, 6, 1000.0),
            (-1523.7, -112.4, 6, 250.0),
            (0.9695, 0.9905, 6, 0.005),
            (0.0, 1.0e6, 6, 2.0e5),
            (0.0, 1.0, 5, 0.25),
            (3.0, 3.0000001, 6, 2.0e-8),
        ] {
            let t = nice_ticks(lo, hi, n);
            assert!((t.step - step).abs() < step * 1e-9, "{lo}..{hi}: {t:?}");
            assert!(t.values.len() <= n && t.values.len() >= 2, "{t:?}");
            for &v in &t.values {
                assert!(v >= lo - 1e-12 && v <= hi + 1e-12, "{v} outside {lo}..{hi}");
                assert!(multiple(v, t.step), "{v} is not a multiple of {}", t.step);
            }
        }
        assert_eq!(nice_ticks(0.0, 1.0, 5).values, [0.0, 0.25, 0.5, 0.75, 1.0]);
        assert_eq!(
            nice_ticks(-0.048, 0.214, 6).values,
            [0.0, 0.05, 0.1, 0.15, 0.2]
        );
        // Counts never get a tick between two whole numbers.
        assert_eq!(nice_ticks_from(-0.05, 1.05, 6, 1.0).values, [0.0, 1.0]);
    }

    #[test]
    fn tick_labels_are_short_and_exact() {
        let label = |lo, hi, n| {
            let t = nice_ticks(lo, hi, n);
            t.values.iter().map(|&v| t.label(v)).collect::<Vec<_>>()
        };
        assert_eq!(label(0.0, 1.0, 5), ["0", "0.25", "0.50", "0.75", "1.00"]);
        assert_eq!(label(0.0, 3000.0, 6), ["0", "1000", "2000", "3000"]);
        assert_eq!(
            label(0.0, 1.0e6, 6),
            ["0", "0.2M", "0.4M", "0.6M", "0.8M", "1.0M"]
        );
        assert_eq!(
            label(0.0, 250_000.0, 6),
            ["0", "50k", "100k", "150k", "200k", "250k"]
        );
        assert_eq!(
            label(-0.3, 0.3, 7),
            ["-0.3", "-0.2", "-0.1", "0", "0.1", "0.2", "0.3"]
        );
        assert_eq!(
            label(0.97, 0.99, 5),
            ["0.970", "0.975", "0.980", "0.985", "0.990"]
        );
    }

    /// Every entry inside the band, and before the next column in its row.
    fn check_no_overlap(l: &LegendLayout, width: u32, inset: u32) {
        for (i, label) in l.labels.iter().enumerate() {
            let (x, y) = l.origin(i, inset);
            let right = x as u32 + SWATCH + text_width(label, LEGEND_TEXT);
            assert!(right <= width - inset, "entry {i} ends at {right}: {l:?}");
            assert!(
                (y as u32) + LEGEND_ROW <= l.height(),
                "entry {i} below the band"
            );
            if i % l.cols + 1 < l.cols && i + 1 < l.labels.len() {
                assert!(
                    right < l.origin(i + 1, inset).0 as u32,
                    "entry {i} overlaps: {l:?}"
                );
            }
        }
    }

    #[test]
    fn legends_wrap_into_rows_without_overlap() {
        let six: Vec<String> = (0..6).map(|i| format!("tqc γ=0.9{i} (5 runs)")).collect();
        // The learning curves' band holds six groups on two rows, a report panel's on more.
        let wide = LegendLayout::new(&six, 1060, 80);
        assert!(wide.cols >= 3 && wide.rows <= 2, "{wide:?}");
        check_no_overlap(&wide, 1060, 80);
        let narrow = LegendLayout::new(&six, 540, 80);
        assert!(narrow.rows >= 2 && narrow.cols >= 1, "{narrow:?}");
        check_no_overlap(&narrow, 540, 80);
        // A label wider than the band is shortened, and the others keep their columns.
        let mut long = six.clone();
        long.push("a very long label ".repeat(20));
        let l = LegendLayout::new(&long, 1060, 80);
        assert!(l.labels[6].ends_with('…'), "{}", l.labels[6]);
        check_no_overlap(&l, 1060, 80);
        assert_eq!(l.height(), l.rows as u32 * LEGEND_ROW + 16);
    }
}
