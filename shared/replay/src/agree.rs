//! How far a replay agrees with its recording, what the replayed law
//! commanded, and the replayed chain written as a log.

use std::collections::BTreeMap;

use serde::Serialize;
use slosh_record::{write_log as write_records, End, Header, Record, Sample};
use slosh_wire::actuation_flags::{MODIFIED, VETO};
use slosh_wire::{Actuation, Command, Estimate};

use crate::chain::Replayed;
use crate::log::Log;
use crate::ReplayError;

/// How far replayed samples agree with the recorded ones.
#[derive(Debug, Default, Serialize)]
pub struct Agreement {
    /// Pairs compared (same topic, controller and cycle).
    pub compared: u64,
    /// Pairs equal bit for bit.
    pub equal: u64,
    /// First cycle that differs.
    pub first_difference: Option<u64>,
    /// Largest difference of any value (m, m/s, m/s²).
    pub max_abs_diff: f64,
    /// Recorded samples with nothing replayed for them.
    pub not_replayed: u64,
}

impl Agreement {
    pub(crate) fn add(&mut self, k: u64, a: &[f64], b: &[f64]) {
        self.compared += 1;
        let same = a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        if same {
            self.equal += 1;
        } else if self.first_difference.is_none() {
            self.first_difference = Some(k);
        }
        for (x, y) in a.iter().zip(b) {
            let d = (x - y).abs();
            if d > self.max_abs_diff {
                self.max_abs_diff = d;
            }
        }
    }

    /// Every recorded sample replayed, and each equal bit for bit.
    pub fn exact(&self) -> bool {
        self.compared > 0 && self.equal == self.compared && self.not_replayed == 0
    }
}

fn values_e(e: &Estimate) -> Vec<f64> {
    [e.q1, e.q2, e.q3].concat()
}

fn values_c(c: &Command) -> Vec<f64> {
    [c.u, c.u_law].concat()
}

fn values_a(a: &Actuation) -> Vec<f64> {
    // Flags and the controller in charge compared as numbers too.
    let mut v = [a.u, a.u_nominal].concat();
    v.extend([a.h, a.flags as f64, a.active_controller as f64]);
    v
}

/// The agreement per topic.
pub struct Compared {
    /// The estimates.
    pub estimates: Agreement,
    /// The commands.
    pub commands: Agreement,
    /// The actuations.
    pub actuations: Agreement,
}

/// The last cycle a cut log holds whole: its estimate, commands and
/// actuation all recorded (the recorder drains topic by topic, so a cut
/// keeps an actuation whose command is lost). None for a complete log.
pub fn whole_through(log: &Log) -> Option<u64> {
    if log.end == End::Complete {
        return None;
    }
    let last_e = log.estimates.keys().next_back().copied();
    let last_c = log.commands.iter().map(|c| c.seq).max();
    let last_a = log.actuations.keys().next_back().copied();
    Some(last_e.min(last_c).min(last_a).unwrap_or(0))
}

/// The replayed samples against the recorded ones, through cycle `through`.
pub fn compare(log: &Log, r: &Replayed, through: Option<u64>) -> Compared {
    let held = |k: u64| through.is_none_or(|t| k <= t);
    let mut estimates = Agreement::default();
    for (k, rec) in log.estimates.iter().filter(|(k, _)| held(**k)) {
        match r.estimates.get(k) {
            Some(e) => estimates.add(*k, &values_e(rec), &values_e(e)),
            None => estimates.not_replayed += 1,
        }
    }
    let mut commands = Agreement::default();
    let mut replayed: BTreeMap<(u32, u64), &Command> = BTreeMap::new();
    for c in &r.commands {
        replayed.entry((c.controller_id, c.seq)).or_insert(c);
    }
    for rec in log.commands.iter().filter(|c| held(c.seq)) {
        match replayed.get(&(rec.controller_id, rec.seq)) {
            Some(c) => commands.add(rec.seq, &values_c(rec), &values_c(c)),
            None => commands.not_replayed += 1,
        }
    }
    let mut actuations = Agreement::default();
    for (k, rec) in log.actuations.iter().filter(|(k, _)| held(**k)) {
        match r.actuations.get(k) {
            Some(a) => actuations.add(*k, &values_a(rec), &values_a(a)),
            None => actuations.not_replayed += 1,
        }
    }
    Compared {
        estimates,
        commands,
        actuations,
    }
}

