//! Multi-phase tasks (a scenario's `[[moves]]`): each phase is planned as
//! its own move with the scenario's planner, from the previous goal to its
//! goal, and starts when the one before has arrived and dwelt. The phases'
//! trajectories carry their start time (`t0`) on the run's clock, so a
//! [`Schedule`] of them is the whole reference: each plan holds its goal at
//! rest after its arrival, and the next takes over at its t0 from rest at
//! that same point, so the loop follows it as it follows any replanned run.

use slosh_reference::{Schedule, SCHEDULE_CAPACITY};
use slosh_scenario::{Scenario, MAX_MOVES};

use crate::timeopt::ToOptions;
use crate::{Plan, PlanError, Trajectory};

// Every phase of the longest task is held in one schedule.
const _: () = assert!(MAX_MOVES <= SCHEDULE_CAPACITY);

/// One phase of a run: its plan (with `t0` set) and when it is judged.
#[derive(Debug, Clone)]
pub struct Phase {
    /// Where the phase starts, at rest (m).
    pub from: [f64; 2],
    /// Where it ends, at rest (m).
    pub goal: [f64; 2],
    /// Start of the move on the run's clock (s).
    pub t0: f64,
    /// Rest at the goal after the arrival (s).
    pub dwell_s: f64,
    /// When the phase is judged (s): the end of its dwell, where the next
    /// phase starts; for the last, its arrival plus `loop.settle_s` (the
    /// run's end).
    pub t_eval: f64,
    /// The phase's own plan (its feasibility and peaks are the phase's).
    pub plan: Plan,
}

impl Phase {
    /// Arrival on the run's clock: t0 + the plan's t_f (s).
    pub fn t_end(&self) -> f64 {
        self.t0 + self.plan.t_f
    }
}

/// Plan every phase of `s` (one phase, the scenario's move, without moves).
pub fn plan_phases(s: &Scenario) -> Result<Vec<Phase>, PlanError> {
    plan_phases_with(s, &ToOptions::default())
}

/// [`plan_phases`] with explicit time-optimal solver options.
pub fn plan_phases_with(s: &Scenario, opts: &ToOptions) -> Result<Vec<Phase>, PlanError> {
    let mut t0 = 0.0;
    let mut out: Vec<Phase> = Vec::new();
    for (p, dwell_s) in s.phases() {
        let mut plan = crate::plan_scenario_with(&p, opts)?;
        plan.trajectory.t0 = t0;
        let t_end = t0 + plan.t_f;
        out.push(Phase {
            from: [p.start.x, p.start.y],
            goal: [p.goal.x, p.goal.y],
            t0,
            dwell_s,
            t_eval: t_end + dwell_s,
            plan,
        });
        t0 = t_end + dwell_s;
    }
    if let Some(last) = out.last_mut() {
        last.t_eval = last.t_end() + s.loop_.settle_s;
    }
    Ok(out)
}

/// The reference of the whole run: every phase's trajectory, by t0.
pub fn schedule(phases: &[Phase]) -> Result<Schedule<Box<Trajectory>>, PlanError> {
    let (first, rest) = phases.split_first().ok_or_else(|| PlanError::Invalid {
        field: "moves",
        reason: "no phase to follow".into(),
    })?;
    let mut sch = Schedule::new(first.plan.trajectory.clone());
    for p in rest {
        sch.offer(p.plan.trajectory.clone(), 0.0)
            .map_err(|(_, e)| PlanError::Invalid {
                field: "moves",
                reason: e.to_string(),
            })?;
    }
    Ok(sch)
}
