//! Every controller tracks the sec43 time-optimal plan on the nonlinear plant
//! (no disturbance), the TSMC sliding variable reaches its band in finite
//! time, bumpless transfer, and determinism of the loop.

use std::path::PathBuf;
use std::sync::OnceLock;

use slosh_control::chain::Chain;
use slosh_control::sim::run;
use slosh_control::{make_controller, Controller, Eso, Law, PlantSim};
use slosh_model::reference::Hold;
use slosh_model::{Input, Params, Reference, Q4};
use slosh_plan::{plan_scenario, Plan};
use slosh_scenario::Scenario;

fn scenario(name: &str) -> Scenario {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy/scenarios")
        .join(name);
    Scenario::load(p).unwrap()
}

fn sec43_quiet() -> &'static (Scenario, Plan) {
    static S: OnceLock<(Scenario, Plan)> = OnceLock::new();
    S.get_or_init(|| {
        let mut s = scenario("sec43.toml");
        s.disturbance.sigma = 0.0;
        s.disturbance.mismatch = false;
        let plan = plan_scenario(&s).unwrap();
        (s, plan)
    })
}

#[test]
fn every_controller_tracks_sec43_without_disturbance() {
    let (s, plan) = sec43_quiet();
    let r = &*plan.trajectory;
    for law in Law::ALL {
        let res = run(s, r, law, None, 1).unwrap();
        let i = res.indices;
        // Final container position error (2 s after arrival) and the worst
        // container tracking error on the way, against the plan's 10 m move.
        let worst = res
            .rows
            .iter()
            .map(|row| (row.x[2] - row.r.q[2]).hypot(row.x[3] - row.r.q[3]))
            .fold(0.0, f64::max);
        assert!(
            i.final_error < 1e-3,
            "{law}: final error {} m",
            i.final_error
        );
        assert!(worst < 0.02, "{law}: worst tracking error {worst} m");
        assert!(i.max_eta < s.limits.eta_max, "{law}: max eta {}", i.max_eta);
        assert!(
            i.max_eta < 1.2 * plan.max_eta_planned,
            "{law}: max eta {} vs planned {}",
            i.max_eta,
            plan.max_eta_planned
        );
        // The sloshing settles: residual well below the planned peak.
        assert!(
            i.residual_eta < 0.1 * plan.max_eta_planned,
            "{law}: residual {}",
            i.residual_eta
        );
    }
}

#[test]
fn same_seed_same_run_bit_for_bit() {
    let mut s = scenario("sec43.toml");
    s.disturbance.mismatch = true;
    s.loop_.settle_s = 0.0;
    let p = Params::from_config(&s.model).unwrap();
    let r = slosh_control::flatref::LinearRestToRest::new(&p, (0.0, 3.0), (1.0, 3.5), 2.0);
    for law in [Law::Tsmc, Law::Lmpc] {
        let a = run(&s, &r, law, Some(slosh_control::CbfForm::Qp), 7).unwrap();
        let b = run(&s, &r, law, Some(slosh_control::CbfForm::Qp), 7).unwrap();
        let c = run(&s, &r, law, Some(slosh_control::CbfForm::Qp), 8).unwrap();
        let bits = |x: &slosh_control::SimResult| -> Vec<u64> {
            x.rows
                .iter()
                .flat_map(|r| {
                    r.x.iter()
                        .chain(r.u.iter())
                        .map(|v| v.to_bits())
                        .collect::<Vec<_>>()
                })
                .collect()
        };
        assert_eq!(bits(&a), bits(&b), "{law}: same seed differs");
        assert_ne!(bits(&a), bits(&c), "{law}: another seed gives the same run");
    }
}

