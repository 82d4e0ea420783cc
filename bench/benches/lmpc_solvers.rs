//! The LMPC's per-cycle solve, today's cascade against the same cascade
//! without its dense cone interior point (Newton on the binding set, then
//! clarabel) and against clarabel alone (the implementation before the
//! structured solvers), side by side in one run: all three solve the same
//! problem every cycle of a sec43 and a sec44 closed loop (driven by the
//! full cascade's answer), timed in rotating order, so the machine's noise
//! falls on all alike.
//!
//! `cargo bench -p slosh-bench --bench lmpc_solvers` (REPS=k repeats every
//! run k times, default 3). Prints a table and one JSON object per row.

use std::time::Instant;

use hdrhistogram::Histogram;
use slosh_bench::scenario_path;
use slosh_control::lmpc::{Lmpc, LmpcSolver};
use slosh_control::plant::{actuator, PlantSim, WhiteNoise};
use slosh_control::{CbfFilter, CbfForm, Controller, Eso};
use slosh_model::{Params, Reference};
use slosh_plan::plan_scenario;
use slosh_scenario::Scenario;

fn main() {
    let reps = slosh_bench::reps(3);
    println!("LMPC per-cycle solve (us), {reps} run(s) per scenario, every solver every cycle");
    println!(
        "{:<6} {:<22} {:>8} {:>9} {:>9} {:>9} {:>9}",
        "scen", "solver", "cycles", "median", "p90", "p99", "max"
    );
    for name in ["sec43", "sec44"] {
        let s = Scenario::load(scenario_path(&format!("{name}.toml"))).expect("scenario loads");
        let p = Params::from_config(&s.model).expect("valid model");
        let plan = plan_scenario(&s).expect("plans");
        let r = &*plan.trajectory;
        let dt = 1.0 / s.loop_.rate_hz;
        let c = &s.controller;
        let labels = [
            "structured (new)",
            "without conic IPM",
            "clarabel only (old)",
        ];
        let kinds = [
            LmpcSolver::Fast,
            LmpcSolver::FastNoConic,
            LmpcSolver::Clarabel,
        ];
        let mut hs: Vec<Histogram<u64>> = kinds.iter().map(|_| slosh_bench::step_hist()).collect();
        // Largest |u| difference from the full cascade, per solver.
        let mut du = [0.0f64; 3];
        let mut stats = [None; 3];
        for rep in 0..reps {
            let mut laws: Vec<Lmpc> = kinds
                .iter()
                .map(|&k| {
                    let mut l = Lmpc::new(&c.lmpc, &c.smc, &s.limits, &p).expect("lmpc");
                    l.solver = k;
                    l
                })
                .collect();
            let mut plant = PlantSim::new(&s, &p);
            let mut eso = Eso::new(&s.eso, &p).expect("eso");
            eso.reset(plant.measure());
            let mut cbf = CbfFilter::new(CbfForm::ClosedForm, &s.cbf, &s.limits, &p)
                .expect("cbf")
                .with_eso(s.cbf.robust, &s.eso, dt);
            let mut noise =
                WhiteNoise::new(&s.disturbance, s.loop_.rate_hz, 1 + rep as u64).expect("noise");
            let mut u_prev = slosh_model::Input::zeros();
            let n = slosh_control::sim::run_steps(&s, r.duration());
            for k in 0..n {
                let est = eso.step(dt, plant.measure(), u_prev);
                let rp = r.at(k as f64 * dt);
                let mut us = [slosh_model::Input::zeros(); 3];
                // Rotate which solver goes first (cache warmth).
                for j in 0..3 {
                    let i = (j + k) % 3;
                    let t0 = Instant::now();
                    us[i] = laws[i].step(&est, &rp, dt);
                    let _ = hs[i].record(t0.elapsed().as_nanos().max(1) as u64);
                }
                let u = us[0];
                for i in 1..3 {
                    du[i] = du[i].max((us[i] - u).amax());
                }
                let o = cbf.filter(u, &est);
                plant.step(o.u, noise.sample(k as u64));
                u_prev = actuator(o.u, s.limits.u_hard());
            }
            for (i, l) in laws.iter().enumerate() {
                stats[i] = slosh_control::SolverStats::sum(stats[i], l.solver_stats());
            }
        }
        for (i, (label, h)) in labels.iter().zip(&hs).enumerate() {
            let us = |q: f64| h.value_at_quantile(q) as f64 / 1e3;
            println!(
                "{name:<6} {label:<22} {:>8} {:>9.2} {:>9.2} {:>9.2} {:>9.2}",
                h.len(),
                us(0.5),
                us(0.9),
                us(0.99),
                h.max() as f64 / 1e3
            );
            let st = stats[i].unwrap_or_default();
            println!(
                "{{\"bench\":\"lmpc_solvers\",\"scenario\":\"{name}\",\"solver\":\"{label}\",\"n\":{},\"median_us\":{:.3},\"p90_us\":{:.3},\"p99_us\":{:.3},\"max_us\":{:.3},\"conic_solves\":{},\"clarabel_solves\":{},\"max_du_vs_new\":{:.3e}}}",
                h.len(),
                us(0.5),
                us(0.9),
                us(0.99),
                h.max() as f64 / 1e3,
                st.conic_solves,
                st.clarabel_solves,
                du[i]
            );
        }
        let q = |h: &Histogram<u64>, f: f64| h.value_at_quantile(f) as f64;
        for (i, what) in [(1, "without-IPM/new"), (2, "old/new")] {
            println!(
                "{name:<6} ratio {what}: median {:.2}x, p90 {:.2}x, p99 {:.2}x, p99.9 {:.2}x, max {:.2}x",
                q(&hs[i], 0.5) / q(&hs[0], 0.5),
                q(&hs[i], 0.9) / q(&hs[0], 0.9),
                q(&hs[i], 0.99) / q(&hs[0], 0.99),
                q(&hs[i], 0.999) / q(&hs[0], 0.999),
                hs[i].max() as f64 / hs[0].max() as f64
            );
        }
    }
}
