//! The executor of the supervisor's actions: it owns the children and the
//! launcher's ports, turns status samples and child exits into
//! [`Event`]s, and carries out the [`Action`]s the pure machine returns,
//! with the CPU budget deciding where a controller runs.

use std::collections::BTreeMap;

use slosh_node::clock::now_ns;
use slosh_node::report::AlarmRecord;
use slosh_wire::{
    control_kind, Control, Life, ProcessKind, Pub, Reply, SafeStopCause, Said, StageEvent, Status,
};

use super::children::{spawn, Spawned};
use super::supervise::{Launch, CHAIN_BUDGET, LAW_BUDGET};
use super::supervisor::{Action, Event, Supervisor};

/// The executor: the children and the launcher's ports.
pub struct Exec<'a> {
    pub l: &'a Launch<'a>,
    pub children: Vec<Spawned>,
    pub control: &'a Pub<Control>,
    pub status_pub: Option<Pub<Status>>,
    pub control_seq: u64,
    pub sup: Supervisor,
    /// Compute p99 (ns) per pid: heartbeats, or a controller's dry run.
    pub p99: BTreeMap<u32, u64>,
    /// pid → (status samples, last state, last stamp ns).
    pub health: BTreeMap<u32, (u64, u32, u64)>,
    /// Memory locked, per pid (from READY).
    pub locked: BTreeMap<u32, bool>,
    pub alarms: Vec<AlarmRecord>,
    pub replies: u64,
    pub last_cycle: u64,
    pub period_ns: u64,
}

