//! Scenario parsing and validation: every bad field is named, in one line.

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

#[test]
fn points_inside_inflated_obstacles() {
    // Inside the rectangle itself.
    let g = BASE.replace(
        "goal = { x = 10.0, y = 2.0 }",
        "goal = { x = 1.5, y = 3.0 }",
    );
    check(&g, "goal", "inside obstacles[0]");
    // Outside the rectangle but within R + margin = 0.1 m of it.
    let g = BASE.replace(
        "goal = { x = 10.0, y = 2.0 }",
        "goal = { x = 2.09, y = 3.0 }",
    );
    check(&g, "goal", "inside obstacles[0] grown by 0.1 m");
    let g = BASE.replace(
        "goal = { x = 10.0, y = 2.0 }",
        "goal = { x = 2.11, y = 3.0 }",
    );
    Scenario::from_toml(&g, "t.toml").unwrap();
    // Rectangles grow by the margin on each side (square corners, as the
    // planner's keep-out): 0.08 m past both edges is still inside.
    let g = BASE.replace(
        "goal = { x = 10.0, y = 2.0 }",
        "goal = { x = 2.08, y = 5.08 }",
    );
    check(&g, "goal", "obstacles[0]");
    let g = BASE.replace(
        "goal = { x = 10.0, y = 2.0 }",
        "goal = { x = 2.11, y = 5.08 }",
    );
    Scenario::from_toml(&g, "t.toml").unwrap();
    // The start, a circle, the second obstacle's index, the via point.
    let s = with("[[obstacles]]\nkind = \"circle\"\ncx = 0.0\ncy = 3.5\nr = 0.45");
    check(&s, "start", "inside obstacles[1]");
    check(
        &top("via = { x = 1.95, y = 0.95 }"),
        "via",
        "inside obstacles[0]",
    );
    // A larger margin grows the keep-out.
    let g = BASE.replace(
        "goal = { x = 10.0, y = 2.0 }",
        "goal = { x = 2.3, y = 3.0 }",
    );
    Scenario::from_toml(&g, "t.toml").unwrap();
    check(
        &format!("{g}\n[planner]\nmargin = 0.3"),
        "goal",
        "obstacles[0]",
    );
}

#[test]
fn malformed_obstacles() {
    let rect = |a: f64, b: f64, c: f64, d: f64| {
        with(&format!(
            "[[obstacles]]\nkind = \"rect\"\nx_min = {a:?}\nx_max = {b:?}\ny_min = {c:?}\ny_max = {d:?}"
        ))
    };
    check(
        &rect(5.0, 4.0, 0.0, 1.0),
        "obstacles[1].x_max",
        "must be > x_min",
    );
    check(
        &rect(4.0, 5.0, 1.0, 1.0),
        "obstacles[1].y_max",
        "must be > y_min",
    );
    check(
        &rect(4.0, f64::INFINITY, 1.0, 2.0),
        "obstacles[1].x_max",
        "finite",
    );
    let circle = with("[[obstacles]]\nkind = \"circle\"\ncx = 5.0\ncy = 5.0\nr = -1.0");
    check(&circle, "obstacles[1].r", "must be > 0, got -1");
}

#[test]
fn planner_settings() {
    check(
        &with("[planner]\nsegments = 9"),
        "planner.segments",
        "[10, 2000]",
    );
    check(
        &with("[planner]\nsegments = 2001"),
        "planner.segments",
        "[10, 2000]",
    );
    Scenario::from_toml(&with("[planner]\nsegments = 10"), "t.toml").unwrap();
    check(&with("[planner]\nt_f = 0.0"), "planner.t_f", "> 0");
    check(
        &with("[planner]\nr = 0"),
        "planner.r",
        "must be in 1..=10, got 0",
    );
    check(&with("[planner]\nmargin = -0.01"), "planner.margin", ">= 0");
    for bad in ["-0.1", "0.9", "nan"] {
        check(
            &with(&format!("[planner]\neta_margin = {bad}")),
            "planner.eta_margin",
            "must be in [0, 0.9)",
        );
    }
    check(
        &with("[planner]\nmethod = \"rest-to-rest\""),
        "planner.t_f",
        "required",
    );
    let ok = with("[planner]\nmethod = \"rest-to-rest\"\nt_f = 4.0");
    assert_eq!(
        Scenario::from_toml(&ok, "t.toml").unwrap().planner.t_f,
        Some(4.0)
    );
}

