//! `--set field=value`: vary one field of a scenario from the command line
//! without copying its TOML. The override is applied to the parsed file,
//! and the result is validated exactly as a file would be.

use std::path::Path;

use crate::validate::read;
use crate::{Scenario, ScenarioError};

/// One `field=value` override: a dotted field (`limits.eta_max`,
/// `moves.0.goal`) and a TOML value (`0.02`, `[0.4, 0.2]`,
/// `{ x = 0.4, y = 0.2 }`; a bare word is a string: `planner.method=rest_to_rest`).
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    /// The dotted field.
    pub field: String,
    /// Its new value.
    pub value: toml::Value,
}

impl Override {
    /// Parse `field=value`; the error is one line naming the part at fault.
    pub fn parse(s: &str) -> Result<Self, String> {
        let (field, raw) = s
            .split_once('=')
            .ok_or_else(|| format!("{s}: expected field=value, e.g. limits.eta_max=0.02"))?;
        let field = field.trim();
        if field.is_empty() || field.split('.').any(|k| k.trim().is_empty()) {
            return Err(format!(
                "{s}: the field is a dotted name such as limits.eta_max"
            ));
        }
        let raw = raw.trim();
        let value = match toml::from_str::<toml::Table>(&format!("v = {raw}")) {
            Ok(mut t) => t.remove("v").expect("the key just parsed"),
            Err(_) if is_bare_word(raw) => toml::Value::String(raw.to_string()),
            Err(_) => {
                return Err(format!(
                "{s}: the value is not a TOML value (a number, true/false, a word, [..] or {{..}})"
            ))
            }
        };
        Ok(Self {
            field: field.to_string(),
            value,
        })
    }

    /// As given, `field=value` (the value in TOML).
    pub fn echo(&self) -> String {
        format!("{}={}", self.field, self.value)
    }
}

fn is_bare_word(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

/// A scenario with its overrides applied, and the TOML it was read from.
#[derive(Debug, Clone)]
pub struct Loaded {
    /// Validated.
    pub scenario: Scenario,
    /// The effective TOML (the file's own text when nothing was overridden),
    /// for the processes of a run and the flight log.
    pub text: String,
}

impl Scenario {
    /// Read a scenario file, apply `--set` overrides in order, validate.
    /// An error caused by an override names it: `--set limits.eta_max=-1:
    /// limits.eta_max: ...`.
    pub fn load_with(path: impl AsRef<Path>, sets: &[Override]) -> Result<Loaded, ScenarioError> {
        let (file, text) = read(path.as_ref())?;
        if sets.is_empty() {
            let scenario = Self::from_toml(&text, &file)?;
            return Ok(Loaded { scenario, text });
        }
        // A file that is not TOML: the plain loader's error, with its line.
        let mut table: toml::Table = match toml::from_str(&text) {
            Ok(t) => t,
            Err(e) => {
                return Err(match Self::from_toml(&text, &file) {
                    Err(err) => err,
                    Ok(_) => ScenarioError {
                        file,
                        field: "(document)".into(),
                        reason: e.message().to_string(),
                    },
                })
            }
        };
        for o in sets {
            apply(&mut table, o).map_err(|reason| ScenarioError {
                file: format!("--set {}", o.echo()),
                field: o.field.clone(),
                reason,
            })?;
        }
        let text = toml::to_string(&table).map_err(|e| ScenarioError {
            file: file.clone(),
            field: "(document)".into(),
            reason: format!("cannot be written back after --set: {e}"),
        })?;
        let scenario = Self::from_toml(&text, &file).map_err(|mut e| {
            // The last override of the field at fault (or of a table
            // holding it) is the one to blame.
            let blamed = sets.iter().rev().find(|o| {
                e.field == o.field
                    || e.field.starts_with(&format!("{}.", o.field))
                    || o.field.starts_with(&format!("{}.", e.field))
            });
            if let Some(o) = blamed {
                e.file = format!("--set {}", o.echo());
            } else {
                e.file = format!("{file} (with --set)");
            }
            e
        })?;
        Ok(Loaded { scenario, text })
    }
}

/// Set `o.field` in `table`, creating the tables on its way; a numeric key
/// indexes an array (`moves.0.goal`).
fn apply(table: &mut toml::Table, o: &Override) -> Result<(), String> {
    let keys: Vec<&str> = o.field.split('.').map(str::trim).collect();
    let (last, path) = keys.split_last().expect("parse refuses an empty field");
    let mut here = table;
    let mut walked = String::new();
    for k in path {
        if !walked.is_empty() {
            walked.push('.');
        }
        walked.push_str(k);
        let next = here
            .entry(k.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        here = match next {
            toml::Value::Table(t) => t,
            toml::Value::Array(a) => {
                // The next key indexes the array; handled by descending
                // into the element it names.
                return set_in_array(a, &walked, &keys[walked.split('.').count()..], &o.value);
            }
            _ => return Err(format!("{walked} is a value, not a table")),
        };
    }
    here.insert(last.to_string(), o.value.clone());
    Ok(())
}

fn set_in_array(
    a: &mut [toml::Value],
    walked: &str,
    rest: &[&str],
    value: &toml::Value,
) -> Result<(), String> {
    let (k, rest) = rest
        .split_first()
        .ok_or_else(|| format!("{walked}: an index is missing"))?;
    let i: usize = k
        .parse()
        .map_err(|_| format!("{walked} is an array: index it with a number, not '{k}'"))?;
    let len = a.len();
    let elem = a
        .get_mut(i)
        .ok_or_else(|| format!("{walked} has {len} elements, no index {i}"))?;
    if rest.is_empty() {
        *elem = value.clone();
        return Ok(());
    }
    let walked = format!("{walked}.{i}");
    match elem {
        toml::Value::Table(t) => apply(
            t,
            &Override {
                field: rest.join("."),
                value: value.clone(),
            },
        )
        .map_err(|e| format!("{walked}.{e}")),
        toml::Value::Array(inner) => set_in_array(inner, &walked, rest, value),
        _ => Err(format!("{walked} is a value, not a table")),
    }
}
