//! A small dense convex QP with a constant positive definite Hessian, solved
//! by a primal-dual active-set method, allocation-free after construction:
//!
//!   min ½ xᵀPx + qᵀx   s.t.   lo ≤ x ≤ hi,   gᵀx ≤ d   (one general row).
//!
//! This is the LMPC problem (3.29) without its η̄ cones: the box is the
//! actuator bound on every predicted input, the row the Lyapunov
//! contraction. Each iteration fixes the active bounds, solves the reduced
//! KKT system of the free variables (Cholesky of P restricted to them, with
//! the row eliminated by its multiplier when active), then releases the
//! active constraint with the most negative multiplier or adds the most
//! violated inactive one. The active set of the previous solve is the warm
//! start: consecutive cycles of the loop rarely change it. When the
//! iterations run out [`BoxRowQp::solve`] says so and the caller uses its
//! general solver. The Cholesky is `crate::dense`'s.

// Dense index loops read like the algebra they implement.
#![allow(clippy::needless_range_loop)]

use crate::dense::{chol_solve, cholesky};

/// Which bound a variable sits on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Bound {
    Free,
    Lo,
    Hi,
}

/// The solver with its workspace.
#[derive(Debug, Clone)]
pub struct BoxRowQp {
    n: usize,
    /// P, row-major n × n.
    p: Vec<f64>,
    bound: Vec<Bound>,
    row_active: bool,
    /// Workspace: free indices, reduced Cholesky factor, vectors.
    free: Vec<usize>,
    l: Vec<f64>,
    rhs: Vec<f64>,
    w: Vec<f64>,
    grad: Vec<f64>,
    /// Solution and multiplier of the row.
    pub x: Vec<f64>,
    /// Multiplier of gᵀx ≤ d (0 when inactive).
    pub mu: f64,
    /// Iterations of the last solve.
    pub iterations: u32,
}

/// Feasibility and optimality tolerance (absolute, in the units of x and of
/// the gradient).
const TOL: f64 = 1e-10;

impl BoxRowQp {
    /// For the n × n positive definite `p` (row-major).
    pub fn new(n: usize, p: &[f64]) -> Self {
        assert_eq!(p.len(), n * n, "P must be n × n");
        Self {
            n,
            p: p.to_vec(),
            bound: vec![Bound::Free; n],
            row_active: false,
            free: Vec::with_capacity(n),
            l: vec![0.0; n * n],
            rhs: vec![0.0; n],
            w: vec![0.0; n],
            grad: vec![0.0; n],
            x: vec![0.0; n],
            mu: 0.0,
            iterations: 0,
        }
    }

    /// Forget the warm start (all constraints inactive).
    pub fn reset(&mut self) {
        self.bound.iter_mut().for_each(|b| *b = Bound::Free);
        self.row_active = false;
    }

    /// ½xᵀPx + qᵀx at the current solution.
    pub fn objective(&self, q: &[f64]) -> f64 {
        self.objective_at(q, &self.x)
    }

    /// ½xᵀPx + qᵀx at `x`.
    pub fn objective_at(&self, q: &[f64], x: &[f64]) -> f64 {
        let n = self.n;
        let mut v = 0.0;
        for i in 0..n {
            let mut px = 0.0;
            for j in 0..n {
                px += self.p[i * n + j] * x[j];
            }
            v += x[i] * (0.5 * px + q[i]);
        }
        v
    }

    /// Solve for `q`, bounds `lo`/`hi` and the row (`g`, `d`); true if the
    /// KKT conditions hold within the tolerance after at most `max_iter`
    /// active-set changes (then `x` is the optimum), false otherwise.
    pub fn solve(
        &mut self,
        q: &[f64],
        lo: &[f64],
        hi: &[f64],
        g: &[f64],
        d: f64,
        max_iter: u32,
    ) -> bool {
        let n = self.n;
        // A bound of the warm start that no longer makes sense is dropped.
        for i in 0..n {
            if lo[i] > hi[i] {
                return false;
            }
        }
        self.iterations = 0;
        while self.iterations < max_iter {
            self.iterations += 1;
            if !self.solve_active(q, lo, hi, g, d) {
                return false;
            }
            // Gradient of the Lagrangian without the bound multipliers.
            for i in 0..n {
                let mut s = q[i];
                for j in 0..n {
                    s += self.p[i * n + j] * self.x[j];
                }
                if self.row_active {
                    s += self.mu * g[i];
                }
                self.grad[i] = s;
            }
            // Most negative multiplier of an active constraint.
            let mut worst: Option<(usize, f64)> = None; // index n = the row
            for i in 0..n {
                let m = match self.bound[i] {
                    Bound::Free => continue,
                    Bound::Hi => -self.grad[i],
                    Bound::Lo => self.grad[i],
                };
                if m < -TOL && worst.is_none_or(|(_, w)| m < w) {
                    worst = Some((i, m));
                }
            }
            if self.row_active && self.mu < -TOL && worst.is_none_or(|(_, w)| self.mu < w) {
                worst = Some((n, self.mu));
            }
            if let Some((i, _)) = worst {
                if i == n {
                    self.row_active = false;
                } else {
                    self.bound[i] = Bound::Free;
                }
                continue;
            }
            // Most violated inactive constraint.
            let mut viol: Option<(usize, f64, Bound)> = None;
            for i in 0..n {
                if self.bound[i] != Bound::Free {
                    continue;
                }
                let (v, b) = if self.x[i] > hi[i] {
                    (self.x[i] - hi[i], Bound::Hi)
                } else if self.x[i] < lo[i] {
                    (lo[i] - self.x[i], Bound::Lo)
                } else {
                    continue;
                };
                if v > TOL && viol.is_none_or(|(_, w, _)| v > w) {
                    viol = Some((i, v, b));
                }
            }
            if !self.row_active {
                let r: f64 = (0..n).map(|i| g[i] * self.x[i]).sum::<f64>() - d;
                if r > TOL && viol.is_none_or(|(_, w, _)| r > w) {
                    viol = Some((n, r, Bound::Free));
                }
            }
            match viol {
                Some((i, _, _)) if i == n => {
                    // The row pushes the variables it holds at a bound off
                    // that bound: free them, or the active set would be
                    // dependent (and the row could not be met).
                    self.row_active = true;
                    for j in 0..n {
                        let pushed = match self.bound[j] {
                            Bound::Hi => g[j] > 0.0,
                            Bound::Lo => g[j] < 0.0,
                            Bound::Free => false,
                        };
                        if pushed {
                            self.bound[j] = Bound::Free;
                        }
                    }
                }
                Some((i, _, b)) => self.bound[i] = b,
                None => {
                    if !self.row_active {
                        self.mu = 0.0;
                    }
                    return true;
                }
            }
        }
        false
    }

