//! Rest-to-rest polynomials (2.56)-(2.58) and the via-point path (2.59)-(2.61).

use crate::common;

use slosh_model::Reference;
use slosh_plan::r2r::{r2r_coefficients, r2r_eval, via_cubic, via_eval};
use slosh_plan::{plan_scenario, Trajectory};

#[test]
fn r2r_coefficients_from_the_general_solver() {
    // r = 3: (2.58). r = 1, 2: the classic quintic and septic smooth steps
    // 10τ³ − 15τ⁴ + 6τ⁵ and 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷ (independent results).
    for (r, want) in [
        (1, vec![10.0, -15.0, 6.0]),
        (2, vec![35.0, -84.0, 70.0, -20.0]),
        (3, vec![126.0, -420.0, 540.0, -315.0, 70.0]),
    ] {
        let a = r2r_coefficients(r).unwrap();
        assert_eq!(a.len(), want.len());
        for (x, w) in a.iter().zip(&want) {
            assert!((x - w).abs() < 1e-9 * w.abs(), "r = {r}: {a:?}");
        }
    }
    // Any r against the closed form of the generalised smoothstep
    // S_N(τ) = τ^{N+1} Σ_k C(N+k, k) C(2N+1, N−k) (−τ)^k, N = r + 1, whose
    // derivatives 1..=N vanish at both ends (an independent derivation).
    let binom = |n: u64, k: u64| -> f64 {
        (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
    };
    for r in 1..=slosh_plan::trajectory::MAX_R2R_ORDER {
        let a = r2r_coefficients(r).unwrap();
        let nn = (r + 1) as u64;
        for (k, x) in a.iter().enumerate() {
            let k = k as u64;
            let want = if k.is_multiple_of(2) { 1.0 } else { -1.0 }
                * binom(nn + k, k)
                * binom(2 * nn + 1, nn - k);
            assert!(
                (x - want).abs() <= 1e-12 * want.abs(),
                "r = {r}, k = {k}: {x} vs {want}"
            );
        }
        let p1 = r2r_eval(&a, r, 1.0);
        assert!(
            (p1[0] - 1.0).abs() < 1e-12 && p1[1..=(r + 1).min(4)].iter().all(|d| d.abs() < 1e-6),
            "r = {r}: {p1:?}"
        );
    }
    assert!(r2r_coefficients(0).is_err());
}

#[test]
fn via_cubic_satisfies_2_59_and_the_thesis_4_5_does_not() {
    // Section 4.4: (0, 3) → (10, 5) through (3, 0).
    let (s, g, v) = ([0.0, 3.0], [10.0, 5.0], [3.0, 0.0]);
    let c = via_cubic(s, g, v).unwrap();
    let sc = 0.3;
    let at = via_eval(&c, sc);
    assert!((via_eval(&c, 0.0)[0]).abs() < 1e-14);
    assert!((via_eval(&c, 1.0)[0] - (g[1] - s[1])).abs() < 1e-12);
    assert!(
        (at[0] - (v[1] - s[1])).abs() < 1e-12,
        "passes the via point"
    );
    assert!(at[1].abs() < 1e-12, "dz2/dz1 = 0 there");
    // The thesis' (4.5): y = y_i + (y_f − y_i)(−5τ2 + 2τ2² + 4τ2³) misses both.
    let g45 = |t: f64| -5.0 * t + 2.0 * t * t + 4.0 * t * t * t;
    let dg45 = |t: f64| -5.0 + 4.0 * t + 12.0 * t * t;
    assert!((2.0 * g45(sc) - (v[1] - s[1])).abs() > 0.5);
    assert!(dg45(sc).abs() > 1.0);
    // (2.61) with the printed x_c·y_c in B_r2rcons would also miss the via point.
    let a = nalgebra::Matrix3::new(
        1.0,
        1.0,
        1.0,
        sc * sc,
        sc,
        1.0,
        3.0 * sc * sc,
        2.0 * sc,
        1.0,
    );
    let yn = (v[1] - s[1]) / (g[1] - s[1]);
    let bad = a
        .lu()
        .solve(&nalgebra::Vector3::new(1.0, sc * yn, 0.0))
        .unwrap();
    let gbad = sc * (bad[0] * sc * sc + bad[1] * sc + bad[2]);
    assert!((gbad - yn).abs() > 0.5, "{gbad} vs {yn}");
    // Invalid via points are refused.
    assert!(via_cubic(s, g, [-1.0, 0.0]).is_err());
    assert!(via_cubic(s, [0.0, 5.0], v).is_err());
}

/// Every derivative of z up to the 4th vanishes at both ends, and the
/// reference is at rest (velocities, sloshing, input zero) just inside.
fn assert_rest_ends(tr: &Trajectory) {
    let m = tr.model();
    for (t, p) in [(0.0, tr.start), (tr.t_f, tr.goal)] {
        let tin = if t == 0.0 { 1e-9 } else { tr.t_f - 1e-9 };
        let (zx, zy) = tr.flat_at(tin);
        for (a, z) in [zx, zy].iter().enumerate() {
            assert!((z[0] - p[a]).abs() < 1e-9, "z at {t}: {}", z[0]);
            for (k, d) in z.iter().enumerate().skip(1) {
                assert!(d.abs() < 1e-6, "z^({k}) at {t} = {d}");
            }
        }
        let r = m.ref_point(tin, &zx, &zy);
        assert!(
            r.dq.norm() < 1e-7 && r.u.norm() < 1e-6 && r.eta < 1e-9,
            "{r:?}"
        );
        // Outside [0, t_f] the reference holds the end points exactly.
        let out = tr.at(if t == 0.0 { -1.0 } else { tr.t_f + 1.0 });
        assert_eq!([out.q[2], out.q[3]], p);
        assert_eq!(out.u.norm() + out.dq.norm() + out.eta, 0.0);
    }
}

#[test]
fn r2r_planners_start_and_end_at_rest() {
    let m = common::model();
    for r in [3, 4] {
        let a = r2r_coefficients(r).unwrap();
        let tr = Trajectory::r2r(&m, [0.0, 0.0], [8.0, 6.0], 3.5, r, &a, None).unwrap();
        assert_rest_ends(&tr);
        let c = via_cubic([0.0, 3.0], [10.0, 5.0], [3.0, 0.0]).unwrap();
        let tr = Trajectory::r2r(&m, [0.0, 3.0], [10.0, 5.0], 6.0, r, &a, Some(c)).unwrap();
        assert_rest_ends(&tr);
    }
}

#[test]
fn straight_r2r_is_2_58_and_via_r2r_goes_through_the_via_point() {
    let m = common::model();
    let a = r2r_coefficients(3).unwrap();
    let tr = Trajectory::r2r(&m, [1.0, -2.0], [9.0, 4.0], 3.5, 3, &a, None).unwrap();
    for i in 0..=35 {
        let t = 0.1 * i as f64;
        let tau = t / 3.5;
        let poly = (126.0 - 420.0 * tau + 540.0 * tau * tau - 315.0 * tau.powi(3)
            + 70.0 * tau.powi(4))
            * tau.powi(5);
        let (zx, zy) = tr.flat_at(t);
        assert!((zx[0] - (1.0 + 8.0 * poly)).abs() < 1e-10);
        assert!((zy[0] - (-2.0 + 6.0 * poly)).abs() < 1e-10);
        // Velocity from (2.58) by the chain rule, against the planner's.
        let p1 = r2r_eval(&a, 3, tau)[1] / 3.5;
        assert!((zx[1] - 8.0 * p1).abs() < 1e-9);
    }
    // Via: the flat output passes (3, 0) with dz2/dz1 = 0 (z2' = 0 while z1' > 0).
    let c = via_cubic([0.0, 3.0], [10.0, 5.0], [3.0, 0.0]).unwrap();
    let tr = Trajectory::r2r(&m, [0.0, 3.0], [10.0, 5.0], 6.0, 3, &a, Some(c)).unwrap();
    let (mut lo, mut hi) = (0.0, 6.0);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if tr.flat_at(mid).0[0] < 3.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let (zx, zy) = tr.flat_at(lo);
    assert!(
        (zx[0] - 3.0).abs() < 1e-9 && zy[0].abs() < 1e-9,
        "{zx:?} {zy:?}"
    );
    assert!(zy[1].abs() < 1e-9 && zx[1] > 0.1);
    // Faà di Bruno: each derivative of z2 against a central difference of the one below.
    for t in [0.7, 2.1, 3.3, 5.2] {
        let h = 1e-5;
        let (zp, zm, z) = (tr.flat_at(t + h).1, tr.flat_at(t - h).1, tr.flat_at(t).1);
        for k in 1..5 {
            let fd = (zp[k - 1] - zm[k - 1]) / (2.0 * h);
            assert!(
                (z[k] - fd).abs() < 1e-6 * (1.0 + fd.abs()),
                "t {t}: z2^({k}) {} vs {fd}",
                z[k]
            );
        }
    }
}

#[test]
fn sec44_plan_is_the_via_path_and_is_reported_against_its_limits() {
    let s = common::scenario("sec44.toml");
    let p = plan_scenario(&s).unwrap();
    assert_eq!(p.method, "rest-to-rest-via");
    assert_eq!(Some(p.t_f), s.planner.t_f);
    assert_rest_ends(&p.trajectory);
    // The dense check reports what the limits say about this plan, whatever it is.
    let ok = p.peaks.eta <= s.limits.eta_max
        && p.peaks.u[0] <= s.limits.u_max[0]
        && p.peaks.u[1] <= s.limits.u_max[1]
        && p.min_clearance.is_some_and(|c| c >= 0.0);
    assert_eq!(p.feasible, ok);
    // The shipped via point keeps the path clear of the inflated rectangle,
    // while the plan's η̄ deliberately exceeds η̄ max (the CBF case of §4.4).
    assert!(p.min_clearance.unwrap() > 0.5, "{:?}", p.min_clearance);
    assert!(p.peaks.eta > s.limits.eta_max);
}
