//! A small dense conic QP, solved by a primal-dual interior-point method with
//! Nesterov-Todd scaling and Mehrotra's predictor-corrector (the scheme of
//! CVXOPT's `coneqp`, Vandenberghe 2010), allocation-free after construction:
//!
//!   min ½ xᵀPx + qᵀx   s.t.   g_iᵀx ≤ h_i (sparse rows, ≤ 2 nonzeros),
//!                             ‖h_j,1..2 − G_j,1..2 x‖ ≤ h_j,0 (3-D cones).
//!
//! This is the LMPC problem (3.29) when its η̄ cones bind: box and Lyapunov
//! rows, and the cones of the predicted steps that the cone-free optimum
//! violates (the cones' first rows carry no x, the radius is a constant).
//! Each iteration forms P + Gᵀ W⁻² G (box rows only touch the diagonal),
//! factors it once and solves twice (`crate::dense`); the cone algebra
//! and the NT scaling are `crate::soc`'s. clarabel remains the reference
//! and the fallback when this one does not converge (tests/lmpc_solvers.rs).

// Dense index loops read like the algebra they implement.
#![allow(clippy::needless_range_loop)]

use crate::dense::{chol_solve, cholesky};
use crate::soc::{self, NtScaling};

/// A linear row g_iᵀx ≤ h with at most two nonzeros.
#[derive(Debug, Clone, Copy)]
struct Row {
    idx: [usize; 2],
    val: [f64; 2],
    h: f64,
}

/// The solver and its workspace.
#[derive(Debug, Clone)]
pub struct ConeQp {
    n: usize,
    p: Vec<f64>,
    q: Vec<f64>,
    rows: Vec<Row>,
    /// Cone blocks: G rows 1 and 2 (row-major 2 × n each), row 0's one
    /// entry (index, value; value 0 for none), and h (3).
    cg: Vec<f64>,
    c0: Vec<(usize, f64)>,
    ch: Vec<[f64; 3]>,
    // Iterates: s, z per linear row; per cone.
    ls: Vec<f64>,
    lz: Vec<f64>,
    cs: Vec<[f64; 3]>,
    cz: Vec<[f64; 3]>,
    scale: Vec<NtScaling>,
    lam_l: Vec<f64>,
    lam_c: Vec<[f64; 3]>,
    /// Linear rows' scaling w = √(s/z).
    lw: Vec<f64>,
    /// ½xᵀPx + qᵀx at x, from the last residuals.
    obj: f64,
    // Steps and right-hand sides.
    dx: Vec<f64>,
    dls: Vec<f64>,
    dlz: Vec<f64>,
    dcs: Vec<[f64; 3]>,
    dcz: Vec<[f64; 3]>,
    rx: Vec<f64>,
    rl: Vec<f64>,
    rc: Vec<[f64; 3]>,
    ds_l: Vec<f64>,
    ds_c: Vec<[f64; 3]>,
    k: Vec<f64>,
    t: Vec<f64>,
    px_abs: Vec<f64>,
    /// Solution.
    pub x: Vec<f64>,
    /// Iterations of the last solve.
    pub iterations: u32,
}

/// Why a solve gave no answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConeQpFailure {
    /// The iteration limit came first (also: an infeasible problem).
    MaxIterations,
    /// The reduced KKT matrix was not positive definite, or a NaN appeared.
    Numerical,
}

/// Stopping tolerances: residuals relative to the data, and the gap.
const TOL_FEAS: f64 = 1e-8;
const TOL_GAP: f64 = 1e-8;

