//! The decision rule stepped without shared memory: the collector and the
//! real gate (built as the process builds it) against fake ports, on a
//! clock the test sets.

use slosh_control::stages::make_gate;
use slosh_control::CbfForm;
use slosh_model::RefPoint;
use slosh_node::ProcError;
use slosh_scenario::Scenario;
use slosh_wire::*;

use crate::cycle::{Collector, Timing};
use crate::decide::{Fx, Io};

const PERIOD: u64 = 1_000_000;
const US: u64 = 1_000;
/// Measurement{k}'s publish stamp.
fn m_pub(k: u64) -> u64 {
    1_000_000_000 + k * PERIOD
}

/// Ports that keep what is sent; the container at rest at the origin.
#[derive(Default)]
struct Fake {
    est_seq: Option<u64>,
    sent: Vec<Actuation>,
    status: Vec<Status>,
    now: u64,
}

impl Io for Fake {
    fn latest_estimate(&mut self) -> Option<Estimate> {
        self.est_seq.map(|seq| Estimate {
            seq,
            t: seq as f64 * 1e-3,
            ..Default::default()
        })
    }
    fn reference(&mut self, t: f64) -> RefPoint {
        RefPoint {
            t,
            ..Default::default()
        }
    }
    fn send(&mut self, a: Actuation) -> Result<(), ProcError> {
        self.sent.push(a);
        Ok(())
    }
    fn report(&mut self, s: Status) {
        self.status.push(s);
    }
    fn now(&self) -> u64 {
        self.now
    }
}

struct Filter {
    fx: Fx<Fake>,
    cycles: Collector,
    timing: Timing,
}

impl Filter {
    /// The realtime filter of sec43, controller 1 active; `swap_at` as
    /// `--swap-at`.
    fn new(swap_at: Option<(u32, u64)>) -> Self {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../deploy/scenarios/sec43.toml"
        );
        let scenario = Scenario::load(std::path::Path::new(path)).unwrap();
        let mut gate = make_gate(&scenario, Some(CbfForm::ClosedForm), true).unwrap();
        if let Some((id, k)) = swap_at {
            assert!(gate.schedule_swap(id, k));
        }
        Self {
            fx: Fx::new(gate, Fake::default(), 1e-3),
            cycles: Collector::default(),
            timing: Timing::new(PERIOD, true),
        }
    }

    /// Measurement{k} and Estimate{k} are out (the plant and observer ran).
    fn measured(&mut self, k: u64, now: u64) {
        self.fx.io.est_seq = Some(k);
        let m = Measurement {
            seq: k,
            chain: Chain {
                m_pub: m_pub(k),
                ..Default::default()
            },
            ..Default::default()
        };
        self.cycles.learn(Some(m), now);
    }

    /// Controller `id`'s command for cycle `seq` (answering Measurement
    /// `answers`) arrives at `now`; the cycle decided then, if any.
    fn command(&mut self, id: u32, seq: u64, answers: u64, u: [f64; 2], now: u64) -> Option<u64> {
        let c = Command {
            seq,
            t: seq as f64 * 1e-3,
            controller_id: id,
            u,
            u_law: u,
            chain: Chain {
                m_pub: m_pub(answers),
                c_pub: now - 5 * US,
                ..Default::default()
            },
            ..Default::default()
        };
        self.fx.io.now = now;
        self.cycles.intake(&mut self.fx, &[c], now).unwrap();
        self.cycles
            .decide_if_due(&mut self.fx, &self.timing, now)
            .unwrap()
    }

    /// The clock reaches `now` with nothing received.
    fn tick(&mut self, now: u64) -> Option<u64> {
        self.fx.io.now = now;
        self.cycles
            .decide_if_due(&mut self.fx, &self.timing, now)
            .unwrap()
    }

    fn sent(&self) -> &[Actuation] {
        &self.fx.io.sent
    }
}

#[test]
fn a_cycle_is_decided_as_soon_as_the_active_command_arrives() {
    let mut f = Filter::new(None);
    f.measured(0, m_pub(0) + 10 * US);
    // Waiting: the next wake is the give-up, 70 % of the period.
    assert_eq!(f.tick(m_pub(0) + 40 * US), None);
    assert_eq!(
        f.cycles.next_wake(&f.timing, m_pub(0) + 40 * US),
        m_pub(0) + 700 * US
    );
    let k = f.command(1, 0, 0, [0.1, -0.05], m_pub(0) + 60 * US);
    assert_eq!(k, Some(0));
    let a = f.sent()[0];
    assert_eq!((a.seq, a.active_controller, a.flags), (0, 1, 0));
    assert_eq!(a.u, [0.1, -0.05], "applied as sent");
    assert_eq!(f.fx.gate.vetoes.total(), 0);
}

#[test]
fn a_silent_controller_is_given_up_at_70_percent_then_at_40() {
    let mut f = Filter::new(None);
    f.measured(0, m_pub(0) + 10 * US);
    assert_eq!(f.tick(m_pub(0) + 699 * US), None);
    assert_eq!(f.tick(m_pub(0) + 700 * US), Some(0));
    let a = f.sent()[0];
    assert_eq!(a.active_controller, 0, "the fallback drove");
    assert_eq!(a.flags, actuation_flags::VETO | actuation_flags::SILENT);
    assert!(a.u.iter().all(|v| v.is_finite()));
    // Known silent: the next cycle is given up at 40 % of the period.
    f.measured(1, m_pub(1) + 10 * US);
    assert_eq!(f.tick(m_pub(1) + 399 * US), None);
    assert_eq!(f.tick(m_pub(1) + 400 * US), Some(1));
    assert_eq!(f.fx.gate.vetoes.missing, 2);
}

