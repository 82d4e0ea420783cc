//! The approximate flat output (2.39) of the model (2.38) and its inverse
//! (2.40)-(2.43), (2.51)-(2.52), per axis:
//!
//! * v = x1 + β/6 x1³ (2.32), the auxiliary sloshing coordinate, per axis;
//! * z = q0 − (2ζ/ω) q̇0 + (1 − 4ζ²) v − (2ζ/ω) v̇ (2.39);
//! * v = −z̈/ω², v̇ = −z⁽³⁾/ω², v̈ = −z⁽⁴⁾/ω² (2.41);
//! * q0 = z + (2ζ/ω) ż + z̈/ω², q̇0 = ż + (2ζ/ω) z̈ + z⁽³⁾/ω² (2.42), and
//!   u = q̈0 = z̈ + (2ζ/ω) z⁽³⁾ + z⁽⁴⁾/ω² ((2.43) prints q̇0 there: typo).

use serde::{Deserialize, Serialize};
use slosh_model::{Input, Params, RefPoint, State, Q4};

/// Flat output of one axis and its derivatives [z, ż, z̈, z⁽³⁾, z⁽⁴⁾].
pub type FlatDerivs = [f64; 5];

/// The model constants the flat map needs (everything a trajectory carries).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FlatModel {
    /// ω1 (rad/s).
    pub omega1: f64,
    /// ζ1.
    pub zeta1: f64,
    /// β = ω1⁴/g² (1/m²).
    pub beta: f64,
    /// η̄ = eta_gain · r1 (2.16).
    pub eta_gain: f64,
}

impl FlatModel {
    /// The constants of a parameter set.
    pub fn from_params(p: &Params) -> Self {
        Self {
            omega1: p.omega1,
            zeta1: p.zeta1,
            beta: p.beta,
            eta_gain: p.eta_gain,
        }
    }

    /// 2ζ/ω.
    #[inline]
    pub fn c1(&self) -> f64 {
        2.0 * self.zeta1 / self.omega1
    }

    /// 1/ω².
    #[inline]
    pub fn c2(&self) -> f64 {
        1.0 / (self.omega1 * self.omega1)
    }

    /// v = x + β/6 x³ (2.32).
    #[inline]
    pub fn cubic(&self, x: f64) -> f64 {
        x + self.beta / 6.0 * x * x * x
    }

    /// dv/dx = 1 + β/2 x².
    #[inline]
    pub fn cubic_slope(&self, x: f64) -> f64 {
        1.0 + 0.5 * self.beta * x * x
    }

    /// The unique real x with x + β/6 x³ = v (the cubic is strictly increasing).
    /// Closed form of the depressed cubic with p = 6/β > 0 (Cardano, written
    /// with sinh/asinh so that it has no cancellation for small v):
    /// x = 2√(2/β) sinh(⅓ asinh(3/2 v √(β/2))), then one Newton polish.
    #[inline]
    pub fn cubic_inv(&self, v: f64) -> f64 {
        let b = self.beta;
        if b <= 0.0 {
            return v;
        }
        let k = (0.5 * b).sqrt();
        let mut x = 2.0 / k * ((1.5 * v * k).asinh() / 3.0).sinh();
        x -= (self.cubic(x) - v) / self.cubic_slope(x);
        x
    }

    /// Largest |(v_x, v_y)| that guarantees η̄ ≤ eta_max.
    ///
    /// The cubic acts per axis, so the set {η̄ ≤ η̄max} = {x1² + y1² ≤ r²}
    /// (r = η̄max/eta_gain) maps to a slightly non-circular set in (v_x, v_y).
    /// On the circle x1 = r cos θ, y1 = r sin θ, with k = βr²/6,
    /// |v|² = r²[1 + 2k(cos⁴θ + sin⁴θ) + k²(cos⁶θ + sin⁶θ)], smallest on the
    /// diagonals: |v|min = r(1 + k/2) = r(1 + βr²/12). So |v| ≤ r(1 + βr²/12)
    /// implies η̄ ≤ η̄max, tight on the diagonals (not the axis image
    /// r(1 + βr²/6), which lets η̄ exceed η̄max on the diagonals).
    pub fn v_bound(&self, eta_max: f64) -> f64 {
        let r = eta_max / self.eta_gain;
        r * (1.0 + self.beta * r * r / 12.0)
    }

