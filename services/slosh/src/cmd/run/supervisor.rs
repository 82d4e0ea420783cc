//! The launcher's swap, restart and fault policy as a pure state machine.
//!
//! It is stepped by events (a status sample turned into an [`Event`], a
//! child's exit, a tick) with the time as an argument and returns the
//! [`Action`]s the launcher executes: spawn a controller off the chain,
//! start its shadow warm-up, give it the chain's placement, retire the old
//! one, raise an alarm, answer a `slosh swap` request. It holds no process,
//! no clock and no I/O, so it is tested by stepping (below), like
//! `slosh_control::gate::Gate`.
//!
//! The protocol of one swap (ros2_control's configure → activate):
//! request → `Spawn` (the new process starts at normal priority on the core
//! that does not carry the chain, joins, loads the trajectory, locks and
//! pre-faults its memory) → its READY → `Shadow` (the safety filter starts
//! the warm-up) → the filter's SWITCHED → `Promote` the new id and `Retire`
//! the old one (moved off the chain, then stopped). One swap runs at a time;
//! further requests wait in a queue, in order.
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

/// Where a swap request came from (for the reply and the alarm text).
#[derive(Debug, Clone, PartialEq)]
pub enum Origin {
    /// `slosh swap`, answered with [`Action::Reply`] carrying this seq.
    Cli(u64),
    /// The fault policy (restart or swap-to of a lost controller).
    Policy,
}

/// Something the launcher observed.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Controller `id` is prepared (READY); its dry-run compute p99 (ns).
    Ready { id: u32, compute_p99_ns: u64 },
    /// The safety filter made `to` active at `cycle`.
    Switched { from: u32, to: u32, cycle: u64 },
    /// The safety filter refused the swap to `to` at `cycle`.
    Refused { to: u32, cycle: u64 },
    /// The safety filter reports the active controller `id` silent.
    Silent { id: u32, cycle: u64 },
    /// ... and back.
    Recovered { id: u32 },
    /// Controller process `id` exited (`code` None: killed by a signal).
    Exited {
        id: u32,
        code: Option<i32>,
        cycle: u64,
    },
    /// Swap to `law` (gains file for the new process, if any).
    Request {
        law: Law,
        gains: Option<PathBuf>,
        origin: Origin,
    },
    /// The observer process exited (`code` None: killed by a signal).
    ObserverExited { code: Option<i32>, cycle: u64 },
    /// A restarted observer is warmed up (READY).
    ObserverReady,
    /// The safety filter receives no estimates (the observer is alive but
    /// silent, or lost).
    ObserverSilent { cycle: u64 },
    /// The safety filter receives estimates again.
    ObserverRecovered { cycle: u64 },
    /// Time passed (nothing else happened).
    Tick,
}

/// What the launcher must do, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Start controller `id` (`law`) off the chain, at normal priority.
    Spawn {
        id: u32,
        law: Law,
        gains: Option<PathBuf>,
    },
    /// Ask the safety filter to warm up shadow `id` (place it by the budget).
    Shadow { id: u32 },
    /// Cancel the warm-up of `id` in the safety filter (its process died).
    AbortSwap { id: u32 },
    /// `id` is active now: give it the chain's placement if it fits.
    Promote { id: u32 },
    /// Move `id` off the chain and below the chain's priority, then stop it.
    Retire { id: u32 },
    /// Tell the safety filter's fallback to brake to rest (no controller
    /// is coming back).
    Brake,
    /// Start a replacement observer off the chain, at normal priority.
    SpawnObserver,
    /// Give the restarted observer the chain's placement.
    PlaceObserver,
    /// Report.
    Alarm { cycle: u64, text: String },
    /// Answer `slosh swap` request `seq` with the id started (0: refused).
    Reply { seq: u64, id: u32 },
}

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
    #[cfg_attr(not(test), allow(dead_code))]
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
        match ev {
            Event::Ready { id, .. } => {
                if let Some(s) = self.swap.as_mut().filter(|s| s.id == id && !s.shadowing) {
                    s.shadowing = true;
                    out.push(Action::Shadow { id });
                }
            }
            Event::Switched { from, to, cycle } => {
                self.last_cycle = cycle;
                if self.swap.as_ref().is_some_and(|s| s.id == to) {
                    self.swap = None;
                }
                self.active = to;
                self.silent = None;
                self.lost = None;
                out.push(Action::Promote { id: to });
                if from != to && from != 0 {
                    self.retired.push(from);
                    out.push(Action::Retire { id: from });
                }
                self.next_request(&mut out);
            }
            Event::Refused { to, cycle } => {
                self.last_cycle = cycle;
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
                    self.replace_lost(cycle, &mut out);
                }
                self.next_request(&mut out);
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
            Event::ObserverExited { code, cycle } => {
                self.last_cycle = self.last_cycle.max(cycle);
                self.observer_exited(code, cycle, &mut out);
            }
            Event::ObserverReady => {
                if self.observer_lost.is_some() {
                    out.push(Action::PlaceObserver);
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
            Event::Exited { id, code, cycle } => {
                self.last_cycle = self.last_cycle.max(cycle);
                self.on_exit(id, code, cycle, &mut out);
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

    fn observer_exited(&mut self, code: Option<i32>, cycle: u64, out: &mut Vec<Action>) {
        let how = code.map_or_else(|| "killed".to_string(), |c| format!("exit code {c}"));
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
        let how = code.map_or_else(|| "killed".to_string(), |c| format!("exit code {c}"));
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
