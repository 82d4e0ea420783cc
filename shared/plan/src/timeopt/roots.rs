//! Real roots of the quadratic and cubic polynomials a segment's limits
//! are (u quadratic, q̇0 cubic, |v|² quartic with a cubic derivative).

/// Real roots of c2 τ² + c1 τ + c0 in (lo, hi).
pub(super) fn quad_roots(c2: f64, c1: f64, c0: f64, lo: f64, hi: f64) -> Vec<f64> {
    let mut r = Vec::new();
    if c2.abs() < 1e-300 {
        if c1 != 0.0 {
            r.push(-c0 / c1);
        }
    } else {
        let disc = c1 * c1 - 4.0 * c2 * c0;
        if disc >= 0.0 {
            let sq = disc.sqrt();
            let qq = -0.5 * (c1 + c1.signum() * sq);
            if qq != 0.0 {
                r.push(qq / c2);
                r.push(c0 / qq);
            } else {
                r.push(0.0);
            }
        }
    }
    r.retain(|&x| x > lo && x < hi);
    r
}

/// Real roots of Σ c_i τ^i (degree ≤ 3) in (lo, hi): split at the roots of
/// the derivative, then bisect each monotone piece.
pub(super) fn cubic_roots(c: [f64; 4], lo: f64, hi: f64) -> Vec<f64> {
    let f = |x: f64| c[0] + x * (c[1] + x * (c[2] + x * c[3]));
    let mut knots = vec![lo];
    let mut crit = quad_roots(3.0 * c[3], 2.0 * c[2], c[1], lo, hi);
    crit.sort_by(f64::total_cmp);
    knots.extend(crit);
    knots.push(hi);
    let mut out = Vec::new();
    for w in knots.windows(2) {
        let (mut a, mut b) = (w[0], w[1]);
        let (mut fa, fb) = (f(a), f(b));
        if fa == 0.0 && a > lo {
            out.push(a);
            continue;
        }
        if fa * fb >= 0.0 {
            continue;
        }
        for _ in 0..100 {
            let mid = 0.5 * (a + b);
            let fm = f(mid);
            if (fm < 0.0) == (fa < 0.0) {
                a = mid;
                fa = fm;
            } else {
                b = mid;
            }
            if b - a <= 1e-15 * (hi - lo).max(1e-300) {
                break;
            }
        }
        out.push(0.5 * (a + b));
    }
    out
}

#[cfg(test)]
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cubic_roots_finds_all_three() {
        // (x − 0.1)(x − 0.5)(x − 0.8)
        let c = [-0.04, 0.53, -1.4, 1.0];
        let r = cubic_roots(c, 0.0, 1.0);
        assert_eq!(r.len(), 3);
        for (x, e) in r.iter().zip([0.1, 0.5, 0.8]) {
            assert!((x - e).abs() < 1e-12, "{x} vs {e}");
        }
    }
}
