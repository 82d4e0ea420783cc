//! The deciding half of the safety filter: the gate with its inputs
//! (estimates, the reference) and outputs (Actuation, Status reports),
//! reached through [`Io`] (shared memory in the process, a fake in tests).

use slosh_control::chain::{SafetyIn, Stage};
use slosh_control::gate::{AlarmKind, Gate, SwapOutcome, Veto};
use slosh_control::CbfForm;
use slosh_model::RefPoint;
use slosh_node::convert::{actuation_of, estimate_of};
use slosh_node::stats::Latency;
use slosh_node::{report, ProcError};
use slosh_wire::*;

use crate::cycle::{Decide, Pending};

/// The filter's ports.
pub trait Io {
    /// The newest estimate received, if any.
    fn latest_estimate(&mut self) -> Option<Estimate>;
    /// The reference at plan time `t` (plans polled first).
    fn reference(&mut self, t: f64) -> RefPoint;
    /// Publish Actuation{k}.
    fn send(&mut self, a: Actuation) -> Result<(), ProcError>;
    /// Report to the launcher.
    fn report(&mut self, s: Status);
    /// Now (CLOCK_MONOTONIC ns): the Actuation's publish stamp.
    fn now(&self) -> u64;
}

/// The stage event an alarm reports (`active` = the controller in charge);
/// None for the alarms a swap event reports itself (one exhaustive match:
/// a new alarm must choose).
fn alarm_event(kind: AlarmKind, active: u32, cycle: u64) -> Option<StageEvent> {
    match kind {
        AlarmKind::ControllerSilent => Some(StageEvent::ControllerSilent { id: active, cycle }),
        AlarmKind::ControllerRecovered => {
            Some(StageEvent::ControllerRecovered { id: active, cycle })
        }
        AlarmKind::ObserverSilent => Some(StageEvent::ObserverSilent { cycle }),
        AlarmKind::ObserverRecovered => Some(StageEvent::ObserverRecovered { cycle }),
        AlarmKind::SwapDone | AlarmKind::SwapRefused => None,
    }
}

#[derive(Default)]
pub struct Counts {
    /// Actuations published.
    pub cycles: u64,
    /// Shadow commands received.
    pub shadow: u64,
    /// Commands that came after their cycle was decided.
    pub late: u64,
    /// Cycles decided on a propagated estimate.
    pub propagated: u64,
    /// When each stale veto was decided (CLOCK_MONOTONIC ns), up to the
    /// capacity reserved before the loop: the launcher attributes them to
    /// the stack or the machine as it does deadline misses.
    pub stale_ns: Vec<u64>,
}

impl Counts {
    /// Stale vetoes whose time is kept.
    pub const STALE_KEPT: usize = 4096;

    /// Nothing counted yet; room for [`Counts::STALE_KEPT`] stale vetoes.
    pub fn new() -> Self {
        Self {
            stale_ns: Vec::with_capacity(Self::STALE_KEPT),
            ..Self::default()
        }
    }
}

/// The gate plus its inputs and outputs.
pub struct Fx<I: Io> {
    pub gate: Gate,
    pub io: I,
    held_est: Option<Estimate>,
    fed_seq: Option<u64>,
    alarms_seen: usize,
    pub n: Counts,
    pub compute: Latency,
    dt: f64,
}

impl<I: Io> Decide for Fx<I> {
    fn active(&self) -> u32 {
        self.gate.active()
    }
    fn shadow_at(&self, k: u64) -> Option<u32> {
        self.gate.shadow_at(k)
    }
    fn decide(&mut self, p: &Pending, now: u64) -> Result<Option<Veto>, ProcError> {
        Fx::decide(self, p, now)
    }
    fn count_late(&mut self) {
        self.n.late += 1;
    }
    fn count_shadow(&mut self) {
        self.n.shadow += 1;
    }
}

impl<I: Io> Fx<I> {
    /// The gate at a loop period of `dt` s, with its ports.
    pub fn new(gate: Gate, io: I, dt: f64) -> Self {
        Self {
            gate,
            io,
            held_est: None,
            fed_seq: None,
            alarms_seen: 0,
            n: Counts::new(),
            compute: Latency::new(),
            dt,
        }
    }

