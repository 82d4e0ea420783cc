//! `slosh export LOG [--csv DIR] [--mcap FILE] [--json]`: a flight-recorder
//! log (`slosh run --record`, `slosh sim --record`) as one CSV per topic,
//! or as MCAP (JSON messages with JSON schemas, for Foxglove and
//! PlotJuggler). A truncated or damaged log is exported up to its last
//! whole record, and the output says where reading stopped.

use std::path::PathBuf;

use serde_json::{json, Value};
use slosh_record::{export_csv, export_mcap, End, Exported, Reader};

use crate::CliError;

/// Arguments of `slosh export`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The log.
    pub log: PathBuf,
    /// Write one CSV per topic into this directory (created; its parent
    /// must exist).
    #[arg(long, value_name = "DIR")]
    pub csv: Option<PathBuf>,
    /// Write an MCAP file: one channel per topic, JSON messages.
    #[arg(long, value_name = "FILE")]
    pub mcap: Option<PathBuf>,
    /// Print one JSON object instead of the summary.
    #[arg(long)]
    pub json: bool,
}

fn open(a: &Args) -> Result<Reader, CliError> {
    Reader::open(&a.log).map_err(|e| CliError::Input(e.to_string()))
}

fn describe(kind: &str, target: &std::path::Path, done: &Exported) -> Value {
    json!({
        "to": kind,
        "path": target.display().to_string(),
        "records": done.records,
        "complete": done.end == End::Complete,
        "stopped": done.end.describe(done.records),
        "parts": done.files.iter().map(|(p, n)| json!({"name": p.display().to_string(), "count": n})).collect::<Vec<_>>(),
    })
}

/// Run `slosh export`.
pub fn run(a: Args) -> Result<(), CliError> {
    if a.csv.is_none() && a.mcap.is_none() {
        return Err(CliError::Input(
            "export: give --csv DIR and/or --mcap FILE".into(),
        ));
    }
    if let Some(file) = &a.mcap {
        slosh_outfile::not_the_input(file, &a.log)
            .map_err(|e| CliError::Input(format!("--mcap {e}")))?;
    }
    // Before reading the log: the file's directory, or the CSV directory's
    // parent, must exist (nothing is made outside the path given).
    for (flag, path) in [("--csv", &a.csv), ("--mcap", &a.mcap)] {
        if let Some(p) = path {
            slosh_outfile::can_create(p).map_err(|e| CliError::Input(format!("{flag} {e}")))?;
        }
    }
    let header = open(&a)?.header().clone();
    let failed = |e: slosh_record::RecordError| CliError::Failed(e.to_string());
    let mut outputs = Vec::new();
    if let Some(dir) = &a.csv {
        outputs.push((
            "csv",
            dir.clone(),
            export_csv(open(&a)?, dir).map_err(failed)?,
        ));
    }
    if let Some(file) = &a.mcap {
        outputs.push((
            "mcap",
            file.clone(),
            export_mcap(open(&a)?, file).map_err(failed)?,
        ));
    }
    if a.json {
        let v = json!({
            "schema": 1,
            "log": a.log.display().to_string(),
            "run": header.run,
            "mode": header.mode,
            "git_rev": header.git_rev,
            "exports": outputs.iter().map(|(k, p, d)| describe(k, p, d)).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
    }
    for (kind, path, done) in &outputs {
        let stopped = done.end.describe(done.records);
        if !a.json {
            println!(
                "{} -> {} ({kind}): run {} ({}, git {}), {stopped}",
                a.log.display(),
                path.display(),
                header.run,
                header.mode,
                header.git_rev
            );
            for (p, n) in &done.files {
                println!("  {n:>8}  {}", p.display());
            }
        }
        if done.end != End::Complete {
            tracing::warn!("{}: {stopped}", a.log.display());
        }
    }
    Ok(())
}
