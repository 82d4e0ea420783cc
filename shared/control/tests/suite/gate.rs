//! The safety gate stepped cycle by cycle: vetoes per reason, watchdogs,
//! observer-silent propagation and the live swap.

use slosh_control::cbf::{CbfFilter, CbfForm};
use slosh_control::gate::{AlarmKind, CommandIn, Gate, GateConfig, SwapOutcome, Veto, VetoCounts};
use slosh_control::Estimate;
use slosh_model::{Input, Params, RefPoint, Q4};
use slosh_scenario::Scenario;

const DT: f64 = 1e-3;
const MS: u64 = 1_000_000;

fn scenario() -> Scenario {
    Scenario::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../deploy/scenarios/sec43.toml"
    ))
    .unwrap()
}

fn gate(warmup: u32) -> (Gate, f64) {
    let s = scenario();
    let p = Params::from_config(&s.model).unwrap();
    let cbf = CbfFilter::new(CbfForm::ClosedForm, &s.cbf, &s.limits, &p).unwrap();
    let u_hard = cbf.u_hard();
    let cfg = GateConfig {
        dt: DT,
        controller_timeout: 5,
        observer_timeout: 5,
        warmup,
        track_propagated: 1000,
        max_age_ns: 2 * MS,
    };
    (Gate::new(cfg, cbf, &p, 1), u_hard)
}

/// At rest at (0, 3): a calm estimate.
fn rest() -> Estimate {
    Estimate {
        q1: Q4::new(0.0, 0.0, 0.0, 3.0),
        ..Default::default()
    }
}

fn cmd(id: u32, k: u64, u: Input) -> CommandIn {
    CommandIn {
        controller_id: id,
        seq: k,
        u,
        u_law: u,
        published_ns: k * MS,
    }
}

#[test]
fn valid_command_passes_unchanged() {
    let (mut g, _) = gate(10);
    g.on_estimate(0, rest());
    let u = Input::new(0.1, -0.05);
    let d = g.decide(0, 0, &[cmd(1, 0, u)]);
    assert_eq!(d.veto, None);
    assert!(!d.fallback);
    assert_eq!(d.u, u);
    assert_eq!(g.vetoes.total(), 0);
}

#[test]
fn every_bad_command_is_vetoed_and_counted() {
    let (mut g, u_hard) = gate(10);
    let cases = [
        (cmd(1, 0, Input::new(f64::NAN, 0.0)), Veto::NonFinite),
        (cmd(1, 1, Input::new(0.0, f64::INFINITY)), Veto::NonFinite),
        (cmd(1, 2, Input::new(10.0 * u_hard, 0.0)), Veto::OutOfBounds),
        (cmd(1, 2, Input::new(0.1, 0.0)), Veto::Stale), // meant for cycle 2, now 3
        (
            CommandIn {
                published_ns: 0,
                ..cmd(1, 4, Input::new(0.1, 0.0))
            },
            Veto::Stale, // right seq, 4 ms old
        ),
    ];
    for (k, (c, why)) in cases.iter().enumerate() {
        let k = k as u64;
        g.on_estimate(k, rest());
        let d = g.decide(k, k * MS, &[*c]);
        assert_eq!(d.veto, Some(*why), "cycle {k}");
        assert!(d.fallback);
        assert!(d.u.iter().all(|v| v.is_finite()) && d.u.amax() <= u_hard);
    }
    assert_eq!(g.vetoes.non_finite, 2);
    assert_eq!(g.vetoes.out_of_bounds, 1);
    assert_eq!(g.vetoes.stale, 2);
    assert_eq!(g.fallback_cycles, 5);
    assert!(g.max_abs_u <= u_hard);
}

#[test]
fn commands_from_other_controllers_are_never_applied() {
    let (mut g, _) = gate(10);
    g.on_estimate(0, rest());
    let d = g.decide(0, 0, &[cmd(7, 0, Input::new(0.3, 0.3))]);
    assert_eq!(g.vetoes.wrong_controller, 1);
    assert_eq!(d.veto, Some(Veto::Missing));
    assert!(d.fallback);
    assert_ne!(d.u, Input::new(0.3, 0.3));
}