#[test]
fn observer_must_be_hurwitz() {
    // s³ + σ1 s² + σ2 s + σ3 with σ1 σ2 = σ3 has roots ±i√σ2 (marginal): refused.
    check(
        &with("[eso]\nsigma = [2.0, 3.0, 6.0]"),
        "eso.sigma",
        "Hurwitz",
    );
    check(
        &with("[eso]\nsigma = [1.0, 2.0, 3.0]"),
        "eso.sigma",
        "Hurwitz",
    );
    Scenario::from_toml(&with("[eso]\nsigma = [2.0, 3.0, 5.9]"), "t.toml").unwrap();
    check(
        &with("[eso]\nsigma = [0.0, 3.0, 1.0]"),
        "eso.sigma[0]",
        "> 0",
    );
    check(&with("[eso]\ndelta = 0.0"), "eso.delta", "> 0");
}

/// Routh-Hurwitz for the cubic against the roots found numerically.
#[test]
fn hurwitz_rule_matches_roots() {
    for (s1, s2, s3) in [
        (50.0, 50.0, 100.0),
        (1.0, 2.0, 3.0),
        (3.0, 3.0, 1.0),
        (0.5, 8.0, 3.9),
    ] {
        let c = nalgebra::Matrix3::new(-s1, -s2, -s3, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
        let stable = c.complex_eigenvalues().iter().all(|z| z.re < 0.0);
        let text = with(&format!("[eso]\nsigma = [{s1:?}, {s2:?}, {s3:?}]"));
        assert_eq!(
            Scenario::from_toml(&text, "t.toml").is_ok(),
            stable,
            "{s1} {s2} {s3}"
        );
    }
}

#[test]
fn controller_cbf_disturbance_loop_faults() {
    check(
        &with("[controller.tsmc]\nalpha = 1.0"),
        "controller.tsmc.alpha",
        "(0, 1)",
    );
    check(
        &with("[controller.tsmc]\nk_s = [1.0, 1.0, 0.0, 1.0]"),
        "controller.tsmc.k_s[2]",
        "> 0",
    );
    check(
        &with("[controller.smc]\nmu2 = [1.0, -1.0, 1.0, 1.0]"),
        "controller.smc.mu2[1]",
        "> 0",
    );
    check(
        &with("[controller.lqr]\nr = 0.0"),
        "controller.lqr.r",
        "> 0",
    );
    check(
        &with("[controller.lmpc]\nhorizon = 0"),
        "controller.lmpc.horizon",
        ">= 1",
    );
    check(&with("[cbf]\nc_eps = -1e-4"), "cbf.c_eps", ">= 0");
    check(&with("[cbf]\nalpha = 0.0"), "cbf.alpha", "> 0");
    check(
        &with("[disturbance]\nsigma = -0.1"),
        "disturbance.sigma",
        ">= 0",
    );
    check(
        &with("[disturbance]\nband_hz = 0.0"),
        "disturbance.band_hz",
        "> 0",
    );
    check(
        &with("[loop]\nrate_hz = 5.0"),
        "loop.rate_hz",
        "[10, 20000]",
    );
    check(
        &with("[loop]\nrate_hz = 30000.0"),
        "loop.rate_hz",
        "[10, 20000]",
    );
    check(
        &with("[loop]\nplant_substeps = 0"),
        "loop.plant_substeps",
        "[1, 1000]",
    );
    check(
        &with("[faults]\ncontroller_timeout_cycles = 0"),
        "faults.controller_timeout_cycles",
        ">= 1",
    );
    check(
        &with("[faults]\non_controller_silent = { swap-to = \"pid\" }"),
        "faults.on_controller_silent",
        "tsmc",
    );
    let ok = with("[faults]\non_controller_silent = { swap-to = \"lqr\" }");
    Scenario::from_toml(&ok, "t.toml").unwrap();
    check(&top("name = \"a b\""), "name", "letters");
}

fn scenarios_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios")
}

#[test]
fn shipped_scenarios_load_and_round_trip() {
    let mut n = 0;
    for entry in std::fs::read_dir(scenarios_dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let s = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
        // Every Table 4.1 model value is written out, not left to defaults.
        let text = std::fs::read_to_string(&path).unwrap();
        let model: toml::Table = toml::from_str::<toml::Table>(&text).unwrap()["model"]
            .as_table()
            .unwrap()
            .clone();
        for key in [
            "radius",
            "fill_height",
            "g",
            "density",
            "viscosity",
            "alpha",
            "w",
            "xi11",
            "zeta_override",
        ] {
            assert!(
                model.contains_key(key),
                "{}: model.{key} not written",
                path.display()
            );
        }
        let back = Scenario::from_toml(&toml::to_string(&s).unwrap(), "back.toml").unwrap();
        assert_eq!(back, s, "{}", path.display());
        n += 1;
    }
    assert!(n >= 4, "{n} scenarios");
}

