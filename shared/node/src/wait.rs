//! The wait of every loop: one epoll over the listeners of the topics a
//! stage waits on, its Control listener and a wake-up timer, allocating
//! nothing per wake (iceoryx2 0.10's WaitSet collects the triggered
//! descriptors into fresh vectors on every wake-up, two allocations a cycle
//! in each stage).
//!
//! A wait ends when a listener has notifications, when the instant passes
//! (a timerfd armed at it: epoll's own timeout is whole milliseconds), or
//! on SIGINT/SIGTERM. The caller then drains the samples of the sources
//! that woke it; [`Woke::has`] says which.

use core::mem::MaybeUninit;
use std::os::fd::{AsFd, BorrowedFd, OwnedFd};
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::FileDescriptorBased;
use rustix::event::epoll;
use rustix::time::Timespec;
use slosh_wire::services::{Sub, Topical};

use crate::clock::now_ns;
use crate::process::interrupted_by_termination;
use crate::wake::WakeAt;
use crate::ProcError;

/// One thing a [`Wait`] watches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Source(u32);

/// The timer's token in the epoll set.
const TIMER: Source = Source(1);

/// What ended a wait.
#[derive(Debug, Clone, Copy, Default)]
pub struct Woke {
    bits: u32,
    /// SIGINT or SIGTERM: the loop stops.
    pub stop: bool,
}

impl Woke {
    /// `s` has notifications (drain its samples).
    #[inline]
    pub fn has(&self, s: Source) -> bool {
        self.bits & s.0 != 0
    }

    /// The instant passed (or the backstop timeout) with no notification.
    #[inline]
    pub fn timed_out(&self) -> bool {
        self.bits & !TIMER.0 == 0 && !self.stop
    }
}

/// An epoll set of listeners plus a wake-up timer.
pub struct Wait {
    epoll: OwnedFd,
    timer: WakeAt,
    next: u32,
}

fn failed(e: impl core::fmt::Display) -> ProcError {
    ProcError::Failed(format!("wait: {e}"))
}

impl Wait {
    /// An empty set (with its timer).
    pub fn new() -> Result<Self, ProcError> {
        // iceoryx2's signal handler records SIGINT/SIGTERM; installing it
        // now makes a signal interrupt epoll_wait (EINTR) from the start.
        let _ = interrupted_by_termination();
        let epoll = epoll::create(epoll::CreateFlags::CLOEXEC).map_err(failed)?;
        let timer = WakeAt::new().map_err(ProcError::Failed)?;
        let w = Self {
            epoll,
            timer,
            next: TIMER.0 << 1,
        };
        w.add_fd(w.timer.as_fd(), TIMER)?;
        Ok(w)
    }

    fn add_fd(&self, fd: BorrowedFd<'_>, s: Source) -> Result<(), ProcError> {
        epoll::add(
            &self.epoll,
            fd,
            epoll::EventData::new_u64(s.0 as u64),
            epoll::EventFlags::IN,
        )
        .map_err(failed)
    }

    /// Watch a listener.
    pub fn listener(&mut self, l: &Listener<slosh_wire::Slosh>) -> Result<Source, ProcError> {
        if self.next == 0 {
            return Err(failed("more than 31 sources"));
        }
        let s = Source(self.next);
        self.next <<= 1;
        // SAFETY: the listener outlives its registration or is closed first
        // (epoll forgets a closed descriptor by itself); the set only reads
        // readiness, it never uses the descriptor otherwise.
        let fd = unsafe { BorrowedFd::borrow_raw(l.file_descriptor().native_handle()) };
        self.add_fd(fd, s)?;
        Ok(s)
    }

    /// Watch the listener of a subscription (every loop topic has one).
    pub fn on<T: Topical>(&mut self, sub: &Sub<T>) -> Result<Source, ProcError> {
        let l = sub.listener().ok_or_else(|| {
            ProcError::Failed(format!("{:?}: subscribed without a listener", T::TOPIC))
        })?;
        self.listener(l)
    }

