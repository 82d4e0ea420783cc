//! `--set field=value` on the command line: the run uses the overridden
//! scenario (it ends at the new goal), the JSON echoes the overrides, and a
//! bad override is one line naming it, exit 2.

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

fn sec43() -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy/scenarios/sec43.toml")
        .display()
        .to_string()
}

fn slosh(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_slosh"))
        .args(args)
        .output()
        .expect("run slosh")
}

/// `slosh sim sec43 --json --set goal=(0.5, 0.1) ARGS`, which must pass.
fn sim_json(args: &[&str]) -> Value {
    let file = sec43();
    let mut all = vec![
        "sim",
        file.as_str(),
        "--json",
        "--set",
        "goal={x = 0.5, y = 0.1}",
    ];
    all.extend(args);
    let o = slosh(&all);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("one JSON object")
}

#[test]
fn sim_with_a_new_goal_ends_there_and_echoes_the_override() {
    let v = sim_json(&["--controller", "tsmc"]);
    // sec43's own goal is (10, 2): the container ends at the override's.
    let (x, y) = (
        v["x_final"][2].as_f64().unwrap(),
        v["x_final"][3].as_f64().unwrap(),
    );
    assert!(
        (x - 0.5).abs() < 1e-3 && (y - 0.1).abs() < 1e-3,
        "ended at ({x}, {y})"
    );
    assert_eq!(v["set"], serde_json::json!(["goal={ x = 0.5, y = 0.1 }"]));
    // The human summary names the override beside the file.
    let o = slosh(&["plan", &sec43(), "--set", "goal={x = 0.5, y = 0.1}"]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let plain = slosh(&["plan", &sec43()]);
    assert_ne!(o.stdout, plain.stdout, "plan ignored the override");
}

#[test]
fn a_bad_override_is_one_line_naming_it_and_exit_2() {
    for (set, line) in [
        (
            "limits.eta_max=-1",
            "slosh: --set limits.eta_max=-1: limits.eta_max: must be > 0, got -1\n",
        ),
        (
            "loop.rate_hz=fast",
            "slosh: --set loop.rate_hz=\"fast\": loop.rate_hz: invalid type: string \"fast\", expected f64\n",
        ),
    ] {
        let file = sec43();
        for cmd in ["sim", "plan", "model", "gains"] {
            let mut args = vec![cmd, file.as_str(), "--set", set];
            if cmd == "sim" {
                args.extend(["--controller", "tsmc"]);
            }
            let o = slosh(&args);
            assert_eq!(o.status.code(), Some(2), "{cmd} --set {set}");
            assert!(o.stdout.is_empty(), "{cmd} printed a result");
            assert_eq!(String::from_utf8_lossy(&o.stderr), line, "{cmd} --set {set}");
        }
    }
}

#[test]
fn sim_uses_the_scenario_law_unless_told_otherwise() {
    let law = |args: &[&str]| sim_json(args)["controller"].as_str().unwrap().to_string();
    // Like `slosh run`: TSMC when nothing says, the scenario's law when it
    // names one, --controller over both.
    assert_eq!(law(&[]), "tsmc");
    assert_eq!(law(&["--set", "controller.law=lqr"]), "lqr");
    assert_eq!(
        law(&["--set", "controller.law=lqr", "--controller", "smc"]),
        "smc"
    );
    let o = slosh(&["sim", &sec43(), "--set", "controller.law=pid"]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        String::from_utf8_lossy(&o.stderr),
        "slosh: --set controller.law=\"pid\": controller.law: unknown controller 'pid', expected tsmc, smc, lqr or lmpc\n"
    );
}