#[test]
fn cbf_modification_is_counted_and_the_filtered_command_applied() {
    let (mut g, _) = gate(10);
    // Sloshing mass displaced to 99 % of the η̄ limit and moving outwards:
    // pushing it further must be modified.
    let s = scenario();
    let p = Params::from_config(&s.model).unwrap();
    let r = 0.99 * s.limits.eta_max / p.eta_gain;
    let est = Estimate {
        q1: Q4::new(r, 0.0, 0.0, 3.0),
        q2: Q4::new(0.05, 0.0, 0.0, 0.0),
        q3: Q4::zeros(),
    };
    g.on_estimate(0, est);
    // Container acceleration −x drives the sloshing mass towards +x.
    let u = Input::new(-0.5, 0.0);
    let d = g.decide(0, 0, &[cmd(1, 0, u)]);
    assert_eq!(d.veto, Some(Veto::CbfModified));
    assert!(!d.fallback);
    assert!(
        d.u.x > u.x,
        "filter must reduce the outward push: {:?}",
        d.u
    );
    assert_eq!(g.vetoes.cbf_modified, 1);
}

#[test]
fn silent_controller_raises_alarm_after_timeout_and_recovers() {
    let (mut g, _) = gate(10);
    for k in 0..4 {
        g.on_estimate(k, rest());
        let d = g.decide(k, k * MS, &[]);
        assert_eq!(d.veto, Some(Veto::Missing));
        assert!(!g.controller_silent());
    }
    g.on_estimate(4, rest());
    g.decide(4, 4 * MS, &[]);
    assert!(g.controller_silent());
    g.on_estimate(5, rest());
    let d = g.decide(5, 5 * MS, &[cmd(1, 5, Input::new(0.1, 0.0))]);
    assert_eq!(d.veto, None);
    assert!(!g.controller_silent());
    let kinds: Vec<_> = g.alarms.iter().map(|a| (a.cycle, a.kind)).collect();
    assert_eq!(
        kinds,
        vec![
            (4, AlarmKind::ControllerSilent),
            (5, AlarmKind::ControllerRecovered)
        ]
    );
    assert_eq!(g.vetoes.missing, 5);
}

#[test]
fn silent_observer_is_replaced_by_model_propagation() {
    let (mut g, _) = gate(10);
    // The container moves at 0.2 m/s in x: propagation must carry it on.
    let est = Estimate {
        q1: Q4::new(0.0, 0.0, 1.0, 3.0),
        q2: Q4::new(0.0, 0.0, 0.2, 0.0),
        q3: Q4::zeros(),
    };
    g.on_estimate(0, est);
    g.decide(0, 0, &[cmd(1, 0, Input::zeros())]);
    let mut propagated = 0;
    for k in 1..=10 {
        let d = g.decide(k, k * MS, &[cmd(1, k, Input::zeros())]);
        propagated += d.propagated as u32;
    }
    assert_eq!(propagated, 10);
    assert!(g
        .alarms
        .iter()
        .any(|a| a.kind == AlarmKind::ObserverSilent && a.cycle == 5));
}

#[test]
fn swap_takes_effect_after_warmup_with_small_du() {
    let (mut g, _) = gate(20);
    let u = Input::new(0.2, 0.1);
    g.request_swap(2, 0);
    for k in 0..19 {
        g.on_estimate(k, rest());
        let d = g.decide(k, k * MS, &[cmd(1, k, u), cmd(2, k, u * 1.01)]);
        assert_eq!(d.active, 1);
        assert_eq!(d.u, u, "shadow commands are not applied");
    }
    g.on_estimate(19, rest());
    let d = g.decide(19, 19 * MS, &[cmd(1, 19, u), cmd(2, 19, u * 1.01)]);
    assert_eq!(d.active, 2);
    let ev = d.swap.expect("swap ends at the 20th valid shadow command");
    assert_eq!(
        (ev.cycle, ev.from, ev.to, ev.outcome),
        (19, 1, 2, SwapOutcome::Switched)
    );
    assert!((ev.du - (u * 0.01).norm()).abs() < 1e-12);
    assert_eq!(d.u, u * 1.01);
    // The old controller's commands are now wrong-controller.
    g.on_estimate(20, rest());
    g.decide(20, 20 * MS, &[cmd(1, 20, u), cmd(2, 20, u)]);
    assert_eq!(g.vetoes.wrong_controller, 1);
}

