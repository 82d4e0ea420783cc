//! The LMPC problem (3.29): the condensed prediction, built once, and the
//! data each cycle sets, in named pieces every solver reads (the cost, the
//! box, the Lyapunov row, the η̄ cones' offsets).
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
//! infeasible and would leave only the fallback).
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
//! Per cycle only the linear cost, the Lyapunov row, the box and the cones'
//! offsets change: the Hessian and the cones' input map are constant.

use nalgebra::{SMatrix, Vector4};
use slosh_model::linear::{a_linear, b_linear};
use slosh_model::{Input, Params, RefPoint, State};

use crate::mj::MjAt;
use crate::smc::Smc;
use crate::soc;
use crate::{ControlError, Estimate};

/// L1 price of the η̄ slack σ (cost units per metre of sloshing radius): far
/// above any multiplier of the cone constraints, so σ = 0 whenever the hard
/// constraint is feasible (exact penalty) and σ > 0 only once the state is
/// already beyond the limit, where a strictly hard constraint is infeasible.
pub(super) const SLACK_PENALTY: f64 = 1e7;

type M14 = SMatrix<f64, 14, 14>;

/// The problem over z = (ũ₀..ũ_{N−1}, σ): min ½ũᵀPũ + qᵀz s.t.
/// lo ≤ ũ ≤ hi, gᵀũ ≤ d, ‖b_j + G_j ũ‖ ≤ r_max + σ (j < N), σ ≥ 0.
pub(super) struct Problem {
    params: Params,
    /// The SMC of the Lyapunov row (and of the fallback).
    smc: Smc,
    /// Horizon (steps) and prediction step (s).
    pub n: usize,
    pub h: f64,
    /// The box |u_r + ũ_j| ≤ u_max per axis.
    pub u_max: [f64; 2],
    /// The cones' radius η̄max / g (m), and whether they are imposed.
    pub r_max: f64,
    pub eta_constraint: bool,
    /// Condensed cost: f = fe·e0 + fc·c (row-major, 2N×8 and 2N×4).
    fe: Vec<f64>,
    fc: Vec<f64>,
    /// Sloshing position prediction p_j = pe·e0 + pc·c + (Γ_p U), row-major 2N×8, 2N×4.
    pe: Vec<f64>,
    pc: Vec<f64>,
    /// P = 2H, row-major 2N × 2N (constant).
    pub p: Vec<f64>,
    /// The cones' input map Γ_p (G_j: [`soc::map_rows`]), row-major 2N × 2N.
    pub gp: Vec<f64>,
    /// This cycle's linear cost over z (σ's entry is the slack's price).
    pub q: Vec<f64>,
    /// This cycle's box on ũ.
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    /// This cycle's Lyapunov row gᵀũ ≤ d (g nonzero on ũ₀ only; 2N long,
    /// as the box solver takes it).
    pub g: Vec<f64>,
    pub d: f64,
    /// This cycle's cone offsets b_j: the predicted sloshing at ũ = 0.
    pub cone_b: Vec<[f64; 2]>,
}

impl Problem {
    /// The prediction for the scenario's LMPC settings, the SMC gains of
    /// the Lyapunov row, and the limits.
    pub(super) fn new(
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
        let mut p_dense = vec![0.0; nu * nu];
        for i in 0..nu {
            for j in 0..nu {
                p_dense[i * nu + j] = hess[(i, j)] + hess[(j, i)];
            }
        }
        let mut q = vec![0.0; nu + 1];
        q[nu] = SLACK_PENALTY;
        Ok(Self {
            params: *params,
            smc: Smc::new(smc, params)?,
            n,
            h,
            u_max: u_bound,
            r_max: limits.eta_max / params.eta_gain,
            eta_constraint: c.eta_constraint,
            fe: row_major(&fe_m),
            fc: row_major(&fc_m),
            pe: row_major(&pe_m),
            pc: row_major(&pc_m),
            p: p_dense,
            gp: row_major(&gp),
            q,
            lo: vec![0.0; nu],
            hi: vec![0.0; nu],
            g: vec![0.0; nu],
            d: 0.0,
            cone_b: vec![[0.0; 2]; n],
        })
    }

    /// The cones' first entry in clarabel's form: r_max, or out of reach
    /// when the η̄ constraint is off.
    pub(super) fn cone_radius(&self) -> f64 {
        if self.eta_constraint {
            self.r_max
        } else {
            1e9
        }
    }

    /// The box on u itself.
    pub(super) fn sat(&self, u: Input) -> Input {
        Input::new(
            u.x.clamp(-self.u_max[0], self.u_max[0]),
            u.y.clamp(-self.u_max[1], self.u_max[1]),
        )
    }

    /// Set this cycle's problem from the estimate and the reference point;
    /// returns the saturated SMC command (the Lyapunov row's reference),
    /// or None if the tracking error or the drift is not finite (nothing set).
    pub(super) fn set_cycle(&mut self, est: &Estimate, r: &RefPoint) -> Option<Input> {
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
            return None;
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
        self.g[0] = smj.x;
        self.g[1] = smj.y;
        self.d = smj.dot(&(u_smc - ur));
        for j in 0..self.n {
            for k in 0..2 {
                self.hi[2 * j + k] = self.u_max[k] - ur[k];
                self.lo[2 * j + k] = -(self.u_max[k] + ur[k]);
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
                self.cone_b[j][k] = acc;
            }
        }
        Some(u_smc)
    }

    /// The predicted sloshing p_j of cone j at the inputs `x`, summed on
    /// from b_j (`conenewton` adds b_j to the finished sum: the last bits
    /// differ, and the cascade's thresholds read these).
    pub(super) fn cone_point(&self, j: usize, x: &[f64]) -> [f64; 2] {
        let nu = 2 * self.n;
        let (r1, r2) = soc::map_rows(&self.gp, nu, j);
        let mut p = self.cone_b[j];
        for (pk, g) in p.iter_mut().zip([r1, r2]) {
            for (gc, xc) in g.iter().zip(&x[..nu]) {
                *pk += gc * xc;
            }
        }
        p
    }

    /// The largest violation of any constraint at `x` with slack σ (m):
    /// the box, the Lyapunov row and every η̄ cone.
    pub(super) fn violation(&self, x: &[f64], sigma: f64) -> f64 {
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
    pub(super) fn box_row_violation(&self, x: &[f64]) -> f64 {
        let mut viol = self.g[0] * x[0] + self.g[1] * x[1] - self.d;
        for ((xi, hi), lo) in x.iter().zip(&self.hi).zip(&self.lo) {
            viol = viol.max(xi - hi).max(lo - xi);
        }
        viol
    }
}
