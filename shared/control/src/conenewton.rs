//! The LMPC's QP when its binding set is known: box bounds, the Lyapunov
//! row and the η̄ cones that bind held as equalities, solved by Newton's
//! method on the KKT conditions (SQP with the exact Hessian), then checked:
//!
//!   min ½ xᵀPx + qᵀx  s.t.  x_i = bound_i (i fixed),  gᵀx = d (row held),
//!                           ½(‖b_j + G_j x‖² − r²) = 0 (j held).
//!
//! Consecutive cycles of the loop mostly keep the binding set, so the last
//! cycle's set is a good guess: from it Newton converges in a few steps of
//! one small Cholesky each, where the interior-point method needs ~14. The
//! answer is accepted only if it is the optimum of the whole problem (every
//! multiplier of the right sign, every other constraint met); otherwise the
//! caller runs [`crate::coneqp`]. ½(‖p‖² − r²) ≤ 0 is the cone ‖p‖ ≤ r as a
//! smooth convex constraint, so these KKT conditions are the cone's. The
//! cones' maps are laid out as `crate::soc` says; the Cholesky is
//! `crate::dense`'s.

// Dense index loops read like the algebra they implement.
#![allow(clippy::needless_range_loop)]

use crate::dense::{chol_solve, cholesky};
use crate::soc;

/// Most cones held at once.
pub const MAX_HELD: usize = 8;

/// Where a variable is held.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hold {
    /// Free.
    Free,
    /// At its lower bound.
    Lo,
    /// At its upper bound.
    Hi,
}

/// The problem's data for one solve (borrowed from the LMPC).
pub struct Data<'a> {
    /// Linear cost.
    pub q: &'a [f64],
    /// Box.
    pub lo: &'a [f64],
    /// Box.
    pub hi: &'a [f64],
    /// The row gᵀx ≤ d (g has two entries, on x₀ and x₁).
    pub g: [f64; 2],
    /// Its bound.
    pub d: f64,
    /// Cone maps, row-major 2·cones × n: p_j = b_j + (rows 2j, 2j+1) x.
    pub gp: &'a [f64],
    /// Cone offsets b_j (2 per cone).
    pub b: &'a [[f64; 2]],
    /// Cone radius.
    pub r: f64,
}

/// Workspace and solution.
#[derive(Debug, Clone)]
pub struct ConeNewton {
    n: usize,
    p: Vec<f64>,
    free: Vec<usize>,
    k: Vec<f64>,
    rhs: Vec<f64>,
    /// H⁻¹ aᵢ per held equality, free components (MAX_HELD + 1 columns).
    y: Vec<f64>,
    /// Held equalities' gradients, free components.
    a: Vec<f64>,
    grad: Vec<f64>,
    x_start: Vec<f64>,
    /// Solution.
    pub x: Vec<f64>,
    /// Multipliers of the held cones, in the order given.
    pub lam: [f64; MAX_HELD],
    /// Multiplier of the row (0 when not held).
    pub mu: f64,
    /// Newton steps of the last solve.
    pub iterations: u32,
}

/// Stationarity and feasibility tolerance of the Newton iteration (relative).
const TOL: f64 = 1e-11;
/// Sign tolerance of the multipliers and slack of the constraints not held.
const CHECK_TOL: f64 = 1e-9;

impl ConeNewton {
    /// For the n × n positive definite `p` (row-major).
    pub fn new(n: usize, p: &[f64]) -> Self {
        assert_eq!(p.len(), n * n, "P must be n × n");
        Self {
            n,
            p: p.to_vec(),
            free: Vec::with_capacity(n),
            k: vec![0.0; n * n],
            rhs: vec![0.0; n],
            y: vec![0.0; (MAX_HELD + 1) * n],
            a: vec![0.0; (MAX_HELD + 1) * n],
            grad: vec![0.0; n],
            x_start: vec![0.0; n],
            x: vec![0.0; n],
            lam: [0.0; MAX_HELD],
            mu: 0.0,
            iterations: 0,
        }
    }

