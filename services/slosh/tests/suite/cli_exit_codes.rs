//! Exit codes that mean something: 0 done and within every limit, 2 bad
//! input (one line), 3 done but a limit broken (the reasons in the JSON's
//! `violations` and on one stderr line).

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

fn slosh(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_slosh"))
        .args(args)
        .output()
        .expect("run slosh")
}

fn scenario(name: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join(format!("../../deploy/scenarios/{name}.toml"))
        .display()
        .to_string()
}

/// The JSON printed by a command that exited with `code`.
fn json_exiting(o: &Output, code: i32) -> Value {
    assert_eq!(
        o.status.code(),
        Some(code),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("one JSON object")
}

#[test]
fn sec44_without_the_cbf_breaks_eta_max_and_exits_3() {
    let o = slosh(&[
        "sim",
        &scenario("sec44"),
        "--controller",
        "tsmc",
        "--cbf",
        "none",
        "--json",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert_eq!(err.lines().count(), 1, "{err:?}");
    assert!(
        err.contains("limits broken") && err.contains("eta_max"),
        "{err}"
    );
    let v: Value = serde_json::from_slice(&o.stdout).expect("the result is printed too");
    assert_eq!(v["schema"], 1);
    let kinds: Vec<&str> = v["violations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["kind"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["eta"], "{}", v["violations"]);
    assert!(v["max_eta"].as_f64().unwrap() > v["eta_max"].as_f64().unwrap());
}

#[test]
fn the_default_cbf_keeps_sec44_within_its_limits_and_exits_0() {
    let o = slosh(&["sim", &scenario("sec44"), "--controller", "tsmc", "--json"]);
    let v = json_exiting(&o, 0);
    assert_eq!(v["cbf"], "closed-form");
    assert_eq!(v["violations"], serde_json::json!([]));
    assert!(v["max_eta"].as_f64().unwrap() <= v["eta_max"].as_f64().unwrap());
}

#[test]
fn a_final_error_beyond_the_tolerance_exits_3() {
    // The same sec43 move with a goal tolerance no controller meets.
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(scenario("sec43")).unwrap();
    let tight = if text.contains("[loop]") {
        text.replace("[loop]", "[loop]\ngoal_tolerance_m = 1e-12")
    } else {
        format!("{text}\n[loop]\ngoal_tolerance_m = 1e-12\n")
    };
    let p = dir.path().join("tight.toml");
    std::fs::write(&p, tight).unwrap();
    let o = slosh(&["sim", p.to_str().unwrap(), "--controller", "tsmc", "--json"]);
    assert_eq!(o.status.code(), Some(3));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        v["violations"][0]["kind"], "final_error",
        "{}",
        v["violations"]
    );
}

#[test]
fn a_bad_cbf_form_is_bad_input() {
    let o = slosh(&[
        "sim",
        &scenario("sec43"),
        "--controller",
        "tsmc",
        "--cbf",
        "maybe",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--cbf") && err.contains("none"), "{err}");
}

/// sec44 squeezed into 3 s: the rest-to-rest plan breaks η̄ max and u max.
fn infeasible(dir: &std::path::Path) -> String {
    let text = std::fs::read_to_string(scenario("sec44")).unwrap();
    let squeezed = text
        .replace("t_f = 9.0", "t_f = 3.0")
        .replace("allow_infeasible = true", "allow_infeasible = false");
    assert_ne!(text, squeezed, "sec44 no longer sets t_f = 9.0");
    let p = dir.join("squeezed.toml");
    std::fs::write(&p, squeezed).unwrap();
    p.display().to_string()
}

#[test]
fn an_infeasible_plan_exits_3_naming_the_limits() {
    let dir = tempfile::tempdir().unwrap();
    let p = infeasible(dir.path());
    let o = slosh(&["plan", &p, "--json"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(
        err.contains("plan infeasible") && err.contains("limits."),
        "{err}"
    );
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["feasible"], false);
    assert_eq!(v["violations"][0]["kind"], "plan");
}

#[test]
fn slosh_run_refuses_an_infeasible_plan_before_the_loop_starts() {
    let dir = tempfile::tempdir().unwrap();
    let p = infeasible(dir.path());
    let out = dir.path().join("out");
    let run = format!("infeasible-{}", std::process::id());
    let o = slosh(&[
        "run",
        &p,
        "--mode",
        "lockstep",
        "--run",
        &run,
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(
        err.contains("plan infeasible"),
        "the planner's reasons: {err}"
    );
    assert!(err.contains("--allow-infeasible"), "{err}");
    // No cycle ran: the plant wrote no statistics.
    assert!(!out.join("plant.json").exists());
}

#[test]
fn sim_reports_the_final_state_that_its_final_error_is_measured_on() {
    let scn = scenario("sec43");
    for extra in [&[][..], &["--kill", "3"][..]] {
        let mut args = vec!["sim", scn.as_str(), "--controller", "tsmc", "--json"];
        args.extend_from_slice(extra);
        let o = slosh(&args);
        let v = json_exiting(&o, 0);
        let x: Vec<f64> = v["x_final"]
            .as_array()
            .expect("x_final")
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(x.len(), 8);
        // sec43's goal is (10, 2); the state order is [x1 y1 x0 y0 ...].
        let e = ((x[2] - 10.0).powi(2) + (x[3] - 2.0).powi(2)).sqrt();
        let fe = v["final_error"].as_f64().unwrap();
        assert!(
            (e - fe).abs() < 1e-12,
            "{extra:?}: |x0 - goal| {e} vs final_error {fe}"
        );
    }
}

/// sec43 to (300, 3) at its 200 segments (0.53 s a segment, the sloshing
/// period 0.33 s): the time-optimal search fails, and the error says it is
/// planner.segments (exit 2) with a count that then plans. Before, exit 1
/// with "clarabel status NumericalError at T = 427 s". (To (300, 2) the same
/// 200 segments plan: the hint comes only with a failure.)
#[test]
fn a_long_move_on_too_few_segments_names_planner_segments_and_a_count_that_plans() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(scenario("sec43")).unwrap();
    let far = text.replace(
        "goal = { x = 10.0, y = 2.0 }",
        "goal = { x = 300.0, y = 3.0 }",
    );
    assert!(text != far, "sec43's goal is no longer (10, 2)");
    let p = dir.path().join("far.toml");
    std::fs::write(&p, &far).unwrap();
    let o = slosh(&["plan", &p.display().to_string()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err:?}");
    assert!(err.contains("planner.segments: 200 are too few"), "{err}");
    let wanted: usize = err
        .split("raise it to about ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count in {err}"));
    assert!((300..=2000).contains(&wanted), "{wanted}");
    let seg = far.replace("segments = 200", &format!("segments = {wanted}"));
    assert!(seg != far, "sec43 no longer sets segments = 200");
    std::fs::write(&p, seg).unwrap();
    let o = slosh(&["plan", &p.display().to_string(), "--json"]);
    let v = json_exiting(&o, 0);
    assert_eq!(v["feasible"], true);
}

/// A human summary ends with its verdict on stdout: PASS, or LIMITS BROKEN
/// and the reasons the stderr line gives.
#[test]
fn a_human_summary_ends_with_its_verdict() {
    let last = |o: &Output| {
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .last()
            .unwrap_or_default()
            .to_string()
    };
    let ok = slosh(&["sim", &scenario("sec44"), "--controller", "tsmc"]);
    assert_eq!(ok.status.code(), Some(0));
    assert_eq!(last(&ok), "verdict: PASS");
    let broken = slosh(&[
        "sim",
        &scenario("sec44"),
        "--controller",
        "tsmc",
        "--cbf",
        "none",
    ]);
    assert_eq!(broken.status.code(), Some(3));
    let err = String::from_utf8_lossy(&broken.stderr);
    let reasons = err
        .trim()
        .strip_prefix("slosh: limits broken: ")
        .expect("one reason line");
    assert_eq!(last(&broken), format!("verdict: LIMITS BROKEN: {reasons}"));
    let plan = slosh(&["plan", &scenario("sec43")]);
    assert_eq!(plan.status.code(), Some(0));
    assert_eq!(last(&plan), "verdict: PASS");
}
