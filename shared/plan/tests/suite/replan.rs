//! Replanning from a moving state (src/replan.rs): sec43 retargeted at 3 s
//! and 6 s, and with a rectangle added across the old path.

use crate::common;

use slosh_model::Reference;
use slosh_plan::replan::{parse_obstacle, plan_retargets, replan, switch_time, Retarget};
use slosh_plan::{plan_scenario, Trajectory};
use slosh_scenario::Obstacle;

const DT: f64 = 1e-3;

/// Largest |Δu_r| between consecutive cycles of a plan (its own jumps).
fn max_cycle_du(tr: &impl Reference, t0: f64, t1: f64) -> f64 {
    let n = ((t1 - t0) / DT) as usize;
    let mut du: f64 = 0.0;
    let mut prev = tr.at(t0).u;
    for k in 1..=n {
        let u = tr.at(t0 + k as f64 * DT).u;
        du = du.max((u.x - prev.x).abs().max((u.y - prev.y).abs()));
        prev = u;
    }
    du
}

fn check_switch(old: &Trajectory, new: &Trajectory) {
    let ts = new.t0;
    // The first cycle on the new plan and the last on the old.
    let k_s = (ts / DT).ceil() as u64;
    let (t_prev, t_new) = ((k_s - 1) as f64 * DT, k_s as f64 * DT);
    let (a, b) = (old.at(t_prev), new.at(t_new));
    let old_step = old.at(t_new);
    let du_switch = (b.u.x - a.u.x).abs().max((b.u.y - a.u.y).abs());
    let du_old = max_cycle_du(old, 0.0, old.duration());
    assert!(
        du_switch <= du_old * (1.0 + 1e-9) + 1e-12,
        "|Δu| at the switch {du_switch} > the old plan's largest cycle change {du_old}"
    );
    // q_r and q̇_r continuous: at the first cycle on the new plan they are
    // where the old plan's would be, up to what a u_r differing by at most
    // that largest cycle change for part of one cycle moves them.
    for i in 0..4 {
        let (eq, edq) = (
            (b.q[i] - old_step.q[i]).abs(),
            (b.dq[i] - old_step.dq[i]).abs(),
        );
        assert!(eq <= 1e-9 + du_old * DT * DT, "q[{i}] jumps by {eq}");
        assert!(edq <= 1e-9 + 2.0 * du_old * DT, "dq[{i}] jumps by {edq}");
    }
}

fn retarget(goal: [f64; 2], at: f64, obstacles: Vec<Obstacle>) -> Retarget {
    Retarget {
        goal,
        obstacles,
        at,
    }
}

#[test]
fn sec43_retargeted_at_3_and_6_s_stops_at_the_new_goal_within_limits() {
    let s = common::scenario("sec43.toml");
    let first = plan_scenario(&s).unwrap();
    for at in [3.0, 6.0] {
        let r = retarget([9.0, 4.0], at, vec![]);
        let p = replan(&s, &first.trajectory, DT, &r).unwrap();
        let tr = &*p.trajectory;
        assert!(p.feasible, "at {at}: {:?}", p.infeasible_because);
        assert!(tr.t0 >= at && tr.t0 < at + 0.2, "t_s {} for {at}", tr.t0);
        assert_eq!(tr.t0, switch_time(&first.trajectory, at));
        let end = tr.at(tr.duration());
        assert!((end.q[2] - 9.0).abs() < 1e-9 && (end.q[3] - 4.0).abs() < 1e-9);
        assert!(p.peaks.eta <= s.limits.eta_max * (1.0 + 1e-9));
        assert!(p.peaks.u[0] <= 0.5 * (1.0 + 1e-9) && p.peaks.u[1] <= 0.5 * (1.0 + 1e-9));
        check_switch(&first.trajectory, tr);
    }
}

