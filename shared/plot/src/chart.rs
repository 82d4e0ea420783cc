//! Figures as data (panels of lines and shapes) and their drawing on any
//! plotters backend, so PNG and SVG come from one code path.

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::files::{Ctx, Draw, Pen};
use crate::legend;

/// Colours of overlaid series (matplotlib's tab10, in order).
pub(crate) const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// Colour of series `i`.
pub(crate) fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// How a line or outline is stroked.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Style {
    pub color: RGBColor,
    pub width: u32,
    pub dashed: bool,
    /// Draw each point as a dot instead of joining them.
    pub dots: bool,
    /// Half transparent (a secondary curve under the main one).
    pub faint: bool,
}

impl Style {
    pub fn solid(color: RGBColor) -> Self {
        Self {
            color,
            width: 2,
            dashed: false,
            dots: false,
            faint: false,
        }
    }

    /// Thin and half transparent.
    pub fn faint(color: RGBColor) -> Self {
        Self {
            width: 1,
            faint: true,
            ..Self::solid(color)
        }
    }

    /// The plotters style, its width at the pen's scale.
    pub(crate) fn shape(&self, pen: Pen) -> ShapeStyle {
        let alpha = if self.faint { 0.45 } else { 1.0 };
        ShapeStyle::from(self.color.mix(alpha)).stroke_width(pen.px(self.width))
    }

    pub fn dashed(color: RGBColor) -> Self {
        Self {
            width: 1,
            dashed: true,
            ..Self::solid(color)
        }
    }

    pub fn dots(color: RGBColor) -> Self {
        Self {
            dots: true,
            ..Self::solid(color)
        }
    }
}

/// A curve, broken where data is missing.
#[derive(Debug, Clone)]
pub(crate) struct Line {
    pub label: Option<String>,
    pub segments: Vec<Vec<(f64, f64)>>,
    pub style: Style,
}

/// A closed region of the plane (an obstacle, the workspace).
#[derive(Debug, Clone)]
pub(crate) struct Shape {
    pub label: Option<String>,
    pub pts: Vec<(f64, f64)>,
    pub fill: Option<RGBAColor>,
    pub edge: Option<Style>,
}

/// A horizontal limit line across the panel (η̄ max, u max).
#[derive(Debug, Clone)]
pub(crate) struct HLine {
    pub label: Option<String>,
    pub y: f64,
    pub style: Style,
}

/// One chart of a figure.
#[derive(Debug, Clone, Default)]
pub(crate) struct Panel {
    pub title: String,
    pub x_desc: String,
    pub y_desc: String,
    pub lines: Vec<Line>,
    pub shapes: Vec<Shape>,
    pub hlines: Vec<HLine>,
    /// Same scale on both axes (a path in the plane).
    pub equal_aspect: bool,
    /// The least span of the y axis (data units): round-off around zero
    /// (an error of 1e-22 m) is drawn flat, not as the axis' whole height.
    pub min_span: f64,
}

/// A titled figure: rows of panels, each row split evenly.
#[derive(Debug, Clone)]
pub(crate) struct Figure {
    pub title: String,
    pub rows: Vec<Vec<Panel>>,
}

const X_LABELS: u32 = 34;
pub(crate) const Y_LABELS: u32 = 62;
pub(crate) const MARGIN: u32 = 6;
const CAPTION: u32 = 20;

impl Draw for Figure {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        pen: Pen,
    ) -> Result<(), String> {
        root.fill(&WHITE).ctx()?;
        let area = root.titled(&self.title, pen.font(18)).ctx()?;
        let area = legend::draw(&area, &legend::entries(self), pen)?;
        let rows = area.split_evenly((self.rows.len().max(1), 1));
        for (row, row_area) in self.rows.iter().zip(&rows) {
            let cells = row_area.split_evenly((1, row.len().max(1)));
            for (panel, cell) in row.iter().zip(&cells) {
                draw_panel(panel, cell, pen)?;
            }
        }
        Ok(())
    }
}