impl ConeQp {
    /// For the n × n positive definite `p` (row-major), with room for
    /// `max_rows` linear rows and `max_cones` cones.
    pub fn new(n: usize, p: &[f64], max_rows: usize, max_cones: usize) -> Self {
        assert_eq!(p.len(), n * n, "P must be n × n");
        Self {
            n,
            p: p.to_vec(),
            q: vec![0.0; n],
            rows: Vec::with_capacity(max_rows),
            cg: Vec::with_capacity(2 * n * max_cones),
            c0: Vec::with_capacity(max_cones),
            ch: Vec::with_capacity(max_cones),
            ls: Vec::with_capacity(max_rows),
            lz: Vec::with_capacity(max_rows),
            cs: Vec::with_capacity(max_cones),
            cz: Vec::with_capacity(max_cones),
            scale: Vec::with_capacity(max_cones),
            lam_l: Vec::with_capacity(max_rows),
            lam_c: Vec::with_capacity(max_cones),
            lw: Vec::with_capacity(max_rows),
            obj: 0.0,
            dx: vec![0.0; n],
            dls: Vec::with_capacity(max_rows),
            dlz: Vec::with_capacity(max_rows),
            dcs: Vec::with_capacity(max_cones),
            dcz: Vec::with_capacity(max_cones),
            rx: vec![0.0; n],
            rl: Vec::with_capacity(max_rows),
            rc: Vec::with_capacity(max_cones),
            ds_l: Vec::with_capacity(max_rows),
            ds_c: Vec::with_capacity(max_cones),
            k: vec![0.0; n * n],
            t: vec![0.0; n],
            px_abs: vec![1.0; n],
            x: vec![0.0; n],
            iterations: 0,
        }
    }

    /// Start a problem with linear cost `q` (no rows, no cones); entries
    /// beyond q's length cost `tail`.
    pub fn begin(&mut self, q: &[f64], tail: f64) {
        self.q[..q.len()].copy_from_slice(q);
        self.q[q.len()..].iter_mut().for_each(|v| *v = tail);
        self.rows.clear();
        self.cg.clear();
        self.c0.clear();
        self.ch.clear();
    }

    /// Add g_iᵀx ≤ h with g = val₀ e_idx₀ + val₁ e_idx₁ (val₁ = 0 for one entry).
    pub fn row(&mut self, idx: [usize; 2], val: [f64; 2], h: f64) {
        self.rows.push(Row { idx, val, h });
    }

    /// Add ‖(b₁ + r₁ᵀx, b₂ + r₂ᵀx)‖ ≤ radius·(1 + x_σ), rows r₁, r₂ (at
    /// most n long each), with the slack variable σ = `slack` in units of
    /// the radius (None: the radius alone).
    pub fn cone(&mut self, radius: f64, slack: Option<usize>, b: [f64; 2], r1: &[f64], r2: &[f64]) {
        // s = h − Gx with h = (1, b/radius), G = (−e_σ, −r₁/radius,
        // −r₂/radius): the same cone scaled to radius 1, so that a unit shift
        // of the start is of the cone's own size.
        let k = 1.0 / radius;
        self.ch.push([1.0, k * b[0], k * b[1]]);
        self.c0.push(slack.map_or((0, 0.0), |i| (i, -1.0)));
        // Rows shorter than n leave the last variables out (zeros).
        for r in [r1, r2] {
            self.cg.extend(r.iter().map(|v| -k * v));
            self.cg.extend(std::iter::repeat_n(0.0, self.n - r.len()));
        }
    }

    /// How far the solution is inside the i-th cone added, as a fraction of
    /// its radius (0: on its boundary).
    pub fn cone_margin(&self, i: usize) -> f64 {
        soc::margin(&self.cs[i])
    }

