//! CBF safety filter (3.55)-(3.70) on the ESO estimate.
//!
//! h(x) = η̄max² − g²(x1² + y1²) − c_ε(ẋ1² + ẏ1²) (3.55), g = ξ11² h m1/(m_F R).
//! With p = (x1, y1), v = ṗ and p̈ = q₃,s + (M_J u)_s = q₃,s − M_b⁻¹u:
//! L_f h = −2g² p·v − 2c_ε v·q̂₃,s,  L_g h = 2c_ε vᵀ M_b⁻¹,
//! and the ZCBF condition L_f h + L_g h u + α h − m ≥ 0 with γ(h) = α h and
//! margin m = α κ η̄max² ([`H_BACKOFF`]), plus the ESO-robust margin below.
//!
//! * Closed form (3.68)-(3.70): if I = L_f h + L_g h u_nom < J = m − αh,
//!   u = u_nom + (J − I)/‖L_g h‖² L_g hᵀ; the result then passes the actuator
//!   bound ±u_hard (clamp). If the clamp breaks the condition, the exact
//!   minimiser of (3.67) with the box replaces it ([`project_box_halfplane`],
//!   two variables, no solver, no allocation).
//! * QP (3.67): min ‖v − u_nom‖² s.t. the same constraint and |v_i| ≤ u_hard,
//!   with clarabel; the solver is built once and its data overwritten each
//!   cycle. If the QP is infeasible (the bound cannot meet the constraint),
//!   the clamped closed form is used.
//!
//! Sampled data: the loop holds u for a period dt, and L_g h ∝ ẋ₁, ẏ₁
//! vanishes at every turning point of the sloshing, so enforcing the
//! instantaneous condition at the samples only lets the correction gain
//! (J − I)/‖L_g h‖ grow without bound and the command chatter. With a period
//! set, L_f h and L_g h are therefore taken over one period: h⁺(u) is h at the
//! state predicted one period ahead under u (exact for constant q̂₃), and
//! L_f h + L_g h u := (h⁺(u) − h)/dt linearised at u_nom. Both tend to the
//! Lie derivatives above as dt → 0, and (3.68)-(3.70) apply unchanged.
//!
//! Robust margin: (3.59) as printed is not dimensionally consistent (it adds
//! ¼ in m⁴/s to terms in m²·m/s, which alone would make every state unsafe),
//! so the option keeps its first term, the estimation error times ‖∂h/∂x‖,
//! with the error bounds of (3.18): m = ‖∂h/∂p‖ ē₂ + ‖∂h/∂v‖ ē₃ with the
//! steady LESO errors ē₂ = σ₁δ²ρ/σ₃, ē₃ = σ₂δρ/σ₃ of a disturbance changing
//! at rate ρ, and ρ the decaying peak of the observed |Δq̂₃,s|/Δt.
//!
//! Refusal: a nominal command with a non-finite component or a component
//! beyond ±u_hard is not used: the output is the filtered fallback law.

use std::fmt;
use std::str::FromStr;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use slosh_model::{Input, Params};

use crate::mj::MjAt;
use crate::{ControlError, Estimate};

/// Which solution of (3.67) the filter computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CbfForm {
    /// The explicit solution (3.68)-(3.70) (one constraint, no input bounds).
    ClosedForm,
    /// The QP (3.67) with clarabel, with the actuator bounds as constraints.
    Qp,
}

impl CbfForm {
    /// Name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            CbfForm::ClosedForm => "closed-form",
            CbfForm::Qp => "qp",
        }
    }
}

impl fmt::Display for CbfForm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for CbfForm {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "closed-form" | "closed" => Ok(CbfForm::ClosedForm),
            "qp" => Ok(CbfForm::Qp),
            other => Err(format!(
                "unknown CBF form '{other}', expected closed-form or qp"
            )),
        }
    }
}

/// The safety filter a command line asks for: `closed-form`, `qp` or
/// `none` (no filter: valid commands pass unmodified).
pub fn parse_filter(s: &str) -> Result<Option<CbfForm>, String> {
    if s.eq_ignore_ascii_case("none") {
        Ok(None)
    } else {
        s.parse::<CbfForm>()
            .map(Some)
            .map_err(|e| format!("{e} (or none)"))
    }
}

/// The command-line name of a filter choice: the form's, or "none"
/// (the inverse of [`parse_filter`]).
pub fn filter_name(f: Option<CbfForm>) -> &'static str {
    f.map_or("none", CbfForm::name)
}

