//! `--set field=value`: an override changes exactly the field it names, is
//! validated like the file, and an error it causes names it.

use std::path::PathBuf;

use slosh_scenario::{Override, Scenario};

fn sec43() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios/sec43.toml")
}

fn set(list: &[&str]) -> Vec<Override> {
    list.iter().map(|s| Override::parse(s).unwrap()).collect()
}

#[test]
fn an_override_changes_the_field_and_nothing_else() {
    let plain = Scenario::load(sec43()).unwrap();
    let l = Scenario::load_with(
        sec43(),
        &set(&[
            "limits.eta_max=0.015",
            "goal={ x = 0.5, y = 0.1 }",
            "planner.segments=250",
            "controller.tsmc.k_s=[3.0, 3.0, 0.5, 0.5]",
        ]),
    )
    .unwrap();
    let s = l.scenario;
    assert_eq!(s.limits.eta_max, 0.015);
    assert_eq!((s.goal.x, s.goal.y), (0.5, 0.1));
    assert_eq!(s.planner.segments, 250);
    assert_eq!(s.controller.tsmc.k_s, [3.0, 3.0, 0.5, 0.5]);
    // Everything else as the file says.
    assert_eq!(s.limits.u_max, plain.limits.u_max);
    assert_eq!(s.model.radius, plain.model.radius);
    assert_eq!(s.obstacles.len(), plain.obstacles.len());
    // The effective text reads back to the same scenario.
    let again = Scenario::from_toml(&l.text, "effective").unwrap();
    assert_eq!(again.limits.eta_max, 0.015);
    assert_eq!(again.planner.segments, 250);
    // Later overrides of a field win; an integer where a number is meant is one.
    let s = Scenario::load_with(
        sec43(),
        &set(&["limits.eta_max=0.02", "limits.eta_max=0.016"]),
    )
    .unwrap()
    .scenario;
    assert_eq!(s.limits.eta_max, 0.016);
}

#[test]
fn without_overrides_the_file_is_loaded_as_it_is() {
    let l = Scenario::load_with(sec43(), &[]).unwrap();
    assert_eq!(l.text, std::fs::read_to_string(sec43()).unwrap());
}

#[test]
fn a_bare_word_is_a_string_and_an_array_element_is_indexed() {
    let o = Override::parse("planner.method=rest_to_rest").unwrap();
    assert_eq!(o.value, toml::Value::String("rest_to_rest".into()));
    assert_eq!(o.echo(), "planner.method=\"rest_to_rest\"");
    let f = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios/sec42.toml");
    let plain = Scenario::load(&f).unwrap();
    assert!(plain.moves.len() >= 2, "sec42 has two moves");
    let s = Scenario::load_with(&f, &set(&["moves.0.dwell_s=0.75"]))
        .unwrap()
        .scenario;
    assert_eq!(s.moves[0].dwell_s, 0.75);
    assert_eq!(s.moves[1].dwell_s, plain.moves[1].dwell_s);
    let e = Scenario::load_with(&f, &set(&["moves.9.dwell_s=1"])).unwrap_err();
    assert!(e.to_string().contains("no index 9"), "{e}");
    let e = Scenario::load_with(&f, &set(&["moves.first.dwell_s=1"])).unwrap_err();
    assert!(e.to_string().contains("index it with a number"), "{e}");
}

#[test]
fn an_error_an_override_causes_names_the_override() {
    let err = |s: &str| {
        Scenario::load_with(sec43(), &set(&[s]))
            .unwrap_err()
            .to_string()
    };
    assert_eq!(
        err("limits.eta_max=-1"),
        "--set limits.eta_max=-1: limits.eta_max: must be > 0, got -1"
    );
    let e = err("limits.eta_mx=1");
    assert!(
        e.starts_with("--set limits.eta_mx=1: limits.eta_mx: unknown field"),
        "{e}"
    );
    let e = err("limits.eta_max.x=1");
    assert!(
        e.starts_with(
            "--set limits.eta_max.x=1: limits.eta_max.x: limits.eta_max is a value, not a table"
        ),
        "{e}"
    );
    let e = err("planner.segments=\"many\"");
    assert!(
        e.starts_with("--set planner.segments=\"many\": planner.segments:"),
        "{e}"
    );
}

#[test]
fn a_malformed_override_is_refused_with_its_reason() {
    for (s, why) in [
        ("limits.eta_max", "expected field=value"),
        ("=1", "dotted name"),
        ("limits..eta_max=1", "dotted name"),
        ("limits.eta_max=[1,", "not a TOML value"),
    ] {
        let e = Override::parse(s).unwrap_err();
        assert!(e.contains(why), "{s}: {e}");
    }
}
