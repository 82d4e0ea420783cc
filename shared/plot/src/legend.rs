//! One legend per figure, in rows under its title: every panel shows the
//! same series, and no panel loses data under a legend box.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::chart::{Figure, Style, MARGIN, Y_LABELS};
use crate::files::{Ctx, Pen};

/// What a legend entry shows next to its label.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Key {
    Stroke(Style),
    Fill(RGBAColor),
}

/// `text` as the label font draws it: the font renderer places no
/// combining marks, so η̄ (η and a combining macron) would show as "ηJ".
pub(crate) fn drawable(text: &str) -> String {
    text.replace("η\u{304}", "η max")
}

/// Legend entries of every panel, each label once, in drawing order.
pub(crate) fn entries(fig: &Figure) -> Vec<(String, Key)> {
    let mut v: Vec<(String, Key)> = Vec::new();
    let mut add = |l: &Option<String>, k: Key| {
        if let Some(l) = l.as_deref().map(drawable) {
            if !v.iter().any(|(x, _)| *x == l) {
                v.push((l, k));
            }
        }
    };
    for p in fig.rows.iter().flatten() {
        for s in &p.shapes {
            match (s.fill, s.edge) {
                (Some(f), _) => add(&s.label, Key::Fill(f)),
                (None, Some(e)) => add(&s.label, Key::Stroke(e)),
                _ => {}
            }
        }
        p.hlines
            .iter()
            .for_each(|h| add(&h.label, Key::Stroke(h.style)));
        p.lines
            .iter()
            .for_each(|l| add(&l.label, Key::Stroke(l.style)));
    }
    v
}

const LEGEND_ROW: i32 = 16;
const LEGEND_FONT: u32 = 12;

/// Draw the entries in rows at the top of `area`; returns the area left
/// for the panels.
pub(crate) fn draw<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(String, Key)],
    pen: Pen,
) -> Result<DrawingArea<DB, Shift>, String> {
    if entries.is_empty() {
        return Ok(area.clone());
    }
    let font =
        TextStyle::from(pen.font(LEGEND_FONT).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    let width = area.dim_in_pixel().0 as i32;
    let row = pen.off(LEGEND_ROW);
    let left = pen.off(MARGIN as i32 + Y_LABELS as i32);
    // Lay out: sample 22 px, label, 16 px gap; wrap at the width.
    let mut at = Vec::with_capacity(entries.len());
    let (mut x, mut y) = (left, 0);
    for (label, _) in entries {
        let w = pen.off(22) + area.estimate_text_size(label, &font).ctx()?.0 as i32 + pen.off(16);
        if x + w > width && x > left {
            (x, y) = (left, y + row);
        }
        at.push((x, y));
        x += w;
    }
    let (strip, rest) = area.split_vertically(y + row + pen.off(4));
    let o = |n: i32| pen.off(n);
    for ((label, key), &(x, y)) in entries.iter().zip(&at) {
        let mid = y + row / 2;
        match *key {
            Key::Fill(c) => strip
                .draw(&Rectangle::new(
                    [(x, mid - o(5)), (x + o(18), mid + o(5))],
                    c.filled(),
                ))
                .ctx()?,
            Key::Stroke(st) if st.dots => strip
                .draw(&Circle::new((x + o(9), mid), pen.px(3), st.color.filled()))
                .ctx()?,
            Key::Stroke(st) => {
                let shape = st.shape(pen).stroke_width(pen.px(st.width.max(2)));
                let pieces: &[(i32, i32)] = if st.dashed {
                    &[(0, 7), (11, 18)]
                } else {
                    &[(0, 18)]
                };
                for &(a, b) in pieces {
                    strip
                        .draw(&PathElement::new(
                            vec![(x + o(a), mid), (x + o(b), mid)],
                            shape,
                        ))
                        .ctx()?;
                }
            }
        }
        strip
            .draw(&Text::new(label.as_str(), (x + o(22), mid), font.clone()))
            .ctx()?;
    }
    Ok(rest)
}

#[cfg(test)]
mod tests {
    #[test]
    fn eta_bar_is_spelled_out_for_the_font() {
        assert_eq!(super::drawable("LMPC (hard η\u{304})"), "LMPC (hard η max)");
        assert_eq!(super::drawable("TSMC (no CBF)"), "TSMC (no CBF)");
    }
}