#[test]
fn a_rectangle_across_the_old_path_is_avoided() {
    let s = common::scenario("sec43.toml");
    let first = plan_scenario(&s).unwrap();
    // Where the old plan is at 6.5 s: put a wall across its way ahead.
    let ahead = first.trajectory.at(6.5).q;
    let wall = Obstacle::Rect {
        x_min: ahead[2] - 0.1,
        x_max: ahead[2] + 0.1,
        y_min: ahead[3] - 0.6,
        y_max: ahead[3] + 0.6,
    };
    let r = retarget([10.0, 2.0], 4.0, vec![wall]);
    let p = replan(&s, &first.trajectory, DT, &r).unwrap();
    assert!(p.feasible, "{:?}", p.infeasible_because);
    // Clearance from every obstacle grown by R + margin, old and new.
    assert!(p.min_clearance.unwrap() > 0.0);
    let inflate = slosh_plan::inflation(&s);
    let tr = &*p.trajectory;
    let n = (tr.t_f / DT) as usize;
    for k in 0..=n {
        let q = tr.at(tr.t0 + k as f64 * DT).q;
        let pt = slosh_scenario::Point { x: q[2], y: q[3] };
        for o in s.obstacles.iter().chain([&wall]) {
            assert!(o.clearance(pt, inflate) > 0.0, "inside at {k}");
        }
    }
    check_switch(&first.trajectory, tr);
}

#[test]
fn scheduled_retargets_chain_from_the_plan_in_force() {
    let s = common::scenario("sec43.toml");
    let first = plan_scenario(&s).unwrap();
    let rs = [
        retarget([9.0, 4.0], 3.0, vec![]),
        retarget([8.0, 1.0], 6.0, vec![]),
    ];
    let (plans, out) = plan_retargets(&s, &first.trajectory, DT, &rs);
    assert_eq!(plans.len(), 2, "{out:?}");
    assert!(out.iter().all(|o| o.accepted));
    check_switch(&plans[0].trajectory, &plans[1].trajectory);
    let end = plans[1].trajectory.at(plans[1].trajectory.duration()).q;
    assert!((end[2] - 8.0).abs() < 1e-9 && (end[3] - 1.0).abs() < 1e-9);
}

#[test]
fn a_goal_inside_an_obstacle_is_refused_with_the_reason() {
    let s = common::scenario("sec43.toml");
    let first = plan_scenario(&s).unwrap();
    let r = retarget([1.5, 3.0], 3.0, vec![]);
    let (plan, out) = slosh_plan::replan::replan_judged(&s, &first.trajectory, DT, &r, false);
    assert!(plan.is_none());
    assert!(
        !out.accepted && out.reason.contains("goal inside obstacle"),
        "{}",
        out.reason
    );
}

#[test]
fn retarget_specs_parse_or_name_the_problem() {
    let r: Retarget = "9,4@3;rect:1,2,3,4;circle:5,5,0.5".parse().unwrap();
    assert_eq!(r.goal, [9.0, 4.0]);
    assert_eq!(r.at, 3.0);
    assert_eq!(r.obstacles.len(), 2);
    for (bad, says) in [
        ("9,4", "expected X,Y@T"),
        ("9@3", "expected X,Y"),
        ("9,4@x", "not a number"),
        ("9,4@3;rect:2,1,0,1", "x_min < x_max"),
        ("9,4@3;box:1,2", "unknown obstacle kind"),
        ("9,4@-1", ">= 0"),
    ] {
        let e = bad.parse::<Retarget>().unwrap_err();
        assert!(e.contains(says), "{bad}: {e}");
    }
}

