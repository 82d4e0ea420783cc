//! The launcher's start-up, swap, restart, placement and fault policy as a
//! pure state machine.
//!
//! It is stepped by events (a status sample turned into an [`Event`], a
//! child's exit, a tick) with the time as an argument and returns the
//! [`Action`]s the launcher executes: place a prepared process, spawn a
//! controller off the chain, start its shadow warm-up, give it the chain's
//! core if its compute fits the budget, retire the old one, raise an alarm,
//! answer a `slosh swap` request, end the run. It holds no process, no
//! clock and no I/O, so it is tested by stepping (below), like
//! `slosh_control::gate::Gate`.
//!
//! Start-up: every process the launcher starts is expected
//! ([`Supervisor::expect`]); once all reported READY each gets its role's
//! placement and the run may begin ([`Action::Proceed`]). A process that
//! exits first, or one that is not ready in time, fails the start-up with a
//! typed [`Failure`].
//!
//! The protocol of one swap (ros2_control's configure → activate):
//! request → `Spawn` (the new process starts at normal priority on the core
//! that does not carry the chain, joins, loads the trajectory, locks and
//! pre-faults its memory) → its READY with its dry-run compute p99 (over
//! [`LAW_BUDGET`] of the period: refused) → `Shadow` (the safety filter
//! starts the warm-up) → the filter's SWITCHED → the new id is placed on
//! the chain's core if the chain's compute stays within [`CHAIN_BUDGET`],
//! else beside it, and the old one is retired (moved off the chain, then
//! stopped). One swap runs at a time; further requests wait in a queue, in
//! order.
//!
//! A lost observer (its process exited) is restarted the same way: spawned
//! off the chain, it warms up on the live measurements and reports READY,
//! then it gets the chain's placement. While it is down the controllers
//! starve (no estimates): their silence is not theirs, so it starts no
//! grace; the fallback tracks the plan on the safety filter's propagated
//! estimate meanwhile.

use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;

use slosh_control::Law;
use slosh_scenario::SilencePolicy;
use slosh_wire::ProcessKind;

mod budget;
mod events;
pub use events::{how, Action, Event, Failure, Origin, Role};

/// Share of the period the chain's core may spend computing (sum of the
/// stages' compute p99): a controller whose p99 would push the chain past
/// it stays on the other core (cross-core hops instead of a late chain).
pub const CHAIN_BUDGET: f64 = 0.5;

/// Share of the period a controller's own compute p99 may take at all: a
/// law slower than this fits on no core and its swap is refused.
pub const LAW_BUDGET: f64 = 0.9;

/// A swap under way.
#[derive(Debug, Clone, PartialEq)]
struct Swap {
    id: u32,
    origin: Origin,
    /// READY seen and the warm-up asked for.
    shadowing: bool,
}

/// A request waiting for the swap under way to end.
#[derive(Debug, Clone, PartialEq)]
struct Pending {
    law: Law,
    gains: Option<PathBuf>,
    origin: Origin,
}

/// Settings of the machine.
#[derive(Debug, Clone, PartialEq)]
pub struct Policy {
    /// What to do with a silent or dead active controller.
    pub on_silent: SilencePolicy,
    /// How long a silent controller may stay silent (the fallback drives)
    /// before the policy acts (ns).
    pub grace_ns: u64,
    /// Gains file for processes started by the policy.
    pub gains: Option<PathBuf>,
    /// Start attempts of a policy replacement before giving up.
    pub max_attempts: u32,
    /// The loop's period (ns): the compute budgets are shares of it.
    pub period_ns: u64,
    /// How long start-up may take until every process is READY (ns).
    pub startup_ns: u64,
}

