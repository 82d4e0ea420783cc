//! Section 4.2 as a scenario (sec42, sec42-h240): the closed loop follows
//! the schedule of the moves' plans like any reference, and each phase
//! ends at its goal with the sloshing under the limit.

use std::path::PathBuf;

use slosh_control::cbf::CbfForm;
use slosh_control::sim::{phase_errors, run, PhaseEnd, PhaseJudge};
use slosh_control::Law;
use slosh_model::Reference;
use slosh_plan::moves::{plan_phases, schedule, Phase};
use slosh_scenario::Scenario;

fn scenario(name: &str) -> Scenario {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy/scenarios")
        .join(name);
    Scenario::load(p).unwrap()
}

/// Where `slosh sim` judges each phase.
fn ends_of(phases: &[Phase]) -> Vec<PhaseEnd> {
    phases
        .iter()
        .map(|p| PhaseEnd {
            goal: p.goal,
            t0: p.t0,
            t_end: p.t_end(),
            t_eval: p.t_eval,
        })
        .collect()
}

#[test]
fn the_loop_ends_each_sec42_phase_at_its_goal_under_eta_max() {
    for name in ["sec42.toml", "sec42-h240.toml"] {
        let s = scenario(name);
        let phases = plan_phases(&s).unwrap();
        let sch = schedule(&phases).unwrap();
        // 0 -> 0.8 m in [0, 1] s, 0.5 s at rest, 0.8 -> 0 m in [1.5, 2.5] s.
        assert_eq!(sch.duration(), 2.5, "{name}");
        let ends = ends_of(&phases);
        // LQR, with the safety filter `slosh sim` uses by default.
        let res = run(&s, &sch, Law::Lqr, Some(CbfForm::ClosedForm), 1).unwrap();
        let pe = phase_errors(&res, &ends);
        let judged: Vec<(f64, [f64; 2])> = pe.iter().map(|p| (p.t_eval, p.goal)).collect();
        assert_eq!(judged, [(1.5, [0.8, 0.0]), (4.5, [0.0, 0.0])], "{name}");
        for (i, p) in pe.iter().enumerate() {
            assert!(p.error < 2e-3, "{name} phase {i}: {p:?}");
            assert!(p.max_eta <= s.limits.eta_max, "{name} phase {i}: {p:?}");
        }
        assert!(res.indices.max_eta <= s.limits.eta_max, "{name}");
        // The last phase's end is the run's final error.
        assert!((pe[1].error - res.indices.final_error).abs() < 1e-12);
        // The container rests at 0.8 m through the dwell and the second
        // move starts from it: the reference is continuous across both ends.
        for t in [1.0, 1.2, 1.5] {
            let r = sch.at(t);
            assert!((r.q[2] - 0.8).abs() < 1e-12 && r.dq[2].abs() < 1e-12, "{t}");
            assert!(r.u.x.abs() < 1e-12, "{t}: u {}", r.u.x);
        }
        assert!(sch.at(2.0).dq[2] < -1.0, "moving back at 2 s");
    }
}

#[test]
fn tsmc_with_chapter_4_gains_lags_the_fast_sec42_moves() {
    // What `slosh sim sec42.toml --controller tsmc` shows: the law arrives
    // (within loop.goal_tolerance_m) and keeps the sloshing under the
    // limit, but its Chapter 4 gains, made for 0.5 m/s² moves, leave it
    // over 2 mm off at the end of the dwell.
    let s = scenario("sec42.toml");
    let phases = plan_phases(&s).unwrap();
    let sch = schedule(&phases).unwrap();
    let res = run(&s, &sch, Law::Tsmc, Some(CbfForm::ClosedForm), 1).unwrap();
    let ends = ends_of(&phases);
    let pe = phase_errors(&res, &ends);
    for p in &pe {
        assert!(
            p.error > 2e-3 && p.error < s.loop_.goal_tolerance_m,
            "{p:?}"
        );
        assert!(p.max_eta <= s.limits.eta_max, "{p:?}");
    }
}

#[test]
fn the_phase_judge_fed_the_plans_cycle_by_cycle_judges_as_phase_errors() {
    // What the plant process does: every plan of the schedule is a phase,
    // each cycle's true state is pushed; the result is `slosh sim`'s.
    let s = scenario("sec42.toml");
    let phases = plan_phases(&s).unwrap();
    let sch = schedule(&phases).unwrap();
    let res = run(&s, &sch, Law::Lqr, Some(CbfForm::ClosedForm), 1).unwrap();
    let want = phase_errors(&res, &ends_of(&phases));
    // The plans known from the start, or the second one only arriving
    // mid-way through the first move (before its t0).
    for arrives_at in [0, 500] {
        let mut j = PhaseJudge::new(s.loop_.settle_s);
        let mut plans = sch.plans();
        let first = plans.next().unwrap();
        assert!(j.plan(first.t0, first.duration(), first.goal));
        for (k, r) in res.rows.iter().enumerate() {
            if k == arrives_at {
                for tr in sch.plans() {
                    assert!(j.plan(tr.t0, tr.duration(), tr.goal));
                }
            }
            j.push(r.t, &r.x, r.eta);
        }
        assert_eq!(j.len(), 2);
        assert_eq!(
            j.finish(&res.x_final),
            want,
            "second plan at cycle {arrives_at}"
        );
    }
    // A run stopped during the second move judges it at its end, on the
    // state one period after the last cycle.
    let mut j = PhaseJudge::new(s.loop_.settle_s);
    for tr in sch.plans() {
        j.plan(tr.t0, tr.duration(), tr.goal);
    }
    let stop = 2000;
    for r in &res.rows[..stop] {
        j.push(r.t, &r.x, r.eta);
    }
    let x = res.rows[stop].x;
    let pe = j.finish(&x);
    assert_eq!(pe[0], want[0]);
    assert_eq!(pe[1].t_eval, res.rows[stop].t);
    assert_eq!(pe[1].error, (x[2] - 0.0).hypot(x[3]));
}
