//! M_J = M⁻¹(q) J of (3.2) and its pseudo-inverse M_J⁺ = (M_Jᵀ M_J)⁻¹ M_Jᵀ of
//! (3.21), in closed form: with J = [−I₂; I₂] and M = blockdiag(M_b, I₂),
//! M_J = [−M_b⁻¹; I₂] and M_Jᵀ M_J = M_b⁻² + I₂ (M_b symmetric).

use nalgebra::{Matrix2, Matrix4x2, Vector2};
use slosh_model::dynamics::MassBlock;
use slosh_model::{Input, Params, Q4};

/// M_J and M_J⁺ at one configuration q.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MjAt {
    /// M_b⁻¹, the inverse of the sloshing mass block.
    pub mb_inv: Matrix2<f64>,
    /// (M_Jᵀ M_J)⁻¹ = (M_b⁻² + I)⁻¹.
    pub gram_inv: Matrix2<f64>,
}

impl MjAt {
    /// Evaluate at the sloshing-mass position of q.
    #[inline]
    pub fn at(p: &Params, q: &Q4) -> Self {
        let (a, b, c) = MassBlock::at(p, q[0], q[1]).inverse();
        let mb_inv = Matrix2::new(a, b, b, c);
        let g = mb_inv * mb_inv + Matrix2::identity();
        // g is symmetric positive definite (≥ I), so the 2×2 inverse exists.
        let det = g[(0, 0)] * g[(1, 1)] - g[(0, 1)] * g[(1, 0)];
        let gram_inv = Matrix2::new(g[(1, 1)], -g[(0, 1)], -g[(1, 0)], g[(0, 0)]) / det;
        Self { mb_inv, gram_inv }
    }

    /// u_q = M_J u (4-vector of generalised accelerations).
    #[inline]
    pub fn apply(&self, u: &Input) -> Q4 {
        let s = -(self.mb_inv * u);
        Q4::new(s.x, s.y, u.x, u.y)
    }

    /// M_J⁺ v: the least-squares input for a desired q̈ contribution v.
    #[inline]
    pub fn pinv(&self, v: &Q4) -> Input {
        let vs = Vector2::new(v[0], v[1]);
        let vc = Vector2::new(v[2], v[3]);
        self.gram_inv * (vc - self.mb_inv * vs)
    }

    /// M_J as a 4×2 matrix (tests, QP rows).
    pub fn matrix(&self) -> Matrix4x2<f64> {
        let m = &self.mb_inv;
        Matrix4x2::new(
            -m[(0, 0)],
            -m[(0, 1)],
            -m[(1, 0)],
            -m[(1, 1)],
            1.0,
            0.0,
            0.0,
            1.0,
        )
    }
}

/// The model part f_q = −M⁻¹(C q̇ + G) of q̇₂ (3.1), without disturbance.
#[inline]
pub fn f_q(p: &Params, q: &Q4, dq: &Q4) -> Q4 {
    let cg = slosh_model::dynamics::coriolis_gravity(p, q, dq);
    let s = MassBlock::at(p, q[0], q[1]).solve(-cg);
    Q4::new(s.x, s.y, 0.0, 0.0)
}
