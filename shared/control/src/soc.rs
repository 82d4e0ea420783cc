//! The second-order cone of dimension 3, K = {(t, p) : ‖p‖ ≤ t}, as the
//! LMPC's structured solvers use it: its Jordan algebra (product, division,
//! the J-norm), the longest step inside it, the Nesterov-Todd scaling of
//! [`crate::coneqp`], and the layout of the η̄ cones' maps p_j = b_j + G_j x
//! that [`crate::conenewton`] and the LMPC read (G_j: rows 2j, 2j + 1 of one
//! row-major matrix).

/// NT scaling of one cone: W = η W̄, W̄ from the scaling point a.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct NtScaling {
    eta: f64,
    a: [f64; 3],
}

impl NtScaling {
    /// W = I (the interior-point start).
    pub(crate) const IDENTITY: Self = Self {
        eta: 1.0,
        a: [1.0, 0.0, 0.0],
    };

    /// The scaling with W z = W⁻¹ s, for s and z in the cone's interior
    /// (None if either is not).
    pub(crate) fn of(s: &[f64; 3], z: &[f64; 3]) -> Option<Self> {
        let sn = jnorm(s);
        let zn = jnorm(z);
        if !(sn > 0.0 && zn > 0.0) {
            return None;
        }
        let sb = [s[0] / sn, s[1] / sn, s[2] / sn];
        let zb = [z[0] / zn, z[1] / zn, z[2] / zn];
        let gamma = (0.5 * (1.0 + sb[0] * zb[0] + sb[1] * zb[1] + sb[2] * zb[2])).sqrt();
        let a = [
            (sb[0] + zb[0]) / (2.0 * gamma),
            (sb[1] - zb[1]) / (2.0 * gamma),
            (sb[2] - zb[2]) / (2.0 * gamma),
        ];
        Some(Self {
            eta: (sn / zn).sqrt(),
            a,
        })
    }

    /// W v (or W⁻¹ v when `inv`).
    pub(crate) fn apply(&self, v: &[f64; 3], inv: bool) -> [f64; 3] {
        let a = self.a;
        let sgn = if inv { -1.0 } else { 1.0 };
        // W̄ = [a0, a1ᵀ; a1, I + a1a1ᵀ/(1+a0)], W̄⁻¹ = J W̄ J.
        let a1v = a[1] * v[1] + a[2] * v[2];
        let r0 = a[0] * v[0] + sgn * a1v;
        let k = sgn * v[0] + a1v / (1.0 + a[0]);
        let e = if inv { 1.0 / self.eta } else { self.eta };
        [e * r0, e * (v[1] + k * a[1]), e * (v[2] + k * a[2])]
    }
}

/// √(xᵀJx) for x in the cone's interior.
pub(crate) fn jnorm(x: &[f64; 3]) -> f64 {
    ((x[0] - x[1].hypot(x[2])) * (x[0] + x[1].hypot(x[2])))
        .max(0.0)
        .sqrt()
}

/// u ∘ v = (uᵀv, u₀v₁ + v₀u₁).
pub(crate) fn jordan(u: &[f64; 3], v: &[f64; 3]) -> [f64; 3] {
    [
        u[0] * v[0] + u[1] * v[1] + u[2] * v[2],
        u[0] * v[1] + v[0] * u[1],
        u[0] * v[2] + v[0] * u[2],
    ]
}

/// x with l ∘ x = w.
pub(crate) fn jordan_div(l: &[f64; 3], w: &[f64; 3]) -> [f64; 3] {
    let det = l[0] * l[0] - l[1] * l[1] - l[2] * l[2];
    let x0 = (l[0] * w[0] - l[1] * w[1] - l[2] * w[2]) / det;
    [x0, (w[1] - x0 * l[1]) / l[0], (w[2] - x0 * l[2]) / l[0]]
}

