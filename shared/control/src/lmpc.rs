//! Lyapunov-based MPC (3.29): one QP per cycle, answered by the first of
//! four solvers that can (below).
//!
//! Prediction: the tracking-error dynamics of the linearised model (4.1)-(4.2),
//! ė = A e + B ũ + c, ũ = u − u_r, with the affine term c = d̂ − d_r held over
//! the horizon: d̂ = q̂₃ + M_J(q̂)u_r − (A x̂ + B u_r)|_accel is what the ESO says
//! the plant does beyond the linear model (nonlinearity and disturbance), d_r
//! the same for the reference. Exact zero-order-hold discretisation with the
//! prediction step `lmpc.step`, `lmpc.horizon` steps, condensed to the 2N
//! inputs ũ₀..ũ_{N−1}. The reference over the horizon is the second-order
//! Taylor extrapolation of the current RefPoint (q, q̇, q̈; u_r held), because
//! the controller sees one RefPoint per cycle.
//!
//! Problem (3.29): min Σ_{j=1..N} e_jᵀ Q e_j + e_Nᵀ (X/h) e_N + Σ_{j=0..N−1} ũ_jᵀ R ũ_j
//! (X: the CARE solution for Q, R, a terminal cost the thesis does not state)
//! s.t. |u_r + ũ_j| ≤ u_max per axis ((3.29); `input_bound = "u-hard"`
//! widens it to limits.u_hard, the actuator bound every controller meets at
//! the plant: a time-optimal plan already rides limits.u_max, so the (3.29)
//! box leaves the feedback no room above it), the η̄ hard constraint
//! ‖(x1, y1)_j‖ ≤ η̄max / g for j = 1..N as second-order cones (exact on the
//! linear prediction), and the Lyapunov contraction against SMC on the first
//! move: V̇(u) = sᵀ(w + M_J u) ≤ V̇(u_smc) ⇔ sᵀ M_J u₀ ≤ sᵀ M_J u_smc, with s and
//! u_smc of (3.20)-(3.23) (u_smc saturated to the box so the two constraints
//! are jointly feasible when the cones allow). The cones are
//! ‖p_j‖ ≤ r_max + σ with one slack σ ≥ 0 priced by an exact L1 penalty: hard
//! whenever the constraint can be met, and minimising the excess once the
//! state is already beyond the limit (a strictly hard constraint is then
//! infeasible and would leave only the fallback); [`Lmpc::slack_cycles`]
//! counts those cycles. If a solve fails, the saturated u_smc is applied and
//! counted in [`Lmpc::failures`].
//!
//! Deviation from (3.29): its state bound ‖q̂(t)‖ ≤ q_max is kept for the
//! sloshing (the η̄ cones above) but not for the container's velocity
//! (`limits.v_max`). The plan meets v_max (the planner enforces it), the
//! tracking error the feedback adds is millimetres per second, and the
//! horizon (0.1 s) is far shorter than a velocity excursion would take to
//! build at |u| ≤ u_max; 2N more rows in each of the four solvers would buy
//! nothing measurable. Measured (`slosh sim X --controller lmpc --out`):
//! peak |ẋ0|, |ẏ0| of 1.27, 0.95 m/s on table41, 2.21, 1.30 on sec43 and
//! 2.73, 2.48 on sec44, against v_max 3, 3 and 4 m/s.
//!
//! Per cycle only q (linear cost), one row of A and b change: the Hessian is
//! constant. Four solvers, the same answer:
//!
//! * **cone-free** (first, [`crate::boxqp`]): the problem without its η̄
//!   cones (box + Lyapunov row) by a warm-started active-set method on the
//!   constant Hessian; if its optimum satisfies every cone it is the optimum
//!   of (3.29) itself (the cones only remove points, and σ = 0 is then
//!   optimal) and is taken, a few µs per cycle;
//! * **Newton on the binding set** (when a cone would be violated,
//!   [`crate::conenewton`]): the bounds, row and cones that bound last
//!   cycle held as equalities, Newton on the KKT conditions, corrected a
//!   few times by releasing a wrong-signed multiplier or adding a violated
//!   constraint; taken only when its KKT point is the whole problem's (and
//!   σ = 0 optimal). It answers ~93 % of sec44's conic cycles in ~15 µs;
//! * **conic** (when Newton does not answer, [`crate::coneqp`]): a dense
//!   interior-point method on box, row, slack and the cones that bind (those
//!   that bound last cycle and the most violated one; a cone the answer
//!   violates is added and the problem solved again). A cone it leaves out
//!   is inactive at its answer, so that answer is the optimum of (3.29);
//! * **clarabel** (the reference, and the fallback when neither answers):
//!   built once, data overwritten in place (`update_q`/`update_A`/`update_b`;
//!   presolve and zero-dropping disabled). tests/lmpc_solvers.rs checks the
//!   four agree.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{SMatrix, Vector4};
use slosh_model::linear::{a_linear, b_linear};
use slosh_model::{Input, Params, RefPoint, State};

