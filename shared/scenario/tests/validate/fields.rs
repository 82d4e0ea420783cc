//! Fields, syntax, the model, η̄ max, limits and the task: each bad value
//! named in one line.

use super::*;

#[test]
fn base_is_valid_and_has_thesis_defaults() {
    let s = Scenario::from_toml(BASE, "t.toml").unwrap();
    assert_eq!(s.planner.segments, 200);
    assert_eq!(s.planner.method, PlanMethod::TimeOptimal);
    assert_eq!(s.eso.sigma, [50.0, 50.0, 100.0]);
    assert_eq!(s.model.zeta_override, Some(0.0042));
    assert_eq!(s.limits.eta_max, 0.0025);
    assert!((s.obstacle_inflation() - 0.1).abs() < 1e-15);
    assert_eq!(s.planner.line_flat_output, LineFlatOutput::Auto);
    let off = Scenario::from_toml(&with("[planner]\nline_flat_output = \"off\""), "t.toml");
    assert_eq!(off.unwrap().planner.line_flat_output, LineFlatOutput::Off);
}

#[test]
fn parse_errors_name_the_field() {
    check("start = { x = 0.0, y = 0.0 }", "goal", "missing");
    check(
        "start = { x = 0.0 }\ngoal = { x = 1.0, y = 1.0 }",
        "start.y",
        "missing",
    );
    check(
        &with("[limits]\neta_max = \"big\""),
        "limits.eta_max",
        "invalid type",
    );
    check(
        &with("[limits]\nu_max = [0.5, \"x\"]"),
        "limits.u_max[1]",
        "invalid type",
    );
    check(
        &with("[limits]\nu_max = [0.5]"),
        "limits.u_max",
        "invalid length",
    );
    check(
        &with("[limits]\netamax = 0.01"),
        "limits.etamax",
        "unknown field",
    );
    check(&top("colour = 1"), "colour", "unknown field");
    check(
        &with("[planner]\nmethod = \"fast\""),
        "planner.method",
        "unknown variant",
    );
    check(
        &with("[planner]\nline_flat_output = \"on\""),
        "planner.line_flat_output",
        "unknown variant",
    );
    check(
        &with("[planner]\nsegments = 5.5"),
        "planner.segments",
        "invalid type",
    );
    check(
        &with("[planner]\nsegments = -5"),
        "planner.segments",
        "invalid value",
    );
    check(
        &with("[loop]\nrate_hz = true"),
        "loop.rate_hz",
        "invalid type",
    );
    // Inside the obstacle tables, too.
    let circle = |body: &str| with(&format!("[[obstacles]]\nkind = \"circle\"\n{body}"));
    check(&circle("cx = 3.0\ncy = 3.0"), "obstacles[1].r", "missing");
    check(
        &circle("cx = 3.0\ncy = \"a\"\nr = 1.0"),
        "obstacles[1].cy",
        "invalid type",
    );
    check(
        &circle("cx = 3.0\ncy = 3.0\nr = 1.0\nx_min = 0.0"),
        "obstacles[1].x_min",
        "unknown field",
    );
    check(
        &circle("cx = 3.0\ncy = 3.0\nr = 1.0\nfoo = 0.0"),
        "obstacles[1].foo",
        "unknown field",
    );
    check(
        &with("[[obstacles]]\nkind = \"triangle\""),
        "obstacles[1].kind",
        "unknown variant",
    );
    check(
        &with("[[obstacles]]\ncx = 1.0"),
        "obstacles[1].kind",
        "missing",
    );
}

#[test]
fn syntax_errors_name_the_line() {
    let e = err("start = { x = 0.0, y = 0.0\ngoal = { x = 1.0, y = 1.0 }");
    assert!(e.field.starts_with("line 2"), "{e}");
    let e = err("start = { x = 0.0, y = 0.0 }\ngoal = { x = 1.0, y = 1.0 }\ngoal = 3");
    assert!(e.field.starts_with("line 3"), "{e}");
}

#[test]
fn model_errors() {
    check(
        &with("[model]\nradius = -0.05"),
        "model.radius",
        "must be > 0, got -0.05",
    );
    check(
        &with("[model]\nfill_height = 0.0"),
        "model.fill_height",
        "> 0",
    );
    check(
        &with("[model]\nviscosity = nan"),
        "model.viscosity",
        "finite",
    );
    check(
        &with("[model]\nzeta_override = 1.5"),
        "model.zeta_override",
        "[0, 1)",
    );
    check(&with("[model]\nw = 3.0"), "model.w", "w = 2");
}

#[test]
fn eta_max_must_be_positive_and_meaningful() {
    let e = err(&with("[limits]\neta_max = -0.01"));
    assert_eq!(
        e.to_string(),
        "t.toml: limits.eta_max: must be > 0, got -0.01"
    );
    // For R = 50 mm, h = 70 mm: r1 < R means η̄ < 1.52·0.05 = 0.076 m and the
    // wave may not bare the bottom, η̄ < h = 0.07 m.
    check(
        &with("[limits]\neta_max = 0.08"),
        "limits.eta_max",
        "must be < 0.0700",
    );
    Scenario::from_toml(&with("[limits]\neta_max = 0.069"), "t.toml").unwrap();
    // A known wall height limits it to the free board (0.08 − 0.07 = 0.01 m).
    check(
        &with("[model]\nwall_height = 0.08\n[limits]\neta_max = 0.02"),
        "limits.eta_max",
        "must be < 0.0100",
    );
}

#[test]
fn limits_and_task() {
    check(
        &with("[limits]\nu_max = [0.5, 0.0]"),
        "limits.u_max[1]",
        "> 0",
    );
    check(
        &with("[limits]\nv_max = [inf, 1.0]"),
        "limits.v_max[0]",
        "finite",
    );
    check(&with("[limits]\nu_hard = 0.3"), "limits.u_hard", "u_max");
    let moved = BASE.replace(
        "goal = { x = 10.0, y = 2.0 }",
        "goal = { x = 0.0, y = 3.0 }",
    );
    check(&moved, "goal", "must differ from start");
    let nan = BASE.replace(
        "start = { x = 0.0, y = 3.0 }",
        "start = { x = nan, y = 3.0 }",
    );
    check(&nan, "start.x", "finite");
}