/// Why a nominal command was refused.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Refusal {
    /// NaN or infinite component.
    NonFinite,
    /// A component beyond the actuator bound `limits.u_hard()`.
    OutOfBounds {
        /// Largest |u_i| of the command (m/s²).
        magnitude: f64,
        /// The bound (m/s²).
        bound: f64,
    },
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Refusal::NonFinite => f.write_str("non-finite command"),
            Refusal::OutOfBounds { magnitude, bound } => {
                write!(
                    f,
                    "command {magnitude:.3} m/s² beyond the bound {bound:.3} m/s²"
                )
            }
        }
    }
}

/// What the filter decided this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CbfOutput {
    /// The command to apply.
    pub u: Input,
    /// The output differs from the nominal command (filtered, or refused).
    pub modified: bool,
    /// h(x̂) of (3.55) at the estimate.
    pub h: f64,
    /// The nominal was refused; `u` is the filtered fallback law.
    pub refused: Option<Refusal>,
}

/// Lie derivatives of h at one estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CbfTerms {
    /// h(x̂).
    pub h: f64,
    /// L_f h.
    pub lf: f64,
    /// L_g h (row).
    pub lg: Vector2<f64>,
    /// Margin m subtracted from the condition.
    pub margin: f64,
}

impl CbfTerms {
    /// Left side of the condition for a command u: L_f h + L_g h u + αh − m.
    pub fn condition(&self, u: &Input, alpha: f64) -> f64 {
        self.lf + self.lg.dot(u) + alpha * self.h - self.margin
    }
}

/// ESO constants for the robust margin.
#[derive(Debug, Clone, Copy)]
struct Robust {
    /// ē₂ per unit ρ and ē₃ per unit ρ.
    e2_per_rho: f64,
    e3_per_rho: f64,
    rho: f64,
    last_q3: Option<Vector2<f64>>,
}

/// Back-off κ: the filter keeps h ≥ κ η̄max² (η̄ ≤ √(1 − κ) η̄max ≈ 0.99 η̄max)
/// against the linearisation and estimation errors of one period.
pub const H_BACKOFF: f64 = 0.02;

/// Decay time of the observed disturbance-rate peak (s).
const RHO_TAU: f64 = 0.5;

/// Fallback braking law gains: container velocity damping (1/s) and added
/// sloshing damping ratio.
const FALLBACK_KV: f64 = 1.0;
const FALLBACK_ZETA: f64 = 0.3;

/// The safety filter.
pub struct CbfFilter {
    form: CbfForm,
    params: Params,
    eta_max: f64,
    c_eps: f64,
    alpha: f64,
    u_hard: f64,
    a_safe: [f64; 2],
    robust: Option<Robust>,
    dt: f64,
    qp: Option<CbfQp>,
    /// Cycles the closed form was clipped into a violation and the exact
    /// box-constrained minimiser answered instead.
    pub clip_projections: u64,
}

/// The exact solution of min ‖v − u‖² s.t. g·v ≥ b, |v_i| ≤ bound, in two
/// variables; None if no v meets both (then the half-plane misses the box).
///
/// If the box projection clamp(u) meets g·v ≥ b it is the minimiser.
/// Otherwise the half-plane is active at the optimum (the problem is
/// convex), so v lies on the line g·v = b: v = v₀ + s·d with v₀ the
/// projection of u on the line and d its unit direction, where
/// ‖v − u‖² = ‖v₀ − u‖² + s², minimised by the s of the box's interval
/// [s_lo, s_hi] nearest 0.
pub fn project_box_halfplane(u: Input, g: Input, b: f64, bound: f64) -> Option<Input> {
    let c = u.map(|v| v.clamp(-bound, bound));
    if g.dot(&c) >= b {
        return Some(c);
    }
    let n2 = g.norm_squared();
    if !(n2 > 0.0 && n2.is_finite() && b.is_finite()) {
        return None;
    }
    let v0 = u + g * ((b - g.dot(&u)) / n2);
    let d = Input::new(-g.y, g.x) / n2.sqrt();
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for i in 0..2 {
        if d[i] == 0.0 {
            if v0[i].abs() > bound {
                return None;
            }
        } else {
            let a = (-bound - v0[i]) / d[i];
            let z = (bound - v0[i]) / d[i];
            lo = lo.max(a.min(z));
            hi = hi.min(a.max(z));
        }
    }
    if lo > hi {
        return None;
    }
    let v = v0 + d * 0.0f64.clamp(lo, hi);
    // On the box's faces exactly (rounding may leave 1 ulp outside).
    Some(v.map(|x| x.clamp(-bound, bound)))
}

