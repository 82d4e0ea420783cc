//! The exchange method for the semi-infinite limits: the interior points
//! where they are imposed, and the previous solution's violating extrema.

use super::roots::{cubic_roots, quad_roots};
use super::*;

/// Where interior constraints are imposed: (segment, τ/h).
#[derive(Debug, Clone, Default)]
pub(super) struct Points {
    pub(super) u: Vec<(usize, f64)>,
    pub(super) vel: Vec<(usize, f64)>,
    pub(super) eta: Vec<(usize, f64)>,
}

impl Points {
    pub(super) fn len(&self) -> usize {
        self.u.len() + self.vel.len() + self.eta.len()
    }

    /// Take these points in too.
    pub(super) fn add(&mut self, v: Points) {
        self.u.extend(v.u);
        self.vel.extend(v.vel);
        self.eta.extend(v.eta);
    }

    /// These points minus those already in `have` (same segment, τ/h within 1e-9).
    pub(super) fn without(self, have: &Points) -> Points {
        let f = |new: Vec<(usize, f64)>, old: &[(usize, f64)]| -> Vec<(usize, f64)> {
            new.into_iter()
                .filter(|&(k, x)| !old.iter().any(|&(k2, x2)| k2 == k && (x2 - x).abs() < 1e-9))
                .collect()
        };
        Points {
            u: f(self.u, &have.u),
            vel: f(self.vel, &have.vel),
            eta: f(self.eta, &have.eta),
        }
    }
}

impl Solver<'_> {
    /// Interior extrema of the previous solution that violate a limit.
    pub(super) fn violations(&self, sol: &NodeSol, tol: f64) -> Points {
        let m = &self.p.model;
        let (c1, c2) = (m.c1(), m.c2());
        let h = sol.h;
        let hard = 1.0 - self.p.options.rho_margin;
        let scale = |lim: f64, is_eta: bool| {
            if self.mode == Mode::MinTime || is_eta {
                lim * sol.t
            } else {
                lim * hard
            }
        };
        let mut out = Points::default();
        for k in 0..self.n {
            let s = sol.s[k];
            let x = sol.xi[k];
            let mut u_hit = false;
            let mut v_hit = false;
            for a in 0..2 {
                let [_, z1, z2, z3] = x[a];
                let sa = s[a];
                // u(τ) = u0 + u1 τ + u2 τ²: stationary where u1 + 2 u2 τ = 0.
                let u0 = z2 + c1 * z3 + c2 * sa;
                let u1 = z3 + c1 * sa;
                let u2 = 0.5 * sa;
                let ub = scale(self.p.u_max[a], false);
                if u2 != 0.0 {
                    let tau = -u1 / (2.0 * u2);
                    if tau > 0.0 && tau < h {
                        let val = u0 + u1 * tau + u2 * tau * tau;
                        if val.abs() > ub * (1.0 + tol) && !u_hit {
                            refined_point(&mut out.u, k, tau / h);
                            u_hit = true;
                        }
                    }
                }
                // q̇0(τ): stationary where u(τ) = 0.
                let vb = scale(self.p.v_max[a], false);
                for tau in quad_roots(u2, u1, u0, 0.0, h) {
                    let val = z1
                        + c1 * z2
                        + c2 * z3
                        + (z2 + c1 * z3 + c2 * sa) * tau
                        + (z3 + c1 * sa) * tau * tau / 2.0
                        + sa * tau * tau * tau / 6.0;
                    if val.abs() > vb * (1.0 + tol) && !v_hit {
                        refined_point(&mut out.vel, k, tau / h);
                        v_hit = true;
                    }
                }
            }
            // |w(τ)|², w = z̈(τ) = A + Bτ + Cτ²/2: stationary where w·w' = 0.
            let (ax, bx, cx) = (x[0][2], x[0][3], s[0]);
            let (ay, by, cy) = (x[1][2], x[1][3], s[1]);
            let d0 = ax * bx + ay * by;
            let d1 = ax * cx + ay * cy + bx * bx + by * by;
            let d2 = 1.5 * (bx * cx + by * cy);
            let d3 = 0.5 * (cx * cx + cy * cy);
            let wb = scale(self.vb, true) * m.omega1 * m.omega1;
            let mut worst: Option<(f64, f64)> = None;
            for tau in cubic_roots([d0, d1, d2, d3], 0.0, h) {
                let wx = ax + bx * tau + 0.5 * cx * tau * tau;
                let wy = ay + by * tau + 0.5 * cy * tau * tau;
                let val = wx.hypot(wy);
                if val > wb * (1.0 + tol) && worst.is_none_or(|w| val > w.1) {
                    worst = Some((tau, val));
                }
            }
            if let Some((tau, _)) = worst {
                refined_point(&mut out.eta, k, tau / h);
            }
        }
        out
    }
}

/// An interior point f = τ/h of segment k; in the outer quarter also the
/// points 1/2, 3/4 and 7/8 of the way to the nearer end: an extremum there
/// tends to the node, halving its distance each exchange round.
pub(super) fn refined_point(out: &mut Vec<(usize, f64)>, k: usize, f: f64) {
    out.push((k, f));
    for w in [0.5, 0.75, 0.875] {
        if f > 0.75 {
            out.push((k, f + w * (1.0 - f)));
        } else if f < 0.25 {
            out.push((k, f * (1.0 - w)));
        }
    }
}