use crate::boxqp::BoxRowQp;
use crate::common::FadeOffset;
use crate::conenewton::{ConeNewton, Data, Hold, MAX_HELD};
use crate::coneqp::ConeQp;
use crate::mj::MjAt;
use crate::smc::Smc;
use crate::{ControlError, Controller, Estimate};

/// LMPC controller.
pub struct Lmpc {
    params: Params,
    n: usize,
    h: f64,
    u_max: [f64; 2],
    r_max: f64,
    eta_constraint: bool,
    smc: Smc,
    /// Condensed cost: f = fe·e0 + fc·c (row-major, 2N×8 and 2N×4).
    fe: Vec<f64>,
    fc: Vec<f64>,
    /// Sloshing position prediction p_j = pe·e0 + pc·c + (Γ_p U), row-major 2N×8, 2N×4.
    pe: Vec<f64>,
    pc: Vec<f64>,
    solver_ipm: DefaultSolver<f64>,
    q: Vec<f64>,
    a_nz: Vec<f64>,
    b: Vec<f64>,
    /// Positions in a_nz of the Lyapunov row entries (columns 0 and 1).
    lyap_idx: [usize; 2],
    fade: FadeOffset,
    failures: u64,
    solves: u64,
    slack_cycles: u64,
    iterations: u64,
    /// The structured solver and its data (box bounds, Lyapunov row).
    fast: BoxRowQp,
    lo: Vec<f64>,
    hi: Vec<f64>,
    g: Vec<f64>,
    /// Sloshing positions' input map p_j = b_p + Γ_p U, row-major 2N × 2N.
    gp: Vec<f64>,
    /// The interior-point solver for cycles whose η̄ cones bind, and which
    /// cones it holds (a cone the cone-free optimum meets is left out until
    /// a solution violates it).
    conic: ConeQp,
    cone_on: Vec<bool>,
    /// The cones the last conic solution touched (the next cycle's first
    /// guess of the binding set), and the cone the fast path violated most.
    cone_bound: Vec<bool>,
    worst_cone: usize,
    /// Newton on the last binding set (tried before the interior point),
    /// the bounds and row it holds, and the cone offsets and index lists
    /// it reads (workspace).
    newton: ConeNewton,
    hold: Vec<Hold>,
    hold_row: bool,
    cone_b: Vec<[f64; 2]>,
    held: Vec<usize>,
    others: Vec<usize>,
    newton_solves: u64,
    /// Which solver answers.
    pub solver: LmpcSolver,
    fast_solves: u64,
    cone_solves: u64,
    /// The last solution: ũ₀..ũ_{N−1}, σ, and the objective.
    last: (Vec<f64>, f64, f64),
    /// The last Newton answer's dual price (0 after any other path).
    last_price: f64,
}

/// The solver of the LMPC's QP.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LmpcSolver {
    /// Active set on the box + Lyapunov row; when a cone binds, the
    /// structured interior-point solver on the binding cones; clarabel when
    /// neither answers (η̄ slack needed, or no convergence).
    Fast,
    /// clarabel for every solve (the reference).
    Clarabel,
}

type M14 = SMatrix<f64, 14, 14>;

/// L1 price of the η̄ slack σ (cost units per metre of sloshing radius): far
/// above any multiplier of the cone constraints, so σ = 0 whenever the hard
/// constraint is feasible (exact penalty) and σ > 0 only once the state is
/// already beyond the limit, where a strictly hard constraint is infeasible.
const SLACK_PENALTY: f64 = 1e7;

/// A cone not held by the conic solver counts as violated above this
/// fraction of r_max.
const CONE_TOL: f64 = 1e-9;

/// A held cone the conic solution is closer to than this fraction of r_max
/// is taken as binding: the next cycle holds it from the start.
const BOUND_MARGIN: f64 = 1e-3;

/// Interior-point iterations before the cycle goes to clarabel.
const CONIC_MAX_ITER: u32 = 30;

/// Newton steps on one binding set, and changes of the set, before the
/// interior point runs.
const NEWTON_MAX_ITER: u32 = 12;
const NEWTON_MAX_CHANGES: u32 = 3;

/// Which bound each variable of `x` sits on, within `rel` of the box's width.
fn set_holds(hold: &mut [Hold], x: &[f64], lo: &[f64], hi: &[f64], rel: f64) {
    for (i, h) in hold.iter_mut().enumerate() {
        let tol = rel * (hi[i] - lo[i]).abs().max(1e-9);
        *h = if x[i] >= hi[i] - tol {
            Hold::Hi
        } else if x[i] <= lo[i] + tol {
            Hold::Lo
        } else {
            Hold::Free
        };
    }
}

/// What the cone-free fast path found.
enum Fast {
    Solved,
    ConesViolated,
    NoAnswer,
}