    /// Newton with the bounds `hold`, the row held if `row` and the cones
    /// `held` (indices into `data.b`) as equalities, from `x_start`; true if
    /// it converged (the multipliers' signs are not checked).
    fn solve(
        &mut self,
        data: &Data,
        hold: &[Hold],
        row: bool,
        held: &[usize],
        max_iter: u32,
    ) -> bool {
        let n = self.n;
        let nc = held.len();
        if nc > MAX_HELD {
            return false;
        }
        let ne = nc + row as usize;
        self.free.clear();
        for i in 0..n {
            self.x[i] = match hold[i] {
                Hold::Free => {
                    self.free.push(i);
                    self.x_start[i]
                }
                Hold::Lo => data.lo[i],
                Hold::Hi => data.hi[i],
            };
        }
        let m = self.free.len();
        if ne > m {
            return false;
        }
        self.lam = [0.0; MAX_HELD];
        self.mu = 0.0;
        self.iterations = 0;
        let r2 = data.r * data.r;
        let mut converged = false;
        while self.iterations < max_iter {
            self.iterations += 1;
            // K = P_FF + Σ λ_j (G_jᵀG_j)_FF; ∇f = Px + q.
            self.objective_gradient(data.q);
            for a in 0..m {
                let i = self.free[a];
                for b in 0..=a {
                    let j = self.free[b];
                    let mut v = self.p[i * n + j];
                    for (c, &cj) in held.iter().enumerate() {
                        let (r1, r2_) = soc::map_rows(data.gp, n, cj);
                        // A negative multiplier (a cone about to be released)
                        // would make K indefinite: its curvature is left out.
                        v += self.lam[c].max(0.0) * (r1[i] * r1[j] + r2_[i] * r2_[j]);
                    }
                    self.k[a * n + b] = v;
                }
            }
            if !cholesky(&mut self.k, n, m) {
                return false;
            }
            // Equalities: value c_e and gradient a_e (free part).
            let mut cval = [0.0; MAX_HELD + 1];
            let mut cscale = [1.0; MAX_HELD + 1];
            for (c, &cj) in held.iter().enumerate() {
                let pj = cone_point(data, cj, &self.x, n);
                cval[c] = 0.5 * (pj[0] * pj[0] + pj[1] * pj[1] - r2);
                cscale[c] = r2;
                let (r1, r2_) = soc::map_rows(data.gp, n, cj);
                for a in 0..m {
                    let i = self.free[a];
                    self.a[c * n + a] = r1[i] * pj[0] + r2_[i] * pj[1];
                }
            }
            if row {
                cval[nc] = data.g[0] * self.x[0] + data.g[1] * self.x[1] - data.d;
                cscale[nc] = data.d.abs().max(1e-12);
                for a in 0..m {
                    let i = self.free[a];
                    self.a[nc * n + a] = if i < 2 { data.g[i] } else { 0.0 };
                }
            }
            // w = K⁻¹∇f_F, Y = K⁻¹Aᵀ; S ν = c − A w; Δx = −w − Yν.
            for a in 0..m {
                self.rhs[a] = self.grad[self.free[a]];
            }
            chol_solve(&self.k, n, m, &mut self.rhs);
            for e in 0..ne {
                let (ye, ae) = (&mut self.y[e * n..e * n + m], &self.a[e * n..e * n + m]);
                ye.copy_from_slice(ae);
                chol_solve(&self.k, n, m, ye);
            }
            // S = A K⁻¹ Aᵀ (lower triangle, stride LD), factored like K.
            const LD: usize = MAX_HELD + 1;
            let mut s = [0.0; LD * LD];
            let mut nu = [0.0; LD];
            for e in 0..ne {
                let ae = &self.a[e * n..e * n + m];
                for f in 0..=e {
                    let yf = &self.y[f * n..f * n + m];
                    s[e * LD + f] = ae.iter().zip(yf).map(|(u, v)| u * v).sum();
                }
                nu[e] = cval[e]
                    - ae.iter()
                        .zip(&self.rhs[..m])
                        .map(|(u, v)| u * v)
                        .sum::<f64>();
            }
            if !cholesky(&mut s, LD, ne) {
                return false;
            }
            chol_solve(&s, LD, ne, &mut nu);
            let mut step = 0.0f64;
            let mut scale = 1.0f64;
            for a in 0..m {
                let mut d = -self.rhs[a];
                for e in 0..ne {
                    d -= self.y[e * n + a] * nu[e];
                }
                let i = self.free[a];
                self.x[i] += d;
                step = step.max(d.abs());
                scale = scale.max(self.x[i].abs());
            }
            self.lam[..nc].copy_from_slice(&nu[..nc]);
            if row {
                self.mu = nu[nc];
            }
            if !step.is_finite() {
                return false;
            }
            let feas = (0..ne).all(|e| cval[e].abs() <= TOL * cscale[e]);
            if step <= TOL * scale && feas {
                converged = true;
                break;
            }
        }
        converged
    }

