//! Per-cycle step times of the closed-loop algorithms: ESO, each controller,
//! each CBF form. Each law runs its own sec43 (time-optimal plan, white noise)
//! and sec44 (via-point rest-to-rest, noise + (4.4) mismatch) closed loop at
//! 1 kHz; every stage call is timed separately with `Instant` into an
//! hdrhistogram (ns). Both CBF forms are evaluated on the same nominal each
//! cycle (the closed form's output is applied, so the loops are identical).
//!
//! `cargo bench -p slosh-bench --bench control_step` (REPS=k repeats every
//! run k times, default 3). Prints a table and one JSON object per row.

use std::time::Instant;

use hdrhistogram::Histogram;
use slosh_bench::scenario_path;
use slosh_bench::step_hist;
use slosh_control::make_controller;
use slosh_control::stages::{make_eso, make_plant};
use slosh_control::{CbfFilter, CbfForm, Law};
use slosh_model::{Input, Params, Reference};
use slosh_plan::plan_scenario;
use slosh_scenario::{EsoKind, Scenario};

fn row(scn: &str, stage: &str, h: &Histogram<u64>) {
    let us = |q: f64| h.value_at_quantile(q) as f64 / 1e3;
    println!(
        "{scn:<6} {stage:<22} {:>9} {:>10.2} {:>10.2} {:>10.2} {:>10.2}",
        h.len(),
        us(0.5),
        us(0.99),
        us(0.999),
        h.max() as f64 / 1e3
    );
    println!(
        "{{\"bench\":\"control_step\",\"scenario\":\"{scn}\",\"stage\":\"{stage}\",\"n\":{},\"median_us\":{:.3},\"p99_us\":{:.3},\"p999_us\":{:.3},\"max_us\":{:.3}}}",
        h.len(),
        us(0.5),
        us(0.99),
        us(0.999),
        h.max() as f64 / 1e3
    );
}

fn main() {
    let reps = slosh_bench::reps(3);
    println!("per-cycle step times (us), {reps} run(s) per law and scenario, 1 kHz loop");
    println!(
        "{:<6} {:<22} {:>9} {:>10} {:>10} {:>10} {:>10}",
        "scen", "stage", "cycles", "median", "p99", "p99.9", "max"
    );
    for name in ["sec43", "sec44"] {
        let s = Scenario::load(scenario_path(&format!("{name}.toml"))).expect("scenario loads");
        let p = Params::from_config(&s.model).expect("valid model");
        let plan = plan_scenario(&s).expect("plans");
        let r = &*plan.trajectory;
        let dt = 1.0 / s.loop_.rate_hz;
        let n = slosh_control::sim::run_steps(&s, r.duration());
        let mut eso_h = step_hist();
        let mut neso_h = step_hist();
        let mut cf_h = step_hist();
        let mut qp_h = step_hist();
        let mut qp_active_h = step_hist();
        // LMPC cycles by the solver that answered (cone-free active set,
        // conic interior point, clarabel).
        let mut lmpc_path_h = [step_hist(), step_hist(), step_hist()];
        let mut ctl_h: Vec<(Law, Histogram<u64>)> =
            Law::ALL.iter().map(|l| (*l, step_hist())).collect();
        let mut s_neso = s.clone();
        s_neso.eso.kind = EsoKind::Nonlinear;
        for (law, h) in ctl_h.iter_mut() {
            for _ in 0..reps {
                let mut axis = make_plant(&s, s.disturbance.seed, r).expect("plant").axis;
                let mut eso = make_eso(&s).expect("observer");
                let mut controller = make_controller(*law, &s, &p).expect("law");
                let mut u_prev = Input::zeros();
                let mut neso = slosh_control::Eso::new(&s_neso.eso, &p).expect("neso");
                neso.reset(axis.plant.measure());
                let mk = |f| {
                    CbfFilter::new(f, &s.cbf, &s.limits, &p)
                        .expect("cbf")
                        .with_eso(s.cbf.robust, &s.eso, dt)
                };
                let mut cf = mk(CbfForm::ClosedForm);
                let mut qp = mk(CbfForm::Qp);
                for k in 0..n {
                    let t = k as f64 * dt;
                    let q = axis.plant.measure();
                    let t0 = Instant::now();
                    let est = eso.step(dt, q, u_prev);
                    let _ = eso_h.record(t0.elapsed().as_nanos().max(1) as u64);
                    let t0 = Instant::now();
                    let _ = std::hint::black_box(neso.step(dt, q, u_prev));
                    let _ = neso_h.record(t0.elapsed().as_nanos().max(1) as u64);
                    let rp = r.at(t);
                    let before = controller.solver_stats();
                    let t0 = Instant::now();
                    let u_nom = controller.step(&est, &rp, dt);
                    let el = t0.elapsed().as_nanos().max(1) as u64;
                    let _ = h.record(el);
                    if let (Some(b), Some(a)) = (before, controller.solver_stats()) {
                        let path = if a.clarabel_solves > b.clarabel_solves {
                            2
                        } else if a.conic_solves > b.conic_solves {
                            1
                        } else {
                            0
                        };
                        let _ = lmpc_path_h[path].record(el);
                    }
                    let t0 = Instant::now();
                    let o = cf.filter(u_nom, &est);
                    let _ = cf_h.record(t0.elapsed().as_nanos().max(1) as u64);
                    let before = qp.qp_stats().0;
                    let t0 = Instant::now();
                    let _ = std::hint::black_box(qp.filter(u_nom, &est));
                    let el = t0.elapsed().as_nanos().max(1) as u64;
                    let _ = qp_h.record(el);
                    if qp.qp_stats().0 > before {
                        let _ = qp_active_h.record(el);
                    }
                    let d = axis.noise.sample(k as u64);
                    axis.plant.step(o.u, d);
                    u_prev = o.u;
                }
            }
        }
        row(name, "eso (linear)", &eso_h);
        row(name, "eso (nonlinear)", &neso_h);
        for (law, h) in &ctl_h {
            row(name, law.name(), h);
        }
        for (path, h) in ["cone-free", "conic", "clarabel"].iter().zip(&lmpc_path_h) {
            row(name, &format!("lmpc ({path} cycles)"), h);
        }
        row(name, "cbf closed-form", &cf_h);
        row(name, "cbf qp (all)", &qp_h);
        row(name, "cbf qp (solved cycles)", &qp_active_h);
    }
}