/// P over (ũ, σ): σ has no quadratic cost.
fn with_slack(p: &[f64], nu: usize) -> Vec<f64> {
    let mut out = vec![0.0; (nu + 1) * (nu + 1)];
    for i in 0..nu {
        out[i * (nu + 1)..i * (nu + 1) + nu].copy_from_slice(&p[i * nu..(i + 1) * nu]);
    }
    out
}

impl Lmpc {
    /// Build from the scenario's LMPC settings, the SMC gains of the Lyapunov
    /// constraint, and the limits.
    pub fn new(
        c: &slosh_scenario::Lmpc,
        smc: &slosh_scenario::Smc,
        limits: &slosh_scenario::Limits,
        params: &Params,
    ) -> Result<Self, ControlError> {
        let n = c.horizon;
        if !(1..=100).contains(&n) {
            return Err(ControlError::config(
                "controller.lmpc.horizon",
                format!("must be in 1..=100 steps, got {n}"),
            ));
        }
        if !c.step.is_finite() || c.step <= 0.0 {
            return Err(ControlError::config(
                "controller.lmpc.step",
                format!("must be finite and > 0, got {}", c.step),
            ));
        }
        if c.q.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Err(ControlError::config(
                "controller.lmpc.q",
                format!("entries must be finite and >= 0, got {:?}", c.q),
            ));
        }
        if c.r.iter().any(|v| !v.is_finite() || *v <= 0.0) {
            return Err(ControlError::config(
                "controller.lmpc.r",
                format!("entries must be finite and > 0, got {:?}", c.r),
            ));
        }
        let u_bound = match c.input_bound {
            slosh_scenario::LmpcInputBound::UMax => limits.u_max,
            slosh_scenario::LmpcInputBound::UHard => [limits.u_hard(); 2],
        };
        if u_bound.iter().any(|b| !b.is_finite() || *b <= 0.0) {
            return Err(ControlError::config(
                "controller.lmpc.input_bound",
                format!("the bound must be finite and > 0, got {u_bound:?}"),
            ));
        }
        let h = c.step;
        // Exact ZOH of ė = A e + B ũ + E c with E = [0; I4].
        let a = a_linear(params);
        let b = b_linear();
        let mut m = M14::zeros();
        m.fixed_view_mut::<8, 8>(0, 0).copy_from(&a);
        m.fixed_view_mut::<8, 2>(0, 8).copy_from(&b);
        for i in 0..4 {
            m[(4 + i, 10 + i)] = 1.0;
        }
        let md = (m * h).exp();
        let ad: SMatrix<f64, 8, 8> = md.fixed_view::<8, 8>(0, 0).into_owned();
        let bd: SMatrix<f64, 8, 2> = md.fixed_view::<8, 2>(0, 8).into_owned();
        let ed: SMatrix<f64, 8, 4> = md.fixed_view::<8, 4>(0, 10).into_owned();
        // Stacked predictions e_j = Φ_j e0 + Σ_{i<j} A^{j−1−i} B ũ_i + Ψ_j c, j = 1..N.
        let nx = 8 * n;
        let nu = 2 * n;
        let mut phi = vec![SMatrix::<f64, 8, 8>::identity(); n + 1];
        let mut psi = vec![SMatrix::<f64, 8, 4>::zeros(); n + 1];
        for j in 1..=n {
            phi[j] = ad * phi[j - 1];
            psi[j] = ad * psi[j - 1] + ed;
        }
        // Γ (nx × nu), dense.
        let mut gam = nalgebra::DMatrix::<f64>::zeros(nx, nu);
        for j in 1..=n {
            for i in 0..j {
                let blk = phi[j - 1 - i] * bd;
                gam.view_mut((8 * (j - 1), 2 * i), (8, 2)).copy_from(&blk);
            }
        }
        // Stage weights Q on e_1..e_N, plus the terminal weight X/h on e_N with X
        // the CARE solution for (Q, R): the discrete sum Σ(eᵀQe + ũᵀRũ) is
        // ≈ (1/h)∫(·)dt, whose cost-to-go is eᵀXe/h. Without it a 0.1 s horizon
        // is far shorter than the tracking dynamics and the feedback is weak.
        let qd = SMatrix::<f64, 8, 8>::from_diagonal(&nalgebra::SVector::<f64, 8>::from(c.q));
        let rd = SMatrix::<f64, 2, 2>::from_diagonal(&nalgebra::Vector2::new(c.r[0], c.r[1]));
        let xterm = crate::lqr::care(&a, &b, &qd, &rd)? / h;
        let mut qbar = nalgebra::DMatrix::<f64>::zeros(nx, nx);
        for j in 0..n {
            for i in 0..8 {
                qbar[(8 * j + i, 8 * j + i)] = c.q[i];
            }
        }
        qbar.view_mut((8 * (n - 1), 8 * (n - 1)), (8, 8))
            .zip_apply(&xterm, |q, x| *q += x);
        let mut phis = nalgebra::DMatrix::<f64>::zeros(nx, 8);
        let mut psis = nalgebra::DMatrix::<f64>::zeros(nx, 4);
        for j in 1..=n {
            phis.view_mut((8 * (j - 1), 0), (8, 8)).copy_from(&phi[j]);
            psis.view_mut((8 * (j - 1), 0), (8, 4)).copy_from(&psi[j]);
        }
        let gq = gam.transpose() * &qbar;
        let mut hess = &gq * &gam;
        for j in 0..n {
            hess[(2 * j, 2 * j)] += c.r[0];
            hess[(2 * j + 1, 2 * j + 1)] += c.r[1];
        }
        // Objective ½UᵀPU + qᵀU with P = 2H, q = 2f.
        let fe_m = &gq * &phis * 2.0;
        let fc_m = &gq * &psis * 2.0;
        let row_major = |mm: &nalgebra::DMatrix<f64>| {
            let mut v = Vec::with_capacity(mm.nrows() * mm.ncols());
            for i in 0..mm.nrows() {
                for j in 0..mm.ncols() {
                    v.push(mm[(i, j)]);
                }
            }
            v
        };
        // Sloshing positions (x1, y1) of each predicted step.
        let mut pe_m = nalgebra::DMatrix::<f64>::zeros(nu, 8);
        let mut pc_m = nalgebra::DMatrix::<f64>::zeros(nu, 4);
        let mut gp = nalgebra::DMatrix::<f64>::zeros(nu, nu);
        for j in 0..n {
            for k in 0..2 {
                pe_m.row_mut(2 * j + k).copy_from(&phis.row(8 * j + k));
                pc_m.row_mut(2 * j + k).copy_from(&psis.row(8 * j + k));
                gp.row_mut(2 * j + k).copy_from(&gam.row(8 * j + k));
            }
        }
        // P, upper triangle in CSC.
        let mut pcol = vec![0usize];
        let mut prow = Vec::new();
        let mut pval = Vec::new();
        for j in 0..nu {
            for i in 0..=j {
                prow.push(i);
                pval.push(2.0 * 0.5 * (hess[(i, j)] + hess[(j, i)]));
            }
            pcol.push(prow.len());
        }
        pcol.push(prow.len()); // slack σ: no quadratic cost
        let p = CscMatrix::new(nu + 1, nu + 1, pcol, prow, pval);
        // A rows: 0 Lyapunov; 1..=4N box (+ũ_j ≤ ub, −ũ_j ≤ lb); 4N+1: σ ≥ 0;
        // then N SOC blocks of 3 rows from SOC0 = 4N + 2: [r_max + σ; p_j].
        let soc0 = 2 + 4 * n;
        let m_rows = soc0 + 3 * n;
        let mut acol = vec![0usize];
        let mut arow = Vec::new();
        let mut aval = Vec::new();
        let mut lyap_idx = [0usize; 2];
        for col in 0..nu {
            let (jstep, axis) = (col / 2, col % 2);
            if jstep == 0 {
                lyap_idx[axis] = arow.len();
                arow.push(0);
                aval.push(1.0);
            }
            // Box rows: upper bound row 1 + 4j + axis, lower bound 1 + 4j + 2 + axis.
            arow.push(1 + 4 * jstep + axis);
            aval.push(1.0);
            arow.push(1 + 4 * jstep + 2 + axis);
            aval.push(-1.0);
            // SOC rows: block j' (step j'+1) row 1+axis: −Γ_p.
            for jp in 0..n {
                let g = gp[(2 * jp + axis, col)];
                if jp >= jstep {
                    arow.push(soc0 + 3 * jp + 1 + axis);
                    aval.push(-g);
                }
            }
            acol.push(arow.len());
        }
        // Slack column: −σ ≤ 0, and s₀ = r_max + σ in every cone.
        arow.push(1 + 4 * n);
        aval.push(-1.0);
        for jp in 0..n {
            arow.push(soc0 + 3 * jp);
            aval.push(-1.0);
        }
        acol.push(arow.len());
        let amat = CscMatrix::new(m_rows, nu + 1, acol, arow, aval.clone());
        let mut cones = vec![SupportedConeT::NonnegativeConeT(2 + 4 * n)];
        for _ in 0..n {
            cones.push(SupportedConeT::SecondOrderConeT(3));
        }
        let r_max = limits.eta_max / params.eta_gain;
        let mut bvec = vec![0.0; m_rows];
        bvec[0] = 1e9;
        for j in 0..n {
            for k in 0..4 {
                bvec[1 + 4 * j + k] = u_bound[k % 2];
            }
            bvec[soc0 + 3 * j] = if c.eta_constraint { r_max } else { 1e9 };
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
        let mut qv = vec![0.0; nu + 1];
        qv[nu] = SLACK_PENALTY;
        let mut p_dense = vec![0.0; nu * nu];
        for i in 0..nu {
            for j in 0..nu {
                p_dense[i * nu + j] = hess[(i, j)] + hess[(j, i)];
            }
        }
        let solver = DefaultSolver::new(&p, &qv, &amat, &bvec, &cones, settings)
            .map_err(|e| ControlError::Numerical(format!("LMPC setup: {e}")))?;
        Ok(Self {
            params: *params,
            n,
            h,
            u_max: u_bound,
            r_max,
            eta_constraint: c.eta_constraint,
            smc: Smc::new(smc, params)?,
            fe: row_major(&fe_m),
            fc: row_major(&fc_m),
            pe: row_major(&pe_m),
            pc: row_major(&pc_m),
            solver_ipm: solver,
            q: qv,
            a_nz: aval,
            b: bvec,
            lyap_idx,
            fade: FadeOffset::default(),
            failures: 0,
            solves: 0,
            slack_cycles: 0,
            iterations: 0,
            fast: BoxRowQp::new(nu, &p_dense),
            conic: ConeQp::new(nu + 1, &with_slack(&p_dense, nu), 2 * nu + 2, n),
            cone_on: vec![false; n],
            cone_bound: vec![false; n],
            worst_cone: 0,
            newton: ConeNewton::new(nu, &p_dense),
            hold: vec![Hold::Free; nu],
            hold_row: false,
            cone_b: vec![[0.0; 2]; n],
            held: Vec::with_capacity(n),
            others: Vec::with_capacity(n),
            newton_solves: 0,
            lo: vec![0.0; nu],
            hi: vec![0.0; nu],
            g: vec![0.0; nu],
            gp: row_major(&gp),
            solver: LmpcSolver::Fast,
            fast_solves: 0,
            cone_solves: 0,
            last: (vec![0.0; nu + 1], 0.0, 0.0),
            last_price: 0.0,
        })
    }