#[test]
fn obstacles_on_the_command_line_read_as_in_the_scenario() {
    // The same obstacle positionally, named as in the TOML, and from TOML.
    let toml: Obstacle = toml::from_str("kind = \"circle\"\ncx = 0.4\ncy = 0.1\nr = 0.05").unwrap();
    for s in [
        "circle:0.4,0.1,0.05",
        "circle:cx=0.4,cy=0.1,r=0.05",
        "circle: r=0.05, cx=0.4, cy=0.1",
    ] {
        assert_eq!(parse_obstacle(s).unwrap(), toml, "{s}");
    }
    let toml: Obstacle =
        toml::from_str("kind = \"rect\"\nx_min = 1\nx_max = 2\ny_min = 3\ny_max = 4").unwrap();
    for s in ["rect:1,2,3,4", "rect:y_max=4,x_min=1,y_min=3,x_max=2"] {
        assert_eq!(parse_obstacle(s).unwrap(), toml, "{s}");
    }
    for (bad, says) in [
        ("circle:cx=1,cy=2", "missing field 'r'"),
        (
            "circle:cx=1,cy=2,r=1,x=3",
            "unknown field 'x', expected cx, cy, r",
        ),
        ("circle:cx=1,cy=2,cx=3", "field 'cx' given twice"),
        ("circle:cx=1,2,r=1", "name every value or none"),
        ("circle:cx=1,cy=2,r=0", "radius r must be > 0"),
        ("circle:1,2", "2 numbers, expected 3 (cx, cy, r)"),
        ("circle:cx=a,cy=2,r=1", "cx: 'a' is not a number"),
        ("rect:x_min=2,x_max=1,y_min=0,y_max=1", "x_min < x_max"),
    ] {
        let e = parse_obstacle(bad).unwrap_err();
        assert!(e.contains(says), "{bad}: {e}");
    }
}

#[test]
fn a_new_goal_can_be_planned_from_anywhere_along_the_move() {
    let s = common::scenario("sec43.toml");
    let first = plan_scenario(&s).unwrap();
    let mut failed = Vec::new();
    // 0.25 s apart: the stretch past the rectangle's corner (2.5-3 s) is
    // where a guess by arc length failed.
    // 2.95 s: clarabel stops on a NumericalError from that switch state
    // (the replan then starts from the next break).
    let times = (2..(4.0 * first.t_f) as usize - 1).map(|i| i as f64 * 0.25);
    for at in times.chain([2.95]) {
        match replan(&s, &first.trajectory, DT, &retarget([9.0, 4.0], at, vec![])) {
            Ok(p) if p.feasible => check_switch(&first.trajectory, &p.trajectory),
            Ok(p) => failed.push(format!("{at}: {:?}", p.infeasible_because)),
            Err(e) => failed.push(format!("{at}: {e}")),
        }
    }
    assert!(failed.is_empty(), "{failed:#?}");
}

#[test]
fn the_workspace_holds_on_the_plan_and_on_a_replan() {
    let mut s = common::scenario("sec43.toml");
    // sec43's plan dips to y ≈ −0.59 below the rectangle: a floor at −0.45
    // (container centre ≥ −0.4) cuts it.
    let unbounded = plan_scenario(&s).unwrap();
    s.limits.workspace = Some(slosh_scenario::Workspace {
        x_min: -1.0,
        x_max: 11.0,
        y_min: -0.45,
        y_max: 6.0,
    });
    let first = plan_scenario(&s).unwrap();
    assert!(first.feasible, "{:?}", first.infeasible_because);
    let m = first.workspace_margin.unwrap();
    assert!(m >= 0.0, "margin {m}");
    assert!(first.t_f > unbounded.t_f, "the floor costs time");
    // A replan to a goal near the floor stays above it too.
    let p = replan(
        &s,
        &first.trajectory,
        DT,
        &retarget([8.0, -0.3], 4.0, vec![]),
    )
    .unwrap();
    assert!(p.feasible, "{:?}", p.infeasible_because);
    assert!(p.workspace_margin.unwrap() >= 0.0);
    // A goal outside is refused.
    let e = replan(
        &s,
        &first.trajectory,
        DT,
        &retarget([8.0, -2.0], 4.0, vec![]),
    )
    .unwrap_err();
    assert!(e.to_string().contains("outside limits.workspace"), "{e}");
}
