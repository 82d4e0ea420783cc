//! The loop of every stage woken by samples (the observer, the controllers,
//! the safety filter), written once: wait on the stage's sources, the
//! Control listener and the stage's own instant; stop on STOP or SIGINT /
//! SIGTERM; count the allocations inside the loop; the RUNNING heartbeat;
//! EXITED once the stage has written its report. A stage says only what
//! it waits on and what one wake does.

use slosh_wire::samples::{control_kind, Control};
use slosh_wire::services::Member;
use slosh_wire::Life;

use crate::clock::now_ns;
use crate::process::Heartbeat;
use crate::stats::Latency;
use crate::wait::{Wait, Woke};
use crate::ProcError;

/// A stage as the runner drives it.
pub trait Looped {
    /// Register the ports the stage waits on (the runner adds Control).
    fn sources(&mut self, wait: &mut Wait) -> Result<(), ProcError>;
    /// Touch the stage's ports once, so the loop's sends allocate nothing
    /// (slosh_wire::variant).
    fn warm(&self);
    /// The instant (CLOCK_MONOTONIC ns) to wake at without a sample.
    fn wake_at(&mut self, _now: u64) -> Option<u64> {
        None
    }
    /// One Control sample; true: the loop stops.
    fn on_control(&mut self, c: &Control) -> bool {
        c.kind == control_kind::STOP
    }
    /// A wake that is not a stop: drain the sources that woke it and step.
    fn on_wake(&mut self, woke: &Woke, beat: &mut Beat) -> Result<(), ProcError>;
    /// The loop has ended: write the report. Returns the cycles done and
    /// the last cycle's seq, for EXITED.
    fn finish(self, loop_allocations: u64) -> Result<(u64, u64), ProcError>;
}

/// The heartbeat, handed to each wake.
pub struct Beat<'m> {
    member: &'m Member,
    heartbeat: Heartbeat,
}

impl Beat<'_> {
    /// After `cycles` cycles, the last `last_seq`: publishes when due.
    #[inline]
    pub fn beat(&mut self, cycles: u64, last_seq: u64, compute: &Latency) {
        self.heartbeat.beat(self.member, cycles, last_seq, compute);
    }
}

/// Run `stage` until STOP or a termination signal, at `rate_hz` cycles a
/// second (the heartbeat's pace); `locked`: whether its memory is locked.
pub fn run<L: Looped>(
    member: &Member,
    rate_hz: f64,
    locked: bool,
    mut stage: L,
) -> Result<(), ProcError> {
    let mut wait = Wait::new()?;
    stage.sources(&mut wait)?;
    let on_control = wait.on(member.control())?;
    let mut beat = Beat {
        member,
        heartbeat: Heartbeat::new(rate_hz, locked),
    };
    stage.warm();
    member.warm();
    let alloc0 = crate::alloc::allocations();
    loop {
        let woke = wait.until(stage.wake_at(now_ns()))?;
        if woke.stop {
            break;
        }
        if woke.has(on_control) {
            let mut stop = false;
            while let Some(c) = member.next_control() {
                stop |= stage.on_control(&c);
            }
            if stop {
                break;
            }
        }
        stage.on_wake(&woke, &mut beat)?;
    }
    let loop_allocations = crate::alloc::allocations() - alloc0;
    let (cycles, last_seq) = stage.finish(loop_allocations)?;
    member.status(Life::Exited, cycles, last_seq);
    Ok(())
}
