//! SVG → PNG in pure Rust (usvg parses, resvg renders onto a tiny-skia pixmap), so the figures
//! of [`crate::plot`] can be embedded where SVG is not accepted (issue trackers, some
//! viewers) without cairo or librsvg on the machine.
//!
//! Text is drawn with the system's fonts. Our SVG asks for `sans-serif`; fontdb maps that to
//! "Arial" by default, which Linux machines rarely have, so the first common sans family that
//! is installed is used instead. Without any font the shapes still render and the text is left
//! out (logged once).

use std::path::Path;
use std::sync::{Arc, OnceLock};

use thiserror::Error;

/// Why a figure could not be rasterised.
#[derive(Debug, Error)]
pub enum RasterError {
    /// The SVG text does not parse.
    #[error("SVG: {0}")]
    Svg(String),
    /// The figure has no area, or is too large for one pixmap.
    #[error("cannot allocate a {width}×{height} pixmap")]
    Size {
        /// Pixels.
        width: u32,
        /// Pixels.
        height: u32,
    },
    /// PNG encoding failed.
    #[error("PNG encoding: {0}")]
    Encode(String),
    /// Writing the file failed.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: std::path::PathBuf,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
}

/// Sans families tried in order for the generic `sans-serif`.
const SANS: [&str; 6] = [
    "DejaVu Sans",
    "Liberation Sans",
    "Noto Sans",
    "Arial",
    "Helvetica",
    "FreeSans",
];

/// The system fonts, loaded once per process (a scan of the font folders takes tens of ms).
fn fonts() -> Arc<usvg::fontdb::Database> {
    static FONTS: OnceLock<Arc<usvg::fontdb::Database>> = OnceLock::new();
    FONTS
        .get_or_init(|| {
            let mut db = usvg::fontdb::Database::new();
            db.load_system_fonts();
            let has = |name: &str| {
                db.faces()
                    .any(|f| f.families.iter().any(|(n, _)| n.eq_ignore_ascii_case(name)))
            };
            let family = SANS
                .iter()
                .find(|n| has(n))
                .map(|n| n.to_string())
                .or_else(|| {
                    db.faces()
                        .find_map(|f| f.families.first().map(|(n, _)| n.clone()))
                });
            match family {
                Some(f) => db.set_sans_serif_family(f),
                None => tracing::warn!("no system fonts found: PNG figures will have no text"),
            }
            Arc::new(db)
        })
        .clone()
}

/// Renders SVG text to PNG bytes at `scale` × its own size (1.0 = one pixel per SVG unit).
///
/// # Errors
/// [`RasterError::Svg`], [`RasterError::Size`] or [`RasterError::Encode`].
pub fn svg_to_png(svg: &str, scale: f32) -> Result<Vec<u8>, RasterError> {
    let options = usvg::Options {
        fontdb: fonts(),
        font_family: "sans-serif".into(),
        ..usvg::Options::default()
    };
    let tree = usvg::Tree::from_str(svg, &options).map_err(|e| RasterError::Svg(e.to_string()))?;
    let size = tree.size();
    let (width, height) = (
        (size.width() * scale).ceil() as u32,
        (size.height() * scale).ceil() as u32,
    );
    let mut pixmap =
        tiny_skia::Pixmap::new(width, height).ok_or(RasterError::Size { width, height })?;
    resvg::render(
        &tree,
        tiny_skia::Transform::from_scale(scale, scale),
        &mut pixmap.as_mut(),
    );
    pixmap
        .encode_png()
        .map_err(|e| RasterError::Encode(e.to_string()))
}

/// Writes `svg` to `path` as PNG (scale 1).
///
/// # Errors
/// See [`svg_to_png`]; [`RasterError::Io`] when the file cannot be written.
pub fn write_png(svg: &str, path: &Path) -> Result<(), RasterError> {
    let png = svg_to_png(svg, 1.0)?;
    std::fs::write(path, png).map_err(|source| RasterError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes a figure next to itself: `stem.svg` and `stem.png` in `dir`.
///
/// # Errors
/// See [`write_png`]; [`RasterError::Io`] for the SVG file.
pub fn write_svg_and_png(svg: &str, dir: &Path, stem: &str) -> Result<(), RasterError> {
    let svg_path = dir.join(format!("{stem}.svg"));
    std::fs::write(&svg_path, svg).map_err(|source| RasterError::Io {
        path: svg_path,
        source,
    })?;
    write_png(svg, &dir.join(format!("{stem}.png")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_a_red_square_at_its_size() {
        let svg = r##"<svg xmlns="http://www.w3.org/2000/svg" width="40" height="20"><rect width="100%" height="100%" fill="white"/><rect x="0" y="0" width="10" height="10" fill="#ff0000"/></svg>"##;
        let png = svg_to_png(svg, 2.0).unwrap();
        assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"));
        let pix = tiny_skia::Pixmap::decode_png(&png).unwrap();
        assert_eq!((pix.width(), pix.height()), (80, 40));
        let red = pix.pixel(5, 5).unwrap();
        assert_eq!((red.red(), red.green(), red.blue()), (255, 0, 0));
        let white = pix.pixel(60, 30).unwrap();
        assert_eq!((white.red(), white.green(), white.blue()), (255, 255, 255));
    }

    #[test]
    fn bad_svg_is_an_error() {
        assert!(matches!(svg_to_png("<svg", 1.0), Err(RasterError::Svg(_))));
    }
}