/// The supervisor.
#[derive(Debug, Clone)]
pub struct Supervisor {
    policy: Policy,
    active: u32,
    laws: BTreeMap<u32, Law>,
    next_id: u32,
    swap: Option<Swap>,
    queue: VecDeque<Pending>,
    /// Active id reported silent: (id, cycle, since ns).
    silent: Option<(u32, u64, u64)>,
    /// Active controller lost (silent past the grace, or dead), waiting
    /// for a replacement; attempts made.
    lost: Option<(u32, u32)>,
    /// Ids we retired (their exit is expected).
    retired: Vec<u32>,
    last_cycle: u64,
    /// The observer is lost and being replaced: restarts started.
    observer_lost: Option<u32>,
    /// The safety filter reports no estimates since this cycle.
    observer_silent: Option<u64>,
    /// A controller silence reported while the observer was lost or silent
    /// (held back: its grace starts when the observer is back).
    starved: Option<(u32, u64)>,
    /// The processes of the start-up and whether each is READY; None once
    /// the run proceeded.
    starting: Option<Vec<(ProcessKind, u32, bool)>>,
    /// When the first process was expected (ns).
    starting_since: Option<u64>,
    /// Compute p99 (ns) of each process, from READY and heartbeats.
    compute: BTreeMap<(ProcessKind, u32), u64>,
}

impl Supervisor {
    /// Controller 1 (`law`) active; ids of scheduled swaps are reserved
    /// with [`Supervisor::reserve`].
    pub fn new(law: Law, policy: Policy) -> Self {
        Self {
            policy,
            active: 1,
            laws: BTreeMap::from([(1, law)]),
            next_id: 2,
            swap: None,
            queue: VecDeque::new(),
            silent: None,
            lost: None,
            retired: Vec::new(),
            last_cycle: 0,
            observer_lost: None,
            observer_silent: None,
            starved: None,
            starting: Some(Vec::new()),
            starting_since: None,
            compute: BTreeMap::new(),
        }
    }

    /// Expect process (`kind`, `id`), started at `now_ns`, to report READY
    /// before the run proceeds.
    pub fn expect(&mut self, now_ns: u64, kind: ProcessKind, id: u32) {
        if let Some(v) = &mut self.starting {
            v.push((kind, id, false));
            self.starting_since.get_or_insert(now_ns);
        }
    }

    /// Reserve an id for a controller the launcher starts itself (a
    /// scheduled swap, prepared before the run): the filter switches to it
    /// at its cycle.
    pub fn reserve(&mut self, law: Law) -> u32 {
        let id = self.next_id;
        self.next_id += 1;
        self.laws.insert(id, law);
        id
    }

    /// Controller id in charge.
    pub fn active(&self) -> u32 {
        self.active
    }

    /// Law of every id started.
    pub fn laws(&self) -> &BTreeMap<u32, Law> {
        &self.laws
    }

    /// Id of the swap under way.
    pub fn swapping(&self) -> Option<u32> {
        self.swap.as_ref().map(|s| s.id)
    }

    /// True if `id` exited because we stopped it.
    pub fn was_retired(&self, id: u32) -> bool {
        self.retired.contains(&id)
    }

