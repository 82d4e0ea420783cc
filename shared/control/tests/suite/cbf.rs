//! CBF safety filter: safety on sec44, agreement of the two forms,
//! refusal of bad commands, Lie derivatives and the fallback law.

use std::path::PathBuf;

use slosh_control::cbf::H_BACKOFF;
use slosh_control::mj::f_q;
use slosh_control::sim::run;
use slosh_control::{CbfFilter, CbfForm, Estimate, Law, PlantSim, Refusal};
use slosh_model::{Input, Params, Plant, State, Q4};
use slosh_scenario::Scenario;

fn scenario(name: &str) -> Scenario {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy/scenarios")
        .join(name);
    Scenario::load(p).unwrap()
}

/// h of (3.55) on a true state.
fn h_true(s: &Scenario, p: &Params, x: &State) -> f64 {
    s.limits.eta_max.powi(2)
        - p.eta_gain.powi(2) * (x[0] * x[0] + x[1] * x[1])
        - s.cbf.c_eps * (x[4] * x[4] + x[5] * x[5])
}

#[test]
fn cbf_keeps_h_nonnegative_on_sec44_where_tsmc_alone_breaks_eta_max() {
    let s = scenario("sec44.toml");
    let p = Params::from_config(&s.model).unwrap();
    let plan = slosh_plan::plan_scenario(&s).unwrap();
    let r = &*plan.trajectory;
    // Without the filter the nominal TSMC breaks the limit.
    let bare = run(&s, r, Law::Tsmc, None, s.disturbance.seed).unwrap();
    assert!(
        bare.indices.max_eta > 1.05 * s.limits.eta_max,
        "no violation: {}",
        bare.indices.max_eta
    );
    assert!(bare.indices.violation_s > 0.1);
    assert!(bare.rows.iter().any(|row| h_true(&s, &p, &row.x) < 0.0));
    // With it (both forms) h ≥ 0 on the true state at every cycle.
    for form in [CbfForm::ClosedForm, CbfForm::Qp] {
        let f = run(&s, r, Law::Tsmc, Some(form), s.disturbance.seed).unwrap();
        let hmin = f
            .rows
            .iter()
            .map(|row| h_true(&s, &p, &row.x))
            .fold(f64::INFINITY, f64::min);
        assert!(hmin >= 0.0, "{form}: min true h {hmin}");
        assert!(
            f.indices.max_eta <= s.limits.eta_max,
            "{form}: {}",
            f.indices.max_eta
        );
        assert_eq!(f.indices.violation_s, 0.0);
        assert!(f.modified_cycles > 100, "{form}: filter idle");
        assert_eq!(f.refused_cycles, 0);
        // It still gets there (later): within 5 cm of the goal after settle_s.
        assert!(
            f.indices.final_error < 0.05,
            "{form}: final error {}",
            f.indices.final_error
        );
    }
}

