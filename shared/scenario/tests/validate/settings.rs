//! The planner, observer, controller, CBF, disturbance and loop settings,
//! and values the code cannot carry out.

use super::*;

#[test]
fn planner_settings() {
    check(
        &with("[planner]\nsegments = 9"),
        "planner.segments",
        "[10, 2000]",
    );
    check(
        &with("[planner]\nsegments = 2001"),
        "planner.segments",
        "[10, 2000]",
    );
    Scenario::from_toml(&with("[planner]\nsegments = 10"), "t.toml").unwrap();
    check(&with("[planner]\nt_f = 0.0"), "planner.t_f", "> 0");
    check(
        &with("[planner]\nr = 0"),
        "planner.r",
        "must be in 1..=10, got 0",
    );
    check(&with("[planner]\nmargin = -0.01"), "planner.margin", ">= 0");
    for bad in ["-0.1", "0.9", "nan"] {
        check(
            &with(&format!("[planner]\neta_margin = {bad}")),
            "planner.eta_margin",
            "must be in [0, 0.9)",
        );
    }
    check(
        &with("[planner]\nmethod = \"rest-to-rest\""),
        "planner.t_f",
        "required",
    );
    let ok = with("[planner]\nmethod = \"rest-to-rest\"\nt_f = 4.0");
    assert_eq!(
        Scenario::from_toml(&ok, "t.toml").unwrap().planner.t_f,
        Some(4.0)
    );
}

#[test]
fn observer_must_be_hurwitz() {
    // s³ + σ1 s² + σ2 s + σ3 with σ1 σ2 = σ3 has roots ±i√σ2 (marginal): refused.
    check(
        &with("[eso]\nsigma = [2.0, 3.0, 6.0]"),
        "eso.sigma",
        "Hurwitz",
    );
    check(
        &with("[eso]\nsigma = [1.0, 2.0, 3.0]"),
        "eso.sigma",
        "Hurwitz",
    );
    Scenario::from_toml(&with("[eso]\nsigma = [2.0, 3.0, 5.9]"), "t.toml").unwrap();
    check(
        &with("[eso]\nsigma = [0.0, 3.0, 1.0]"),
        "eso.sigma[0]",
        "> 0",
    );
    check(&with("[eso]\ndelta = 0.0"), "eso.delta", "> 0");
}