    /// Decide and publish Actuation{p.k}; report swaps and alarms.
    pub fn decide(&mut self, p: &Pending, now: u64) -> Result<Option<Veto>, ProcError> {
        if let Some(e) = self.io.latest_estimate() {
            self.held_est = Some(e);
        }
        // Feed each received estimate once (re-feeding an old one would
        // restart the gate's propagation from it).
        let mut estimate = None;
        if let Some(e) = self.held_est {
            if e.seq <= p.k && self.fed_seq.is_none_or(|f| e.seq > f) {
                estimate = Some((e.seq, estimate_of(&e)));
                self.fed_seq = Some(e.seq);
            }
        }
        let t = p.k as f64 * self.dt;
        let r = self.io.reference(t);
        let before = self.gate.active();
        let input = SafetyIn {
            estimate,
            r,
            now_ns: now,
            cmds: &p.cmds[..p.n],
        };
        let d = self.gate.step(p.k, input);
        let mut chain = p.chain;
        chain.a_recv = now;
        chain.a_pub = self.io.now();
        let act = actuation_of(p.k, self.dt, &d, &p.cmds[..p.n], self.fed_seq, chain);
        self.io.send(act)?;
        self.compute.record_span(now, chain.a_pub);
        self.n.cycles += 1;
        self.n.propagated += d.propagated as u64;
        // Report what the launcher acts on.
        if let Some(ev) = d.swap {
            let e = match ev.outcome {
                SwapOutcome::Switched => StageEvent::Switched {
                    from: before,
                    to: ev.to,
                    du: ev.du,
                    cycle: ev.cycle,
                },
                SwapOutcome::RefusedInvalid | SwapOutcome::RefusedSilent => {
                    StageEvent::SwapRefused {
                        to: ev.to,
                        active: before,
                        cycle: ev.cycle,
                    }
                }
            };
            self.io.report(Status::event(e));
        }
        let mut new_alarms = 0;
        for a in self.gate.alarms.iter().skip(self.alarms_seen) {
            new_alarms += 1;
            if let Some(e) = alarm_event(a.kind, self.gate.active(), a.cycle) {
                self.io.report(Status::event(e));
            }
        }
        self.alarms_seen += new_alarms;
        if d.veto == Some(Veto::Stale) && self.n.stale_ns.len() < self.n.stale_ns.capacity() {
            self.n.stale_ns.push(now);
        }
        Ok(d.veto)
    }

    /// Act on one Control sample; `next_k` is the first cycle not yet
    /// decided. True on STOP.
    pub fn on_control(&mut self, c: &Control, next_k: u64) -> bool {
        match c.kind {
            control_kind::STOP => return true,
            control_kind::SWAP => {
                self.gate.request_swap(c.arg as u32, next_k);
            }
            control_kind::BRAKE => self.gate.brake(),
            control_kind::CANCEL_SWAP => {
                if let Some(ev) = self.gate.cancel_swap(c.arg as u32, next_k) {
                    self.io.report(Status::event(StageEvent::SwapRefused {
                        to: ev.to,
                        active: ev.from,
                        cycle: next_k,
                    }));
                }
            }
            _ => {}
        }
        false
    }

    /// What this process reports when it exits.
    pub fn report(
        &self,
        cbf: Option<CbfForm>,
        active_first: u32,
        locked: &Result<(), String>,
        loop_allocations: u64,
        plans: report::PlanStats,
    ) -> report::SafetyReport {
        let gate = &self.gate;
        let alarms = gate
            .alarms
            .iter()
            .map(|a| report::AlarmRecord {
                cycle: a.cycle,
                source: "safety".into(),
                kind: Some(a.kind),
                text: a.kind.text().into(),
            })
            .collect();
        let v = gate.vetoes;
        report::SafetyReport {
            header: report::Header::this("safety"),
            memory: report::MemoryLock::from_outcome(locked),
            cbf: slosh_control::cbf::filter_name(cbf).into(),
            active_first,
            active_last: gate.active(),
            cycles: self.n.cycles,
            loop_allocations,
            vetoes: v.total(),
            vetoes_by_reason: v,
            modified: v.cbf_modified,
            fallback_cycles: gate.fallback_cycles,
            propagated_cycles: self.n.propagated,
            max_abs_u_applied: gate.max_abs_u,
            shadow_commands: self.n.shadow,
            late_commands: self.n.late,
            alarms,
            alarms_dropped: gate.alarms.dropped(),
            swaps: gate.swaps.iter().copied().collect(),
            compute_us: self.compute.summary(),
            plans,
            stale_ns: self.n.stale_ns.clone(),
        }
    }
}
