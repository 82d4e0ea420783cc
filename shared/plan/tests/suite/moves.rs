//! A scenario's moves (Section 4.2, sec42): one plan per phase on one
//! clock, and the open-loop comparison phase by phase with the sloshing
//! carried from one move into the next.

use crate::common;

use slosh_plan::compare::section41;
use slosh_plan::moves::{plan_phases, schedule};
use slosh_plan::{plan_scenario, PlanError};
use slosh_scenario::Point;

#[test]
fn each_move_is_its_own_plan_one_after_the_other() {
    let s = common::shipped("sec42.toml");
    let ph = plan_phases(&s).unwrap();
    let times: Vec<_> = ph
        .iter()
        .map(|p| (p.from, p.goal, p.t0, p.t_end(), p.t_eval))
        .collect();
    // 1 s per move, 0.5 s at 0.8 m, the last judged loop.settle_s after it.
    assert_eq!(
        times,
        [
            ([0.0, 0.0], [0.8, 0.0], 0.0, 1.0, 1.5),
            ([0.8, 0.0], [0.0, 0.0], 1.5, 2.5, 4.5)
        ]
    );
    for p in &ph {
        assert_eq!(p.plan.method, "rest-to-rest");
        assert!(p.plan.feasible, "{:?}", p.plan.infeasible_because);
        assert_eq!(p.plan.trajectory.t0, p.t0);
        assert!(p.plan.max_eta_true < s.limits.eta_max);
    }
    let sch = schedule(&ph).unwrap();
    assert_eq!(sch.len(), 2);
    // A single move is planned as before; moves are not a single move.
    match plan_scenario(&s) {
        Err(PlanError::Invalid { field: "moves", .. }) => {}
        other => panic!("{other:?}"),
    }
    let one = common::shipped("sec41.toml");
    let p1 = plan_phases(&one).unwrap();
    assert_eq!(p1.len(), 1);
    assert_eq!(
        *p1[0].plan.trajectory,
        *plan_scenario(&one).unwrap().trajectory
    );
}

#[test]
fn sec42_flatness_leaves_less_sloshing_than_2_1_2_in_every_phase() {
    let s = common::shipped("sec42.toml");
    let c = section41(&s, 2.0).unwrap();
    assert_eq!(c.phases.len(), 2);
    for (i, p) in c.phases.iter().enumerate() {
        // The thesis' 2-1-2: 8.1 m/s², which over 0.8 m in 1 s cruises at 0.9 m/s.
        assert!((p.a_212 - 8.1).abs() < 1e-12, "{}", p.a_212);
        assert!((p.v_212 - 0.9).abs() < 1e-9, "{}", p.v_212);
        let eta = |k: &str| *p.eta.iter().find(|e| e.0 == k).unwrap();
        let ((_, m212, r212), (_, mr2r, rr2r)) = (eta("212"), eta("r2r"));
        println!(
            "phase {}: 2-1-2 max {:.3} residual {:.3} mm, r2r max {:.3} residual {:.3} mm",
            i + 1,
            m212 * 1e3,
            r212 * 1e3,
            mr2r * 1e3,
            rr2r * 1e3
        );
        // Measured: 2-1-2 leaves 37.9 mm after the first move (in the
        // 0.5 s dwell) and 81.2 mm after the second; rest-to-rest 1.56 and
        // 0.18 mm, at least 10 times less in each phase, and peaks lower.
        assert!(rr2r * 10.0 < r212, "phase {}", i + 1);
        assert!(mr2r < m212, "phase {}", i + 1);
    }
    // The second move starts from the sloshing the first left: the 2-1-2's
    // peak in it is not that of the same move from rest.
    let mut back = s.clone();
    back.moves.clear();
    back.start = Point { x: 0.8, y: 0.0 };
    back.goal = Point { x: 0.0, y: 0.0 };
    let fresh = section41(&back, 2.0).unwrap();
    let peak =
        |c: &slosh_plan::compare::PhaseCompare| c.eta.iter().find(|e| e.0 == "212").unwrap().1;
    let (carried, rest) = (peak(&c.phases[1]), peak(&fresh.phases[0]));
    assert!((carried - rest).abs() > 1e-3, "{carried} vs {rest}");
    // Over the whole run as well.
    let row = |k: &str| c.rows.iter().find(|r| r.key == k).unwrap();
    assert!(row("r2r").residual_eta < row("212").residual_eta);
    assert!(row("r2r").max_eta < row("212").max_eta);
}