/// Routh-Hurwitz for the cubic against the roots found numerically.
#[test]
fn hurwitz_rule_matches_roots() {
    for (s1, s2, s3) in [
        (50.0, 50.0, 100.0),
        (1.0, 2.0, 3.0),
        (3.0, 3.0, 1.0),
        (0.5, 8.0, 3.9),
    ] {
        let c = nalgebra::Matrix3::new(-s1, -s2, -s3, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
        let stable = c.complex_eigenvalues().iter().all(|z| z.re < 0.0);
        let text = with(&format!("[eso]\nsigma = [{s1:?}, {s2:?}, {s3:?}]"));
        assert_eq!(
            Scenario::from_toml(&text, "t.toml").is_ok(),
            stable,
            "{s1} {s2} {s3}"
        );
    }
}

#[test]
fn controller_cbf_disturbance_loop_faults() {
    check(
        &with("[controller.tsmc]\nalpha = 1.0"),
        "controller.tsmc.alpha",
        "(0, 1)",
    );
    check(
        &with("[controller.tsmc]\nk_s = [1.0, 1.0, 0.0, 1.0]"),
        "controller.tsmc.k_s[2]",
        "> 0",
    );
    check(
        &with("[controller.smc]\nmu2 = [1.0, -1.0, 1.0, 1.0]"),
        "controller.smc.mu2[1]",
        "> 0",
    );
    check(
        &with("[controller.lqr]\nr = 0.0"),
        "controller.lqr.r",
        "> 0",
    );
    check(
        &with("[controller.lmpc]\nhorizon = 0"),
        "controller.lmpc.horizon",
        ">= 1",
    );
    check(&with("[cbf]\nc_eps = -1e-4"), "cbf.c_eps", ">= 0");
    check(&with("[cbf]\nalpha = 0.0"), "cbf.alpha", "> 0");
    check(
        &with("[disturbance]\nsigma = -0.1"),
        "disturbance.sigma",
        ">= 0",
    );
    check(
        &with("[disturbance]\nband_hz = 0.0"),
        "disturbance.band_hz",
        "> 0",
    );
    check(
        &with("[loop]\nrate_hz = 5.0"),
        "loop.rate_hz",
        "[10, 20000]",
    );
    check(
        &with("[loop]\nrate_hz = 30000.0"),
        "loop.rate_hz",
        "[10, 20000]",
    );
    check(
        &with("[loop]\nplant_substeps = 0"),
        "loop.plant_substeps",
        "[1, 1000]",
    );
    check(
        &with("[faults]\ncontroller_timeout_cycles = 0"),
        "faults.controller_timeout_cycles",
        ">= 1",
    );
    check(
        &with("[faults]\non_controller_silent = { swap-to = \"pid\" }"),
        "faults.on_controller_silent",
        "tsmc",
    );
    let ok = with("[faults]\non_controller_silent = { swap-to = \"lqr\" }");
    Scenario::from_toml(&ok, "t.toml").unwrap();
    check(&top("name = \"a b\""), "name", "letters");
}

/// Values inside every type but beyond what the code can do (issue 23.2:
/// each aborted, panicked or hung before): refused in one line.
#[test]
fn values_the_code_cannot_carry_out_are_refused_before_anything_runs() {
    let r2r = "[planner]\nmethod = \"rest-to-rest\"\nt_f = 1e9";
    check(&with(r2r), "planner.t_f", "at most 600 s");
    check(
        &with("[loop]\nsettle_s = 1e300"),
        "loop.settle_s",
        "at most 600 s",
    );
    // The planner process refused it after every process had started.
    check(
        &with("[planner]\nr = 50"),
        "planner.r",
        "must be in 1..=10, got 50",
    );
    check(
        &with("[loop]\nplant_substeps = 1000000000"),
        "loop.plant_substeps",
        "[1, 1000]",
    );
    check(
        &with("[limits]\nu_max = [0.5, 0.5, 0.5]"),
        "limits.u_max",
        "invalid length 3, expected an array of 2 numbers",
    );
    check(
        &with("[limits]\nu_max = [0.5]"),
        "limits.u_max",
        "invalid length 1",
    );
    check(
        &with("[controller.tsmc]\nlambda = [1.0, 1.0, 1.0, 1.0, 1.0]"),
        "controller.tsmc.lambda",
        "expected an array of 4 numbers",
    );
    let many: String = (0..65)
        .map(|i| {
            let x = 20.0 + 2.0 * i as f64;
            format!("[[obstacles]]\nkind = \"rect\"\nx_min = {x}\nx_max = {}\ny_min = 10.0\ny_max = 11.0\n", x + 1.0)
        })
        .collect();
    check(&with(&many), "obstacles", "at most 64 obstacles, got 66");
    // A huge file is refused before it is read whole.
    let dir = std::env::temp_dir().join(format!("slosh-big-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let big = dir.join("big.toml");
    let mut text = with("");
    text.push_str(&format!("# {}\n", "x".repeat(2 << 20)));
    std::fs::write(&big, text).unwrap();
    let e = Scenario::load(&big).unwrap_err();
    assert_eq!(e.field, "(file)", "{e}");
    assert!(e.reason.contains("larger than 1024 KiB"), "{e}");
    let e = Scenario::load(std::path::Path::new("/dev/zero")).unwrap_err();
    assert!(e.reason.contains("larger than 1024 KiB"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_huge_or_tiny_number_is_shown_in_exponent_form() {
    let e = err(&with("[limits]\nu_max = [0.5, 0.5]\neta_max = 1e300"));
    let line = e.to_string();
    assert!(line.ends_with("got 1e300"), "{line}");
    let e = err(&with("[loop]\nsettle_s = -1e-300"));
    assert!(e.to_string().ends_with("got -1e-300"), "{e}");
    // Short ones are left as written.
    assert_eq!(
        slosh_scenario::short_numbers("got 0.0925 m at 12 s"),
        "got 0.0925 m at 12 s"
    );
}
