//! Status: what a process tells the launcher and the tools. One fixed-size
//! sample on one service, with three meanings: a step of the sender's own
//! life cycle (READY, the RUNNING heartbeat, DONE, EXITED), a stage event
//! (a swap's outcome, an alarm, the plant's safe stop) and the launcher's
//! reply to `slosh swap`. [`Status::said`] decodes a sample and
//! [`Status::event`] / [`Status::reply`] encode one, each in one exhaustive
//! match: a new code must say what it means on both sides.

use iceoryx2::prelude::ZeroCopySend;

/// The codes carried in [`Status::state`].
pub mod status_state {
    /// Ports open, inputs present (trajectory received): ready for START.
    pub const READY: u32 = 1;
    /// Periodic heartbeat while running.
    pub const RUNNING: u32 = 2;
    /// The plant finished the requested cycles.
    pub const DONE: u32 = 3;
    /// Leaving after STOP or a signal; statistics written.
    pub const EXITED: u32 = 4;
    /// Safety filter: a swap took effect (`id` = new active controller,
    /// `prev_id` = the previous one, `du` = |Δu| at the switch,
    /// `last_seq` = the cycle of the switch).
    pub const SWITCHED: u32 = 6;
    /// Safety filter (or the launcher, refusing it by the CPU budget): a
    /// swap was refused (`id` = the refused controller, `prev_id` = the one
    /// that stays active, `last_seq` = the cycle).
    pub const SWAP_REFUSED: u32 = 7;
    /// Safety filter: the active controller is silent (`id` = its id,
    /// `last_seq` = the cycle); the fallback law drives the plant.
    pub const CONTROLLER_SILENT: u32 = 8;
    /// Safety filter: the observer is silent (`last_seq` = the cycle); it
    /// decides on its propagated estimate.
    pub const OBSERVER_SILENT: u32 = 9;
    /// Plant: the safety filter is silent; the bridge entered its own safe
    /// stop (`last_seq` = the cycle).
    pub const SAFETY_SILENT_STOP: u32 = 10;
    /// Launcher: answer to a swap request (`id` = the new controller id,
    /// 0 if it could not be started; `cycles` = request seq).
    pub const SWAP_STARTED: u32 = 11;
    /// Safety filter: the active controller answers again (`id`, `last_seq`).
    pub const CONTROLLER_RECOVERED: u32 = 12;
    /// Safety filter: estimates arrive again (`last_seq` = the cycle).
    pub const OBSERVER_RECOVERED: u32 = 13;
    /// Launcher: a requested swap ended before it switched because the new
    /// controller exited (`id` = its id, `prev_id` = the one that stays
    /// active, `last_seq` = the cycle; the reason is the run's last alarm).
    pub const SWAP_ABORTED: u32 = 14;
    /// Plant: the bridge latched a fault (drive, process data, soft limit);
    /// it entered its own safe stop (`last_seq` = the cycle).
    pub const BRIDGE_FAULT_STOP: u32 = 15;

    /// Every code, for the layout tag.
    pub const ALL: [u32; 14] = [
        READY,
        RUNNING,
        DONE,
        EXITED,
        SWITCHED,
        SWAP_REFUSED,
        CONTROLLER_SILENT,
        OBSERVER_SILENT,
        SAFETY_SILENT_STOP,
        SWAP_STARTED,
        CONTROLLER_RECOVERED,
        OBSERVER_RECOVERED,
        SWAP_ABORTED,
        BRIDGE_FAULT_STOP,
    ];

    /// A code's name (exports, logs), None for a code not listed here.
    pub fn name(code: u32) -> Option<&'static str> {
        Some(match code {
            READY => "ready",
            RUNNING => "running",
            DONE => "done",
            EXITED => "exited",
            SWITCHED => "switched",
            SWAP_REFUSED => "swap_refused",
            CONTROLLER_SILENT => "controller_silent",
            OBSERVER_SILENT => "observer_silent",
            SAFETY_SILENT_STOP => "safety_silent_stop",
            SWAP_STARTED => "swap_started",
            CONTROLLER_RECOVERED => "controller_recovered",
            OBSERVER_RECOVERED => "observer_recovered",
            SWAP_ABORTED => "swap_aborted",
            BRIDGE_FAULT_STOP => "bridge_fault_stop",
            _ => return None,
        })
    }
}