#[test]
fn shipped_scenarios_match_the_thesis() {
    let load = |f: &str| Scenario::load(scenarios_dir().join(f)).unwrap();
    let t = load("table41.toml");
    assert_eq!(
        (t.goal.x, t.goal.y, t.limits.u_max, t.limits.eta_max),
        (4.0, 3.0, [0.5; 2], 0.0025)
    );
    assert_eq!(
        (t.planner.segments, t.planner.method),
        (200, PlanMethod::TimeOptimal)
    );
    let s41 = load("sec41.toml");
    assert_eq!(
        (s41.goal.x, s41.goal.y, s41.planner.t_f),
        (8.0, 6.0, Some(3.5))
    );
    let s43 = load("sec43.toml");
    assert_eq!((s43.start.y, s43.goal.x, s43.goal.y), (3.0, 10.0, 2.0));
    assert_eq!(
        s43.obstacles,
        vec![Obstacle::Rect {
            x_min: 1.0,
            x_max: 2.0,
            y_min: 1.0,
            y_max: 5.0
        }]
    );
    assert!(s43.disturbance.sigma > 0.0 && !s43.disturbance.mismatch);
    let s44 = load("sec44.toml");
    // The thesis' (3, 0) makes the (2.59)-(2.61) cubic cut the rectangle; the
    // shipped file uses (5, 0), under its centre (see the file's comment).
    assert_eq!(s44.via.map(|v| (v.x, v.y)), Some((5.0, 0.0)));
    assert_eq!(s44.planner.method, PlanMethod::RestToRest);
    assert!(s44.disturbance.sigma > 0.0 && s44.disturbance.mismatch);
    assert_eq!(s44.limits.eta_max, 0.01);
    // Section 4.2: 0 -> 0.8 -> 0 m on x, 1 s each, R = 60 mm, h = 160 / 240 mm,
    // a_max = 8.1 m/s^2, rest-to-rest.
    for (f, h) in [("sec42.toml", 0.16), ("sec42-h240.toml", 0.24)] {
        let s = load(f);
        let goals: Vec<_> = s.moves.iter().map(|m| (m.goal.x, m.goal.y)).collect();
        assert_eq!(goals, [(0.8, 0.0), (0.0, 0.0)], "{f}");
        assert_eq!((s.start.x, s.start.y), (0.0, 0.0), "{f}");
        assert_eq!((s.model.radius, s.model.fill_height), (0.06, h), "{f}");
        assert_eq!(s.limits.u_max, [8.1; 2], "{f}");
        assert_eq!(
            (s.planner.method, s.planner.t_f),
            (PlanMethod::RestToRest, Some(1.0)),
            "{f}"
        );
        // zeta_override is (2.4) for R = 60 mm, written out.
        let p = slosh_model::Params::from_config(&s.model).unwrap();
        assert!((p.zeta1 - p.zeta1_eq24).abs() < 5e-6, "{f}: {p:?}");
    }
}

#[test]
fn the_workspace_is_validated_and_holds_start_goal_and_via() {
    let ws = |x0: f64, x1: f64, y0: f64, y1: f64| {
        with(&format!(
            "[limits]\nworkspace = {{ x_min = {x0}, x_max = {x1}, y_min = {y0}, y_max = {y1} }}"
        ))
    };
    let s = Scenario::from_toml(&ws(-1.0, 11.0, -1.0, 6.0), "t.toml").unwrap();
    assert_eq!(s.limits.workspace.unwrap().y_max, 6.0);
    check(
        &ws(0.0, 0.05, -1.0, 6.0),
        "limits.workspace",
        "wider and taller",
    );
    // The goal (10, 2) with the container's 0.05 m radius needs x_max >= 10.05.
    check(
        &ws(-1.0, 10.02, -1.0, 6.0),
        "goal",
        "outside limits.workspace",
    );
    check(
        &ws(0.01, 11.0, -1.0, 6.0),
        "start",
        "outside limits.workspace",
    );
    check(
        &format!(
            "via = {{ x = 5.0, y = 7.0 }}\n{}",
            ws(-1.0, 11.0, -1.0, 6.0)
        ),
        "via",
        "outside limits.workspace",
    );
    check(
        &with("[limits]\nworkspace = { x_min = -1.0, x_max = 11.0, y_min = -1.0 }"),
        "limits.workspace.y_max",
        "missing",
    );
}