    /// Newton on the binding set, corrected one change at a time (a held
    /// constraint whose multiplier has the wrong sign is released, else
    /// the most violated one not held is added) at most `max_changes`
    /// times. True once the answer is the whole problem's optimum; the
    /// sets then hold the binding set found (the next cycle's guess).
    #[allow(clippy::too_many_arguments)]
    pub fn solve_active_set(
        &mut self,
        data: &Data,
        hold: &mut [Hold],
        row: &mut bool,
        held: &mut Vec<usize>,
        others: &mut Vec<usize>,
        x0: &[f64],
        max_iter: u32,
        max_changes: u32,
    ) -> bool {
        let mut total = 0;
        self.x_start.copy_from_slice(x0);
        for change in 0..=max_changes {
            if change > 0 {
                self.x_start.copy_from_slice(&self.x);
            }
            let ok = self.solve(data, hold, *row, held, max_iter);
            total += self.iterations;
            if !ok {
                self.iterations = total;
                return false;
            }
            match self.check(data, hold, *row, held, others) {
                None => {
                    self.iterations = total;
                    return true;
                }
                Some(Change::Release(c)) => match c {
                    Constraint::Cone(i) => {
                        let j = held.remove(i);
                        others.push(j);
                    }
                    Constraint::Bound(i) => hold[i] = Hold::Free,
                    Constraint::Row => *row = false,
                },
                Some(Change::Add(c)) => match c {
                    Constraint::Cone(i) => {
                        if held.len() >= MAX_HELD {
                            self.iterations = total;
                            return false;
                        }
                        let j = others.remove(i);
                        held.push(j);
                    }
                    Constraint::Bound(i) => {
                        hold[i] = if self.x[i] > data.hi[i] {
                            Hold::Hi
                        } else {
                            Hold::Lo
                        }
                    }
                    Constraint::Row => *row = true,
                },
            }
        }
        self.iterations = total;
        false
    }

    /// The accepted answer's multipliers summed, each per unit of its own
    /// constraint's excess (a cone's ½(‖p‖² − r²) grows by r per unit of
    /// ‖p‖ − r; a held bound's multiplier is |∇L|, which `check` leaves in
    /// `grad`): the Lagrangian bounds f(x) ≥ f* − this · (x's violation).
    pub fn price(&self, hold: &[Hold], held: usize, r: f64) -> f64 {
        let cones: f64 = self.lam[..held].iter().map(|l| l.max(0.0)).sum::<f64>() * r;
        let bounds: f64 = hold
            .iter()
            .zip(&self.grad)
            .filter(|(h, _)| **h != Hold::Free)
            .map(|(_, g)| g.abs())
            .sum();
        cones + self.mu.max(0.0) + bounds
    }

