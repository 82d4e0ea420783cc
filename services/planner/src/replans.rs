//! The planner's replans: scheduled ones (`--retarget`, planned before the
//! loop starts, so lockstep equals `slosh sim`) and live requests from
//! `slosh retarget`, each planned from the plan in force at its switch time
//! and published only if it is ready well before that time. The later
//! phases of a scenario's moves are published the same way (before READY),
//! and a run of moves refuses live requests: a replan replaces every plan
//! after its switch, so it would drop the moves still to come.

use slosh_model::Reference;
use slosh_node::report::ReplanRecord;
use slosh_node::ProcError;
use slosh_plan::replan::{plan_retargets, replan_judged, retargeted_scenario, Retarget};
use slosh_plan::Trajectory;
use slosh_reference::{first_cycle_at, Schedule};
use slosh_scenario::Scenario;
use slosh_wire::{replan_kind, Pub, ReplanMsg, TrajectorySample};

/// A plan must be published this long (loop time) before its switch: every
/// stage reads new plans once per cycle, so all have it by then.
const PUBLISH_GUARD_S: f64 = 0.02;

/// The plans published so far and the scenario in force (obstacles added
/// by earlier replans stay).
pub struct Replans {
    scenario: Scenario,
    /// The scenario before the replans still pending: what a cancel restores.
    settled: Scenario,
    schedule: Schedule<Box<Trajectory>>,
    dt: f64,
    seq: u64,
    /// One record per request, in order.
    pub records: Vec<ReplanRecord>,
}

impl Replans {
    /// After the first plan (published with seq 1).
    pub fn new(scenario: &Scenario, first: Box<Trajectory>) -> Self {
        Self {
            scenario: scenario.clone(),
            settled: scenario.clone(),
            schedule: Schedule::new(first),
            dt: 1.0 / scenario.loop_.rate_hz,
            seq: 1,
            records: Vec::new(),
        }
    }

    fn publish(
        &mut self,
        out: &Pub<TrajectorySample>,
        tr: Box<Trajectory>,
        request: u64,
    ) -> Result<u64, ProcError> {
        self.seq += 1;
        let k = first_cycle_at(tr.t0, self.dt);
        out.send_trajectory(self.seq, k, request, &tr)
            .map_err(|e| ProcError::Failed(format!("trajectory: {e}")))?;
        let t0 = tr.t0;
        self.schedule
            .offer(tr, t0)
            .map_err(|(_, e)| ProcError::Failed(format!("replan: {e}")))?;
        Ok(k)
    }

    /// Publish the next phase of the scenario's moves (before READY), to
    /// take over at its t0.
    pub fn phase(
        &mut self,
        tr: Box<Trajectory>,
        out: &Pub<TrajectorySample>,
    ) -> Result<(), ProcError> {
        self.publish(out, tr, 0)?;
        Ok(())
    }

    /// Plan and publish the scheduled retargets (before READY).
    pub fn scheduled(
        &mut self,
        retargets: &[Retarget],
        out: &Pub<TrajectorySample>,
    ) -> Result<(), ProcError> {
        let (plans, outcomes) =
            plan_retargets(&self.scenario, self.schedule.last(), self.dt, retargets);
        let mut plans = plans.into_iter();
        let mut order: Vec<&Retarget> = retargets.iter().collect();
        order.sort_by(|a, b| a.at.total_cmp(&b.at));
        for (o, r) in outcomes.into_iter().zip(order) {
            let mut switch_cycle = None;
            if o.accepted {
                let p = plans.next().expect("one plan per accepted request");
                self.scenario = retargeted_scenario(&self.scenario, p.trajectory.start, r);
                switch_cycle = Some(self.publish(out, p.trajectory, 0)?);
            }
            self.records.push(ReplanRecord {
                request: 0,
                cancel: false,
                goal: o.goal,
                obstacles_added: o.obstacles_added,
                requested_at: o.requested_at,
                t_s: o.t_s,
                switch_cycle,
                t_end: o.t_end,
                accepted: o.accepted,
                reason: o.reason,
                solve_ms: o.solve_ms,
                socp_solves: o.socp_solves,
                latency_ms: None,
            });
        }
        Ok(())
    }

    /// Whether request `id` has been answered already.
    pub fn answered(&self, id: u64) -> bool {
        self.records.iter().any(|r| r.request == id)
    }

