//! The chain replayed offline on a log's measurements: the observer, the
//! controllers and the safety filter, built by `slosh_control::stages` as
//! the processes build them and fed what each process was fed.
//!
//! * The observer steps on every measurement the recorded observer
//!   answered (an estimate with that seq is in the log).
//! * As recorded, each controller id steps on the estimates it answered (a
//!   controller that fell behind skipped some), a shadow with the
//!   Actuation it read as u_{k−1} (`Command::applied_seq`). With another law, one
//!   controller steps on every estimate.
//! * The gate decides every recorded cycle at the instant the recorded
//!   filter did (`a_recv`) on what it decided on (the Actuation's `basis`):
//!   the commands it had collected, the newest estimate it had been fed,
//!   the shadow whose warm-up was under way. Arrival is a fact of the run,
//!   not of the stamps: a process preempted between stamping and sending
//!   delivers an older stamp after the decision.
//!
//! The measurements stay the recorded ones: with another law this shows
//! what it would have commanded on the same data, not where the container
//! would have gone.

use std::collections::BTreeMap;

use slosh_control::chain::{ControllerIn, ObserverIn, SafetyIn, Stage};
use slosh_control::gate::CommandIn;
use slosh_control::stage::{Applied, ControllerStage, Phase};
use slosh_control::stages::{make_gate, make_observer, make_stage};
use slosh_control::{CbfForm, Law};
use slosh_model::{Input, Reference, Q4};
use slosh_node::convert::{actuation_of, command_in, estimate_of};
use slosh_reference::{Schedule, Trajectory};
use slosh_wire::{Actuation, Command, Estimate, BASIS_COMMANDS, NO_ACTUATION, NO_ESTIMATE};

use crate::log::Log;
use crate::ReplayError;

/// What the replay produced.
pub struct Replayed {
    /// The replayed estimates, by cycle.
    pub estimates: BTreeMap<u64, Estimate>,
    /// In the order the recorded ones came.
    pub commands: Vec<Command>,
    /// The replayed actuations, by cycle.
    pub actuations: BTreeMap<u64, Actuation>,
    /// Measurements the recorded observer did not answer (not stepped).
    pub observer_skipped: u64,
}

fn input(e: impl std::fmt::Display) -> ReplayError {
    ReplayError::Input(format!("replay: {e}"))
}

/// Replay `log`: its own laws (`law` None) or `law` for the controller in
/// charge, and the safety filter with `cbf`.
pub fn replay(
    log: &Log,
    schedule: &Schedule<Box<Trajectory>>,
    law: Option<Law>,
    cbf: Option<CbfForm>,
) -> Result<Replayed, ReplayError> {
    let (estimates, observer_skipped) = observer(log)?;
    let commands = match law {
        None => controllers_as_recorded(log, schedule, &estimates)?,
        Some(law) => controller_alone(log, schedule, &estimates, law)?,
    };
    let actuations = gate(log, schedule, &estimates, &commands, cbf, law.is_none())?;
    Ok(Replayed {
        estimates,
        commands,
        actuations,
        observer_skipped,
    })
}

fn dt(log: &Log) -> f64 {
    1.0 / log.scenario.loop_.rate_hz
}

/// The id the safety filter applied first.
fn first_active(log: &Log) -> u32 {
    log.actuations
        .values()
        .map(|a| a.active_controller)
        .find(|&id| id != 0)
        .unwrap_or(1)
}

fn observer(log: &Log) -> Result<(BTreeMap<u64, Estimate>, u64), ReplayError> {
    let mut observer = make_observer(&log.scenario).map_err(input)?;
    let follow = !log.estimates.is_empty();
    let (mut out, mut skipped) = (BTreeMap::new(), 0);
    for (&k, m) in &log.measurements {
        let recorded = log.estimates.get(&k);
        if follow && recorded.is_none() {
            skipped += 1;
            continue;
        }
        let q = Q4::new(m.q[0], m.q[1], m.q[2], m.q[3]);
        let u_applied = Input::new(m.u_applied[0], m.u_applied[1]);
        let e = observer.step(k, ObserverIn { q, u_applied });
        out.insert(
            k,
            Estimate {
                seq: k,
                t: m.t,
                q1: e.q1.into(),
                q2: e.q2.into(),
                q3: e.q3.into(),
                chain: recorded.map_or(m.chain, |r| r.chain),
            },
        );
    }
    Ok((out, skipped))
}

fn command(c: &Command, t: f64, u: Input, u_law: Input) -> Command {
    Command {
        t,
        u: [u.x, u.y],
        u_law: [u_law.x, u_law.y],
        ..*c
    }
}

