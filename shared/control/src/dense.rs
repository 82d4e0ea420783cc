//! Dense linear algebra the structured QP solvers share ([`crate::boxqp`],
//! [`crate::conenewton`], [`crate::coneqp`]): Cholesky of the leading block
//! of a row-major matrix, in place, and the solve with its factor. Both work
//! on a leading m × m block of a matrix of row stride `ld`, so one buffer
//! serves every active set.

/// In-place Cholesky of the leading m × m block (lower triangle, row stride
/// `ld`); false if not positive definite.
pub(crate) fn cholesky(l: &mut [f64], ld: usize, m: usize) -> bool {
    for i in 0..m {
        // Row i against the finished rows j < i (slices: no bounds checks
        // in the dot products).
        let (done, rest) = l.split_at_mut(i * ld);
        let ri = &mut rest[..=i];
        for j in 0..i {
            let rj = &done[j * ld..j * ld + j + 1];
            let dot: f64 = ri[..j].iter().zip(&rj[..j]).map(|(a, b)| a * b).sum();
            ri[j] = (ri[j] - dot) / rj[j];
        }
        let d = ri[i] - ri[..i].iter().map(|a| a * a).sum::<f64>();
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        ri[i] = d.sqrt();
    }
    true
}

/// Solve L Lᵀ y = b in place.
pub(crate) fn chol_solve(l: &[f64], ld: usize, m: usize, b: &mut [f64]) {
    let b = &mut b[..m];
    for i in 0..m {
        let row = &l[i * ld..i * ld + i + 1];
        let dot: f64 = row[..i].iter().zip(&b[..i]).map(|(a, c)| a * c).sum();
        b[i] = (b[i] - dot) / row[i];
    }
    for i in (0..m).rev() {
        let mut s = b[i];
        for k in i + 1..m {
            s -= l[k * ld + i] * b[k];
        }
        b[i] = s / l[i * ld + i];
    }
}
