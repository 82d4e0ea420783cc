//! The bridge's own safe stop, run when the safety filter falls silent
//! (or, on a drive, at a soft limit): a ZV-shaped deceleration to rest,
//! then a slow velocity hold.

use slosh_model::Input;

/// The bridge's own safe stop when the safety filter is silent: the
/// liquid brought to rest where it leans, a ZV-shaped deceleration to rest
/// along the velocity, then a slow velocity hold.
///
/// On the linear first mode the liquid at rest under an acceleration u
/// leans at r = −u/ω1². The stop starts from wherever the liquid is,
/// (r0, ṙ0) per axis, in three parts:
/// 1. for a quarter of the damped period Td/4, u = −ω1²·r0: the liquid
///    swings about where it is and comes to rest at
///    r_q = r0 + ṙ0/ωd·e^(−ζω1·Td/4) (skipped, r_q = r0, for a swing
///    |ṙ0|/ωd under a tenth of the stop's own lean);
/// 2. u = −ω1²·r_q holds it there (its equilibrium), and the change from
///    that input to the deceleration `a` is convolved with the ZV shaper
///    tuned to (ω1, ζ1): impulses A1 = 1/(1+K) at 0 and A2 = K/(1+K) at
///    Td/2 = π/(ω1√(1−ζ²)), K = exp(−ζπ/√(1−ζ²)), so it leaves no
///    residual on the linear mode;
/// 3. afterwards u = −v/τ_hold (τ_hold = 1 s) holds the container at rest
///    against the disturbance without exciting the liquid.
///
/// `a` points against the velocity left after parts 1 and 2's lean
/// inputs, with |a| ≤ the budget and |a_i| ≤ u_max. A stop shaped as if
/// the liquid hung at rest under u = 0 left the jump from the held input
/// unshaped: 57.9 mm against η̄max 50 mm on sec42 (docs/results.md). What
/// no open-loop stop removes is the swing the liquid already has: its
/// peak is about max(|r0|, |r_q|, a/ω1²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafeStop {
    /// Deceleration per axis (signed, m/s²): along the velocity, so the
    /// liquid feels |a| and not the sum of two axes' budgets.
    a: [f64; 2],
    /// Pulse length (s), the same on both axes.
    len: f64,
    /// Part 1's input, where the liquid leans at the start (m/s²).
    lean0: [f64; 2],
    /// Part 2's input, where it comes to rest (m/s²).
    lean1: [f64; 2],
    /// Td/4 (s).
    quarter: f64,
    /// Td/2 (s).
    half: f64,
    /// Shaper amplitudes.
    a1: f64,
    a2: f64,
}

/// The first mode at the stop's start, per axis: deflection (m) and rate
/// (m/s) of the liquid's coordinates x1, y1.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Liquid {
    /// [x1, y1].
    pub r: [f64; 2],
    /// [ẋ1, ẏ1].
    pub dr: [f64; 2],
}

impl Liquid {
    /// The liquid of a plant state [x1, y1, x0, y0, ẋ1, ẏ1, ẋ0, ẏ0].
    pub fn of(x: &slosh_model::State) -> Self {
        Self {
            r: [x[0], x[1]],
            dr: [x[4], x[5]],
        }
    }
}

/// Time constant of the hold after the shaped stop (s).
pub const HOLD_TAU: f64 = 1.0;

/// The plant's own safe stop, latched from the cycle it was entered.
pub struct Latched {
    a_budget: f64,
    u_max: [f64; 2],
    omega1: f64,
    zeta1: f64,
    /// (first cycle, plan) once entered.
    pub active: Option<(u64, SafeStop)>,
}

impl Latched {
    /// A deceleration within `u_max` whose own lean stays within 0.8 η̄ max
    /// (the stop starts from the liquid's state, so it need not leave room
    /// for sloshing it does not know of; 0.2 for the nonlinear model and a
    /// swing too small to bring to rest first).
    pub fn new(eta_max: f64, u_max: [f64; 2], omega1: f64, zeta1: f64, eta_gain: f64) -> Self {
        Self {
            a_budget: SafeStop::a_for_budget(0.8 * eta_max, omega1, eta_gain),
            u_max,
            omega1,
            zeta1,
            active: None,
        }
    }