    /// The Lyapunov row of the last solve (g₀, g₁, d) and the fast path's
    /// multiplier of it.
    pub fn lyapunov_row(&self) -> ([f64; 3], f64) {
        ([self.g[0], self.g[1], self.b[0]], self.fast.mu)
    }

    /// Solves answered by the cone-free active-set path.
    pub fn fast_solves(&self) -> u64 {
        self.fast_solves
    }

    /// Of [`Lmpc::cone_solves`], those answered by Newton on the last
    /// cycle's binding set (the rest by the interior-point method).
    pub fn newton_solves(&self) -> u64 {
        self.newton_solves
    }

    /// Solves answered by the structured interior-point solver (binding
    /// cones); the rest of [`Lmpc::solves`] went to clarabel.
    pub fn cone_solves(&self) -> u64 {
        self.cone_solves
    }

    /// The last solve: (ũ₀..ũ_{N−1} then σ, objective ½zᵀPz + qᵀz, largest
    /// constraint violation).
    pub fn last_solution(&self) -> (&[f64], f64, f64) {
        (&self.last.0, self.last.1, self.last.2)
    }

    /// How much the last optimum falls, at most to first order, per unit
    /// of constraint violation (the multipliers of what binds, a cone's per
    /// unit of ‖p‖ − r): what a point infeasible by v can undercut it by is
    /// about v times this. Known for the Newton path, else 0.
    pub fn last_price(&self) -> f64 {
        self.last_price
    }