/// Status of a process, read by the launcher (see the module).
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[repr(C)]
#[type_name("slosh::Status")]
pub struct Status {
    /// Monotonic counter of this process' status samples.
    pub seq: u64,
    /// When it was published (ns).
    pub stamp_ns: u64,
    /// [`ProcessKind`](crate::ProcessKind) as u32.
    pub process: u32,
    /// OS process id.
    pub pid: u32,
    /// [`status_state`] value.
    pub state: u32,
    /// Controller id (controllers), else 0.
    pub id: u32,
    /// Cycles processed so far.
    pub cycles: u64,
    /// Last cycle index handled.
    pub last_seq: u64,
    /// SWITCHED / SWAP_REFUSED / SWAP_ABORTED: the controller id active
    /// before (and after a refusal); else 0.
    pub prev_id: u32,
    /// 1 if the process locked its memory (mlockall) and pre-faulted its
    /// stack, 0 if not (or not a real-time process).
    pub memory_locked: u32,
    /// SWITCHED: |u_new − u_old| at the switch (m/s²); else 0.
    pub du: f64,
    /// p99 of this stage's per-cycle compute time so far (ns); in READY of
    /// a controller, of its dry run. 0 = not known.
    pub compute_p99_ns: u64,
}

/// A step of the sender's own life cycle (its fields: `cycles`,
/// `last_seq`, `memory_locked`, `compute_p99_ns` of the sample).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Life {
    /// Prepared, ready for START.
    Ready,
    /// The heartbeat.
    Running,
    /// The plant finished its cycles.
    Done,
    /// Leaving; statistics written.
    Exited,
}

impl Life {
    /// Its code in [`Status::state`].
    pub fn code(self) -> u32 {
        match self {
            Life::Ready => status_state::READY,
            Life::Running => status_state::RUNNING,
            Life::Done => status_state::DONE,
            Life::Exited => status_state::EXITED,
        }
    }
}

/// Why the plant's bridge entered its own safe stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SafeStopCause {
    /// No Actuation for `faults.safety_timeout_cycles`.
    SafetySilent,
    /// The bridge latched a fault.
    BridgeFault,
}

/// What a stage saw that the launcher acts on or reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StageEvent {
    /// `to` is active from `cycle`; |Δu| = `du` at the switch.
    Switched {
        /// The controller active before.
        from: u32,
        /// The controller active now.
        to: u32,
        /// |u_new − u_old| at the switch (m/s²).
        du: f64,
        /// The cycle of the switch.
        cycle: u64,
    },
    /// The swap to `to` was refused; `active` stays.
    SwapRefused {
        /// The refused controller.
        to: u32,
        /// The one that stays active.
        active: u32,
        /// The cycle.
        cycle: u64,
    },
    /// The active controller `id` is silent; the fallback drives.
    ControllerSilent {
        /// Its id.
        id: u32,
        /// The cycle.
        cycle: u64,
    },
    /// The active controller `id` answers again.
    ControllerRecovered {
        /// Its id.
        id: u32,
        /// The cycle.
        cycle: u64,
    },
    /// No estimates: the safety filter decides on its propagated one.
    ObserverSilent {
        /// The cycle.
        cycle: u64,
    },
    /// Estimates arrive again.
    ObserverRecovered {
        /// The cycle.
        cycle: u64,
    },
    /// The plant's bridge entered its own safe stop.
    SafeStop {
        /// Why.
        cause: SafeStopCause,
        /// The cycle.
        cycle: u64,
    },
}

/// The launcher's answers to a `slosh swap` request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reply {
    /// Request `request` started controller `id` (0: it could not start).
    SwapStarted {
        /// The request's seq.
        request: u64,
        /// The new controller, 0 if none.
        id: u32,
    },
    /// The swap to `id` ended before it switched: its process exited.
    SwapAborted {
        /// The new controller.
        id: u32,
        /// The one that stays active.
        active: u32,
        /// The cycle.
        cycle: u64,
    },
}

/// What a [`Status`] sample says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Said {
    /// The sender's life cycle.
    Life(Life),
    /// A stage event.
    Event(StageEvent),
    /// A reply to `slosh swap`.
    Reply(Reply),
}

impl Status {
    /// What this sample says; None for a code this build does not know.
    pub fn said(&self) -> Option<Said> {
        use status_state as s;
        use StageEvent as E;
        let cycle = self.last_seq;
        Some(match self.state {
            s::READY => Said::Life(Life::Ready),
            s::RUNNING => Said::Life(Life::Running),
            s::DONE => Said::Life(Life::Done),
            s::EXITED => Said::Life(Life::Exited),
            s::SWITCHED => Said::Event(E::Switched {
                from: self.prev_id,
                to: self.id,
                du: self.du,
                cycle,
            }),
            s::SWAP_REFUSED => Said::Event(E::SwapRefused {
                to: self.id,
                active: self.prev_id,
                cycle,
            }),
            s::CONTROLLER_SILENT => Said::Event(E::ControllerSilent { id: self.id, cycle }),
            s::CONTROLLER_RECOVERED => Said::Event(E::ControllerRecovered { id: self.id, cycle }),
            s::OBSERVER_SILENT => Said::Event(E::ObserverSilent { cycle }),
            s::OBSERVER_RECOVERED => Said::Event(E::ObserverRecovered { cycle }),
            s::SAFETY_SILENT_STOP => Said::Event(E::SafeStop {
                cause: SafeStopCause::SafetySilent,
                cycle,
            }),
            s::BRIDGE_FAULT_STOP => Said::Event(E::SafeStop {
                cause: SafeStopCause::BridgeFault,
                cycle,
            }),
            s::SWAP_STARTED => Said::Reply(Reply::SwapStarted {
                request: self.cycles,
                id: self.id,
            }),
            s::SWAP_ABORTED => Said::Reply(Reply::SwapAborted {
                id: self.id,
                active: self.prev_id,
                cycle,
            }),
            _ => return None,
        })
    }

