//! The straight-line flat output (2.44)-(2.50): the map, and the plans that
//! use it (src/line.rs).

use crate::common;

use common::{assert_round_trip, lcg};

use slosh_model::{Input, Reference, State};
use slosh_plan::flat::nonlinear_residual;
use slosh_plan::r2r::r2r_coefficients;
use slosh_plan::replan::{replan, Retarget};
use slosh_plan::{plan_scenario, FlatModel, Plan, Trajectory};
use slosh_scenario::{LineFlatOutput, Obstacle, PlanMethod, Point};

const DIAGONAL: [f64; 2] = [0.8, 0.6];
const VERTICAL: [f64; 2] = [0.0, 1.0];

/// A random state with the sloshing mass on the line along d, and an input along it.
fn on_line(d: [f64; 2], s: &mut u64) -> (State, Input) {
    let (p, dp, a) = (0.01 * lcg(s), 0.2 * lcg(s), lcg(s));
    let mut x = State::zeros();
    x[0] = p * d[0];
    x[1] = p * d[1];
    x[2] = 5.0 * lcg(s);
    x[3] = 5.0 * lcg(s);
    x[4] = dp * d[0];
    x[5] = dp * d[1];
    x[6] = 2.0 * lcg(s);
    x[7] = 2.0 * lcg(s);
    (x, Input::new(a * d[0], a * d[1]))
}

#[test]
fn line_map_round_trips_on_a_diagonal_and_a_vertical_line() {
    for d in [DIAGONAL, VERTICAL, [-0.6, 0.8]] {
        let m = common::model().with_line(Some(d));
        let (b, w, zeta) = (m.beta, m.omega1, m.zeta1);
        let mut st = 5u64;
        for _ in 0..500 {
            let (x, u) = on_line(d, &mut st);
            let r = assert_round_trip(&m, &x, &u);
            // The reference stays on the line and obeys (2.48)-(2.49) in the
            // along-line coordinate s: v = s + β/6 s³ (β1 x1³ = β s² x1).
            let along = |a: f64, b: f64| a * d[0] + b * d[1];
            let cross = |a: f64, b: f64| b * d[0] - a * d[1];
            assert!(cross(r.ddq[0], r.ddq[1]).abs() < 1e-12);
            let (s, ds, dds) = (
                along(x[0], x[1]),
                along(x[4], x[5]),
                along(r.ddq[0], r.ddq[1]),
            );
            let v = s + b / 6.0 * s.powi(3);
            let dv = (1.0 + 0.5 * b * s * s) * ds;
            let ddv = (1.0 + 0.5 * b * s * s) * dds + b * s * ds * ds;
            let ua = along(u.x, u.y);
            let res = ddv + 2.0 * zeta * w * dv + w * w * v + ua;
            assert!(
                res.abs() < 1e-10 * (1.0 + ua.abs()),
                "(2.49) residual {res}"
            );
            // The thesis' own form where α_x = d_y/d_x exists: v_x = x1 + β1/6 x1³,
            // β1 = (1 + α_x²) β, and v_y = α_x v_x.
            if d[0] != 0.0 {
                let ax = d[1] / d[0];
                let b1 = (1.0 + ax * ax) * b;
                let [v2, _] = m.aux([x[0], x[1]], [x[4], x[5]]);
                let vx = x[0] + b1 / 6.0 * x[0].powi(3);
                assert!((v2[0] - vx).abs() < 1e-15 && (v2[1] - ax * vx).abs() < 1e-15);
            }
        }
        // Off the line (the solver's noise, a measured state) it is still
        // the inverse: the radial map is one-to-one everywhere.
        for _ in 0..200 {
            let (mut x, u) = on_line(d, &mut st);
            x[0] += 0.003 * lcg(&mut st);
            x[5] += 0.05 * lcg(&mut st);
            assert_round_trip(&m, &x, &u);
        }
    }
}

