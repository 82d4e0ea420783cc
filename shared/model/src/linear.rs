//! The linearised model (4.1)-(4.2) about the rest state,
//! state x = [q, q̇], input u = container acceleration.

use nalgebra::{SMatrix, SVector};

use crate::params::Params;

/// A_linear (8×8) of (4.2).
pub fn a_linear(p: &Params) -> SMatrix<f64, 8, 8> {
    let mut a = SMatrix::<f64, 8, 8>::zeros();
    for i in 0..4 {
        a[(i, i + 4)] = 1.0;
    }
    let w2 = p.omega1 * p.omega1;
    let c = 2.0 * p.omega1 * p.zeta1;
    a[(4, 0)] = -w2;
    a[(5, 1)] = -w2;
    a[(4, 4)] = -c;
    a[(5, 5)] = -c;
    a
}

/// B_linear (8×2) of (4.2).
pub fn b_linear() -> SMatrix<f64, 8, 2> {
    let mut b = SMatrix::<f64, 8, 2>::zeros();
    b[(4, 0)] = -1.0;
    b[(5, 1)] = -1.0;
    b[(6, 0)] = 1.0;
    b[(7, 1)] = 1.0;
    b
}

/// ẋ = A x + B u of the linear model.
pub fn linear_deriv(p: &Params, x: &SVector<f64, 8>, u: &SVector<f64, 2>) -> SVector<f64, 8> {
    a_linear(p) * x + b_linear() * u
}