/// Section 4.2's task as moves: 0 -> 0.8 -> 0 m, `goal` left out.
const MOVES: &str = r#"
start = { x = 0.0, y = 0.0 }
[planner]
method = "rest-to-rest"
t_f = 1.0
[[moves]]
goal = { x = 0.8, y = 0.0 }
dwell_s = 0.5
[[moves]]
goal = { x = 0.0, y = 0.0 }
"#;

/// MOVES with each `[[moves]]` entry's body replaced: `bodies[i]` is the
/// text under the i-th `[[moves]]` header.
fn moves(bodies: &[&str]) -> String {
    let mut t = "start = { x = 0.0, y = 0.0 }\n".to_string();
    for b in bodies {
        t.push_str(&format!("[[moves]]\n{b}\n"));
    }
    t
}

#[test]
fn moves_parse_into_phases_and_goal_is_where_the_run_ends() {
    let s = Scenario::from_toml(MOVES, "t.toml").unwrap();
    assert_eq!(s.moves.len(), 2);
    assert_eq!((s.moves[0].goal.x, s.moves[0].dwell_s), (0.8, 0.5));
    assert_eq!(s.moves[1].dwell_s, 0.0, "dwell_s defaults to 0");
    // `goal` left out: the last move's goal.
    assert_eq!((s.goal.x, s.goal.y), (0.0, 0.0));
    let ph = s.phases();
    let ends: Vec<_> = ph
        .iter()
        .map(|(p, d)| (p.start.x, p.goal.x, *d, p.moves.len()))
        .collect();
    assert_eq!(ends, [(0.0, 0.8, 0.5, 0), (0.8, 0.0, 0.0, 0)]);
    // Given, `goal` must be that point (a serialised scenario writes it).
    let given = format!("goal = {{ x = 0.0, y = 0.0 }}\n{MOVES}");
    assert_eq!(Scenario::from_toml(&given, "t.toml").unwrap(), s);
    let back = Scenario::from_toml(&toml::to_string(&s).unwrap(), "back.toml").unwrap();
    assert_eq!(back, s);
    // Without moves nothing changes: one phase, the scenario itself.
    let single = Scenario::from_toml(BASE, "t.toml").unwrap();
    assert!(single.moves.is_empty());
    assert_eq!(single.phases(), vec![(single.clone(), 0.0)]);
    let empty = Scenario::from_toml(&top("moves = []"), "t.toml").unwrap();
    assert_eq!(empty, single);
    assert!(!toml::to_string(&single).unwrap().contains("moves"));
}

#[test]
fn bad_moves_are_refused_naming_the_field() {
    let g = |x: &str| format!("goal = {{ x = {x}, y = 0.0 }}");
    let (a, b) = (g("0.8"), g("0.0"));
    // Parse errors, through serde.
    check(&moves(&["dwell_s = 0.5", &b]), "moves[0].goal", "missing");
    check(
        &moves(&["goal = { x = 0.8 }", &b]),
        "moves[0].goal.y",
        "missing",
    );
    check(
        &moves(&[&format!("{a}\ndwell_s = \"long\""), &b]),
        "moves[0].dwell_s",
        "invalid type",
    );
    check(
        &moves(&[&format!("{a}\ndwell = 0.5"), &b]),
        "moves[0].dwell",
        "unknown field",
    );
    check(
        &format!("{}\nmoves = 3", "start = { x = 0.0, y = 0.0 }"),
        "moves",
        "invalid type",
    );
    // Validation.
    check(
        &moves(&[&format!("{a}\ndwell_s = -0.5"), &b]),
        "moves[0].dwell_s",
        ">= 0",
    );
    check(
        &moves(&[&format!("{a}\ndwell_s = inf"), &b]),
        "moves[0].dwell_s",
        "finite",
    );
    check(
        &moves(&[&a, &format!("{b}\ndwell_s = 1.0")]),
        "moves[1].dwell_s",
        "last move",
    );
    check(&moves(&[&a, &g("nan")]), "moves[1].goal.x", "finite");
    check(
        &moves(&[&g("0.0"), &a]),
        "moves[0].goal",
        "differ from start",
    );
    check(
        &moves(&[&a, &a]),
        "moves[1].goal",
        "differ from moves[0].goal",
    );
    let five: Vec<String> = (1..=5).map(|i| g(&format!("{}.0", i))).collect();
    let five: Vec<&str> = five.iter().map(|s| s.as_str()).collect();
    check(&moves(&five), "moves", "at most 4");
    check(
        &format!("goal = {{ x = 0.8, y = 0.0 }}\n{}", moves(&[&a, &b])),
        "goal",
        "last move's goal",
    );
    check(
        &format!("via = {{ x = 0.4, y = 0.1 }}\n{}", moves(&[&a, &b])),
        "via",
        "not with moves",
    );
    // The moves' goals meet the obstacles and the workspace as start does.
    check(
        &format!(
            "{}[[obstacles]]\nkind = \"circle\"\ncx = 0.8\ncy = 0.5\nr = 0.45\n",
            moves(&[&a, &b])
        ),
        "moves[0].goal",
        "inside obstacles[0]",
    );
    check(
        &format!(
            "{}[limits]\nworkspace = {{ x_min = -0.5, x_max = 0.7, y_min = -0.5, y_max = 0.5 }}\n",
            moves(&[&a, &b])
        ),
        "moves[0].goal",
        "outside limits.workspace",
    );
    // No moves and no goal: the goal is still required.
    check("start = { x = 0.0, y = 0.0 }", "goal", "missing");
}

