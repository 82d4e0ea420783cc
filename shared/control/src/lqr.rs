//! LQR on the linearised model (4.1)-(4.2) with the Chapter 4 disturbance
//! compensation, u = u_r − K(x̂ − x_r) − B⁺ d̂, d̂ = q̂₃ − f_q(q̂₁, q̂₂) the
//! ESO's estimate of the lumped disturbance d_q = −M⁻¹D ("−B⁻¹D" in the
//! text: B is 8×2, so its pseudo-inverse on the velocity rows, B⁺ = ½[−I I]).
//!
//! Riccati solver: the matrix sign function of the Hamiltonian
//! H = [A, −BR⁻¹Bᵀ; −Q, −Aᵀ] (Newton iteration with determinant scaling,
//! no initial stabilising gain needed), X from the stable invariant subspace
//! null(sign H + I) = span[I; X], then Newton–Kleinman steps
//! (Lyapunov solves by Kronecker products) polish X to machine precision.

use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use slosh_model::linear::{a_linear, b_linear};
use slosh_model::{Input, Params, RefPoint, State};

use crate::common::FadeOffset;
use crate::mj::f_q;
use crate::{ControlError, Controller, Estimate};

/// 8×8 matrix.
pub type M8 = SMatrix<f64, 8, 8>;
/// 8×2 matrix.
pub type M82 = SMatrix<f64, 8, 2>;
/// 2×8 gain.
pub type K28 = SMatrix<f64, 2, 8>;

/// Residual A'X + XA − XBR⁻¹B'X + Q.
pub fn care_residual<const N: usize, const M: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, M>,
    q: &SMatrix<f64, N, N>,
    r: &SMatrix<f64, M, M>,
    x: &SMatrix<f64, N, N>,
) -> SMatrix<f64, N, N> {
    let rinv = r.try_inverse().unwrap_or_else(SMatrix::zeros);
    a.transpose() * x + x * a - x * b * rinv * b.transpose() * x + q
}

