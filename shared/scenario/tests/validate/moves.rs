//! Moves: phases parsed, the goal where the run ends, bad moves named.

use super::*;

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
