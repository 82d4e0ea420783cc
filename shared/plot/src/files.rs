//! Writing a figure: the font, both backends, and files that appear whole
//! or not at all.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;

use image::codecs::png::PngEncoder;
use image::{ColorType, ImageEncoder};

use crate::PlotError;

/// What a figure is drawn on: its size at scale 1 and the scale. The
/// scale is the dpi over 96: at 2, every pixel size doubles (the image,
/// fonts, lines, margins), for print or a high-density screen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Canvas {
    /// Width at scale 1 (px).
    pub width: u32,
    /// Height at scale 1 (px).
    pub height: u32,
    /// Pixels per pixel of scale 1.
    pub scale: f64,
}

impl Default for Canvas {
    /// 800 × 500 at scale 1: small enough for three in a README.
    fn default() -> Self {
        Self {
            width: 800,
            height: 500,
            scale: 1.0,
        }
    }
}

impl Canvas {
    /// The largest scale and side accepted.
    pub const MAX_SCALE: f64 = 8.0;
    /// The largest side at scale 1 (px).
    pub const MAX_SIDE: u32 = 8000;
    /// The smallest side at scale 1 (px): room for the axes and a legend.
    pub const MIN_SIDE: u32 = 200;

    /// A canvas `width` × `height` at `scale`, or why not (naming the value).
    pub fn new(width: u32, height: u32, scale: f64) -> Result<Self, String> {
        for (name, v) in [("width", width), ("height", height)] {
            if !(Self::MIN_SIDE..=Self::MAX_SIDE).contains(&v) {
                return Err(format!(
                    "{name} {v} px: must be in {}..={}",
                    Self::MIN_SIDE,
                    Self::MAX_SIDE
                ));
            }
        }
        if !(scale.is_finite() && (0.5..=Self::MAX_SCALE).contains(&scale)) {
            return Err(format!(
                "scale {scale}: must be in 0.5..={}",
                Self::MAX_SCALE
            ));
        }
        Ok(Self {
            width,
            height,
            scale,
        })
    }

    /// The image's size in pixels.
    pub fn pixels(&self) -> (u32, u32) {
        (
            self.pen(false).px(self.width),
            self.pen(false).px(self.height),
        )
    }

    pub(crate) fn pen(&self, raster: bool) -> Pen {
        Pen {
            raster,
            scale: self.scale,
        }
    }
}

/// How a figure is being drawn: on the bitmap (`raster`) or not, and the
/// canvas' scale every pixel size is multiplied by.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Pen {
    pub raster: bool,
    pub scale: f64,
}

impl Pen {
    /// `n` pixels of scale 1 at this pen's scale (at least 1).
    pub fn px(&self, n: u32) -> u32 {
        ((n as f64 * self.scale).round() as u32).max(1)
    }

    /// [`Pen::px`] for signed offsets.
    pub fn off(&self, n: i32) -> i32 {
        (n as f64 * self.scale).round() as i32
    }

    /// A font of `size` px at scale 1.
    pub fn font(&self, size: u32) -> (&'static str, u32) {
        ("sans-serif", self.px(size))
    }
}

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

/// A figure that can be drawn on any plotters backend with a [`Pen`].
pub(crate) trait Draw {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        pen: Pen,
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

/// Draw `fig` on `canvas` to `<out>.png` and `<out>.svg`; returns both paths.
pub(crate) fn write_figure(
    out: &Path,
    fig: &impl Draw,
    canvas: &Canvas,
) -> Result<Vec<PathBuf>, PlotError> {
    font()?;
    let png_path = with_ext(out, "png");
    let svg_path = with_ext(out, "svg");
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        slosh_outfile::prepare_dir(dir).map_err(|e| PlotError::write(dir, e.reason))?;
    }
    let (w, h) = canvas.pixels();
    let mut rgb = vec![255u8; 3 * (w * h) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        fig.draw(&root, canvas.pen(true))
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
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        fig.draw(&root, canvas.pen(false))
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
