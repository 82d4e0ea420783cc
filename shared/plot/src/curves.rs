//! Series columns as chart lines: gaps where data is missing, thinned to
//! what a figure can show, one colour per series.

use plotters::style::BLACK;

use crate::chart::{color, Line, Panel, Style};
use crate::Series;

/// Most points drawn per curve: enough for 800 px, and it keeps an SVG of
/// a long 1 kHz run small. Each bucket keeps its minimum and maximum, so
/// peaks (η̄ max) survive.
const MAX_POINTS: usize = 1600;

/// `(x, y)` of finite points, split where data is missing, thinned.
pub(crate) fn curve(x: &[f64], y: &[f64]) -> Vec<Vec<(f64, f64)>> {
    let (mut segs, mut cur) = (Vec::new(), Vec::new());
    for (&a, &b) in x.iter().zip(y) {
        if a.is_finite() && b.is_finite() {
            cur.push((a, b));
        } else if !cur.is_empty() {
            segs.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        segs.push(cur);
    }
    let total: usize = segs.iter().map(Vec::len).sum();
    let per = total.div_ceil(MAX_POINTS / 2).max(1);
    segs.into_iter().map(|s| thin(s, per)).collect()
}

/// Keep the first point, then each bucket's min and max in time order.
fn thin(s: Vec<(f64, f64)>, per: usize) -> Vec<(f64, f64)> {
    if per <= 1 || s.len() <= 2 {
        return s;
    }
    let mut out = vec![s[0]];
    for b in s[1..].chunks(per) {
        let lo = b.iter().min_by(|p, q| p.1.total_cmp(&q.1));
        let hi = b.iter().max_by(|p, q| p.1.total_cmp(&q.1));
        if let (Some(&lo), Some(&hi)) = (lo, hi) {
            if lo.0 <= hi.0 {
                out.extend([lo, hi]);
            } else {
                out.extend([hi, lo]);
            }
        }
    }
    out
}

pub(crate) fn line(label: Option<String>, x: &[f64], y: &[f64], style: Style) -> Line {
    Line {
        label,
        segments: curve(x, y),
        style,
    }
}

/// One curve per series that has column `y`, labelled with the series.
pub(crate) fn lines<'a>(
    series: &'a [Series],
    y: impl Fn(&'a Series) -> (&'a [f64], &'a [f64]),
) -> Vec<Line> {
    series
        .iter()
        .enumerate()
        .filter_map(|(i, s)| {
            let (x, y) = y(s);
            (!y.is_empty()).then(|| line(Some(s.label.clone()), x, y, Style::solid(color(i))))
        })
        .collect()
}

/// The references of the series, each once: black "reference" if they
/// share one, else dashed in the series' colour.
pub(crate) fn references<'a>(
    series: &'a [Series],
    xy: impl Fn(&'a Series) -> (&'a [f64], &'a [f64]),
) -> Vec<Line> {
    let mut seen: Vec<(&[f64], &[f64], usize)> = Vec::new();
    for (i, s) in series.iter().enumerate() {
        let (x, y) = xy(s);
        if !y.is_empty() && !seen.iter().any(|(a, b, _)| *a == x && *b == y) {
            seen.push((x, y, i));
        }
    }
    let one = seen.len() == 1;
    seen.into_iter()
        .map(|(x, y, i)| {
            let (label, c) = if one {
                ("reference".to_string(), BLACK)
            } else {
                (format!("{} reference", series[i].label), color(i))
            };
            line(Some(label), x, y, Style::dashed(c))
        })
        .collect()
}

pub(crate) fn panel(title: &str, y_desc: &str, lines: Vec<Line>) -> Panel {
    Panel {
        title: title.into(),
        x_desc: "t (s)".into(),
        y_desc: y_desc.into(),
        lines,
        ..Panel::default()
    }
}