    /// The fast path: the optimum without the cones, if it meets them.
    fn solve_fast(&mut self) -> Fast {
        let nu = 2 * self.n;
        let ok = self.fast.solve(
            &self.q[..nu],
            &self.lo,
            &self.hi,
            &self.g,
            self.b[0],
            4 * nu as u32 + 8,
        );
        if !ok {
            return Fast::NoAnswer;
        }
        self.cone_on.iter_mut().for_each(|c| *c = false);
        let worst = self.mark_violated_cones(true);
        if self.cone_on.iter().any(|c| *c) {
            return Fast::ConesViolated;
        }
        let obj = self.fast.objective(&self.q[..nu]);
        // The cones were just evaluated; the box and the row complete it.
        let viol = worst.max(self.box_row_violation(&self.fast.x));
        self.last.0[..nu].copy_from_slice(&self.fast.x);
        self.last.0[nu] = 0.0;
        self.last.1 = obj;
        self.last.2 = viol.max(0.0);
        Fast::Solved
    }

    /// Marks the cones the solution (the fast path's, or the conic solver's)
    /// violates; returns the largest excess ‖p_j‖ − r_max.
    fn mark_violated_cones(&mut self, of_fast: bool) -> f64 {
        if !self.eta_constraint {
            return f64::NEG_INFINITY;
        }
        let (n, nu) = (self.n, 2 * self.n);
        let (x, sigma) = if of_fast {
            (&self.fast.x[..], 0.0)
        } else {
            (&self.conic.x[..nu], self.r_max * self.conic.x[nu].max(0.0))
        };
        let mut worst = f64::NEG_INFINITY;
        for j in 0..n {
            let p = self.cone_point(j, x);
            let excess = (p[0] * p[0] + p[1] * p[1]).sqrt() - self.r_max - sigma;
            // The conic solver's answer may touch a cone it holds from
            // inside by its tolerance; one it does not hold must be met.
            if excess > CONE_TOL * self.r_max {
                self.cone_on[j] = true;
            }
            if excess > worst {
                worst = excess;
                self.worst_cone = j;
            }
        }
        worst
    }

