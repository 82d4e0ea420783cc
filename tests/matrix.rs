//! Every shipped scenario with every law under the default safety filter
//! (the CBF closed form), in `slosh sim` and through the five processes
//! (`slosh run --mode lockstep`): each run ends within its goal tolerance
//! and limits (exit 0, η̄ ≤ η̄max), and the stack's result equals the
//! in-process loop's bit for bit.
//!
//! One known exception, asserted as such so that a fix or a worse miss is
//! noticed: sec44 under SMC ends ~77 mm from its goal (docs/results.md,
//! "table41 under the default safety filter"): the filter's cut at the
//! via-point turn leaves SMC a container error its λ = 0.3 decays too
//! slowly for `loop.settle_s`.

use std::process::{Command, Output};
use std::time::Duration;

use serde_json::Value;
use slosh_integration::*;

const LAWS: [&str; 4] = ["tsmc", "smc", "lqr", "lmpc"];

/// (scenario, law): ends off its goal, the final error within these bounds (m).
const KNOWN_OFF: &[(&str, &str, f64, f64)] = &[("sec44", "smc", 0.05, 0.10)];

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

/// The run's JSON after checking its exit: 0, or for a known exception 3
/// with only the final error broken, inside its bounds.
fn judged(o: &Output, what: &str, known: Option<(f64, f64)>) -> Value {
    let v = match known {
        None => {
            let v = finished(o, &[]).unwrap_or_else(|| panic!("{what}: no JSON"));
            assert_eq!(o.status.code(), Some(0), "{what}: {}", v["violations"]);
            v
        }
        Some((lo, hi)) => {
            let v = finished(o, &["final_error"]).unwrap_or_else(|| panic!("{what}: no JSON"));
            assert_eq!(
                o.status.code(),
                Some(3),
                "{what}: known to end off; fixed? update KNOWN_OFF"
            );
            let e = f(&v["final_error"]);
            assert!(
                (lo..=hi).contains(&e),
                "{what}: final error {e} outside [{lo}, {hi}]"
            );
            v
        }
    };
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
    let mut known_seen = 0;
    for name in &names {
        let path = scenario(name).display().to_string();
        for law in LAWS {
            let known = KNOWN_OFF
                .iter()
                .find(|k| k.0 == name && k.1 == law)
                .map(|k| (k.2, k.3));
            known_seen += known.is_some() as usize;
            let what = format!("{name} {law}");
            let o = Command::new(bin("slosh"))
                .args(["sim", &path, "--controller", law, "--json"])
                .output()
                .expect("slosh sim runs");
            let sim = judged(&o, &format!("sim {what}"), known);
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
            let stack = judged(&o, &format!("lockstep {what}"), known);
            // The JSON round-trips f64 exactly: equal values are equal bits.
            assert_eq!(stack["cycles"], sim["steps"], "{what}: cycles");
            for k in ["x_final", "final_error", "max_eta", "indices"] {
                assert_eq!(stack[k], sim[k], "{what}: {k}");
            }
            assert_eq!(stack["cbf"], "closed-form", "{what}: the default filter");
        }
    }
    assert_eq!(
        known_seen,
        KNOWN_OFF.len(),
        "a known exception names no shipped run"
    );
}
