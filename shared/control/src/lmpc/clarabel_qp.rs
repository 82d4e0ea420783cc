//! The LMPC problem in clarabel's standard conic form (the reference, and
//! the fallback of the structured solvers): min ½zᵀPz + qᵀz s.t. Az + s = b,
//! s in the nonnegative orthant × N second-order cones. Built once;
//! per cycle the cost, the Lyapunov row's two entries of A and b are
//! overwritten from the problem's named pieces (presolve and zero-dropping
//! are off so that A's pattern stays fixed).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use super::problem::Problem;
use crate::ControlError;

/// Where each constraint sits among clarabel's rows, for A and for b alike.
#[derive(Debug, Clone, Copy)]
struct Rows {
    /// Horizon (steps).
    n: usize,
}

impl Rows {
    /// The Lyapunov row gᵀũ ≤ d.
    const LYAPUNOV: usize = 0;

    /// ũ_i ≤ hi_i (i = 2j + axis).
    fn upper(self, i: usize) -> usize {
        1 + 4 * (i / 2) + i % 2
    }

    /// −ũ_i ≤ −lo_i.
    fn lower(self, i: usize) -> usize {
        1 + 4 * (i / 2) + 2 + i % 2
    }

    /// −σ ≤ 0.
    fn slack(self) -> usize {
        1 + 4 * self.n
    }

    /// The nonnegative rows: the Lyapunov row, the box and σ ≥ 0.
    fn nonneg(self) -> usize {
        2 + 4 * self.n
    }

    /// Cone j's first row (r_max + σ); p_j's two follow.
    fn cone(self, j: usize) -> usize {
        self.nonneg() + 3 * j
    }

    fn len(self) -> usize {
        self.cone(self.n)
    }
}

/// clarabel with its data, reused every cycle.
pub(super) struct ClarabelQp {
    solver: DefaultSolver<f64>,
    rows: Rows,
    a_nz: Vec<f64>,
    b: Vec<f64>,
    /// Positions in a_nz of the Lyapunov row entries (columns 0 and 1).
    lyap_idx: [usize; 2],
    /// Iterations of the last solve.
    pub iterations: u32,
}

impl ClarabelQp {
    pub(super) fn new(pb: &Problem) -> Result<Self, ControlError> {
        let (n, nu) = (pb.n, 2 * pb.n);
        let rows = Rows { n };
        // P, upper triangle in CSC.
        let mut pcol = vec![0usize];
        let mut prow = Vec::new();
        let mut pval = Vec::new();
        for j in 0..nu {
            for i in 0..=j {
                prow.push(i);
                pval.push(pb.p[i * nu + j]);
            }
            pcol.push(prow.len());
        }
        pcol.push(prow.len()); // slack σ: no quadratic cost
        let p = CscMatrix::new(nu + 1, nu + 1, pcol, prow, pval);
        let mut acol = vec![0usize];
        let mut arow = Vec::new();
        let mut aval = Vec::new();
        let mut lyap_idx = [0usize; 2];
        for col in 0..nu {
            let (jstep, axis) = (col / 2, col % 2);
            if jstep == 0 {
                lyap_idx[axis] = arow.len();
                arow.push(Rows::LYAPUNOV);
                aval.push(1.0);
            }
            arow.push(rows.upper(col));
            aval.push(1.0);
            arow.push(rows.lower(col));
            aval.push(-1.0);
            // Cone j' (step j'+1), p's row 1+axis: −Γ_p.
            for jp in 0..n {
                let g = pb.gp[(2 * jp + axis) * nu + col];
                if jp >= jstep {
                    arow.push(rows.cone(jp) + 1 + axis);
                    aval.push(-g);
                }
            }
            acol.push(arow.len());
        }
        // Slack column: −σ ≤ 0, and s₀ = r_max + σ in every cone.
        arow.push(rows.slack());
        aval.push(-1.0);
        for jp in 0..n {
            arow.push(rows.cone(jp));
            aval.push(-1.0);
        }
        acol.push(arow.len());
        let amat = CscMatrix::new(rows.len(), nu + 1, acol, arow, aval.clone());
        let mut cones = vec![SupportedConeT::NonnegativeConeT(rows.nonneg())];
        for _ in 0..n {
            cones.push(SupportedConeT::SecondOrderConeT(3));
        }
        // A start for b (each cycle sets all of it): the row out of reach,
        // the box at ũ = ±u_max.
        let mut b = vec![0.0; rows.len()];
        b[Rows::LYAPUNOV] = 1e9;
        for i in 0..nu {
            b[rows.upper(i)] = pb.u_max[i % 2];
            b[rows.lower(i)] = pb.u_max[i % 2];
        }
        for j in 0..n {
            b[rows.cone(j)] = pb.cone_radius();
        }
        let settings: DefaultSettings<f64> = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .max_iter(60)
            .tol_gap_abs(1e-7)
            .tol_gap_rel(1e-7)
            .tol_feas(1e-7)
            .build()
            .map_err(|e| ControlError::Numerical(format!("LMPC settings: {e}")))?;
        let solver = DefaultSolver::new(&p, &pb.q, &amat, &b, &cones, settings)
            .map_err(|e| ControlError::Numerical(format!("LMPC setup: {e}")))?;
        Ok(Self {
            solver,
            rows,
            a_nz: aval,
            b,
            lyap_idx,
            iterations: 0,
        })
    }

    /// Solve this cycle's problem; true if clarabel says solved (or almost),
    /// then [`ClarabelQp::x`] is its answer z = (ũ, σ).
    pub(super) fn solve(&mut self, pb: &Problem) -> bool {
        let rows = self.rows;
        self.a_nz[self.lyap_idx[0]] = pb.g[0];
        self.a_nz[self.lyap_idx[1]] = pb.g[1];
        self.b[Rows::LYAPUNOV] = pb.d;
        for i in 0..2 * pb.n {
            self.b[rows.upper(i)] = pb.hi[i];
            self.b[rows.lower(i)] = -pb.lo[i];
        }
        for (j, bj) in pb.cone_b.iter().enumerate() {
            let r = rows.cone(j);
            self.b[r] = pb.cone_radius();
            self.b[r + 1..r + 3].copy_from_slice(bj);
        }
        self.iterations = 0;
        let sv = &mut self.solver;
        let ok = sv.update_q(&pb.q).is_ok()
            && sv.update_A(&self.a_nz).is_ok()
            && sv.update_b(&self.b).is_ok();
        if !ok {
            return false;
        }
        sv.solve();
        self.iterations = sv.solution.iterations;
        matches!(
            sv.solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        )
    }

    /// The last solution z = (ũ, σ).
    pub(super) fn x(&self) -> &[f64] {
        &self.solver.solution.x
    }
}
