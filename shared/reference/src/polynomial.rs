//! Evaluation of the rest-to-rest polynomial (2.56) and of the via cubic
//! (2.59) with their derivatives: what a trajectory needs at run time (the
//! coefficients themselves are solved in `slosh-plan`).

/// Falling factorial n (n−1) ... (n−j+1) as f64 (1 for j = 0, 0 for j > n).
#[inline]
pub fn falling(n: usize, j: usize) -> f64 {
    if j > n {
        return 0.0;
    }
    (0..j).fold(1.0, |acc, i| acc * (n - i) as f64)
}

/// p(τ) of (2.56) and its first four τ-derivatives, for τ in [0, 1].
#[inline]
pub fn r2r_eval(alpha: &[f64], r: usize, tau: f64) -> [f64; 5] {
    let mut out = [0.0; 5];
    for (k, &a) in alpha.iter().enumerate() {
        let n = r + 2 + k;
        for (m, o) in out.iter_mut().enumerate() {
            if m <= n {
                *o += a * falling(n, m) * tau.powi((n - m) as i32);
            }
        }
    }
    out
}

/// g(s), g', g'', g''' of the via cubic.
#[inline]
pub fn via_eval(c: &[f64; 3], s: f64) -> [f64; 4] {
    [
        s * (c[0] + s * (c[1] + s * c[2])),
        c[0] + s * (2.0 * c[1] + 3.0 * c[2] * s),
        2.0 * c[1] + 6.0 * c[2] * s,
        6.0 * c[2],
    ]
}

/// Derivatives up to the 4th of g(p(t)) from those of p and g (Faà di Bruno).
#[inline]
pub fn compose4(g: &[f64; 4], p: &[f64; 5]) -> [f64; 5] {
    let (p1, p2, p3, p4) = (p[1], p[2], p[3], p[4]);
    [
        g[0],
        g[1] * p1,
        g[2] * p1 * p1 + g[1] * p2,
        g[3] * p1 * p1 * p1 + 3.0 * g[2] * p1 * p2 + g[1] * p3,
        // g'''' = 0 for a cubic.
        6.0 * g[3] * p1 * p1 * p2 + g[2] * (3.0 * p2 * p2 + 4.0 * p1 * p3) + g[1] * p4,
    ]
}
