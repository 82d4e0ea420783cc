//! The flat map (2.39)-(2.43), (2.51)-(2.52) and the cubic inversion.

use crate::common;

use common::{assert_round_trip, lcg};

use slosh_model::{Input, Reference, State};
use slosh_plan::flat::nonlinear_residual;
use slosh_plan::r2r::r2r_coefficients;
use slosh_plan::sim::simulate_trajectory;
use slosh_plan::{FlatModel, Trajectory};

#[test]
fn cubic_inversion_is_the_inverse_everywhere() {
    let m = common::model();
    // From tiny to far beyond any physical sloshing (β x² up to ~1e4).
    for e in -12..=1 {
        for sgn in [-1.0, 1.0] {
            let x = sgn * 3.0 * 10f64.powi(e);
            let v = m.cubic(x);
            let back = m.cubic_inv(v);
            assert!(
                (back - x).abs() <= 1e-14 * x.abs().max(1e-300) * 4.0,
                "x = {x}: inverse gave {back}"
            );
        }
    }
    // Against bisection on the monotone cubic, an independent inversion.
    let mut s = 7u64;
    for _ in 0..200 {
        let v = 0.05 * lcg(&mut s);
        let (mut a, mut b) = (-1.0f64, 1.0f64);
        for _ in 0..200 {
            let c = 0.5 * (a + b);
            if m.cubic(c) < v {
                a = c;
            } else {
                b = c;
            }
        }
        assert!((m.cubic_inv(v) - 0.5 * (a + b)).abs() < 1e-15);
    }
    assert_eq!(m.cubic_inv(0.0), 0.0);
}

#[test]
fn flat_map_round_trips_state_to_z_to_state() {
    let m = common::model();
    let mut s = 11u64;
    for _ in 0..500 {
        let mut x = State::zeros();
        x[0] = 0.01 * lcg(&mut s);
        x[1] = 0.01 * lcg(&mut s);
        x[2] = 5.0 * lcg(&mut s);
        x[3] = 5.0 * lcg(&mut s);
        x[4] = 0.2 * lcg(&mut s);
        x[5] = 0.2 * lcg(&mut s);
        x[6] = 2.0 * lcg(&mut s);
        x[7] = 2.0 * lcg(&mut s);
        let u = Input::new(lcg(&mut s), lcg(&mut s));
        let r = assert_round_trip(&m, &x, &u);
        // ẍ1 from the flat map must satisfy (2.38) in v: v̈ + 2ζω v̇ + ω² v = −u.
        for a in 0..2 {
            let (x1, dx1, ddx1) = (x[a], x[4 + a], r.ddq[a]);
            let v = m.cubic(x1);
            let dv = m.cubic_slope(x1) * dx1;
            let ddv = m.cubic_slope(x1) * ddx1 + m.beta * x1 * dx1 * dx1;
            let lhs = ddv + 2.0 * m.zeta1 * m.omega1 * dv + m.omega1.powi(2) * v;
            assert!(
                (lhs + u[a]).abs() < 1e-10 * (1.0 + u[a].abs()),
                "(2.38) residual {}",
                lhs + u[a]
            );
        }
    }
}

#[test]
fn flat_map_matches_approximate_model_exactly() {
    // Integrate (2.38) under u_r of a via-point trajectory: it must reproduce
    // the planned v (hence x1 through the cubic) and q0, up to integrator error.
    let m = common::model();
    let alpha = r2r_coefficients(3).unwrap();
    let c = slosh_plan::r2r::via_cubic([0.0, 3.0], [10.0, 5.0], [3.0, 0.0]).unwrap();
    let tr = Trajectory::r2r(&m, [0.0, 3.0], [10.0, 5.0], 12.0, 3, &alpha, Some(c)).unwrap();
    let run = common::simulate_approx(&m, &tr, 1e-2);
    let mut peak_v = 0.0f64;
    let mut err_v = 0.0f64;
    let mut err_q = 0.0f64;
    for (t, y) in &run {
        let r = tr.at(*t);
        let v = [m.cubic(r.q[0]), m.cubic(r.q[1])];
        peak_v = peak_v.max(v[0].abs()).max(v[1].abs());
        err_v = err_v.max((y[0] - v[0]).abs()).max((y[1] - v[1]).abs());
        err_q = err_q.max((y[2] - r.q[2]).abs()).max((y[3] - r.q[3]).abs());
    }
    assert!(peak_v > 1e-4, "the test move must slosh: {peak_v}");
    assert!(err_v < 1e-8 * peak_v, "v error {err_v} vs peak {peak_v}");
    assert!(err_q < 1e-9, "q0 error {err_q}");
}

