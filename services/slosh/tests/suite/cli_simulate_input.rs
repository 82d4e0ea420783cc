//! `slosh simulate-input`: CSV in, plant trajectory out, checked against
//! closed-form kinematics, the linear oscillator and an in-test RK4.

use std::path::{Path, PathBuf};
use std::process::Command;

use slosh_model::{Input, ModelConfig, Params, Plant, State, Q4};

fn scenario(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy/scenarios")
        .join(name)
}

const COLS: [&str; 10] = [
    "t", "x1", "y1", "x0", "y0", "dx1", "dy1", "dx0", "dy0", "eta",
];

/// Run simulate-input on `rows` (t, ux, uy); return the output rows.
fn simulate(dir: &Path, scen: &str, rows: &[(f64, f64, f64)], integ: &str) -> Vec<[f64; 10]> {
    let input = dir.join("u.csv");
    let mut text = String::from("t,ux,uy\n");
    for (t, ux, uy) in rows {
        text += &format!("{t:?},{ux:?},{uy:?}\n");
    }
    std::fs::write(&input, text).unwrap();
    let out = dir.join(format!("x_{integ}.csv"));
    let res = Command::new(env!("CARGO_BIN_EXE_slosh"))
        .arg("simulate-input")
        .arg(scenario(scen))
        .arg("--input")
        .arg(&input)
        .arg("--out")
        .arg(&out)
        .args(["--integrator", integ, "--json"])
        .output()
        .unwrap();
    assert_eq!(
        res.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&res.stdout).unwrap();
    assert_eq!(summary["rows"].as_u64(), Some(rows.len() as u64));
    let mut rd = csv::Reader::from_path(&out).unwrap();
    assert_eq!(rd.headers().unwrap().iter().collect::<Vec<_>>(), COLS);
    let v: Vec<[f64; 10]> = rd
        .records()
        .map(|r| {
            let r = r.unwrap();
            std::array::from_fn(|i| r[i].parse::<f64>().unwrap())
        })
        .collect();
    // Only the output itself is left in the directory (no temp files).
    let mut names: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.starts_with('.'))
        .collect();
    names.sort();
    assert!(names.is_empty(), "left behind: {names:?}");
    v
}

/// Classical RK4, written here independently of slosh_model::integrate.
fn rk4(plant: &Plant, u: Input, x: State, t: f64, h: f64) -> State {
    let d = Q4::zeros();
    let f = |t: f64, x: &State| plant.deriv(t, x, &u, &d);
    let k1 = f(t, &x);
    let k2 = f(t + h / 2.0, &(x + k1 * (h / 2.0)));
    let k3 = f(t + h / 2.0, &(x + k2 * (h / 2.0)));
    let k4 = f(t + h, &(x + k3 * h));
    x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
}

#[test]
fn constant_input_matches_kinematics_linear_oscillator_and_rk4() {
    let dir = tempfile::tempdir().unwrap();
    let (ux, uy) = (0.2, -0.1);
    let rows: Vec<_> = (0..=200).map(|k| (k as f64 * 0.01, ux, uy)).collect();
    let p = Params::from_config(&ModelConfig::default()).unwrap();
    let plant = Plant::new(p);
    // Reference run: in-test RK4 at 1e-4 s from rest at (0, 0).
    let mut reference = vec![State::zeros()];
    let mut x = State::zeros();
    for k in 0..200 {
        for j in 0..100 {
            x = rk4(
                &plant,
                Input::new(ux, uy),
                x,
                k as f64 * 0.01 + j as f64 * 1e-4,
                1e-4,
            );
        }
        reference.push(x);
    }
    let (w, z) = (p.omega1, p.zeta1);
    let wd = w * (1.0 - z * z).sqrt();
    for integ in ["rk4", "dp54"] {
        let out = simulate(dir.path(), "table41.toml", &rows, integ);
        assert_eq!(out.len(), rows.len());
        let (mut e_rk, mut e_lin): (f64, f64) = (0.0, 0.0);
        for (k, (r, xr)) in out.iter().zip(&reference).enumerate() {
            let t = rows[k].0;
            assert_eq!(r[0], t, "time column");
            // Container: x0 = ½ u t² exactly (RK4 and DP54 are exact on it).
            assert!((r[3] - 0.5 * ux * t * t).abs() < 1e-12, "{integ} x0 at {t}");
            assert!((r[4] - 0.5 * uy * t * t).abs() < 1e-12, "{integ} y0 at {t}");
            assert!((r[7] - ux * t).abs() < 1e-12 && (r[8] - uy * t).abs() < 1e-12);
            // Sloshing: the step response of s² + 2ζω s + ω² to −u, which the
            // nonlinear terms change by β r1² ~ 1e-3 of the amplitude here.
            let env = (-z * w * t).exp() * ((wd * t).cos() + z * w / wd * (wd * t).sin());
            let lin = [-ux / (w * w) * (1.0 - env), -uy / (w * w) * (1.0 - env)];
            e_lin = e_lin.max((r[1] - lin[0]).abs().max((r[2] - lin[1]).abs()));
            for i in 0..8 {
                e_rk = e_rk.max((r[i + 1] - xr[i]).abs());
            }
            let eta = p.eta_gain * r[1].hypot(r[2]);
            assert!((r[9] - eta).abs() < 1e-15, "eta column");
        }
        let amp = 2.0 * ux.hypot(uy) / (w * w);
        println!("{integ}: vs in-test RK4 {e_rk:.2e}, vs linear oscillator {e_lin:.2e} (amplitude {amp:.2e} m)");
        assert!(e_rk < 1e-10, "{integ} vs in-test RK4: {e_rk:e}");
        assert!(e_lin < 1e-2 * amp, "{integ} vs linear: {e_lin:e}");
        assert!(e_lin > 0.0);
    }
}

