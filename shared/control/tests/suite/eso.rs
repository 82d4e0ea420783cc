//! Observer: Hurwitz check, pole placement of the discretisation, and the
//! δ-order of the estimation errors (3.18).
#![allow(clippy::needless_range_loop)]

use nalgebra::{Matrix3, Vector3};
use slosh_control::eso::check_hurwitz;
use slosh_control::{ControlError, Eso};
use slosh_model::{Input, ModelConfig, Params, Q4};
use slosh_scenario::{Eso as EsoCfg, EsoKind};

fn params() -> Params {
    Params::from_config(&ModelConfig::default()).unwrap()
}

#[test]
fn refuses_non_hurwitz_gains() {
    // p³ + p² + p + 2: σ1σ2 = 1 < σ3 = 2, a root with positive real part.
    let c = EsoCfg {
        sigma: [1.0, 1.0, 2.0],
        ..Default::default()
    };
    match Eso::new(&c, &params()) {
        Err(ControlError::Config { field, reason }) => {
            assert_eq!(field, "eso.sigma");
            assert!(reason.contains("Hurwitz"), "{reason}");
        }
        other => panic!("expected a config error, got {:?}", other.map(|_| ())),
    }
    assert!(check_hurwitz([50.0, -1.0, 100.0]).is_err());
    assert!(Eso::new(
        &EsoCfg {
            delta: 0.0,
            ..Default::default()
        },
        &params()
    )
    .is_err());
    // Cross-check the Routh condition against the eigenvalues of A (3.7).
    for s in [
        [50.0, 50.0, 100.0],
        [3.0, 3.0, 1.0],
        [1.0, 1.0, 0.99],
        [1.0, 1.0, 1.01],
        [2.0, 0.5, 1.5],
    ] {
        let a = Matrix3::new(-s[0], 1.0, 0.0, -s[1], 0.0, 1.0, -s[2], 0.0, 0.0);
        let stable = a.complex_eigenvalues().iter().all(|e| e.re < 0.0);
        assert_eq!(check_hurwitz(s).is_ok(), stable, "sigma {s:?}");
    }
}

#[test]
fn thesis_poles_and_discrete_gain() {
    let eso = Eso::new(&EsoCfg::default(), &params()).unwrap();
    let p = eso.poles();
    // Roots of p³ + 50p² + 50p + 100 over δ = 0.0005.
    for z in p {
        let s = z * 0.0005;
        let v = s * s * s + s * s * 50.0 + s * 50.0 + nalgebra::Complex::new(100.0, 0.0);
        assert!(v.norm() < 1e-6, "{z} is not a root: {v}");
    }
    assert!(p.iter().all(|z| z.re < 0.0));
    // The current observer's error matrix (I − L C)Φ has the poles exp(p T).
    for t in [1e-3, 1e-4, 2e-5] {
        let l = eso.discrete_gain(t);
        let phi = Matrix3::new(1.0, t, 0.5 * t * t, 0.0, 1.0, t, 0.0, 0.0, 1.0);
        let c = Vector3::new(1.0, 0.0, 0.0);
        let e = (Matrix3::identity() - l * c.transpose()) * phi;
        let mut got: Vec<_> = e.complex_eigenvalues().iter().copied().collect();
        let mut want: Vec<_> = p.iter().map(|z| (z * t).exp()).collect();
        let key = |z: &nalgebra::Complex<f64>| {
            (z.re * 1e9).round() as i64 * 1_000_000 + (z.im * 1e6).round() as i64
        };
        got.sort_by_key(key);
        want.sort_by_key(key);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).norm() < 1e-6, "T = {t}: pole {g} vs exp(pT) {w}");
        }
    }
}

/// Run the ESO on q(t) = A sin(ωt) per channel (u = 0, so q₃ = q̈ exactly)
/// sampled at dt; return the max errors of q̂₁, q̂₂, q̂₃ after the transient.
fn run_sine(delta: f64, kind: EsoKind, dt: f64) -> [f64; 3] {
    let cfg = EsoCfg {
        delta,
        kind,
        ..Default::default()
    };
    let mut eso = Eso::new(&cfg, &params()).unwrap();
    let amp = Q4::new(0.004, -0.003, 0.02, 0.01);
    let w = 6.0;
    let q = |t: f64| amp * (w * t).sin();
    let dq = |t: f64| amp * (w * (w * t).cos());
    let ddq = |t: f64| amp * (-w * w * (w * t).sin());
    eso.reset(q(0.0));
    let mut err = [0.0f64; 3];
    let n = (1.0 / dt) as usize;
    for k in 1..=n {
        let t = k as f64 * dt;
        let e = eso.step(dt, q(t), Input::zeros());
        if t > 0.5 {
            err[0] = err[0].max((e.q1 - q(t)).amax());
            err[1] = err[1].max((e.q2 - dq(t)).amax());
            err[2] = err[2].max((e.q3 - ddq(t)).amax());
        }
    }
    err
}

#[test]
fn errors_shrink_with_the_order_of_3_18() {
    // (3.18): ‖q_i − q̂_i‖ ≤ δ^{4−i} E, so halving δ divides the errors by
    // 8, 4, 2 (for a slowly varying ρ = q̇₃ the steady errors are exactly
    // ρδ³/σ₃, σ₁ρδ²/σ₃, σ₂ρδ/σ₃). Sampled finely so the discretisation is
    // negligible against the δ-effect.
    let dt = 2e-6;
    let d = [0.004, 0.002, 0.001];
    let e: Vec<[f64; 3]> = d
        .iter()
        .map(|&dl| run_sine(dl, EsoKind::Linear, dt))
        .collect();
    for i in 0..3 {
        let order = 3 - i as i32; // δ³, δ², δ¹
        for j in 0..2 {
            let slope = (e[j][i] / e[j + 1][i]).log2();
            assert!(
                (slope - order as f64).abs() < 0.25,
                "q̂{}: error {} -> {} when δ halves: slope {slope}, expected {order}",
                i + 1,
                e[j][i],
                e[j + 1][i]
            );
        }
    }
    // Absolute size against the steady-state formula for ρ = Aω³.
    let rho = 0.02 * 216.0;
    let pred3 = 50.0 * rho * 0.001 / 100.0;
    assert!(
        (e[2][2] / pred3 - 1.0).abs() < 0.2,
        "q̂3 error {} vs {pred3}",
        e[2][2]
    );
}

#[test]
fn nonlinear_eso_converges_and_matches_linear_for_small_errors() {
    let lin = run_sine(0.002, EsoKind::Linear, 1e-4);
    let non = run_sine(0.002, EsoKind::Nonlinear, 1e-4);
    // Both estimate the acceleration to a few percent of its amplitude 0.72 m/s².
    assert!(
        lin[2] < 0.03 && non[2] < 0.03,
        "linear {lin:?}, nonlinear {non:?}"
    );
    assert!(non[1] < 1e-3, "{non:?}");
}

#[test]
fn thesis_eso_at_1khz_tracks_a_moving_plant() {
    // The thesis gains at the 1 kHz loop rate (poles ≫ the sample rate are
    // why the observer is discretised by pole mapping): still converges.
    let e = run_sine(0.0005, EsoKind::Linear, 1e-3);
    assert!(e[0] < 1e-9 && e[1] < 1e-4 && e[2] < 0.05, "{e:?}");
}
