//! When cycle k is complete: the commands collected for it, the give-up
//! instants, and the bookkeeping of the last cycle decided. Cycle k is
//! complete when
//!
//! * the active controller's Command{k} arrived and, during a swap, the
//!   shadow's Command{k} too (realtime: the shadow gets at most 20 % of a
//!   period more than the active one; a later shadow command counts as
//!   missing for its warm-up, the chain does not wait for it); or
//! * give-up: realtime at 70 % of the period after the plant published
//!   Measurement{k} (the plant needs Actuation{k} by the next period); in
//!   lockstep 500 ms after the cycle was first seen (a dead controller),
//!   for the shadow as for the active one (deterministic swaps).
//!
//! Cycle k is learnt from the commands, or from the Measurement (quiet
//! subscriber) when no command comes (controller or observer dead).

use slosh_control::gate::{CommandIn, Veto};
use slosh_model::Input;
use slosh_node::convert::command_in;
use slosh_node::ProcError;
use slosh_wire::{Chain, Command, Measurement};

/// What the collector needs of the deciding side (the gate and its
/// outputs, decide.rs): so it can be stepped against the real gate with
/// fake ports, and neither module imports the other.
pub trait Decide {
    /// Controller id in charge.
    fn active(&self) -> u32;
    /// The shadow whose command cycle `k` waits for, if any.
    fn shadow_at(&self, k: u64) -> Option<u32>;
    /// Decide and publish Actuation{p.k}; the veto, if any.
    fn decide(&mut self, p: &Pending, now: u64) -> Result<Option<Veto>, ProcError>;
    /// A command came after its cycle was decided.
    fn count_late(&mut self);
    /// A shadow command was filed.
    fn count_shadow(&mut self);
}

/// Commands at most per cycle (all go into the Actuation's basis).
pub const SLOTS: usize = slosh_wire::BASIS_COMMANDS;

/// The cycle being collected.
pub struct Pending {
    /// The cycle.
    pub k: u64,
    /// Plant's Measurement{k} publish stamp (the realtime give-up origin).
    pub m_pub: u64,
    /// When this process first saw the cycle.
    pub first_seen: u64,
    /// The chain stamps carried on (the active command's).
    pub chain: Chain,
    /// The commands received for it.
    pub cmds: [CommandIn; SLOTS],
    /// How many.
    pub n: usize,
    /// When the active controller's answer arrived (lockstep shadow wait).
    pub active_at: Option<u64>,
}

impl Pending {
    pub fn new(k: u64, chain: Chain, now: u64) -> Self {
        let none = CommandIn {
            controller_id: 0,
            seq: 0,
            u: Input::zeros(),
            u_law: Input::zeros(),
            published_ns: 0,
        };
        Self {
            k,
            m_pub: chain.m_pub,
            first_seen: now,
            chain,
            cmds: [none; SLOTS],
            n: 0,
            active_at: None,
        }
    }

    pub fn push(&mut self, c: &Command, active: u32, now: u64) {
        if self.n < SLOTS {
            self.cmds[self.n] = command_in(c);
            self.n += 1;
        }
        if c.controller_id == active {
            self.chain = c.chain;
            self.active_at.get_or_insert(now);
        }
    }

    pub fn has(&self, id: u32) -> bool {
        self.cmds[..self.n].iter().any(|c| c.controller_id == id)
    }
}

/// The give-up instants of a cycle.
pub struct Timing {
    realtime: bool,
    period_ns: u64,
    give_up_rt: u64,
    give_up_silent: u64,
    shadow_wait_rt: u64,
    give_up_lock: u64,
}

impl Timing {
    /// For a loop of period `period_ns`.
    pub fn new(period_ns: u64, realtime: bool) -> Self {
        Self {
            realtime,
            period_ns,
            give_up_rt: period_ns * 7 / 10,
            // While the active controller is known silent (dead, starved)
            // waiting 70 % of the period for it only eats the plant's
            // margin: a VM hiccup of 0.2 ms then made the fallback's
            // actuation late. A controller or shadow that answers does so
            // within ~0.1 ms of the estimate.
            give_up_silent: period_ns * 2 / 5,
            shadow_wait_rt: period_ns / 5,
            give_up_lock: 500_000_000,
        }
    }