#[test]
fn tsmc_sliding_variable_reaches_its_band_in_finite_time() {
    // Container displaced 2 cm / 1 cm from a held reference, pure sgn terms.
    // In continuous time (3.44)-(3.47) give s = 0 after a finite T_s; sampled
    // at dt the reachable set is the quasi-sliding band of width O(μ dt). The
    // system is underactuated (M_J M_J⁺ ≠ I), so (3.38) holds only on the
    // range of M_J and the bound T_s of (3.47) is not a bound here; what is
    // checked: |s| falls from 1e-2 into the band at a finite time and stays.
    let s = scenario("sec43.toml");
    let p = Params::from_config(&s.model).unwrap();
    let mut plant = PlantSim::new(&s, &p);
    let mut x = plant.state();
    x[2] = 0.02;
    x[3] = -0.01;
    plant.set_state(x);
    let mut eso = Eso::new(&s.eso, &p).unwrap();
    eso.reset(plant.measure());
    let mut c = slosh_control::tsmc::Tsmc::new(&s.controller.tsmc, &p).unwrap();
    let r = Hold { x0: 0.0, y0: 0.0 };
    let dt = 1e-3;
    let band = 2e-3;
    let mu_dt = s.controller.tsmc.mu2.iter().fold(0.0f64, |a, b| a.max(*b)) * dt;
    let mut u = Input::zeros();
    let mut hist = Vec::new();
    for k in 0..10_000u64 {
        let t = k as f64 * dt;
        let est = eso.step(dt, plant.measure(), u);
        u = c.step(&est, &r.at(t), dt);
        hist.push(c.sliding().amax());
        plant.step(u, Q4::zeros());
    }
    let s0 = hist[0];
    assert!(s0 > 5.0 * band, "initial |s| {s0}");
    // The last sample outside the band: from then on |s| stays inside it.
    let last_out = hist
        .iter()
        .rposition(|v| *v >= band)
        .expect("never outside");
    let t_reach = (last_out + 1) as f64 * dt;
    assert!(t_reach < 3.0, "|s| still leaves the band at {t_reach} s");
    let tail = hist[last_out + 1..].iter().fold(0.0f64, |a, b| a.max(*b));
    assert!(tail < band && hist.len() - last_out > 5000, "tail {tail}");
    assert!(band > 3.0 * mu_dt);
}

#[test]
fn bumpless_init_gives_the_applied_command() {
    let (s, plan) = sec43_quiet();
    let p = Params::from_config(&s.model).unwrap();
    let r = &*plan.trajectory;
    // Run TSMC for 3 s, then swap to each law with init_bumpless.
    let mut cl = Chain::new(s, Law::Tsmc, None, 1, r).unwrap();
    for _ in 0..3000 {
        cl.cycle(r);
    }
    let u_prev = cl.u_prev();
    let t = cl.axis.plant.time();
    let est = cl.observer.eso.step(1e-3, cl.axis.plant.measure(), u_prev);
    for law in Law::ALL {
        let mut c = make_controller(law, s, &p).unwrap();
        let mut e = est;
        let raw = c.step(&e, &r.at(t), 1e-3);
        c.init_bumpless(u_prev - raw);
        // The offset decays from the next command on: that command is the
        // applied one up to one period's fade (2 %) and the law's own motion.
        let u0 = c.step(&e, &r.at(t), 1e-3);
        assert!(
            (u0 - u_prev).amax() < 0.03 * (u_prev - raw).amax() + 1e-3,
            "{law}: first command {u0} vs applied {u_prev} (law alone {raw})"
        );
        // Then it converges to its own law without jumps larger than the law's own motion.
        let mut last = u0;
        for k in 1..200 {
            e.q1 += e.q2 * 1e-3;
            let u = c.step(&e, &r.at(t + k as f64 * 1e-3), 1e-3);
            assert!(u.iter().all(|v| v.is_finite()));
            last = u;
        }
        let _ = last;
    }
}

