//! `slosh model`: the derived parameters, human and JSON.

use std::path::PathBuf;
use std::process::Command;

fn scenario(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy/scenarios")
        .join(name)
}

fn model(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_slosh"))
        .arg("model")
        .args(args)
        .output()
        .expect("run slosh");
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    (
        out.status.code().unwrap(),
        String::from_utf8(out.stdout).unwrap(),
    )
}

#[test]
fn table41_json_is_one_object_with_thesis_values() {
    let (code, out) = model(&[scenario("table41.toml").to_str().unwrap(), "--json"]);
    assert_eq!(code, 0);
    // Exactly one JSON value on stdout, and it is an object.
    let v: serde_json::Value = serde_json::from_str(&out).expect("one JSON value");
    let o = v.as_object().expect("an object");
    let f = |k: &str| {
        o.get(k)
            .and_then(|x| x.as_f64())
            .unwrap_or_else(|| panic!("no {k}"))
    };
    // (2.3) recomputed here: ω1² = g ξ11 / R · tanh(ξ11 h / R), Table 4.1 inputs.
    let (g, r, h, xi): (f64, f64, f64, f64) = (9.81, 0.05, 0.07, 1.841);
    let omega = (g * xi / r * (xi * h / r).tanh()).sqrt();
    assert!((f("omega1") - omega).abs() < 1e-12);
    // Table 4.1 prints 18.8968; its own inputs give 18.8960 (4 significant
    // digits agree; no standard ξ11 reproduces the 5th).
    assert_eq!(format!("{:.2}", f("omega1")), "18.90");
    assert!((f("omega1") - 18.8968).abs() < 1e-3);
    assert_eq!(f("zeta1"), 0.0042);
    // (2.4) recomputed: 2.89/π sqrt(ν / (R^1.5 g^0.5)).
    let z24 = 2.89 / std::f64::consts::PI * (1e-6 / (r.powf(1.5) * g.sqrt())).sqrt();
    assert!((f("zeta1_eq24") - z24).abs() < 1e-15);
    // (2.2): m1/m_F = 2R/(ξ h (ξ² − 1)) tanh(ξ h/R).
    let ratio = 2.0 * r / (xi * h * (xi * xi - 1.0)) * (xi * h / r).tanh();
    assert!((f("m1_over_mf") - ratio).abs() < 1e-14);
    assert!((f("m1") / f("m_f") - ratio).abs() < 1e-14);
    let m_f = 997.0 * std::f64::consts::PI * r * r * h;
    assert!((f("m_f") - m_f).abs() < 1e-12);
    assert!((f("beta") - omega.powi(4) / (g * g)).abs() < 1e-9);
    // (2.16): η̄ = ξ² h m1 / (m_F R) · r1.
    assert!((f("eta_gain") - xi * xi * h * ratio / r).abs() < 1e-12);
    assert!((f("alpha_over_r2") - 0.58 / (r * r)).abs() < 1e-9);
    assert!((f("eta_max_bound") - 0.07).abs() < 1e-12);
    assert!((f("natural_period_s") - 2.0 * std::f64::consts::PI / omega).abs() < 1e-12);
    assert!(f("damped_period_s") > f("natural_period_s"));
}

#[test]
fn table_output_lists_the_parameters() {
    let (code, out) = model(&[scenario("sec44.toml").to_str().unwrap()]);
    assert_eq!(code, 0);
    for key in [
        "omega1",
        "zeta1",
        "beta",
        "m1/m_F",
        "eta gain",
        "eta_max bound",
        "period",
    ] {
        assert!(out.contains(key), "{key} missing from\n{out}");
    }
    assert!(out.contains("18.895996"), "{out}");
}
