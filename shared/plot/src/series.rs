//! One run as time-aligned columns, one entry per control cycle.

use slosh_model::{Params, Reference};

use crate::PlotError;

/// Index of x1 (sloshing mass, relative to the container) in q.
pub const X1: usize = 0;
/// Index of y1 in q.
pub const Y1: usize = 1;
/// Index of x0 (container) in q.
pub const X0: usize = 2;
/// Index of y0 in q.
pub const Y0: usize = 3;

/// A run to draw: a label and columns aligned with `t` (SI units). A
/// column is either empty (no such data) or as long as `t`, NaN where that
/// cycle's sample is missing. Fill the fields directly for runs without a
/// log (an open-loop simulation), or read a log with
/// [`Series::from_log`] / [`Series::from_csv_dir`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Series {
    /// Legend label (the controller, the method).
    pub label: String,
    /// Time on the plan of each cycle (s).
    pub t: Vec<f64>,
    /// Measured q = [x1, y1, x0, y0] (m); x1, y1 relative to the container.
    pub q: [Vec<f64>; 4],
    /// q̇ (m/s): the observer's estimate, or differences of q.
    pub dq: [Vec<f64>; 4],
    /// Reference container position [x0, y0] from the plan (m).
    pub q_ref: [Vec<f64>; 2],
    /// Reference container velocity [ẋ0, ẏ0] (m/s).
    pub dq_ref: [Vec<f64>; 2],
    /// Maximum sloshing height η̄ (2.16) (m).
    pub eta: Vec<f64>,
    /// Applied input u = [ux, uy], the container acceleration (m/s²).
    pub u: [Vec<f64>; 2],
    /// The active controller's nominal input before the safety filter (m/s²).
    pub u_nominal: [Vec<f64>; 2],
    /// Estimation error q̂ − q (m).
    pub q_err: [Vec<f64>; 4],
    /// Estimation error of the velocity, the observer's q̇ minus differences
    /// of the measured q (m/s): the thesis' Fig. 4.13.
    pub dq_err: [Vec<f64>; 4],
    /// `slosh_wire::actuation_flags` of each cycle.
    pub flags: Vec<u32>,
}

impl Series {
    /// A series with its time column and every other column empty.
    pub fn new(label: impl Into<String>, t: Vec<f64>) -> Self {
        Self {
            label: label.into(),
            t,
            ..Self::default()
        }
    }

    /// Cycles.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// No cycles.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// η̄ of every cycle from q's x1, y1.
    pub fn set_eta(&mut self, p: &Params) {
        self.eta = self.q[X1]
            .iter()
            .zip(&self.q[Y1])
            .map(|(&x, &y)| slosh_model::height::eta_bar(p, x, y))
            .collect();
    }

    /// q̇ from q by differences (central inside, one-sided at the ends).
    pub fn differentiate(&mut self) {
        self.dq = self.differences();
    }

    /// Differences of q (central inside, one-sided at the ends) (m/s).
    pub fn differences(&self) -> [Vec<f64>; 4] {
        std::array::from_fn(|i| derivative(&self.t, &self.q[i]))
    }

    /// Reference position and velocity of the container at each t.
    pub fn set_reference(&mut self, r: &impl Reference) {
        let pts: Vec<_> = self.t.iter().map(|&t| r.at(t)).collect();
        self.q_ref = [X0, Y0].map(|i| pts.iter().map(|p| p.q[i]).collect());
        self.dq_ref = [X0, Y0].map(|i| pts.iter().map(|p| p.dq[i]).collect());
    }

    /// Tracking error of the container, q0 − q0_ref, per axis (empty
    /// without a reference).
    pub fn tracking_error(&self) -> [Vec<f64>; 2] {
        std::array::from_fn(|a| {
            if self.q_ref[a].is_empty() || self.q[X0 + a].is_empty() {
                return Vec::new();
            }
            self.q[X0 + a]
                .iter()
                .zip(&self.q_ref[a])
                .map(|(q, r)| q - r)
                .collect()
        })
    }

    /// Every non-empty column is as long as `t`.
    pub fn check(&self) -> Result<(), PlotError> {
        let n = self.t.len();
        let cols: [(&str, &[Vec<f64>]); 9] = [
            ("q", &self.q),
            ("dq", &self.dq),
            ("q_ref", &self.q_ref),
            ("dq_ref", &self.dq_ref),
            ("eta", std::slice::from_ref(&self.eta)),
            ("u", &self.u),
            ("u_nominal", &self.u_nominal),
            ("q_err", &self.q_err),
            ("dq_err", &self.dq_err),
        ];
        let bad = cols.iter().find_map(|(name, c)| {
            c.iter()
                .enumerate()
                .find(|(_, v)| !v.is_empty() && v.len() != n)
                .map(|(i, v)| format!("{name}[{i}] has {} entries, t has {n}", v.len()))
        });
        let bad = bad.or_else(|| {
            (!self.flags.is_empty() && self.flags.len() != n)
                .then(|| format!("flags has {} entries, t has {n}", self.flags.len()))
        });
        match bad {
            None => Ok(()),
            Some(reason) => Err(PlotError::Data {
                label: self.label.clone(),
                reason,
            }),
        }
    }
}

fn derivative(t: &[f64], y: &[f64]) -> Vec<f64> {
    let n = t.len().min(y.len());
    (0..n)
        .map(|k| {
            let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
            if a == b {
                0.0
            } else {
                (y[b] - y[a]) / (t[b] - t[a])
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn differences_of_a_parabola_are_its_slope() {
        let t: Vec<f64> = (0..11).map(|k| k as f64 * 0.1).collect();
        let mut s = Series::new("p", t.clone());
        s.q = std::array::from_fn(|_| t.iter().map(|t| t * t).collect());
        s.differentiate();
        // Central differences are exact for a parabola inside.
        for (v, t) in s.dq[X0].iter().zip(&t).take(10).skip(1) {
            assert!((v - 2.0 * t).abs() < 1e-12);
        }
        assert!(s.check().is_ok());
        s.eta.push(1.0);
        let e = s.check().unwrap_err().to_string();
        assert!(
            e.contains("series p: eta[0] has 1 entries, t has 11"),
            "{e}"
        );
    }
}
