//! The executor of the supervisor's actions: it owns the children and the
//! launcher's ports, turns status samples and child exits into
//! [`Event`]s, and carries out the [`Action`]s the pure machine returns.
//! Every decision is the supervisor's; this only does the I/O.

use std::collections::BTreeMap;

use slosh_node::clock::now_ns;
use slosh_node::report::AlarmRecord;
use slosh_wire::{
    control_kind, Control, Life, ProcessKind, Pub, Reply, SafeStopCause, Said, StageEvent, Status,
};

use crate::children::{spawn, Exit, Spawned};
use crate::supervisor::{Action, Event, Failure, Role, Supervisor};
use crate::Spec;

/// The executor: the children and the launcher's ports.
pub struct Exec<'a> {
    pub spec: &'a Spec,
    pub children: Vec<Spawned>,
    pub control: &'a Pub<Control>,
    pub status_pub: Option<Pub<Status>>,
    pub control_seq: u64,
    pub sup: Supervisor,
    /// pid → (status samples, last state, last stamp ns).
    pub health: BTreeMap<u32, (u64, u32, u64)>,
    /// Memory locked, per pid (from READY).
    pub locked: BTreeMap<u32, bool>,
    pub alarms: Vec<AlarmRecord>,
    pub replies: u64,
    pub last_cycle: u64,
    /// Every process is prepared and placed.
    pub proceed: bool,
    /// The run's end, once the supervisor decided it: Ok (the plant
    /// finished) or why it cannot go on.
    pub ended: Option<Result<(), Failure>>,
}