#[test]
fn line_map_is_the_per_axis_map_when_the_line_is_an_axis() {
    // y1 = 0 (or x1 = 0): β1 = β and the radial cubic is the axis cubic.
    for d in [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]] {
        let per_axis = common::model();
        let line = per_axis.with_line(Some(d));
        let mut st = 9u64;
        for _ in 0..500 {
            let (x, u) = on_line(d, &mut st);
            let (zx, zy) = per_axis.flat_from_state(&x, &u);
            let (lx, ly) = line.flat_from_state(&x, &u);
            // Equal to rounding (the radial form sums the same terms differently).
            for j in 0..5 {
                assert!(
                    (zx[j] - lx[j]).abs() <= 1e-14 * (1.0 + zx[j].abs()),
                    "zx[{j}]"
                );
                assert!(
                    (zy[j] - ly[j]).abs() <= 1e-14 * (1.0 + zy[j].abs()),
                    "zy[{j}]"
                );
            }
            let (a, b) = (
                per_axis.ref_point(0.0, &zx, &zy),
                line.ref_point(0.0, &zx, &zy),
            );
            assert!((a.q - b.q).norm() <= 1e-15 * (1.0 + a.q.norm()));
            assert!((a.dq - b.dq).norm() <= 1e-15 * (1.0 + a.dq.norm()));
            assert!((a.ddq - b.ddq).norm() <= 1e-14 * (1.0 + a.ddq.norm()));
            assert_eq!(a.u, b.u);
            assert!((a.eta - b.eta).abs() <= 1e-15 * a.eta);
        }
    }
}

#[test]
fn line_v_bound_is_exact_in_every_direction() {
    let per_axis = common::model();
    let m = per_axis.with_line(Some(DIAGONAL));
    for eta_max in [0.0025, 0.01, 0.03] {
        let vb = m.v_bound(eta_max);
        let r = eta_max / m.eta_gain;
        assert_eq!(vb, m.cubic(r));
        assert!(vb > per_axis.v_bound(eta_max));
        for i in 0..360 {
            let th = std::f64::consts::TAU * i as f64 / 360.0;
            let v = [vb * th.cos(), vb * th.sin()];
            let [p, _, _] = m.sloshing(v, [0.0; 2], [0.0; 2]);
            let eta = m.eta_gain * p[0].hypot(p[1]);
            assert!((eta - eta_max).abs() <= 1e-12 * eta_max, "θ {th}: {eta}");
        }
    }
}

/// The container and the sloshing mass stay on the line through the start,
/// every millisecond; returns the peak planned η̄.
fn assert_on_line(tr: &Trajectory, d: [f64; 2]) -> f64 {
    let len = (tr.goal[0] - tr.start[0]).hypot(tr.goal[1] - tr.start[1]);
    let mut eta: f64 = 0.0;
    for i in 0..=(tr.duration() * 1e3).ceil() as usize {
        let r = tr.at(i as f64 * 1e-3);
        let off = (r.q[3] - tr.start[1]) * d[0] - (r.q[2] - tr.start[0]) * d[1];
        assert!(off.abs() <= 1e-9 * len, "container {off} m off the line");
        let slosh = r.q[1] * d[0] - r.q[0] * d[1];
        assert!(slosh.abs() <= 1e-12, "sloshing {slosh} m off the line");
        eta = eta.max(r.eta);
    }
    eta
}

fn line_of(p: &Plan) -> Option<[f64; 2]> {
    p.trajectory.model().line
}

fn assert_dir(got: Option<[f64; 2]>, want: [f64; 2]) {
    let d = got.expect("the line's flat output");
    assert!(
        (d[0] - want[0]).hypot(d[1] - want[1]) < 1e-12,
        "{d:?} vs {want:?}"
    );
}

