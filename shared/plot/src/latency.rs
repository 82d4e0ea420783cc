//! Latency percentile distributions as HdrHistogram's plotter draws them:
//! latency over 1/(1 − q) on a log axis, from histograms or `.hgrm` files.

use std::path::{Path, PathBuf};

use hdrhistogram::Histogram;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::chart::color;
use crate::files::{write_figure, Canvas, Ctx, Draw, Pen};
use crate::PlotError;

/// One line of a percentile distribution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HgrmPoint {
    /// Value at the percentile, in the file's unit (µs for slosh's files).
    pub value: f64,
    /// Percentile as a quantile q in 0..=1.
    pub percentile: f64,
    /// The TotalCount column as written: cumulative in HdrHistogram's own
    /// output; slosh's `Latency::hgrm` writes the count since the previous
    /// line there. Plots use only value and percentile.
    pub total_count: u64,
    /// 1/(1 − q); infinite at q = 1.
    pub inverse: f64,
}

/// Parse HdrHistogram's percentile-distribution text (`.hgrm`, as
/// `outputPercentileDistribution` and slosh's `Latency::hgrm` write it,
/// whitespace or CSV): header, `#[` footer and blank lines are skipped.
pub fn parse_hgrm(text: &str) -> Result<Vec<HgrmPoint>, String> {
    let mut pts = Vec::new();
    for (n, l) in text.lines().enumerate() {
        let l = l.trim();
        // The header is `Value …`, or `"Value",…` in CSV.
        if l.is_empty() || l.starts_with('#') || l.trim_start_matches('"').starts_with("Value") {
            continue;
        }
        let f: Vec<&str> = l
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|s| !s.is_empty())
            .collect();
        let bad = |what: &str| format!("line {}: {what}: {l:?}", n + 1);
        let num = |i: usize, what: &str| -> Result<f64, String> {
            f.get(i)
                .and_then(|s| s.parse::<f64>().ok())
                .ok_or_else(|| bad(what))
        };
        let (value, percentile) = (num(0, "value")?, num(1, "percentile")?);
        if !(0.0..=1.0).contains(&percentile) {
            return Err(bad("percentile outside 0..=1"));
        }
        let total_count = f
            .get(2)
            .and_then(|s| s.parse::<u64>().ok())
            .ok_or_else(|| bad("count"))?;
        // The last line (q = 1) has no 1/(1 − q), or "Infinity" in CSV.
        let inverse = num(3, "").unwrap_or(1.0 / (1.0 - percentile));
        pts.push(HgrmPoint {
            value,
            percentile,
            total_count,
            inverse,
        });
    }
    if pts.is_empty() {
        return Err("no percentile lines".into());
    }
    Ok(pts)
}

/// Read an `.hgrm` file.
pub fn read_hgrm(path: &Path) -> Result<Vec<HgrmPoint>, PlotError> {
    let text = std::fs::read_to_string(path).map_err(|e| PlotError::read(path, e))?;
    parse_hgrm(&text).map_err(|e| PlotError::read(path, e))
}

/// Draw the percentile distributions of histograms in ns (plotted in µs)
/// to `<out>.png` and `<out>.svg` on `canvas`.
pub fn latency_percentiles(
    out: &Path,
    title: &str,
    series: &[(&str, &Histogram<u64>)],
    canvas: &Canvas,
) -> Result<Vec<PathBuf>, PlotError> {
    let curves = series
        .iter()
        .filter(|(_, h)| !h.is_empty())
        .map(|(name, h)| {
            // x = log10(1/(1 − q)): 0 = median-and-below … 4 = 99.99 %.
            let x_max = (h.len() as f64).log10().max(1.0);
            let pts = (0..=(x_max * 50.0) as usize)
                .map(|i| {
                    let x = i as f64 / 50.0;
                    let q = 1.0 - 10f64.powf(-x);
                    (x, h.value_at_quantile(q) as f64 / 1e3)
                })
                .collect();
            (name.to_string(), pts)
        })
        .collect();
    write_figure(out, &Percentiles { title, curves }, canvas)
}

/// Draw percentile distributions read from `.hgrm` files (values in µs)
/// overlaid, as HdrHistogram's plotter does.
pub fn hgrm_percentiles(
    out: &Path,
    title: &str,
    series: &[(&str, &[HgrmPoint])],
    canvas: &Canvas,
) -> Result<Vec<PathBuf>, PlotError> {
    let curves = series
        .iter()
        .map(|(name, pts)| {
            let pts = pts
                .iter()
                .filter(|p| p.inverse.is_finite() && p.inverse >= 1.0)
                .map(|p| (p.inverse.log10(), p.value))
                .collect();
            (name.to_string(), pts)
        })
        .collect();
    write_figure(out, &Percentiles { title, curves }, canvas)
}

/// Curves of (log10(1/(1 − q)), latency µs).
struct Percentiles<'a> {
    title: &'a str,
    curves: Vec<(String, Vec<(f64, f64)>)>,
}

/// Axis label of x = log10(1/(1 − q)): 0%, 50%, 90%, 99%, 99.9%, …
fn percent(x: f64) -> String {
    let q = 100.0 * (1.0 - 10f64.powf(-x));
    let digits = (x.round() as i32 - 2).max(0) as usize;
    format!("{q:.digits$}%")
}

