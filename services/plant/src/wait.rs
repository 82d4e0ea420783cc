//! The plant's wait for Actuation{k}: on the Actuation listener, the
//! Control listener and the deadline timer of one WaitSet.

use core::time::Duration;

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetGuard;
use slosh_node::clock::now_ns;
use slosh_node::process::wake_outcome;
use slosh_node::waitset::Waits;
use slosh_node::wake::WakeAt;
use slosh_node::ProcError;
use slosh_wire::*;

/// What the plant waits on.
pub struct Waiting<'w, 'a> {
    /// The WaitSet.
    pub ws: &'w Waits,
    /// Actuation arrived.
    pub g_act: WaitSetGuard<'w, 'a, ipc::Service>,
    /// Control arrived.
    pub g_ctl: WaitSetGuard<'w, 'a, ipc::Service>,
    /// The deadline timer fired.
    pub g_wake: WaitSetGuard<'w, 'a, ipc::Service>,
    /// The deadline timer (a WaitSet timeout is whole milliseconds).
    pub timer: &'a WakeAt,
}

/// What one wait brought.
#[derive(Default)]
pub struct Waited {
    /// Actuation{k} and when it was received.
    pub got: Option<(Actuation, u64)>,
    /// Actuations for earlier periods that came meanwhile.
    pub late: u64,
    /// STOP or a signal.
    pub stop: bool,
    /// The launcher asked for the safe stop.
    pub safe_stop: bool,
}

impl Waiting<'_, '_> {
    /// Wait until Actuation{k} arrives or `until` (ns) passes; realtime:
    /// the timer ends the wait on the instant, the timeout is a backstop
    /// `backstop_ns` later.
    pub fn actuation(
        &self,
        act: &Sub<Actuation>,
        member: &Member,
        k: u64,
        until: u64,
        backstop_ns: u64,
        realtime: bool,
    ) -> Result<Waited, ProcError> {
        let mut w = Waited::default();
        if realtime {
            self.timer.arm_at(until);
        }
        loop {
            let remaining = until.saturating_sub(now_ns());
            if remaining == 0 {
                return Ok(w);
            }
            let r = self.ws.wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(&self.g_wake) {
                        self.timer.clear();
                    }
                    if id.has_event_from(&self.g_act) {
                        act.clear_events();
                        while let Some(a) = act.next() {
                            if a.seq == k {
                                w.got = Some((a, now_ns()));
                            } else if a.seq < k {
                                w.late += 1;
                            }
                        }
                    }
                    if id.has_event_from(&self.g_ctl) {
                        while let Some(c) = member.next_control() {
                            w.stop |= c.kind == control_kind::STOP;
                            w.safe_stop |= c.kind == control_kind::SAFE_STOP;
                        }
                    }
                    CallbackProgression::Continue
                },
                Duration::from_nanos(remaining + backstop_ns),
            );
            w.stop |= wake_outcome(r)?;
            if w.got.is_some() || w.stop {
                return Ok(w);
            }
        }
    }
}
