//! `slosh replay LOG [--controller LAW] [--cbf FORM] [--out FILE] [--json]`:
//! a flight-recorder log's measurements fed to the observer, controllers
//! and safety filter offline. With the recorded settings it must reproduce
//! the recorded estimates, commands and actuations bit for bit (exit 3 if
//! not, naming the first cycle that differs); with another law or CBF form
//! it shows what they would have commanded on the same data.

use std::path::PathBuf;

use serde_json::json;
use slosh_control::cbf::{filter_name, parse_filter};
use slosh_control::Law;
use slosh_replay::agree::{commanded, compare, whole_through, write_log};
use slosh_replay::{Log, ReplayError};

use crate::cmd::verdict::{print_verdict, verdict, Violation};
use crate::CliError;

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
    let law = a.controller.filter(|&l| l != log.law || log.has_swaps());
    let cbf = match &a.cbf {
        Some(f) => parse_filter(f).map_err(|e| CliError::Input(format!("--cbf: {e}")))?,
        None => log.cbf,
    };
    let as_recorded = law.is_none() && cbf == log.cbf;
    let r = slosh_replay::replay(&log, &schedule, law, cbf)?;
    let through = whole_through(&log);
    let cmp = compare(&log, &r, through);
    let what = commanded(&log, &r, through);
    let law_name = law.unwrap_or(log.law).name();
    if let Some(out) = &a.out {
        let header = log.header.replayed(law_name, filter_name(cbf));
        write_log(out, &log, header, &r).map_err(|e| match e {
            ReplayError::Failed(m) => CliError::Failed(format!("--out: {m}")),
            e => e.into(),
        })?;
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