/// Data range of a panel, padded; never empty.
fn ranges(p: &Panel) -> ((f64, f64), (f64, f64)) {
    let pts = p
        .lines
        .iter()
        .flat_map(|l| l.segments.iter().flatten())
        .chain(p.shapes.iter().flat_map(|s| s.pts.iter()))
        .filter(|(x, y)| x.is_finite() && y.is_finite());
    let (mut x, mut y) = ((f64::MAX, f64::MIN), (f64::MAX, f64::MIN));
    for &(a, b) in pts {
        x = (x.0.min(a), x.1.max(a));
        y = (y.0.min(b), y.1.max(b));
    }
    for h in &p.hlines {
        y = (y.0.min(h.y), y.1.max(h.y));
    }
    if y.0 <= y.1 && y.1 - y.0 < p.min_span {
        let c = 0.5 * (y.0 + y.1);
        y = (c - 0.5 * p.min_span, c + 0.5 * p.min_span);
    }
    (pad(x, 0.02), pad(y, 0.06))
}

fn pad((lo, hi): (f64, f64), frac: f64) -> (f64, f64) {
    if lo > hi {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    if span <= f64::EPSILON * hi.abs().max(1e-300) {
        let d = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
        return (lo - d, hi + d);
    }
    (lo - frac * span, hi + frac * span)
}

/// Grow one axis so a unit is as long on both (pixels `w` × `h`).
fn equalise(x: (f64, f64), y: (f64, f64), w: f64, h: f64) -> ((f64, f64), (f64, f64)) {
    let (sx, sy) = ((x.1 - x.0) / w, (y.1 - y.0) / h);
    let grow = |r: (f64, f64), s: f64, px: f64| {
        let c = 0.5 * (r.0 + r.1);
        (c - 0.5 * s * px, c + 0.5 * s * px)
    };
    if sx > sy {
        (x, grow(y, sx, h))
    } else {
        (grow(x, sy, w), y)
    }
}

/// Tick label with as many digits as the axis' span needs.
pub(crate) fn tick(v: f64, span: f64) -> String {
    // A tick a billionth of the span from zero is zero (a sum of steps).
    if v.abs() <= 1e-9 * span {
        return "0".into();
    }
    if span < 1e-3 || v.abs() >= 1e5 {
        return format!("{v:.1e}");
    }
    let digits = (-(span / 5.0).log10()).ceil().clamp(0.0, 6.0) as usize;
    format!("{v:.digits$}")
}

fn draw_panel<DB: DrawingBackend>(
    p: &Panel,
    area: &DrawingArea<DB, Shift>,
    pen: Pen,
) -> Result<(), String> {
    let ((x0, x1), (y0, y1)) = {
        let (x, y) = ranges(p);
        if p.equal_aspect {
            let (w, h) = area.dim_in_pixel();
            let pw = w.saturating_sub(pen.px(Y_LABELS + 2 * MARGIN)).max(1) as f64;
            let caption = if p.title.is_empty() { 0 } else { CAPTION };
            let ph = h
                .saturating_sub(pen.px(X_LABELS + caption + 2 * MARGIN))
                .max(1) as f64;
            equalise(x, y, pw, ph)
        } else {
            (x, y)
        }
    };
    let mut builder = ChartBuilder::on(area);
    builder
        .margin(pen.px(MARGIN))
        .x_label_area_size(pen.px(X_LABELS))
        .y_label_area_size(pen.px(Y_LABELS));
    if !p.title.is_empty() {
        builder.caption(&p.title, pen.font(14));
    }
    let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1).ctx()?;
    let (xs, ys) = (x1 - x0, y1 - y0);
    chart
        .configure_mesh()
        .x_desc(&p.x_desc)
        .y_desc(&p.y_desc)
        .label_style(pen.font(11))
        .axis_desc_style(pen.font(12))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(210, 210, 210))
        .x_labels(6)
        .y_labels(5)
        .x_label_formatter(&|v| tick(*v, xs))
        .y_label_formatter(&|v| tick(*v, ys))
        .draw()
        .ctx()?;
    for s in &p.shapes {
        if let Some(fill) = s.fill {
            chart
                .draw_series(std::iter::once(Polygon::new(s.pts.clone(), fill.filled())))
                .ctx()?;
        }
        if let Some(edge) = s.edge {
            let mut ring = s.pts.clone();
            ring.extend(s.pts.first().copied());
            stroke(&mut chart, ring, edge, pen)?;
        }
    }
    for h in &p.hlines {
        stroke(&mut chart, vec![(x0, h.y), (x1, h.y)], h.style, pen)?;
    }
    // Last first: the first series (and the reference, listed first) on top.
    for l in p.lines.iter().rev() {
        for seg in &l.segments {
            stroke(&mut chart, seg.clone(), l.style, pen)?;
        }
    }
    Ok(())
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draw one polyline, or its points as dots.
fn stroke<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    pts: Vec<(f64, f64)>,
    st: Style,
    pen: Pen,
) -> Result<(), String> {
    let shape = st.shape(pen);
    if st.dots {
        let dot = st.color.filled();
        chart
            .draw_series(pts.into_iter().map(|p| Circle::new(p, pen.px(3), dot)))
            .ctx()?;
    } else if st.dashed {
        chart
            .draw_series(DashedLineSeries::new(pts, pen.px(6), pen.px(4), shape))
            .ctx()?;
    } else if pen.raster && pen.px(st.width) > 1 {
        // plotters' bitmap strokes a wide polyline by intersecting the
        // offset edges at each joint, without a limit on the inner side: a
        // sharp reversal (a chattering input) throws a spike across the
        // image. Segments drawn one by one have no joints.
        let segs = pts
            .windows(2)
            .map(|w| PathElement::new(vec![w[0], w[1]], shape));
        chart.draw_series(segs).ctx()?;
    } else {
        chart.draw_series(LineSeries::new(pts, shape)).ctx()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_carry_the_digits_the_span_needs() {
        assert_eq!(tick(0.004, 0.01), "0.004");
        assert_eq!(tick(2.0, 10.0), "2");
        assert_eq!(tick(0.5, 2.0), "0.5");
        assert_eq!(tick(2e-5, 1e-4), "2.0e-5");
        assert_eq!(tick(-1.1e-19, 8e-4), "0");
    }

    #[test]
    fn round_off_is_drawn_within_the_least_span() {
        let line = |ys: &[f64]| Line {
            label: None,
            style: Style {
                color: RGBColor(0, 0, 0),
                width: 1,
                dashed: false,
                dots: false,
                faint: false,
            },
            segments: vec![ys.iter().enumerate().map(|(i, y)| (i as f64, *y)).collect()],
        };
        let mut p = Panel {
            lines: vec![line(&[-4.7e-22, 3.1e-22, 0.0])],
            min_span: 1e-6,
            ..Panel::default()
        };
        let (_, y) = ranges(&p);
        assert!((y.1 - y.0 - 1.12e-6).abs() < 1e-12, "{y:?}");
        // Data wider than the least span keeps its own range.
        p.lines = vec![line(&[-2e-6, 3e-6])];
        let (_, y) = ranges(&p);
        assert!(
            (y.0 + 2.3e-6).abs() < 1e-12 && (y.1 - 3.3e-6).abs() < 1e-12,
            "{y:?}"
        );
    }

    #[test]
    fn an_equal_aspect_grows_the_short_axis() {
        let (x, y) = equalise((0.0, 10.0), (0.0, 1.0), 200.0, 100.0);
        assert_eq!(x, (0.0, 10.0));
        assert!(((y.1 - y.0) - 5.0).abs() < 1e-12);
    }
}