    /// grad ← Px + q at the current x.
    fn objective_gradient(&mut self, q: &[f64]) {
        let n = self.n;
        for i in 0..n {
            let row = &self.p[i * n..(i + 1) * n];
            let mut s = q[i];
            for (a, b) in row.iter().zip(&self.x) {
                s += a * b;
            }
            self.grad[i] = s;
        }
    }

    /// None if the solution is the whole problem's optimum, else the change
    /// of the binding set to try next.
    fn check(
        &mut self,
        data: &Data,
        hold: &[Hold],
        row: bool,
        held: &[usize],
        others: &[usize],
    ) -> Option<Change> {
        let n = self.n;
        let nc = held.len();
        // Released first: the most negative multiplier.
        let mut worst: Option<(f64, Constraint)> = None;
        let consider = |w: &mut Option<(f64, Constraint)>, v: f64, c: Constraint| {
            if v < -CHECK_TOL && w.is_none_or(|(m, _)| v < m) {
                *w = Some((v, c));
            }
        };
        for c in 0..nc {
            consider(&mut worst, self.lam[c], Constraint::Cone(c));
        }
        if row {
            consider(&mut worst, self.mu, Constraint::Row);
        }
        // ∇L without the bound multipliers; a held bound's multiplier is its
        // negative (upper) or itself (lower) and must be ≥ 0.
        self.objective_gradient(data.q);
        for i in 0..n {
            let mut s = self.grad[i];
            for (c, &cj) in held.iter().enumerate() {
                let pj = cone_point(data, cj, &self.x, n);
                let (r1, r2) = soc::map_rows(data.gp, n, cj);
                s += self.lam[c] * (r1[i] * pj[0] + r2[i] * pj[1]);
            }
            if row && i < 2 {
                s += self.mu * data.g[i];
            }
            self.grad[i] = s;
        }
        let gscale = 1.0 + self.grad.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for i in 0..n {
            let m = match hold[i] {
                Hold::Free => continue,
                Hold::Hi => -self.grad[i],
                Hold::Lo => self.grad[i],
            };
            consider(&mut worst, m / gscale, Constraint::Bound(i));
        }
        if let Some((_, c)) = worst {
            return Some(Change::Release(c));
        }
        // Added next: the most violated, relative to its own scale.
        let mut add: Option<(f64, Constraint)> = None;
        let viol = |a: &mut Option<(f64, Constraint)>, v: f64, c: Constraint| {
            if v > CHECK_TOL && a.is_none_or(|(m, _)| v > m) {
                *a = Some((v, c));
            }
        };
        for i in 0..n {
            if hold[i] == Hold::Free {
                let (lo, hi, x) = (data.lo[i], data.hi[i], self.x[i]);
                let scale = 1.0 + lo.abs().max(hi.abs());
                viol(&mut add, (x - hi).max(lo - x) / scale, Constraint::Bound(i));
            }
        }
        if !row {
            let r = data.g[0] * self.x[0] + data.g[1] * self.x[1] - data.d;
            viol(&mut add, r / (1.0 + data.d.abs()), Constraint::Row);
        }
        for (o, &j) in others.iter().enumerate() {
            let p = cone_point(data, j, &self.x, n);
            viol(
                &mut add,
                p[0].hypot(p[1]) / data.r - 1.0,
                Constraint::Cone(o),
            );
        }
        add.map(|(_, c)| Change::Add(c))
    }
}

/// A constraint of the problem: a held cone (index into the held list) or
/// one not held (into the others), a bound, the row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Constraint {
    Cone(usize),
    Bound(usize),
    Row,
}

/// One change of the binding set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Change {
    Release(Constraint),
    Add(Constraint),
}

impl Data<'_> {
    /// p_j = b_j + G_j x, the sloshing position cone j bounds.
    pub fn point(&self, j: usize, x: &[f64]) -> [f64; 2] {
        cone_point(self, j, x, x.len())
    }
}

