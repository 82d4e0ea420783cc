//! The approximate flat output (2.39) of the model (2.38) and its inverse
//! (2.40)-(2.43), (2.51)-(2.52), per axis:
//!
//! * v = x1 + β/6 x1³ (2.32), the auxiliary sloshing coordinate, per axis;
//! * z = q0 − (2ζ/ω) q̇0 + (1 − 4ζ²) v − (2ζ/ω) v̇ (2.39);
//! * v = −z̈/ω², v̇ = −z⁽³⁾/ω², v̈ = −z⁽⁴⁾/ω² (2.41);
//! * q0 = z + (2ζ/ω) ż + z̈/ω², q̇0 = ż + (2ζ/ω) z̈ + z⁽³⁾/ω² (2.42), and
//!   u = q̈0 = z̈ + (2ζ/ω) z⁽³⁾ + z⁽⁴⁾/ω² ((2.43) prints q̇0 there: typo).
//!
//! On a straight line (2.44)-(2.50) (no obstacles, [`FlatModel::line`]):
//! y1 = α_x x1 and β1 = (1 + α_x²) β make β1 x1³ = β x1 (x1² + y1²) and
//! z2 = α_x z1, i.e. the auxiliary coordinate is the radial cubic
//! v = p (1 + β/6 |p|²), p = (x1, y1): along the line's unit direction d,
//! s = p·d obeys v·d = s + β/6 s³ and v = (v·d) d.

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
    /// `Some(d)`: the move runs along the unit direction d and the
    /// straight-line flat output (2.44)-(2.50) applies (the radial cubic);
    /// `None`: the per-axis cubic (2.32)-(2.33).
    #[serde(default)]
    pub line: Option<[f64; 2]>,
}

impl FlatModel {
    /// The constants of a parameter set (per-axis map).
    pub fn from_params(p: &Params) -> Self {
        Self {
            omega1: p.omega1,
            zeta1: p.zeta1,
            beta: p.beta,
            eta_gain: p.eta_gain,
            line: None,
        }
    }