/// What the replayed law commanded, against what was recorded.
#[derive(Debug, Default, Serialize)]
pub struct Commanded {
    /// Largest |u| per axis the replayed controller in charge sent (m/s²).
    pub peak_abs_u: [f64; 2],
    /// |u_replayed − u_recorded| of the controller in charge, per cycle (m/s²).
    pub diff_max: f64,
    /// Its root mean square (m/s²).
    pub diff_rms: f64,
    /// Replayed actuations the CBF modified, vetoed, or took from the fallback.
    pub cbf_modified: u64,
    /// Replayed actuations with a veto.
    pub vetoed: u64,
    /// Replayed actuations from the fallback law.
    pub fallback: u64,
}

/// What the replay commanded against the recording, through `through`.
pub fn commanded(log: &Log, r: &Replayed, through: Option<u64>) -> Commanded {
    let held = |k: u64| through.is_none_or(|t| k <= t);
    let mut out = Commanded::default();
    let in_charge: BTreeMap<u64, u32> = log
        .actuations
        .iter()
        .map(|(k, a)| (*k, a.active_controller))
        .collect();
    let recorded: BTreeMap<(u32, u64), &Command> = log
        .commands
        .iter()
        .map(|c| ((c.controller_id, c.seq), c))
        .collect();
    let (mut sum, mut n) = (0.0, 0u64);
    for c in r.commands.iter().filter(|c| held(c.seq)) {
        if in_charge
            .get(&c.seq)
            .is_some_and(|&id| id != c.controller_id && id != 0)
        {
            continue;
        }
        out.peak_abs_u[0] = out.peak_abs_u[0].max(c.u[0].abs());
        out.peak_abs_u[1] = out.peak_abs_u[1].max(c.u[1].abs());
        if let Some(rec) = recorded.get(&(c.controller_id, c.seq)) {
            let d = (c.u[0] - rec.u[0]).hypot(c.u[1] - rec.u[1]);
            out.diff_max = out.diff_max.max(d);
            sum += d * d;
            n += 1;
        }
    }
    out.diff_rms = if n > 0 { (sum / n as f64).sqrt() } else { 0.0 };
    for (_, a) in r.actuations.iter().filter(|(k, _)| held(**k)) {
        out.cbf_modified += (a.flags & MODIFIED != 0) as u64;
        out.vetoed += (a.flags & VETO != 0) as u64;
        out.fallback += (a.active_controller == 0) as u64;
    }
    out
}

/// The replayed chain as a log: per cycle the recorded Measurement, then
/// the replayed Estimate, Commands and Actuation, stamped with plan time.
pub fn write_log(
    path: &std::path::Path,
    log: &Log,
    header: Header,
    r: &Replayed,
) -> Result<(), ReplayError> {
    let mut commands: BTreeMap<u64, Vec<&Command>> = BTreeMap::new();
    for c in &r.commands {
        commands.entry(c.seq).or_default().push(c);
    }
    write_records(path, &header, |w| {
        for p in &log.plans {
            w.push(&Record::at_plan_time(p.t0, Sample::Plan(p.clone())))?;
        }
        for (k, m) in &log.measurements {
            w.push(&Record::at_plan_time(m.t, Sample::Measurement(*m)))?;
            if let Some(e) = r.estimates.get(k) {
                w.push(&Record::at_plan_time(m.t, Sample::Estimate(*e)))?;
            }
            for c in commands.get(k).into_iter().flatten() {
                w.push(&Record::at_plan_time(m.t, Sample::Command(**c)))?;
            }
            if let Some(a) = r.actuations.get(k) {
                w.push(&Record::at_plan_time(m.t, Sample::Actuation(*a)))?;
            }
        }
        Ok(())
    })
    .map(|_| ())
    .map_err(|e| ReplayError::Failed(e.to_string()))
}
