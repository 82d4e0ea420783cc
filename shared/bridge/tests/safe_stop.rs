//! The plant's safe stop as the plant runs it: the closed loop (ESO, law,
//! CBF) moves the container until the safety filter falls silent at cycle
//! K, the plant holds the last input for `faults.safety_timeout_cycles`,
//! then brakes with its latched stop from the state it has then. Swept over
//! K across each shipped scenario's move, for LQR and TSMC.

use slosh_bridge::Latched;
use slosh_control::chain::Chain;
use slosh_control::plant::actuator;
use slosh_control::{CbfForm, Law};
use slosh_model::height::eta_bar;
use slosh_model::Reference;
use slosh_scenario::Scenario;

/// The scenario's whole reference (every phase).
fn reference(s: &Scenario) -> Box<dyn Reference> {
    let phases = slosh_plan::moves::plan_phases(s).expect("plan");
    Box::new(slosh_plan::moves::schedule(&phases).expect("schedule"))
}

fn scenario(name: &str) -> Scenario {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/scenarios/");
    Scenario::load(format!("{path}{name}.toml")).expect("scenario")
}

/// Peak η̄ (m) and the container's speed 4 s after a silence from cycle
/// `silent_from`.
fn silence_at(s: &Scenario, plan: &dyn Reference, law: Law, silent_from: u64) -> (f64, f64) {
    let params = slosh_control::stages::params_of(s).unwrap();
    let seed = s.disturbance.seed;
    let mut cl = Chain::new(s, law, Some(CbfForm::ClosedForm), seed, plan).unwrap();
    let dt = 1.0 / s.loop_.rate_hz;
    let (lim, timeout) = (&s.limits, s.faults.safety_timeout_cycles as u64);
    let mut stop = Latched::new(
        lim.eta_max,
        lim.u_max,
        params.omega1,
        params.zeta1,
        params.eta_gain,
    );
    let mut peak: f64 = 0.0;
    let mut last = cl.u_prev();
    let n = silent_from + timeout + 4000;
    for k in 0..n {
        let x = cl.axis.plant.state();
        peak = peak.max(eta_bar(&params, x[0], x[1]));
        if k < silent_from {
            cl.cycle(plan);
            last = cl.u_prev();
            continue;
        }
        // Silent: the held input, then the latched stop.
        let held = last;
        if k >= silent_from + timeout {
            stop.enter(k, &x);
        }
        let u = stop.input(k, dt, [x[6], x[7]]).unwrap_or(held);
        let d = cl.axis.noise.sample(k);
        cl.axis.plant.step(u, d);
        last = actuator(u, s.limits.u_hard());
    }
    let x = cl.axis.plant.state();
    (peak, x[6].hypot(x[7]))
}

/// The worst peak η̄ (m, with its cycle) over silences every `1/60` of the
/// move, and the largest speed left 4 s after one.
fn sweep(name: &str, law: Law) -> (f64, u64, f64) {
    let s = scenario(name);
    let plan = reference(&s);
    let steps = (plan.duration() * s.loop_.rate_hz) as u64;
    let (mut worst, mut at, mut v_left) = (0.0f64, 0, 0.0f64);
    for k in (0..steps).step_by((steps / 60).max(1) as usize) {
        let (peak, v) = silence_at(&s, &*plan, law, k);
        v_left = v_left.max(v);
        if peak > worst {
            (worst, at) = (peak, k);
        }
    }
    eprintln!(
        "{name} {law:?}: worst η̄ {:.2} mm (silent from cycle {at})",
        worst * 1e3
    );
    (worst, at, v_left)
}

#[test]
fn a_silent_safety_filter_on_the_thesis_rig_moves_stops_within_eta_max() {
    // sec42: 0 -> 0.8 m -> 0 in 1 s each, the liquid leaning hard under
    // 8.1 m/s². Stopping as if the liquid hung at rest peaked at 57.9 mm
    // here (silent from cycle 287).
    for name in ["sec42", "sec42-out"] {
        let eta_max = scenario(name).limits.eta_max;
        for law in [Law::Lqr, Law::Tsmc] {
            let (worst, at, v) = sweep(name, law);
            assert!(v < 1e-3, "{name} {law:?}: still moving at {v} m/s");
            assert!(
                worst <= eta_max,
                "{name} {law:?} silent from cycle {at}: η̄ peaks at {:.1} mm, η̄ max {:.1} mm",
                worst * 1e3,
                eta_max * 1e3
            );
        }
    }
}

#[test]
fn a_silent_safety_filter_elsewhere_stops_within_the_swing_the_liquid_already_has() {
    // Measured with this stop (and with the one that took the liquid as
    // hanging at rest), worst η̄ of LQR and TSMC / η̄ max:
    //   sec41 46.4 (58.2) / 50 mm, sec43 4.4 (6.3) / 10, sec44 10.5 (15.2)
    //   / 10, table41 3.44 (5.05) / 2.5.
    // sec44 and table41 go over: the liquid swings when the filter falls
    // silent, and with u_max = 0.5 m/s² no open-loop stop damps a swing
    // that size. Bounded here so that a better stop or a worse one shows.
    for (name, bound) in [
        ("sec41", 1.0),
        ("sec43", 1.0),
        ("sec44", 1.1),
        ("table41", 1.45),
    ] {
        let eta_max = scenario(name).limits.eta_max;
        for law in [Law::Lqr, Law::Tsmc] {
            let (worst, at, _) = sweep(name, law);
            assert!(
                worst <= bound * eta_max,
                "{name} {law:?} silent from cycle {at}: η̄ peaks at {:.2} mm, bound {:.2} mm",
                worst * 1e3,
                bound * eta_max * 1e3
            );
        }
    }
}