    /// Enter at cycle `k` from the plant state `x` (the container's
    /// velocity and the liquid); true the first time.
    pub fn enter(&mut self, k: u64, x: &slosh_model::State) -> bool {
        if self.active.is_some() {
            return false;
        }
        let (w, z) = (self.omega1, self.zeta1);
        let plan = SafeStop::plan([x[6], x[7]], Liquid::of(x), self.a_budget, self.u_max, w, z);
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

    /// Plan the stop from container velocity `v` and the liquid's first
    /// mode, decelerating along the velocity by at most `a_budget` in
    /// magnitude and `u_max` per axis, for the mode (ω1, ζ1).
    pub fn plan(
        v: [f64; 2],
        liquid: Liquid,
        a_budget: f64,
        u_max: [f64; 2],
        omega1: f64,
        zeta1: f64,
    ) -> Self {
        let wd_rel = (1.0 - zeta1 * zeta1).max(1e-12).sqrt();
        let k = (-zeta1 * core::f64::consts::PI / wd_rel).exp();
        let half = core::f64::consts::PI / (omega1 * wd_rel);
        let w2 = omega1 * omega1;
        // Part 1 costs Td/4 of the lean input (on sec42 at full
        // acceleration 0.73 m/s more to brake), so it runs only for a swing
        // of more than a tenth of the stop's own lean a_budget/ω1².
        let swing = liquid.dr[0].hypot(liquid.dr[1]) / (omega1 * wd_rel);
        let quarter = if swing > 0.1 * a_budget.abs() / w2 {
            0.5 * half
        } else {
            0.0
        };
        let (a1, a2) = (1.0 / (1.0 + k), k / (1.0 + k));
        let decay = (-zeta1 * omega1 * quarter).exp() / (omega1 * wd_rel);
        // The input whose equilibrium is deflection r, within u_max.
        let lean = |r: f64, i: usize| {
            let u = (-w2 * r).clamp(-u_max[i].abs(), u_max[i].abs());
            if u.is_finite() {
                u
            } else {
                0.0
            }
        };
        let lean0 = [0, 1].map(|i| lean(liquid.r[i], i));
        let lean1 = if quarter > 0.0 {
            [0, 1].map(|i| lean(liquid.r[i] + liquid.dr[i] * decay, i))
        } else {
            lean0
        };
        // The velocity left once the lean inputs have acted.
        let v_eff = [0, 1].map(|i| v[i] + lean0[i] * quarter + a2 * lean1[i] * half);
        let speed = v_eff[0].hypot(v_eff[1]);
        let mut a_mag = a_budget.abs();
        for i in 0..2 {
            if v_eff[i] != 0.0 {
                a_mag = a_mag.min(u_max[i].abs() * speed / v_eff[i].abs());
            }
        }
        let (mut a, mut len) = ([0.0; 2], 0.0);
        if speed.is_finite() && speed > 0.0 && a_mag > 0.0 {
            a = v_eff.map(|vi| -vi / speed * a_mag);
            len = speed / a_mag;
        }
        Self {
            a,
            len,
            lean0,
            lean1,
            quarter,
            half,
            a1,
            a2,
        }
    }

    /// When the shaped part is over (s after the start).
    pub fn duration(&self) -> f64 {
        self.quarter + self.half + self.len
    }

    /// Input over [τ, τ + dt) after the start (τ in s), given the current
    /// container velocity (used only in the hold phase). The shaped part
    /// integrates exactly per period (edges inside a period are averaged),
    /// so the velocity removed is exactly v0.
    pub fn input(&self, tau: f64, dt: f64, v: [f64; 2], u_max: [f64; 2]) -> Input {
        let overlap = |a: f64, b: f64| ((tau + dt).min(b) - tau.max(a)).max(0.0) / dt;
        let (q, h, l) = (self.quarter, self.half, self.len);
        let mut u = [0.0; 2];
        for i in 0..2 {
            if tau >= self.duration() {
                let hold = -v[i] / HOLD_TAU;
                u[i] = if hold.is_finite() {
                    hold.clamp(-u_max[i], u_max[i])
                } else {
                    0.0
                };
            } else {
                u[i] = self.lean0[i] * overlap(0.0, q)
                    + self.a2 * self.lean1[i] * overlap(q, q + h)
                    + self.a[i]
                        * (self.a1 * overlap(q, q + l) + self.a2 * overlap(q + h, q + h + l));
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

    const DT: f64 = 1e-3;
    const U_MAX: [f64; 2] = [0.5, 0.5];

    fn params() -> Params {
        Params::from_config(&slosh_model::ModelConfig::default()).unwrap()
    }

    /// Run `u(τ, x)` from `x` for `secs`; the final state and the largest |u|.
    fn drive(
        p: &Params,
        mut x: State,
        secs: f64,
        mut u: impl FnMut(f64, &State) -> Input,
    ) -> (State, f64) {
        let plant = Plant::new(*p);
        let mut umax: f64 = 0.0;
        for k in 0..(secs / DT).round() as usize {
            let tau = k as f64 * DT;
            let uk = u(tau, &x);
            umax = umax.max(uk.amax());
            let d = slosh_model::Q4::zeros();
            let mut f = |t: f64, s: &State| plant.deriv(t, s, &uk, &d);
            x = rk4_step(&mut f, tau, &x, DT);
        }
        (x, umax)
    }

    /// The shaped part of `stop` only (no hold), then 2 s of coasting to
    /// see the residual; the final state and the largest |u|.
    fn brake(p: &Params, x: State, stop: &SafeStop) -> (State, f64) {
        drive(p, x, stop.duration() + 2.0, |tau, x| {
            if tau < stop.duration() {
                stop.input(tau, DT, [x[6], x[7]], U_MAX)
            } else {
                Input::zeros()
            }
        })
    }

    fn residual(x: &State, p: &Params) -> f64 {
        // Amplitude of the free first mode: sqrt(x1² + (ẋ1/ω1)²), both axes.
        let ax = (x[0].powi(2) + (x[4] / p.omega1).powi(2)).sqrt();
        let ay = (x[1].powi(2) + (x[5] / p.omega1).powi(2)).sqrt();
        ax.max(ay)
    }

    #[test]
    fn zv_stop_comes_to_rest_within_u_max_and_leaves_little_sloshing() {
        let p = params();
        let v0 = [0.4, -0.25];
        let mut x = State::zeros();
        x[6] = v0[0];
        x[7] = v0[1];
        let stop = SafeStop::plan(v0, Liquid::default(), 0.5, U_MAX, p.omega1, p.zeta1);
        let unshaped = SafeStop {
            a1: 1.0,
            a2: 0.0,
            ..SafeStop::plan(v0, Liquid::default(), 0.5, U_MAX, p.omega1, 0.0)
        };
        let (xs, umax) = brake(&p, x, &stop);
        let (xu, _) = brake(&p, x, &unshaped);
        assert!(umax <= 0.5 + 1e-12, "within u_max: {umax}");
        assert!(xs[6].abs() < 1e-9 && xs[7].abs() < 1e-9, "at rest: {xs:?}");
        let (rs, ru) = (residual(&xs, &p), residual(&xu, &p));
        // The unshaped step leaves a free oscillation of ~a/ω1²·|2 sin(ω1 T/2)|;
        // the ZV shaper cancels it up to the nonlinear terms and the damping.
        assert!(ru > 5e-4, "the unshaped stop does slosh: {ru}");
        assert!(rs < 0.1 * ru, "ZV residual {rs} vs unshaped {ru}");
    }

    #[test]
    fn a_stop_entered_while_accelerating_starts_from_where_the_liquid_leans() {
        // The container accelerates at u_h (reached through a ZV-shaped
        // step, so the liquid leans without oscillating) when the stop comes.
        let p = params();
        let u_h = [0.5, -0.3];
        let probe = SafeStop::plan([0.0; 2], Liquid::default(), 0.5, U_MAX, p.omega1, p.zeta1);
        let (a1, half) = (probe.a1, probe.half);
        let (x, _) = drive(&p, State::zeros(), half + 0.4, |tau, _| {
            let g = if tau < half { a1 } else { 1.0 };
            Input::new(g * u_h[0], g * u_h[1])
        });
        assert!(x[0].abs() > 1e-3, "the liquid leans: {}", x[0]);
        let v = [x[6], x[7]];

        let stop = SafeStop::plan(v, Liquid::of(&x), 0.5, U_MAX, p.omega1, p.zeta1);
        let as_if_from_rest = SafeStop::plan(v, Liquid::default(), 0.5, U_MAX, p.omega1, p.zeta1);
        let (xs, umax) = brake(&p, x, &stop);
        let (xr, _) = brake(&p, x, &as_if_from_rest);
        assert!(umax <= 0.5 + 1e-12, "within u_max: {umax}");
        assert!(xs[6].abs() < 1e-9 && xs[7].abs() < 1e-9, "at rest: {xs:?}");
        assert!(xr[6].abs() < 1e-9, "both stop: {xr:?}");
        let (rs, rr) = (residual(&xs, &p), residual(&xr, &p));
        // From rest, the jump u_h → −a is unshaped: ~u_h/ω1² of free sloshing.
        assert!(rr > 1e-3, "the jump from u_h sloshes unshaped: {rr}");
        assert!(
            rs < 0.1 * rr,
            "shaped from u_h: {rs} vs as if from rest {rr}"
        );
    }

    #[test]
    fn a_liquid_swinging_when_the_stop_comes_is_brought_to_rest_first() {
        // The liquid swings through its centre with 1 mm amplitude on x
        // and 0.5 mm on y while the container coasts (leaning 1 mm takes
        // ω1²·1 mm = 0.36 m/s², within u_max).
        let p = params();
        let mut x = State::zeros();
        (x[4], x[5], x[6], x[7]) = (1e-3 * p.omega1, -0.5e-3 * p.omega1, 0.4, 0.1);
        let v = [x[6], x[7]];
        let stop = SafeStop::plan(v, Liquid::of(&x), 0.5, U_MAX, p.omega1, p.zeta1);
        let blind = SafeStop::plan(v, Liquid::default(), 0.5, U_MAX, p.omega1, p.zeta1);
        let (xs, umax) = brake(&p, x, &stop);
        let (xb, _) = brake(&p, x, &blind);
        assert!(umax <= 0.5 + 1e-12, "within u_max: {umax}");
        assert!(xs[6].abs() < 1e-9 && xs[7].abs() < 1e-9, "at rest: {xs:?}");
        let (rs, rb) = (residual(&xs, &p), residual(&xb, &p));
        assert!(rb > 5e-4, "a stop blind to the swing leaves it: {rb}");
        assert!(rs < 0.1 * rb, "brought to rest first: {rs} vs blind {rb}");
    }

    #[test]
    fn the_stop_decelerates_along_the_velocity_within_the_budget_in_magnitude() {
        // A diagonal move: two axes' budgets summed would be √2 too much.
        let v = [3.0, 2.25];
        let s = SafeStop::plan(v, Liquid::default(), 0.4, [8.0, 8.0], 17.0, 0.004);
        assert!((s.a[0].hypot(s.a[1]) - 0.4).abs() < 1e-12, "{:?}", s.a);
        assert!(
            (s.a[0] * v[1] - s.a[1] * v[0]).abs() < 1e-12,
            "along v: {:?}",
            s.a
        );
        // u_max of one axis caps the magnitude, the direction stays.
        let s = SafeStop::plan([3.0, 0.3], Liquid::default(), 5.0, [1.0, 8.0], 17.0, 0.004);
        assert!(
            (s.a[0] + 1.0).abs() < 1e-12 && (s.a[1] + 0.1).abs() < 1e-12,
            "{:?}",
            s.a
        );
    }

    #[test]
    fn hold_opposes_velocity_within_bounds() {
        let s = SafeStop::plan([0.0, 0.0], Liquid::default(), 0.5, U_MAX, 17.0, 0.004);
        let u = s.input(s.duration() + 1.0, DT, [1.0, -0.01], U_MAX);
        assert_eq!(u.x, -0.5); // −1 m/s² clamped to −0.5
        assert!((u.y - 0.01 / HOLD_TAU).abs() < 1e-15);
    }
}
