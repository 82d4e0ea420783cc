//! What the controller process does besides its law: the injected faults
//! (`--inject`) and the dry run before READY.

use slosh_control::chain::{ControllerIn, Stage};
use slosh_control::stage::ControllerStage;
use slosh_model::{Input, Reference, Q4};
use slosh_node::clock::now_ns;
use slosh_node::stats::Latency;
use slosh_scenario::Fault;

/// The command (u, u_law, seq) as a fault injected at this cycle makes it:
/// NaN, 1e6 m/s², or the previous cycle's seq (silent is not sending).
pub fn corrupt(fault: Option<Fault>, u: Input, u_law: Input, seq: u64) -> (Input, Input, u64) {
    match fault {
        Some(Fault::Nan) => {
            let nan = Input::new(f64::NAN, f64::NAN);
            (nan, nan, seq)
        }
        Some(Fault::Huge) => {
            let huge = Input::new(1e6, -1e6);
            (huge, huge, seq)
        }
        Some(Fault::Stale) => (u, u_law, seq.saturating_sub(1)),
        _ => (u, u_law, seq),
    }
}

/// Cycles of the dry run that measures the law and touches its memory.
const DRY_RUN_CYCLES: usize = 200;

/// Run a copy of the law on the reference itself (estimate = reference
/// point) for [`DRY_RUN_CYCLES`] consecutive cycles from the middle of the
/// move (where swaps happen, and consecutive like the loop's, so warm
/// starts work as they will): its compute p99 (ns) for the launcher's CPU
/// budget; the heap and stack it touches are mapped before the lock.
pub fn dry_run(mut stage: ControllerStage, reference: &impl Reference, dt: f64) -> u64 {
    let mut lat = Latency::new();
    let t_mid = 0.5 * reference.duration();
    for i in 0..DRY_RUN_CYCLES {
        let t = t_mid + i as f64 * dt;
        let r = reference.at(t);
        let est = slosh_control::Estimate {
            q1: r.q,
            q2: r.dq,
            q3: Q4::zeros(),
        };
        let t0 = now_ns();
        let input = ControllerIn {
            est: &est,
            r: &r,
            applied: None,
        };
        let _ = core::hint::black_box(stage.step(i as u64, input));
        lat.record_span(t0, now_ns());
    }
    lat.p99_ns()
}
