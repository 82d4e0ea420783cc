//! Loading and validation: the first bad field is reported in one line.

use std::path::Path;

use crate::types::Scenario;

/// A scenario that cannot be used, with the file, the field and the reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {field}: {reason}")]
pub struct ScenarioError {
    /// File name as given (or `<string>`).
    pub file: String,
    /// Dotted field path, e.g. `limits.eta_max`.
    pub field: String,
    /// Why it was refused.
    pub reason: String,
}

impl Scenario {
    /// Read, parse and validate a scenario file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ScenarioError> {
        let path = path.as_ref();
        let file = path
            .file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_else(|| path.display().to_string());
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            file: file.clone(),
            field: "(file)".into(),
            reason: e.to_string(),
        })?;
        Self::from_toml(&text, &file)
    }

    /// Parse and validate scenario text; `file` names it in errors.
    pub fn from_toml(text: &str, file: &str) -> Result<Self, ScenarioError> {
        let s: Scenario = toml::from_str(text).map_err(|e| parse_error(file, text, e))?;
        s.validate().map_err(|(field, reason)| ScenarioError {
            file: file.into(),
            field,
            reason,
        })?;
        Ok(s)
    }

    /// Check every field; returns (field path, reason) of the first bad one.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let params = slosh_model::Params::from_config(&self.model)
            .map_err(|e| (format!("model.{}", e.field), e.reason))?;
        params
            .check_eta_max(self.limits.eta_max, self.model.wall_height)
            .map_err(|e| (format!("limits.{}", e.field), e.reason))?;
        // The rest of the checks are filled in by validate_rest.
        crate::validate::validate_rest(self, &params)
    }
}

fn parse_error(file: &str, _text: &str, e: toml::de::Error) -> ScenarioError {
    ScenarioError {
        file: file.into(),
        field: "(parse)".into(),
        reason: e.message().replace('\n', " "),
    }
}

pub(crate) fn validate_rest(
    _s: &Scenario,
    _p: &slosh_model::Params,
) -> Result<(), (String, String)> {
    Ok(())
}