    /// The binding cones' problem by the structured interior-point solver:
    /// box, Lyapunov row, σ ≥ 0 and the cones marked (with the slack, as in
    /// clarabel's problem), re-solved with every cone the answer violates
    /// added, until it meets them all.
    fn solve_conic(&mut self) -> bool {
        if self.solve_newton() {
            self.newton_solves += 1;
            return true;
        }
        let ok = self.solve_ipm_conic();
        if ok {
            // The next cycle's guess: what this answer holds (an interior
            // point is near its bounds only to its tolerance).
            set_holds(&mut self.hold, &self.conic.x, &self.lo, &self.hi, 1e-6);
            let x = &self.conic.x;
            let r = self.g[0] * x[0] + self.g[1] * x[1] - self.b[0];
            self.hold_row = r >= -1e-6 * (1.0 + self.b[0].abs());
        }
        ok
    }

    /// Newton on the binding set the last conic cycle found (or, after
    /// cone-free cycles, the fast path's bounds and its most violated
    /// cone); true if its answer is the whole problem's optimum.
    fn solve_newton(&mut self) -> bool {
        let (n, nu) = (self.n, 2 * self.n);
        let soc0 = 2 + 4 * n;
        if !self.cone_bound.iter().any(|c| *c) {
            self.cone_bound[self.worst_cone] = true;
            // The active set puts its variables exactly on their bounds.
            set_holds(&mut self.hold, &self.fast.x, &self.lo, &self.hi, 0.0);
            self.hold_row = self.fast.mu > 0.0;
        }
        self.held.clear();
        self.others.clear();
        for j in 0..n {
            self.cone_b[j] = [self.b[soc0 + 3 * j + 1], self.b[soc0 + 3 * j + 2]];
            if self.cone_bound[j] {
                self.held.push(j);
            } else {
                self.others.push(j);
            }
        }
        if self.held.len() > MAX_HELD {
            return false;
        }
        let data = Data {
            q: &self.q[..nu],
            lo: &self.lo,
            hi: &self.hi,
            g: [self.g[0], self.g[1]],
            d: self.b[0],
            gp: &self.gp,
            b: &self.cone_b,
            r: self.r_max,
        };
        let ok = self.newton.solve_active_set(
            &data,
            &mut self.hold,
            &mut self.hold_row,
            &mut self.held,
            &mut self.others,
            &self.fast.x,
            NEWTON_MAX_ITER,
            NEWTON_MAX_CHANGES,
        );
        self.iterations += self.newton.iterations as u64;
        // σ = 0 is the slack problem's optimum only while the cones'
        // radius sensitivity Σ λ_j r² stays below the slack's price.
        let held_lam: f64 = self.newton.lam[..self.held.len()].iter().sum();
        if !ok || held_lam * self.r_max > SLACK_PENALTY {
            return false;
        }
        // The binding set found is the next cycle's guess.
        self.cone_bound.iter_mut().for_each(|c| *c = false);
        for &j in &self.held {
            self.cone_bound[j] = true;
        }
        let x = &self.newton.x;
        // Every constraint, the cones not held included.
        let viol = self.violation(x, 0.0);
        self.last.0[..nu].copy_from_slice(x);
        self.last.0[nu] = 0.0;
        self.last.1 = self.fast.objective_at(&self.q[..nu], x);
        self.last.2 = viol.max(0.0);
        self.last_price = self.newton.price(&self.hold, self.held.len(), self.r_max);
        true
    }

    /// The predicted sloshing p_j of cone j at the inputs `x`.
    fn cone_point(&self, j: usize, x: &[f64]) -> [f64; 2] {
        let (soc0, nu) = (2 + 4 * self.n, 2 * self.n);
        let mut p = [0.0; 2];
        for (k, pk) in p.iter_mut().enumerate() {
            let row = 2 * j + k;
            let mut acc = self.b[soc0 + 3 * j + 1 + k];
            for (c, xc) in x[..nu].iter().enumerate() {
                acc += self.gp[row * nu + c] * xc;
            }
            *pk = acc;
        }
        p
    }

    /// The largest violation of any constraint at `x` with slack σ (m):
    /// the box, the Lyapunov row and every η̄ cone.
    fn violation(&self, x: &[f64], sigma: f64) -> f64 {
        let mut viol = self.box_row_violation(x);
        if self.eta_constraint {
            for j in 0..self.n {
                let p = self.cone_point(j, x);
                viol = viol.max(p[0].hypot(p[1]) - self.r_max - sigma);
            }
        }
        viol
    }

    /// The largest violation of the box and the Lyapunov row at `x`.
    fn box_row_violation(&self, x: &[f64]) -> f64 {
        let mut viol = self.g[0] * x[0] + self.g[1] * x[1] - self.b[0];
        for ((xi, hi), lo) in x.iter().zip(&self.hi).zip(&self.lo) {
            viol = viol.max(xi - hi).max(lo - xi);
        }
        viol
    }