#[test]
fn swap_to_an_invalid_controller_is_refused_and_old_stays() {
    let (mut g, _) = gate(20);
    let u = Input::new(0.2, 0.1);
    g.request_swap(3, 0);
    for k in 0..5 {
        g.on_estimate(k, rest());
        g.decide(k, k * MS, &[cmd(1, k, u), cmd(3, k, u)]);
    }
    g.on_estimate(5, rest());
    let d = g.decide(
        5,
        5 * MS,
        &[cmd(1, 5, u), cmd(3, 5, Input::new(f64::NAN, 0.0))],
    );
    let ev = d.swap.expect("refused at the invalid command");
    assert_eq!(ev.outcome, SwapOutcome::RefusedInvalid);
    assert_eq!(d.active, 1);
    assert_eq!(d.u, u);
    assert_eq!(g.shadow(), None);
}

#[test]
fn aborted_swap_is_logged_refused_and_old_stays() {
    let (mut g, _) = gate(20);
    let u = Input::new(0.2, 0.1);
    g.request_swap(4, 0);
    g.on_estimate(0, rest());
    g.decide(0, 0, &[cmd(1, 0, u), cmd(4, 0, u)]);
    let ev = g.abort_swap(1).expect("a swap was under way");
    assert_eq!(
        (ev.from, ev.to, ev.outcome),
        (1, 4, SwapOutcome::RefusedSilent)
    );
    assert_eq!(g.shadow(), None);
    assert_eq!(g.abort_swap(2), None, "nothing left to abort");
    g.on_estimate(1, rest());
    let d = g.decide(1, MS, &[cmd(1, 1, u), cmd(4, 1, u)]);
    assert_eq!((d.active, d.u), (1, u));
    assert_eq!(
        g.vetoes.wrong_controller, 1,
        "the aborted shadow is now a stranger"
    );
}

#[test]
fn without_filtering_valid_commands_pass_and_bad_ones_still_vetoed() {
    let (mut g, u_hard) = gate(10);
    g.set_filtering(false);
    // The state where the CBF would modify (see above): pass-through applies it.
    let s = scenario();
    let p = Params::from_config(&s.model).unwrap();
    let r = 0.99 * s.limits.eta_max / p.eta_gain;
    let est = Estimate {
        q1: Q4::new(r, 0.0, 0.0, 3.0),
        q2: Q4::new(0.05, 0.0, 0.0, 0.0),
        q3: Q4::zeros(),
    };
    g.on_estimate(0, est);
    let u = Input::new(-0.5, 0.0);
    let d = g.decide(0, 0, &[cmd(1, 0, u)]);
    assert_eq!((d.veto, d.u), (None, u));
    g.on_estimate(1, est);
    let d = g.decide(1, MS, &[cmd(1, 1, Input::new(f64::NAN, 0.0))]);
    assert_eq!(d.veto, Some(Veto::NonFinite));
    assert!(d.fallback && d.u.iter().all(|v| v.is_finite()) && d.u.amax() <= u_hard);
}

#[test]
fn with_the_observer_silent_the_fallback_tracks_the_plan_then_brakes() {
    let mut s = scenario();
    s.faults.track_propagated_cycles = 100;
    let mut g = slosh_control::stages::make_gate(&s, Some(CbfForm::ClosedForm), false).unwrap();
    // Moving at 0.2 m/s in x on a plan that keeps going at 0.2 m/s; from
    // cycle 1 on neither the observer nor the controller says anything.
    let v = 0.2;
    let plan = |k: u64| RefPoint {
        t: k as f64 * DT,
        q: Q4::new(0.0, 0.0, 1.0 + v * k as f64 * DT, 3.0),
        dq: Q4::new(0.0, 0.0, v, 0.0),
        ..Default::default()
    };
    g.on_estimate(
        0,
        Estimate {
            q1: plan(0).q,
            q2: plan(0).dq,
            q3: Q4::zeros(),
        },
    );
    let mut ux = Vec::new();
    for k in 0..400 {
        g.set_reference(plan(k));
        let d = g.decide(k, k * MS, &[]);
        assert!(d.fallback);
        ux.push(d.u.x);
    }
    // On the plan the tracker needs (almost) no input: the propagated
    // estimate keeps the container moving with it.
    let track = ux[1..100].iter().fold(0.0f64, |m, u| m.max(u.abs()));
    assert!(
        track < 0.02,
        "tracking on the propagation: max |u_x| {track}"
    );
    // Past the window the fallback brakes: it decelerates against +x.
    assert!(
        ux[150..400].iter().all(|&u| u < -1e-3),
        "braking: u_x {:?}",
        &ux[150..160]
    );
}

