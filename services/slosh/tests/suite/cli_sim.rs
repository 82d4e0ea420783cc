//! `slosh sim --json` reports what the LMPC's per-cycle optimiser did:
//! every cycle's solve counted, failed solves (the saturated SMC law was
//! applied) and slack cycles reported, not silently absorbed.

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

fn sim(scenario: &str, law: &str) -> Value {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join(format!("../../deploy/scenarios/{scenario}.toml"));
    let o = Command::new(env!("CARGO_BIN_EXE_slosh"))
        .args([
            "sim",
            &path.display().to_string(),
            "--controller",
            law,
            "--json",
        ])
        .output()
        .expect("run slosh sim");
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("one JSON object")
}

#[test]
fn lmpc_solver_failures_and_slack_are_reported() {
    let v = sim("sec43", "lmpc");
    let steps = v["steps"].as_u64().unwrap();
    assert_eq!(
        v["lmpc_solves"].as_u64(),
        Some(steps),
        "one solve per cycle"
    );
    let failures = v["lmpc_failures"].as_u64().expect("lmpc_failures");
    let slack = v["slack_cycles"].as_u64().expect("slack_cycles");
    assert!(failures <= steps && slack <= steps);
    // sec44 drives the η̄ cones: the conic solver answers those cycles and
    // clarabel (almost) none.
    let v = sim("sec44", "lmpc");
    let conic = v["lmpc_conic_solves"].as_u64().expect("lmpc_conic_solves");
    let general = v["lmpc_clarabel_solves"]
        .as_u64()
        .expect("lmpc_clarabel_solves");
    assert!(conic > 100, "conic solves {conic}");
    assert!(
        general * 100 <= conic,
        "clarabel {general} of conic {conic}"
    );
    // A law without an optimiser has nothing to report.
    let t = sim("sec43", "tsmc");
    for k in [
        "lmpc_solves",
        "lmpc_failures",
        "slack_cycles",
        "lmpc_conic_solves",
        "lmpc_clarabel_solves",
    ] {
        assert!(t[k].is_null(), "{k}: {}", t[k]);
    }
}