    /// Step with `ev` at `now_ns`.
    pub fn step(&mut self, now_ns: u64, ev: Event) -> Vec<Action> {
        let mut out = Vec::new();
        if let Event::Ready {
            kind,
            id,
            compute_p99_ns,
        }
        | Event::Compute {
            kind,
            id,
            compute_p99_ns,
        } = ev
        {
            if compute_p99_ns > 0 {
                self.compute.insert((kind, id), compute_p99_ns);
            }
        }
        if self.starting.is_some() {
            self.start_up(now_ns, ev, &mut out);
            return out;
        }
        match ev {
            Event::Ready {
                kind: ProcessKind::Controller,
                id,
                compute_p99_ns,
            } => self.controller_ready(id, compute_p99_ns, &mut out),
            Event::Ready {
                kind: ProcessKind::Eso,
                ..
            } => {
                if self.observer_lost.is_some() {
                    out.push(Action::Place {
                        kind: ProcessKind::Eso,
                        id: 0,
                        at: "ready",
                        role: Role::Chain,
                        why: "restarted observer, warmed up: chain stage".into(),
                    });
                }
            }
            // Only controllers and a restarted observer report READY late.
            Event::Ready { .. } | Event::Compute { .. } => {}
            Event::Switched { from, to, cycle } => {
                self.last_cycle = cycle;
                if self.swap.as_ref().is_some_and(|s| s.id == to) {
                    self.swap = None;
                }
                self.active = to;
                self.silent = None;
                self.lost = None;
                out.push(self.promote(to));
                if from != to && from != 0 {
                    self.retired.push(from);
                    out.push(Action::Retire { id: from });
                }
                self.next_request(&mut out);
            }
            Event::Refused { to, cycle } => {
                self.last_cycle = cycle;
                self.refused(to, cycle, &mut out);
            }
            Event::Silent { id, cycle } => {
                self.last_cycle = cycle;
                if self.observer_lost.is_some() || self.observer_silent.is_some() {
                    self.starved = Some((id, cycle));
                } else if id == self.active && self.silent.is_none() {
                    self.silent = Some((id, cycle, now_ns));
                }
            }
            Event::Recovered { id } => {
                if self.silent.is_some_and(|s| s.0 == id) {
                    self.silent = None;
                }
                if self.starved.is_some_and(|s| s.0 == id) {
                    self.starved = None;
                }
            }
            Event::ObserverSilent { cycle } => {
                self.last_cycle = self.last_cycle.max(cycle);
                self.observer_silent = Some(cycle);
                // A controller woken by estimates goes silent with them:
                // not its own fault.
                if let Some((id, c, _)) = self.silent.take() {
                    self.starved = Some((id, c));
                }
            }
            Event::ObserverRecovered { cycle } => {
                self.observer_silent = None;
                if self.observer_lost.take().is_some() {
                    out.push(Action::Alarm {
                        cycle,
                        text: "restarted observer publishes: estimates flow again".into(),
                    });
                }
                // A controller still silent now is silent on its own.
                if let Some((id, c)) = self.starved.take() {
                    if id == self.active && self.silent.is_none() {
                        self.silent = Some((id, c, now_ns));
                    }
                }
            }
            Event::Exited {
                kind,
                id,
                code,
                cycle,
            } => {
                self.last_cycle = self.last_cycle.max(cycle);
                self.exited(kind, id, code, cycle, &mut out);
            }
            Event::Request { law, gains, origin } => {
                let p = Pending { law, gains, origin };
                if self.swap.is_some() {
                    self.queue.push_back(p);
                } else {
                    self.start(p, &mut out);
                }
            }
            Event::Tick => {}
        }
        // The grace of a silent controller runs out.
        if let Some((id, cycle, since)) = self.silent {
            if now_ns.saturating_sub(since) >= self.policy.grace_ns && id == self.active {
                self.silent = None;
                self.lose(id, cycle, "silent", &mut out);
            }
        }
        out
    }

    /// The start-up phase: READY reports until every process is prepared.
    fn start_up(&mut self, now_ns: u64, ev: Event, out: &mut Vec<Action>) {
        let Some(expected) = &mut self.starting else {
            return;
        };
        match ev {
            Event::Ready { kind, id, .. } => {
                if let Some(e) = expected.iter_mut().find(|e| (e.0, e.1) == (kind, id)) {
                    e.2 = true;
                }
            }
            Event::Exited { kind, id, code, .. } => {
                out.push(Action::Fail(Failure::StartupExit { kind, id, code }));
                return;
            }
            _ => {}
        }
        if !expected.is_empty() && expected.iter().all(|e| e.2) {
            for &(kind, id, _) in expected.iter() {
                let (role, why) = match kind {
                    // Off the chain at normal priority, where they were started.
                    ProcessKind::Planner | ProcessKind::Recorder | ProcessKind::Launcher => {
                        continue
                    }
                    ProcessKind::Controller if id != 1 => (
                        Role::Beside,
                        "prepared for a scheduled swap: shadows on the other core at the chain's priority",
                    ),
                    _ => (Role::Chain, "chain stage"),
                };
                out.push(Action::Place {
                    kind,
                    id,
                    at: "ready",
                    role,
                    why: why.into(),
                });
            }
            self.starting = None;
            out.push(Action::Proceed);
            return;
        }
        let since = self.starting_since.unwrap_or(now_ns);
        if now_ns.saturating_sub(since) > self.policy.startup_ns {
            out.push(Action::Fail(Failure::NotReady {
                missing: expected.iter().filter(|e| !e.2).map(|e| e.0).collect(),
                after_s: self.policy.startup_ns / 1_000_000_000,
            }));
        }
    }