    fn solve_ipm_conic(&mut self) -> bool {
        let (n, nu) = (self.n, 2 * self.n);
        let soc0 = 2 + 4 * n;
        // First guess: the cones that bound last cycle and the one violated
        // most now (each cone held costs every iteration).
        for j in 0..n {
            self.cone_on[j] = self.cone_bound[j] || j == self.worst_cone;
        }
        for _round in 0..n {
            let qp = &mut self.conic;
            // σ in units of r_max (the cones are solved at radius 1).
            qp.begin(&self.q[..nu], SLACK_PENALTY * self.r_max);
            qp.row([nu, nu], [-1.0, 0.0], 0.0);
            let (g, d) = ([self.g[0], self.g[1]], self.b[0]);
            if g[0] != 0.0 || g[1] != 0.0 {
                qp.row([0, 1], g, d);
            } else if d < 0.0 {
                return false;
            }
            for i in 0..nu {
                qp.row([i, i], [1.0, 0.0], self.hi[i]);
                qp.row([i, i], [-1.0, 0.0], -self.lo[i]);
            }
            for j in 0..n {
                if self.cone_on[j] {
                    let b = [self.b[soc0 + 3 * j + 1], self.b[soc0 + 3 * j + 2]];
                    let r1 = &self.gp[2 * j * nu..(2 * j + 1) * nu];
                    let r2 = &self.gp[(2 * j + 1) * nu..(2 * j + 2) * nu];
                    qp.cone(self.r_max, Some(nu), b, r1, r2);
                }
            }
            let solved = qp.solve(CONIC_MAX_ITER).is_ok();
            self.iterations += self.conic.iterations as u64;
            if !solved {
                return false;
            }
            let before = self.cone_on.iter().filter(|c| **c).count();
            let worst = self.mark_violated_cones(false);
            if self.cone_on.iter().filter(|c| **c).count() == before {
                let mut held = 0;
                for j in 0..n {
                    self.cone_bound[j] = self.cone_on[j] && {
                        held += 1;
                        self.conic.cone_margin(held - 1) < BOUND_MARGIN
                    };
                }
                let x = &self.conic.x;
                // An interior point meets the box and the row only to its
                // tolerance: the largest violation of any constraint.
                let viol = worst.max(self.box_row_violation(x));
                let sigma = self.r_max * x[nu].max(0.0);
                if sigma > 1e-9 * self.r_max {
                    self.slack_cycles += 1;
                }
                self.last.0[..nu].copy_from_slice(&x[..nu]);
                self.last.0[nu] = sigma;
                self.last.1 = self.fast.objective_at(&self.q[..nu], &x[..nu]) + self.q[nu] * sigma;
                self.last.2 = viol.max(0.0);
                return true;
            }
        }
        false
    }

    /// Solves that failed (the saturated SMC law was applied instead).
    pub fn failures(&self) -> u64 {
        self.failures
    }

    /// Cycles in which the η̄ constraint could not be met (slack σ > 0).
    pub fn slack_cycles(&self) -> u64 {
        self.slack_cycles
    }

    /// Interior-point iterations summed over all solves.
    pub fn iterations(&self) -> u64 {
        self.iterations
    }

    /// Solves attempted.
    pub fn solves(&self) -> u64 {
        self.solves
    }

    /// Horizon (steps) and prediction step (s).
    pub fn horizon(&self) -> (usize, f64) {
        (self.n, self.h)
    }

    fn sat(&self, u: Input) -> Input {
        Input::new(
            u.x.clamp(-self.u_max[0], self.u_max[0]),
            u.y.clamp(-self.u_max[1], self.u_max[1]),
        )
    }

