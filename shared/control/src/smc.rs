//! Sliding mode control (3.20)-(3.23) on the ESO estimates:
//! s = λ ê + ê̇, u = −M_J⁺(q̂₃ + λ(q̂₂ − q̇_r) − q̈_r + μ₁ s + μ₂ sgn s).
//! (3.21) writes "x_3r" for the reference acceleration: ṡ = λ ė + q₃ + M_J u
//! − q̈_r, so the term u_eq must cancel is q̈_r (not an ESO state).

use slosh_model::{Input, Params, RefPoint, Q4};

use crate::common::{check_nonneg, check_pos4, switch, FadeOffset};
use crate::mj::MjAt;
use crate::{ControlError, Controller, Estimate};

/// SMC with M_J⁺ and an optional boundary layer sat(s/φ) instead of sgn(s).
#[derive(Debug, Clone)]
pub struct Smc {
    params: Params,
    lambda: Q4,
    mu1: Q4,
    mu2: Q4,
    phi: f64,
    fade: FadeOffset,
    s: Q4,
}

impl Smc {
    /// Build from the scenario's SMC gains.
    pub fn new(c: &slosh_scenario::Smc, params: &Params) -> Result<Self, ControlError> {
        check_pos4("controller.smc.lambda", &c.lambda)?;
        check_pos4("controller.smc.mu1", &c.mu1)?;
        check_pos4("controller.smc.mu2", &c.mu2)?;
        check_nonneg("controller.smc.boundary_layer", c.boundary_layer)?;
        Ok(Self {
            params: *params,
            lambda: Q4::from(c.lambda),
            mu1: Q4::from(c.mu1),
            mu2: Q4::from(c.mu2),
            phi: c.boundary_layer,
            fade: FadeOffset::default(),
            s: Q4::zeros(),
        })
    }

    /// The sliding variable s (3.20) of the last step.
    pub fn sliding(&self) -> Q4 {
        self.s
    }

    /// s of (3.20) at an estimate and reference.
    pub fn surface(&self, est: &Estimate, r: &RefPoint) -> Q4 {
        self.lambda.component_mul(&(est.q1 - r.q)) + (est.q2 - r.dq)
    }

    /// The law without bumpless offset (also the LMPC's Lyapunov reference).
    pub fn law(&mut self, est: &Estimate, r: &RefPoint) -> Input {
        let s = self.surface(est, r);
        self.s = s;
        let mut v = est.q3 + self.lambda.component_mul(&(est.q2 - r.dq)) - r.ddq;
        for i in 0..4 {
            v[i] += self.mu1[i] * s[i] + self.mu2[i] * switch(s[i], self.phi);
        }
        -MjAt::at(&self.params, &est.q1).pinv(&v)
    }
}

impl Controller for Smc {
    fn step(&mut self, est: &Estimate, r: &RefPoint, dt: f64) -> Input {
        let u = self.law(est, r);
        self.fade.apply(u, dt)
    }
    fn init_bumpless(&mut self, offset: Input) {
        self.fade.start(offset);
    }
    fn name(&self) -> &'static str {
        "smc"
    }
}