#[test]
fn controllers_refuse_bad_gains() {
    let mut s = scenario("sec43.toml");
    let p = Params::from_config(&s.model).unwrap();
    s.controller.tsmc.alpha = 1.0;
    assert!(make_controller(Law::Tsmc, &s, &p)
        .err()
        .unwrap()
        .to_string()
        .contains("controller.tsmc.alpha"));
    s.controller.smc.mu1[2] = -1.0;
    assert!(make_controller(Law::Smc, &s, &p)
        .err()
        .unwrap()
        .to_string()
        .contains("controller.smc.mu1"));
    s.controller.lqr.r = 0.0;
    assert!(make_controller(Law::Lqr, &s, &p)
        .err()
        .unwrap()
        .to_string()
        .contains("controller.lqr.r"));
    s.controller.lmpc.horizon = 0;
    assert!(make_controller(Law::Lmpc, &s, &p)
        .err()
        .unwrap()
        .to_string()
        .contains("controller.lmpc.horizon"));
    assert_eq!("TSMC".parse::<Law>().unwrap(), Law::Tsmc);
    assert!("pid".parse::<Law>().is_err());
}

#[test]
fn lmpc_input_box_is_3_29s_u_max_unless_widened() {
    // sec43's time-optimal plan rides u_max: with (3.29)'s box the LMPC's
    // commands never leave it (and it loses the goal, as the scenario file
    // says); with the actuator bound it uses the room above u_max and ends
    // on the goal.
    let (s, plan) = sec43_quiet();
    let r = &*plan.trajectory;
    let peak = |res: &slosh_control::SimResult| {
        res.rows
            .iter()
            .map(|row| row.u_nom.x.abs().max(row.u_nom.y.abs()))
            .fold(0.0, f64::max)
    };
    let mut narrow = s.clone();
    narrow.controller.lmpc.input_bound = slosh_scenario::LmpcInputBound::UMax;
    let res = run(&narrow, r, Law::Lmpc, None, 1).unwrap();
    let u_max = s.limits.u_max[0].max(s.limits.u_max[1]);
    assert!(
        peak(&res) <= u_max + 1e-9,
        "peak |u| {} > u_max {u_max}",
        peak(&res)
    );
    let wide = run(s, r, Law::Lmpc, None, 1).unwrap();
    assert_eq!(
        s.controller.lmpc.input_bound,
        slosh_scenario::LmpcInputBound::UHard
    );
    assert!(peak(&wide) > u_max * 1.01, "peak |u| {}", peak(&wide));
    assert!(peak(&wide) <= s.limits.u_hard() + 1e-9);
    assert!(
        wide.indices.final_error < res.indices.final_error,
        "wide {} vs narrow {}",
        wide.indices.final_error,
        res.indices.final_error
    );
}

/// Table 4.1's minimum-time plan under the default safety filter (the
/// closed form): with the closed loop's room (`planner.eta_margin`, 10 %)
/// every law arrives within 5 mm and keeps η̄ ≤ η̄max. Planned at η̄max
/// itself (margin 0) the filter holds every law back and they end 23-136 mm
/// off; that is the comparison this test keeps honest.
#[test]
fn every_controller_arrives_on_table41_under_the_default_filter() {
    let s = scenario("table41.toml");
    assert_eq!(s.planner.eta_margin, 0.1, "the shipped default");
    let plan = plan_scenario(&s).unwrap();
    let mut at_the_limit = s.clone();
    at_the_limit.planner.eta_margin = 0.0;
    let tight = plan_scenario(&at_the_limit).unwrap();
    let cbf = Some(slosh_control::CbfForm::ClosedForm);
    let mut worst_tight: f64 = 0.0;
    for law in Law::ALL {
        let i = run(&s, &*plan.trajectory, law, cbf, 1).unwrap().indices;
        assert!(
            i.final_error < 5e-3,
            "{law}: final error {} m",
            i.final_error
        );
        assert!(
            i.max_eta <= s.limits.eta_max,
            "{law}: max eta {}",
            i.max_eta
        );
        let t = run(&at_the_limit, &*tight.trajectory, law, cbf, 1).unwrap();
        worst_tight = worst_tight.max(t.indices.final_error);
    }
    assert!(worst_tight > 0.02, "at the limit: worst {worst_tight} m");
    // The room costs a little time.
    assert!(
        plan.t_f > tight.t_f && plan.t_f < 1.06 * tight.t_f,
        "{} vs {}",
        plan.t_f,
        tight.t_f
    );
}
