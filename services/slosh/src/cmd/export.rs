//! `slosh export LOG --csv DIR [--json]`: a flight-recorder log (`slosh run
//! --record`, `slosh sim --record`) as one CSV per topic. A truncated or
//! damaged log is exported up to its last whole record, and the output
//! says where reading stopped.

use std::path::PathBuf;

use serde_json::json;
use slosh_record::{export_csv, End, Reader};

use crate::CliError;

/// Arguments of `slosh export`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The log.
    pub log: PathBuf,
    /// Write one CSV per topic into this directory (created).
    #[arg(long, value_name = "DIR")]
    pub csv: PathBuf,
    /// Print one JSON object instead of the summary.
    #[arg(long)]
    pub json: bool,
}

/// Run `slosh export`.
pub fn run(a: Args) -> Result<(), CliError> {
    let reader = Reader::open(&a.log).map_err(|e| CliError::Input(e.to_string()))?;
    let header = reader.header().clone();
    let done = export_csv(reader, &a.csv).map_err(|e| CliError::Failed(e.to_string()))?;
    let stopped = done.end.describe(done.records);
    if a.json {
        let v = json!({
            "schema": 1,
            "log": a.log.display().to_string(),
            "run": header.run,
            "mode": header.mode,
            "git_rev": header.git_rev,
            "records": done.records,
            "complete": done.end == End::Complete,
            "stopped": stopped,
            "files": done.files.iter().map(|(p, n)| json!({"file": p.display().to_string(), "rows": n})).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
    } else {
        println!(
            "{}: run {} ({}, git {}), {stopped}",
            a.log.display(),
            header.run,
            header.mode,
            header.git_rev
        );
        for (p, n) in &done.files {
            println!("  {:>8} rows  {}", n, p.display());
        }
    }
    if done.end != End::Complete {
        eprintln!("slosh export: {}: {stopped}", a.log.display());
    }
    Ok(())
}