#[test]
fn a_command_after_its_cycle_was_decided_is_late_and_decides_nothing() {
    let mut f = Filter::new(None);
    f.measured(0, m_pub(0) + 10 * US);
    assert_eq!(f.tick(m_pub(0) + 700 * US), Some(0));
    // Cycle 0's command, 50 µs after the give-up: dropped, not filed
    // against cycle 1 (which would then be decided early).
    assert_eq!(f.command(1, 0, 0, [0.1, 0.0], m_pub(0) + 750 * US), None);
    assert_eq!(f.fx.n.late, 1);
    assert_eq!(f.sent().len(), 1);
    f.measured(1, m_pub(1) + 10 * US);
    assert_eq!(
        f.tick(m_pub(1) + 100 * US),
        None,
        "cycle 1 has no command yet"
    );
    assert_eq!(f.command(1, 1, 1, [0.2, 0.0], m_pub(1) + 120 * US), Some(1));
    // Applied (faded in from the fallback's input, as after any silence).
    let a = f.sent()[1];
    assert_eq!(
        (a.active_controller, a.flags, a.u_nominal),
        (1, 0, [0.2, 0.0])
    );
    // A command that answers Measurement{2} but carries seq 1 (a stale
    // controller): it answers cycle 2 and is vetoed as stale.
    f.measured(2, m_pub(2) + 10 * US);
    assert_eq!(f.command(1, 1, 2, [0.3, 0.0], m_pub(2) + 80 * US), Some(2));
    assert_eq!(f.fx.gate.vetoes.stale, 1);
    assert_eq!(f.sent()[2].active_controller, 0, "the fallback drove");
    assert_eq!(f.fx.n.late, 1);
}

#[test]
fn during_a_swap_a_cycle_waits_for_the_shadow_a_fifth_of_a_period() {
    let mut f = Filter::new(Some((2, 0)));
    f.measured(0, m_pub(0) + 10 * US);
    assert_eq!(f.command(1, 0, 0, [0.1, 0.0], m_pub(0) + 50 * US), None);
    assert_eq!(
        f.cycles.next_wake(&f.timing, m_pub(0) + 60 * US),
        m_pub(0) + 250 * US,
        "the active answer plus a fifth of a period"
    );
    assert_eq!(f.command(2, 0, 0, [0.0, 0.0], m_pub(0) + 90 * US), Some(0));
    assert_eq!(f.fx.n.shadow, 1);
    assert_eq!(f.sent()[0].u, [0.1, 0.0], "the active command is applied");
    // A shadow that does not answer delays the cycle by the fifth only.
    f.measured(1, m_pub(1) + 10 * US);
    assert_eq!(f.command(1, 1, 1, [0.1, 0.0], m_pub(1) + 50 * US), None);
    assert_eq!(f.tick(m_pub(1) + 249 * US), None);
    assert_eq!(f.tick(m_pub(1) + 250 * US), Some(1));
    assert_eq!(f.sent()[1].active_controller, 1);
}

#[test]
fn a_swap_switches_at_the_warm_up_boundary_and_the_new_id_is_waited_for() {
    let mut f = Filter::new(Some((2, 0)));
    let mut applied = [0.0, 0.0];
    let mut k = 0;
    // Controller 1 sends a ramp; the shadow sends the input applied last
    // (u_{k−1}), as ControllerStage does.
    while f.fx.gate.active() == 1 {
        assert!(k < 60, "no switch by cycle {k}");
        f.measured(k, m_pub(k) + 10 * US);
        let u1 = [0.001 * k as f64, 0.0];
        assert_eq!(f.command(1, k, k, u1, m_pub(k) + 50 * US), None);
        assert_eq!(f.command(2, k, k, applied, m_pub(k) + 70 * US), Some(k));
        applied = f.sent()[k as usize].u;
        k += 1;
    }
    let switch = k - 1;
    // The warm-up is 50 good shadow commands from cycle 0.
    assert_eq!(switch, 49);
    let a = f.sent()[switch as usize];
    assert_eq!(a.active_controller, 2);
    assert!(
        (a.u[0] - 0.001 * 48.0).abs() < 1e-12,
        "bumpless: the switch applies u_(k-1), got {:?}",
        a.u
    );
    let s =
        f.fx.io
            .status
            .iter()
            .find(|s| s.state == status_state::SWITCHED)
            .expect("a SWITCHED status");
    assert_eq!((s.id, s.prev_id, s.last_seq), (2, 1, switch));
    // After the switch, controller 1's command alone does not complete
    // the cycle; controller 2's does, and is applied.
    f.measured(k, m_pub(k) + 10 * US);
    assert_eq!(f.command(1, k, k, [0.3, 0.0], m_pub(k) + 50 * US), None);
    assert_eq!(f.command(2, k, k, [0.05, 0.0], m_pub(k) + 60 * US), Some(k));
    let a = f.sent()[k as usize];
    assert_eq!(a.active_controller, 2);
    assert!(
        (a.u[0] - 0.05).abs() < 0.01,
        "controller 2's command, {:?}",
        a.u
    );
    assert_eq!(f.fx.gate.vetoes.wrong_controller, 1);
}