    /// The same constants with the line mode `line` (see [`FlatModel::line`]).
    pub fn with_line(self, line: Option<[f64; 2]>) -> Self {
        Self { line, ..self }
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
    /// Per axis, the set {η̄ ≤ η̄max} = {x1² + y1² ≤ r²}
    /// (r = η̄max/eta_gain) maps to a slightly non-circular set in (v_x, v_y).
    /// On the circle x1 = r cos θ, y1 = r sin θ, with k = βr²/6,
    /// |v|² = r²[1 + 2k(cos⁴θ + sin⁴θ) + k²(cos⁶θ + sin⁶θ)], smallest on the
    /// diagonals: |v|min = r(1 + k/2) = r(1 + βr²/12). So |v| ≤ r(1 + βr²/12)
    /// implies η̄ ≤ η̄max, tight on the diagonals (not the axis image
    /// r(1 + βr²/6), which lets η̄ exceed η̄max on the diagonals).
    /// On a line the map is radial, |v| = |p|(1 + β/6 |p|²) increasing in
    /// |p|: the bound is exactly r(1 + βr²/6).
    pub fn v_bound(&self, eta_max: f64) -> f64 {
        let r = eta_max / self.eta_gain;
        match self.line {
            Some(_) => self.cubic(r),
            None => r * (1.0 + self.beta * r * r / 12.0),
        }
    }

    /// Everything a controller needs at one instant from the flat output of
    /// both axes (2.40)-(2.43), (2.51)-(2.52) and the cubic inversion.
    #[inline]
    pub fn ref_point(&self, t: f64, zx: &FlatDerivs, zy: &FlatDerivs) -> RefPoint {
        let c2 = self.c2();
        // A_f2s of (2.52): v, v̇, v̈ = −z̈, −z⁽³⁾, −z⁽⁴⁾ over ω².
        let v = |m: usize| [-zx[m] * c2, -zy[m] * c2];
        let [p, dp, ddp] = self.sloshing(v(2), v(3), v(4));
        let (cx, cy) = (self.container(zx), self.container(zy));
        RefPoint {
            t,
            q: Q4::new(p[0], p[1], cx[0], cy[0]),
            dq: Q4::new(dp[0], dp[1], cx[1], cy[1]),
            ddq: Q4::new(ddp[0], ddp[1], cx[2], cy[2]),
            u: Input::new(cx[2], cy[2]),
            eta: self.eta_gain * p[0].hypot(p[1]),
        }
    }

    /// Container position, velocity and acceleration (= input) of one axis
    /// from its flat output (A_f2s of (2.52)).
    #[inline]
    pub fn container(&self, z: &FlatDerivs) -> [f64; 3] {
        let (c1, c2) = (self.c1(), self.c2());
        [
            z[0] + c1 * z[1] + c2 * z[2],
            z[1] + c1 * z[2] + c2 * z[3],
            z[2] + c1 * z[3] + c2 * z[4],
        ]
    }

    /// v, v̇ of the sloshing coordinates p = (x1, y1) and ṗ: per axis
    /// (2.32)-(2.33), or radially on a line (2.44)-(2.50).
    #[inline]
    pub fn aux(&self, p: [f64; 2], dp: [f64; 2]) -> [[f64; 2]; 2] {
        match self.line {
            None => [
                [self.cubic(p[0]), self.cubic(p[1])],
                [
                    self.cubic_slope(p[0]) * dp[0],
                    self.cubic_slope(p[1]) * dp[1],
                ],
            ],
            Some(_) => {
                // v = g p, v̇ = g ṗ + β/3 (p·ṗ) p, g = 1 + β/6 |p|².
                let g = 1.0 + self.beta / 6.0 * (p[0] * p[0] + p[1] * p[1]);
                let k = self.beta / 3.0 * (p[0] * dp[0] + p[1] * dp[1]);
                [
                    [g * p[0], g * p[1]],
                    [g * dp[0] + k * p[0], g * dp[1] + k * p[1]],
                ]
            }
        }
    }

    /// The inverse of [`FlatModel::aux`] and its derivative: p, ṗ, p̈ from
    /// v, v̇, v̈.
    #[inline]
    pub fn sloshing(&self, v: [f64; 2], dv: [f64; 2], ddv: [f64; 2]) -> [[f64; 2]; 3] {
        let b = self.beta;
        match self.line {
            None => {
                let mut out = [[0.0; 2]; 3];
                for a in 0..2 {
                    let x1 = self.cubic_inv(v[a]);
                    let s = self.cubic_slope(x1);
                    // Per axis: v̇ = (1 + β/2 x1²) ẋ1 ((2.33) prints x terms for the y axis: typo).
                    let dx1 = dv[a] / s;
                    // v̈ = ẍ1 (1 + β/2 x1²) + β x1 ẋ1² (2.32).
                    out[0][a] = x1;
                    out[1][a] = dx1;
                    out[2][a] = (ddv[a] - b * x1 * dx1 * dx1) / s;
                }
                out
            }
            // Radial (2.44)-(2.50): neither α_x = tan θ1 nor d appears, so no
            // singularity for vertical lines; on the line it is the scalar
            // cubic of s = p·d, and off it (solver noise) still invertible.
            Some(_) => {
                let rho = self.cubic_inv(v[0].hypot(v[1]));
                let g = 1.0 + b / 6.0 * rho * rho;
                let p = [v[0] / g, v[1] / g];
                // v̇ = J ṗ, J = g I + β/3 p pᵀ, J⁻¹ = (I − β/3 p pᵀ/(1 + β/2 |p|²))/g.
                let sl = self.cubic_slope(rho);
                let jinv = |w: [f64; 2]| {
                    let c = b / 3.0 * (p[0] * w[0] + p[1] * w[1]) / sl;
                    [(w[0] - c * p[0]) / g, (w[1] - c * p[1]) / g]
                };
                let dp = jinv(dv);
                // v̈ = J p̈ + β/3 (2 (p·ṗ) ṗ + |ṗ|² p).
                let pd = p[0] * dp[0] + p[1] * dp[1];
                let dd = dp[0] * dp[0] + dp[1] * dp[1];
                let k = b / 3.0;
                let ddp = jinv([
                    ddv[0] - k * (2.0 * pd * dp[0] + dd * p[0]),
                    ddv[1] - k * (2.0 * pd * dp[1] + dd * p[1]),
                ]);
                [p, dp, ddp]
            }
        }
    }

    /// The inverse map: state and input of the model (2.38) → flat output and
    /// its derivatives up to the 4th, per axis (2.39)-(2.41).
    pub fn flat_from_state(&self, x: &State, u: &Input) -> (FlatDerivs, FlatDerivs) {
        let [v, dv] = self.aux([x[0], x[1]], [x[4], x[5]]);
        let f = |v: f64, dv: f64, q0: f64, dq0: f64, ua: f64| -> FlatDerivs {
            let (w, z1) = (self.omega1, self.zeta1);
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
            f(v[0], dv[0], x[2], x[6], u.x),
            f(v[1], dv[1], x[3], x[7], u.y),
        )
    }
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
