//! The bridge's own safe stop, run when the safety filter falls silent
//! (or, on a drive, at a soft limit): a ZV-shaped deceleration to rest,
//! then a slow velocity hold.

use slosh_model::Input;

/// The bridge's own safe stop when the safety filter is silent: a
/// ZV-shaped constant deceleration to rest, per axis, then a slow velocity
/// hold.
///
/// The container velocity v0 at the start is removed by a deceleration
/// step of magnitude `a` ≤ u_max lasting T = |v0|/a, convolved with the ZV
/// shaper tuned to the first sloshing mode (ω1, ζ1): impulses A1 = 1/(1+K)
/// at 0 and A2 = K/(1+K) at half the damped period Td/2 = π/(ω1√(1−ζ²)),
/// K = exp(−ζπ/√(1−ζ²)). The two pulses sum to the full Δv, never exceed
/// a, and the sloshing they excite cancels at the mode (the residual of the
/// linear mode is zero). Afterwards u = −v0/τ_hold (τ_hold = 1 s) holds the
/// container at rest against the disturbance without exciting the liquid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafeStop {
    /// Deceleration per axis (signed, m/s²).
    a: [f64; 2],
    /// Pulse length per axis (s).
    len: [f64; 2],
    /// Half damped period Td/2 (s).
    half: f64,
    /// Shaper amplitudes.
    a1: f64,
    a2: f64,
}

/// Time constant of the hold after the shaped stop (s).
pub const HOLD_TAU: f64 = 1.0;

/// The plant's own safe stop, latched from the cycle it was entered.
pub struct Latched {
    a_stop: [f64; 2],
    u_max: [f64; 2],
    omega1: f64,
    zeta1: f64,
    /// (first cycle, plan) once entered.
    pub active: Option<(u64, SafeStop)>,
}

impl Latched {
    /// Decelerations within `u_max` whose own transient stays within half of
    /// η̄ max (the liquid may already slosh when the stop starts).
    pub fn new(eta_max: f64, u_max: [f64; 2], omega1: f64, zeta1: f64, eta_gain: f64) -> Self {
        let a_budget = SafeStop::a_for_budget(0.5 * eta_max, omega1, eta_gain);
        Self {
            a_stop: u_max.map(|u| u.min(a_budget)),
            u_max,
            omega1,
            zeta1,
            active: None,
        }
    }

    /// Enter at cycle `k` from container velocity `v`; true the first time.
    pub fn enter(&mut self, k: u64, v: [f64; 2]) -> bool {
        if self.active.is_some() {
            return false;
        }
        let plan = SafeStop::plan(v, self.a_stop, self.omega1, self.zeta1);
        self.active = Some((k, plan));
        true
    }

    /// The stop's input at cycle `k` (None until entered).
    pub fn input(&self, k: u64, dt: f64, v: [f64; 2]) -> Option<Input> {
        let (k0, stop) = self.active.as_ref()?;
        Some(stop.input((k - k0) as f64 * dt, dt, v, self.u_max))
    }
}

impl SafeStop {
    /// The largest deceleration whose own sloshing transient stays within
    /// `eta_budget` (m): a ZV-shaped step of magnitude a deflects the first
    /// mode by at most A1·a·2/ω1² ≤ a/ω1² (the second impulse cancels at the
    /// peak), and η̄ ≈ eta_gain·r for small r.
    pub fn a_for_budget(eta_budget: f64, omega1: f64, eta_gain: f64) -> f64 {
        eta_budget * omega1 * omega1 / eta_gain
    }

    /// Plan the stop from container velocity `v` with decelerations up to
    /// `a_max` per axis, for the mode (ω1, ζ1).
    pub fn plan(v: [f64; 2], a_max: [f64; 2], omega1: f64, zeta1: f64) -> Self {
        let wd = (1.0 - zeta1 * zeta1).max(1e-12).sqrt();
        let k = (-zeta1 * core::f64::consts::PI / wd).exp();
        let mut a = [0.0; 2];
        let mut len = [0.0; 2];
        for i in 0..2 {
            let am = a_max[i].abs();
            if v[i].is_finite() && am > 0.0 {
                a[i] = -v[i].signum() * am;
                len[i] = v[i].abs() / am;
            }
        }
        Self {
            a,
            len,
            half: core::f64::consts::PI / (omega1 * wd),
            a1: 1.0 / (1.0 + k),
            a2: k / (1.0 + k),
        }
    }

