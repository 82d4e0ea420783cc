//! Extended state observer (3.3)/(3.4) for q̇₁ = q₂, q̇₂ = q₃ + u_q, q̇₃ = ρ
//! with u_q = M_J(q) u, run at the control rate from the measured q and the
//! input applied over the last period.
//!
//! Discretisation: the continuous LESO (3.4) has error poles p/δ where p are
//! the roots of p³ + σ₁p² + σ₂p + σ₃ (the eigenvalues of A in (3.7)); with the
//! thesis gains they lie at −98 000 and −1000 ± 2700i rad/s, far beyond what a
//! forward-Euler step at 1 kHz survives. The observer is therefore run in
//! predictor-corrector ("current observer") form on the exact discrete triple
//! integrator, with the corrector gain L placed so that the discrete error
//! poles are exp(p T/δ): the same poles as (3.4), mapped by z = e^{sT}. It
//! uses u_{k−1} exactly as the plant applied it over [t_{k−1}, t_k].
//! The nonlinear option is (3.3) itself, g_i(e/δ²) = σ_i φ_i(e)/δ² with the
//! fal-type φ_i(e) normalised to equal e inside the linear zone |e/δ²| ≤ d (so
//! it coincides with the continuous LESO there) and to grow like |e|^{a_i}
//! outside, with Han's exponents a₁ = 1, a₂ = a, a₃ = a/2: the frozen-gain
//! polynomial p³ + σ₁p² + κ₂σ₂p + κ₃σ₃ (κ_i ≤ 1 the fal gain ratios, κ₃ ≤ κ₂)
//! then stays Hurwitz for every error, whereas one exponent for all three
//! (κ₂ = κ₃) loses it once κ < σ₃/(σ₁σ₂) and the observer diverges. Pole-mapped gains do not carry over to a nonlinear gain (scaling
//! the discrete L destabilises it), so the NESO is integrated in continuous
//! time over the period: RK4 sub-steps of at most 0.5/|p_max| with q
//! interpolated linearly between q_{k−1} and q_k, u_{k−1} held. Its cost is
//! about 4·(T|p_max|/0.5) fal evaluations per channel and cycle.

use nalgebra::{Complex, Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use slosh_model::{Input, Params, Q4};
use slosh_scenario::{Eso as EsoConfig, EsoKind};

use crate::mj::MjAt;
use crate::ControlError;

/// The observer's output: q̂₁ = q̂, q̂₂ = q̂̇ and q̂₃ = f̂_q + d̂_q (3.2).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Estimate {
    /// Estimated positions [x1, y1, x0, y0] (m).
    pub q1: Q4,
    /// Estimated velocities (m/s).
    pub q2: Q4,
    /// Estimated total disturbance q₃ = f_q + d_q (m/s²).
    pub q3: Q4,
}

/// Linear or nonlinear ESO with per-channel identical gains.
#[derive(Debug, Clone)]
pub struct Eso {
    params: Params,
    sigma: [f64; 3],
    delta: f64,
    nonlinear: Option<(f64, f64)>,
    /// Period the gain was computed for, and the gain (l1, l2, l3).
    dt: f64,
    gain: Vector3<f64>,
    substeps: usize,
    est: Estimate,
    q_prev: Q4,
}

/// Routh-Hurwitz for p³ + σ₁p² + σ₂p + σ₃: every eigenvalue of A in (3.7)
/// has negative real part iff σᵢ > 0 and σ₁σ₂ > σ₃.
pub fn check_hurwitz(sigma: [f64; 3]) -> Result<(), ControlError> {
    if sigma.iter().any(|s| !s.is_finite() || *s <= 0.0) {
        return Err(ControlError::config(
            "eso.sigma",
            format!("every gain must be finite and > 0, got {sigma:?}"),
        ));
    }
    if sigma[0] * sigma[1] <= sigma[2] {
        return Err(ControlError::config(
            "eso.sigma",
            format!(
                "A of (3.7) is not Hurwitz: need sigma1*sigma2 > sigma3, got {} <= {}",
                sigma[0] * sigma[1],
                sigma[2]
            ),
        ));
    }
    Ok(())
}