    /// Block until a source has notifications, `at_ns` (CLOCK_MONOTONIC)
    /// passes, or a termination signal. `None`: no instant, block until a
    /// notification. Allocation-free.
    pub fn until(&self, at_ns: Option<u64>) -> Result<Woke, ProcError> {
        if interrupted_by_termination() {
            return Ok(Woke {
                bits: 0,
                stop: true,
            });
        }
        // The timer ends the wait on the instant; epoll's timeout (whole
        // milliseconds, rounded up) is only a backstop 2 ms later.
        let backstop = at_ns.map(|at| {
            self.timer.arm_at(at);
            let d = Duration::from_nanos(at.saturating_sub(now_ns())) + Duration::from_millis(2);
            Timespec {
                tv_sec: d.as_secs() as _,
                tv_nsec: d.subsec_nanos() as _,
            }
        });
        let mut events = [MaybeUninit::<epoll::Event>::uninit(); 8];
        let n = match epoll::wait(self.epoll.as_fd(), &mut events, backstop.as_ref()) {
            Ok((ready, _)) => {
                let mut bits = 0;
                for e in ready.iter() {
                    bits |= e.data.u64() as u32;
                }
                bits
            }
            // A signal: SIGINT/SIGTERM stop; any other (SIGCONT after a
            // stop, tests/attribution.rs) is a spurious wake.
            Err(rustix::io::Errno::INTR) => {
                return Ok(Woke {
                    bits: 0,
                    stop: interrupted_by_termination(),
                })
            }
            Err(e) => return Err(failed(e)),
        };
        if n & TIMER.0 != 0 {
            self.timer.clear();
        }
        Ok(Woke {
            bits: n,
            stop: false,
        })
    }

    /// Block at most `timeout` for a notification (off the real-time path:
    /// start-up, control waits).
    pub fn within(&self, timeout: Duration) -> Result<Woke, ProcError> {
        self.until(Some(now_ns() + timeout.as_nanos() as u64))
    }
}

/// A fixed-interval tick to wait for (the planner's and the recorder's
/// housekeeping): the instant of the next one, and whether one is due.
pub struct Ticks {
    next: u64,
    every: u64,
}

impl Ticks {
    /// Ticks every `every` from now.
    pub fn new(every: Duration) -> Self {
        let every = every.as_nanos().max(1) as u64;
        Self {
            next: now_ns() + every,
            every,
        }
    }

    /// The instant of the next tick (for [`Wait::until`]).
    pub fn next(&self) -> u64 {
        self.next
    }

    /// Whether a tick is due now; if so the next one is scheduled (ticks
    /// missed meanwhile are not made up).
    pub fn due(&mut self) -> bool {
        let now = now_ns();
        if now < self.next {
            return false;
        }
        self.next += self.every;
        if self.next <= now {
            self.next = now + self.every;
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wait_ends_on_the_instant_not_on_the_next_millisecond() {
        let wait = Wait::new().unwrap();
        let mut late = Vec::new();
        for _ in 0..20 {
            let at = now_ns() + 300_000;
            let woke = wait.until(Some(at)).unwrap();
            let now = now_ns();
            assert!(woke.timed_out(), "nothing but the timer can wake it");
            assert!(now >= at, "woke {} ns before the instant", at - now);
            late.push(now - at);
        }
        late.sort_unstable();
        // epoll's own timeout would wake >= 0.7 ms late every time; the
        // median of a timerfd wake-up is the scheduler's latency.
        let median = late[late.len() / 2];
        assert!(median < 500_000, "median lateness {median} ns");
    }

    #[test]
    fn a_past_instant_ends_the_wait_at_once_and_a_new_one_replaces_it() {
        let wait = Wait::new().unwrap();
        let t0 = now_ns();
        assert!(wait.until(Some(1)).unwrap().timed_out());
        assert!(now_ns() - t0 < 50_000_000, "a past instant blocked");
        // Armed in the past and not consumed, then re-armed 20 ms ahead:
        // the old expiry must not end the new wait early.
        wait.timer.arm_at(1);
        std::thread::sleep(Duration::from_millis(2));
        let at = now_ns() + 20_000_000;
        wait.until(Some(at)).unwrap();
        assert!(now_ns() >= at, "an expiry from before the re-arm woke it");
    }

    #[test]
    fn ticks_come_at_their_interval_and_missed_ones_are_not_made_up() {
        let mut t = Ticks::new(Duration::from_millis(5));
        assert!(!t.due(), "the first tick is one interval away");
        let first = t.next();
        std::thread::sleep(Duration::from_millis(23));
        assert!(t.due());
        assert!(!t.due(), "four missed ticks were made up");
        assert!(t.next() > first);
    }
}
