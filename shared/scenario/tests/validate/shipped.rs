//! The shipped scenarios load, round-trip and match the thesis.

use super::*;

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
    // a_max = 8.1 m/s², rest-to-rest.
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
