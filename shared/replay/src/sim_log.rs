//! `slosh sim --record FILE`: the in-process loop written in the flight
//! recorder's format, one Measurement, Estimate, Command and Actuation per
//! cycle as the stack's processes would have published them, stamped with
//! the cycle's plan time (ns) instead of a clock.

use std::path::Path;

use slosh_control::plant::actuator;
use slosh_control::sim::SimResult;
use slosh_control::Law;
use slosh_record::{write_log, Header, PlanRecord, Record, Sample, Writer, FORMAT_VERSION};
use slosh_reference::{first_cycle_at, Schedule, Trajectory};
use slosh_wire::{
    actuation_flags, Actuation, Basis, Chain, Command, Estimate, Measurement, NO_ACTUATION,
};

use crate::ReplayError;

/// What the log's header says about the run.
pub struct SimRun<'a> {
    /// Scenario path as given.
    pub scenario_path: &'a Path,
    /// Its effective text (after `--set`).
    pub scenario_text: &'a str,
    /// Run name (the scenario's).
    pub name: &'a str,
    /// Law.
    pub law: Law,
    /// CBF form ("none" without).
    pub cbf: &'a str,
    /// Actuator bound the plant clips to (m/s²).
    pub u_hard: f64,
    /// Loop rate (Hz).
    pub rate_hz: f64,
    /// The build's git revision.
    pub git_rev: &'a str,
}

/// Write `res` to `path` (nothing is left behind if that fails).
pub fn write(
    path: &Path,
    run: &SimRun,
    schedule: &Schedule<Box<Trajectory>>,
    res: &SimResult,
) -> Result<(), ReplayError> {
    let failed = |e: slosh_record::RecordError| ReplayError::Failed(e.to_string());
    let header = Header {
        format: FORMAT_VERSION,
        slosh_version: env!("CARGO_PKG_VERSION").into(),
        git_rev: run.git_rev.into(),
        layout_tag: slosh_wire::wire_tag(),
        run: run.name.into(),
        mode: "sim".into(),
        scenario_path: run.scenario_path.display().to_string(),
        scenario_text: run.scenario_text.to_string(),
        controller: run.law.name().into(),
        cbf: run.cbf.into(),
        created_unix_ms: slosh_node::clock::unix_ms(),
        // No clock: the records are stamped with their plan time.
        created_monotonic_ns: 0,
    };
    let dt = 1.0 / run.rate_hz;
    let push = |w: &mut Writer, t: f64, sample: Sample| w.push(&Record::at_plan_time(t, sample));
    write_log(path, &header, |w| {
        for (i, tr) in schedule.plans().enumerate() {
            let p = PlanRecord::from_trajectory(i as u64 + 1, 0, first_cycle_at(tr.t0, dt), 0, tr);
            push(w, tr.t0, Sample::Plan(p))?;
        }
        let mut u_applied = [0.0; 2];
        for (k, r) in res.rows.iter().enumerate() {
            let (k, t) = (k as u64, r.t);
            let q = [r.x[0], r.x[1], r.x[2], r.x[3]];
            let chain = Chain::default();
            push(
                w,
                t,
                Sample::Measurement(Measurement {
                    seq: k,
                    t,
                    q,
                    u_applied,
                    deadline_ns: 0,
                    chain,
                }),
            )?;
            push(
                w,
                t,
                Sample::Estimate(Estimate {
                    seq: k,
                    t,
                    q1: r.est.q1.into(),
                    q2: r.est.q2.into(),
                    q3: r.est.q3.into(),
                    chain,
                }),
            )?;
            let u_nom = [r.u_nom.x, r.u_nom.y];
            push(
                w,
                t,
                Sample::Command(Command {
                    seq: k,
                    t,
                    controller_id: 1,
                    law: run.law.code(),
                    u: u_nom,
                    u_law: u_nom,
                    applied_seq: NO_ACTUATION,
                    chain,
                }),
            )?;
            push(
                w,
                t,
                Sample::Actuation(Actuation {
                    seq: k,
                    t,
                    u: [r.u.x, r.u.y],
                    u_nominal: u_nom,
                    h: r.h,
                    flags: if r.modified {
                        actuation_flags::MODIFIED
                    } else {
                        0
                    },
                    active_controller: 1,
                    chain,
                    // The in-process loop feeds every cycle its estimate
                    // and its one command.
                    basis: Basis::single(k, 1, k),
                }),
            )?;
            let a = actuator(r.u, run.u_hard);
            u_applied = [a.x, a.y];
        }
        Ok(())
    })
    .map(|_| ())
    .map_err(failed)
}
