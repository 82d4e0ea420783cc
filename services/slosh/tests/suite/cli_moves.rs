//! A scenario's moves on the command line (Section 4.2, sec42): `slosh sim`
//! reports each phase's end, `slosh compare` each phase's sloshing, `slosh
//! plan` each phase's plan; `slosh sim` and `slosh run` refuse `--retarget`
//! with them (exit 2, one line; tests/stack runs the stack on them).

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

fn slosh(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_slosh"))
        .args(args)
        .output()
        .expect("run slosh")
}

fn sec42() -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy/scenarios/sec42.toml")
        .display()
        .to_string()
}

fn json_ok(o: &Output) -> Value {
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("one JSON object")
}

fn one_line_error(o: &Output, parts: &[&str]) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "stderr: {err}");
    assert_eq!(err.lines().count(), 1, "not one line: {err:?}");
    for p in parts {
        assert!(err.contains(p), "{err:?} lacks {p:?}");
    }
}

#[test]
fn sim_reports_each_phase_and_compare_each_phase_of_sec42() {
    let path = sec42();
    let v = json_ok(&slosh(&["sim", &path, "--controller", "lqr", "--json"]));
    assert_eq!(v["violations"].as_array().map(Vec::len), Some(0), "{v}");
    assert_eq!(v["t_end"].as_f64(), Some(2.5));
    let pe = v["phase_errors"].as_array().expect("phase_errors");
    let at: Vec<_> = pe
        .iter()
        .map(|p| {
            (
                p["goal"][0].as_f64(),
                p["t_end"].as_f64(),
                p["t_eval"].as_f64(),
            )
        })
        .collect();
    assert_eq!(
        at,
        [
            (Some(0.8), Some(1.0), Some(1.5)),
            (Some(0.0), Some(2.5), Some(4.5))
        ]
    );
    let eta_max = v["eta_max"].as_f64().unwrap();
    for p in pe {
        assert!(p["error"].as_f64().unwrap() < 2e-3, "{p}");
        assert!(p["max_eta"].as_f64().unwrap() <= eta_max, "{p}");
    }
    // A single move reports no phases (as before).
    let one = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy/scenarios/sec41.toml")
        .display()
        .to_string();
    let c = json_ok(&slosh(&["compare", &one, "--json"]));
    assert!(c.get("phases").is_none(), "{c}");
    // Keys for machines, the report's names for people.
    assert_eq!(c["212"]["name"], "2-1-2", "{c}");
    let table = slosh(&["compare", &one]);
    let table = String::from_utf8_lossy(&table.stdout);
    for name in [
        "2-1-2",
        "ZV shaper",
        "ZVD shaper",
        "rest-to-rest",
        "time-optimal",
        "m/s²",
    ] {
        assert!(table.contains(name), "{name} missing: {table}");
    }

    let c = json_ok(&slosh(&["compare", &path, "--json"]));
    let phases = c["phases"].as_array().expect("phases");
    assert_eq!(phases.len(), 2);
    for p in phases {
        assert_eq!(
            p["v_212"].as_f64().map(|v| (v * 1e9).round() / 1e9),
            Some(0.9)
        );
        let m = &p["methods"];
        let res = |k: &str| m[k]["residual_eta_mm"].as_f64().unwrap();
        assert!(res("r2r") < res("212"), "{p}");
    }
    let text = slosh(&["compare", &path]);
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(text.contains("phase 2: (0.8, 0) -> (0, 0)"), "{text}");

    let p = json_ok(&slosh(&["plan", &path, "--json"]));
    let plans = p["phases"].as_array().expect("phases");
    let t0: Vec<_> = plans.iter().map(|x| x["t0"].as_f64()).collect();
    assert_eq!(t0, [Some(0.0), Some(1.5)]);
    assert!(plans.iter().all(|x| x["feasible"] == Value::Bool(true)));
}

#[test]
fn retargets_of_moves_are_refused_and_bad_moves_name_the_field() {
    let path = sec42();
    // Refused before anything starts (no process, no run directory).
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = slosh(&[
        "run",
        &path,
        "--controller",
        "lqr",
        "--retarget",
        "1,0@0.5",
        "--out",
        out.to_str().unwrap(),
    ]);
    one_line_error(&o, &["--retarget", "sec42.toml", "moves"]);
    assert!(!out.exists());
    let o = slosh(&["sim", &path, "--controller", "lqr", "--retarget", "1,0@0.5"]);
    one_line_error(&o, &["--retarget", "moves"]);
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "start = { x = 0.0, y = 0.0 }\n[[moves]]\ngoal = { x = 0.8, y = 0.0 }\ndwell_s = -1.0\n[[moves]]\ngoal = { x = 0.0, y = 0.0 }\n",
    )
    .unwrap();
    let o = slosh(&["sim", bad.to_str().unwrap(), "--controller", "lqr"]);
    one_line_error(&o, &["bad.toml: moves[0].dwell_s: must be >= 0"]);
}