#[test]
fn v_bound_guarantees_eta_max_and_is_tight_on_the_diagonal() {
    let m = common::model();
    for eta_max in [0.0025, 0.01, 0.03] {
        let vb = m.v_bound(eta_max);
        let mut s = 3u64;
        let mut worst = 0.0f64;
        for i in 0..4000 {
            let th = std::f64::consts::TAU * i as f64 / 4000.0 + 1e-3 * lcg(&mut s);
            let (vx, vy) = (vb * th.cos(), vb * th.sin());
            let eta = m.eta_gain * m.cubic_inv(vx).hypot(m.cubic_inv(vy));
            worst = worst.max(eta);
            assert!(
                eta <= eta_max * (1.0 + 1e-12),
                "θ = {th}: η̄ = {eta} > {eta_max}"
            );
        }
        // Tight: on the diagonal the bound is reached.
        assert!(
            (worst - eta_max).abs() < 1e-9 * eta_max,
            "{worst} vs {eta_max}"
        );
        // The axis image r(1 + βr²/6) is not enough: it exceeds η̄max on the diagonal.
        let r = eta_max / m.eta_gain;
        let axis = m.cubic(r);
        let d = axis / 2f64.sqrt();
        let eta_diag = m.eta_gain * m.cubic_inv(d).hypot(m.cubic_inv(d));
        assert!(eta_diag > eta_max * (1.0 + 1e-5), "{eta_diag}");
    }
}

/// Relative size of the neglected term d1 along a straight r2r move scaled to
/// distance `d`: max |d1| / max |ω² v|, and the peak η̄.
fn residual_ratio(m: &FlatModel, d: f64, dir: [f64; 2]) -> (f64, f64) {
    let p = common::params();
    let alpha = r2r_coefficients(3).unwrap();
    let tr = Trajectory::r2r(
        m,
        [0.0, 0.0],
        [d * dir[0], d * dir[1]],
        3.0,
        3,
        &alpha,
        None,
    )
    .unwrap();
    let (mut dmax, mut vmax, mut eta) = (0.0f64, 0.0f64, 0.0f64);
    for i in 0..=3000 {
        let r = tr.at(i as f64 * 1e-3);
        let res = nonlinear_residual(&p, &r);
        dmax = dmax.max(res[0].hypot(res[1]));
        vmax = vmax.max(m.omega1.powi(2) * m.cubic(r.q[0]).hypot(m.cubic(r.q[1])));
        eta = eta.max(r.eta);
    }
    (dmax / vmax, eta)
}

#[test]
fn nonlinear_residual_is_of_order_eps_squared() {
    // ε = planned η̄ peak; halving the move halves ε. The neglected d1 of (2.37)
    // is cubic in the amplitude (x1, ẋ1, ẍ1 all ∝ ε), so relative to the
    // linear terms it is O(ε²): the ratio must quarter when ε halves.
    let m = common::model();
    for dir in [[1.0, 0.0], [0.8, 0.6]] {
        let mut prev: Option<(f64, f64)> = None;
        for d in [1.0, 0.5, 0.25, 0.125] {
            let (rel, eps) = residual_ratio(&m, d, dir);
            if let Some((pr, pe)) = prev {
                let q = pr / rel;
                println!("dir {dir:?}: ε {pe:.3e} → {eps:.3e}: relative residual {pr:.3e} → {rel:.3e}, ratio {q:.3}");
                assert!((eps / pe - 0.5).abs() < 0.01);
                assert!((q - 4.0).abs() < 0.15, "ratio {q}");
            }
            prev = Some((rel, eps));
        }
    }
}

#[test]
fn open_loop_error_on_the_nonlinear_plant_is_of_order_eps_squared() {
    // Same scaling, measured on the true plant: run u_r through (2.19) and
    // compare the sloshing coordinates with the plan.
    let p = common::params();
    let m = common::model();
    let alpha = r2r_coefficients(3).unwrap();
    let mut prev: Option<f64> = None;
    for d in [1.0, 0.5, 0.25] {
        let tr = Trajectory::r2r(&m, [0.0, 0.0], [0.8 * d, 0.6 * d], 3.0, 3, &alpha, None).unwrap();
        let run = simulate_trajectory(&p, &tr, 0.0, 1e-3).unwrap();
        let (mut err, mut amp) = (0.0f64, 0.0f64);
        for s in &run {
            let r = tr.at(s.t);
            err = err.max((s.x[0] - r.q[0]).hypot(s.x[1] - r.q[1]));
            amp = amp.max(r.q[0].hypot(r.q[1]));
        }
        let rel = err / amp;
        if let Some(pr) = prev {
            let q = pr / rel;
            println!("d {d}: relative open-loop error {rel:.3e}, ratio {q:.3}");
            assert!((q - 4.0).abs() < 0.4, "ratio {q}");
        }
        prev = Some(rel);
    }
}
