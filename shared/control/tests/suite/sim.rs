//! Indices against closed forms, the white-noise generator, the plant stage.

use slosh_control::indices::Indices;
use slosh_control::plant::actuator;
use slosh_control::{PlantSim, WhiteNoise};
use slosh_model::{Input, ModelConfig, Params, RefPoint, State, Q4};

#[test]
fn indices_of_a_constant_error_match_their_integrals() {
    let p = Params::from_config(&ModelConfig::default()).unwrap();
    let (dt, t_end) = (1e-3, 2.0);
    let mut ix = Indices::new(&p, 0.01, 1.0, (1.0, 0.0), dt);
    let e = [0.001, -0.002, 0.03, 0.0];
    let n = (t_end / dt) as usize;
    let r = RefPoint::default();
    for k in 0..n {
        let t = k as f64 * dt;
        let mut x = State::zeros();
        for i in 0..4 {
            x[i] = e[i];
        }
        // η̄ above the limit for t in [0.5, 0.75): x1 large there.
        if (0.5..0.75).contains(&t) {
            x[0] = 0.01;
        }
        ix.push(t, &x, &r);
    }
    let s = ix.summary();
    // Rectangle rule on [0, T): ∫e² = e²T, ∫t e² = e²(T² − T dt)/2.
    let ise = |e: f64| e * e * t_end;
    let itse = |e: f64| e * e * (t_end * t_end - t_end * dt) / 2.0;
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1e-30);
    assert!(close(s.y1.ise, ise(e[1])) && close(s.y1.itse, itse(e[1])));
    assert!(
        close(s.x0.iae, 0.03 * t_end)
            && close(s.x0.itae, 0.03 * (t_end * t_end - t_end * dt) / 2.0)
    );
    assert_eq!(s.y0.ise, 0.0);
    assert!((s.violation_s - 0.25).abs() < 1.5 * dt, "{}", s.violation_s);
    assert!((s.max_eta - p.eta_gain * 0.01f64.hypot(-0.002)).abs() < 1e-15);
    // Residual: max η̄ for t ≥ t_f = 1 s only.
    assert!((s.residual_eta - p.eta_gain * 0.001f64.hypot(-0.002)).abs() < 1e-15);
    // Final error from the last state: container at (0.03, 0) vs goal (1, 0).
    assert!((s.final_error - 0.97).abs() < 1e-12);
}

#[test]
fn white_noise_is_seeded_held_and_random_access() {
    let d = slosh_scenario::Disturbance {
        sigma: 0.05,
        band_hz: 50.0,
        ..Default::default()
    };
    let mut a = WhiteNoise::new(&d, 1000.0, 3).unwrap();
    let mut b = WhiteNoise::new(&d, 1000.0, 3).unwrap();
    assert_eq!(a.hold_cycles(), 10);
    let fwd: Vec<Q4> = (0..20_000u64).map(|k| a.sample(k)).collect();
    let back: Vec<Q4> = (0..20_000u64).rev().map(|k| b.sample(k)).collect();
    assert!(fwd.iter().zip(back.iter().rev()).all(|(x, y)| x == y));
    // Held for 10 cycles, then a new value.
    assert!(fwd[..10].iter().all(|v| *v == fwd[0]) && fwd[10] != fwd[0]);
    // Input-matched: D = −J w = [w, −w].
    assert!(fwd.iter().all(|v| v[0] == -v[2] && v[1] == -v[3]));
    // Statistics of the 2000 held values: mean ≈ 0, std ≈ σ.
    let w: Vec<f64> = fwd.iter().step_by(10).flat_map(|v| [v[0], v[1]]).collect();
    let mean = w.iter().sum::<f64>() / w.len() as f64;
    let sd = (w.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / w.len() as f64).sqrt();
    assert!(
        mean.abs() < 4.0 * 0.05 / (w.len() as f64).sqrt(),
        "mean {mean}"
    );
    assert!((sd / 0.05 - 1.0).abs() < 0.05, "sd {sd}");
    let mut c = WhiteNoise::new(&d, 1000.0, 4).unwrap();
    assert_ne!(c.sample(0), fwd[0]);
    let off = slosh_scenario::Disturbance { sigma: 0.0, ..d };
    assert_eq!(
        WhiteNoise::new(&off, 1000.0, 3).unwrap().sample(5),
        Q4::zeros()
    );
    let bad = slosh_scenario::Disturbance { band_hz: 0.0, ..d };
    assert!(WhiteNoise::new(&bad, 1000.0, 3)
        .unwrap_err()
        .to_string()
        .contains("disturbance.band_hz"));
}

#[test]
fn plant_stage_saturates_and_integrates() {
    let s = slosh_scenario::Scenario::from_toml(
        "start = { x = 1.0, y = 2.0 }\ngoal = { x = 3.0, y = 2.0 }\n",
        "t",
    )
    .unwrap();
    let p = Params::from_config(&s.model).unwrap();
    assert_eq!(
        actuator(Input::new(f64::NAN, 9.0), 2.0),
        Input::new(0.0, 2.0)
    );
    let mut plant = PlantSim::new(&s, &p);
    assert_eq!(plant.measure(), Q4::new(0.0, 0.0, 1.0, 2.0));
    // Constant 0.1 m/s² on x for 1 s: x0 = 1 + 0.05, ẋ0 = 0.1 (container rows are exact).
    for _ in 0..1000 {
        plant.step(Input::new(0.1, 0.0), Q4::zeros());
    }
    let x = plant.state();
    assert!(
        (x[2] - 1.05).abs() < 1e-12 && (x[6] - 0.1).abs() < 1e-12,
        "{x}"
    );
    assert_eq!(plant.cycle(), 1000);
    // The liquid lags: x1 < 0 under positive acceleration (quasi-static −u/ω²).
    assert!(x[0] < 0.0 && x[0] > -2.0 * 0.1 / p.omega1.powi(2));
}
