//! One SOCP at fixed T: the exact discretisation, the limits at the nodes
//! and the interior points, the keep-out half-planes, and clarabel.

use super::*;

#[derive(Default)]
pub(super) struct Block {
    rows: usize,
    i: Vec<usize>,
    j: Vec<usize>,
    v: Vec<f64>,
    b: Vec<f64>,
}

impl Block {
    /// Row: Σ c x (scaled by `w`) with right-hand side b·w.
    fn row(&mut self, e: &Lin, b: f64, w: f64) {
        for &(j, c) in e {
            if c != 0.0 {
                self.i.push(self.rows);
                self.j.push(j);
                self.v.push(c * w);
            }
        }
        self.b.push(b * w);
        self.rows += 1;
    }
}

impl Solver<'_> {
    pub(super) fn build_and_solve(
        &mut self,
        t_f: f64,
        pts: &Points,
        planes: &[Vec<HalfPlane>],
    ) -> Result<NodeSol, PlanError> {
        let t_build = std::time::Instant::now();
        let n = self.n;
        let h = t_f / n as f64;
        let nv = self.nvar();
        let tv = self.tv();
        let m = self.p.model;
        let mut eq = Block::default();
        // Exact ZOH of the 4-integrator chain: z⁽ʲ⁾(k+1) = Σ_{i≥j} h^{i−j}/(i−j)! z⁽ⁱ⁾(k).
        for k in 0..n {
            for a in 0..self.na {
                for j in 0..4 {
                    let mut e = self.zexpr(k, a, h, j);
                    for x in e.iter_mut() {
                        x.1 = -x.1;
                    }
                    e.push((self.xi(k + 1, a, j), self.sc[j]));
                    eq.row(&e, 0.0, 1.0 / self.sc[j]);
                }
            }
        }
        let mut ineq = Block::default();
        let [z_start, z_goal] = self.ends();
        let snap0 = self.p.initial.as_ref().map(|i| self.first_snap(i));
        for a in 0..self.na {
            for (k, z) in [(0, z_start[a]), (n, z_goal[a])] {
                for (j, &zj) in z.iter().enumerate() {
                    eq.row(&vec![(self.xi(k, a, j), self.sc[j])], zj, 1.0 / self.sc[j]);
                }
            }
            match &snap0 {
                Some(snap) => {
                    let [lo, hi] = snap[a];
                    let e = vec![(self.sv(0, a), self.sc[4])];
                    if hi - lo <= 1e-12 * self.sc[4] {
                        eq.row(&e, 0.5 * (lo + hi), 1.0 / self.sc[4]);
                    } else {
                        ineq.row(&e, hi, 1.0 / self.sc[4]);
                        ineq.row(&vec![(self.sv(0, a), -self.sc[4])], -lo, 1.0 / self.sc[4]);
                    }
                }
                None if self.p.options.rest_input => {
                    eq.row(&vec![(self.sv(0, a), 1.0)], 0.0, 1.0);
                }
                None => {}
            }
            if self.p.options.rest_input {
                eq.row(&vec![(self.sv(n - 1, a), 1.0)], 0.0, 1.0);
            }
        }
        let min_time = self.mode == Mode::MinTime;
        // Hard limits (fixed T) keep the same relative margin the T search keeps on ρ.
        let hard = 1.0 - self.p.options.rho_margin;
        let bound = |blk: &mut Block, e: Lin, lim: f64| {
            // |e| ≤ lim (· t in min-time mode).
            for sgn in [1.0, -1.0] {
                let mut r: Lin = e.iter().map(|&(j, c)| (j, sgn * c)).collect();
                let rhs = if min_time {
                    r.push((tv, -lim));
                    0.0
                } else {
                    lim * hard
                };
                blk.row(&r, rhs, 1.0 / lim);
            }
        };
        let (u_lim, v_lim) = (self.u_lim, self.v_lim);
        for k in 0..n {
            for a in 0..self.na {
                for tau in [0.0, h] {
                    bound(&mut ineq, self.combo(k, a, tau, 2), u_lim[a]);
                }
                if k > 0 {
                    bound(&mut ineq, self.combo(k, a, 0.0, 1), v_lim[a]);
                }
            }
        }
        for &(k, f) in &pts.u {
            for a in 0..self.na {
                bound(&mut ineq, self.combo(k, a, f * h, 2), u_lim[a]);
            }
        }
        for &(k, f) in &pts.vel {
            for a in 0..self.na {
                bound(&mut ineq, self.combo(k, a, f * h, 1), v_lim[a]);
            }
        }
        // Keep-out: both ends of chord k in its half-plane, tightened for the bulge.
        let umax = self.p.u_max[0].hypot(self.p.u_max[1]);
        let bulge = umax * h * h / 8.0;
        for (k, hs) in planes.iter().enumerate() {
            for hp in hs {
                for node in [k, k + 1] {
                    let mut e = Lin::new();
                    let mut off = 0.0;
                    for i in 0..2 {
                        let (q, q0) = self.position(node, i);
                        e.extend(q.into_iter().map(|(j, c)| (j, -hp.n[i] * c)));
                        off += hp.n[i] * q0;
                    }
                    ineq.row(&e, off - (hp.d + bulge), 1.0 / self.sc[0]);
                }
            }
        }
        // Workspace: every node inside, by the bulge (a box is convex, so
        // each chord is, and the curve departs from it by at most that).
        if let Some([x0, x1, y0, y1]) = self.p.workspace {
            let lim = [[x0, x1], [y0, y1]];
            for k in 1..n {
                for (i, [lo, hi]) in lim.into_iter().enumerate() {
                    let (e, q0) = self.position(k, i);
                    if e.iter().all(|&(_, c)| c == 0.0) {
                        continue; // a line along the other axis
                    }
                    let neg: Lin = e.iter().map(|&(j, c)| (j, -c)).collect();
                    ineq.row(&e, hi - q0 - bulge, 1.0 / self.sc[0]);
                    ineq.row(&neg, -(lo - q0 + bulge), 1.0 / self.sc[0]);
                }
            }
        }
        // η̄: (V ω² t, z̈_x, z̈_y) ∈ SOC, scaled by 1/S2; on a line the two
        // rows |σ̈| ≤ V ω² t.
        let mut soc = Block::default();
        let w2 = m.omega1 * m.omega1;
        let ws = 1.0 / self.sc[2];
        let mut n_soc = 0;
        let line = self.na == 1;
        let mut eta_at = |soc: &mut Block, ineq: &mut Block, k: usize, tau: f64| {
            if line {
                for sgn in [1.0, -1.0] {
                    let mut e: Lin = self
                        .zexpr(k, 0, tau, 2)
                        .into_iter()
                        .map(|(j, c)| (j, sgn * c))
                        .collect();
                    e.push((tv, -self.vb * w2));
                    ineq.row(&e, 0.0, ws);
                }
                return;
            }
            soc.row(&vec![(tv, -self.vb * w2)], 0.0, ws);
            for a in 0..2 {
                let e: Lin = self
                    .zexpr(k, a, tau, 2)
                    .into_iter()
                    .map(|(j, c)| (j, -c))
                    .collect();
                soc.row(&e, 0.0, ws);
            }
            n_soc += 1;
        };
        for k in 1..n {
            eta_at(&mut soc, &mut ineq, k, 0.0);
        }
        for &(k, f) in &pts.eta {
            eta_at(&mut soc, &mut ineq, k, f * h);
        }
        // Assemble [eq; ineq; soc].
        let (ne, ni) = (eq.rows, ineq.rows);
        let mut ai = eq.i;
        let mut aj = eq.j;
        let mut av = eq.v;
        let mut b = eq.b;
        ai.extend(ineq.i.iter().map(|r| r + ne));
        aj.extend(ineq.j);
        av.extend(ineq.v);
        b.extend(ineq.b);
        ai.extend(soc.i.iter().map(|r| r + ne + ni));
        aj.extend(soc.j);
        av.extend(soc.v);
        b.extend(soc.b);
        let mrows = b.len();
        let amat = CscMatrix::new_from_triplets(mrows, nv, ai, aj, av);
        let pmat = CscMatrix::<f64>::zeros((nv, nv));
        let mut q = vec![0.0; nv];
        q[tv] = 1.0;
        let mut cones = vec![
            SupportedConeT::ZeroConeT(ne),
            SupportedConeT::NonnegativeConeT(ni),
        ];
        cones.extend(std::iter::repeat_n(
            SupportedConeT::SecondOrderConeT(3),
            n_soc,
        ));
        // Iterative refinement off by default: half of clarabel's time here
        // went to the refinement's extra solves and products, and T* moves
        // by < 1e-6 s without it (table41: 6.0140234 s either way).
        let settings = DefaultSettings {
            verbose: false,
            max_iter: 200,
            iterative_refinement_enable: self.p.options.refine,
            ..DefaultSettings::default()
        };
        let built = t_build.elapsed().as_secs_f64() * 1e3;
        let t_solve = std::time::Instant::now();
        let mut solver = DefaultSolver::new(&pmat, &q, &amat, &b, &cones, settings)
            .map_err(|e| PlanError::Solver(format!("clarabel setup: {e:?}")))?;
        solver.solve();
        self.solves += 1;
        self.build_ms += built;
        self.socp_ms += t_solve.elapsed().as_secs_f64() * 1e3;
        {
            tracing::debug!(
                "socp T = {t_f:.7}: {:?} t = {:.9} in {} iterations, {:.1} ms ({} rows, {} vars)",
                solver.solution.status,
                solver.solution.x[tv],
                solver.solution.iterations,
                solver.solution.solve_time * 1e3,
                mrows,
                nv
            );
        }
        let st = solver.solution.status;
        match st {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                return Err(PlanError::LimitsContradictory(format!(
                    "no trajectory meets the acceleration/velocity limits{} in T = {t_f:.4} s",
                    if planes.is_empty() {
                        ""
                    } else {
                        " and keep-out constraints"
                    }
                )))
            }
            other => {
                return Err(PlanError::Solver(format!(
                    "clarabel status {other:?} at T = {t_f:.4} s"
                )))
            }
        }
        Ok(self.node_sol(&solver.solution.x, h))
    }

    /// A solution vector in physical x and y.
    pub(super) fn node_sol(&self, x: &[f64], h: f64) -> NodeSol {
        let n = self.n;
        // Decision axis a's z⁽ʲ⁾ into physical axis i.
        let phys = |v: [f64; 2], i: usize, j: usize| match self.p.model.line {
            None => v[i],
            Some(d) => (if j == 0 { self.p.start[i] } else { 0.0 }) + d[i] * v[0],
        };
        let get = |idx: &dyn Fn(usize) -> usize, j: usize| {
            let mut v = [0.0; 2];
            for (a, va) in v.iter_mut().enumerate().take(self.na) {
                *va = x[idx(a)] * self.sc[j];
            }
            v
        };
        let xi = (0..=n)
            .map(|k| {
                let mut v = [[0.0; 4]; 2];
                for j in 0..4 {
                    let z = get(&|a| self.xi(k, a, j), j);
                    for (i, vi) in v.iter_mut().enumerate() {
                        vi[j] = phys(z, i, j);
                    }
                }
                v
            })
            .collect();
        let s = (0..n)
            .map(|k| {
                let z = get(&|a| self.sv(k, a), 4);
                [phys(z, 0, 4), phys(z, 1, 4)]
            })
            .collect();
        NodeSol {
            xi,
            s,
            t: x[self.tv()],
            h,
        }
    }
}
