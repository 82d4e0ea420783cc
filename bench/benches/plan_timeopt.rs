//! Time-optimal planner solve times, today's settings against the previous
//! ones (clarabel with iterative refinement) side by side in one run, the
//! two alternated repetition by repetition; and CasADi/IPOPT on the same
//! Table 4.1 problem where Python's casadi is installed.
//!
//! `cargo bench -p slosh-bench --bench plan_timeopt` (REPS=k to change the
//! repetitions, default 10). Rows:
//! * `timeopt::min_time` (the stated problem, no true-η̄ guard), N = 200, on
//!   table41 with the limits at the nodes only and the per-axis flat output
//!   (the problem bench/scripts/casadi_table41.py solves), table41 as
//!   planned (between nodes, straight-line flat output) and sec43;
//! * the whole `plan_scenario` for table41, sec43 and sec44.

use std::process::Command;
use std::time::Instant;

use slosh_bench::{median_p90, scenario_path};
use slosh_model::Params;
use slosh_plan::timeopt::{self, ToOptions, ToProblem};
use slosh_plan::{plan_scenario, FlatModel};
use slosh_scenario::{LineFlatOutput, Scenario};

fn problem(name: &str, nodes_only: bool, refine: bool) -> ToProblem {
    let mut s = Scenario::load(scenario_path(&format!("{name}.toml"))).expect("scenario loads");
    if nodes_only {
        s.planner.line_flat_output = LineFlatOutput::Off;
    }
    let params = Params::from_config(&s.model).expect("valid model");
    let model = FlatModel::from_params(&params).with_line(slosh_plan::line::direction(&s));
    let options = ToOptions {
        between_nodes: !nodes_only,
        refine,
        ..ToOptions::default()
    };
    ToProblem::from_scenario(&s, &model, options).expect("valid problem")
}

fn main() {
    let reps = slosh_bench::reps(10);
    println!("time-optimal solve, N = 200, {reps} repetitions each, alternated (ms)");
    println!(
        "{:<22} {:>9} {:>9} {:>9} {:>9} {:>7} {:>11} {:>6}",
        "problem", "new med", "new p90", "old med", "old p90", "old/new", "t_f (s)", "SOCPs"
    );
    let mut table41_nodes_ms = None;
    for (label, name, nodes_only) in [
        ("table41 nodes only", "table41", true),
        ("table41", "table41", false),
        ("sec43", "sec43", false),
    ] {
        let new = problem(name, nodes_only, false);
        let old = problem(name, nodes_only, true);
        let (mut tn, mut to) = (Vec::new(), Vec::new());
        let mut last = None;
        for _ in 0..reps {
            for (p, times) in [(&new, &mut tn), (&old, &mut to)] {
                let t0 = Instant::now();
                let sol = timeopt::min_time(p).expect("solves");
                times.push(t0.elapsed().as_secs_f64() * 1e3);
                last = Some(sol);
            }
        }
        let sol = last.expect("at least one repetition");
        let (nm, n9) = median_p90(&tn);
        let (om, o9) = median_p90(&to);
        if nodes_only {
            table41_nodes_ms = Some((nm, n9));
        }
        println!(
            "{label:<22} {nm:>9.1} {n9:>9.1} {om:>9.1} {o9:>9.1} {:>6.2}x {:>11.5} {:>6}",
            om / nm,
            sol.t_f,
            sol.solves
        );
        println!(
            "{{\"bench\":\"plan_timeopt\",\"problem\":\"{label}\",\"new_median_ms\":{nm:.2},\"new_p90_ms\":{n9:.2},\"old_median_ms\":{om:.2},\"old_p90_ms\":{o9:.2},\"t_f\":{:.6},\"socps\":{}}}",
            sol.t_f, sol.solves
        );
    }
    println!("\nplan_scenario (stated problem + true-eta guard + dense checks), N = 200 (ms)");
    for name in ["table41", "sec43", "sec44"] {
        let s = Scenario::load(scenario_path(&format!("{name}.toml"))).expect("scenario loads");
        let mut times = Vec::with_capacity(reps);
        let mut tf = 0.0;
        for _ in 0..reps {
            let t0 = Instant::now();
            let p = plan_scenario(&s).expect("plans");
            times.push(t0.elapsed().as_secs_f64() * 1e3);
            tf = p.t_f;
        }
        let (med, p90) = median_p90(&times);
        println!("{name:<10} median {med:>8.1}  p90 {p90:>8.1}  t_f {tf:.5} s");
        println!(
            "{{\"bench\":\"plan_scenario\",\"scenario\":\"{name}\",\"median_ms\":{med:.2},\"p90_ms\":{p90:.2},\"t_f\":{tf:.6}}}"
        );
    }
    // CasADi/IPOPT on the nodes-only Table 4.1 problem, if installed.
    let script = scenario_path("../../bench/scripts/casadi_table41.py");
    let out = Command::new("python3")
        .arg(&script)
        .args(["--json", "--repeats", &reps.min(10).to_string()])
        .output();
    match out {
        Ok(o) if o.status.success() => {
            let v: serde_json::Value =
                serde_json::from_slice(&o.stdout).expect("the script prints one JSON object");
            let (cm, c9) = (
                v["solve_ms_median"].as_f64().unwrap_or(f64::NAN),
                v["solve_ms_p90"].as_f64().unwrap_or(f64::NAN),
            );
            println!(
                "\nCasADi {} / IPOPT, table41 nodes only: solve median {cm:.1} ms, p90 {c9:.1} ms (NLP build {:.0} ms more), T* {:.6} s",
                v["casadi"].as_str().unwrap_or("?"),
                v["build_ms_median"].as_f64().unwrap_or(f64::NAN),
                v["t_star_s"].as_f64().unwrap_or(f64::NAN)
            );
            if let Some((nm, _)) = table41_nodes_ms {
                println!(
                    "ratio IPOPT / ours (medians, same problem): {:.2}x",
                    cm / nm
                );
            }
        }
        Ok(o) => println!(
            "\nCasADi/IPOPT not measured: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => println!("\nCasADi/IPOPT not measured: python3: {e}"),
    }
}