    fn law(&mut self, est: &Estimate, r: &RefPoint) -> Input {
        let p = &self.params;
        let w2 = p.omega1 * p.omega1;
        let cz = 2.0 * p.zeta1 * p.omega1;
        // e0 = x̂ − x_r.
        let mut e0 = State::zeros();
        for i in 0..4 {
            e0[i] = est.q1[i] - r.q[i];
            e0[i + 4] = est.q2[i] - r.dq[i];
        }
        let ur = r.u;
        let mj = MjAt::at(p, &est.q1);
        let lin = |q: &slosh_model::Q4, dq: &slosh_model::Q4, u: &Input| {
            Vector4::new(
                -w2 * q[0] - cz * dq[0] - u.x,
                -w2 * q[1] - cz * dq[1] - u.y,
                u.x,
                u.y,
            )
        };
        let dhat = est.q3 + mj.apply(&ur) - lin(&est.q1, &est.q2, &ur);
        let dref = r.ddq - lin(&r.q, &r.dq, &ur);
        let c = dhat - dref;
        if !(e0.iter().all(|v| v.is_finite()) && c.iter().all(|v| v.is_finite())) {
            return self.sat(ur);
        }
        let u_smc_raw = self.smc.law(est, r);
        let u_smc = self.sat(u_smc_raw);
        let s = self.smc.sliding();
        let nu = 2 * self.n;
        for i in 0..nu {
            let mut acc = 0.0;
            for k in 0..8 {
                acc += self.fe[i * 8 + k] * e0[k];
            }
            for k in 0..4 {
                acc += self.fc[i * 4 + k] * c[k];
            }
            self.q[i] = acc;
        }
        // Lyapunov row: sᵀM_J ũ₀ ≤ sᵀM_J (u_smc − u_r), normalised by
        // ‖M_Jᵀs‖ (the same constraint; near the sliding surface its raw
        // coefficients are ~1e-5 and the row's multiplier ~1e3, which costs
        // clarabel 1e-4 of accuracy).
        let smj = mj.matrix().transpose() * s;
        let norm = smj.norm();
        let smj = if norm > 0.0 && norm.is_finite() {
            smj / norm
        } else {
            smj
        };
        self.a_nz[self.lyap_idx[0]] = smj.x;
        self.a_nz[self.lyap_idx[1]] = smj.y;
        self.b[0] = smj.dot(&(u_smc - ur));
        let n = self.n;
        for j in 0..n {
            for k in 0..2 {
                self.b[1 + 4 * j + k] = self.u_max[k] - ur[k];
                self.b[1 + 4 * j + 2 + k] = self.u_max[k] + ur[k];
            }
            // Reference sloshing position at step j+1 (Taylor), plus the free response.
            let tau = (j + 1) as f64 * self.h;
            for k in 0..2 {
                let row = 2 * j + k;
                let mut acc = r.q[k] + r.dq[k] * tau + 0.5 * r.ddq[k] * tau * tau;
                for m in 0..8 {
                    acc += self.pe[row * 8 + m] * e0[m];
                }
                for m in 0..4 {
                    acc += self.pc[row * 4 + m] * c[m];
                }
                self.b[2 + 4 * n + 3 * j + 1 + k] = acc;
            }
            self.b[2 + 4 * n + 3 * j] = if self.eta_constraint { self.r_max } else { 1e9 };
        }
        for j in 0..n {
            for k in 0..2 {
                self.hi[2 * j + k] = self.u_max[k] - ur[k];
                self.lo[2 * j + k] = -(self.u_max[k] + ur[k]);
            }
        }
        self.g[0] = smj.x;
        self.g[1] = smj.y;
        self.solves += 1;
        self.last_price = 0.0;
        if self.solver == LmpcSolver::Fast {
            match self.solve_fast() {
                Fast::Solved => {
                    self.fast_solves += 1;
                    self.iterations += self.fast.iterations as u64;
                    return Input::new(ur.x + self.fast.x[0], ur.y + self.fast.x[1]);
                }
                Fast::ConesViolated if self.solve_conic() => {
                    self.cone_solves += 1;
                    return Input::new(ur.x + self.last.0[0], ur.y + self.last.0[1]);
                }
                _ => {}
            }
        }
        let sv = &mut self.solver_ipm;
        let ok = sv.update_q(&self.q).is_ok()
            && sv.update_A(&self.a_nz).is_ok()
            && sv.update_b(&self.b).is_ok();
        if ok {
            sv.solve();
            self.iterations += sv.solution.iterations as u64;
            if matches!(
                sv.solution.status,
                SolverStatus::Solved | SolverStatus::AlmostSolved
            ) {
                let x = &sv.solution.x;
                let u = Input::new(ur.x + x[0], ur.y + x[1]);
                self.last.0.copy_from_slice(x);
                // The same objective as the fast path's, on this x (σ within
                // clarabel's tolerance of 0 can be −1e-12: times the 1e7
                // penalty that would be a spurious −1e-5).
                let (z, sigma) = (&self.last.0[..nu], self.last.0[nu]);
                self.last.1 =
                    self.fast.objective_at(&self.q[..nu], z) + self.q[nu] * sigma.max(0.0);
                let viol = self.violation(z, sigma.max(0.0));
                self.last.2 = viol.max(0.0);
                if u.iter().all(|v| v.is_finite()) {
                    if sigma > 1e-9 * self.r_max {
                        self.slack_cycles += 1;
                    }
                    return u;
                }
            }
        }
        self.failures += 1;
        u_smc
    }
}

impl Controller for Lmpc {
    fn step(&mut self, est: &Estimate, r: &RefPoint, dt: f64) -> Input {
        let u = self.law(est, r);
        self.fade.apply(u, dt)
    }
    fn init_bumpless(&mut self, offset: Input) {
        self.fade.start(offset);
    }
    fn name(&self) -> &'static str {
        "lmpc"
    }
    fn solver_stats(&self) -> Option<crate::SolverStats> {
        Some(crate::SolverStats {
            solves: self.solves,
            failures: self.failures,
            slack_cycles: self.slack_cycles,
            conic_solves: self.cone_solves,
            clarabel_solves: self.solves - self.fast_solves - self.cone_solves,
        })
    }
}
