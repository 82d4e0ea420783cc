//! The LMPC's per-cycle solve, today's solvers against clarabel alone (the
//! implementation before the structured solvers), side by side in one run:
//! both solve the same problem every cycle of a sec43 and a sec44 closed
//! loop (driven by the structured solvers' answer), timed alternately, so
//! the machine's noise falls on both alike.
//!
//! `cargo bench -p slosh-bench --bench lmpc_solvers` (REPS=k repeats every
//! run k times, default 3). Prints a table and one JSON object per row.

use std::time::Instant;

use hdrhistogram::Histogram;
use slosh_bench::scenario_path;
use slosh_control::lmpc::{Lmpc, LmpcSolver};
use slosh_control::sim::{actuator, PlantSim, WhiteNoise};
use slosh_control::{CbfFilter, CbfForm, Controller, Eso};
use slosh_model::{Params, Reference};
use slosh_plan::plan_scenario;
use slosh_scenario::Scenario;

fn main() {
    let reps = slosh_bench::reps(3);
    println!("LMPC per-cycle solve (us), {reps} run(s) per scenario, both solvers every cycle");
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
        let mut h_new = slosh_bench::step_hist();
        let mut h_old = slosh_bench::step_hist();
        for rep in 0..reps {
            let mut new = Lmpc::new(&c.lmpc, &c.smc, &s.limits, &p).expect("lmpc");
            let mut old = Lmpc::new(&c.lmpc, &c.smc, &s.limits, &p).expect("lmpc");
            old.solver = LmpcSolver::Clarabel;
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
                let time = |l: &mut Lmpc, h: &mut Histogram<u64>| {
                    let t0 = Instant::now();
                    let u = l.step(&est, &rp, dt);
                    let _ = h.record(t0.elapsed().as_nanos().max(1) as u64);
                    u
                };
                // Alternate which solver goes first (cache warmth).
                let u = if k % 2 == 0 {
                    let u = time(&mut new, &mut h_new);
                    time(&mut old, &mut h_old);
                    u
                } else {
                    time(&mut old, &mut h_old);
                    time(&mut new, &mut h_new)
                };
                let o = cbf.filter(u, &est);
                plant.step(o.u, noise.sample(k as u64));
                u_prev = actuator(o.u, s.limits.u_hard());
            }
        }
        for (label, h) in [
            ("structured (new)", &h_new),
            ("clarabel only (old)", &h_old),
        ] {
            let us = |q: f64| h.value_at_quantile(q) as f64 / 1e3;
            println!(
                "{name:<6} {label:<22} {:>8} {:>9.2} {:>9.2} {:>9.2} {:>9.2}",
                h.len(),
                us(0.5),
                us(0.9),
                us(0.99),
                h.max() as f64 / 1e3
            );
            println!(
                "{{\"bench\":\"lmpc_solvers\",\"scenario\":\"{name}\",\"solver\":\"{label}\",\"n\":{},\"median_us\":{:.3},\"p90_us\":{:.3},\"p99_us\":{:.3},\"max_us\":{:.3}}}",
                h.len(),
                us(0.5),
                us(0.9),
                us(0.99),
                h.max() as f64 / 1e3
            );
        }
        let q = |h: &Histogram<u64>, f: f64| h.value_at_quantile(f) as f64;
        println!(
            "{name:<6} ratio old/new: median {:.0}x, p99 {:.1}x, max {:.1}x",
            q(&h_old, 0.5) / q(&h_new, 0.5),
            q(&h_old, 0.99) / q(&h_new, 0.99),
            h_old.max() as f64 / h_new.max() as f64
        );
    }
}