    /// When the shaped part is over (s after the start).
    pub fn duration(&self) -> f64 {
        self.half + self.len[0].max(self.len[1])
    }

    /// Input over [τ, τ + dt) after the start (τ in s), given the current
    /// container velocity (used only in the hold phase). The shaped part
    /// integrates exactly per period (pulse edges inside a period are
    /// averaged), so the velocity removed is exactly v0.
    pub fn input(&self, tau: f64, dt: f64, v: [f64; 2], u_max: [f64; 2]) -> Input {
        let overlap = |a: f64, b: f64| ((tau + dt).min(b) - tau.max(a)).max(0.0) / dt;
        let mut u = [0.0; 2];
        for i in 0..2 {
            if tau >= self.duration() {
                let h = -v[i] / HOLD_TAU;
                u[i] = if h.is_finite() {
                    h.clamp(-u_max[i], u_max[i])
                } else {
                    0.0
                };
            } else {
                let l = self.len[i];
                u[i] = self.a[i]
                    * (self.a1 * overlap(0.0, l) + self.a2 * overlap(self.half, self.half + l));
            }
        }
        Input::new(u[0], u[1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use slosh_model::integrate::rk4_step;
    use slosh_model::{Params, Plant, State};

    /// Container moving at v0, liquid at rest; run `stop` and return the
    /// final state and the largest |u|.
    fn brake(v0: [f64; 2], shaped: bool) -> (State, f64, Params) {
        let p = Params::from_config(&slosh_model::ModelConfig::default()).unwrap();
        let plant = Plant::new(p);
        let zeta = p.zeta1;
        let stop = SafeStop::plan(v0, [0.5, 0.5], p.omega1, if shaped { zeta } else { 0.0 });
        let unshaped = SafeStop {
            a1: 1.0,
            a2: 0.0,
            ..stop
        };
        let s = if shaped { stop } else { unshaped };
        let mut x = State::zeros();
        x[6] = v0[0];
        x[7] = v0[1];
        let dt = 1e-3;
        let mut umax: f64 = 0.0;
        // Shaped part only (no hold), then coast 2 s to see the residual.
        let n = ((stop.duration() + 2.0) / dt) as usize;
        for k in 0..n {
            let tau = k as f64 * dt;
            let u = if tau < stop.duration() {
                s.input(tau, dt, [x[6], x[7]], [0.5, 0.5])
            } else {
                Input::zeros()
            };
            umax = umax.max(u.amax());
            let d = slosh_model::Q4::zeros();
            let mut f = |t: f64, s: &State| plant.deriv(t, s, &u, &d);
            x = rk4_step(&mut f, tau, &x, dt);
        }
        (x, umax, p)
    }

    fn residual(x: &State, p: &Params) -> f64 {
        // Amplitude of the free first mode: sqrt(x1² + (ẋ1/ω1)²), both axes.
        let ax = (x[0].powi(2) + (x[4] / p.omega1).powi(2)).sqrt();
        let ay = (x[1].powi(2) + (x[5] / p.omega1).powi(2)).sqrt();
        ax.max(ay)
    }

    #[test]
    fn zv_stop_comes_to_rest_within_u_max_and_leaves_little_sloshing() {
        let v0 = [0.4, -0.25];
        let (xs, umax, p) = brake(v0, true);
        let (xu, _, _) = brake(v0, false);
        assert!(umax <= 0.5 + 1e-12, "within u_max: {umax}");
        assert!(xs[6].abs() < 1e-9 && xs[7].abs() < 1e-9, "at rest: {xs:?}");
        let (rs, ru) = (residual(&xs, &p), residual(&xu, &p));
        // The unshaped step leaves a free oscillation of ~a/ω1²·|2 sin(ω1 T/2)|;
        // the ZV shaper cancels it up to the nonlinear terms and the damping.
        assert!(ru > 1e-3, "the unshaped stop does slosh: {ru}");
        assert!(rs < 0.1 * ru, "ZV residual {rs} vs unshaped {ru}");
    }

    #[test]
    fn hold_opposes_velocity_within_bounds() {
        let s = SafeStop::plan([0.0, 0.0], [0.5, 0.5], 17.0, 0.004);
        let u = s.input(s.duration() + 1.0, 1e-3, [1.0, -0.01], [0.5, 0.5]);
        assert_eq!(u.x, -0.5); // −1 m/s² clamped to −0.5
        assert!((u.y - 0.01 / HOLD_TAU).abs() < 1e-15);
    }
}