    /// Everything a controller needs at one instant from the flat output of
    /// both axes (2.40)-(2.43), (2.51)-(2.52) and the cubic inversion.
    #[inline]
    pub fn ref_point(&self, t: f64, zx: &FlatDerivs, zy: &FlatDerivs) -> RefPoint {
        let ax = self.axis(zx);
        let ay = self.axis(zy);
        RefPoint {
            t,
            q: Q4::new(ax.x1, ay.x1, ax.q0, ay.q0),
            dq: Q4::new(ax.dx1, ay.dx1, ax.dq0, ay.dq0),
            ddq: Q4::new(ax.ddx1, ay.ddx1, ax.u, ay.u),
            u: Input::new(ax.u, ay.u),
            eta: self.eta_gain * ax.x1.hypot(ay.x1),
        }
    }

    /// The state of one axis from its flat output (A_f2s of (2.52), then the cubic).
    #[inline]
    pub fn axis(&self, z: &FlatDerivs) -> AxisState {
        let (c1, c2) = (self.c1(), self.c2());
        let v = -z[2] * c2;
        let dv = -z[3] * c2;
        let ddv = -z[4] * c2;
        let x1 = self.cubic_inv(v);
        let s = self.cubic_slope(x1);
        // Per axis: v̇ = (1 + β/2 x1²) ẋ1 ((2.33) prints x terms for the y axis: typo).
        let dx1 = dv / s;
        // v̈ = ẍ1 (1 + β/2 x1²) + β x1 ẋ1² (2.32).
        let ddx1 = (ddv - self.beta * x1 * dx1 * dx1) / s;
        AxisState {
            v,
            dv,
            ddv,
            x1,
            dx1,
            ddx1,
            q0: z[0] + c1 * z[1] + c2 * z[2],
            dq0: z[1] + c1 * z[2] + c2 * z[3],
            u: z[2] + c1 * z[3] + c2 * z[4],
        }
    }

    /// The inverse map: state and input of the model (2.38) → flat output and
    /// its derivatives up to the 4th, per axis (2.39)-(2.41).
    pub fn flat_from_state(&self, x: &State, u: &Input) -> (FlatDerivs, FlatDerivs) {
        let f = |x1: f64, dx1: f64, q0: f64, dq0: f64, ua: f64| -> FlatDerivs {
            let (w, z1) = (self.omega1, self.zeta1);
            let v = self.cubic(x1);
            let dv = self.cubic_slope(x1) * dx1;
            let ddv = -ua - 2.0 * w * z1 * dv - w * w * v;
            [
                q0 - self.c1() * dq0 + (1.0 - 4.0 * z1 * z1) * v - self.c1() * dv,
                dq0 + 2.0 * w * z1 * v + dv,
                -w * w * v,
                -w * w * dv,
                -w * w * ddv,
            ]
        };
        (
            f(x[0], x[4], x[2], x[6], u.x),
            f(x[1], x[5], x[3], x[7], u.y),
        )
    }
}

/// One axis of the reference state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisState {
    /// Auxiliary coordinate v (2.32) (m).
    pub v: f64,
    /// v̇.
    pub dv: f64,
    /// v̈.
    pub ddv: f64,
    /// Sloshing-mass coordinate x1 (m).
    pub x1: f64,
    /// ẋ1.
    pub dx1: f64,
    /// ẍ1.
    pub ddx1: f64,
    /// Container position (m).
    pub q0: f64,
    /// Container velocity (m/s).
    pub dq0: f64,
    /// Container acceleration = input (m/s²).
    pub u: f64,
}

/// The residual of the nonlinear equations (2.19) along a reference point,
/// M(q) q̈ + C q̇ + G + u on the sloshing rows. For a reference that satisfies
/// the approximate model (2.38) exactly, this is the neglected term d1 of (2.37).
pub fn nonlinear_residual(p: &Params, r: &RefPoint) -> [f64; 2] {
    let m = slosh_model::dynamics::MassBlock::at(p, r.q[0], r.q[1]);
    let cg = slosh_model::dynamics::coriolis_gravity(p, &r.q, &r.dq);
    [
        m.m11 * r.ddq[0] + m.m12 * r.ddq[1] + cg.x + r.u.x,
        m.m12 * r.ddq[0] + m.m22 * r.ddq[1] + cg.y + r.u.y,
    ]
}
