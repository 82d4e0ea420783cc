//! Pacing at a fixed period on absolute CLOCK_MONOTONIC deadlines: the
//! plant's clock and the launcher's canary tick the same way, so their
//! lateness compares.

use crate::clock::{now_ns, sleep_until, SleepMode, Woke};

/// Period k starts at t0 + k·T (absolute sleeps: no drift). A wake-up more
/// than a period late (the machine lost the CPU) re-phases the schedule so
/// that the period starts now instead of running the lost periods back to
/// back.
#[derive(Debug, Clone)]
pub struct Pacer {
    t0: u64,
    period_ns: u64,
    mode: SleepMode,
    /// Periods skipped by re-phasing.
    pub rephased: u64,
}

/// One period's start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// Its scheduled start (after any re-phasing, ns).
    pub deadline: u64,
    /// When the pacer woke (ns).
    pub woke: u64,
    /// How late it woke against the schedule before re-phasing (ns).
    pub late: u64,
}

impl Pacer {
    /// Periods of `period_ns` from `t0_ns`.
    pub fn new(t0_ns: u64, period_ns: u64, mode: SleepMode) -> Self {
        Self {
            t0: t0_ns,
            period_ns,
            mode,
            rephased: 0,
        }
    }

    /// The schedule's origin (moved by re-phasing).
    pub fn t0(&self) -> u64 {
        self.t0
    }

    /// Sleep to the start of period `k`; `None` if a signal interrupted the
    /// sleep (the caller checks for termination).
    pub fn wait(&mut self, k: u64) -> Option<Tick> {
        let mut deadline = self.t0 + k * self.period_ns;
        if sleep_until(deadline, self.mode) == Woke::Interrupted {
            return None;
        }
        let woke = now_ns();
        let late = woke.saturating_sub(deadline);
        if late > self.period_ns {
            let skip = late / self.period_ns;
            self.rephased += skip;
            self.t0 += skip * self.period_ns;
            deadline += skip * self.period_ns;
        }
        Some(Tick {
            deadline,
            woke,
            late,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_on_schedule_and_rephases_after_a_stall() {
        let period = 2_000_000;
        let mut p = Pacer::new(now_ns() + period, period, SleepMode::Sleep);
        let a = p.wait(0).unwrap();
        assert!(a.woke >= a.deadline);
        // Stall for 3.5 periods: the next tick is re-phased, not run late.
        std::thread::sleep(std::time::Duration::from_nanos(period * 7 / 2));
        let b = p.wait(1).unwrap();
        assert!(b.late > period, "late {}", b.late);
        assert!(p.rephased >= 2, "rephased {}", p.rephased);
        assert!(b.deadline <= b.woke && b.woke - b.deadline < period);
        // After it, the schedule goes on from the new origin.
        let c = p.wait(2).unwrap();
        assert_eq!(c.deadline, p.t0() + 2 * period);
    }
}