    /// When cycle `p` is complete or given up (realtime: the plant's
    /// deadline, the shadow at most a fifth of a period behind the active
    /// command; lockstep: a dead controller after 500 ms).
    pub fn deadline(&self, p: &Pending, silent: bool) -> u64 {
        if self.realtime {
            let give_up = if silent {
                self.give_up_silent
            } else {
                self.give_up_rt
            };
            let hard = p.m_pub + give_up;
            match p.active_at {
                Some(t) => hard.min(t + self.shadow_wait_rt),
                None => hard,
            }
        } else {
            p.first_seen + self.give_up_lock
        }
    }
}

/// The cycle being collected and the last one decided.
#[derive(Default)]
pub struct Collector {
    pending: Option<Pending>,
    last_decided: Option<u64>,
    last_m_pub: u64,
    /// The active controller missed its last cycle.
    silent_mode: bool,
}

impl Collector {
    /// The first cycle not yet decided.
    pub fn next_k(&self) -> u64 {
        self.last_decided.map_or(0, |l| l + 1)
    }

    /// The last cycle decided.
    pub fn last_decided(&self) -> Option<u64> {
        self.last_decided
    }

    /// When to wake next.
    pub fn next_wake(&self, t: &Timing, now: u64) -> u64 {
        let at = match &self.pending {
            Some(p) => t.deadline(p, self.silent_mode),
            // The next measurement's give-up; while that measurement is
            // overdue (the plant is late) look again every tenth of a period.
            None if t.realtime && self.silent_mode => {
                (self.last_m_pub + t.period_ns + t.give_up_silent).max(now + t.period_ns / 10)
            }
            None => now + 2 * t.period_ns,
        };
        // Always sleep a little: at the chain's FIFO priority a wake-up in
        // the past with nothing to decide would spin and starve the plant
        // (on the same core) of the CPU it needs to send the measurement.
        at.max(now + 20_000)
    }

    /// File the commands received; a command for a newer cycle decides
    /// the one pending first.
    pub fn intake(
        &mut self,
        fx: &mut impl Decide,
        cmds: &[Command],
        now: u64,
    ) -> Result<(), ProcError> {
        for c in cmds {
            let active = fx.active();
            let done = self.last_decided.is_some_and(|l| c.seq <= l);
            // The cycle this command answers: its seq, or for a command
            // that answers a newer measurement but carries an old seq (a
            // stale command) the first cycle not yet decided. A command
            // that simply came after its own cycle was decided is late and
            // dropped: letting it answer the next cycle would make that
            // cycle decide early, the next command late, and so on (bursts
            // of hundreds of stale vetoes after one hiccup).
            let k = if done {
                if c.controller_id != active || c.chain.m_pub <= self.last_m_pub {
                    fx.count_late();
                    continue;
                }
                self.next_k()
            } else {
                c.seq
            };
            match &self.pending {
                Some(p) if p.k == k => {}
                Some(p) if p.k > k => {
                    fx.count_late();
                    continue;
                }
                _ => {
                    if let Some(p) = self.pending.take() {
                        fx.decide(&p, now)?;
                        self.last_decided = Some(p.k);
                        self.last_m_pub = p.m_pub;
                    }
                    self.pending = Some(Pending::new(k, c.chain, now));
                }
            }
            if let Some(p) = self.pending.as_mut() {
                let active = fx.active();
                if c.controller_id != active {
                    fx.count_shadow();
                }
                p.push(c, active, now);
            }
        }
        Ok(())
    }

    /// No command pending: learn the cycle from the plant's newest
    /// measurement (a dead controller or observer).
    pub fn learn(&mut self, newest: Option<Measurement>, now: u64) {
        if self.pending.is_some() {
            return;
        }
        if let Some(m) = newest {
            if self.last_decided.is_none_or(|l| m.seq > l) {
                self.pending = Some(Pending::new(m.seq, m.chain, now));
            }
        }
    }

    /// Decide the pending cycle if it is complete or given up; the cycle
    /// decided.
    pub fn decide_if_due(
        &mut self,
        fx: &mut impl Decide,
        t: &Timing,
        now: u64,
    ) -> Result<Option<u64>, ProcError> {
        let Some(p) = self.pending.as_ref() else {
            return Ok(None);
        };
        let active = fx.active();
        let answered = p.has(active) && fx.shadow_at(p.k).is_none_or(|s| p.has(s));
        if !(answered || now >= t.deadline(p, self.silent_mode)) {
            return Ok(None);
        }
        let p = self.pending.take().expect("pending");
        let veto = fx.decide(&p, now)?;
        self.last_decided = Some(p.k);
        self.last_m_pub = p.m_pub;
        self.silent_mode = veto == Some(Veto::Missing);
        Ok(Some(p.k))
    }
}
