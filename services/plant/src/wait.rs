//! The plant's wait for Actuation{k}: on the Actuation listener, the
//! Control listener and the instant it needs it by.

use std::time::Duration;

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
                }
            }
            if w.got.is_some() || w.stop {
                break;
            }
        }
        Ok(w)
    }
}

/// Cycles a lockstep plant may run ahead of the recorder (a quarter of its
/// buffer).
pub const RECORDER_LAG: u64 = (slosh_wire::services::RECORDER_BUFFER / 4) as u64;

/// Lockstep: wait until the recorder has drained up to `k − RECORDER_LAG`
/// (its RUNNING status carries the last measurement it holds).
pub fn wait_for_recorder(
    status: &Sub<Status>,
    member: &Member,
    k: u64,
    recorded: &mut u64,
    watchdog_s: f64,
) -> Result<(), ProcError> {
    let t0 = std::time::Instant::now();
    loop {
        while let Some(s) = status.next() {
            if s.process == ProcessKind::Recorder as u32 && s.state == status_state::RUNNING {
                *recorded = (*recorded).max(s.last_seq);
            }
        }
        if k < *recorded + RECORDER_LAG {
            return Ok(());
        }
        if t0.elapsed().as_secs_f64() > watchdog_s {
            return Err(ProcError::Failed(format!(
                "lockstep: the recorder has not drained cycle {} within {watchdog_s} s",
                k - RECORDER_LAG
            )));
        }
        if member
            .stack()
            .node()
            .wait(Duration::from_micros(200))
            .is_err()
        {
            return Ok(());
        }
    }
}