#[test]
fn a_silent_observer_is_propagated_exactly_while_the_container_moves_and_sloshes() {
    // The true plant: the model plus a constant acceleration disturbance a,
    // which an ESO would carry in q̂3 = f_q(q̂) + a. The gate, told the
    // state once, must follow it on its own: q̂3's model part recomputed at
    // each propagated state, the disturbance part held.
    let (mut g, _) = gate(10);
    let s = scenario();
    let p = Params::from_config(&s.model).unwrap();
    let plant = slosh_model::Plant::new(p);
    let a = Q4::new(0.02, -0.01, 0.05, 0.0);
    let step = |x: &slosh_model::State, u: Input| {
        let mut f = |t: f64, x: &slosh_model::State| {
            let mut d = plant.deriv(t, x, &u, &Q4::zeros());
            for i in 0..4 {
                d[4 + i] += a[i];
            }
            d
        };
        slosh_model::integrate::rk4_step(&mut f, 0.0, x, DT)
    };
    let estimate = |x: &slosh_model::State| {
        let (q, dq) = (
            x.fixed_rows::<4>(0).into_owned(),
            x.fixed_rows::<4>(4).into_owned(),
        );
        Estimate {
            q1: q,
            q2: dq,
            q3: slosh_control::mj::f_q(&p, &q, &dq) + a,
        }
    };
    let h_true = |x: &slosh_model::State| {
        s.limits.eta_max.powi(2)
            - p.eta_gain.powi(2) * (x[0] * x[0] + x[1] * x[1])
            - s.cbf.c_eps * (x[4] * x[4] + x[5] * x[5])
    };
    // Moving at 1 m/s diagonally, sloshing 2 mm out of phase on both axes.
    let mut x =
        slosh_model::State::from_column_slice(&[0.002, -0.0015, 1.0, 3.0, 0.01, 0.02, 0.8, 0.6]);
    let h0 = h_true(&x);
    g.on_estimate(0, estimate(&x));
    let u = Input::new(0.3, -0.2);
    let d = g.decide(0, 0, &[cmd(1, 0, u)]);
    assert!(!d.propagated);
    let mut u_applied = d.u;
    let mut worst = 0.0f64;
    for k in 1..=200u64 {
        x = step(&x, u_applied);
        let d = g.decide(k, k * MS, &[cmd(1, k, u)]);
        assert!(d.propagated, "cycle {k}");
        worst = worst.max((d.h - h_true(&x)).abs());
        u_applied = d.u;
    }
    // 200 ms of sloshing (a third of a period): h from the propagation
    // equals h of the true state to rounding.
    let scale = s.limits.eta_max.powi(2);
    assert!(worst < 1e-9 * scale, "h off by {worst:e} (of {scale:e})");
    assert!(
        (h_true(&x) - h0).abs() > 1e-3 * scale,
        "the sloshing did not change h: the test would not see a stale q̂3"
    );
}

/// The summary's names for the reasons are the report's keys, one each.
#[test]
fn every_veto_reason_is_named_by_its_key_in_the_counts() {
    let counts = serde_json::to_value(VetoCounts::default()).unwrap();
    let mut keys: Vec<&str> = counts
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    let mut ours: Vec<&str> = Veto::ALL.iter().map(|v| v.key()).collect();
    keys.sort_unstable();
    ours.sort_unstable();
    assert_eq!(ours, keys);
    for v in Veto::ALL {
        assert_eq!(serde_json::to_value(v).unwrap(), v.key());
    }
}
