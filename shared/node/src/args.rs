//! The command-line arguments every service takes (`#[command(flatten)]`)
//! and what they resolve to.

use std::path::PathBuf;

use slosh_scenario::Scenario;
use slosh_wire::RunName;

use crate::process::out_dir;
use crate::ProcError;

/// `--run`, `--scenario`, `--out`.
#[derive(Debug, Clone, clap::Args)]
pub struct Common {
    /// Run name (services slosh/<run>/...).
    #[arg(long)]
    pub run: String,
    /// Scenario TOML.
    #[arg(long)]
    pub scenario: PathBuf,
    /// Directory for statistics (default runs/<run>).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// What a service starts from.
pub struct Start {
    /// The scenario, validated.
    pub scenario: Scenario,
    /// The run's name.
    pub run: RunName,
    /// Where the statistics go (created).
    pub out: PathBuf,
}

impl Common {
    /// Load the scenario, check the run name, create the output directory.
    pub fn start(&self) -> Result<Start, ProcError> {
        let scenario =
            Scenario::load(&self.scenario).map_err(|e| ProcError::Input(e.to_string()))?;
        let run = RunName::new(&self.run)?;
        let out = out_dir(&self.out, run.as_str())?;
        Ok(Start { scenario, run, out })
    }
}
