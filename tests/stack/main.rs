//! The multi-process stack, end to end: these tests start the real binaries
//! (target/<profile>/slosh and slosh-*; `cargo build --workspace` first) and
//! check what they produce against the in-process simulator and /proc.
//! Grouped by what is checked: lockstep against the in-process loop,
//! realtime runs, the processes and their isolation, the command line.

mod cli;
mod lockstep;
mod processes;
mod realtime;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use slosh_control::sim;
use slosh_control::{CbfForm, Law};
use slosh_integration::*;
use slosh_scenario::Scenario;

fn sec43() -> String {
    scenario("sec43").display().to_string()
}

/// The in-process closed loop of `slosh sim` for the same settings.
fn in_process(law: Law, cbf: Option<CbfForm>) -> sim::SimResult {
    let s = Scenario::load(scenario("sec43")).expect("sec43 loads");
    let plan = slosh_plan::plan_scenario(&s).expect("sec43 plans");
    sim::run(&s, &*plan.trajectory, law, cbf, s.disturbance.seed).expect("sim runs")
}

/// The plant's per-cycle rows of a run (`--plant-rows`).
fn plant_rows(out: &std::path::Path) -> Vec<Value> {
    let text = std::fs::read_to_string(out.join("plant_rows.json")).expect("plant_rows.json");
    serde_json::from_str(&text).expect("rows parse")
}

/// Every realtime stage's loop called the allocator not once (its wait is
/// slosh_node::wait, its sends recycle their state: slosh_wire::variant).
fn assert_the_loop_allocates_nothing(out: &std::path::Path) {
    for file in ["plant.json", "eso.json", "controller-1.json", "safety.json"] {
        let text = std::fs::read_to_string(out.join(file)).expect(file);
        let v: Value = serde_json::from_str(&text).expect("report parses");
        assert!(v["cycles"].as_u64() > Some(0), "{file}: no cycles");
        assert_eq!(
            v["loop_allocations"].as_u64(),
            Some(0),
            "{file}: the loop allocated"
        );
    }
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// The stack's indices equal the in-process loop's bit for bit (the JSON
/// round-trips f64 exactly).
fn assert_indices_equal(run: &Value, i: &slosh_control::IndicesSummary) {
    for (axis, a) in [("x1", i.x1), ("y1", i.y1), ("x0", i.x0), ("y0", i.y0)] {
        for (k, v) in [
            ("ise", a.ise),
            ("itse", a.itse),
            ("iae", a.iae),
            ("itae", a.itae),
        ] {
            let got = f(&run["indices"][axis][k]);
            assert_eq!(
                got.to_bits(),
                v.to_bits(),
                "{axis}.{k}: stack {got:e} vs in-process {v:e}"
            );
        }
    }
    assert_eq!(f(&run["max_eta"]).to_bits(), i.max_eta.to_bits());
    assert_eq!(f(&run["final_error"]).to_bits(), i.final_error.to_bits());
}

fn sec42() -> String {
    scenario("sec42").display().to_string()
}

/// `slosh sim sec42 --controller lqr --json`: the binary's own result.
fn slosh_sim_sec42_lqr() -> Value {
    let o = Command::new(bin("slosh"))
        .args(["sim", &sec42(), "--controller", "lqr", "--json"])
        .output()
        .expect("slosh sim runs");
    finished(&o, &[]).expect("slosh sim printed JSON")
}

/// Every real-time process says whether it locked its memory, and why not
/// when it did not (`why`: the reason every one of them must give).
fn assert_memory_reported(r: &Value, why: Option<&str>) {
    for p in ["plant", "eso", "controller-1", "safety"] {
        let m = &r["memory"][p];
        let locked = m["memory_locked"].as_bool();
        assert!(locked.is_some(), "memory.{p}: {m}");
        match why {
            Some(w) => {
                assert_eq!(locked, Some(false), "memory.{p}: {m}");
                let e = m["memory_lock_error"].as_str().unwrap_or("");
                assert!(e.contains(w), "memory.{p}: {m}");
            }
            None if locked == Some(false) => {
                assert!(m["memory_lock_error"].is_string(), "memory.{p}: {m}")
            }
            None => assert!(m["memory_lock_error"].is_null(), "memory.{p}: {m}"),
        }
    }
}
