//! The in-process loop through the safety gate: equal to the plain loop
//! without events, and for random swap sequences and kills every run ends
//! on target within η̄ max, reproducibly.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use slosh_control::gate::SwapOutcome;
use slosh_control::gated::{self, LoopEvent};
use slosh_control::{sim, CbfForm, Law};
use slosh_plan::plan_scenario;
use slosh_scenario::Scenario;

/// Final error allowed on a deterministic path (in-process: no deadline
/// misses, no machine noise). loop.goal_tolerance_m (20 mm) is what a
/// realtime run is judged by; these runs end within 1 mm.
const DETERMINISTIC_TOL: f64 = 2e-3;

fn scenario(name: &str) -> Scenario {
    Scenario::load(format!(
        "{}/../../deploy/scenarios/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

#[test]
fn without_events_the_gated_loop_is_the_plain_loop() {
    let s = scenario("sec43");
    let plan = plan_scenario(&s).unwrap();
    for (law, cbf) in [(Law::Tsmc, Some(CbfForm::ClosedForm)), (Law::Smc, None)] {
        let a = sim::run(&s, &*plan.trajectory, law, cbf, 1).unwrap();
        let b = gated::run(&s, &*plan.trajectory, law, cbf, 1, &[]).unwrap();
        assert_eq!(a.x_final, b.x_final, "{law}");
        assert_eq!(a.indices.final_error, b.indices.final_error);
        assert!(b.swaps.is_empty());
    }
}

/// A law asking for more than the actuator bound (LQR on table41, whose
/// plan rides η̄ max: the CBF holds the container back and LQR's command
/// grows to ~200 m/s²) is saturated at ±u_hard in the plain loop exactly as
/// the stack's controller stage does, so both loops agree. Before, the plain
/// loop's filter refused the command and braked, and the container stopped
/// 2.8 m short (the stack: 0.14 m).
#[test]
fn a_law_beyond_the_actuator_bound_is_saturated_alike_in_both_loops() {
    let s = scenario("table41");
    let plan = plan_scenario(&s).unwrap();
    let cbf = Some(CbfForm::ClosedForm);
    let a = sim::run(&s, &*plan.trajectory, Law::Lqr, cbf, 1).unwrap();
    let b = gated::run(&s, &*plan.trajectory, Law::Lqr, cbf, 1, &[]).unwrap();
    assert!(a.rows.iter().all(|r| r.u_nom.amax() <= s.limits.u_hard()));
    assert_eq!(a.x_final, b.x_final);
    assert!(a.indices.final_error < 0.5, "{}", a.indices.final_error);
}

#[test]
fn a_swap_happens_at_exactly_its_cycle_bumplessly() {
    let s = scenario("sec43");
    let plan = plan_scenario(&s).unwrap();
    let ev = [
        LoopEvent::Swap {
            law: Law::Lqr,
            at: 3.0,
        },
        LoopEvent::Swap {
            law: Law::Smc,
            at: 6.0,
        },
    ];
    let r = gated::run(
        &s,
        &*plan.trajectory,
        Law::Tsmc,
        Some(CbfForm::ClosedForm),
        1,
        &ev,
    )
    .unwrap();
    let got: Vec<(u64, u32, u32, SwapOutcome)> = r
        .swaps
        .iter()
        .map(|w| (w.cycle, w.from, w.to, w.outcome))
        .collect();
    assert_eq!(
        got,
        [
            (3000, 1, 2, SwapOutcome::Switched),
            (6000, 2, 3, SwapOutcome::Switched)
        ]
    );
    // The shadow sends u_{k−1}: the switch cycle applies the previous input
    // up to one period's change of the CBF-filtered command.
    assert!(r.max_du_at_switch < 0.02, "{}", r.max_du_at_switch);
    assert!(
        r.indices.final_error < DETERMINISTIC_TOL,
        "{}",
        r.indices.final_error
    );
    assert!(r.indices.max_eta <= r.indices.eta_max);
}

/// Random sequences of swaps (any law, any order) and kills of the active
/// controller: each run ends within 2 mm of the goal with η̄ ≤ η̄ max, and
/// running it again gives the same input sequence bit for bit.
#[test]
fn random_swap_and_kill_sequences_end_on_target_reproducibly() {
    let s = scenario("sec43");
    let plan = plan_scenario(&s).unwrap();
    let t_f = plan.t_f;
    let laws = [Law::Tsmc, Law::Smc, Law::Lqr, Law::Lmpc];
    let mut rng = ChaCha8Rng::seed_from_u64(20261216);
    let cases = 50;
    for case in 0..cases {
        let first = laws[rng.random_range(0..4)];
        let n = rng.random_range(1..=3);
        let mut t = 0.5;
        let mut ev = Vec::new();
        for _ in 0..n {
            // At least the warm-up plus the restart delay apart.
            t += rng.random_range(0.4..(t_f / n as f64).max(0.5));
            if rng.random_bool(0.25) {
                ev.push(LoopEvent::Kill { at: t });
                t += 0.3;
            } else {
                ev.push(LoopEvent::Swap {
                    law: laws[rng.random_range(0..4)],
                    at: t,
                });
            }
        }
        let run = || {
            gated::run(
                &s,
                &*plan.trajectory,
                first,
                Some(CbfForm::ClosedForm),
                case,
                &ev,
            )
            .unwrap()
        };
        let r = run();
        let what = format!("case {case}: {first} then {ev:?}: swaps {:?}", r.swaps);
        assert!(
            r.indices.final_error <= DETERMINISTIC_TOL,
            "{what}: final error {}",
            r.indices.final_error
        );
        assert!(
            r.indices.max_eta <= r.indices.eta_max,
            "{what}: eta {}",
            r.indices.max_eta
        );
        let switched = r
            .swaps
            .iter()
            .filter(|w| w.outcome == SwapOutcome::Switched)
            .count();
        assert_eq!(switched, ev.len(), "{what}");
        assert_eq!(run().u, r.u, "{what}: not reproducible");
    }
}

/// One to three lost commands of the active controller, at times spread
/// over sec43's move, for each law (SMC chatters ±1 m/s² from cycle to
/// cycle): the fallback drives for exactly those cycles, the law resumes
/// without a bias, and the move ends within 2 mm of the goal with η̄ ≤
/// η̄ max and the CBF never braking. Before the resume was averaged one
/// lost SMC command at 3 s ended 71 mm off (24 cycles braked by the CBF).
#[test]
fn a_few_lost_commands_leave_the_move_on_target() {
    let s = scenario("sec43");
    let plan = plan_scenario(&s).unwrap();
    for law in [Law::Smc, Law::Tsmc, Law::Lqr] {
        for (at, cycles) in [(1.5, 1), (3.0, 1), (4.5, 3), (6.0, 2), (7.2, 1)] {
            let ev = [LoopEvent::Silent { at, cycles }];
            let cbf = Some(CbfForm::ClosedForm);
            let r = gated::run(&s, &*plan.trajectory, law, cbf, 1, &ev).unwrap();
            let what = format!("{law}, {cycles} lost at {at} s");
            assert_eq!(r.vetoes.missing, cycles, "{what}");
            assert_eq!(r.fallback_cycles, cycles, "{what}");
            assert_eq!(r.vetoes.cbf_modified, 0, "{what}: {:?}", r.vetoes);
            assert!(
                r.indices.final_error <= DETERMINISTIC_TOL,
                "{what}: final error {}",
                r.indices.final_error
            );
            assert!(r.indices.max_eta <= r.indices.eta_max, "{what}");
        }
    }
}