/// The 2-variable QP, built once.
struct CbfQp {
    solver: DefaultSolver<f64>,
    // Vec because clarabel's update traits need a Sized argument; they are
    // allocated once here and only overwritten per cycle.
    q: Vec<f64>,
    a_nz: Vec<f64>,
    b: Vec<f64>,
    solves: u64,
    failures: u64,
    last_status: SolverStatus,
}

impl CbfQp {
    fn new(u_hard: f64) -> Result<Self, ControlError> {
        // P = 2I: objective ‖v‖² − 2u_nomᵀv.
        let p = CscMatrix::new(2, 2, vec![0, 1, 2], vec![0, 1], vec![2.0, 2.0]);
        // Rows: 0: −L_g h v ≤ L_f h + αh − m; 1,2: v ≤ u_hard; 3,4: −v ≤ u_hard.
        let a_nz = [-1.0, 1.0, -1.0, -1.0, 1.0, -1.0];
        let a = CscMatrix::new(5, 2, vec![0, 3, 6], vec![0, 1, 3, 0, 2, 4], a_nz.to_vec());
        let b = [0.0, u_hard, u_hard, u_hard, u_hard];
        let cones = [SupportedConeT::NonnegativeConeT(5)];
        let settings: DefaultSettings<f64> = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .equilibrate_enable(true)
            .build()
            .map_err(|e| ControlError::Numerical(format!("CBF QP settings: {e}")))?;
        let solver = DefaultSolver::new(&p, &[0.0, 0.0], &a, &b, &cones, settings)
            .map_err(|e| ControlError::Numerical(format!("CBF QP setup: {e}")))?;
        Ok(Self {
            solver,
            q: vec![0.0; 2],
            a_nz: a_nz.to_vec(),
            b: b.to_vec(),
            solves: 0,
            failures: 0,
            last_status: SolverStatus::Unsolved,
        })
    }

    /// Solve for one cycle; None if not solved.
    fn solve(&mut self, u_nom: &Input, t: &CbfTerms, alpha: f64) -> Option<Input> {
        self.solves += 1;
        let r = self.solve_inner(u_nom, t, alpha);
        if r.is_none() {
            self.failures += 1;
        }
        r
    }

    fn solve_inner(&mut self, u_nom: &Input, t: &CbfTerms, alpha: f64) -> Option<Input> {
        self.q[0] = -2.0 * u_nom.x;
        self.q[1] = -2.0 * u_nom.y;
        // The row normalised by ‖L_g h‖ (same constraint, conditioned like the box rows).
        let n = t.lg.norm();
        if !(n > 0.0 && n.is_finite()) {
            return None;
        }
        self.a_nz[0] = -t.lg.x / n;
        self.a_nz[3] = -t.lg.y / n;
        self.b[0] = (t.lf + alpha * t.h - t.margin) / n;
        let s = &mut self.solver;
        s.update_q(&self.q).ok()?;
        s.update_A(&self.a_nz).ok()?;
        s.update_b(&self.b).ok()?;
        s.solve();
        self.last_status = s.solution.status;
        match s.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let x = &s.solution.x;
                let u = Input::new(x[0], x[1]);
                u.iter().all(|v| v.is_finite()).then_some(u)
            }
            _ => None,
        }
    }
}

impl CbfFilter {
    /// Build the filter for the scenario's CBF settings and limits.
    pub fn new(
        form: CbfForm,
        c: &slosh_scenario::Cbf,
        limits: &slosh_scenario::Limits,
        params: &Params,
    ) -> Result<Self, ControlError> {
        if !c.c_eps.is_finite() || c.c_eps <= 0.0 {
            return Err(ControlError::config(
                "cbf.c_eps",
                format!(
                    "must be finite and > 0 (the velocity term gives h relative degree 1), got {}",
                    c.c_eps
                ),
            ));
        }
        if !c.alpha.is_finite() || c.alpha <= 0.0 {
            return Err(ControlError::config(
                "cbf.alpha",
                format!("must be finite and > 0, got {}", c.alpha),
            ));
        }
        if !limits.eta_max.is_finite() || limits.eta_max <= 0.0 {
            return Err(ControlError::config(
                "limits.eta_max",
                format!("must be finite and > 0, got {}", limits.eta_max),
            ));
        }
        let u_hard = limits.u_hard();
        if !u_hard.is_finite() || u_hard <= 0.0 {
            return Err(ControlError::config(
                "limits.u_hard",
                format!("must be finite and > 0, got {u_hard}"),
            ));
        }
        // Braking acceleration whose step response keeps the peak η̄ (twice
        // the quasi-static one) at 80 % of η̄ max.
        let a_slosh = 0.8 * limits.eta_max * params.omega1.powi(2) / (2.0 * params.eta_gain);
        let a_safe = [
            limits.u_max[0].min(a_slosh).min(u_hard),
            limits.u_max[1].min(a_slosh).min(u_hard),
        ];
        let qp = match form {
            CbfForm::Qp => Some(CbfQp::new(u_hard)?),
            CbfForm::ClosedForm => None,
        };
        Ok(Self {
            form,
            params: *params,
            eta_max: limits.eta_max,
            c_eps: c.c_eps,
            alpha: c.alpha,
            u_hard,
            a_safe,
            robust: None,
            dt: 0.0,
            qp,
            clip_projections: 0,
        })
    }

