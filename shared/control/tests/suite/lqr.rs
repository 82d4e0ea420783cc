//! Riccati solver and the (4.3) comparison.

use nalgebra::{Matrix2, SMatrix, SVector};
use slosh_control::lqr::{care, care_residual, gain_sloshing_first, lqr_gain, K_43};
use slosh_model::linear::{a_linear, b_linear};
use slosh_model::{ModelConfig, Params};

fn params() -> Params {
    Params::from_config(&ModelConfig::default()).unwrap()
}

const Q: [f64; 8] = [1000.0, 1000.0, 100.0, 100.0, 5.0, 5.0, 5.0, 5.0];

#[test]
fn are_residual_is_zero_and_k_stabilises() {
    let p = params();
    let (k, x) = lqr_gain(&p, &Q, 0.01).unwrap();
    let a = a_linear(&p);
    let b = b_linear();
    let q = SMatrix::<f64, 8, 8>::from_diagonal(&SVector::from(Q));
    let r = SMatrix::<f64, 2, 2>::identity() * 0.01;
    let res = care_residual(&a, &b, &q, &r, &x);
    assert!(res.norm() < 1e-10 * x.norm(), "residual {}", res.norm());
    assert!((x - x.transpose()).norm() < 1e-12 * x.norm());
    assert!(
        x.symmetric_eigenvalues().iter().all(|v| *v > 0.0),
        "X not positive definite"
    );
    assert!((a - b * k).complex_eigenvalues().iter().all(|e| e.re < 0.0));
}

#[test]
fn care_matches_the_double_integrator_closed_form() {
    // ẍ = u, Q = diag(q1, q2), R = r: K = [√(q1/r), √(q2/r + 2√(q1/r))].
    let a = Matrix2::new(0.0, 1.0, 0.0, 0.0);
    let b = SMatrix::<f64, 2, 1>::new(0.0, 1.0);
    for (q1, q2, r) in [(1.0, 1.0, 1.0), (100.0, 5.0, 0.01), (5.0, 5.0, 1.0)] {
        let x = care(
            &a,
            &b,
            &Matrix2::new(q1, 0.0, 0.0, q2),
            &SMatrix::<f64, 1, 1>::new(r),
        )
        .unwrap();
        let k = b.transpose() * x / r;
        let k1 = (q1 / r).sqrt();
        let k2 = (q2 / r + 2.0 * k1).sqrt();
        assert!(
            (k[0] - k1).abs() < 1e-9 * k1 && (k[1] - k2).abs() < 1e-9 * k2,
            "{k} vs {k1} {k2}"
        );
    }
}

#[test]
fn printed_k43_is_r1_with_sloshing_states_first() {
    let p = params();
    let (k, _) = lqr_gain(&p, &Q, 0.01).unwrap();
    let k43 = SMatrix::<f64, 2, 8>::from_fn(|i, j| K_43[i][j]);
    // (4.3) does not solve the stated problem, and is not stabilising there.
    assert!((k - k43).amax() > 10.0);
    let (a, b) = (a_linear(&p), b_linear());
    assert!((a - b * k43)
        .complex_eigenvalues()
        .iter()
        .any(|e| e.re > 0.0));
    // With R = 1 and the order [x1 y1 ẋ1 ẏ1 x0 y0 ẋ0 ẏ0] it is reproduced to
    // the printed digits (one decimal).
    let kr = gain_sloshing_first(&p, &Q, 1.0).unwrap();
    assert!((kr - k43).amax() < 0.05, "{kr}");
    // ... and R = 0.01 in that order is not it.
    let k2 = gain_sloshing_first(&p, &Q, 0.01).unwrap();
    assert!((k2 - k43).amax() > 5.0);
}

#[test]
fn refuses_bad_weights() {
    let p = params();
    assert!(lqr_gain(&p, &Q, -1.0).is_err());
    let mut q = Q;
    q[3] = f64::NAN;
    assert!(lqr_gain(&p, &q, 0.01)
        .unwrap_err()
        .to_string()
        .contains("controller.lqr.q"));
}

#[test]
fn disturbance_compensation_removes_the_offset_of_a_constant_input_disturbance() {
    use slosh_control::{Controller, Eso, PlantSim};
    use slosh_model::reference::Hold;
    use slosh_model::{Input, Reference, Q4};
    let s = slosh_scenario::Scenario::from_toml(
        "start = { x = 0.0, y = 0.0 }\ngoal = { x = 1.0, y = 0.0 }\n",
        "t",
    )
    .unwrap();
    let p = params();
    let w = Input::new(0.05, -0.03); // constant input-acceleration disturbance
    let d = Q4::new(w.x, w.y, -w.x, -w.y); // D = −J w
    let mut off = [0.0; 2];
    for (i, comp) in [false, true].into_iter().enumerate() {
        let cfg = slosh_scenario::Lqr {
            compensate: comp,
            ..Default::default()
        };
        let mut c = slosh_control::lqr::Lqr::new(&cfg, &p).unwrap();
        let mut plant = PlantSim::new(&s, &p);
        let mut eso = Eso::new(&s.eso, &p).unwrap();
        eso.reset(plant.measure());
        let r = Hold { x0: 0.0, y0: 0.0 };
        let mut u = Input::zeros();
        for k in 0..8000u64 {
            let e = eso.step(1e-3, plant.measure(), u);
            u = c.step(&e, &r.at(k as f64 * 1e-3), 1e-3);
            plant.step(u, d);
        }
        let x = plant.state();
        off[i] = x[2].hypot(x[3]);
    }
    // Without: u = −Kx balances w at x0 ≈ |w|/K_x0 (~0.5 mm); with: ≈ 0.
    assert!(off[0] > 2e-4, "uncompensated offset {}", off[0]);
    assert!(
        off[1] < 0.02 * off[0],
        "compensated offset {} vs {}",
        off[1],
        off[0]
    );
}
