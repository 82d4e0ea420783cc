//! Polynomial rest-to-rest transitions (2.56)-(2.58) and the via-point path
//! (2.59)-(2.61).

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use crate::PlanError;
pub use slosh_reference::polynomial::{compose4, falling, r2r_eval, via_eval};

/// Coefficients α_0..α_{r+1} of (2.56): p(τ) = τ^{r+2} Σ α_k τ^k goes from 0
/// to 1 with derivatives 1..r+1 zero at both ends. Solves A_r2r α = B_r2r
/// (2.57): row j is d^j/dτ^j of τ^{r+2+k} at τ = 1, (r+2+k)!/(r+2+k−j)!.
pub fn r2r_coefficients(r: usize) -> Result<Vec<f64>, PlanError> {
    if r == 0 || r > crate::trajectory::MAX_R2R_ORDER {
        return Err(PlanError::Invalid {
            field: "planner.r",
            reason: format!(
                "must be in 1..={}, got {r}",
                crate::trajectory::MAX_R2R_ORDER
            ),
        });
    }
    let n = r + 2;
    // Row j divided by j! (the same equations, entries become binomials
    // C(r+2+k, j)): far better conditioned than the factorial rows of (2.57).
    let a = DMatrix::from_fn(n, n, |j, k| falling(r + 2 + k, j) / falling(j, j));
    let mut b = DVector::zeros(n);
    b[0] = 1.0;
    let lu = a.clone().lu();
    let singular = || PlanError::Solver(format!("A_r2r of order r = {r} is singular"));
    let mut x = lu.solve(&b).ok_or_else(singular)?;
    // Iterative refinement with the residual accumulated exactly enough
    // (error-free products and compensated sums): the system is
    // ill-conditioned for larger r, plain refinement would stall.
    for _ in 0..3 {
        let res = DVector::from_fn(n, |j, _| {
            let mut terms = vec![b[j]];
            for k in 0..n {
                let p = -a[(j, k)] * x[k];
                terms.push(p);
                terms.push((-a[(j, k)]).mul_add(x[k], -p));
            }
            neumaier_sum(&terms)
        });
        x += lu.solve(&res).ok_or_else(singular)?;
    }
    Ok(x.iter().copied().collect())
}

/// Sum with Neumaier's compensation.
fn neumaier_sum(v: &[f64]) -> f64 {
    let (mut s, mut c) = (0.0f64, 0.0f64);
    for &x in v {
        let t = s + x;
        c += if s.abs() >= x.abs() {
            (s - t) + x
        } else {
            (x - t) + s
        };
        s = t;
    }
    s + c
}

/// The via-point path (2.59)-(2.61): z2 − y_i = g(s), s = (z1 − x_i)/(x_f − x_i),
/// g(s) = c0 s + c1 s² + c2 s³ (m), with g(1) = y_f − y_i, g(s_c) = y_c − y_i
/// and g'(s_c) = 0 at s_c = (x_c − x_i)/(x_f − x_i). Returns [c0, c1, c2].
///
/// Dividing g(s_c) = y_c − y_i by s_c gives the second row of (2.61):
/// the right-hand side is y_c^nor / x_c^nor (the thesis prints x_c^nor · y_c^nor: typo).
/// Written in metres rather than normalised by y_f − y_i so that y_f = y_i works.
pub fn via_cubic(start: [f64; 2], goal: [f64; 2], via: [f64; 2]) -> Result<[f64; 3], PlanError> {
    let dx = goal[0] - start[0];
    if dx.abs() < 1e-9 {
        return Err(PlanError::Invalid {
            field: "via",
            reason: "the via-point path z2 = f(z1) needs goal.x != start.x".into(),
        });
    }
    let sc = (via[0] - start[0]) / dx;
    if !(sc > 1e-6 && sc < 1.0 - 1e-6) {
        return Err(PlanError::Invalid {
            field: "via.x",
            reason: format!(
                "must lie strictly between start.x and goal.x, got {} (normalised {sc:.4})",
                via[0]
            ),
        });
    }
    // Rows as in (2.61), unknowns [c2, c1, c0].
    let a = Matrix3::new(
        1.0,
        1.0,
        1.0, //
        sc * sc,
        sc,
        1.0, //
        3.0 * sc * sc,
        2.0 * sc,
        1.0,
    );
    let b = Vector3::new(goal[1] - start[1], (via[1] - start[1]) / sc, 0.0);
    let c = a
        .lu()
        .solve(&b)
        .ok_or_else(|| PlanError::Solver("A_r2rcons singular".into()))?;
    Ok([c[2], c[1], c[0]])
}