impl Eso {
    /// Build from the scenario's observer settings; refuses non-Hurwitz gains.
    pub fn new(c: &EsoConfig, params: &Params) -> Result<Self, ControlError> {
        check_hurwitz(c.sigma)?;
        if !c.delta.is_finite() || c.delta <= 0.0 {
            return Err(ControlError::config(
                "eso.delta",
                format!("must be finite and > 0, got {}", c.delta),
            ));
        }
        let nonlinear = match c.kind {
            EsoKind::Linear => None,
            EsoKind::Nonlinear => {
                if !(c.fal_alpha > 0.0 && c.fal_alpha <= 1.0) {
                    return Err(ControlError::config(
                        "eso.fal_alpha",
                        format!("must be in (0, 1], got {}", c.fal_alpha),
                    ));
                }
                if !c.fal_delta.is_finite() || c.fal_delta <= 0.0 {
                    return Err(ControlError::config(
                        "eso.fal_delta",
                        format!("must be finite and > 0, got {}", c.fal_delta),
                    ));
                }
                Some((c.fal_alpha, c.fal_delta))
            }
        };
        Ok(Self {
            params: *params,
            sigma: c.sigma,
            delta: c.delta,
            nonlinear,
            dt: 0.0,
            gain: Vector3::zeros(),
            substeps: 1,
            est: Estimate::default(),
            q_prev: Q4::zeros(),
        })
    }

    /// Continuous error poles of (3.4): eig(A)/δ of (3.7), rad/s.
    pub fn poles(&self) -> [Complex<f64>; 3] {
        let e = (self.error_matrix() / self.delta).complex_eigenvalues();
        let mut p = [e[0], e[1], e[2]];
        p.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        p
    }

    /// The per-channel 3×3 block of A in (3.7).
    fn error_matrix(&self) -> Matrix3<f64> {
        let s = self.sigma;
        Matrix3::new(-s[0], 1.0, 0.0, -s[1], 0.0, 1.0, -s[2], 0.0, 0.0)
    }

    /// The corrector gain (l1, l2, l3) for period `dt` (Ackermann's formula
    /// for a current observer). Exposed for tests.
    pub fn discrete_gain(&self, dt: f64) -> Vector3<f64> {
        let t = dt;
        let phi = Matrix3::new(1.0, t, 0.5 * t * t, 0.0, 1.0, t, 0.0, 0.0, 1.0);
        // Desired discrete poles exp(eig(A) T/δ): char. polynomial of exp(A T/δ).
        let d = (self.error_matrix() * (t / self.delta)).exp();
        let c2 = d.trace();
        let c1 = d[(0, 0)] * d[(1, 1)] - d[(0, 1)] * d[(1, 0)] + d[(0, 0)] * d[(2, 2)]
            - d[(0, 2)] * d[(2, 0)]
            + d[(1, 1)] * d[(2, 2)]
            - d[(1, 2)] * d[(2, 1)];
        let c0 = d.determinant();
        let phi2 = phi * phi;
        let alpha = phi2 * phi - phi2 * c2 + phi * c1 - Matrix3::identity() * c0;
        // Observability matrix of (Φ, H = CΦ) with C = [1 0 0].
        let h = |k: i32| Vector3::new(1.0, k as f64 * t, 0.5 * (k * k) as f64 * t * t);
        let o = Matrix3::from_rows(&[h(1).transpose(), h(2).transpose(), h(3).transpose()]);
        let oinv = o.try_inverse().unwrap_or_else(Matrix3::zeros);
        alpha * (oinv * Vector3::new(0.0, 0.0, 1.0))
    }

