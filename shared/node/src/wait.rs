//! The wait of every loop: one `futex_waitv` over the doorbells of the
//! topics a stage waits on and its Control topic, with an absolute
//! CLOCK_MONOTONIC deadline (slosh_wire::doorbell; issue 26). One syscall
//! to sleep, none to drain, no timer to arm, no millisecond rounding, and
//! nothing allocated per wake.
//!
//! A wait ends when a source has rung, when the instant passes, or on
//! SIGINT/SIGTERM. The caller then drains the samples of the sources that
//! woke it; [`Woke::has`] says which.

use core::ptr::NonNull;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use rustix::thread::futex;
use slosh_wire::doorbell::{bell_of, Bell};
use slosh_wire::services::{Sub, Topical};

use crate::clock::now_ns;
use crate::process::interrupted_by_termination;
use crate::ProcError;

/// One thing a [`Wait`] watches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Source(u32);

/// The deadline's bit in [`Woke`].
const TIMER: u32 = 1;

/// Sources one wait watches at most (a bit each in [`Woke`]).
const MAX_SOURCES: usize = 31;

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

    /// The instant passed with no notification.
    #[inline]
    pub fn timed_out(&self) -> bool {
        self.bits & !TIMER == 0 && !self.stop
    }
}

/// The doorbells of a loop's sources.
pub struct Wait {
    bells: [Option<NonNull<Bell>>; MAX_SOURCES],
    n: usize,
}

fn failed(e: impl core::fmt::Display) -> ProcError {
    ProcError::Failed(format!("wait: {e}"))
}

impl Wait {
    /// An empty set.
    pub fn new() -> Result<Self, ProcError> {
        // iceoryx2's signal handler records SIGINT/SIGTERM (without
        // SA_RESTART); installing it now makes a signal end the futex wait
        // (EINTR) from the start.
        let _ = interrupted_by_termination();
        Ok(Self {
            bells: [None; MAX_SOURCES],
            n: 0,
        })
    }

    /// Watch a listener.
    pub fn listener(&mut self, l: &Listener<slosh_wire::Slosh>) -> Result<Source, ProcError> {
        if self.n == MAX_SOURCES {
            return Err(failed("more than 31 sources"));
        }
        // The bell lives in the listener's segment: the listener outlives
        // its registration here (every stage holds both for the loop).
        let bell = bell_of(l).ok_or_else(|| failed("a listener without a doorbell"))?;
        self.bells[self.n] = Some(bell);
        self.n += 1;
        Ok(Source(1 << self.n))
    }

    /// Watch the listener of a subscription (every loop topic has one).
    pub fn on<T: Topical>(&mut self, sub: &Sub<T>) -> Result<Source, ProcError> {
        let l = sub.listener().ok_or_else(|| {
            ProcError::Failed(format!("{:?}: subscribed without a listener", T::TOPIC))
        })?;
        self.listener(l)
    }

    fn bells(&self) -> impl Iterator<Item = (u32, &Bell)> {
        self.bells[..self.n].iter().enumerate().map(|(i, b)| {
            // SAFETY: see `listener`.
            (1u32 << (i + 1), unsafe { b.expect("registered").as_ref() })
        })
    }

    /// The rings not yet taken, taken.
    fn take(&self) -> u32 {
        let mut bits = 0;
        for (bit, b) in self.bells() {
            if b.take() {
                bits |= bit;
            }
        }
        bits
    }

    /// Block until a source has rung, `at_ns` (CLOCK_MONOTONIC) passes, or
    /// a termination signal. `None`: no instant, block until a ring.
    /// Allocation-free.
    pub fn until(&self, at_ns: Option<u64>) -> Result<Woke, ProcError> {
        let deadline = at_ns.map(|at| futex::Timespec {
            tv_sec: (at / 1_000_000_000) as _,
            tv_nsec: (at % 1_000_000_000) as _,
        });
        loop {
            if interrupted_by_termination() {
                return Ok(Woke {
                    bits: 0,
                    stop: true,
                });
            }
            let bits = self.take();
            if bits != 0 {
                return Ok(Woke { bits, stop: false });
            }
            if at_ns.is_some_and(|at| now_ns() >= at) {
                return Ok(Woke {
                    bits: TIMER,
                    stop: false,
                });
            }
            let mut waits = [futex::Wait::new(); MAX_SOURCES];
            for ((_, b), w) in self.bells().zip(waits.iter_mut()) {
                w.val = b.seen() as u64;
                w.uaddr = futex::WaitPtr::new(b.word().as_ptr().cast());
                // Shared (not PRIVATE): the ringer is another process.
                w.flags = futex::WaitFlags::SIZE_U32;
            }
            let r = if self.n == 0 {
                match at_ns {
                    Some(at) => match crate::clock::sleep_until(at, crate::clock::SleepMode::Sleep)
                    {
                        crate::clock::Woke::Interrupted => Err(rustix::io::Errno::INTR),
                        _ => Ok(0),
                    },
                    None => Err(rustix::io::Errno::INVAL),
                }
            } else {
                futex::waitv(
                    &waits[..self.n],
                    futex::WaitvFlags::empty(),
                    deadline.as_ref(),
                    futex::ClockId::Monotonic,
                )
            };
            match r {
                // Woken, or a word moved before the sleep: take it above.
                Ok(_) | Err(rustix::io::Errno::AGAIN) | Err(rustix::io::Errno::TIMEDOUT) => {}
                // A signal: SIGINT/SIGTERM stop (above); any other (SIGCONT
                // after a stop, tests/attribution.rs) is a spurious wake.
                Err(rustix::io::Errno::INTR) => {
                    return Ok(Woke {
                        bits: 0,
                        stop: interrupted_by_termination(),
                    })
                }
                Err(rustix::io::Errno::NOSYS) => {
                    return Err(failed("futex_waitv needs Linux 5.16 or later"))
                }
                Err(e) => return Err(failed(e)),
            }
        }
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
        // median of an absolute futex deadline is the scheduler's latency.
        let median = late[late.len() / 2];
        assert!(median < 500_000, "median lateness {median} ns");
    }

    #[test]
    fn a_past_instant_ends_the_wait_at_once() {
        let wait = Wait::new().unwrap();
        let t0 = now_ns();
        assert!(wait.until(Some(1)).unwrap().timed_out());
        assert!(now_ns() - t0 < 50_000_000, "a past instant blocked");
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
