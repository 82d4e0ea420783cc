//! Every shipped scenario with every law under the default safety filter
//! (the CBF closed form), in `slosh sim` and through the five processes
//! (`slosh run --mode lockstep`): each run ends within its goal tolerance
//! and limits (exit 0, η̄ ≤ η̄max), and the stack's result equals the
//! in-process loop's bit for bit.
//!
//! No exception: sec44 under SMC, once 77 mm off, arrives with the container
//! sliding slope its scenario sets (deploy/scenarios/sec44.toml).

use std::process::{Command, Output};
use std::time::Duration;

use serde_json::Value;
use slosh_integration::*;

const LAWS: [&str; 4] = ["tsmc", "smc", "lqr", "lmpc"];

fn shipped() -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(repo_root().join("deploy/scenarios"))
        .expect("deploy/scenarios")
        .filter_map(|e| {
            let p = e.ok()?.path();
            (p.extension()? == "toml").then(|| p.file_stem()?.to_str().map(String::from))?
        })
        .collect();
    names.sort();
    names
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// The run's JSON after checking that it exited 0 with η̄ ≤ η̄max.
fn judged(o: &Output, what: &str) -> Value {
    let v = finished(o, &[]).unwrap_or_else(|| panic!("{what}: no JSON"));
    assert_eq!(o.status.code(), Some(0), "{what}: {}", v["violations"]);
    assert!(
        f(&v["max_eta"]) <= f(&v["eta_max"]),
        "{what}: η̄ {} over {}",
        v["max_eta"],
        v["eta_max"]
    );
    v
}

#[test]
fn every_shipped_scenario_arrives_with_every_law_under_the_default_filter() {
    let _serial = serial();
    let names = shipped();
    assert!(names.len() >= 7, "scenarios: {names:?}");
    for name in &names {
        let path = scenario(name).display().to_string();
        for law in LAWS {
            let what = format!("{name} {law}");
            let o = Command::new(bin("slosh"))
                .args(["sim", &path, "--controller", law, "--json"])
                .output()
                .expect("slosh sim runs");
            let sim = judged(&o, &format!("sim {what}"));
            let tag = format!("mx-{name}-{law}");
            let o = wait_output(
                spawn_slosh_run(&[
                    &path,
                    "--mode",
                    "lockstep",
                    "--controller",
                    law,
                    "--run",
                    &run_name(&tag),
                    "--out",
                    &scratch(&tag).display().to_string(),
                    "--json",
                ]),
                Duration::from_secs(180),
                &what,
            );
            let stack = judged(&o, &format!("lockstep {what}"));
            // The JSON round-trips f64 exactly: equal values are equal bits.
            assert_eq!(stack["cycles"], sim["steps"], "{what}: cycles");
            for k in ["x_final", "final_error", "max_eta", "indices"] {
                assert_eq!(stack[k], sim[k], "{what}: {k}");
            }
            assert_eq!(stack["cbf"], "closed-form", "{what}: the default filter");
        }
    }
}
