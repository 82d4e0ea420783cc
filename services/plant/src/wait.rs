//! The plant's wait for Actuation{k}: on the Actuation listener, the
//! Control listener and the instant it needs it by.

use slosh_node::clock::now_ns;
use slosh_node::wait::{Source, Wait};
use slosh_node::ProcError;
use slosh_wire::*;

/// What the plant waits on.
pub struct Waiting {
    wait: Wait,
    on_act: Source,
    on_ctl: Source,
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

impl Waiting {
    /// Wait on `act` and the member's Control.
    pub fn new(act: &Sub<Actuation>, member: &Member) -> Result<Self, ProcError> {
        let mut wait = Wait::new()?;
        let on_act = wait.on(act)?;
        let on_ctl = wait.on(member.control())?;
        Ok(Self {
            wait,
            on_act,
            on_ctl,
        })
    }

    /// Wait until Actuation{k} arrives or `until` (ns) passes.
    pub fn actuation(
        &self,
        act: &Sub<Actuation>,
        member: &Member,
        k: u64,
        until: u64,
    ) -> Result<Waited, ProcError> {
        let mut w = Waited::default();
        while now_ns() < until {
            let woke = self.wait.until(Some(until))?;
            w.stop |= woke.stop;
            if woke.has(self.on_act) {
                act.clear_events();
                while let Some(a) = act.next() {
                    if a.seq == k {
                        w.got = Some((a, now_ns()));
                    } else if a.seq < k {
                        w.late += 1;
                    }
                }
            }
            if woke.has(self.on_ctl) {
                while let Some(c) = member.next_control() {
                    w.stop |= c.kind == control_kind::STOP;
                    w.safe_stop |= c.kind == control_kind::SAFE_STOP;
                }
            }
            if w.got.is_some() || w.stop {
                break;
            }
        }
        Ok(w)
    }
}
