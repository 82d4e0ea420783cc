//! `slosh plot INPUT... --out DIR [--scenario FILE] [--label NAME...]`:
//! the thesis' figures (PNG and SVG) of recorded runs, several overlaid
//! with a legend. An input is a log (`run --record`, `sim --record`,
//! `replay --out`), a directory of `slosh export --csv` files (it needs
//! `--scenario`: a CSV export carries no header), or an `.hgrm` latency
//! histogram (percentile plot, like HdrHistogram's plotter).

use std::path::{Path, PathBuf};

use serde_json::json;
use slosh_plot::{all_figures, hgrm_percentiles, read_hgrm, Canvas, Scene, Series};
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
    #[command(flatten)]
    pub canvas: CanvasArgs,
}

/// The figures' size, for every command that draws them.
#[derive(Debug, Clone, clap::Args)]
pub struct CanvasArgs {
    /// Figure size in pixels at scale 1.
    #[arg(long, value_name = "WIDTHxHEIGHT", default_value = "800x500")]
    pub size: String,
    /// Every pixel size times this (the image, fonts and lines; the dpi
    /// over 96): 2 for print or a high-density screen.
    #[arg(long, value_name = "F", default_value_t = 1.0)]
    pub scale: f64,
}

impl CanvasArgs {
    /// The canvas, or a one-line error naming the option.
    pub fn canvas(&self) -> Result<Canvas, CliError> {
        let bad = |e: String| CliError::Input(format!("--size {}: {e}", self.size));
        let (w, h) = self
            .size
            .split_once(['x', 'X'])
            .ok_or_else(|| bad("expected WIDTHxHEIGHT, like 800x500".into()))?;
        let side = |v: &str| {
            v.trim()
                .parse::<u32>()
                .map_err(|_| bad(format!("'{v}' is not a whole number of pixels")))
        };
        let (w, h) = (side(w)?, side(h)?);
        Canvas::new(w, h, 1.0).map_err(bad)?;
        Canvas::new(w, h, self.scale).map_err(|e| CliError::Input(format!("--scale: {e}")))
    }

    /// The options as `slosh` arguments (for a command run in-process).
    pub fn to_args(&self) -> [String; 4] {
        [
            "--size".into(),
            self.size.clone(),
            "--scale".into(),
            self.scale.to_string(),
        ]
    }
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
    canvas: &Canvas,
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
    all_figures(&series, &scene, dir, canvas).map_err(plot_error)
}

/// Run `slosh plot`.
pub fn run(a: Args) -> Result<(), CliError> {
    let canvas = a.canvas.canvas()?;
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
    let mut stems = Vec::new();
    let mut scene = scenario.as_ref().map(Scene::from_scenario);
    for (i, input) in a.inputs.iter().enumerate() {
        let label = a.labels.get(i).cloned();
        if is_hgrm(input) {
            let stem = input
                .file_stem()
                .map_or("?".into(), |s| s.to_string_lossy().into_owned());
            let name = label.unwrap_or_else(|| latency_kind(&stem).0);
            stems.push(stem);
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
        files = all_figures(&series, &scene.unwrap_or_default(), &a.out, &canvas)
            .map_err(plot_error)?;
    }
    if !hgrms.is_empty() {
        let curves: Vec<(&str, &[slosh_plot::HgrmPoint])> = hgrms
            .iter()
            .map(|(n, p)| (n.as_str(), p.as_slice()))
            .collect();
        slosh_outfile::output_dir(&a.out).map_err(|e| CliError::Input(format!("--out {e}")))?;
        files.extend(
            hgrm_percentiles(
                &a.out.join("latency"),
                &latency_title(&stems),
                &curves,
                &canvas,
            )
            .map_err(plot_error)?,
        );
    }
    print_files(&files, a.json);
    Ok(())
}

/// A run's latency histogram by its file's stem (`e2e`, `hop_plant_to_eso`,
/// `eso_compute`, ...): its short label and what it measures.
fn latency_kind(stem: &str) -> (String, String) {
    if let Some(h) = crate::cmd::run::HISTOGRAMS.iter().find(|h| h.1 == stem) {
        return (h.0.to_string(), h.2.to_string());
    }
    match stem.strip_suffix("_compute") {
        Some(process) => (
            format!("compute {process}"),
            format!("The compute time of {process}"),
        ),
        None => (stem.to_string(), stem.to_string()),
    }
}

/// A latency plot's title: what its histograms measure, when they all
/// measure one thing (otherwise the legend names each).
fn latency_title(stems: &[String]) -> String {
    let mut what: Vec<String> = stems.iter().map(|s| latency_kind(s).1).collect();
    what.dedup();
    match what.as_slice() {
        [one] => format!("{one}, by percentile"),
        _ => "Latency by percentile".into(),
    }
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
