//! The plans a stage follows, read in place from the planner's samples:
//! the first plan and the replans after it, in a [`Schedule`] that every
//! stage asks for the reference at t_k = k·dt, so all of them switch at the
//! same cycle without talking to each other.

use std::time::Duration;

use iceoryx2::sample::Sample;
use slosh_reference::{Schedule, Trajectory};
use slosh_wire::samples::TrajectorySample;
use slosh_wire::services::{Member, Sub};

use crate::process::{wait_trajectory, ProcError};

/// One plan held in shared memory.
#[derive(Debug)]
pub struct Held(Sample<slosh_wire::Slosh, TrajectorySample, ()>);

impl Held {
    /// The sample's header fields.
    pub fn sample(&self) -> &TrajectorySample {
        self.0.payload()
    }
}

impl AsRef<Trajectory> for Held {
    fn as_ref(&self) -> &Trajectory {
        &self.0.payload().trajectory
    }
}

/// The schedule of plans plus the subscriber new plans come on.
pub struct PlanFeed {
    sub: Sub<TrajectorySample>,
    schedule: Schedule<Held>,
    /// Replans taken.
    pub replans: u64,
    /// Replans that arrived after their switch time had passed here (this
    /// stage switched later than the others).
    pub late: u64,
    /// Samples refused: malformed, or the schedule full.
    pub refused: u64,
    /// Cancels taken: the plan in force published again.
    pub cancels: u64,
}

impl PlanFeed {
    /// Wait (start-up) for the first plan, then take any replans already
    /// published (history).
    pub fn wait(
        member: &Member,
        sub: Sub<TrajectorySample>,
        timeout: Duration,
    ) -> Result<Self, ProcError> {
        let first = wait_trajectory(member, &sub, timeout)?;
        let mut f = Self {
            sub,
            schedule: Schedule::new(Held(first)),
            replans: 0,
            late: 0,
            refused: 0,
            cancels: 0,
        };
        f.poll(0.0);
        // Those were published before this stage started: not late.
        f.late = 0;
        Ok(f)
    }

    /// Take the plans published since the last call; `t` is the time of
    /// the cycle about to be computed. Cheap when there is nothing new (one
    /// receive), allocation-free.
    #[inline]
    pub fn poll(&mut self, t: f64) -> usize {
        let mut taken = 0;
        while let Some(s) = self.sub.next_in_place() {
            if s.payload().trajectory.validate().is_err() {
                self.refused += 1;
                continue;
            }
            let t0 = s.payload().trajectory.t0;
            // The plan in force published again cancels the later ones
            // (`slosh retarget --cancel`): no replan, and never late.
            let reinstated = self.schedule.plan_at(t).t0 == t0;
            match self.schedule.offer(Held(s), t) {
                Ok(()) if reinstated => {
                    taken += 1;
                    self.cancels += 1;
                }
                Ok(()) => {
                    taken += 1;
                    self.replans += 1;
                    if t0 < t {
                        self.late += 1;
                    }
                }
                Err(_) => self.refused += 1,
            }
        }
        taken
    }

    /// The plans held.
    pub fn schedule(&self) -> &Schedule<Held> {
        &self.schedule
    }
}
