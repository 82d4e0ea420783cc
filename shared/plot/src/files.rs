//! Writing a figure: the font, both backends, and files that appear whole
//! or not at all.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;

use image::codecs::png::PngEncoder;
use image::{ColorType, ImageEncoder};

use crate::PlotError;

/// Figure size in pixels: small enough for three in a README.
pub const SIZE: (u32, u32) = (800, 500);

/// Fonts tried for the labels (plotters draws text with ab_glyph from a
/// font file; DejaVu ships with Debian).
const FONTS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// Register the label font once per process.
pub(crate) fn font() -> Result<(), PlotError> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        for p in FONTS {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                return plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
                    .map_err(|_| format!("{p}: not a usable font"));
            }
        }
        Err(format!(
            "no font for the plot labels (tried {})",
            FONTS.join(", ")
        ))
    })
    .clone()
    .map_err(PlotError::Font)
}

/// A figure that can be drawn on any plotters backend; `raster` says the
/// backend is the bitmap.
pub(crate) trait Draw {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        raster: bool,
    ) -> Result<(), String>;
}

/// `Result<_, impl Display>` → `Result<_, String>`, for plotters' errors.
pub(crate) trait Ctx<T> {
    fn ctx(self) -> Result<T, String>;
}

impl<T, E: std::fmt::Display> Ctx<T> for Result<T, E> {
    fn ctx(self) -> Result<T, String> {
        self.map_err(|e| e.to_string())
    }
}

/// Draw `fig` to `<out>.png` and `<out>.svg`; returns both paths.
pub(crate) fn write_figure(out: &Path, fig: &impl Draw) -> Result<Vec<PathBuf>, PlotError> {
    font()?;
    let png_path = with_ext(out, "png");
    let svg_path = with_ext(out, "svg");
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        slosh_outfile::prepare_dir(dir).map_err(|e| PlotError::write(dir, e.reason))?;
    }
    let (w, h) = SIZE;
    let mut rgb = vec![255u8; 3 * (w * h) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, SIZE).into_drawing_area();
        fig.draw(&root, true)
            .and_then(|_| root.present().ctx())
            .map_err(|e| PlotError::write(&png_path, e))?;
    }
    let mut png = Vec::new();
    PngEncoder::new(&mut png)
        .write_image(&rgb, w, h, ColorType::Rgb8)
        .map_err(|e| PlotError::write(&png_path, e))?;
    write_atomic(&png_path, &png)?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        fig.draw(&root, false)
            .and_then(|_| root.present().ctx())
            .map_err(|e| PlotError::write(&svg_path, e))?;
    }
    write_atomic(&svg_path, svg.as_bytes())?;
    Ok(vec![png_path, svg_path])
}

/// `<out>.<ext>`, keeping any dots already in the name.
fn with_ext(out: &Path, ext: &str) -> PathBuf {
    let mut s = out.as_os_str().to_owned();
    s.push(".");
    s.push(ext);
    PathBuf::from(s)
}

/// Write `path` whole or not at all, never through a link.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    slosh_outfile::write(path, bytes).map_err(|e| PlotError::write(path, e.reason))
}
