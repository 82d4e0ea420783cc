//! The time-optimal planner (2.62)-(2.68): limits at and between nodes,
//! rest at both ends, optimality, obstacles, infeasible requests, and the
//! true η̄ on the nonlinear plant.

#![allow(clippy::needless_range_loop)]

use crate::common;

use std::sync::OnceLock;

use slosh_model::{Params, Reference};
use slosh_plan::r2r::r2r_coefficients;
use slosh_plan::sim::simulate_trajectory;
use slosh_plan::timeopt::{self, ToOptions, ToProblem, ToSolution};
use slosh_plan::{inflation, plan_scenario, Plan, PlanError, Trajectory};
use slosh_scenario::{Obstacle, Point, Scenario};

fn table41() -> &'static (Scenario, Plan) {
    static P: OnceLock<(Scenario, Plan)> = OnceLock::new();
    P.get_or_init(|| {
        let s = common::scenario("table41.toml");
        let p = plan_scenario(&s).expect("table41 plans");
        (s, p)
    })
}

fn table41_nominal() -> &'static ToSolution {
    static P: OnceLock<ToSolution> = OnceLock::new();
    P.get_or_init(|| {
        let s = &table41().0;
        // The same flat map as the plan (the line's: table41 moves on one).
        let m = table41().1.trajectory.model();
        let prob = ToProblem::from_scenario(s, &m, ToOptions::default()).unwrap();
        timeopt::min_time(&prob).expect("solves")
    })
}

/// Every limit at both one-sided limits of every node and every `dt` between.
fn assert_limits(tr: &Trajectory, s: &Scenario, dt: f64, eta_limit: f64) -> (f64, f64, f64) {
    let l = &s.limits;
    let tol = 1e-9;
    let mut times = vec![];
    for k in 0..tr.n_segments as usize {
        times.push(tr.breaks[k] + 1e-12);
        times.push(tr.breaks[k + 1] - 1e-12);
    }
    let n = (tr.t_f / dt).ceil() as usize;
    times.extend((0..=n).map(|i| (i as f64 * dt).min(tr.t_f)));
    let (mut eta, mut u, mut v) = (0.0f64, 0.0f64, 0.0f64);
    let inflate = inflation(s);
    for &t in &times {
        let r = tr.at(t);
        assert!(
            r.eta <= eta_limit * (1.0 + tol),
            "t = {t}: η̄ {} > {eta_limit}",
            r.eta
        );
        for a in 0..2 {
            assert!(
                r.u[a].abs() <= l.u_max[a] * (1.0 + tol),
                "t = {t}: u[{a}] = {}",
                r.u[a]
            );
            assert!(
                r.dq[2 + a].abs() <= l.v_max[a] * (1.0 + tol),
                "t = {t}: v[{a}] = {}",
                r.dq[2 + a]
            );
            u = u.max(r.u[a].abs() / l.u_max[a]);
            v = v.max(r.dq[2 + a].abs() / l.v_max[a]);
        }
        for (i, o) in s.obstacles.iter().enumerate() {
            let c = o.clearance(
                Point {
                    x: r.q[2],
                    y: r.q[3],
                },
                inflate,
            );
            assert!(c >= 0.0, "t = {t}: inside obstacle {i} by {c}");
        }
        eta = eta.max(r.eta / eta_limit);
    }
    (eta, u, v)
}

fn assert_rest_ends(tr: &Trajectory) {
    let d = &tr.seg[0];
    let e = {
        let k = tr.n_segments as usize - 1;
        let h = tr.breaks[k + 1] - tr.breaks[k];
        tr.flat_at(tr.breaks[k] + h * (1.0 - 1e-12))
    };
    for a in 0..2 {
        assert_eq!(d[a][0], tr.start[a]);
        for j in 1..5 {
            assert!(d[a][j].abs() < 1e-9, "start z^({j}) = {}", d[a][j]);
        }
        let z = if a == 0 { e.0 } else { e.1 };
        assert!((z[0] - tr.goal[a]).abs() < 1e-8, "end z = {}", z[0]);
        for (j, zj) in z.iter().enumerate().skip(1) {
            assert!(zj.abs() < 1e-7, "end z^({j}) = {zj}");
        }
    }
}

