//! A wake-up at an absolute CLOCK_MONOTONIC instant that an epoll set can
//! sleep on with nanosecond precision.
//!
//! `epoll_wait`'s timeout is in whole milliseconds, rounded *up* (iceoryx2's
//! WaitSet had the same: iceoryx2-bb-linux 0.10, `Epoll::timed_wait`). A
//! 0.7 ms give-up then fired after 1-2 ms, past the plant's deadline: every
//! cycle decided by a timer (a dead controller, a silent observer) was a
//! deadline miss. A timerfd armed at the instant wakes the set on time.

use core::fmt;
use std::os::fd::{AsFd, AsRawFd, BorrowedFd, OwnedFd};

use rustix::time::{
    timerfd_create, timerfd_settime, Itimerspec, TimerfdClockId, TimerfdFlags, TimerfdTimerFlags,
    Timespec,
};

/// A one-shot timer on CLOCK_MONOTONIC (the clock of `clock::now_ns`).
pub struct WakeAt {
    fd: OwnedFd,
}

impl WakeAt {
    /// A disarmed timer.
    pub fn new() -> Result<Self, String> {
        let fd = timerfd_create(
            TimerfdClockId::Monotonic,
            TimerfdFlags::NONBLOCK | TimerfdFlags::CLOEXEC,
        )
        .map_err(|e| format!("timerfd: {e}"))?;
        Ok(Self { fd })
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

    /// Consume an expiry (call when epoll reports this timer, or it reports
    /// it again at once).
    #[inline]
    pub fn clear(&self) {
        let mut buf = [0u8; 8];
        let _ = rustix::io::read(&self.fd, &mut buf);
    }
}

impl AsFd for WakeAt {
    fn as_fd(&self) -> BorrowedFd<'_> {
        self.fd.as_fd()
    }
}

impl fmt::Debug for WakeAt {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "WakeAt(fd {})", self.fd.as_raw_fd())
    }
}