/// Ticks of a log axis over `lo..hi` (µs, both > 0), as log10: 1, 2, 5
/// in each decade, or every digit where the span holds fewer than three.
fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let decades = lo.log10().floor() as i32..=hi.log10().ceil() as i32;
    let at = |digits: &[f64]| -> Vec<f64> {
        decades
            .clone()
            .flat_map(|d| digits.iter().map(move |m| m * 10f64.powi(d)))
            .filter(|v| (lo..=hi).contains(v))
            .map(f64::log10)
            .collect()
    };
    let ticks = at(&[1.0, 2.0, 5.0]);
    if ticks.len() >= 3 {
        ticks
    } else {
        at(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0])
    }
}

/// A tick's label: the value 10^y (µs) with the digits it has.
fn log_label(y: f64) -> String {
    let v = 10f64.powf(y);
    let digits = (1 - v.log10().floor() as i32).clamp(0, 3) as usize;
    let s = format!("{v:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

impl Draw for Percentiles<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        pen: Pen,
    ) -> Result<(), String> {
        let x_max = self
            .curves
            .iter()
            .flat_map(|c| c.1.iter().map(|p| p.0))
            .fold(1.0, f64::max);
        let (lo, hi) = self
            .curves
            .iter()
            .flat_map(|c| c.1.iter().map(|p| p.1))
            .filter(|y| *y > 0.0)
            .fold((f64::MAX, 0.0f64), |(a, b), y| (a.min(y), b.max(y)));
        let (lo, hi) = ((lo * 0.8).max(0.1).min(hi.max(0.1)), (hi * 1.25).max(1.0));
        let mut keys = vec![0.0, 2f64.log10()];
        keys.extend((1..=x_max.floor() as usize).map(|d| d as f64));

        root.fill(&WHITE).ctx()?;
        // y is drawn as log10(µs) on a linear axis, so that its ticks are
        // chosen here (plotters' log axis crowds one decade and skips others).
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, pen.font(18))
            .margin(pen.px(12))
            .x_label_area_size(pen.px(40))
            .y_label_area_size(pen.px(60))
            .build_cartesian_2d(
                Keyed {
                    inner: (0.0..x_max).into(),
                    keys,
                },
                Keyed {
                    inner: (lo.log10()..hi.log10()).into(),
                    keys: log_ticks(lo, hi),
                },
            )
            .ctx()?;
        chart
            .configure_mesh()
            .x_desc("percentile")
            .y_desc("latency (µs)")
            .label_style(pen.font(12))
            .axis_desc_style(pen.font(12))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(210, 210, 210))
            .x_label_formatter(&|x| percent(*x))
            .y_label_formatter(&|y| log_label(*y))
            .draw()
            .ctx()?;
        let width = pen.px(2);
        for (i, (name, pts)) in self.curves.iter().enumerate() {
            let c = color(i);
            let pts = pts
                .iter()
                .filter(|p| p.1 > 0.0)
                .map(|&(x, y)| (x, y.log10()));
            let sample = pen.off(20);
            chart
                .draw_series(LineSeries::new(pts, c.stroke_width(width)))
                .ctx()?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + sample, y)], c.stroke_width(width))
                });
        }
        chart
            .configure_series_labels()
            .label_font(pen.font(12))
            .legend_area_size(pen.px(30))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .ctx()?;
        Ok(())
    }
}

/// An f64 axis with ticks at given points (plotters' `WithKeyPoints`
/// loses the f64 formatter the mesh needs).
struct Keyed {
    inner: RangedCoordf64,
    keys: Vec<f64>,
}

impl Ranged for Keyed {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn range(&self) -> std::ops::Range<f64> {
        self.inner.range()
    }

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(v, limit)
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.keys.clone()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percent_labels_name_the_percentiles() {
        let got: Vec<String> = [0.0, 2f64.log10(), 1.0, 2.0, 3.0, 4.0].map(percent).into();
        assert_eq!(got, ["0%", "50%", "90%", "99%", "99.9%", "99.99%"]);
    }

    #[test]
    fn latency_ticks_reach_below_100_us_and_do_not_crowd() {
        let label =
            |lo, hi| -> Vec<String> { log_ticks(lo, hi).into_iter().map(log_label).collect() };
        assert_eq!(
            label(8.0, 1250.0),
            ["10", "20", "50", "100", "200", "500", "1000"]
        );
        assert_eq!(label(0.5, 30.0), ["0.5", "1", "2", "5", "10", "20"]);
        // A span within one decade gets every digit.
        assert_eq!(label(650.0, 1050.0), ["700", "800", "900", "1000"]);
    }

    #[test]
    fn a_bad_line_is_named() {
        let e = parse_hgrm("Value Percentile\n\n  1.0 0.5 3 2.0\n  x 0.9 1\n").unwrap_err();
        assert!(e.starts_with("line 4: value"), "{e}");
        assert_eq!(
            parse_hgrm("#[Mean = 1]\n").unwrap_err(),
            "no percentile lines"
        );
    }
}