/// Values inside every type but beyond what the code can do (issue 23.2:
/// each aborted, panicked or hung before): refused in one line.
#[test]
fn values_the_code_cannot_carry_out_are_refused_before_anything_runs() {
    let r2r = "[planner]\nmethod = \"rest-to-rest\"\nt_f = 1e9";
    check(&with(r2r), "planner.t_f", "at most 600 s");
    check(
        &with("[loop]\nsettle_s = 1e300"),
        "loop.settle_s",
        "at most 600 s",
    );
    // The planner process refused it after every process had started.
    check(
        &with("[planner]\nr = 50"),
        "planner.r",
        "must be in 1..=10, got 50",
    );
    check(
        &with("[loop]\nplant_substeps = 1000000000"),
        "loop.plant_substeps",
        "[1, 1000]",
    );
    check(
        &with("[limits]\nu_max = [0.5, 0.5, 0.5]"),
        "limits.u_max",
        "invalid length 3, expected an array of 2 numbers",
    );
    check(
        &with("[limits]\nu_max = [0.5]"),
        "limits.u_max",
        "invalid length 1",
    );
    check(
        &with("[controller.tsmc]\nlambda = [1.0, 1.0, 1.0, 1.0, 1.0]"),
        "controller.tsmc.lambda",
        "expected an array of 4 numbers",
    );
    let many: String = (0..65)
        .map(|i| {
            let x = 20.0 + 2.0 * i as f64;
            format!("[[obstacles]]\nkind = \"rect\"\nx_min = {x}\nx_max = {}\ny_min = 10.0\ny_max = 11.0\n", x + 1.0)
        })
        .collect();
    check(&with(&many), "obstacles", "at most 64 obstacles, got 66");
    // A huge file is refused before it is read whole.
    let dir = std::env::temp_dir().join(format!("slosh-big-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let big = dir.join("big.toml");
    let mut text = with("");
    text.push_str(&format!("# {}\n", "x".repeat(2 << 20)));
    std::fs::write(&big, text).unwrap();
    let e = Scenario::load(&big).unwrap_err();
    assert_eq!(e.field, "(file)", "{e}");
    assert!(e.reason.contains("larger than 1024 KiB"), "{e}");
    let e = Scenario::load(std::path::Path::new("/dev/zero")).unwrap_err();
    assert!(e.reason.contains("larger than 1024 KiB"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_huge_or_tiny_number_is_shown_in_exponent_form() {
    let e = err(&with("[limits]\nu_max = [0.5, 0.5]\neta_max = 1e300"));
    let line = e.to_string();
    assert!(line.ends_with("got 1e300"), "{line}");
    let e = err(&with("[loop]\nsettle_s = -1e-300"));
    assert!(e.to_string().ends_with("got -1e-300"), "{e}");
    // Short ones are left as written.
    assert_eq!(
        slosh_scenario::short_numbers("got 0.0925 m at 12 s"),
        "got 0.0925 m at 12 s"
    );
}