    /// The sample that reports `e` (the sender's seq, stamp, kind and pid
    /// are filled in when it is published).
    pub fn event(e: StageEvent) -> Status {
        use status_state as s;
        let base = Status::default();
        match e {
            StageEvent::Switched {
                from,
                to,
                du,
                cycle,
            } => Status {
                state: s::SWITCHED,
                id: to,
                prev_id: from,
                du,
                last_seq: cycle,
                ..base
            },
            StageEvent::SwapRefused { to, active, cycle } => Status {
                state: s::SWAP_REFUSED,
                id: to,
                prev_id: active,
                last_seq: cycle,
                ..base
            },
            StageEvent::ControllerSilent { id, cycle } => Status {
                state: s::CONTROLLER_SILENT,
                id,
                last_seq: cycle,
                ..base
            },
            StageEvent::ControllerRecovered { id, cycle } => Status {
                state: s::CONTROLLER_RECOVERED,
                id,
                last_seq: cycle,
                ..base
            },
            StageEvent::ObserverSilent { cycle } => Status {
                state: s::OBSERVER_SILENT,
                last_seq: cycle,
                ..base
            },
            StageEvent::ObserverRecovered { cycle } => Status {
                state: s::OBSERVER_RECOVERED,
                last_seq: cycle,
                ..base
            },
            StageEvent::SafeStop { cause, cycle } => Status {
                state: match cause {
                    SafeStopCause::SafetySilent => s::SAFETY_SILENT_STOP,
                    SafeStopCause::BridgeFault => s::BRIDGE_FAULT_STOP,
                },
                last_seq: cycle,
                ..base
            },
        }
    }

    /// The sample that carries `r`.
    pub fn reply(r: Reply) -> Status {
        use status_state as s;
        match r {
            Reply::SwapStarted { request, id } => Status {
                state: s::SWAP_STARTED,
                id,
                cycles: request,
                ..Status::default()
            },
            Reply::SwapAborted { id, active, cycle } => Status {
                state: s::SWAP_ABORTED,
                id,
                prev_id: active,
                last_seq: cycle,
                ..Status::default()
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_event_and_reply_decodes_to_itself() {
        let events = [
            StageEvent::Switched {
                from: 1,
                to: 2,
                du: 0.25,
                cycle: 7,
            },
            StageEvent::SwapRefused {
                to: 3,
                active: 1,
                cycle: 8,
            },
            StageEvent::ControllerSilent { id: 2, cycle: 9 },
            StageEvent::ControllerRecovered { id: 2, cycle: 10 },
            StageEvent::ObserverSilent { cycle: 11 },
            StageEvent::ObserverRecovered { cycle: 12 },
            StageEvent::SafeStop {
                cause: SafeStopCause::SafetySilent,
                cycle: 13,
            },
            StageEvent::SafeStop {
                cause: SafeStopCause::BridgeFault,
                cycle: 14,
            },
        ];
        let mut codes = Vec::new();
        for e in events {
            let s = Status::event(e);
            assert_eq!(s.said(), Some(Said::Event(e)));
            codes.push(s.state);
        }
        let replies = [
            Reply::SwapStarted { request: 5, id: 4 },
            Reply::SwapAborted {
                id: 4,
                active: 1,
                cycle: 15,
            },
        ];
        for r in replies {
            let s = Status::reply(r);
            assert_eq!(s.said(), Some(Said::Reply(r)));
            codes.push(s.state);
        }
        for l in [Life::Ready, Life::Running, Life::Done, Life::Exited] {
            let s = Status {
                state: l.code(),
                ..Status::default()
            };
            assert_eq!(s.said(), Some(Said::Life(l)));
            codes.push(s.state);
        }
        // One code each, every one listed and named.
        let mut unique = codes.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), codes.len());
        assert_eq!(codes.len(), status_state::ALL.len());
        for c in codes {
            assert!(status_state::ALL.contains(&c));
            assert!(status_state::name(c).is_some());
        }
        for c in status_state::ALL {
            let s = Status {
                state: c,
                ..Status::default()
            };
            assert!(s.said().is_some(), "code {c} decodes");
        }
        assert_eq!(
            Status {
                state: 99,
                ..Status::default()
            }
            .said(),
            None
        );
    }
}
