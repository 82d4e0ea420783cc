//! `slosh replay LOG [--controller LAW] [--cbf FORM] [--out FILE] [--json]`:
//! a flight-recorder log's measurements fed to the observer, controllers
//! and safety filter offline. With the recorded settings it must reproduce
//! the recorded estimates, commands and actuations bit for bit (exit 3 if
//! not, naming the first cycle that differs); with another law or CBF form
//! it shows what they would have commanded on the same data.

mod chain;
mod log;

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Serialize;
use serde_json::json;
use slosh_control::cbf::{filter_name, parse_filter};
use slosh_control::Law;
use slosh_record::{write_log, End, Header, Record, Sample};
use slosh_wire::actuation_flags::{MODIFIED, VETO};
use slosh_wire::{Actuation, Command, Estimate};

use crate::cmd::verdict::{print_verdict, verdict, Violation};
use crate::CliError;
use chain::Replayed;
use log::Log;

/// Arguments of `slosh replay`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The log (`slosh run --record`, `slosh sim --record`).
    pub log: PathBuf,
    /// Replay with this law for the controller in charge (default: the
    /// recorded laws, every controller of the run).
    #[arg(long, value_parser = crate::cmd::values::law())]
    pub controller: Option<Law>,
    /// Replay the safety filter with this CBF form: closed-form, qp or none
    /// (default: the recorded one).
    #[arg(long, value_name = "FORM")]
    pub cbf: Option<String>,
    /// Write the replayed chain as a log (recorded measurements, replayed
    /// estimates, commands and actuations) for `slosh export` and `slosh plot`.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Print one JSON object instead of the summary.
    #[arg(long)]
    pub json: bool,
}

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
    fn add(&mut self, k: u64, a: &[f64], b: &[f64]) {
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

    fn exact(&self) -> bool {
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

struct Compared {
    estimates: Agreement,
    commands: Agreement,
    actuations: Agreement,
}

/// The last cycle a cut log holds whole: its estimate, commands and
/// actuation all recorded (the recorder drains topic by topic, so a cut
/// keeps an actuation whose command is lost). None for a complete log.
fn whole_through(log: &Log) -> Option<u64> {
    if log.end == End::Complete {
        return None;
    }
    let last_e = log.estimates.keys().next_back().copied();
    let last_c = log.commands.iter().map(|c| c.seq).max();
    let last_a = log.actuations.keys().next_back().copied();
    Some(last_e.min(last_c).min(last_a).unwrap_or(0))
}

fn compare(log: &Log, r: &Replayed, through: Option<u64>) -> Compared {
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
struct Commanded {
    /// Largest |u| per axis the replayed controller in charge sent (m/s²).
    peak_abs_u: [f64; 2],
    /// |u_replayed − u_recorded| of the controller in charge, per cycle (m/s²).
    diff_max: f64,
    diff_rms: f64,
    /// Replayed actuations the CBF modified, vetoed, or took from the fallback.
    cbf_modified: u64,
    vetoed: u64,
    fallback: u64,
}

fn commanded(log: &Log, r: &Replayed, through: Option<u64>) -> Commanded {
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
fn write_replay_log(
    path: &std::path::Path,
    log: &Log,
    header: Header,
    r: &Replayed,
) -> Result<(), CliError> {
    let mut commands: BTreeMap<u64, Vec<&Command>> = BTreeMap::new();
    for c in &r.commands {
        commands.entry(c.seq).or_default().push(c);
    }
    write_log(path, &header, |w| {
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
    .map_err(|e| CliError::Failed(format!("--out: {e}")))
}

/// Run `slosh replay`.
pub fn run(a: Args) -> Result<(), CliError> {
    if let Some(out) = &a.out {
        slosh_outfile::not_the_input(out, &a.log)
            .map_err(|e| CliError::Input(format!("--out {e}")))?;
        slosh_outfile::can_create(out).map_err(|e| CliError::Input(format!("--out: {e}")))?;
    }
    let log = Log::read(&a.log)?;
    let schedule = log.schedule(&a.log)?;
    if log.measurements.is_empty() {
        return Err(CliError::Input(format!(
            "{}: no measurements to replay",
            a.log.display()
        )));
    }
    let law = a.controller.filter(|&l| l != log.law || has_swaps(&log));
    let cbf = match &a.cbf {
        Some(f) => parse_filter(f).map_err(|e| CliError::Input(format!("--cbf: {e}")))?,
        None => log.cbf,
    };
    let as_recorded = law.is_none() && cbf == log.cbf;
    let r = chain::replay(&log, &schedule, law, cbf)?;
    let through = whole_through(&log);
    let cmp = compare(&log, &r, through);
    let what = commanded(&log, &r, through);
    let law_name = law.unwrap_or(log.law).name();
    if let Some(out) = &a.out {
        let header = log.header.replayed(law_name, filter_name(cbf));
        write_replay_log(out, &log, header, &r)?;
    }
    let bit_for_bit = cmp.estimates.exact() && cmp.commands.exact() && cmp.actuations.exact();
    let mut violations = Vec::new();
    if as_recorded && !bit_for_bit {
        for (topic, ag) in [
            ("estimates", &cmp.estimates),
            ("commands", &cmp.commands),
            ("actuations", &cmp.actuations),
        ] {
            if !ag.exact() {
                violations.push(Violation {
                    kind: "replay_differs",
                    text: format!(
                        "replayed {topic} differ from the recording: {} of {} equal, \
                         {} not replayed, first at cycle {}",
                        ag.equal,
                        ag.compared,
                        ag.not_replayed,
                        ag.first_difference.map_or("-".into(), |k| k.to_string())
                    ),
                });
            }
        }
    }
    let mut stopped = log.end.describe(log.records);
    if let Some(k) = through {
        stopped += &format!("; compared through cycle {k}, the last the log holds whole");
    }
    if a.json {
        let v = json!({
            "schema": 1,
            "violations": violations,
            "log": a.log.display().to_string(),
            "run": log.header.run,
            "mode": log.header.mode,
            "stopped": stopped,
            "compared_through": through,
            "controller": law_name,
            "cbf": filter_name(cbf),
            "as_recorded": as_recorded,
            "bit_for_bit": bit_for_bit,
            "cycles": r.actuations.len(),
            "observer_skipped": r.observer_skipped,
            "estimates": cmp.estimates,
            "commands": cmp.commands,
            "actuations": cmp.actuations,
            "commanded": what,
            "out": a.out.as_ref().map(|p| p.display().to_string()),
        });
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
    } else {
        println!(
            "replay of {} ({}, {} cycles; {stopped}) with {law_name}, cbf {}:",
            a.log.display(),
            log.header.mode,
            r.actuations.len(),
            filter_name(cbf)
        );
        for (topic, ag) in [
            ("estimates", &cmp.estimates),
            ("commands", &cmp.commands),
            ("actuations", &cmp.actuations),
        ] {
            println!(
                "  {topic:<10} {:>6} of {:>6} equal bit for bit, max |diff| {:.3e}",
                ag.equal, ag.compared, ag.max_abs_diff
            );
        }
        println!(
            "  commanded: peak |u| {:.3}, {:.3} m/s²; vs recorded max {:.3e}, rms {:.3e} m/s²; \
             CBF modified {} cycles, vetoed {}, fallback {}",
            what.peak_abs_u[0],
            what.peak_abs_u[1],
            what.diff_max,
            what.diff_rms,
            what.cbf_modified,
            what.vetoed,
            what.fallback
        );
        if let Some(out) = &a.out {
            println!("  wrote {}", out.display());
        }
    }
    if a.json {
        verdict(&violations)
    } else {
        print_verdict(&violations)
    }
}

/// A run with swaps has several laws: `--controller` of the first one
/// still replaces them all.
fn has_swaps(log: &Log) -> bool {
    log.commands
        .iter()
        .any(|c| Some(c.controller_id) != log.commands.first().map(|f| f.controller_id))
}
