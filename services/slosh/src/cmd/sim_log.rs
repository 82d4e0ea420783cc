//! `slosh sim --record FILE`: the in-process loop written in the flight
//! recorder's format, one Measurement, Estimate, Command and Actuation per
//! cycle as the stack's processes would have published them, stamped with
//! the cycle's plan time (ns) instead of a clock.

use std::path::Path;

use slosh_control::sim::{actuator, SimResult};
use slosh_control::Law;
use slosh_record::{Header, PlanRecord, Record, Sample, Writer, FORMAT_VERSION};
use slosh_reference::{first_cycle_at, Schedule, Trajectory};
use slosh_wire::{actuation_flags, Actuation, Chain, Command, Estimate, Measurement};

use crate::CliError;

/// What the log's header says about the run.
pub struct SimRun<'a> {
    /// Scenario path as given.
    pub scenario_path: &'a Path,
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
}

/// Write `res` to `path` (as `path.partial`, renamed when complete).
pub fn write(
    path: &Path,
    run: &SimRun,
    schedule: &Schedule<Box<Trajectory>>,
    res: &SimResult,
) -> Result<(), CliError> {
    let failed = |e: slosh_record::RecordError| CliError::Failed(e.to_string());
    let scenario_text = std::fs::read_to_string(run.scenario_path)
        .map_err(|e| CliError::Input(format!("{}: {e}", run.scenario_path.display())))?;
    let header = Header {
        format: FORMAT_VERSION,
        slosh_version: env!("CARGO_PKG_VERSION").into(),
        git_rev: env!("SLOSH_GIT_REV").into(),
        layout_tag: slosh_wire::wire_tag(),
        run: run.name.into(),
        mode: "sim".into(),
        scenario_path: run.scenario_path.display().to_string(),
        scenario_text,
        controller: run.law.name().into(),
        cbf: run.cbf.into(),
        created_unix_ms: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64),
    };
    let partial = std::path::PathBuf::from(format!("{}.partial", path.display()));
    let mut w = Writer::create(&partial, &header).map_err(failed)?;
    let dt = 1.0 / run.rate_hz;
    let ns = |t: f64| (t * 1e9).round().max(0.0) as u64;
    let push = |w: &mut Writer, t: f64, sample: Sample| {
        w.push(&Record {
            recv_ns: ns(t),
            sample,
        })
    };
    let result = (|| {
        for (i, tr) in schedule.plans().enumerate() {
            let p = PlanRecord::from_trajectory(i as u64 + 1, 0, first_cycle_at(tr.t0, dt), 0, tr);
            push(&mut w, tr.t0, Sample::Plan(p))?;
        }
        let mut u_applied = [0.0; 2];
        for (k, r) in res.rows.iter().enumerate() {
            let (k, t) = (k as u64, r.t);
            let q = [r.x[0], r.x[1], r.x[2], r.x[3]];
            let chain = Chain::default();
            push(
                &mut w,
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
                &mut w,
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
                &mut w,
                t,
                Sample::Command(Command {
                    seq: k,
                    t,
                    controller_id: 1,
                    law: run.law.code(),
                    u: u_nom,
                    u_law: u_nom,
                    chain,
                }),
            )?;
            push(
                &mut w,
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
                }),
            )?;
            let a = actuator(r.u, run.u_hard);
            u_applied = [a.x, a.y];
        }
        Ok(())
    })();
    result.map_err(failed)?;
    w.finish().map_err(failed)?;
    std::fs::rename(&partial, path)
        .map_err(|e| CliError::Failed(format!("{}: {e}", path.display())))
}