    /// Solve the problem set up since [`ConeQp::begin`].
    pub fn solve(&mut self, max_iter: u32) -> Result<(), ConeQpFailure> {
        let (nl, nc) = (self.rows.len(), self.ch.len());
        for v in [
            &mut self.ls,
            &mut self.lz,
            &mut self.lam_l,
            &mut self.lw,
            &mut self.dls,
            &mut self.dlz,
            &mut self.rl,
            &mut self.ds_l,
        ] {
            v.clear();
            v.resize(nl, 0.0);
        }
        for v in [
            &mut self.cs,
            &mut self.cz,
            &mut self.lam_c,
            &mut self.dcs,
            &mut self.dcz,
            &mut self.rc,
            &mut self.ds_c,
        ] {
            v.clear();
            v.resize(nc, [0.0; 3]);
        }
        self.scale.clear();
        self.scale.resize(nc, NtScaling::default());
        self.iterations = 0;
        self.start()?;
        let degree = (nl + nc) as f64;
        let hnorm = 1.0
            + self
                .rows
                .iter()
                .map(|r| r.h * r.h)
                .chain(
                    self.ch
                        .iter()
                        .map(|h| h[0] * h[0] + h[1] * h[1] + h[2] * h[2]),
                )
                .sum::<f64>()
                .sqrt();
        while self.iterations < max_iter {
            self.iterations += 1;
            // Residuals r_x = Px + q + Gᵀz, r_z = s + Gx − h.
            self.residuals();
            let gap = self.gap();
            let px = self.obj;
            // Dual residual per component, relative to that component's
            // cost terms (the slack's price is far above the others').
            let rxn = self
                .rx
                .iter()
                .zip(&self.px_abs)
                .map(|(r, s)| r.abs() / s)
                .fold(0.0, f64::max);
            let rzn = (self.rl.iter().map(|v| v * v).sum::<f64>()
                + self
                    .rc
                    .iter()
                    .map(|r| r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
                    .sum::<f64>())
            .sqrt();
            if !(gap.is_finite() && rxn.is_finite() && rzn.is_finite()) {
                return Err(ConeQpFailure::Numerical);
            }
            if rxn <= TOL_FEAS
                && rzn <= TOL_FEAS * hnorm
                && (gap <= TOL_GAP || gap <= TOL_GAP * px.abs())
            {
                return Ok(());
            }
            let mu = gap / degree;
            self.scaling()?;
            self.factor()?;
            // Predictor: the complementarity target −λ∘λ, i.e. d̃s = −λ.
            for i in 0..nl {
                self.ds_l[i] = -self.lam_l[i];
            }
            for j in 0..nc {
                let l = self.lam_c[j];
                self.ds_c[j] = [-l[0], -l[1], -l[2]];
            }
            self.newton();
            let alpha = self.max_step();
            // Centering from the predicted gap.
            let mut gap_aff = 0.0;
            for i in 0..nl {
                gap_aff += (self.ls[i] + alpha * self.dls[i]) * (self.lz[i] + alpha * self.dlz[i]);
            }
            for j in 0..nc {
                for c in 0..3 {
                    gap_aff += (self.cs[j][c] + alpha * self.dcs[j][c])
                        * (self.cz[j][c] + alpha * self.dcz[j][c]);
                }
            }
            let sigma = (gap_aff / gap).clamp(0.0, 1.0).powi(3);
            // Corrector: d_s = −λ∘λ − (W⁻¹Δs_a)∘(WΔz_a) + σμe, then d̃s = λ \ d_s.
            for i in 0..nl {
                let w = self.lw[i];
                let a = self.dls[i] / w;
                let b = self.dlz[i] * w;
                let l = self.lam_l[i];
                self.ds_l[i] = (-l * l - a * b + sigma * mu) / l;
            }
            for j in 0..nc {
                let sc = self.scale[j];
                let a = sc.apply(&self.dcs[j], true);
                let b = sc.apply(&self.dcz[j], false);
                let l = self.lam_c[j];
                let ll = soc::jordan(&l, &l);
                let ab = soc::jordan(&a, &b);
                let d = [-ll[0] - ab[0] + sigma * mu, -ll[1] - ab[1], -ll[2] - ab[2]];
                self.ds_c[j] = soc::jordan_div(&l, &d);
            }
            self.newton();
            let alpha = (0.99 * self.max_step()).min(1.0);
            for i in 0..self.n {
                self.x[i] += alpha * self.dx[i];
            }
            for i in 0..nl {
                self.ls[i] += alpha * self.dls[i];
                self.lz[i] += alpha * self.dlz[i];
            }
            for j in 0..nc {
                for c in 0..3 {
                    self.cs[j][c] += alpha * self.dcs[j][c];
                    self.cz[j][c] += alpha * self.dcz[j][c];
                }
            }
        }
        Err(ConeQpFailure::MaxIterations)
    }

    fn gap(&self) -> f64 {
        let mut g = 0.0;
        for i in 0..self.rows.len() {
            g += self.ls[i] * self.lz[i];
        }
        for j in 0..self.ch.len() {
            for c in 0..3 {
                g += self.cs[j][c] * self.cz[j][c];
            }
        }
        g
    }

    /// Gx for cone j (3 entries).
    fn cone_gx(&self, j: usize, x: &[f64]) -> [f64; 3] {
        let n = self.n;
        let r1 = &self.cg[2 * n * j..2 * n * j + n];
        let r2 = &self.cg[2 * n * j + n..2 * n * (j + 1)];
        let mut a = 0.0;
        let mut b = 0.0;
        for i in 0..n {
            a += r1[i] * x[i];
            b += r2[i] * x[i];
        }
        let (k, v) = self.c0[j];
        [v * x[k], a, b]
    }

    fn row_gx(r: &Row, x: &[f64]) -> f64 {
        r.val[0] * x[r.idx[0]] + r.val[1] * x[r.idx[1]]
    }

    fn residuals(&mut self) {
        let n = self.n;
        let mut obj = 0.0;
        for i in 0..n {
            let mut px = 0.0;
            for j in 0..n {
                px += self.p[i * n + j] * self.x[j];
            }
            obj += self.x[i] * (0.5 * px + self.q[i]);
            self.rx[i] = px + self.q[i];
            self.px_abs[i] = 1.0 + px.abs() + self.q[i].abs();
        }
        self.obj = obj;
        for (i, r) in self.rows.iter().enumerate() {
            self.rx[r.idx[0]] += r.val[0] * self.lz[i];
            self.rx[r.idx[1]] += r.val[1] * self.lz[i];
            self.rl[i] = self.ls[i] + Self::row_gx(r, &self.x) - r.h;
        }
        for j in 0..self.ch.len() {
            let z = self.cz[j];
            for i in 0..n {
                self.rx[i] += self.cg[2 * n * j + i] * z[1] + self.cg[2 * n * j + n + i] * z[2];
            }
            let (k, v) = self.c0[j];
            self.rx[k] += v * z[0];
            let gx = self.cone_gx(j, &self.x);
            for c in 0..3 {
                self.rc[j][c] = self.cs[j][c] + gx[c] - self.ch[j][c];
            }
        }
    }

    /// The starting point: x from (P + GᵀG)x = −q + Gᵀh, s = h − Gx and
    /// z = −s, each shifted into the cone's interior (CVXOPT's default start).
    fn start(&mut self) -> Result<(), ConeQpFailure> {
        let (n, nl, nc) = (self.n, self.rows.len(), self.ch.len());
        for i in 0..nl {
            self.lw[i] = 1.0;
        }
        for j in 0..nc {
            self.scale[j] = NtScaling::IDENTITY;
        }
        self.factor()?;
        for i in 0..n {
            self.t[i] = -self.q[i];
        }
        for r in &self.rows {
            self.t[r.idx[0]] += r.val[0] * r.h;
            self.t[r.idx[1]] += r.val[1] * r.h;
        }
        for j in 0..nc {
            let h = self.ch[j];
            for i in 0..n {
                self.t[i] += self.cg[2 * n * j + i] * h[1] + self.cg[2 * n * j + n + i] * h[2];
            }
            let (k, v) = self.c0[j];
            self.t[k] += v * h[0];
        }
        chol_solve(&self.k, n, n, &mut self.t);
        self.x.copy_from_slice(&self.t);
        let mut shift_s = f64::NEG_INFINITY;
        for (i, r) in self.rows.iter().enumerate() {
            self.ls[i] = r.h - Self::row_gx(r, &self.x);
            shift_s = shift_s.max(-self.ls[i]);
        }
        for j in 0..nc {
            let gx = self.cone_gx(j, &self.x);
            let s = [
                self.ch[j][0] - gx[0],
                self.ch[j][1] - gx[1],
                self.ch[j][2] - gx[2],
            ];
            self.cs[j] = s;
            shift_s = shift_s.max(s[1].hypot(s[2]) - s[0]);
        }
        // z̃ = −s̃: its shift is the largest eigenvalue of s̃ instead.
        let mut shift_z = f64::NEG_INFINITY;
        for i in 0..nl {
            shift_z = shift_z.max(self.ls[i]);
        }
        for j in 0..nc {
            let s = self.cs[j];
            shift_z = shift_z.max(s[0] + s[1].hypot(s[2]));
        }
        // Interior points stay; others move by 1 past the boundary.
        let ts = if shift_s < 0.0 { 0.0 } else { shift_s + 1.0 };
        let tz = if shift_z < 0.0 { 0.0 } else { shift_z + 1.0 };
        for i in 0..nl {
            let s = self.ls[i];
            self.ls[i] = s + ts;
            self.lz[i] = -s + tz;
        }
        for j in 0..nc {
            let s = self.cs[j];
            self.cs[j] = [s[0] + ts, s[1], s[2]];
            self.cz[j] = [-s[0] + tz, -s[1], -s[2]];
        }
        Ok(())
    }

    /// NT scaling points and λ = W z = W⁻¹ s.
    fn scaling(&mut self) -> Result<(), ConeQpFailure> {
        for i in 0..self.rows.len() {
            let (s, z) = (self.ls[i], self.lz[i]);
            if !(s > 0.0 && z > 0.0) {
                return Err(ConeQpFailure::Numerical);
            }
            self.lam_l[i] = (s * z).sqrt();
            self.lw[i] = (s / z).sqrt();
        }
        for j in 0..self.ch.len() {
            let (s, z) = (self.cs[j], self.cz[j]);
            let sc = NtScaling::of(&s, &z).ok_or(ConeQpFailure::Numerical)?;
            self.scale[j] = sc;
            self.lam_c[j] = sc.apply(&z, false);
        }
        Ok(())
    }

    /// K = P + Gᵀ W⁻² G, Cholesky in place.
    fn factor(&mut self) -> Result<(), ConeQpFailure> {
        let n = self.n;
        self.k.copy_from_slice(&self.p);
        for (i, r) in self.rows.iter().enumerate() {
            let w2inv = 1.0 / (self.lw[i] * self.lw[i]);
            for a in 0..2 {
                for b in 0..2 {
                    self.k[r.idx[a] * n + r.idx[b]] += w2inv * r.val[a] * r.val[b];
                }
            }
        }
        for j in 0..self.ch.len() {
            // K += Gᵀ M G with M = W⁻² (symmetric), G = (g₀, r₁, r₂).
            let sc = self.scale[j];
            let col = |e: [f64; 3]| sc.apply(&sc.apply(&e, true), true);
            let (c0, c1, c2) = (
                col([1.0, 0.0, 0.0]),
                col([0.0, 1.0, 0.0]),
                col([0.0, 0.0, 1.0]),
            );
            let m = [c0, c1, c2]; // m[d][c] = M_cd
            let (k0, v0) = self.c0[j];
            let r1 = &self.cg[2 * n * j..2 * n * j + n];
            let r2 = &self.cg[2 * n * j + n..2 * n * (j + 1)];
            for a in 0..n {
                let g = [if a == k0 { v0 } else { 0.0 }, r1[a], r2[a]];
                if g == [0.0; 3] {
                    continue;
                }
                let u = [
                    m[0][0] * g[0] + m[1][0] * g[1] + m[2][0] * g[2],
                    m[0][1] * g[0] + m[1][1] * g[1] + m[2][1] * g[2],
                    m[0][2] * g[0] + m[1][2] * g[1] + m[2][2] * g[2],
                ];
                let row = &mut self.k[a * n..a * n + a + 1];
                for (b, kb) in row.iter_mut().enumerate() {
                    *kb += r1[b] * u[1] + r2[b] * u[2];
                }
                if k0 <= a && v0 != 0.0 {
                    row[k0] += v0 * u[0];
                }
            }
        }
        if cholesky(&mut self.k, n, n) {
            Ok(())
        } else {
            Err(ConeQpFailure::Numerical)
        }
    }

    /// The Newton step for the residuals and the scaled complementarity
    /// right-hand side d̃s (in `ds_l`, `ds_c`):
    /// (P + GᵀW⁻²G)Δx = −r_x − GᵀW⁻²(r_z + W d̃s), Δz = W⁻²(GΔx + r_z + W d̃s),
    /// Δs = −r_z − GΔx.
    fn newton(&mut self) {
        let n = self.n;
        for i in 0..n {
            self.t[i] = -self.rx[i];
        }
        for (i, r) in self.rows.iter().enumerate() {
            let w = self.lw[i];
            let v = (self.rl[i] + w * self.ds_l[i]) / (w * w);
            self.dlz[i] = v; // partial: W⁻²(r_z + W d̃s)
            self.t[r.idx[0]] -= r.val[0] * v;
            self.t[r.idx[1]] -= r.val[1] * v;
        }
        for j in 0..self.ch.len() {
            let sc = self.scale[j];
            let wd = sc.apply(&self.ds_c[j], false);
            let rr = self.rc[j];
            let v = [rr[0] + wd[0], rr[1] + wd[1], rr[2] + wd[2]];
            let v = sc.apply(&sc.apply(&v, true), true);
            self.dcz[j] = v;
            for i in 0..n {
                self.t[i] -= self.cg[2 * n * j + i] * v[1] + self.cg[2 * n * j + n + i] * v[2];
            }
            let (k, c) = self.c0[j];
            self.t[k] -= c * v[0];
        }
        chol_solve(&self.k, n, n, &mut self.t);
        self.dx.copy_from_slice(&self.t);
        for (i, r) in self.rows.iter().enumerate() {
            let w = self.lw[i];
            let gdx = Self::row_gx(r, &self.dx);
            self.dlz[i] += gdx / (w * w);
            // Δs from G Δx + Δs = −r_z (= W d̃s − W²Δz, but exact in r_z).
            self.dls[i] = -self.rl[i] - gdx;
        }
        for j in 0..self.ch.len() {
            let sc = self.scale[j];
            let gdx = self.cone_gx(j, &self.dx);
            let g = sc.apply(&sc.apply(&gdx, true), true);
            for c in 0..3 {
                self.dcz[j][c] += g[c];
            }
            for c in 0..3 {
                self.dcs[j][c] = -self.rc[j][c] - gdx[c];
            }
        }
    }

    /// Largest α ≤ 1 keeping s + αΔs and z + αΔz in their cones.
    fn max_step(&self) -> f64 {
        let mut alpha = 1.0f64;
        for i in 0..self.rows.len() {
            if self.dls[i] < 0.0 {
                alpha = alpha.min(-self.ls[i] / self.dls[i]);
            }
            if self.dlz[i] < 0.0 {
                alpha = alpha.min(-self.lz[i] / self.dlz[i]);
            }
        }
        for j in 0..self.ch.len() {
            alpha = alpha.min(soc::max_step(&self.cs[j], &self.dcs[j]));
            alpha = alpha.min(soc::max_step(&self.cz[j], &self.dcz[j]));
        }
        alpha
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_onto_a_disc_inside_a_box() {
        // min ½‖x − c‖² s.t. ‖x‖ ≤ 1, −0.8 ≤ x₀ ≤ 0.8: the optimum for
        // c = (2, 2) is (1/√2, 1/√2) (box inactive); for c = (3, 0.1) the box
        // holds x₀ = 0.8 and the disc x₁ = 0.1 (inside) → x = (0.8, 0.1).
        let p = [1.0, 0.0, 0.0, 1.0];
        let mut qp = ConeQp::new(2, &p, 2, 1);
        for (c, want) in [
            ([2.0, 2.0], [0.5f64.sqrt(), 0.5f64.sqrt()]),
            ([3.0, 0.1], [0.8, 0.1]),
            ([0.2, -0.3], [0.2, -0.3]),
        ] {
            qp.begin(&[-c[0], -c[1]], 0.0);
            qp.row([0, 1], [1.0, 0.0], 0.8);
            qp.row([0, 1], [-1.0, 0.0], 0.8);
            qp.cone(1.0, None, [0.0, 0.0], &[1.0, 0.0], &[0.0, 1.0]);
            qp.solve(40).unwrap();
            // An interior point's objective is within the gap of the
            // optimum; its distance along the disc's boundary ~ √gap.
            let f = |x: &[f64]| 0.5 * (x[0] * x[0] + x[1] * x[1]) - c[0] * x[0] - c[1] * x[1];
            assert!(f(&qp.x) - f(&want) < 1e-8, "{c:?}: {:?}", qp.x);
            assert!(qp.x[0].hypot(qp.x[1]) <= 1.0 + 1e-9 && qp.x[0].abs() <= 0.8 + 1e-9);
            for i in 0..2 {
                assert!((qp.x[i] - want[i]).abs() < 1e-4, "{c:?}: {:?}", qp.x);
            }
            assert!(qp.iterations < 20, "{}", qp.iterations);
        }
    }

    #[test]
    fn a_slack_pays_for_a_cone_that_cannot_be_met() {
        // min ½x² + 10σ s.t. ‖(2, 0)‖ ≤ 1 + σ, σ ≥ 0: σ = 1, x = 0; with a
        // cone that x can meet the slack stays 0: ‖(x − 2, 0)‖ ≤ 1 → x = 1.
        let p = [1.0, 0.0, 0.0, 0.0];
        let mut qp = ConeQp::new(2, &p, 1, 1);
        qp.begin(&[0.0], 10.0);
        qp.row([1, 1], [-1.0, 0.0], 0.0);
        qp.cone(1.0, Some(1), [2.0, 0.0], &[0.0, 0.0], &[0.0, 0.0]);
        qp.solve(40).unwrap();
        assert!(
            qp.x[0].abs() < 1e-7 && (qp.x[1] - 1.0).abs() < 1e-7,
            "{:?}",
            qp.x
        );
        qp.begin(&[0.0], 10.0);
        qp.row([1, 1], [-1.0, 0.0], 0.0);
        qp.cone(1.0, Some(1), [-2.0, 0.0], &[1.0, 0.0], &[0.0, 0.0]);
        qp.solve(40).unwrap();
        assert!(
            (qp.x[0] - 1.0).abs() < 1e-6 && qp.x[1].abs() < 1e-8,
            "{:?}",
            qp.x
        );
    }

    #[test]
    fn an_infeasible_problem_is_not_answered() {
        let p = [1.0];
        let mut qp = ConeQp::new(1, &p, 2, 0);
        qp.begin(&[0.0], 0.0);
        qp.row([0, 0], [1.0, 0.0], -1.0); // x ≤ −1
        qp.row([0, 0], [-1.0, 0.0], -1.0); // x ≥ 1
        assert!(qp.solve(40).is_err());
    }
}
