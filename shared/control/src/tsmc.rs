//! Terminal sliding mode control (3.32)-(3.36) on the ESO estimates:
//! s = ê̇ + k_s ê + k_p ∫ê dτ (ê = q̂₁ − q_r, k_s = k₁ + k₂, k_p = k₁k₂),
//! u = −M_J⁺(q̂₃ + k_s ê̇ + k_p ê − q̈_r + λ s + μ₁ sig(s)^α + μ₂ sgn s),
//! sig(s)^α = |s|^α sgn s. Typo resolutions by derivation from (3.32):
//! ṡ = q₃ + M_J u − q̈_r + k_s ė + k_p e, so "q_3r" in (3.36) is q̈_r, k_s
//! multiplies the error and k_p its integral, and (3.38) holds up to the ESO
//! errors q̃ only on the range of M_J (the system is underactuated).

use slosh_model::{Input, Params, RefPoint, Q4};

use crate::common::{check_nonneg, check_pos4, switch, FadeOffset};
use crate::mj::MjAt;
use crate::{ControlError, Controller, Estimate};

/// TSMC with the integral term and |s|^α, 0 < α < 1.
#[derive(Debug, Clone)]
pub struct Tsmc {
    params: Params,
    k_s: Q4,
    k_p: Q4,
    lambda: Q4,
    mu1: Q4,
    mu2: Q4,
    alpha: f64,
    phi: f64,
    integral: Q4,
    s: Q4,
    fade: FadeOffset,
}

impl Tsmc {
    /// Build from the scenario's TSMC gains.
    pub fn new(c: &slosh_scenario::Tsmc, params: &Params) -> Result<Self, ControlError> {
        check_pos4("controller.tsmc.k_s", &c.k_s)?;
        check_pos4("controller.tsmc.k_p", &c.k_p)?;
        check_pos4("controller.tsmc.lambda", &c.lambda)?;
        check_pos4("controller.tsmc.mu1", &c.mu1)?;
        check_pos4("controller.tsmc.mu2", &c.mu2)?;
        check_nonneg("controller.tsmc.boundary_layer", c.boundary_layer)?;
        if !(c.alpha > 0.0 && c.alpha < 1.0) {
            return Err(ControlError::config(
                "controller.tsmc.alpha",
                format!("must satisfy 0 < alpha < 1, got {}", c.alpha),
            ));
        }
        Ok(Self {
            params: *params,
            k_s: Q4::from(c.k_s),
            k_p: Q4::from(c.k_p),
            lambda: Q4::from(c.lambda),
            mu1: Q4::from(c.mu1),
            mu2: Q4::from(c.mu2),
            alpha: c.alpha,
            phi: c.boundary_layer,
            integral: Q4::zeros(),
            s: Q4::zeros(),
            fade: FadeOffset::default(),
        })
    }

    /// The terminal sliding variable s (3.32) of the last step.
    pub fn sliding(&self) -> Q4 {
        self.s
    }

    /// ∫ ê dτ so far.
    pub fn integral(&self) -> Q4 {
        self.integral
    }

    /// λ s + μ₁ sig(s)^α + μ₂ sgn(s), per component.
    #[inline]
    fn reach(&self, i: usize, s: f64) -> f64 {
        self.lambda[i] * s
            + self.mu1[i] * s.abs().powf(self.alpha) * s.signum() * (s != 0.0) as u8 as f64
            + self.mu2[i] * switch(s, self.phi)
    }

    fn command(&self, est: &Estimate, r: &RefPoint, s: &Q4) -> Input {
        let e = est.q1 - r.q;
        let ed = est.q2 - r.dq;
        let mut v = est.q3 + self.k_s.component_mul(&ed) + self.k_p.component_mul(&e) - r.ddq;
        for i in 0..4 {
            v[i] += self.reach(i, s[i]);
        }
        -MjAt::at(&self.params, &est.q1).pinv(&v)
    }
}

impl Controller for Tsmc {
    fn step(&mut self, est: &Estimate, r: &RefPoint, dt: f64) -> Input {
        let e = est.q1 - r.q;
        self.integral += e * dt;
        let s =
            (est.q2 - r.dq) + self.k_s.component_mul(&e) + self.k_p.component_mul(&self.integral);
        self.s = s;
        let u = self.command(est, r, &s);
        self.fade.apply(u, dt)
    }

    /// Bumpless by the fading offset alone. The integral keeps what the
    /// law accumulated while it shadowed (the tracking error it saw): fitting
    /// it so that the law itself returns u_prev would store the whole
    /// mismatch between the laws in ∫ê, which then unwinds as a long
    /// tracking error (0.49 m left at the goal after a late SMC → TSMC swap).
    fn init_bumpless(&mut self, offset: Input) {
        self.fade.start(offset);
    }

    fn name(&self) -> &'static str {
        "tsmc"
    }
}