/// Solve the continuous algebraic Riccati equation for the stabilising X.
pub fn care<const N: usize, const M: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, M>,
    q: &SMatrix<f64, N, N>,
    r: &SMatrix<f64, M, M>,
) -> Result<SMatrix<f64, N, N>, ControlError> {
    let n = N;
    let rinv = r
        .try_inverse()
        .ok_or_else(|| ControlError::Numerical("LQR: R is singular".into()))?;
    let g = b * rinv * b.transpose();
    let mut h = DMatrix::<f64>::zeros(2 * n, 2 * n);
    for i in 0..n {
        for j in 0..n {
            h[(i, j)] = a[(i, j)];
            h[(i, j + n)] = -g[(i, j)];
            h[(i + n, j)] = -q[(i, j)];
            h[(i + n, j + n)] = -a[(j, i)];
        }
    }
    // Sign function by the scaled Newton iteration Z ← (Z/c + c Z⁻¹)/2.
    let mut z = h;
    let mut converged = false;
    for _ in 0..100 {
        let lu = z.clone().lu();
        let det = lu.determinant();
        let zi = lu
            .try_inverse()
            .ok_or_else(|| ControlError::Numerical("LQR: Hamiltonian has eigenvalues on the imaginary axis (not stabilisable/detectable)".into()))?;
        let c = if det.is_finite() && det != 0.0 {
            det.abs().powf(-1.0 / (2 * n) as f64)
        } else {
            1.0
        };
        let zn = (&z * c + &zi / c) * 0.5;
        let diff = (&zn - &z).norm() / zn.norm();
        z = zn;
        if diff < 1e-13 {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(ControlError::Numerical(
            "LQR: sign iteration did not converge".into(),
        ));
    }
    // [W12; W22 + I] X = −[W11 + I; W21], least squares.
    let mut lhs = DMatrix::<f64>::zeros(2 * n, n);
    let mut rhs = DMatrix::<f64>::zeros(2 * n, n);
    for i in 0..2 * n {
        for j in 0..n {
            lhs[(i, j)] = z[(i, j + n)] + if i == j + n { 1.0 } else { 0.0 };
            rhs[(i, j)] = -(z[(i, j)] + if i == j { 1.0 } else { 0.0 });
        }
    }
    let xs = lhs
        .svd(true, true)
        .solve(&rhs, 1e-14)
        .map_err(|e| ControlError::Numerical(format!("LQR: subspace solve failed: {e}")))?;
    let mut x = SMatrix::<f64, N, N>::from_fn(|i, j| 0.5 * (xs[(i, j)] + xs[(j, i)]));
    // Newton–Kleinman polish: (A − GX)'X⁺ + X⁺(A − GX) = −(Q + X G X).
    for _ in 0..4 {
        let ak = a - g * x;
        let qk = q + x * g * x;
        let xn = lyap(&ak, &qk)?;
        let done = (xn - x).norm() <= 1e-15 * xn.norm();
        x = xn;
        if done {
            break;
        }
    }
    Ok(x)
}

/// Solve A'X + XA + Q = 0 by the Kronecker form (small N only).
fn lyap<const N: usize>(
    a: &SMatrix<f64, N, N>,
    q: &SMatrix<f64, N, N>,
) -> Result<SMatrix<f64, N, N>, ControlError> {
    let n = N;
    let mut k = DMatrix::<f64>::zeros(n * n, n * n);
    // vec(A'X + XA) = (I ⊗ A' + A' ⊗ I) vec X (column-major vec).
    for i in 0..n {
        for j in 0..n {
            for l in 0..n {
                // (I ⊗ A'): block (j, j) is A'.
                k[(j * n + i, j * n + l)] += a[(l, i)];
                // (A' ⊗ I): block (j, l) is a[l][j] I.
                k[(j * n + i, l * n + i)] += a[(l, j)];
            }
        }
    }
    let rhs = DVector::<f64>::from_iterator(n * n, q.iter().map(|v| -v));
    let v = k
        .lu()
        .solve(&rhs)
        .ok_or_else(|| ControlError::Numerical("LQR: Lyapunov solve failed".into()))?;
    let x = SMatrix::<f64, N, N>::from_iterator(v.iter().copied());
    Ok((x + x.transpose()) * 0.5)
}

/// The LQR gain of the linear model with diagonal Q and R = r I.
pub fn lqr_gain(p: &Params, q_diag: &[f64; 8], r: f64) -> Result<(K28, M8), ControlError> {
    if q_diag.iter().any(|v| !v.is_finite() || *v < 0.0) {
        return Err(ControlError::config(
            "controller.lqr.q",
            format!("entries must be finite and >= 0, got {q_diag:?}"),
        ));
    }
    if !r.is_finite() || r <= 0.0 {
        return Err(ControlError::config(
            "controller.lqr.r",
            format!("must be finite and > 0, got {r}"),
        ));
    }
    let a = a_linear(p);
    let b = b_linear();
    let q = M8::from_diagonal(&SVector::<f64, 8>::from(*q_diag));
    let rm = SMatrix::<f64, 2, 2>::identity() * r;
    let x = care(&a, &b, &q, &rm)?;
    let k = b.transpose() * x / r;
    Ok((k, x))
}

/// LQR tracking controller.
#[derive(Debug, Clone)]
pub struct Lqr {
    params: Params,
    k: K28,
    compensate: bool,
    fade: FadeOffset,
}

impl Lqr {
    /// Build from the scenario's weights.
    pub fn new(c: &slosh_scenario::Lqr, params: &Params) -> Result<Self, ControlError> {
        let (k, _) = lqr_gain(params, &c.q, c.r)?;
        Ok(Self {
            params: *params,
            k,
            compensate: c.compensate,
            fade: FadeOffset::default(),
        })
    }

    /// The gain K in use (u = −K x).
    pub fn gain(&self) -> K28 {
        self.k
    }

    fn law(&self, est: &Estimate, r: &RefPoint) -> Input {
        let mut e = State::zeros();
        for i in 0..4 {
            e[i] = est.q1[i] - r.q[i];
            e[i + 4] = est.q2[i] - r.dq[i];
        }
        let mut u = r.u - self.k * e;
        if self.compensate {
            let d = est.q3 - f_q(&self.params, &est.q1, &est.q2);
            // −B⁺ d with B⁺ = ½[−I I] on the velocity rows of (4.2).
            u -= 0.5 * Input::new(d[2] - d[0], d[3] - d[1]);
        }
        u
    }
}

impl Controller for Lqr {
    fn step(&mut self, est: &Estimate, r: &RefPoint, dt: f64) -> Input {
        let u = self.law(est, r);
        self.fade.apply(u, dt)
    }
    fn init_bumpless(&mut self, offset: Input) {
        self.fade.start(offset);
    }
    fn name(&self) -> &'static str {
        "lqr"
    }
}

/// K of (4.3) as printed.
pub const K_43: [[f64; 8]; 2] = [
    [-31.1, 0.0, -9.8, 0.0, 2.2, 0.0, 3.1, 0.0],
    [0.0, -31.1, 0.0, -9.8, 0.0, 2.2, 0.0, 3.1],
];

/// What (4.3) corresponds to: the LQR gain with the state ordered
/// [x1, y1, ẋ1, ẏ1, x0, y0, ẋ0, ẏ0] (sloshing states first), the diagonal
/// Q applied in that order, and the weight `r` (R = 1 reproduces (4.3) to
/// its printed digits). Returned in that same reordered column order.
pub fn gain_sloshing_first(p: &Params, q_diag: &[f64; 8], r: f64) -> Result<K28, ControlError> {
    // New index i holds old state PERM[i].
    const PERM: [usize; 8] = [0, 1, 4, 5, 2, 3, 6, 7];
    let a = a_linear(p);
    let b = b_linear();
    let ap = M8::from_fn(|i, j| a[(PERM[i], PERM[j])]);
    let bp = M82::from_fn(|i, j| b[(PERM[i], j)]);
    let q = M8::from_diagonal(&SVector::<f64, 8>::from(*q_diag));
    let rm = SMatrix::<f64, 2, 2>::identity() * r;
    let x = care(&ap, &bp, &q, &rm)?;
    Ok(bp.transpose() * x / r)
}