    /// Answer a live request; `loop_t` reads the loop's time now (s).
    pub fn request(
        &mut self,
        req: &ReplanMsg,
        loop_t: &mut dyn FnMut() -> f64,
        out: &Pub<TrajectorySample>,
    ) -> Result<ReplanMsg, ProcError> {
        let now = loop_t();
        let lead = if req.lead_s > 0.0 {
            req.lead_s
        } else {
            self.scenario.planner.replan_lead_s
        };
        let mut answer = ReplanMsg {
            request: req.request,
            kind: replan_kind::REFUSED,
            goal: req.goal,
            n_obstacles: req.n_obstacles,
            obstacles: req.obstacles,
            lead_s: lead,
            ..Default::default()
        };
        let retarget = req.obstacles().map(|obstacles| Retarget {
            goal: req.goal,
            obstacles,
            at: now + lead,
        });
        let mut record = ReplanRecord {
            request: req.request,
            cancel: false,
            goal: req.goal,
            obstacles_added: req.n_obstacles as usize,
            requested_at: now + lead,
            t_s: None,
            switch_cycle: None,
            t_end: None,
            accepted: false,
            reason: String::new(),
            solve_ms: 0.0,
            socp_solves: 0,
            latency_ms: None,
        };
        let moves = self.scenario.moves.len();
        let verdict: Result<(f64, f64, u64), String> = match retarget {
            _ if moves > 0 => Err(format!(
                "the run follows the scenario's {moves} moves: a replan would drop the moves after it \
                 (not supported yet)"
            )),
            Err(e) => Err(format!("bad request: {e}")),
            Ok(_) if !req.goal.iter().all(|v| v.is_finite()) => {
                Err("bad request: goal not finite".into())
            }
            Ok(r) => {
                let current = self.schedule.plan_at(r.at);
                let (plan, o) = replan_judged(
                    &self.scenario,
                    current,
                    self.dt,
                    &r,
                    self.scenario.planner.allow_infeasible,
                );
                record.solve_ms = o.solve_ms;
                record.socp_solves = o.socp_solves;
                answer.solve_ms = o.solve_ms;
                match plan {
                    None => Err(o.reason),
                    Some(p) => {
                        let t_s = p.trajectory.t0;
                        let late_by = loop_t() + PUBLISH_GUARD_S - t_s;
                        if late_by >= 0.0 {
                            Err(format!(
                                "late: planned in {:.0} ms, past the switch at {t_s:.3} s \
                                 (raise planner.replan_lead_s or --lead)",
                                o.solve_ms
                            ))
                        } else {
                            if self.schedule.last().t0 <= now {
                                self.settled = self.scenario.clone();
                            }
                            self.scenario =
                                retargeted_scenario(&self.scenario, p.trajectory.start, &r);
                            let t_end = p.trajectory.duration();
                            let k = self.publish(out, p.trajectory, req.request)?;
                            Ok((t_s, t_end, k))
                        }
                    }
                }
            }
        };
        Ok(self.settle(req, answer, record, verdict))
    }

    /// Fill the answer and the record from the verdict (switch time, end,
    /// first cycle of the plan published, or why not) and keep the record.
    fn settle(
        &mut self,
        req: &ReplanMsg,
        mut answer: ReplanMsg,
        mut record: ReplanRecord,
        verdict: Result<(f64, f64, u64), String>,
    ) -> ReplanMsg {
        match verdict {
            Ok((t_s, t_end, k)) => {
                answer.kind = replan_kind::ACCEPTED;
                (answer.t_s, answer.t_end, answer.switch_cycle) = (t_s, t_end, k);
                record.accepted = true;
                (record.t_s, record.t_end) = (Some(t_s), Some(t_end));
                // A cancel switches nothing of its own.
                record.switch_cycle = (!record.cancel).then_some(k);
                record.latency_ms = since_sent(req);
            }
            Err(reason) => {
                answer.set_reason(&reason);
                record.reason = reason;
            }
        }
        self.records.push(record);
        answer
    }

    /// Answer a cancel: drop the replans whose switch is still ahead by
    /// publishing the plan in force again (a plan replaces every later one,
    /// see `Schedule::offer`; the stages do not count it as a replan). It
    /// must reach every stage before the first dropped switch, as a replan
    /// must.
    pub fn cancel(
        &mut self,
        req: &ReplanMsg,
        loop_t: &mut dyn FnMut() -> f64,
        out: &Pub<TrajectorySample>,
    ) -> Result<ReplanMsg, ProcError> {
        let now = loop_t();
        let in_force = self.schedule.plan_at(now);
        let dropped = self.schedule.plans().find(|p| p.t0 > now).map(|p| p.t0);
        let answer = ReplanMsg {
            request: req.request,
            kind: replan_kind::REFUSED,
            goal: in_force.goal,
            ..Default::default()
        };
        let record = ReplanRecord {
            request: req.request,
            goal: in_force.goal,
            cancel: true,
            ..Default::default()
        };
        let verdict = match dropped {
            None => Err("no replan is pending".to_string()),
            Some(t_s) if loop_t() + PUBLISH_GUARD_S >= t_s => Err(format!(
                "late: the pending replan switches at {t_s:.3} s, too soon to reach every stage"
            )),
            Some(t_s) => {
                let again = Box::new(*in_force);
                let t_end = again.duration();
                let k = self.publish(out, again, req.request)?;
                self.scenario = self.settled.clone();
                Ok((t_s, t_end, k))
            }
        };
        Ok(self.settle(req, answer, record, verdict))
    }
}

/// From a request being sent to now (ms), if it carries its stamp.
fn since_sent(req: &ReplanMsg) -> Option<f64> {
    let (sent, now) = (req.stamp_ns, slosh_wire::stamp::now_ns());
    (sent > 0 && now >= sent).then(|| (now - sent) as f64 * 1e-6)
}