#[test]
fn table41_and_sec41_plan_on_the_line_and_sec43_does_not() {
    for name in ["table41.toml", "sec41.toml"] {
        let s = common::scenario(name);
        let p = plan_scenario(&s).unwrap();
        assert_dir(line_of(&p), DIAGONAL);
        let d = DIAGONAL;
        assert!(p.feasible, "{name}: {:?}", p.infeasible_because);
        let eta = assert_on_line(&p.trajectory, d);
        assert!(eta <= s.limits.eta_max * (1.0 + 1e-9));
        assert!(p.max_eta_true <= s.limits.eta_max);
        let mut off = s.clone();
        off.planner.line_flat_output = LineFlatOutput::Off;
        assert_eq!(line_of(&plan_scenario(&off).unwrap()), None);
    }
    let s = common::scenario("sec43.toml");
    assert_eq!(
        line_of(&plan_scenario(&s).unwrap()),
        None,
        "sec43 has an obstacle"
    );
}

#[test]
fn rest_to_rest_on_a_vertical_line_and_through_a_collinear_via() {
    let mut s = common::scenario("table41.toml");
    s.planner.method = PlanMethod::RestToRest;
    s.planner.t_f = Some(10.0);
    s.goal = Point { x: 0.0, y: 3.0 };
    let p = plan_scenario(&s).unwrap();
    assert_dir(line_of(&p), VERTICAL);
    assert!(assert_on_line(&p.trajectory, VERTICAL) > 1e-4);
    // Through a via point on a horizontal line the via path (2.60) is the line.
    s.goal = Point { x: 4.0, y: 0.0 };
    s.via = Some(Point { x: 1.0, y: 0.0 });
    let p = plan_scenario(&s).unwrap();
    assert_eq!(p.method, "rest-to-rest-via");
    assert_dir(line_of(&p), [1.0, 0.0]);
    assert_on_line(&p.trajectory, [1.0, 0.0]);
    // On a sloped line it bends away (g'(s_c) = 0 at the via point): per axis.
    s.goal = Point { x: 4.0, y: 3.0 };
    s.via = Some(Point { x: 2.0, y: 1.5 });
    assert_eq!(line_of(&plan_scenario(&s).unwrap()), None);
    // A via point off the line: per axis.
    s.planner.method = PlanMethod::TimeOptimal;
    s.planner.t_f = None;
    s.via = Some(Point { x: 2.0, y: 1.6 });
    assert_eq!(slosh_plan::line::direction(&s), None);
    s.via = Some(Point { x: 2.0, y: 1.5 });
    assert_eq!(slosh_plan::line::direction(&s), Some(DIAGONAL));
}

#[test]
fn a_line_trajectory_is_refused_when_its_path_leaves_the_line() {
    let m = common::model().with_line(Some(DIAGONAL));
    let alpha = r2r_coefficients(3).unwrap();
    let tr = Trajectory::r2r(&m, [1.0, 1.0], [5.0, 4.0], 6.0, 3, &alpha, None).unwrap();
    // Carried through the serialisable mirror.
    let back: Trajectory = serde_json::from_str(&serde_json::to_string(&*tr).unwrap()).unwrap();
    assert_eq!(back.model().line, Some(DIAGONAL));
    assert!(Trajectory::r2r(&m, [1.0, 1.0], [5.0, 4.1], 6.0, 3, &alpha, None).is_err());
    let mut bad = *tr;
    bad.line_dir = [0.8, 0.61];
    assert!(bad.validate().is_err());
    let mut bad = *tr;
    bad.flat_map = 7;
    assert!(bad.validate().is_err());
}