    fn refused(&mut self, to: u32, cycle: u64, out: &mut Vec<Action>) {
        if self.swap.as_ref().is_some_and(|s| s.id == to) {
            self.swap = None;
        }
        self.retired.push(to);
        out.push(Action::Retire { id: to });
        out.push(Action::Alarm {
            cycle,
            text: format!(
                "swap to controller {to} ({}) refused; {} stays active",
                self.law_name(to),
                self.active
            ),
        });
        if self.lost.is_some() {
            self.replace_lost(cycle, out);
        }
        self.next_request(out);
    }

    /// A child exited during the run: the policy of its kind.
    fn exited(
        &mut self,
        kind: ProcessKind,
        id: u32,
        code: Option<i32>,
        cycle: u64,
        out: &mut Vec<Action>,
    ) {
        let how = how(code);
        let alarm = |text: String| Action::Alarm { cycle, text };
        match kind {
            ProcessKind::Plant if code == Some(0) => out.push(Action::Finish),
            ProcessKind::Plant => out.push(Action::Fail(Failure::PlantStopped { code })),
            // A controller we stopped.
            ProcessKind::Controller if self.was_retired(id) && code == Some(0) => {}
            ProcessKind::Controller => {
                out.push(Action::Faulted { kind, id });
                self.on_exit(id, code, cycle, out);
            }
            ProcessKind::Eso => {
                out.push(Action::Faulted { kind, id });
                self.observer_exited(code, cycle, out);
            }
            ProcessKind::Safety => {
                out.push(Action::Faulted { kind, id });
                out.push(alarm(format!(
                    "safety filter exited ({how}): the plant runs its safe stop"
                )));
            }
            ProcessKind::Planner => {
                out.push(Action::Faulted { kind, id });
                out.push(alarm(format!(
                    "planner exited ({how}) after publishing: restarted for late joiners"
                )));
                out.push(Action::SpawnPlanner);
            }
            ProcessKind::Recorder => {
                out.push(Action::Faulted { kind, id });
                out.push(alarm(format!(
                    "recorder exited ({how}): the log ends at its last whole chunk"
                )));
            }
            // The launcher is not its own child.
            ProcessKind::Launcher => {}
        }
    }

    fn observer_exited(&mut self, code: Option<i32>, cycle: u64, out: &mut Vec<Action>) {
        let how = how(code);
        let attempts = self.observer_lost.unwrap_or(0);
        if attempts >= self.policy.max_attempts {
            out.push(Action::Alarm {
                cycle,
                text: format!(
                    "observer exited ({how}): not restarted after {attempts} attempts, the fallback brakes"
                ),
            });
            return;
        }
        self.observer_lost = Some(attempts + 1);
        // The controller went silent because its estimates stopped.
        if let Some((id, c, _)) = self.silent.take() {
            self.starved = Some((id, c));
        }
        out.push(Action::Alarm {
            cycle,
            text: format!(
                "observer exited ({how}): restarting it; the fallback tracks the plan on the safety filter's propagated estimate"
            ),
        });
        out.push(Action::SpawnObserver);
    }

