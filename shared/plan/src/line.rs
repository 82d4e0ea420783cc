//! Moves along a straight line (2.44)-(2.50), Remark 4: when the line's flat
//! output applies instead of the per-axis one, and keeping a plan on it.

use slosh_scenario::{LineFlatOutput, PlanMethod, Scenario};

use crate::trajectory::LINE_TOL;
use crate::FlatDerivs;

/// The unit direction of the move when the straight-line flat output
/// applies: `planner.line_flat_output = "auto"`, no obstacles, a move of
/// non-zero length, and start, goal and the via point collinear (to
/// [`LINE_TOL`] of the move's length). `None`: per axis.
pub fn direction(s: &Scenario) -> Option<[f64; 2]> {
    if s.planner.line_flat_output == LineFlatOutput::Off || !s.obstacles.is_empty() {
        return None;
    }
    let (dx, dy) = (s.goal.x - s.start.x, s.goal.y - s.start.y);
    let len = dx.hypot(dy);
    if !(len.is_finite() && len > 1e-9) {
        return None;
    }
    let d = [dx / len, dy / len];
    if let Some(v) = s.via {
        let off = (v.y - s.start.y) * d[0] - (v.x - s.start.x) * d[1];
        if off.abs() > LINE_TOL * len {
            return None;
        }
        // The rest-to-rest via path (2.60) has g'(s_c) = 0 at the via point:
        // it stays on the line only when the line is horizontal.
        if s.planner.method == PlanMethod::RestToRest && d[1].abs() > LINE_TOL {
            return None;
        }
    }
    Some(d)
}

/// Whether w is along ±d (or zero), to [`LINE_TOL`] relative to |w|.
pub fn along(w: [f64; 2], d: [f64; 2]) -> bool {
    (w[1] * d[0] - w[0] * d[1]).abs() <= LINE_TOL * w[0].hypot(w[1])
}

/// Put flat-output segments exactly on the line through `origin` along the
/// unit direction `d` (the planner's line constraints hold to solver precision).
pub fn onto(seg: &mut [[FlatDerivs; 2]], origin: [f64; 2], d: [f64; 2]) {
    for [zx, zy] in seg {
        for (j, (x, y)) in zx.iter_mut().zip(zy.iter_mut()).enumerate() {
            let o = if j == 0 { origin } else { [0.0; 2] };
            let a = (*x - o[0]) * d[0] + (*y - o[1]) * d[1];
            *x = o[0] + a * d[0];
            *y = o[1] + a * d[1];
        }
    }
}
