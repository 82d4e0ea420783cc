//! `--set field=value` on every command that reads a scenario: one
//! parser and one loader, so an override means the same everywhere.

use std::path::Path;

use slosh_scenario::{Loaded, Override, Scenario};

use crate::CliError;

/// Help of the `--set` option (each command's field repeats the attribute).
pub const HELP: &str = "Override one scenario field, validated like the file \
(repeatable): --set limits.eta_max=0.02 --set goal='{x = 0.4, y = 0.2}'";

/// The scenario at `path` with `sets` applied, or the one-line error.
pub fn load(path: &Path, sets: &[Override]) -> Result<Loaded, CliError> {
    Scenario::load_with(path, sets).map_err(|e| CliError::Input(e.to_string()))
}

/// The overrides as given, for a JSON report (`[]` without any).
pub fn echo(sets: &[Override]) -> Vec<String> {
    sets.iter().map(Override::echo).collect()
}

/// The scenario's path as a summary names it: `sec43.toml` or
/// `sec43.toml with --set limits.eta_max=0.02`.
pub fn shown(path: &Path, sets: &[Override]) -> String {
    if sets.is_empty() {
        return path.display().to_string();
    }
    format!(
        "{} with --set {}",
        path.display(),
        echo(sets).join(" --set ")
    )
}