    /// x (and μ) for the current active set.
    fn solve_active(&mut self, q: &[f64], lo: &[f64], hi: &[f64], g: &[f64], d: f64) -> bool {
        let n = self.n;
        self.free.clear();
        for i in 0..n {
            match self.bound[i] {
                Bound::Free => self.free.push(i),
                Bound::Lo => self.x[i] = lo[i],
                Bound::Hi => self.x[i] = hi[i],
            }
        }
        let m = self.free.len();
        // Reduced P_FF and rhs = −(q_F + P_F,fixed x_fixed).
        for a in 0..m {
            let i = self.free[a];
            let mut s = -q[i];
            for j in 0..n {
                if self.bound[j] != Bound::Free {
                    s -= self.p[i * n + j] * self.x[j];
                }
            }
            self.rhs[a] = s;
            for b in 0..=a {
                self.l[a * n + b] = self.p[i * n + self.free[b]];
            }
        }
        if !cholesky(&mut self.l, n, m) {
            return false;
        }
        // x_F = P_FF⁻¹ rhs.
        chol_solve(&self.l, n, m, &mut self.rhs);
        if self.row_active {
            // w = P_FF⁻¹ g_F; μ from g_Fᵀ(x_F − μ w) = d − g_fixedᵀ x_fixed.
            let mut gfix = 0.0;
            for j in 0..n {
                if self.bound[j] != Bound::Free {
                    gfix += g[j] * self.x[j];
                }
            }
            for a in 0..m {
                self.w[a] = g[self.free[a]];
            }
            chol_solve(&self.l, n, m, &mut self.w);
            let gw: f64 = (0..m).map(|a| g[self.free[a]] * self.w[a]).sum();
            let gx: f64 = (0..m).map(|a| g[self.free[a]] * self.rhs[a]).sum();
            if gw.abs() < 1e-14 {
                return false;
            }
            self.mu = (gx + gfix - d) / gw;
            for a in 0..m {
                self.x[self.free[a]] = self.rhs[a] - self.mu * self.w[a];
            }
        } else {
            self.mu = 0.0;
            for a in 0..m {
                self.x[self.free[a]] = self.rhs[a];
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute force over every active set of a 3-variable problem.
    #[test]
    fn matches_the_kkt_point_on_small_problems() {
        let p = [4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0];
        let mut qp = BoxRowQp::new(3, &p);
        let lo = [-1.0, -0.5, -2.0];
        let hi = [1.0, 0.5, 2.0];
        let g = [1.0, 1.0, 0.0];
        for (q, d) in [
            ([-10.0, 3.0, 1.0], 0.2),
            ([0.1, 0.1, 0.1], 5.0),
            ([-2.0, -2.0, -9.0], -0.3),
            ([8.0, -8.0, 0.0], 0.0),
        ] {
            let ok = qp.solve(&q, &lo, &hi, &g, d, 50);
            assert!(
                ok,
                "q {q:?} d {d}: x {:?} mu {} bounds {:?} row {}",
                qp.x, qp.mu, qp.bound, qp.row_active
            );
            let x = qp.x.clone();
            // Feasible.
            for i in 0..3 {
                assert!(x[i] >= lo[i] - 1e-9 && x[i] <= hi[i] + 1e-9, "{x:?}");
            }
            assert!(g[0] * x[0] + g[1] * x[1] <= d + 1e-9);
            // Optimal: no feasible point on a fine grid does better.
            let f = |x: &[f64]| {
                let mut v = 0.0;
                for i in 0..3 {
                    let px: f64 = (0..3).map(|j| p[i * 3 + j] * x[j]).sum();
                    v += x[i] * (0.5 * px + q[i]);
                }
                v
            };
            let best = f(&x);
            let steps = 40;
            for a in 0..=steps {
                for b in 0..=steps {
                    for c in 0..=steps {
                        let y = [
                            lo[0] + (hi[0] - lo[0]) * a as f64 / steps as f64,
                            lo[1] + (hi[1] - lo[1]) * b as f64 / steps as f64,
                            lo[2] + (hi[2] - lo[2]) * c as f64 / steps as f64,
                        ];
                        if y[0] + y[1] <= d {
                            assert!(f(&y) >= best - 1e-9, "{y:?} beats {x:?}");
                        }
                    }
                }
            }
        }
    }
}
