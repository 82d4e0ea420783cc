//! Time-optimal planner solve times: table41 (no obstacles) and sec43 (one
//! rectangle), N = 200 and N = 400, median and p90 over repeated solves.
//!
//! `cargo bench -p slosh-bench --bench plan_timeopt` (REPS=k to change the
//! repetitions, default 10). Times the stated problem (`timeopt::min_time`,
//! no true-η̄ guard) and, for N = 200, the whole `plan_scenario`.

use std::time::Instant;

use slosh_bench::{median_p90, scenario_path};
use slosh_model::Params;
use slosh_plan::timeopt::{self, ToOptions, ToProblem};
use slosh_plan::{plan_scenario, FlatModel};
use slosh_scenario::Scenario;

fn main() {
    let reps: usize = std::env::var("REPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10);
    println!("time-optimal solve, {reps} repetitions each (ms)");
    println!(
        "{:<10} {:>5} {:>10} {:>10} {:>10} {:>8} {:>12}",
        "scenario", "N", "median", "p90", "t_f (s)", "SOCPs", "obstacles"
    );
    for name in ["table41", "sec43"] {
        let base = Scenario::load(scenario_path(&format!("{name}.toml"))).expect("scenario loads");
        for n in [200usize, 400] {
            let mut s = base.clone();
            s.planner.segments = n;
            let params = Params::from_config(&s.model).expect("valid model");
            let model = FlatModel::from_params(&params);
            let prob =
                ToProblem::from_scenario(&s, &model, ToOptions::default()).expect("valid problem");
            let mut times = Vec::with_capacity(reps);
            let mut last = None;
            for _ in 0..reps {
                let t0 = Instant::now();
                let sol = timeopt::min_time(&prob).expect("solves");
                times.push(t0.elapsed().as_secs_f64() * 1e3);
                last = Some(sol);
            }
            let sol = last.expect("at least one repetition");
            let (med, p90) = median_p90(&times);
            println!(
                "{:<10} {:>5} {:>10.1} {:>10.1} {:>10.5} {:>8} {:>12}",
                name,
                n,
                med,
                p90,
                sol.t_f,
                sol.solves,
                s.obstacles.len()
            );
        }
    }
    println!("\nplan_scenario (stated problem + true-eta guard + dense checks), N = 200 (ms)");
    for name in ["table41", "sec43"] {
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
    }
}