#[test]
fn the_line_map_leaves_a_smaller_model_residual_on_a_diagonal() {
    // The neglected d1 of (2.37) along the same diagonal r2r move: the line
    // map (2.46)-(2.47) is closer to (2.19) than the per-axis map.
    let p = common::params();
    let alpha = r2r_coefficients(3).unwrap();
    let worst = |m: &FlatModel| {
        let tr = Trajectory::r2r(m, [0.0, 0.0], [0.8, 0.6], 3.0, 3, &alpha, None).unwrap();
        (0..=3000)
            .map(|i| {
                let r = nonlinear_residual(&p, &tr.at(i as f64 * 1e-3));
                r[0].hypot(r[1])
            })
            .fold(0.0, f64::max)
    };
    let per_axis = worst(&common::model());
    let line = worst(&common::model().with_line(Some(DIAGONAL)));
    println!("max |d1|: per axis {per_axis:.4e}, line {line:.4e} m/s²");
    assert!(line < 0.1 * per_axis);
}

#[test]
fn a_replan_keeps_the_line_only_while_the_move_stays_on_it() {
    let s = common::scenario("table41.toml");
    let first = plan_scenario(&s).unwrap();
    assert!(line_of(&first).is_some());
    let at = |goal: [f64; 2], obstacles: Vec<Obstacle>| Retarget {
        goal,
        obstacles,
        at: 2.0,
    };
    // Further along the same line, moving: still the line's flat output.
    let p = replan(&s, &first.trajectory, 1e-3, &at([6.0, 4.5], vec![])).unwrap();
    assert_dir(line_of(&p), DIAGONAL);
    assert!(p.feasible);
    assert_on_line(&p.trajectory, DIAGONAL);
    // A goal off the line, or an obstacle anywhere: per axis.
    let p = replan(&s, &first.trajectory, 1e-3, &at([4.0, 4.0], vec![])).unwrap();
    assert_eq!(line_of(&p), None);
    // Leaving the line's map steps the reference sloshing state by the maps'
    // O(β|p|³) difference: small.
    let t = (p.trajectory.t0 / 1e-3).ceil() * 1e-3;
    let (a, b) = (first.trajectory.at(t), p.trajectory.at(t));
    let step = (a.q[0] - b.q[0]).hypot(a.q[1] - b.q[1]);
    println!("x1, y1 step at the switch {step:.3e} m");
    assert!(step < 1e-3 * a.q[0].hypot(a.q[1]), "{step}");
    let far = Obstacle::Circle {
        cx: 0.0,
        cy: 3.0,
        r: 0.3,
    };
    let p = replan(&s, &first.trajectory, 1e-3, &at([4.0, 3.0], vec![far])).unwrap();
    assert_eq!(line_of(&p), None);
    // After the first plan has ended, from rest: a new line.
    let p = replan(&s, &first.trajectory, 1e-3, &{
        let mut r = at([0.0, 3.0], vec![]);
        r.at = first.t_f + 1.0;
        r
    })
    .unwrap();
    assert_dir(line_of(&p), [-1.0, 0.0]);
}

#[test]
fn a_line_move_depends_only_on_its_length_and_its_limits_along_the_line() {
    // Planned on the line the problem has one axis, σ along d, whose
    // limits are the tighter of u_max,i / |d_i| (and v alike). table41's
    // diagonal (0.8, 0.6) has 0.625 m/s² and 3.75 m/s along it: the same
    // move along x with those limits (and tight ones on y, which it never
    // uses) has the same optimum.
    let diag = common::scenario("table41.toml");
    let mut along_x = diag.clone();
    along_x.goal = Point { x: 5.0, y: 0.0 };
    along_x.limits.u_max = [0.625, 0.01];
    along_x.limits.v_max = [3.75, 0.01];
    let (a, b) = (
        plan_scenario(&diag).unwrap(),
        plan_scenario(&along_x).unwrap(),
    );
    assert_dir(line_of(&b), [1.0, 0.0]);
    let (ta, tb) = (a.t_f_nominal.unwrap(), b.t_f_nominal.unwrap());
    assert!((ta - tb).abs() < 1e-6, "{ta} vs {tb}");
    assert!(b.feasible, "{:?}", b.infeasible_because);
    assert!(b.peaks.u[1] < 1e-9, "y never moves: {}", b.peaks.u[1]);
}
