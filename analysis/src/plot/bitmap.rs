//! plotters' bitmap backend with its text drawn by us: plotters 0.3.7's ab_glyph renderer
//! places each glyph at the integer pen position without its side bearing, which spaces
//! letters unevenly ("environm ent"). Here glyphs are positioned at their exact (sub-pixel)
//! pen position with kerning, on a baseline that centres capitals in the layout box plotters
//! reserves. Everything else is the bitmap backend's.

use std::sync::OnceLock;

use ab_glyph::{point, Font, FontRef, PxScale, ScaleFont};
use plotters::prelude::BitMapBackend;
use plotters_backend::text_anchor::{HPos, VPos};
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingBackend, DrawingErrorKind,
};

use super::chart::FONT;

/// The embedded font, parsed once.
fn font() -> Option<&'static FontRef<'static>> {
    static FONT_REF: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FONT_REF
        .get_or_init(|| FontRef::try_from_slice(FONT).ok())
        .as_ref()
}

/// [`BitMapBackend`] (RGB buffer) whose `draw_text` rasterises with the embedded font.
pub(crate) struct TextBitmap<'a>(pub BitMapBackend<'a>);

/// Pixels of `text` at `size`, as (x, y, coverage) relative to the top-left corner of the
/// box plotters lays the text out in (width: advances and kerning; height: size / 1.24).
fn glyph_pixels(font: &FontRef<'_>, size: f64, text: &str) -> (i32, i32, Vec<(i32, i32, f32)>) {
    let scaled = font.as_scaled(PxScale::from(size as f32));
    let height = (size / 1.24) as i32;
    // Capital height from the font itself ('H'), centred in the box.
    let cap = scaled
        .outline_glyph(scaled.scaled_glyph('H'))
        .map_or(size as f32 * 0.63, |g| g.px_bounds().height());
    let baseline = (height as f32 + cap) / 2.0;
    let mut pixels = Vec::new();
    let (mut caret, mut prev) = (0.0f32, None);
    for c in text.chars() {
        let id = scaled.glyph_id(c);
        if let Some(p) = prev {
            caret += scaled.kern(p, id);
        }
        let glyph = id.with_scale_and_position(scaled.scale(), point(caret, baseline));
        if let Some(outline) = scaled.outline_glyph(glyph) {
            let b = outline.px_bounds();
            let (x0, y0) = (b.min.x as i32, b.min.y as i32);
            outline.draw(|x, y, cov| pixels.push((x0 + x as i32, y0 + y as i32, cov)));
        }
        caret += scaled.h_advance(id);
        prev = Some(id);
    }
    (caret as i32, height, pixels)
}

impl DrawingBackend for TextBitmap<'_> {
    type ErrorType = <BitMapBackend<'static> as DrawingBackend>::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.0.get_size()
    }

    fn ensure_prepared(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.ensure_prepared()
    }

    fn present(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.present()
    }

    fn draw_pixel(
        &mut self,
        point: BackendCoord,
        color: BackendColor,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_pixel(point, color)
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_line(from, to, style)
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_rect(upper_left, bottom_right, style, fill)
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_path(path, style)
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_circle(center, radius, style, fill)
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.fill_polygon(vert, style)
    }

    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        size: (u32, u32),
        src: &[u8],
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.blit_bitmap(pos, size, src)
    }

    fn draw_text<S: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &S,
        pos: BackendCoord,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        let color = style.color();
        let Some(font) = font().filter(|_| color.alpha > 0.0) else {
            return Ok(());
        };
        let (width, height, pixels) = glyph_pixels(font, style.size(), text);
        // The anchor and rotation exactly as plotters' own text drawing applies them.
        let dx = match style.anchor().h_pos {
            HPos::Left => 0,
            HPos::Right => -width,
            HPos::Center => -width / 2,
        };
        let dy = match style.anchor().v_pos {
            VPos::Top => 0,
            VPos::Center => -height / 2,
            VPos::Bottom => -height,
        };
        let trans = style.transform();
        for (x, y, cov) in pixels {
            let (x, y) = trans.transform(x + dx, y + dy);
            let alpha = color.alpha * f64::from(cov.min(1.0));
            if alpha > 0.0 {
                self.0.draw_pixel(
                    (pos.0 + x, pos.1 + y),
                    BackendColor {
                        alpha,
                        rgb: color.rgb,
                    },
                )?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn glyphs_advance_evenly_and_sit_in_the_layout_box() {
        let font = font().expect("the embedded font parses");
        let (w, h, pixels) = glyph_pixels(font, 14.0, "mm");
        let (w1, _, one) = glyph_pixels(font, 14.0, "m");
        assert!((w - 2 * w1).abs() <= 1, "{w} vs 2 × {w1}");
        // The second "m" is the first shifted by one advance.
        let left = |px: &[(i32, i32, f32)]| px.iter().map(|p| p.0).min().unwrap();
        let second: Vec<_> = pixels.iter().filter(|p| p.0 >= w1).copied().collect();
        assert!((left(&second) - left(&one) - w1).abs() <= 1);
        // Lower-case glyphs lie within the box's height.
        assert!(pixels.iter().all(|p| p.1 >= 0 && p.1 <= h), "{h}");
    }
}
