//! The deciding half of the safety filter: the gate with its inputs
//! (estimates, the reference) and outputs (Actuation, Status reports).

use slosh_control::gate::{AlarmKind, Gate, SwapOutcome, Veto};
use slosh_control::CbfForm;
use slosh_model::Reference;
use slosh_node::clock::now_ns;
use slosh_node::convert::{actuation_of, estimate_of};
use slosh_node::plans::PlanFeed;
use slosh_node::stats::Latency;
use slosh_node::{report, ProcError};
use slosh_wire::*;

use crate::cycle::Pending;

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
pub struct Fx<'a> {
    pub gate: Gate,
    pub member: &'a Member,
    pub est_sub: &'a Sub<Estimate>,
    pub act_pub: &'a Pub<Actuation>,
    /// The plans; the reference of cycle k is theirs at t_k.
    pub plans: PlanFeed,
    pub held_est: Option<Estimate>,
    pub fed_seq: Option<u64>,
    pub alarms_seen: usize,
    pub n: Counts,
    pub compute: Latency,
    pub dt: f64,
}

impl Fx<'_> {
    /// Decide and publish Actuation{p.k}; report swaps and alarms.
    pub fn decide(&mut self, p: &Pending, now: u64) -> Result<Option<Veto>, ProcError> {
        if let Some(e) = self.est_sub.latest() {
            self.held_est = Some(e);
        }
        // Feed each received estimate once (re-feeding an old one would
        // restart the gate's propagation from it).
        if let Some(e) = self.held_est {
            if e.seq <= p.k && self.fed_seq.is_none_or(|f| e.seq > f) {
                self.gate.on_estimate(e.seq, estimate_of(&e));
                self.fed_seq = Some(e.seq);
            }
        }
        let t = p.k as f64 * self.dt;
        self.plans.poll(t);
        self.gate.set_reference(self.plans.schedule().at(t));
        let before = self.gate.active();
        let d = self.gate.decide(p.k, now, &p.cmds[..p.n]);
        let mut chain = p.chain;
        chain.a_recv = now;
        chain.a_pub = now_ns();
        let act = actuation_of(p.k, self.dt, &d, &p.cmds[..p.n], self.fed_seq, chain);
        self.act_pub
            .send(act)
            .map_err(|e| ProcError::Failed(format!("actuation {}: {e}", p.k)))?;
        self.compute.record_span(now, chain.a_pub);
        self.n.cycles += 1;
        self.n.propagated += d.propagated as u64;
        // Report what the launcher acts on.
        if let Some(ev) = d.swap {
            let state = match ev.outcome {
                SwapOutcome::Switched => status_state::SWITCHED,
                _ => status_state::SWAP_REFUSED,
            };
            self.member.report(Status {
                state,
                id: ev.to,
                prev_id: before,
                du: ev.du,
                last_seq: ev.cycle,
                ..Default::default()
            });
        }
        let mut new_alarms = 0;
        for a in self.gate.alarms.iter().skip(self.alarms_seen) {
            new_alarms += 1;
            match a.kind {
                AlarmKind::ControllerSilent => self.member.status_with(
                    status_state::CONTROLLER_SILENT,
                    self.gate.active(),
                    0,
                    a.cycle,
                ),
                AlarmKind::ControllerRecovered => self.member.status_with(
                    status_state::CONTROLLER_RECOVERED,
                    self.gate.active(),
                    0,
                    a.cycle,
                ),
                AlarmKind::ObserverSilent => {
                    self.member
                        .status_with(status_state::OBSERVER_SILENT, 0, 0, a.cycle)
                }
                AlarmKind::ObserverRecovered => {
                    self.member
                        .status_with(status_state::OBSERVER_RECOVERED, 0, 0, a.cycle)
                }
                _ => {}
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
                    self.member.report(Status {
                        state: status_state::SWAP_REFUSED,
                        id: ev.to,
                        prev_id: ev.from,
                        last_seq: next_k,
                        ..Default::default()
                    });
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
            plans: (&self.plans).into(),
            stale_ns: self.n.stale_ns.clone(),
        }
    }
}
