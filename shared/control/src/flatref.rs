//! A simple reference for tests and benchmarks (the planner crate makes the
//! real ones): a straight rest-to-rest move of the flat output of the
//! *linearised* model, z(t) = z₀ + (z_f − z₀)·s(t/T) with the 9th-order
//! polynomial s = τ⁵(126 − 420τ + 540τ² − 315τ³ + 70τ⁴) of (2.58), whose
//! first four derivatives vanish at both ends. The linear flat map is
//! x₀ = z + (2ζ/ω)ż + z̈/ω², x₁ = −z̈/ω², u = ẍ₀ (it solves
//! ẍ₁ + 2ζωẋ₁ + ω²x₁ = −u exactly).

use slosh_model::{Params, RefPoint, Reference, Q4};

/// Rest-to-rest straight move of the container from `start` to `goal` in `t_f`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearRestToRest {
    /// Start (m).
    pub start: (f64, f64),
    /// Goal (m).
    pub goal: (f64, f64),
    /// Transfer time (s).
    pub t_f: f64,
    omega: f64,
    zeta: f64,
    eta_gain: f64,
}

const C: [f64; 10] = [0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0];

/// d^n/dτ^n of s(τ) for n = 0..=4.
fn s_derivs(tau: f64) -> [f64; 5] {
    let mut out = [0.0; 5];
    for (n, o) in out.iter_mut().enumerate() {
        let mut acc = 0.0;
        for (k, c) in C.iter().enumerate().skip(n) {
            let mut f = *c;
            for j in 0..n {
                f *= (k - j) as f64;
            }
            acc += f * tau.powi((k - n) as i32);
        }
        *o = acc;
    }
    out
}

impl LinearRestToRest {
    /// Move for the model `p`.
    pub fn new(p: &Params, start: (f64, f64), goal: (f64, f64), t_f: f64) -> Self {
        Self {
            start,
            goal,
            t_f,
            omega: p.omega1,
            zeta: p.zeta1,
            eta_gain: p.eta_gain,
        }
    }
}

impl Reference for LinearRestToRest {
    fn at(&self, t: f64) -> RefPoint {
        let tau = (t / self.t_f).clamp(0.0, 1.0);
        let mut d = s_derivs(tau);
        if t <= 0.0 || t >= self.t_f {
            d[1..].iter_mut().for_each(|v| *v = 0.0);
            d[0] = if t <= 0.0 { 0.0 } else { 1.0 };
        }
        let (w, c) = (self.omega, 2.0 * self.zeta / self.omega);
        let w2 = w * w;
        let mut q = Q4::zeros();
        let mut dq = Q4::zeros();
        let mut ddq = Q4::zeros();
        for (axis, (a, b)) in [(self.start.0, self.goal.0), (self.start.1, self.goal.1)]
            .into_iter()
            .enumerate()
        {
            let l = b - a;
            let z: Vec5 = [
                a + l * d[0],
                l * d[1] / self.t_f,
                l * d[2] / self.t_f.powi(2),
                l * d[3] / self.t_f.powi(3),
                l * d[4] / self.t_f.powi(4),
            ];
            q[axis] = -z[2] / w2;
            dq[axis] = -z[3] / w2;
            ddq[axis] = -z[4] / w2;
            q[axis + 2] = z[0] + c * z[1] + z[2] / w2;
            dq[axis + 2] = z[1] + c * z[2] + z[3] / w2;
            ddq[axis + 2] = z[2] + c * z[3] + z[4] / w2;
        }
        RefPoint {
            t,
            q,
            dq,
            ddq,
            u: slosh_model::Input::new(ddq[2], ddq[3]),
            eta: self.eta_gain * q[0].hypot(q[1]),
        }
    }
    fn duration(&self) -> f64 {
        self.t_f
    }
}

type Vec5 = [f64; 5];
