//! A wake-up at an absolute CLOCK_MONOTONIC instant that a WaitSet can
//! sleep on with nanosecond precision.
//!
//! iceoryx2's WaitSet on Linux waits with `epoll_wait`, whose timeout is in
//! whole milliseconds: `wait_and_process_once_with_timeout` rounds every
//! timeout *up* to the next millisecond (iceoryx2-bb-linux 0.10,
//! `Epoll::timed_wait`). A 0.7 ms give-up therefore fires after 1-2 ms,
//! past the plant's deadline: every cycle decided by a timer (a dead
//! controller, a silent observer) was a deadline miss. A timerfd armed at
//! the instant and attached to the WaitSet wakes it on time.

use core::fmt;
use std::os::fd::{AsRawFd, OwnedFd};

use iceoryx2::prelude::{FileDescriptor, FileDescriptorBased, SynchronousMultiplexing};
use rustix::time::{
    timerfd_create, timerfd_settime, Itimerspec, TimerfdClockId, TimerfdFlags, TimerfdTimerFlags,
    Timespec,
};

/// A one-shot timer on CLOCK_MONOTONIC (the clock of `clock::now_ns`).
pub struct WakeAt {
    fd: OwnedFd,
    // The WaitSet's view of `fd`; non-owning, `fd` closes it.
    handle: FileDescriptor,
}

impl WakeAt {
    /// A disarmed timer.
    pub fn new() -> Result<Self, String> {
        let fd = timerfd_create(
            TimerfdClockId::Monotonic,
            TimerfdFlags::NONBLOCK | TimerfdFlags::CLOEXEC,
        )
        .map_err(|e| format!("timerfd: {e}"))?;
        let handle = FileDescriptor::non_owning_new(fd.as_raw_fd())
            .ok_or_else(|| "timerfd: invalid descriptor".to_string())?;
        Ok(Self { fd, handle })
    }

    /// Fire at `at_ns` (CLOCK_MONOTONIC); an instant already past fires at
    /// once. Re-arming discards an expiry not yet consumed.
    #[inline]
    pub fn arm_at(&self, at_ns: u64) {
        // it_value zero would disarm: the earliest instant is 1 ns.
        let at = at_ns.max(1);
        let spec = Itimerspec {
            it_interval: Timespec {
                tv_sec: 0,
                tv_nsec: 0,
            },
            it_value: Timespec {
                tv_sec: (at / 1_000_000_000) as _,
                tv_nsec: (at % 1_000_000_000) as _,
            },
        };
        let _ = timerfd_settime(&self.fd, TimerfdTimerFlags::ABSTIME, &spec);
    }

    /// Consume an expiry (call when the WaitSet reports this timer, or it
    /// reports it again at once).
    #[inline]
    pub fn clear(&self) {
        let mut buf = [0u8; 8];
        let _ = rustix::io::read(&self.fd, &mut buf);
    }
}

impl FileDescriptorBased for WakeAt {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.handle
    }
}

impl SynchronousMultiplexing for WakeAt {}

impl fmt::Debug for WakeAt {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "WakeAt(fd {})", self.fd.as_raw_fd())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::now_ns;
    use iceoryx2::prelude::*;
    use std::time::Duration;

    #[test]
    fn a_waitset_wakes_on_the_instant_not_on_the_next_millisecond() {
        let ws = WaitSetBuilder::new().create::<ipc::Service>().unwrap();
        let timer = WakeAt::new().unwrap();
        let g = ws.attach_notification(&timer).unwrap();
        let mut late = Vec::new();
        for _ in 0..20 {
            let at = now_ns() + 300_000;
            timer.arm_at(at);
            let mut fired = false;
            ws.wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(&g) {
                        timer.clear();
                        fired = true;
                    }
                    CallbackProgression::Continue
                },
                Duration::from_millis(50),
            )
            .unwrap();
            let woke = now_ns();
            assert!(fired, "the timer did not fire");
            assert!(woke >= at, "woke {} ns before the instant", at - woke);
            late.push(woke - at);
        }
        late.sort_unstable();
        // epoll's own timeout would wake >= 0.7 ms late every time; the
        // median of a timerfd wake-up is the scheduler's latency.
        assert!(
            late[late.len() / 2] < 500_000,
            "median lateness {} ns",
            late[late.len() / 2]
        );
    }

    #[test]
    fn a_past_instant_fires_at_once_and_rearming_discards_the_old_expiry() {
        let ws = WaitSetBuilder::new().create::<ipc::Service>().unwrap();
        let timer = WakeAt::new().unwrap();
        let g = ws.attach_notification(&timer).unwrap();
        timer.arm_at(1);
        std::thread::sleep(Duration::from_millis(2));
        // Re-armed far in the future: the expired one must not wake us.
        timer.arm_at(now_ns() + 10_000_000_000);
        let fired_within = |ms: u64| {
            let mut fired = false;
            ws.wait_and_process_once_with_timeout(
                |id| {
                    fired |= id.has_event_from(&g);
                    CallbackProgression::Continue
                },
                Duration::from_millis(ms),
            )
            .unwrap();
            fired
        };
        assert!(
            !fired_within(5),
            "an expiry from before the re-arm woke the WaitSet"
        );
        timer.arm_at(1);
        assert!(fired_within(500), "a past instant did not fire");
    }
}