fn controllers_as_recorded(
    log: &Log,
    schedule: &Schedule<Box<Trajectory>>,
    est: &BTreeMap<u64, Estimate>,
) -> Result<Vec<Command>, ReplayError> {
    let dt = dt(log);
    let active = first_active(log);
    let mut stages: Vec<(u32, ControllerStage, Option<Applied>)> = Vec::new();
    let mut out = Vec::with_capacity(log.commands.len());
    for c in &log.commands {
        let i = match stages.iter().position(|s| s.0 == c.controller_id) {
            Some(i) => i,
            None => {
                let law = Law::from_code(c.law)
                    .ok_or_else(|| input(format!("command {}: unknown law {}", c.seq, c.law)))?;
                let phase = if c.controller_id == active {
                    Phase::Active
                } else {
                    Phase::Shadow
                };
                let stage =
                    make_stage(&log.scenario, law, c.controller_id, phase).map_err(input)?;
                stages.push((c.controller_id, stage, None));
                stages.len() - 1
            }
        };
        let Some(e) = est.get(&c.seq) else { continue };
        let (_, stage, last_act) = &mut stages[i];
        if stage.phase() == Phase::Shadow {
            // The Actuation it read (realtime: a filter that did not wait
            // for this shadow may already have decided cycle k).
            let newest = match c.applied_seq {
                NO_ACTUATION => None,
                seq => log.actuations.get(&seq),
            };
            if let Some(a) = newest {
                *last_act = Some(Applied {
                    u: Input::new(a.u[0], a.u[1]),
                    active: a.active_controller,
                });
            }
        }
        let t = c.seq as f64 * dt;
        let r = schedule.at(t);
        let input = ControllerIn {
            est: &estimate_of(e),
            r: &r,
            applied: *last_act,
        };
        if let Some(o) = stage.step(c.seq, input) {
            out.push(command(c, t, o.u, o.u_law));
        }
    }
    Ok(out)
}

fn controller_alone(
    log: &Log,
    schedule: &Schedule<Box<Trajectory>>,
    est: &BTreeMap<u64, Estimate>,
    law: Law,
) -> Result<Vec<Command>, ReplayError> {
    let dt = dt(log);
    let id = first_active(log);
    let mut stage = make_stage(&log.scenario, law, id, Phase::Active).map_err(input)?;
    // Stamped as the recorded controller in charge was (the gate's age check).
    let stamps: BTreeMap<u64, &Command> = log
        .commands
        .iter()
        .filter(|c| c.controller_id == id)
        .map(|c| (c.seq, c))
        .collect();
    let mut out = Vec::with_capacity(est.len());
    for (&k, e) in est {
        let t = k as f64 * dt;
        let r = schedule.at(t);
        let input = ControllerIn {
            est: &estimate_of(e),
            r: &r,
            applied: None,
        };
        let Some(o) = stage.step(k, input) else {
            continue;
        };
        let base = stamps.get(&k).map_or(
            Command {
                seq: k,
                t,
                controller_id: id,
                law: law.code(),
                u: [0.0; 2],
                u_law: [0.0; 2],
                applied_seq: NO_ACTUATION,
                chain: e.chain,
            },
            |c| **c,
        );
        out.push(Command {
            law: law.code(),
            applied_seq: NO_ACTUATION,
            ..command(&base, t, o.u, o.u_law)
        });
    }
    Ok(out)
}

fn gate(
    log: &Log,
    schedule: &Schedule<Box<Trajectory>>,
    est: &BTreeMap<u64, Estimate>,
    commands: &[Command],
    cbf: Option<CbfForm>,
    swaps: bool,
) -> Result<BTreeMap<u64, Actuation>, ReplayError> {
    let dt = dt(log);
    let mut gate = make_gate(&log.scenario, cbf, log.realtime).map_err(input)?;
    let by_key: BTreeMap<(u32, u64), &Command> = commands
        .iter()
        .map(|c| ((c.controller_id, c.seq), c))
        .collect();
    let active = first_active(log);
    let mut fed: Option<u64> = None;
    let mut out = BTreeMap::new();
    let mut cmds: Vec<CommandIn> = Vec::with_capacity(BASIS_COMMANDS);
    for (&k, rec) in &log.actuations {
        let now = rec.chain.a_recv;
        let b = &rec.basis;
        if swaps {
            // The swap under way is an input (a request read, a scheduled
            // warm-up begun, a shadow's death): as the filter had it.
            match (b.shadow, gate.shadow()) {
                (0, Some(_)) => {
                    gate.abort_swap(k);
                }
                (id, s) if id != 0 && s != Some(id) => gate.request_swap(id, k),
                _ => {}
            }
        }
        let mut estimate = None;
        if b.estimate != NO_ESTIMATE && fed.is_none_or(|f| b.estimate > f) {
            estimate = est.get(&b.estimate).map(|e| (b.estimate, estimate_of(e)));
            fed = Some(b.estimate);
        }
        // The commands the filter had collected; with another law, the one
        // controller's wherever the recorded controller in charge's was.
        cmds.clear();
        for (id, seq) in b.commands() {
            let key = if swaps {
                Some((id, seq))
            } else {
                (id != b.shadow).then_some((active, seq))
            };
            if let Some(c) = key.and_then(|key| by_key.get(&key)) {
                let c = command_in(c);
                if swaps || !cmds.iter().any(|d| d.seq == c.seq) {
                    cmds.push(c);
                }
            }
        }
        let d = gate.step(
            k,
            SafetyIn {
                estimate,
                r: schedule.at(k as f64 * dt),
                now_ns: now,
                cmds: &cmds,
            },
        );
        out.insert(k, actuation_of(k, dt, &d, &cmds, fed, rec.chain));
    }
    Ok(out)
}
