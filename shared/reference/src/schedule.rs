//! The plans one run follows: the first plan, then each replan from its t0
//! on. Every stage of the loop keeps one and asks it for the reference at
//! t_k = k·dt, so all of them switch at the same cycle (the first with
//! t_k ≥ t0) without talking to each other.

use slosh_model::{RefPoint, Reference};

use crate::Trajectory;

/// The first cycle on a plan starting at `t0` in a loop of period `dt`:
/// the first k with t_k = k·dt ≥ t0, the rule [`Schedule::plan_at`] applies.
pub fn first_cycle_at(t0: f64, dt: f64) -> u64 {
    let k = (t0 / dt).ceil().max(0.0) as u64;
    if k > 0 && (k - 1) as f64 * dt >= t0 {
        k - 1
    } else {
        k
    }
}

/// Plans held at once: the one in force and replans waiting for their t0.
pub const SCHEDULE_CAPACITY: usize = 4;

/// Plans ordered by t0 (the first has t0 = 0); `P` is a boxed trajectory
/// or a shared-memory sample that holds one. No allocation after
/// construction.
#[derive(Debug)]
pub struct Schedule<P> {
    plans: Vec<P>,
}

/// Why a plan was not taken into a [`Schedule`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ScheduleError {
    /// [`SCHEDULE_CAPACITY`] plans are already waiting.
    #[error("{SCHEDULE_CAPACITY} plans already held")]
    Full,
}

impl<P: AsRef<Trajectory>> Schedule<P> {
    /// A schedule with the first plan.
    pub fn new(first: P) -> Self {
        let mut plans = Vec::with_capacity(SCHEDULE_CAPACITY);
        plans.push(first);
        Self { plans }
    }

    /// Take a replan: it replaces any plan starting at or after its t0 (it
    /// was planned from the plans before it). Plans superseded before `now`
    /// are dropped first to make room. A plan whose t0 has passed is in
    /// force at once (a stage that joined late, or received it late).
    pub fn offer(&mut self, plan: P, now: f64) -> Result<(), (P, ScheduleError)> {
        let t0 = plan.as_ref().t0;
        self.retire(now);
        let keep = self.plans.partition_point(|p| p.as_ref().t0 < t0);
        if keep == SCHEDULE_CAPACITY {
            return Err((plan, ScheduleError::Full));
        }
        self.plans.truncate(keep);
        self.plans.push(plan);
        Ok(())
    }

    /// Drop plans whose successor is already in force at `now`.
    pub fn retire(&mut self, now: f64) {
        let in_force = self.index_at(now);
        if in_force > 0 {
            self.plans.drain(..in_force);
        }
    }

    fn index_at(&self, t: f64) -> usize {
        // plans[0] holds for t before its own t0 too (a late joiner's first sample).
        self.plans
            .partition_point(|p| p.as_ref().t0 <= t)
            .saturating_sub(1)
    }

    /// The plan in force at t.
    #[inline]
    pub fn plan_at(&self, t: f64) -> &Trajectory {
        self.plans[self.index_at(t)].as_ref()
    }

    /// The last plan: where the run is going.
    pub fn last(&self) -> &Trajectory {
        self.plans[self.plans.len() - 1].as_ref()
    }

    /// The plans held, by t0.
    pub fn plans(&self) -> impl Iterator<Item = &Trajectory> {
        self.plans.iter().map(|p| p.as_ref())
    }

    /// Plans held.
    pub fn len(&self) -> usize {
        self.plans.len()
    }

    /// Never empty (there is always a plan in force).
    pub fn is_empty(&self) -> bool {
        false
    }
}

impl<P: AsRef<Trajectory>> Reference for Schedule<P> {
    #[inline]
    fn at(&self, t: f64) -> RefPoint {
        self.plan_at(t).at(t)
    }

    /// End of the last plan on the run's clock.
    fn duration(&self) -> f64 {
        self.last().duration()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::FlatModel;

    fn plan(t0: f64, goal: f64) -> Box<Trajectory> {
        let m = FlatModel {
            omega1: 20.0,
            zeta1: 0.0,
            beta: 1.0,
            eta_gain: 1.0,
            line: None,
        };
        let mut t =
            Trajectory::segments(&m, [0.0; 2], [goal, 0.0], &[0.0, 1.0], &[[[0.0; 5]; 2]]).unwrap();
        t.t0 = t0;
        t
    }

    #[test]
    fn each_plan_is_in_force_from_its_t0_and_a_replan_replaces_later_ones() {
        let mut s = Schedule::new(plan(0.0, 1.0));
        s.offer(plan(3.0, 2.0), 0.0).unwrap();
        s.offer(plan(6.0, 3.0), 0.0).unwrap();
        let goal_at = |s: &Schedule<Box<Trajectory>>, t: f64| s.plan_at(t).goal[0];
        assert_eq!(
            [0.0, 2.999, 3.0, 5.9, 6.0, 99.0].map(|t| goal_at(&s, t)),
            [1.0, 1.0, 2.0, 2.0, 3.0, 3.0]
        );
        assert_eq!(s.duration(), 7.0);
        // Planned from the 3 s plan at 4 s: the 6 s plan is dropped.
        s.offer(plan(4.0, 4.0), 3.5).unwrap();
        assert_eq!(s.len(), 2, "the first plan retired at 3.5 s");
        assert_eq!([3.9, 4.0, 6.5].map(|t| goal_at(&s, t)), [2.0, 4.0, 4.0]);
        assert_eq!(s.last().goal[0], 4.0);
    }

    #[test]
    fn the_first_cycle_on_a_plan_is_the_first_at_or_after_its_t0() {
        let dt = 1e-3;
        for (t0, k) in [(0.0, 0), (3.0, 3000), (3.0445, 3045), (2.9999, 3000)] {
            let got = first_cycle_at(t0, dt);
            assert_eq!(got, k, "t0 {t0}");
            assert!(got as f64 * dt >= t0 && (got == 0 || (got - 1) as f64 * dt < t0));
        }
    }

    #[test]
    fn a_full_schedule_refuses_without_losing_a_plan() {
        let mut s = Schedule::new(plan(0.0, 0.0));
        for k in 1..SCHEDULE_CAPACITY {
            s.offer(plan(k as f64, k as f64), 0.0).unwrap();
        }
        let (p, e) = s.offer(plan(10.0, 10.0), 0.0).unwrap_err();
        assert_eq!((e, p.t0), (ScheduleError::Full, 10.0));
        assert_eq!(s.len(), SCHEDULE_CAPACITY);
        // Once the first has retired there is room.
        s.offer(plan(10.0, 10.0), 1.5).unwrap();
        assert_eq!(s.last().goal[0], 10.0);
    }
}