    /// Enable the ESO-robust margin with the observer's gains, if the
    /// scenario asks for it (`cbf.robust`), at control period `dt`.
    pub fn with_eso(mut self, robust: bool, eso: &slosh_scenario::Eso, dt: f64) -> Self {
        self.dt = dt;
        if robust {
            let (s, d) = (eso.sigma, eso.delta);
            self.robust = Some(Robust {
                e2_per_rho: s[0] * d * d / s[2],
                e3_per_rho: s[1] * d / s[2],
                rho: 0.0,
                last_q3: None,
            });
        }
        self
    }

    /// QP solves so far and how many did not return a solution (then the
    /// clamped closed form was used). (0, 0) for the closed form.
    pub fn qp_stats(&self) -> (u64, u64) {
        self.qp.as_ref().map_or((0, 0), |q| (q.solves, q.failures))
    }

    /// The form in use.
    pub fn form(&self) -> CbfForm {
        self.form
    }

    /// The actuator bound (m/s²).
    pub fn u_hard(&self) -> f64 {
        self.u_hard
    }

    /// h of (3.55) at an estimate.
    pub fn h(&self, est: &Estimate) -> f64 {
        let g2 = self.params.eta_gain.powi(2);
        let (p, v) = (est.q1, est.q2);
        self.eta_max.powi(2)
            - g2 * (p[0] * p[0] + p[1] * p[1])
            - self.c_eps * (v[0] * v[0] + v[1] * v[1])
    }

    /// h, L_f h, L_g h and the margin at an estimate for a nominal command
    /// (no state change). With a control period set ([`CbfFilter::with_eso`]),
    /// the Lie derivatives are the sampled-data ones described in the module
    /// documentation, linearised at `u_nom`; otherwise the continuous ones.
    pub fn terms(&self, est: &Estimate, u_nom: &Input) -> CbfTerms {
        let g2 = self.params.eta_gain.powi(2);
        let c = self.c_eps;
        let p = Vector2::new(est.q1[0], est.q1[1]);
        let v = Vector2::new(est.q2[0], est.q2[1]);
        let q3 = Vector2::new(est.q3[0], est.q3[1]);
        let mbi = MjAt::at(&self.params, &est.q1).mb_inv;
        let h = self.h(est);
        let (lf, lg) = if self.dt > 0.0 {
            // One period ahead with u held: a = q3 − M_b⁻¹u, V = v + dt a,
            // P = p + dt v + dt²a/2; h⁺(u) = η² − g²|P|² − c|V|² is concave in
            // u, linearised at u_nom; (h⁺ − h)/dt → L_f h + L_g h u as dt → 0.
            let dt = self.dt;
            let a = q3 - mbi * u_nom;
            let vv = v + a * dt;
            let pp = p + v * dt + a * (0.5 * dt * dt);
            let h_next = self.eta_max.powi(2) - g2 * pp.norm_squared() - c * vv.norm_squared();
            let lg = mbi.transpose() * (pp * (g2 * dt) + vv * (2.0 * c));
            let lf = (h_next - h) / dt - lg.dot(u_nom);
            (lf, lg)
        } else {
            let lf = -2.0 * g2 * p.dot(&v) - 2.0 * c * v.dot(&q3);
            let lg = (mbi.transpose() * v) * (2.0 * c);
            (lf, lg)
        };
        let backoff = self.alpha * H_BACKOFF * self.eta_max.powi(2);
        let margin = backoff
            + match &self.robust {
                Some(r) => {
                    let dh_dp = 2.0 * g2 * p.norm();
                    let dh_dv = 2.0 * c * v.norm();
                    r.rho * (dh_dp * r.e2_per_rho + dh_dv * r.e3_per_rho)
                }
                None => 0.0,
            };
        CbfTerms { h, lf, lg, margin }
    }