impl Exec<'_> {
    /// Start process (`kind`, `id`) and expect its READY.
    pub fn start(
        &mut self,
        kind: ProcessKind,
        id: u32,
        args: &[String],
    ) -> Result<(), crate::LaunchError> {
        let s = spawn(&self.spec.bins, kind, id, args, &self.spec.placement)?;
        self.children.push(s);
        self.sup.expect(now_ns(), kind, id);
        Ok(())
    }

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

    fn child(&mut self, kind: ProcessKind, id: u32) -> Option<&mut Spawned> {
        self.children.iter_mut().find(|c| c.is(kind, id))
    }

    pub fn pid_of(&self, kind: ProcessKind, id: u32) -> Option<u32> {
        self.children
            .iter()
            .find(|c| c.is(kind, id))
            .map(|c| c.pid())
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

    /// Spawn a replacement (no READY expected by the start-up: it is over).
    fn respawn(&mut self, kind: ProcessKind, id: u32, args: &[String]) -> Result<(), String> {
        let s = spawn(&self.spec.bins, kind, id, args, &self.spec.placement)
            .map_err(|e| e.to_string())?;
        self.children.push(s);
        Ok(())
    }

    fn execute_one(&mut self, a: Action) -> Vec<Action> {
        let cycle = self.last_cycle;
        // The spec outlives `self`'s borrow: a child can be placed by it.
        let spec: &Spec = self.spec;
        let (placement, fifo) = (&spec.placement, spec.fifo);
        match a {
            Action::Proceed => self.proceed = true,
            Action::Place {
                kind,
                id,
                at,
                role,
                why,
            } => {
                if let Some(c) = self.child(kind, id) {
                    c.place_as(at, role, placement, fifo, why);
                }
            }
            Action::Spawn { id, law, gains } => {
                let mut extra = vec!["--shadow".to_string()];
                extra.extend(self.spec.swap_extra(gains.as_ref()));
                let args = self.spec.controller_args(law, id, &extra);
                if let Err(e) = self.respawn(ProcessKind::Controller, id, &args) {
                    return self.sup.spawn_failed(id, cycle, &e);
                }
            }
            Action::Shadow { id } => {
                if let Some(c) = self.child(ProcessKind::Controller, id) {
                    c.place_as(
                        "shadow",
                        Role::Beside,
                        placement,
                        fifo,
                        "shadow: beside the chain on the other core, at the chain's priority (never delays the active stages)".into(),
                    );
                }
                self.send(control_kind::SWAP, ProcessKind::Safety, id as u64);
            }
            Action::AnnounceRefusal { id } => {
                // Answered as the safety filter answers a refusal.
                self.publish(Status::event(StageEvent::SwapRefused {
                    to: id,
                    active: self.sup.active(),
                    cycle,
                }));
            }
            Action::Brake => self.send(control_kind::BRAKE, ProcessKind::Safety, 0),
            Action::AbortSwap { id } => {
                // The requester hears first, from here (the safety filter's
                // refusal of the cancelled shadow follows).
                self.publish(Status::reply(Reply::SwapAborted {
                    id,
                    active: self.sup.active(),
                    cycle,
                }));
                self.send(control_kind::CANCEL_SWAP, ProcessKind::Safety, id as u64);
            }
            Action::Retire { id } => {
                if let Some(c) = self.child(ProcessKind::Controller, id) {
                    c.place_as(
                        "retire",
                        Role::Off,
                        placement,
                        fifo,
                        "retired: stopped off the chain's core at normal priority".into(),
                    );
                }
                self.send(control_kind::STOP, ProcessKind::Controller, id as u64);
            }
            Action::SpawnObserver => {
                let mut args = self.spec.common();
                args.push("--restart".into());
                if let Err(e) = self.respawn(ProcessKind::Eso, 0, &args) {
                    self.alarm(cycle, "launcher", format!("observer restart: {e}"));
                }
            }
            Action::SpawnPlanner => {
                let args = self.spec.common();
                if let Err(e) = self.respawn(ProcessKind::Planner, 0, &args) {
                    self.alarm(cycle, "launcher", format!("planner restart: {e}"));
                }
            }
            Action::Faulted { kind, id } => {
                if let Some(c) = self
                    .children
                    .iter_mut()
                    .rev()
                    .find(|c| c.kind == kind && c.id == id && c.exited.is_some())
                {
                    c.faulted = true;
                }
            }
            Action::Alarm { cycle, text } => self.alarm(cycle, "launcher", text),
            Action::Reply { seq, id } => {
                self.publish(Status::reply(Reply::SwapStarted { request: seq, id }))
            }
            Action::Finish => {
                self.ended.get_or_insert(Ok(()));
            }
            Action::Fail(f) => {
                self.ended.get_or_insert(Err(f));
            }
        }
        Vec::new()
    }

    pub fn on_status(&mut self, s: &Status) {
        let h = self.health.entry(s.pid).or_insert((0, 0, 0));
        h.0 += 1;
        h.1 = s.state;
        h.2 = s.stamp_ns;
        self.last_cycle = self.last_cycle.max(s.last_seq);
        // A code this build does not know cannot come: the layout tag
        // refuses a process built with other codes.
        let Some(said) = s.said() else { return };
        let Some(kind) = ProcessKind::from_u32(s.process) else {
            return;
        };
        let (id, compute_p99_ns) = (s.id, s.compute_p99_ns);
        let ev = match (said, kind) {
            (Said::Life(Life::Ready), _) => {
                self.locked.insert(s.pid, s.memory_locked != 0);
                Some(Event::Ready {
                    kind,
                    id,
                    compute_p99_ns,
                })
            }
            (Said::Life(Life::Running | Life::Done | Life::Exited), _) => (compute_p99_ns > 0)
                .then_some(Event::Compute {
                    kind,
                    id,
                    compute_p99_ns,
                }),
            (Said::Event(e), ProcessKind::Safety) => of_safety(e),
            (Said::Event(StageEvent::SafeStop { cause, cycle }), ProcessKind::Plant) => {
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

    /// Step the supervisor with every child that exited since the last call.
    pub fn check_children(&mut self) {
        let cycle = self.last_cycle;
        let mut exits = Vec::new();
        for c in self.children.iter_mut() {
            if c.exited.is_some() {
                continue;
            }
            if let Ok(Some(st)) = c.child.try_wait() {
                c.exited = Some(Exit {
                    code: st.code(),
                    cycle,
                });
                exits.push(Event::Exited {
                    kind: c.kind,
                    id: c.id,
                    code: st.code(),
                    cycle,
                });
            }
        }
        for ev in exits {
            self.step(ev);
        }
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