/// How far x is inside the cone, t − ‖p‖ (0: on its boundary).
pub(crate) fn margin(x: &[f64; 3]) -> f64 {
    x[0] - x[1].hypot(x[2])
}

/// Largest α ≤ 1 with x + αd in the cone (x in its interior).
pub(crate) fn max_step(x: &[f64; 3], d: &[f64; 3]) -> f64 {
    // (x0 + αd0)² − ‖x1 + αd1‖² = a α² + 2bα + c ≥ 0 and x0 + αd0 ≥ 0.
    let a = d[0] * d[0] - d[1] * d[1] - d[2] * d[2];
    let b = x[0] * d[0] - x[1] * d[1] - x[2] * d[2];
    let c = (x[0] * x[0] - x[1] * x[1] - x[2] * x[2]).max(0.0);
    let mut alpha = f64::INFINITY;
    if d[0] < 0.0 {
        alpha = -x[0] / d[0];
    }
    // Smallest positive root of aα² + 2bα + c.
    let root = if a.abs() < 1e-300 {
        if b < 0.0 {
            -c / (2.0 * b)
        } else {
            f64::INFINITY
        }
    } else {
        let disc = b * b - a * c;
        if disc < 0.0 {
            f64::INFINITY // no real root: the quadratic keeps c's sign
        } else {
            let sq = disc.sqrt();
            // Roots (−b ± √disc)/a, computed without cancellation.
            let qq = -(b + b.signum() * sq);
            let (r1, r2) = (qq / a, if qq != 0.0 { c / qq } else { f64::INFINITY });
            let mut best = f64::INFINITY;
            for r in [r1, r2] {
                if r > 0.0 && r < best {
                    best = r;
                }
            }
            best
        }
    };
    alpha.min(root).min(1.0)
}

/// G_j of the cone maps p_j = b_j + G_j x: rows 2j and 2j + 1 of `gp`
/// (row-major, n columns).
pub(crate) fn map_rows(gp: &[f64], n: usize, j: usize) -> (&[f64], &[f64]) {
    (
        &gp[2 * j * n..(2 * j + 1) * n],
        &gp[(2 * j + 1) * n..(2 * j + 2) * n],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scaling_maps_z_and_s_to_the_same_point() {
        let s = [2.0, 0.3, -1.1];
        let z = [1.5, -0.7, 0.4];
        let sc = NtScaling::of(&s, &z).unwrap();
        let wz = sc.apply(&z, false);
        let winv_s = sc.apply(&s, true);
        for c in 0..3 {
            assert!((wz[c] - winv_s[c]).abs() < 1e-12, "{wz:?} vs {winv_s:?}");
        }
        let back = sc.apply(&sc.apply(&[0.3, -0.2, 0.9], true), false);
        for (c, v) in [0.3, -0.2, 0.9].iter().enumerate() {
            assert!((back[c] - v).abs() < 1e-12);
        }
    }

    #[test]
    fn jordan_division_inverts_the_product() {
        let l = [2.0, 0.5, -0.8];
        let x = [0.7, -0.1, 0.3];
        let back = jordan_div(&l, &jordan(&l, &x));
        for c in 0..3 {
            assert!((back[c] - x[c]).abs() < 1e-12, "{back:?} vs {x:?}");
        }
    }

    #[test]
    fn the_step_stops_on_the_boundary() {
        // From (2, 0, 0) along (−2, 2, 0): t = 2 − 2α meets ‖p‖ = 2α at α = ½.
        let a = max_step(&[2.0, 0.0, 0.0], &[-2.0, 2.0, 0.0]);
        assert!((a - 0.5).abs() < 1e-15, "{a}");
        let x = [2.0 - 2.0 * a, 2.0 * a, 0.0];
        assert!(margin(&x).abs() < 1e-15);
        assert_eq!(max_step(&[1.0, 0.0, 0.0], &[1.0, 0.0, 0.0]), 1.0);
    }
}