    /// The explicit solution (3.68)-(3.70), before the actuator bound.
    pub fn closed_form(&self, u_nom: &Input, t: &CbfTerms) -> (Input, bool) {
        let i = t.lf + t.lg.dot(u_nom);
        let j = t.margin - self.alpha * t.h;
        let n2 = t.lg.norm_squared();
        if i < j && n2 > 0.0 {
            (u_nom + t.lg * ((j - i) / n2), true)
        } else {
            (*u_nom, false)
        }
    }

    fn clamp(&self, u: Input) -> Input {
        u.map(|v| v.clamp(-self.u_hard, self.u_hard))
    }

    fn update_rho(&mut self, est: &Estimate) {
        let dt = self.dt;
        if let Some(r) = self.robust.as_mut() {
            let q3 = Vector2::new(est.q3[0], est.q3[1]);
            if let (Some(last), true) = (r.last_q3, dt > 0.0) {
                let rate = (q3 - last).norm() / dt;
                let decayed = r.rho * (-dt / RHO_TAU).exp();
                r.rho = if rate.is_finite() {
                    rate.max(decayed)
                } else {
                    decayed
                };
            }
            r.last_q3 = Some(q3);
        }
    }

    fn apply(&mut self, u_nom: &Input, t: &CbfTerms) -> (Input, bool) {
        let (cf, active) = self.closed_form(u_nom, t);
        match self.qp.as_mut() {
            None => {
                let u = self.clamp(cf);
                if u != cf && t.condition(&u, self.alpha) < 0.0 {
                    self.clip_projections += 1;
                    // g·v ≥ m − αh − L_f h: the condition, exactly.
                    let b = t.margin - self.alpha * t.h - t.lf;
                    if let Some(v) = project_box_halfplane(*u_nom, t.lg, b, self.u_hard) {
                        return (v, true);
                    }
                }
                (u, active || u != cf)
            }
            Some(qp) => {
                // Only solve when the constraint is active or the nominal
                // is outside the bound; otherwise the QP's answer is u_nom.
                if !active && u_nom.amax() <= self.u_hard {
                    return (*u_nom, false);
                }
                match qp.solve(u_nom, t, self.alpha) {
                    Some(u) => (self.clamp(u), true),
                    None => (self.clamp(cf), true),
                }
            }
        }
    }

    /// Filter a nominal command at the current estimate.
    pub fn filter(&mut self, u_nom: Input, est: &Estimate) -> CbfOutput {
        let finite_est = est
            .q1
            .iter()
            .chain(est.q2.iter())
            .chain(est.q3.iter())
            .all(|v| v.is_finite());
        if !finite_est {
            // Nothing to reason on: coast (zero container acceleration).
            return CbfOutput {
                u: Input::zeros(),
                modified: true,
                h: f64::NAN,
                refused: (!u_nom.iter().all(|v| v.is_finite())).then_some(Refusal::NonFinite),
            };
        }
        self.update_rho(est);
        let refused = if !u_nom.iter().all(|v| v.is_finite()) {
            Some(Refusal::NonFinite)
        } else if u_nom.amax() > self.u_hard {
            Some(Refusal::OutOfBounds {
                magnitude: u_nom.amax(),
                bound: self.u_hard,
            })
        } else {
            None
        };
        match refused {
            None => {
                let t = self.terms(est, &u_nom);
                let (u, modified) = self.apply(&u_nom, &t);
                CbfOutput {
                    u,
                    modified,
                    h: t.h,
                    refused: None,
                }
            }
            Some(why) => {
                let fb = self.fallback(est);
                let t = self.terms(est, &fb);
                let (u, _) = self.apply(&fb, &t);
                CbfOutput {
                    u,
                    modified: true,
                    h: t.h,
                    refused: Some(why),
                }
            }
        }
    }

    /// The fallback braking law: damp the container velocity and add
    /// sloshing damping (u = −k_v ẋ₀ + 2ζ_f ω₁ ẋ₁ per axis: with
    /// ẍ₁ = −ω₁²x₁ − 2ζω₁ẋ₁ − u this adds damping ratio ζ_f), saturated at a
    /// braking acceleration whose step response keeps η̄ within 80 % of
    /// η̄ max (and within u_max). Unfiltered: [`CbfFilter::filter`] passes
    /// it through the CBF when it replaces a refused command.
    pub fn fallback(&self, est: &Estimate) -> Input {
        let c = 2.0 * FALLBACK_ZETA * self.params.omega1;
        let mut u = Input::zeros();
        for i in 0..2 {
            let v = -FALLBACK_KV * est.q2[i + 2] + c * est.q2[i];
            u[i] = if v.is_finite() {
                v.clamp(-self.a_safe[i], self.a_safe[i])
            } else {
                0.0
            };
        }
        u
    }
}