#[test]
fn table41_meets_every_limit_at_and_between_nodes() {
    let (s, p) = table41();
    assert_eq!(p.method, "time-optimal");
    assert!(p.feasible);
    assert_eq!(p.segments, 200);
    let (eta, u, v) = assert_limits(&p.trajectory, s, 1e-4, s.limits.eta_max);
    println!(
        "table41: t_f = {:.6} s (nominal {:?}), peak ratios η̄ {eta:.7}, u {u:.7}, v {v:.4}",
        p.t_f, p.t_f_nominal
    );
    // The η̄ limit (or u) is active: it is a time-optimal plan, not a lazy one.
    assert!(eta.max(u) > 0.998);
    assert_rest_ends(&p.trajectory);
    // The nominal plan (stated problem, no guard) meets its limits too.
    let nom = table41_nominal();
    assert_limits(&nom.trajectory, s, 1e-4, s.limits.eta_max);
    assert_rest_ends(&nom.trajectory);
}

#[test]
fn table41_time_is_optimal_to_1e_4_s_and_within_independent_bounds() {
    let (s, _) = table41();
    let nom = table41_nominal();
    // Certificate of the search: ρ(t_lower) > 1 (no trajectory meets the
    // limits in t_lower), ρ(t_f) ≤ 1, and they are within 1e-4 s.
    assert!(nom.rho <= 1.0);
    assert!(
        nom.t_lower > 0.0 && nom.t_f - nom.t_lower < 1e-4,
        "{} vs {}",
        nom.t_f,
        nom.t_lower
    );
    // Independent lower bound: z is a double integrator with |z̈| ≤ ω² v_bound
    // (the η̄ cone), so T ≥ 2 √(D / (ω² v_bound)).
    let m = nom.trajectory.model();
    let d = (s.goal.x - s.start.x).hypot(s.goal.y - s.start.y);
    let a = m.omega1.powi(2) * m.v_bound(s.limits.eta_max);
    let t_lb = 2.0 * (d / a).sqrt();
    // Independent upper bound: the fastest straight rest-to-rest polynomial that
    // meets every limit (bisection on its duration with a dense check).
    let alpha = r2r_coefficients(3).unwrap();
    let ok = |t: f64| {
        let tr = Trajectory::r2r(
            &m,
            [s.start.x, s.start.y],
            [s.goal.x, s.goal.y],
            t,
            3,
            &alpha,
            None,
        )
        .unwrap();
        let pk = slosh_plan::check::peaks(&*tr, 1e-3, &[], 0.0);
        pk.eta <= s.limits.eta_max && pk.u[0] <= s.limits.u_max[0] && pk.u[1] <= s.limits.u_max[1]
    };
    let (mut lo, mut hi) = (1.0, 100.0);
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if ok(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    println!(
        "table41: lower bound {t_lb:.4} s < T* {:.5} s < r2r {hi:.4} s",
        nom.t_f
    );
    assert!(nom.t_f > t_lb && nom.t_f < hi);
}

#[test]
fn table41_true_eta_on_the_nonlinear_plant_stays_within_the_limit() {
    let (s, p) = table41();
    let prm = Params::from_config(&s.model).unwrap();
    let run = simulate_trajectory(&prm, &p.trajectory, 2.0, 1e-4).unwrap();
    let peak = run.iter().map(|r| r.eta).fold(0.0, f64::max);
    let margin = s.limits.eta_max - peak;
    println!(
        "table41 open loop on (2.19): peak η̄ {:.6} mm, limit {:.4} mm, margin {:.6} mm (guard ×{:.6}, planned peak {:.6} mm)",
        peak * 1e3,
        s.limits.eta_max * 1e3,
        margin * 1e3,
        p.eta_guard,
        p.max_eta_planned * 1e3
    );
    assert!(margin >= 0.0);
    assert!((peak - p.max_eta_true).abs() < 1e-12);
    // The guard is what keeps it: the stated-problem optimum alone goes over
    // by the neglected O(ε³) d1, and the guard costs only a little time.
    let nom = table41_nominal();
    let run = simulate_trajectory(&prm, &nom.trajectory, 2.0, 1e-4).unwrap();
    let nom_peak = run.iter().map(|r| r.eta).fold(0.0, f64::max);
    println!("nominal plan: true peak {:.6} mm", nom_peak * 1e3);
    assert!(p.t_f >= nom.t_f && p.t_f - nom.t_f < 0.01 * nom.t_f);
}

#[test]
fn obstacle_plan_clears_the_inflated_rectangle_everywhere() {
    let s = common::scenario("sec43.toml");
    let p = plan_scenario(&s).unwrap();
    assert!(p.feasible, "{p:?}");
    let (eta, u, _) = assert_limits(&p.trajectory, &s, 1e-4, s.limits.eta_max);
    assert_rest_ends(&p.trajectory);
    let c = p.min_clearance.unwrap();
    println!(
        "sec43: t_f = {:.5} s, min clearance {c:.5} m, ratios η̄ {eta:.4} u {u:.6}",
        p.t_f
    );
    assert!((0.0..0.01).contains(&c), "hugs the obstacle: {c}");
    // It goes around: while x is within the grown rectangle, y is outside it.
    let inflate = inflation(&s);
    let mut passed = false;
    for i in 0..=(p.t_f * 1e3) as usize {
        let r = p.trajectory.at(i as f64 * 1e-3);
        if (1.0 - inflate..=2.0 + inflate).contains(&r.q[2]) {
            assert!(r.q[3] <= 1.0 - inflate || r.q[3] >= 5.0 + inflate);
            passed = true;
        }
    }
    assert!(passed);
    // A circle: grown by its radius + inflation, checked the same way.
    let mut s2 = s.clone();
    s2.obstacles = vec![Obstacle::Circle {
        cx: 5.0,
        cy: 2.6,
        r: 0.6,
    }];
    s2.planner.segments = 120;
    let p2 = plan_scenario(&s2).unwrap();
    assert!(p2.feasible && p2.min_clearance.unwrap() >= 0.0);
    assert_limits(&p2.trajectory, &s2, 1e-4, s2.limits.eta_max);
}

#[test]
fn fixed_time_minimises_the_peak_eta_under_hard_limits() {
    let s = common::scenario("sec41.toml");
    let p = plan_scenario(&s).unwrap();
    assert_eq!(p.method, "min-peak-eta");
    assert_eq!(Some(p.t_f), s.planner.t_f);
    assert_limits(&p.trajectory, &s, 1e-4, s.limits.eta_max);
    assert_rest_ends(&p.trajectory);
    // Any feasible reference in the same time is a candidate, so the optimum
    // cannot peak higher than the r2r polynomial (which meets the u, v limits here).
    let m = p.trajectory.model();
    let alpha = r2r_coefficients(3).unwrap();
    let r2r = Trajectory::r2r(&m, [0.0, 0.0], [8.0, 6.0], 3.5, 3, &alpha, None).unwrap();
    let pk = slosh_plan::check::peaks(&*r2r, 1e-4, &[], 0.0);
    assert!(pk.u[0] <= s.limits.u_max[0] && pk.v[0] <= s.limits.v_max[0]);
    println!(
        "sec41: TO peak η̄ {:.4} mm, r2r {:.4} mm",
        p.max_eta_planned * 1e3,
        pk.eta * 1e3
    );
    assert!(p.max_eta_planned < 0.75 * pk.eta);
}

fn one_line(e: &PlanError) {
    let m = e.to_string();
    assert!(!m.contains('\n') && !m.is_empty(), "{m}");
}

#[test]
fn infeasible_requests_are_reported_not_planned() {
    let base = common::scenario("sec43.toml");
    // Start inside the grown rectangle.
    let mut s = base.clone();
    s.start = Point { x: 0.95, y: 3.0 };
    let e = plan_scenario(&s).unwrap_err();
    assert!(
        matches!(e, PlanError::StartInsideObstacle { index: 0, .. }),
        "{e}"
    );
    one_line(&e);
    // Goal inside.
    let mut s = base.clone();
    s.goal = Point { x: 1.5, y: 2.0 };
    let e = plan_scenario(&s).unwrap_err();
    assert!(matches!(e, PlanError::GoalUnreachable(_)), "{e}");
    one_line(&e);
    // Goal walled off by four rectangles.
    let mut s = base.clone();
    s.obstacles = vec![
        Obstacle::Rect {
            x_min: 8.0,
            x_max: 12.0,
            y_min: 3.5,
            y_max: 4.0,
        },
        Obstacle::Rect {
            x_min: 8.0,
            x_max: 12.0,
            y_min: 0.0,
            y_max: 0.5,
        },
        Obstacle::Rect {
            x_min: 8.0,
            x_max: 8.5,
            y_min: 0.0,
            y_max: 4.0,
        },
        Obstacle::Rect {
            x_min: 11.5,
            x_max: 12.0,
            y_min: 0.0,
            y_max: 4.0,
        },
    ];
    let e = plan_scenario(&s).unwrap_err();
    assert!(matches!(e, PlanError::GoalUnreachable(_)), "{e}");
    one_line(&e);
    println!("{e}");
    // A fixed T the acceleration limit cannot make: 5 m with |u| ≤ 0.5 per axis
    // needs at least 2 √(5 / 0.625) = 5.66 s even without sloshing.
    let mut s = common::scenario("table41.toml");
    s.planner.t_f = Some(5.0);
    s.planner.segments = 60;
    let e = plan_scenario(&s).unwrap_err();
    assert!(matches!(e, PlanError::LimitsContradictory(_)), "{e}");
    one_line(&e);
    println!("{e}");
    // Contradictory limits and bad settings.
    let mut s = common::scenario("table41.toml");
    s.limits.u_max = [0.0, 0.5];
    assert!(matches!(
        plan_scenario(&s).unwrap_err(),
        PlanError::LimitsContradictory(_)
    ));
    let mut s = common::scenario("table41.toml");
    s.planner.segments = 5;
    assert!(matches!(
        plan_scenario(&s).unwrap_err(),
        PlanError::Invalid {
            field: "planner.segments",
            ..
        }
    ));
}

#[test]
fn trajectory_sample_is_bounded_pod_and_round_trips() {
    let (_, p) = table41();
    let tr: Trajectory = *p.trajectory; // Copy
    let size = std::mem::size_of::<Trajectory>();
    assert!(size < 400_000, "{size}");
    assert_eq!(size % 8, 0);
    let json = serde_json::to_string(&tr).unwrap();
    let back: Trajectory = serde_json::from_str(&json).unwrap();
    assert!(back == tr);
    for t in [0.0, 0.5, 3.3, tr.t_f] {
        assert_eq!(back.at(t), tr.at(t));
    }
    back.validate().unwrap();
    let mut bad = tr;
    bad.seg[17][1][3] = f64::NAN;
    assert!(bad.validate().is_err());
    let mut bad = tr;
    bad.n_segments = 5000;
    assert!(bad.validate().is_err());
    let mut bad = tr;
    bad.version += 1;
    assert!(bad.validate().is_err());
    let mut bad = tr;
    bad.breaks[10] = bad.breaks[9];
    assert!(bad.validate().is_err());
    let mut bad = tr;
    bad.kind = 9;
    assert!(bad.validate().is_err());
    let mut bad = tr;
    bad.omega1 = -1.0;
    assert!(bad.validate().is_err());
}

/// `slosh plan --json`'s profile: the stages account for every SOCP, each
/// stage's assembly and clarabel time fit in its wall time, and the stages
/// before the check add up to the planning time.
#[test]
fn the_stages_account_for_every_solve_and_fit_in_the_planning_time() {
    let p = &table41().1;
    let names: Vec<&str> = p.stages.iter().map(|s| s.name).collect();
    assert_eq!(names, ["search", "eta_guard", "check"]);
    let solves: usize = p.stages.iter().map(|s| s.solves).sum();
    assert_eq!(solves, p.socp_solves);
    assert!(p.stages[0].solves > 0 && p.stages[2].solves == 0);
    for s in &p.stages {
        assert!(s.build_ms >= 0.0 && s.socp_ms >= 0.0, "{s:?}");
        assert!(s.build_ms + s.socp_ms <= s.ms + 1e-6, "{s:?}");
    }
    assert!(p.stages[0].socp_ms > 0.0, "{:?}", p.stages[0]);
    let planned: f64 = p.stages[..2].iter().map(|s| s.ms).sum();
    assert!(planned <= p.solve_ms + 1e-6, "{planned} > {}", p.solve_ms);
}

#[test]
fn the_refined_1_ms_peak_is_the_10_us_sampled_peak() {
    // The guard and the check take the true η̄ peak from a 1 ms open-loop
    // run refined by a parabola (sim::peak_eta); a 10 µs run is the reference.
    for name in ["table41.toml", "sec41.toml", "sec43.toml"] {
        let s = common::scenario(name);
        let p = plan_scenario(&s).unwrap();
        let params = Params::from_config(&s.model).unwrap();
        let fine = simulate_trajectory(&params, &p.trajectory, 2.0, 1e-5)
            .unwrap()
            .iter()
            .map(|r| r.eta)
            .fold(0.0, f64::max);
        let peak = slosh_plan::sim::peak_eta(&params, &p.trajectory, 2.0).unwrap();
        assert!((peak / fine - 1.0).abs() < 1e-9, "{name}: {peak} vs {fine}");
        assert_eq!(p.max_eta_true, peak, "{name}: the plan reports this peak");
    }
}

#[test]
fn the_closed_loop_margin_plans_below_eta_max_and_reports_its_bound() {
    let thesis = &table41().1;
    let s = common::shipped("table41.toml");
    let p = plan_scenario(&s).unwrap();
    let bound = p
        .eta_planned_for
        .expect("a minimum-time plan reports its bound");
    let want = s.limits.eta_max * (1.0 - s.planner.eta_margin) * p.eta_guard;
    assert!((bound - want).abs() < 1e-15, "{bound} vs {want}");
    assert!(
        p.max_eta_planned <= bound * (1.0 + 1e-9),
        "{}",
        p.max_eta_planned
    );
    assert!(p.max_eta_true <= bound * 1.01, "{}", p.max_eta_true);
    assert_eq!(
        thesis.eta_planned_for,
        Some(s.limits.eta_max * thesis.eta_guard)
    );
    assert!(p.t_f > thesis.t_f, "{} vs {}", p.t_f, thesis.t_f);
}

/// A move no run could carry (over `bound::DURATION_S`) is refused before
/// the search: with v_max = 0.012 m/s sec43's move took a 9 s search to
/// plan 938 s (issue 23, item 2). The bang-bang guess (about 1000 s) is
/// over the bound, so no search runs.
#[test]
fn a_move_longer_than_a_run_can_carry_is_refused_at_once() {
    let mut s = common::scenario("sec43.toml");
    s.limits.v_max = [0.012, 0.012];
    let e = plan_scenario(&s).unwrap_err();
    assert!(
        matches!(
            e,
            PlanError::Invalid {
                field: "limits",
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string()
            .contains("more than the 600 s a run can carry"),
        "{e}"
    );
    assert!(e.is_input());
    one_line(&e);
}