    /// Start from rest at measured q: q̂₁ = q, q̂₂ = 0, q̂₃ = 0.
    pub fn reset(&mut self, q: Q4) {
        self.est = Estimate {
            q1: q,
            q2: Q4::zeros(),
            q3: Q4::zeros(),
        };
        self.q_prev = q;
    }

    /// Start at measured q moving with q̇ = `dq` (an observer restarted
    /// mid-move, from the plan's velocity); q̂₃ = 0.
    pub fn reset_moving(&mut self, q: Q4, dq: Q4) {
        self.reset(q);
        self.est.q2 = dq;
    }

    /// The current estimate.
    pub fn estimate(&self) -> Estimate {
        self.est
    }

    /// One period: predict over [t_{k−1}, t_k] with the input `u_applied`
    /// the plant held there, then correct with the measurement q_k.
    pub fn step(&mut self, dt: f64, q_meas: Q4, u_applied: Input) -> Estimate {
        if dt != self.dt && dt > 0.0 && dt.is_finite() {
            self.gain = self.discrete_gain(dt);
            let pmax = self.poles().iter().map(|p| p.norm()).fold(0.0, f64::max);
            self.substeps = ((dt * pmax / 0.5).ceil() as usize).clamp(1, 100_000);
            self.dt = dt;
        }
        let t = self.dt;
        let uq = MjAt::at(&self.params, &self.q_prev).apply(&u_applied);
        match self.nonlinear {
            None => {
                let e = &mut self.est;
                for i in 0..4 {
                    let a = e.q3[i] + uq[i];
                    let p1 = e.q1[i] + t * e.q2[i] + 0.5 * t * t * a;
                    let p2 = e.q2[i] + t * a;
                    let p3 = e.q3[i];
                    let innov = q_meas[i] - p1;
                    e.q1[i] = p1 + self.gain[0] * innov;
                    e.q2[i] = p2 + self.gain[1] * innov;
                    e.q3[i] = p3 + self.gain[2] * innov;
                }
            }
            Some((a, d)) => {
                let (s, dl) = (self.sigma, self.delta);
                let k = [s[0] / dl, s[1] / (dl * dl), s[2] / (dl * dl * dl)];
                let scale = dl * dl;
                let n = self.substeps;
                let h = t / n as f64;
                for i in 0..4 {
                    let (qa, qb, u) = (self.q_prev[i], q_meas[i], uq[i]);
                    let f = |tau: f64, z: &Vector3<f64>| {
                        let q = qa + (qb - qa) * (tau / t);
                        let e = q - z[0];
                        let (p2, p3) = (
                            fal_normalised(e, scale, a, d),
                            fal_normalised(e, scale, 0.5 * a, d),
                        );
                        Vector3::new(z[1] + k[0] * e, z[2] + k[1] * p2 + u, k[2] * p3)
                    };
                    let mut z = Vector3::new(self.est.q1[i], self.est.q2[i], self.est.q3[i]);
                    for j in 0..n {
                        let tau = j as f64 * h;
                        let k1 = f(tau, &z);
                        let k2 = f(tau + 0.5 * h, &(z + k1 * (0.5 * h)));
                        let k3 = f(tau + 0.5 * h, &(z + k2 * (0.5 * h)));
                        let k4 = f(tau + h, &(z + k3 * h));
                        z += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
                    }
                    self.est.q1[i] = z[0];
                    self.est.q2[i] = z[1];
                    self.est.q3[i] = z[2];
                }
            }
        }
        self.q_prev = q_meas;
        self.est
    }
}

/// fal(z, a, d) of the NESO with z = e/scale, rescaled so that φ(e) = e for
/// |z| ≤ d and φ(e) = scale·d^{1−a}|z|^a sgn(z) beyond (continuous at |z| = d).
#[inline]
fn fal_normalised(e: f64, scale: f64, a: f64, d: f64) -> f64 {
    let z = e / scale;
    if z.abs() <= d {
        e
    } else {
        scale * d.powf(1.0 - a) * z.abs().powf(a) * z.signum()
    }
}
