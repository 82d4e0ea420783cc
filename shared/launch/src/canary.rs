//! The canary: a bare absolute-deadline sleep loop beside the stack, on the
//! chain's core, at the loop period. Its lateness is the machine's floor; a
//! stack deadline miss while the canary was also late is the machine's.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use slosh_node::clock::{set_affinity, set_fifo, SleepMode};
use slosh_node::pace::Pacer;
use slosh_node::stats::Latency;

use crate::placement::Placement;

/// What the canary saw.
pub struct CanaryLog {
    /// Lateness of every wake-up (ns).
    pub lateness: Latency,
    /// (scheduled, woke) of every wake-up later than `late_ns`, in order.
    pub late_spans: Vec<(u64, u64)>,
    /// Periods skipped by re-phasing (woke more than a period late).
    pub rephased: u64,
    /// Placement errors (affinity/FIFO not permitted).
    pub errors: Vec<String>,
}

/// Wake-ups held back from the histogram until the canary is finished,
/// so that those after the run's last period can be left out: the
/// children exiting at the end of a run stall the chain's core for
/// milliseconds, which is not the machine the run ran on.
const HELD: usize = 512;

/// A running canary thread: its log and its newest (scheduled, lateness)
/// wake-ups, not yet in the log's histogram.
pub struct Canary {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<(CanaryLog, VecDeque<(u64, u64)>)>,
}

impl Canary {
    /// Start at `t0_ns` with period `period_ns`, pinned to `cpu`, SCHED_FIFO
    /// `fifo` if given; wake-ups later than `late_ns` are kept as spans.
    pub fn start(
        t0_ns: u64,
        period_ns: u64,
        cpu: Option<usize>,
        fifo: Option<i32>,
        late_ns: u64,
        capacity: usize,
    ) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let handle = std::thread::spawn(move || {
            let mut errors = Vec::new();
            if let Some(c) = cpu {
                if let Err(e) = set_affinity(0, c) {
                    errors.push(format!("canary: {e}"));
                }
            }
            if let Some(p) = fifo {
                if let Err(e) = set_fifo(0, p) {
                    errors.push(format!("canary: {e}"));
                }
            }
            let mut log = CanaryLog {
                lateness: Latency::new(),
                late_spans: Vec::with_capacity(capacity),
                rephased: 0,
                errors,
            };
            let mut held = VecDeque::with_capacity(HELD + 1);
            let mut pacer = Pacer::new(t0_ns, period_ns, SleepMode::Sleep);
            let mut k = 0u64;
            while !s.load(Ordering::Relaxed) {
                if let Some(tick) = pacer.wait(k) {
                    // Against the schedule before re-phasing.
                    let at = tick.woke - tick.late;
                    held.push_back((at, tick.late.max(1)));
                    if held.len() > HELD {
                        if let Some((_, late)) = held.pop_front() {
                            log.lateness.record(late);
                        }
                    }
                    if tick.late > late_ns && log.late_spans.len() < log.late_spans.capacity() {
                        log.late_spans.push((at, tick.woke));
                    }
                }
                log.rephased = pacer.rephased;
                k += 1;
            }
            (log, held)
        });
        Self { stop, handle }
    }

    /// The canary of a run (and of `slosh doctor`, so the two agree): at
    /// `placement`'s canary CPU and SCHED_FIFO `fifo`; wake-ups later than
    /// a quarter period kept as spans for attributing misses.
    pub fn beside_chain(
        t0_ns: u64,
        period_ns: u64,
        placement: &Placement,
        fifo: Option<i32>,
        capacity: usize,
    ) -> Self {
        Self::start(
            t0_ns,
            period_ns,
            placement.canary_cpu(),
            fifo,
            period_ns / 4,
            capacity,
        )
    }

    /// Stop and return the log of every wake-up.
    pub fn finish(self) -> CanaryLog {
        self.finish_before(u64::MAX)
    }

    /// Stop and return the log of the wake-ups scheduled before `end_ns`
    /// (the end of the run's last period).
    pub fn finish_before(self, end_ns: u64) -> CanaryLog {
        self.stop.store(true, Ordering::Relaxed);
        match self.handle.join() {
            Ok((mut log, held)) => {
                for (at, late) in held {
                    if at < end_ns {
                        log.lateness.record(late);
                    }
                }
                log.late_spans.retain(|(at, _)| *at < end_ns);
                log
            }
            Err(_) => CanaryLog {
                lateness: Latency::new(),
                late_spans: Vec::new(),
                rephased: 0,
                errors: vec!["canary thread panicked".into()],
            },
        }
    }
}

/// Split deadline misses into (machine, stack): a miss whose period
/// [D − T, D] overlaps a span in which the canary was late (scheduled →
/// woke) is the machine's; the others are the stack's.
pub fn attribute(miss_deadlines: &[u64], spans: &[(u64, u64)], period_ns: u64) -> (u64, u64) {
    let (mut machine, mut stack) = (0, 0);
    for &d in miss_deadlines {
        let a = d.saturating_sub(period_ns);
        // spans are sorted by scheduled time; any span scheduled after d
        // cannot overlap.
        let end = spans.partition_point(|s| s.0 <= d);
        if spans[..end].iter().rev().any(|&(s, w)| s <= d && w >= a) {
            machine += 1;
        } else {
            stack += 1;
        }
    }
    (machine, stack)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn misses_overlapping_a_late_canary_are_the_machines() {
        let t = 1_000_000;
        // Canary late from 10.2 ms to 13.5 ms (one outage), and 20.0-20.3 ms.
        let spans = [(10_200_000, 13_500_000), (20_000_000, 20_300_000)];
        // Deadlines: 12 ms (inside outage), 14 ms (period 13-14 overlaps
        // the end 13.5), 16 ms (clear), 21 ms (period 20-21 overlaps).
        let (m, s) = attribute(&[12_000_000, 14_000_000, 16_000_000, 21_000_000], &spans, t);
        assert_eq!((m, s), (3, 1));
        assert_eq!(attribute(&[5_000_000], &[], t), (0, 1));
    }

    #[test]
    fn wake_ups_after_the_end_are_left_out() {
        let period = 1_000_000;
        let t0 = slosh_node::clock::now_ns() + 2 * period;
        // Every wake-up counts as a late span (late_ns 0).
        let c = Canary::start(t0, period, None, None, 0, 1000);
        std::thread::sleep(std::time::Duration::from_millis(60));
        let log = c.finish_before(t0 + 20 * period);
        assert_eq!(log.lateness.summary().count, 20);
        assert_eq!(log.late_spans.len(), 20);
        assert!(log.late_spans.iter().all(|(at, _)| *at < t0 + 20 * period));
        // Without an end, every wake-up.
        let c = Canary::start(slosh_node::clock::now_ns(), period, None, None, 0, 1000);
        std::thread::sleep(std::time::Duration::from_millis(30));
        assert!(c.finish().lateness.summary().count >= 20);
    }
}