impl Exec<'_> {
    pub fn send(&mut self, kind: u32, target: ProcessKind, arg: u64) {
        self.control_seq += 1;
        let _ = self.control.send(Control {
            seq: self.control_seq,
            stamp_ns: now_ns(),
            kind,
            target: target as u32,
            arg,
            ..Default::default()
        });
    }

    pub fn alarm(&mut self, cycle: u64, source: &str, text: String) {
        tracing::warn!("alarm at cycle {cycle} ({source}): {text}");
        self.alarms.push(AlarmRecord {
            cycle,
            source: source.into(),
            kind: None,
            text,
        });
    }

    pub fn controller(&mut self, id: u32) -> Option<&mut Spawned> {
        self.children
            .iter_mut()
            .find(|c| c.name == "controller" && c.id == id && c.exited.is_none())
    }

    pub fn pid_of(&self, name: &str, id: u32) -> Option<u32> {
        self.children
            .iter()
            .find(|c| c.name == name && c.id == id && c.exited.is_none())
            .map(|c| c.pid())
    }

    /// Σ compute p99 of plant, observer and safety filter (ns).
    fn chain_p99_without_controller(&self) -> u64 {
        ["plant", "eso", "safety"]
            .iter()
            .filter_map(|n| self.pid_of(n, 0))
            .map(|pid| self.p99.get(&pid).copied().unwrap_or(0))
            .sum()
    }

    fn budget_ns(&self) -> u64 {
        (CHAIN_BUDGET * self.period_ns as f64) as u64
    }

    /// Publish a status sample of the launcher (answers to `slosh swap`).
    pub fn publish(&mut self, s: Status) {
        self.replies += 1;
        if let Some(p) = &self.status_pub {
            let _ = p.send(Status {
                seq: self.replies,
                stamp_ns: now_ns(),
                process: ProcessKind::Launcher as u32,
                pid: std::process::id(),
                ..s
            });
        }
    }

    /// Step the machine and execute what it returns.
    pub fn step(&mut self, ev: Event) {
        let actions = self.sup.step(now_ns(), ev);
        self.execute(actions);
    }

    pub fn execute(&mut self, actions: Vec<Action>) {
        let mut queue: std::collections::VecDeque<Action> = actions.into();
        while let Some(a) = queue.pop_front() {
            let more = self.execute_one(a);
            queue.extend(more);
        }
    }

    fn execute_one(&mut self, a: Action) -> Vec<Action> {
        let cycle = self.last_cycle;
        match a {
            Action::Spawn { id, law, gains } => {
                let mut extra = vec!["--shadow".to_string()];
                if let Some(g) = gains.or_else(|| self.l.a.gains.clone()) {
                    extra.extend(["--gains".into(), g.display().to_string()]);
                }
                for i in &self.l.a.inject_swap {
                    extra.extend(["--inject".into(), i.clone()]);
                }
                let args = self.l.controller_args(law, id, &extra);
                match spawn(self.l.bins, "controller", id, &args, self.l.placement) {
                    Ok(s) => {
                        self.children.push(s);
                        Vec::new()
                    }
                    Err(e) => self.sup.spawn_failed(id, cycle, &e.to_string()),
                }
            }
            Action::Shadow { id } => {
                let dry = self
                    .pid_of("controller", id)
                    .and_then(|p| self.p99.get(&p).copied())
                    .unwrap_or(0);
                let limit = (LAW_BUDGET * self.period_ns as f64) as u64;
                if dry > limit {
                    self.alarm(
                        cycle,
                        "launcher",
                        format!(
                            "controller {id}: dry-run compute p99 {:.0} µs exceeds {:.0} µs of the {:.0} µs period: swap refused",
                            dry as f64 * 1e-3,
                            limit as f64 * 1e-3,
                            self.period_ns as f64 * 1e-3
                        ),
                    );
                    // Answered as the safety filter answers a refusal.
                    self.publish(Status::event(StageEvent::SwapRefused {
                        to: id,
                        active: self.sup.active(),
                        cycle,
                    }));
                    return self.sup.step(now_ns(), Event::Refused { to: id, cycle });
                }
                let (cpu, fifo) = (self.l.placement.off_chain_cpu(), self.l.fifo);
                if let Some(c) = self.controller(id) {
                    c.place(
                        "shadow",
                        cpu,
                        fifo,
                        "shadow: beside the chain on the other core, at the chain's priority (never delays the active stages)".into(),
                    );
                }
                self.send(control_kind::SWAP, ProcessKind::Safety, id as u64);
                Vec::new()
            }
            Action::Brake => {
                self.send(control_kind::BRAKE, ProcessKind::Safety, 0);
                Vec::new()
            }
            Action::AbortSwap { id } => {
                // The requester hears first, from here (the safety filter's
                // refusal of the cancelled shadow follows).
                self.publish(Status::reply(Reply::SwapAborted {
                    id,
                    active: self.sup.active(),
                    cycle: self.last_cycle,
                }));
                self.send(control_kind::CANCEL_SWAP, ProcessKind::Safety, id as u64);
                Vec::new()
            }
            Action::Promote { id } => {
                self.promote(id);
                Vec::new()
            }
            Action::Retire { id } => {
                let cpu = self.l.placement.off_chain_cpu();
                if let Some(c) = self.controller(id) {
                    c.place(
                        "retire",
                        cpu,
                        None,
                        "retired: stopped off the chain's core at normal priority".into(),
                    );
                }
                self.send(control_kind::STOP, ProcessKind::Controller, id as u64);
                Vec::new()
            }
            Action::SpawnObserver => {
                let mut args = self.l.common();
                args.push("--restart".into());
                match spawn(self.l.bins, "eso", 0, &args, self.l.placement) {
                    Ok(s) => self.children.push(s),
                    Err(e) => self.alarm(cycle, "launcher", format!("observer restart: {e}")),
                }
                Vec::new()
            }
            Action::PlaceObserver => {
                let (cpu, fifo) = (self.l.placement.cpu.get("eso").copied(), self.l.fifo);
                if let Some(c) = self
                    .children
                    .iter_mut()
                    .find(|c| c.name == "eso" && c.exited.is_none())
                {
                    c.place(
                        "ready",
                        cpu,
                        fifo,
                        "restarted observer, warmed up: chain stage".into(),
                    );
                }
                Vec::new()
            }
            Action::Alarm { cycle, text } => {
                self.alarm(cycle, "launcher", text);
                Vec::new()
            }
            Action::Reply { seq, id } => {
                self.publish(Status::reply(Reply::SwapStarted { request: seq, id }));
                Vec::new()
            }
        }
    }

    /// Give the active controller the chain's placement if its compute fits
    /// the budget beside the other stages; else it stays on the other core.
    fn promote(&mut self, id: u32) {
        let Some(pid) = self.pid_of("controller", id) else {
            return;
        };
        let own = self.p99.get(&pid).copied().unwrap_or(0);
        let others = self.chain_p99_without_controller();
        let budget = self.budget_ns();
        let us = |ns: u64| ns as f64 * 1e-3;
        let (cpu, why) = if others + own <= budget {
            (
                self.l.placement.cpu.get("controller").copied(),
                format!(
                    "active: on the chain's core (chain compute p99 {:.0} + {:.0} µs within the budget {:.0} µs)",
                    us(others),
                    us(own),
                    us(budget)
                ),
            )
        } else {
            (
                self.l.placement.off_chain_cpu(),
                format!(
                    "active: stays on the other core (chain compute p99 {:.0} + {:.0} µs > budget {:.0} µs)",
                    us(others),
                    us(own),
                    us(budget)
                ),
            )
        };
        let fifo = self.l.fifo;
        if let Some(c) = self.controller(id) {
            c.place("promote", cpu, fifo, why);
        }
    }

    pub fn on_status(&mut self, s: &Status) {
        let h = self.health.entry(s.pid).or_insert((0, 0, 0));
        h.0 += 1;
        h.1 = s.state;
        h.2 = s.stamp_ns;
        if s.compute_p99_ns > 0 {
            self.p99.insert(s.pid, s.compute_p99_ns);
        }
        self.last_cycle = self.last_cycle.max(s.last_seq);
        // A code this build does not know cannot come: the layout tag
        // refuses a process built with other codes.
        let Some(said) = s.said() else { return };
        let ev = match (said, ProcessKind::from_u32(s.process)) {
            (Said::Life(Life::Ready), Some(ProcessKind::Controller)) => {
                self.locked.insert(s.pid, s.memory_locked != 0);
                Some(Event::Ready {
                    id: s.id,
                    compute_p99_ns: s.compute_p99_ns,
                })
            }
            (Said::Life(Life::Ready), kind) => {
                self.locked.insert(s.pid, s.memory_locked != 0);
                // Only a restarted observer reports READY during the run.
                (kind == Some(ProcessKind::Eso)).then_some(Event::ObserverReady)
            }
            (Said::Life(Life::Running | Life::Done | Life::Exited), _) => None,
            (Said::Event(e), Some(ProcessKind::Safety)) => of_safety(e),
            (Said::Event(StageEvent::SafeStop { cause, cycle }), Some(ProcessKind::Plant)) => {
                let why = match cause {
                    SafeStopCause::SafetySilent => "safety filter silent",
                    SafeStopCause::BridgeFault => "servo bridge fault",
                };
                self.alarm(cycle, "plant", format!("{why}: plant safe stop"));
                None
            }
            // The launcher's own refusals and replies, for `slosh swap`.
            (Said::Event(_) | Said::Reply(_), _) => None,
        };
        if let Some(ev) = ev {
            self.step(ev);
        }
    }

    /// Children that exited during the run. Ok(true): the plant finished.
    pub fn check_children(&mut self) -> Result<bool, String> {
        let cycle = self.last_cycle;
        let mut lost: Vec<(usize, Option<i32>)> = Vec::new();
        for (i, c) in self.children.iter_mut().enumerate() {
            if c.exited.is_some() {
                continue;
            }
            if let Ok(Some(st)) = c.child.try_wait() {
                c.exited = Some(st.code());
                if c.name == "plant" {
                    if st.success() {
                        return Ok(true);
                    }
                    return Err(format!(
                        "plant stopped during the run ({}); see its message above",
                        st.code()
                            .map(|c| format!("exit code {c}"))
                            .unwrap_or_else(|| "killed".into())
                    ));
                }
                lost.push((i, st.code()));
            }
        }
        for (i, code) in lost {
            let (name, id) = (self.children[i].name, self.children[i].id);
            let how = code
                .map(|c| format!("exit code {c}"))
                .unwrap_or_else(|| "killed".into());
            match name {
                "controller" => {
                    if self.sup.was_retired(id) && code == Some(0) {
                        continue;
                    }
                    self.children[i].faulted = true;
                    self.step(Event::Exited { id, code, cycle });
                }
                "eso" => {
                    self.children[i].faulted = true;
                    self.step(Event::ObserverExited { code, cycle });
                }
                "safety" => {
                    self.children[i].faulted = true;
                    self.alarm(
                        cycle,
                        "launcher",
                        format!("safety filter exited ({how}): the plant runs its safe stop"),
                    );
                }
                "planner" => {
                    self.children[i].faulted = true;
                    self.alarm(
                        cycle,
                        "launcher",
                        format!(
                            "planner exited ({how}) after publishing: restarted for late joiners"
                        ),
                    );
                    let args = self.l.common();
                    match spawn(self.l.bins, "planner", 0, &args, self.l.placement) {
                        Ok(s) => self.children.push(s),
                        Err(e) => self.alarm(cycle, "launcher", format!("planner restart: {e}")),
                    }
                }
                "recorder" => {
                    self.children[i].faulted = true;
                    self.alarm(
                        cycle,
                        "launcher",
                        format!("recorder exited ({how}): the log ends at its last whole chunk"),
                    );
                }
                _ => {}
            }
        }
        Ok(false)
    }
}

/// The supervisor's event for a safety-filter event (one exhaustive match).
fn of_safety(e: StageEvent) -> Option<Event> {
    match e {
        StageEvent::Switched {
            from, to, cycle, ..
        } => Some(Event::Switched { from, to, cycle }),
        StageEvent::SwapRefused { to, cycle, .. } => Some(Event::Refused { to, cycle }),
        StageEvent::ControllerSilent { id, cycle } => Some(Event::Silent { id, cycle }),
        StageEvent::ControllerRecovered { id, .. } => Some(Event::Recovered { id }),
        StageEvent::ObserverSilent { cycle } => Some(Event::ObserverSilent { cycle }),
        StageEvent::ObserverRecovered { cycle } => Some(Event::ObserverRecovered { cycle }),
        // The plant's; the safety filter never sends it.
        StageEvent::SafeStop { .. } => None,
    }
}