fn estimates(n: usize) -> Vec<(Estimate, Input)> {
    // Deterministic pseudo-random states near the boundary of η̄ max = 10 mm.
    let mut v = Vec::with_capacity(n);
    let mut z = 0x9E3779B97F4A7C15u64;
    let mut next = || {
        z ^= z << 13;
        z ^= z >> 7;
        z ^= z << 17;
        (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    for _ in 0..n {
        let q1 = Q4::new(0.0066 * next(), 0.0066 * next(), next(), next());
        let q2 = Q4::new(0.12 * next(), 0.12 * next(), next(), next());
        let q3 = Q4::new(3.0 * next(), 3.0 * next(), 0.1 * next(), 0.1 * next());
        let u = Input::new(2.0 * next(), 2.0 * next());
        v.push((Estimate { q1, q2, q3 }, u));
    }
    v
}

#[test]
fn closed_form_and_qp_agree_where_both_apply() {
    let s = scenario("sec44.toml");
    let p = Params::from_config(&s.model).unwrap();
    let mut cf = CbfFilter::new(CbfForm::ClosedForm, &s.cbf, &s.limits, &p)
        .unwrap()
        .with_eso(false, &s.eso, 1e-3);
    let mut qp = CbfFilter::new(CbfForm::Qp, &s.cbf, &s.limits, &p)
        .unwrap()
        .with_eso(false, &s.eso, 1e-3);
    let (mut active, mut compared) = (0, 0);
    for (e, u) in estimates(3000) {
        let a = cf.filter(u, &e);
        let b = qp.filter(u, &e);
        assert_eq!(a.h, b.h);
        assert_eq!(a.modified, b.modified);
        // Both apply where the closed form stays inside the actuator bound.
        let t = cf.terms(&e, &u);
        let (raw, on) = cf.closed_form(&u, &t);
        if raw.amax() < cf.u_hard() {
            compared += 1;
            active += on as usize;
            let tol = 1e-6 * (1.0 + raw.amax());
            assert!(
                (a.u - b.u).amax() < tol,
                "closed form {} vs qp {}",
                a.u,
                b.u
            );
            // The filtered command meets the condition (with its margin).
            assert!(t.condition(&a.u, s.cbf.alpha) >= -1e-9 * t.lf.abs().max(1e-6));
        } else {
            // QP respects the bound.
            assert!(b.u.amax() <= cf.u_hard() * (1.0 + 1e-9));
        }
    }
    assert!(
        active > 100 && compared > 1000,
        "active {active}, compared {compared}"
    );
    let (solves, failures) = qp.qp_stats();
    // Every compared active case was solved by clarabel (the others may be
    // infeasible: the condition needs more than u_hard; then the fallback).
    assert!(
        solves - failures >= active as u64,
        "qp solves {solves}, failures {failures}, active {active}"
    );
}

#[test]
fn nan_and_huge_nominals_are_refused_for_the_filtered_fallback() {
    let s = scenario("sec44.toml");
    let p = Params::from_config(&s.model).unwrap();
    for form in [CbfForm::ClosedForm, CbfForm::Qp] {
        let mut f = CbfFilter::new(form, &s.cbf, &s.limits, &p)
            .unwrap()
            .with_eso(false, &s.eso, 1e-3);
        let e = Estimate {
            q1: Q4::new(0.002, 0.0, 5.0, 3.0),
            q2: Q4::new(0.01, 0.0, 1.0, -0.5),
            q3: Q4::zeros(),
        };
        for (bad, want) in [
            (Input::new(f64::NAN, 0.0), "nonfinite"),
            (Input::new(0.1, f64::INFINITY), "nonfinite"),
            (Input::new(1e6, 0.0), "bounds"),
            (Input::new(0.0, -(f.u_hard() * 1.01)), "bounds"),
        ] {
            let o = f.filter(bad, &e);
            match (o.refused, want) {
                (Some(Refusal::NonFinite), "nonfinite") => {}
                (Some(Refusal::OutOfBounds { magnitude, bound }), "bounds") => {
                    assert!(magnitude > bound && bound == f.u_hard())
                }
                other => panic!("{form}: {bad} gave {other:?}"),
            }
            assert!(o.modified && o.u.iter().all(|v| v.is_finite()));
            assert!(o.u.amax() <= s.limits.u_max[0]);
            // The output is the fallback (here inside the safe set, unmodified by h).
            let fb = f.fallback(&e);
            assert!((o.u - fb).amax() < 1e-6, "{} vs fallback {fb}", o.u);
            // The fallback brakes: opposes the container velocity.
            assert!(fb.x < 0.0 && fb.y > 0.0, "{fb}");
        }
        // A good command passes untouched.
        let o = f.filter(Input::new(0.1, 0.1), &e);
        assert!(o.refused.is_none() && !o.modified && o.u == Input::new(0.1, 0.1));
    }
}

#[test]
fn lie_derivatives_match_the_model() {
    // Continuous L_f h + L_g h u equals dh/dt along the nonlinear plant (q3 =
    // f_q exactly, no disturbance); the sampled-data ones tend to it as dt → 0.
    let s = scenario("sec44.toml");
    let p = Params::from_config(&s.model).unwrap();
    let plant = Plant::new(p);
    let cont = CbfFilter::new(CbfForm::ClosedForm, &s.cbf, &s.limits, &p).unwrap();
    let x = State::from_column_slice(&[0.003, -0.002, 1.0, 2.0, 0.05, 0.03, 0.5, -0.2]);
    let u = Input::new(0.7, -1.1);
    let q = x.fixed_rows::<4>(0).into_owned();
    let dq = x.fixed_rows::<4>(4).into_owned();
    let e = Estimate {
        q1: q,
        q2: dq,
        q3: f_q(&p, &q, &dq),
    };
    let h = |x: &State| h_true(&s, &p, x);
    let xd = plant.deriv(0.0, &x, &u, &Q4::zeros());
    let eps = 1e-7;
    let dh = (h(&(x + xd * eps)) - h(&(x - xd * eps))) / (2.0 * eps);
    let t = cont.terms(&e, &u);
    let lie = t.lf + t.lg.dot(&u);
    assert!(
        (lie - dh).abs() < 1e-6 * dh.abs(),
        "Lie {lie} vs dh/dt {dh}"
    );
    let mut prev = f64::INFINITY;
    for dt in [1e-2, 1e-3, 1e-4, 1e-5] {
        let sd = CbfFilter::new(CbfForm::ClosedForm, &s.cbf, &s.limits, &p)
            .unwrap()
            .with_eso(false, &s.eso, dt);
        let t = sd.terms(&e, &u);
        let err = (t.lf + t.lg.dot(&u) - lie).abs();
        assert!(err < prev, "dt {dt}: error {err} did not shrink");
        prev = err;
    }
    assert!(prev < 1e-3 * lie.abs());
    assert!((t.margin - s.cbf.alpha * H_BACKOFF * s.limits.eta_max.powi(2)).abs() < 1e-18);
}

#[test]
fn fallback_brings_a_moving_container_to_rest_within_eta_max() {
    let s = scenario("sec44.toml");
    let p = Params::from_config(&s.model).unwrap();
    let mut f = CbfFilter::new(CbfForm::ClosedForm, &s.cbf, &s.limits, &p)
        .unwrap()
        .with_eso(false, &s.eso, 1e-3);
    let mut plant = PlantSim::new(&s, &p);
    let mut x = plant.state();
    x[6] = 2.0; // container at 2 m/s and -1 m/s, sloshing at rest
    x[7] = -1.0;
    plant.set_state(x);
    let mut eso = slosh_control::Eso::new(&s.eso, &p).unwrap();
    eso.reset(plant.measure());
    // The estimate starts at zero velocity: let the observer converge first.
    let mut u = Input::zeros();
    let mut max_eta = 0.0f64;
    for _ in 0..10_000 {
        let e = eso.step(1e-3, plant.measure(), u);
        u = f.filter(Input::new(f64::NAN, 0.0), &e).u;
        plant.step(u, Q4::zeros());
        let x = plant.state();
        max_eta = max_eta.max(slosh_model::height::eta_bar(&p, x[0], x[1]));
    }
    let x = plant.state();
    assert!(x[6].hypot(x[7]) < 1e-3, "still moving: {} {}", x[6], x[7]);
    assert!(max_eta < s.limits.eta_max, "braking sloshed to {max_eta}");
    assert!(slosh_model::height::eta_bar(&p, x[0], x[1]) < 0.1 * s.limits.eta_max);
}

#[test]
fn the_clip_projection_is_the_exact_box_constrained_minimiser() {
    use rand::{Rng, SeedableRng};
    use slosh_control::cbf::project_box_halfplane;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let (mut solved, mut infeasible) = (0, 0);
    for case in 0..2000 {
        let bound = rng.random_range(0.5..5.0);
        let u = Input::new(rng.random_range(-8.0..8.0), rng.random_range(-8.0..8.0));
        let mut g = Input::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        if case % 10 == 0 {
            g[case % 2] = 0.0; // a half-plane parallel to a box face
        }
        let b = rng.random_range(-1.5..1.5) * bound * (g.x.abs() + g.y.abs());
        // The largest g·v over the box: the half-plane meets it iff ≥ b.
        let reachable = bound * (g.x.abs() + g.y.abs()) >= b;
        let Some(v) = project_box_halfplane(u, g, b, bound) else {
            assert!(
                !reachable,
                "case {case}: None though the box reaches g·v = b"
            );
            infeasible += 1;
            continue;
        };
        assert!(reachable, "case {case}: an answer for an empty set");
        solved += 1;
        let tol = 1e-9 * (1.0 + u.norm());
        assert!(v.amax() <= bound, "case {case}: {v:?} outside ±{bound}");
        assert!(g.dot(&v) >= b - tol, "case {case}: g·v {} < {b}", g.dot(&v));
        // No feasible point is closer to u (samples of the box, and of the
        // line g·v = b where the optimum usually lies).
        let d = (v - u).norm();
        for _ in 0..400 {
            let w = Input::new(
                rng.random_range(-bound..bound),
                rng.random_range(-bound..bound),
            );
            let on_line = if g.norm() > 0.0 {
                w + g * ((b - g.dot(&w)) / g.norm_squared())
            } else {
                w
            };
            for w in [w, on_line] {
                if w.amax() <= bound && g.dot(&w) >= b {
                    assert!(
                        (w - u).norm() >= d - tol,
                        "case {case}: {w:?} is closer to {u:?} than {v:?}"
                    );
                }
            }
        }
    }
    assert!(
        solved > 1000 && infeasible > 50,
        "{solved} solved, {infeasible} infeasible"
    );
}
