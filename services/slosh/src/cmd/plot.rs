//! `slosh plot INPUT... --out DIR [--scenario FILE] [--label NAME...]`:
//! the thesis' figures (PNG and SVG) of recorded runs, several overlaid
//! with a legend. An input is a log (`run --record`, `sim --record`,
//! `replay --out`), a directory of `slosh export --csv` files (it needs
//! `--scenario`: a CSV export carries no header), or an `.hgrm` latency
//! histogram (percentile plot, like HdrHistogram's plotter).

use std::path::{Path, PathBuf};

use serde_json::json;
use slosh_plot::{all_figures, hgrm_percentiles, read_hgrm, Scene, Series};
use slosh_scenario::Scenario;

use crate::CliError;

/// Arguments of `slosh plot`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Logs, CSV export directories or `.hgrm` files (overlaid in order).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Directory for the figures (created).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Scenario of CSV inputs (a log names its own).
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Legend label per input, in order (default: the controller and CBF form).
    #[arg(long = "label", value_name = "NAME")]
    pub labels: Vec<String>,
    /// Print one JSON object (the files written) instead of their names.
    #[arg(long)]
    pub json: bool,
}

fn plot_error(e: slosh_plot::PlotError) -> CliError {
    match e {
        slosh_plot::PlotError::Read { .. } | slosh_plot::PlotError::Data { .. } => {
            CliError::Input(e.to_string())
        }
        _ => CliError::Failed(e.to_string()),
    }
}

fn is_hgrm(p: &Path) -> bool {
    p.extension().is_some_and(|e| e == "hgrm")
}

/// The figures of `logs` (overlaid) in `dir`; the scene is the first log's.
pub fn figures_of_logs(
    logs: &[(&Path, Option<&str>)],
    dir: &Path,
) -> Result<Vec<PathBuf>, CliError> {
    let mut series = Vec::new();
    for (log, label) in logs {
        let mut s = Series::from_log(log).map_err(plot_error)?;
        if let Some(l) = label {
            s.label = l.to_string();
        }
        series.push(s);
    }
    let scene = match logs.first() {
        Some((log, _)) => Scene::from_log(log).map_err(plot_error)?,
        None => Scene::default(),
    };
    all_figures(&series, &scene, dir).map_err(plot_error)
}

/// Run `slosh plot`.
pub fn run(a: Args) -> Result<(), CliError> {
    if !a.labels.is_empty() && a.labels.len() != a.inputs.len() {
        return Err(CliError::Input(format!(
            "--label: {} labels for {} inputs",
            a.labels.len(),
            a.inputs.len()
        )));
    }
    let scenario = a
        .scenario
        .as_ref()
        .map(|p| Scenario::load(p).map_err(|e| CliError::Input(e.to_string())))
        .transpose()?;
    let mut series = Vec::new();
    let mut hgrms = Vec::new();
    let mut scene = scenario.as_ref().map(Scene::from_scenario);
    for (i, input) in a.inputs.iter().enumerate() {
        let label = a.labels.get(i).cloned();
        if is_hgrm(input) {
            let name = label.unwrap_or_else(|| {
                input
                    .file_stem()
                    .map_or("?".into(), |s| s.to_string_lossy().into_owned())
            });
            hgrms.push((name, read_hgrm(input).map_err(plot_error)?));
            continue;
        }
        let mut s = if input.is_dir() {
            let sc = scenario.as_ref().ok_or_else(|| {
                CliError::Input(format!(
                    "{}: a CSV export needs --scenario (it carries no header)",
                    input.display()
                ))
            })?;
            let mut s = Series::from_csv_dir(input, sc).map_err(plot_error)?;
            s.label = input.display().to_string();
            s
        } else {
            if scene.is_none() {
                scene = Some(Scene::from_log(input).map_err(plot_error)?);
            }
            Series::from_log(input).map_err(plot_error)?
        };
        if s.is_empty() {
            // Before: exit 0, no figure and not a word.
            return Err(CliError::Input(format!(
                "{}: nothing to plot (no measurement in it)",
                input.display()
            )));
        }
        if let Some(l) = label {
            s.label = l;
        }
        series.push(s);
    }
    let mut files = Vec::new();
    if !series.is_empty() {
        files = all_figures(&series, &scene.unwrap_or_default(), &a.out).map_err(plot_error)?;
    }
    if !hgrms.is_empty() {
        let curves: Vec<(&str, &[slosh_plot::HgrmPoint])> = hgrms
            .iter()
            .map(|(n, p)| (n.as_str(), p.as_slice()))
            .collect();
        slosh_outfile::output_dir(&a.out).map_err(|e| CliError::Input(format!("--out {e}")))?;
        files.extend(
            hgrm_percentiles(&a.out.join("latency"), "Latency by percentile", &curves)
                .map_err(plot_error)?,
        );
    }
    print_files(&files, a.json);
    Ok(())
}

/// The files written, one per line or as JSON.
pub fn print_files(files: &[PathBuf], json: bool) {
    let names: Vec<String> = files.iter().map(|p| p.display().to_string()).collect();
    if json {
        println!("{}", json!({"schema": 1, "violations": [], "files": names}));
    } else {
        for n in names {
            println!("{n}");
        }
    }
}