    fn law_name(&self, id: u32) -> &'static str {
        self.laws.get(&id).map_or("?", |l| l.name())
    }

    fn on_exit(&mut self, id: u32, code: Option<i32>, cycle: u64, out: &mut Vec<Action>) {
        let how = how(code);
        if self.retired.contains(&id) && id != self.active {
            return;
        }
        if self.swap.as_ref().is_some_and(|s| s.id == id) {
            self.swap = None;
            out.push(Action::AbortSwap { id });
            out.push(Action::Alarm {
                cycle,
                text: format!(
                    "shadow controller {id} ({}) exited ({how}): swap aborted",
                    self.law_name(id)
                ),
            });
            if self.lost.is_some() {
                self.replace_lost(cycle, out);
            }
            self.next_request(out);
        } else if id == self.active {
            self.silent = None;
            self.lose(id, cycle, &format!("exited ({how})"), out);
        } else {
            // A prepared (scheduled) controller that died before its time.
            out.push(Action::AbortSwap { id });
            out.push(Action::Alarm {
                cycle,
                text: format!(
                    "prepared controller {id} ({}) exited ({how}) before its swap",
                    self.law_name(id)
                ),
            });
        }
    }

    /// The active controller is lost: apply the policy once per id.
    fn lose(&mut self, id: u32, cycle: u64, what: &str, out: &mut Vec<Action>) {
        if self.lost.is_some_and(|l| l.0 == id) {
            return;
        }
        out.push(Action::Alarm {
            cycle,
            text: format!(
                "controller {id} ({}) {what}: policy {}",
                self.law_name(id),
                policy_name(&self.policy.on_silent)
            ),
        });
        if self.policy.on_silent == SilencePolicy::Stop {
            self.retired.push(id);
            out.push(Action::Brake);
            out.push(Action::Retire { id });
            return;
        }
        self.lost = Some((id, 0));
        // A swap under way already brings a replacement.
        if self.swap.is_none() {
            self.replace_lost(cycle, out);
        }
    }

    fn replace_lost(&mut self, cycle: u64, out: &mut Vec<Action>) {
        let Some((id, attempts)) = self.lost else {
            return;
        };
        if self.swap.is_some() {
            return;
        }
        if attempts >= self.policy.max_attempts {
            out.push(Action::Alarm {
                cycle,
                text: format!(
                    "controller {id} not replaced after {attempts} attempts: the fallback keeps driving"
                ),
            });
            self.lost = None;
            return;
        }
        let law = match &self.policy.on_silent {
            SilencePolicy::SwapTo(l) => match l.parse::<Law>() {
                Ok(l) => l,
                Err(e) => {
                    out.push(Action::Alarm {
                        cycle,
                        text: format!("policy swap-to: {e}"),
                    });
                    self.lost = None;
                    return;
                }
            },
            _ => self.laws.get(&id).copied().unwrap_or(Law::Tsmc),
        };
        self.lost = Some((id, attempts + 1));
        let p = Pending {
            law,
            gains: self.policy.gains.clone(),
            origin: Origin::Policy,
        };
        self.start(p, out);
    }

    fn start(&mut self, p: Pending, out: &mut Vec<Action>) {
        let id = self.reserve(p.law);
        out.push(Action::Spawn {
            id,
            law: p.law,
            gains: p.gains,
        });
        if let Origin::Cli(seq) = p.origin {
            out.push(Action::Reply { seq, id });
        }
        self.swap = Some(Swap {
            id,
            origin: p.origin,
            shadowing: false,
        });
    }

    fn next_request(&mut self, out: &mut Vec<Action>) {
        if self.swap.is_none() {
            if let Some(p) = self.queue.pop_front() {
                self.start(p, out);
            }
        }
    }

    /// A spawn failed (binary gone, fork failed): the swap ends at once.
    pub fn spawn_failed(&mut self, id: u32, cycle: u64, why: &str) -> Vec<Action> {
        let mut out = Vec::new();
        if let Some(s) = self.swap.take().filter(|s| s.id == id) {
            if let Origin::Cli(seq) = s.origin {
                out.push(Action::Reply { seq, id: 0 });
            }
        }
        out.push(Action::Alarm {
            cycle,
            text: format!("controller {id} could not be started: {why}"),
        });
        if self.lost.is_some() {
            self.replace_lost(cycle, &mut out);
        }
        self.next_request(&mut out);
        out
    }
}

fn policy_name(p: &SilencePolicy) -> String {
    match p {
        SilencePolicy::Restart => "restart".into(),
        SilencePolicy::SwapTo(l) => format!("swap-to {l}"),
        SilencePolicy::Stop => "stop".into(),
    }
}

#[cfg(test)]
mod tests;
