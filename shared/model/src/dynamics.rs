//! The nonlinear equations of motion (2.19):
//! M(q) q̈ + C(q, q̇) q̇ + G(q) = J u − D,
//! with q = [x1, y1, x0, y0], u = [ux, uy] the container acceleration and D
//! the lumped disturbance. The derivation from (2.7)-(2.10) with the squared
//! ż² term of (2.8) gives exactly the M, C, G printed under (2.19); the first
//! line of (2.11) writes β x y ẏ where M has β x y ÿ (typo, M is right).

use nalgebra::{SVector, Vector2, Vector4};
use serde::{Deserialize, Serialize};

use crate::params::Params;

/// Full state x = [x1, y1, x0, y0, ẋ1, ẏ1, ẋ0, ẏ0] (m, m/s).
pub type State = SVector<f64, 8>;
/// Generalised coordinates or their derivatives, [x1, y1, x0, y0].
pub type Q4 = Vector4<f64>;
/// Input u = [ux, uy], the container acceleration (m/s²).
pub type Input = Vector2<f64>;

/// Plant options beyond the nominal model.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PlantOptions {
    /// Multiplicative model mismatch of (4.4): q̈ = (1 + a sin(ω t)) q̈_nominal.
    pub mismatch: Option<Mismatch>,
}

/// The (4.4) mismatch, thesis values a = 0.1, ω = 50 rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Mismatch {
    /// Relative amplitude a.
    pub amplitude: f64,
    /// Angular frequency ω (rad/s).
    pub omega: f64,
}

impl Default for Mismatch {
    fn default() -> Self {
        Self {
            amplitude: 0.1,
            omega: 50.0,
        }
    }
}

/// Upper-left 2×2 block of M(q): [[m11, m12], [m12, m22]].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassBlock {
    /// 1 + β x1².
    pub m11: f64,
    /// β x1 y1.
    pub m12: f64,
    /// 1 + β y1².
    pub m22: f64,
}

impl MassBlock {
    /// M block at the sloshing-mass position (x1, y1).
    #[inline]
    pub fn at(p: &Params, x1: f64, y1: f64) -> Self {
        Self {
            m11: 1.0 + p.beta * x1 * x1,
            m12: p.beta * x1 * y1,
            m22: 1.0 + p.beta * y1 * y1,
        }
    }

    /// det = 1 + β (x1² + y1²) > 0, so the block is always invertible.
    #[inline]
    pub fn det(&self) -> f64 {
        self.m11 * self.m22 - self.m12 * self.m12
    }

    /// Solve the block system exactly (Cramer's rule, no general inverse).
    #[inline]
    pub fn solve(&self, b: Vector2<f64>) -> Vector2<f64> {
        let d = self.det();
        Vector2::new(
            (self.m22 * b.x - self.m12 * b.y) / d,
            (self.m11 * b.y - self.m12 * b.x) / d,
        )
    }

    /// The block's inverse, [[a, b], [b, c]].
    #[inline]
    pub fn inverse(&self) -> (f64, f64, f64) {
        let d = self.det();
        (self.m22 / d, -self.m12 / d, self.m11 / d)
    }
}

/// The full 4×4 M(q) of (2.19) (for tests and for algorithms that want it).
pub fn mass_matrix(p: &Params, q: &Q4) -> nalgebra::Matrix4<f64> {
    let b = MassBlock::at(p, q[0], q[1]);
    nalgebra::Matrix4::new(
        b.m11, b.m12, 0.0, 0.0, //
        b.m12, b.m22, 0.0, 0.0, //
        0.0, 0.0, 1.0, 0.0, //
        0.0, 0.0, 0.0, 1.0,
    )
}

/// C(q, q̇) q̇ + G(q) for the sloshing rows (the container rows are zero).
#[inline]
pub fn coriolis_gravity(p: &Params, q: &Q4, dq: &Q4) -> Vector2<f64> {
    let (x, y, xd, yd) = (q[0], q[1], dq[0], dq[1]);
    let (b, wz2) = (p.beta, 2.0 * p.omega1 * p.zeta1);
    let c11 = wz2 * (1.0 + b * x * x) + b * x * xd;
    let c12 = wz2 * b * x * y + b * x * yd;
    let c21 = wz2 * b * x * y + b * y * xd;
    let c22 = wz2 * (1.0 + b * y * y) + b * y * yd;
    let spring = p.omega1 * p.omega1 * (1.0 + p.alpha_over_r2 * (x * x + y * y));
    Vector2::new(
        c11 * xd + c12 * yd + spring * x,
        c21 * xd + c22 * yd + spring * y,
    )
}

/// Nominal accelerations q̈ from M q̈ = J u − C q̇ − G − D, J = [−I2; I2].
#[inline]
pub fn accelerations(p: &Params, q: &Q4, dq: &Q4, u: &Input, d: &Q4) -> Q4 {
    let cg = coriolis_gravity(p, q, dq);
    let rhs = Vector2::new(-u.x - cg.x - d[0], -u.y - cg.y - d[1]);
    let s = MassBlock::at(p, q[0], q[1]).solve(rhs);
    Q4::new(s.x, s.y, u.x - d[2], u.y - d[3])
}

/// The plant: parameters plus options; a pure right-hand side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plant {
    /// Mode-1 parameters.
    pub params: Params,
    /// Mismatch and other options.
    pub options: PlantOptions,
}

impl Plant {
    /// Nominal plant, no mismatch.
    pub fn new(params: Params) -> Self {
        Self {
            params,
            options: PlantOptions::default(),
        }
    }

    /// ẋ = f(t, x, u, D). `t` only enters through the (4.4) mismatch.
    #[inline]
    pub fn deriv(&self, t: f64, x: &State, u: &Input, d: &Q4) -> State {
        let q = x.fixed_rows::<4>(0).into_owned();
        let dq = x.fixed_rows::<4>(4).into_owned();
        let mut ddq = accelerations(&self.params, &q, &dq, u, d);
        if let Some(m) = self.options.mismatch {
            ddq *= 1.0 + m.amplitude * (m.omega * t).sin();
        }
        let mut out = State::zeros();
        out.fixed_rows_mut::<4>(0).copy_from(&dq);
        out.fixed_rows_mut::<4>(4).copy_from(&ddq);
        out
    }

    /// Mechanical energy per unit sloshing mass of the liquid relative to a
    /// container at rest: T + V of (2.8)-(2.9) with ẋ0 = ẏ0 = 0, divided by m1.
    /// Conserved for ζ = 0 and u = 0; it never increases for ζ > 0.
    pub fn energy(&self, x: &State) -> f64 {
        let p = &self.params;
        let (x1, y1, xd, yd) = (x[0], x[1], x[4], x[5]);
        let r2 = x1 * x1 + y1 * y1;
        let zd = x1 * xd + y1 * yd;
        let w2 = p.omega1 * p.omega1;
        0.5 * (xd * xd + yd * yd + p.beta * zd * zd)
            + 0.5 * w2 * r2
            + 0.25 * w2 * p.alpha_over_r2 * r2 * r2
    }
}
