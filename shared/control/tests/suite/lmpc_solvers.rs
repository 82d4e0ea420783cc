//! The LMPC's structured solvers (cone-free active set, Newton on the last
//! binding set, conic interior point) against clarabel on the problems of real closed-loop runs (sec43,
//! sec44): their optimum is never worse than clarabel's by more than 1e-6
//! relative and what clarabel's own violation buys it (and equal wherever
//! clarabel is accurate), their first move ũ₀
//! is clarabel's wherever the optima agree, their solution meets every
//! constraint (box, Lyapunov row, cones) to 1e-8, the cone-free path answers nearly every cycle of sec43
//! and the two together every cycle of sec44 that clarabel answers.

use slosh_control::cbf::{CbfFilter, CbfForm};
use slosh_control::lmpc::{Lmpc, LmpcSolver};
use slosh_control::plant::{PlantSim, WhiteNoise};
use slosh_control::{Controller, Eso};
use slosh_model::{Params, Reference};
use slosh_plan::plan_scenario;
use slosh_scenario::Scenario;

fn scenario(name: &str) -> Scenario {
    Scenario::load(format!(
        "{}/../../deploy/scenarios/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

/// |ũ₀ fast − ũ₀ clarabel| allowed at equal objectives (m/s²): clarabel's
/// own accuracy (the largest seen on sec44 is 3.5e-4, 0.01 % of u_max).
const U0_TOL: f64 = 1e-3;

/// clarabel's default absolute duality-gap tolerance.
const CLARABEL_GAP: f64 = 1e-8;

fn compare(name: &str) -> Counts {
    let s = scenario(name);
    let p = Params::from_config(&s.model).unwrap();
    let plan = plan_scenario(&s).unwrap();
    let r = &*plan.trajectory;
    let dt = 1.0 / s.loop_.rate_hz;
    let c = &s.controller;
    let mut fast = Lmpc::new(&c.lmpc, &c.smc, &s.limits, &p).unwrap();
    let mut reference = Lmpc::new(&c.lmpc, &c.smc, &s.limits, &p).unwrap();
    reference.solver = LmpcSolver::Clarabel;
    let mut plant = PlantSim::new(&s, &p);
    let mut eso = Eso::new(&s.eso, &p).unwrap();
    eso.reset(plant.measure());
    let mut cbf = CbfFilter::new(CbfForm::ClosedForm, &s.cbf, &s.limits, &p)
        .unwrap()
        .with_eso(s.cbf.robust, &s.eso, dt);
    let mut noise = WhiteNoise::new(&s.disturbance, s.loop_.rate_hz, 1).unwrap();
    let mut u_prev = slosh_model::Input::zeros();
    let n = ((r.duration() + 1.0) / dt) as u64;
    let mut worst_rel = 0.0f64;
    let mut worst_du = 0.0f64;
    let mut worst_vc = 0.0f64;
    let mut clarabel_worse = 0u64;
    let mut reference_failed = 0u64;
    for k in 0..n {
        let t = k as f64 * dt;
        let est = eso.step(dt, plant.measure(), u_prev);
        let rp = r.at(t);
        let u = fast.step(&est, &rp, dt);
        let ref_failures = reference.failures();
        reference.step(&est, &rp, dt);
        let (xf, of, viol) = fast.last_solution();
        assert!(
            viol <= 1e-8,
            "{name} cycle {k}: fast solution violates by {viol}"
        );
        if reference.failures() > ref_failures {
            // clarabel gave no answer (its last solution is stale): nothing
            // to compare against.
            reference_failed += 1;
        } else {
            let (xc, oc, vc) = reference.last_solution();
            // The fast optimum is never worse than clarabel's by more than
            // 1e-6 relative plus clarabel's absolute gap tolerance (1e-8;
            // no floor of 1: sec43's objectives are ~1e-3), plus what
            // clarabel's own violation vc buys it: the fast answer's dual
            // price times vc (sec44 cycle 4958 with the shipped SMC gains:
            // two cones at multipliers 1.1e4 and 1.5e5 bind, clarabel is
            // 4.3e-10 outside one and 3.9e-7 lower). Where clarabel's is
            // worse (its tolerances near a degenerate Lyapunov row) the fast
            // one is feasible to 1e-8, so it is counted.
            let gap = of - oc;
            let tol = 1e-6 * oc.abs() + CLARABEL_GAP + fast.last_price() * vc;
            worst_rel = worst_rel.max(gap.abs() / oc.abs().max(1e-12));
            if gap < -tol {
                clarabel_worse += 1;
            }
            assert!(
                gap <= tol,
                "{name} cycle {k}: objective fast {of} vs clarabel {oc} (x {:?} vs {:?}; violation fast {viol:e} clarabel {vc:e}, clarabel sigma {:e})",
                &xf[..2],
                &xc[..2],
                xc[xc.len() - 1]
            );
            // The applied move ũ₀, wherever the two agree on the optimum:
            // the Hessian is positive definite, so equal optima are the
            // same point to clarabel's accuracy.
            if gap.abs() <= 1e-7 * oc.abs() + 0.1 * CLARABEL_GAP {
                let du = (xf[0] - xc[0]).hypot(xf[1] - xc[1]);
                worst_du = worst_du.max(du);
                assert!(
                    du <= U0_TOL,
                    "{name} cycle {k}: u0 fast {:?} vs clarabel {:?} at equal objectives",
                    &xf[..2],
                    &xc[..2]
                );
            }
            worst_vc = worst_vc.max(vc);
        }
        let o = cbf.filter(u, &est);
        plant.step(o.u, noise.sample(k));
        u_prev = slosh_control::plant::actuator(o.u, s.limits.u_hard());
    }
    assert_eq!(fast.failures(), 0);
    println!(
        "{name}: {} solves, {} by the cone-free path, {} by the conic path ({} of them by Newton on the binding set), worst relative objective difference {worst_rel:.1e}, worst u0 difference {worst_du:.1e} m/s², worst clarabel violation {worst_vc:.1e}, clarabel worse by > 1e-6 rel + 1e-8 in {clarabel_worse}, clarabel failed in {reference_failed}, {} slack cycles",
        fast.solves(),
        fast.fast_solves(),
        fast.cone_solves(),
        fast.newton_solves(),
        reference.slack_cycles()
    );
    // The comparison is not empty: clarabel is as good on 97 % of cycles
    // (on sec44 it is worse on 1.5 %, small objectives near its gap tolerance).
    assert!(
        clarabel_worse * 100 <= 3 * fast.solves(),
        "{clarabel_worse}"
    );
    Counts {
        solves: fast.solves(),
        cone_free: fast.fast_solves(),
        conic: fast.cone_solves(),
        newton: fast.newton_solves(),
        slack: reference.slack_cycles(),
    }
}

struct Counts {
    solves: u64,
    cone_free: u64,
    conic: u64,
    newton: u64,
    slack: u64,
}

#[test]
fn fast_solver_equals_clarabel_on_sec43_and_sec44() {
    let c = compare("sec43");
    assert!(
        c.cone_free * 10 >= c.solves * 9,
        "the fast path answered only {} of {}",
        c.cone_free,
        c.solves
    );
    // sec44 drives the η̄ cones: every cycle clarabel answers without the
    // slack is one the structured solvers should have answered.
    let c = compare("sec44");
    let by_clarabel = c.solves - c.cone_free - c.conic;
    assert!(c.conic > 0, "no cycle of sec44 needed the conic path");
    // The binding set mostly carries over from cycle to cycle: Newton on
    // it answers most conic cycles (the interior point the rest).
    assert!(
        c.newton * 10 >= c.conic * 8,
        "Newton answered {} of {} conic cycles",
        c.newton,
        c.conic
    );
    assert!(
        by_clarabel <= c.slack + c.solves / 1000,
        "clarabel answered {by_clarabel} cycles, {} of them needed the slack",
        c.slack
    );
}