#[test]
fn input_is_linearly_interpolated_between_rows() {
    // ux ramps 0 -> 1 m/s² over one 1 s interval, then back to 0 over 0.5 s:
    // x0 = t³/6 at t = 1 and x0(1.5) = 1/6 + 0.5·0.5 + 0.5²·(½ − 1/6·0.5/0.5 ·…)
    // is found by integrating the piecewise-linear u exactly (below).
    let dir = tempfile::tempdir().unwrap();
    let rows = [(0.0, 0.0, 0.0), (1.0, 1.0, 0.0), (1.5, 0.0, -0.4)];
    // Exact: on [0,1] u = t: v = t²/2, x = t³/6. On [1,1.5] ux = 1 − 2s (s = t − 1):
    // v = ½ + s − s², x = 1/6 + s/2 + s²/2 − s³/3; uy = −0.8 s: y = −0.8 s³/6.
    let s: f64 = 0.5;
    let x_end = 1.0 / 6.0 + s / 2.0 + s * s / 2.0 - s.powi(3) / 3.0;
    let v_end = 0.5 + s - s * s;
    let y_end = -0.8 * s.powi(3) / 6.0;
    for integ in ["rk4", "dp54"] {
        let out = simulate(dir.path(), "table41.toml", &rows, integ);
        assert!(
            (out[1][3] - 1.0 / 6.0).abs() < 1e-12,
            "{integ}: {}",
            out[1][3]
        );
        assert!((out[1][7] - 0.5).abs() < 1e-12);
        assert!(
            (out[2][3] - x_end).abs() < 1e-12,
            "{integ}: {} vs {x_end}",
            out[2][3]
        );
        assert!((out[2][7] - v_end).abs() < 1e-12);
        assert!(
            (out[2][4] - y_end).abs() < 1e-12,
            "{integ}: {} vs {y_end}",
            out[2][4]
        );
    }
}

#[test]
fn mismatch_scenario_applies_eq_4_4() {
    // sec44 starts at (0, 3) with the (4.4) mismatch on: ẍ0 = (1 + 0.1 sin 50t) u,
    // so x0 = x_start + ½ u t² + 0.1 u (t/50 − sin(50 t)/2500).
    let dir = tempfile::tempdir().unwrap();
    let (ux, uy) = (0.3, 0.2);
    let rows: Vec<_> = (0..=100).map(|k| (k as f64 * 0.01, ux, uy)).collect();
    let out = simulate(dir.path(), "sec44.toml", &rows, "dp54");
    for r in &out {
        let t = r[0];
        let extra = |u: f64| 0.5 * u * t * t + 0.1 * u * (t / 50.0 - (50.0 * t).sin() / 2500.0);
        assert!(
            (r[3] - extra(ux)).abs() < 1e-10,
            "x0 at {t}: {} vs {}",
            r[3],
            extra(ux)
        );
        assert!((r[4] - (3.0 + extra(uy))).abs() < 1e-10, "y0 at {t}");
    }
    // And the two integrators agree on the nonlinear sloshing.
    let rk = simulate(dir.path(), "sec44.toml", &rows, "rk4");
    let worst = rk
        .iter()
        .zip(&out)
        .flat_map(|(a, b)| (1..9).map(move |i| (a[i] - b[i]).abs()))
        .fold(0.0, f64::max);
    println!("sec44 rk4 vs dp54: {worst:.2e}");
    assert!(worst < 1e-10, "rk4 vs dp54 {worst:e}");
}
