//! Scenario parsing and validation: every bad field is named, in one line.

mod fields;
mod geometry;
mod moves;
mod settings;
mod shipped;

use std::path::PathBuf;

use slosh_scenario::{LineFlatOutput, Obstacle, PlanMethod, Scenario, ScenarioError};

const BASE: &str = r#"
start = { x = 0.0, y = 3.0 }
goal = { x = 10.0, y = 2.0 }
[[obstacles]]
kind = "rect"
x_min = 1.0
x_max = 2.0
y_min = 1.0
y_max = 5.0
"#;

fn err(text: &str) -> ScenarioError {
    match Scenario::from_toml(text, "t.toml") {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e,
    }
}

/// BASE with `extra` appended (TOML tables may follow in any order).
fn with(extra: &str) -> String {
    format!("{BASE}\n{extra}\n")
}

/// BASE with top-level keys put before its tables.
fn top(keys: &str) -> String {
    format!("{keys}\n{BASE}")
}

fn check(text: &str, field: &str, reason_has: &str) {
    let e = err(text);
    let line = e.to_string();
    assert_eq!(e.field, field, "{line}");
    assert!(e.reason.contains(reason_has), "{line}");
    assert!(!line.contains('\n'), "more than one line: {line:?}");
    assert!(line.starts_with("t.toml: "), "{line}");
}

fn scenarios_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios")
}