fn cone_point(data: &Data, j: usize, x: &[f64], n: usize) -> [f64; 2] {
    let (r1, r2) = soc::map_rows(data.gp, n, j);
    let dot = |r: &[f64]| r.iter().zip(x).map(|(a, b)| a * b).sum::<f64>();
    [data.b[j][0] + dot(r1), data.b[j][1] + dot(r2)]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data<'a>(q: &'a [f64], gp: &'a [f64], b: &'a [[f64; 2]]) -> Data<'a> {
        Data {
            q,
            lo: &[-2.0, -2.0],
            hi: &[2.0, 2.0],
            g: [0.0, 0.0],
            d: 1.0,
            gp,
            b,
            r: 1.0,
        }
    }

    /// min ½‖x − c‖² with ‖x‖ ≤ 1 in the plane, c outside: x = c/‖c‖ and,
    /// for ½(‖x‖² − 1) (gradient x), c − x = λx: λ = ‖c‖ − 1.
    #[test]
    fn projection_onto_a_disc_from_any_guess() {
        let p = [1.0, 0.0, 0.0, 1.0];
        let mut s = ConeNewton::new(2, &p);
        let gp = [1.0, 0.0, 0.0, 1.0];
        let b = [[0.0, 0.0]];
        let q = [-1.5, -2.0]; // c = (1.5, 2), ‖c‖ = 2.5
        for (held, start) in [(vec![0], [1.5, 2.0]), (vec![], [0.0, 0.0])] {
            let mut hold = [Hold::Free; 2];
            let (mut row, mut others) = (false, if held.is_empty() { vec![0] } else { vec![] });
            let mut held = held;
            let d = data(&q, &gp, &b);
            assert!(s.solve_active_set(
                &d,
                &mut hold,
                &mut row,
                &mut held,
                &mut others,
                &start,
                30,
                4
            ));
            assert!(
                (s.x[0] - 0.6).abs() < 1e-12 && (s.x[1] - 0.8).abs() < 1e-12,
                "{:?}",
                s.x
            );
            assert_eq!(held, vec![0]);
            assert!((s.lam[0] - 1.5).abs() < 1e-9, "{}", s.lam[0]);
        }
        // c inside: a held cone is released, the answer is c.
        let q = [-0.1, -0.1];
        let (mut hold, mut row, mut held, mut others) = ([Hold::Free; 2], false, vec![0], vec![]);
        let d = data(&q, &gp, &b);
        assert!(s.solve_active_set(
            &d,
            &mut hold,
            &mut row,
            &mut held,
            &mut others,
            &[0.5, 0.5],
            30,
            4
        ));
        assert!(held.is_empty() && (s.x[0] - 0.1).abs() < 1e-12);
    }

    /// A bound held that should not be is released; one needed is added.
    #[test]
    fn bounds_are_released_and_added() {
        let p = [2.0, 0.0, 0.0, 2.0];
        let mut s = ConeNewton::new(2, &p);
        let q = [-2.0, -10.0]; // optimum (1, 5) → (1, 2) with hi = 2
        let d = data(&q, &[], &[]);
        let (mut hold, mut row) = ([Hold::Hi, Hold::Free], false);
        let (mut held, mut others) = (vec![], vec![]);
        assert!(s.solve_active_set(
            &d,
            &mut hold,
            &mut row,
            &mut held,
            &mut others,
            &[0.0; 2],
            30,
            4
        ));
        assert_eq!(hold, [Hold::Free, Hold::Hi]);
        assert!((s.x[0] - 1.0).abs() < 1e-12 && (s.x[1] - 2.0).abs() < 1e-12);
        // With no changes allowed the wrong guess is refused.
        let mut hold = [Hold::Hi, Hold::Free];
        assert!(!s.solve_active_set(
            &d,
            &mut hold,
            &mut row,
            &mut held,
            &mut others,
            &[0.0; 2],
            30,
            0
        ));
    }
}
