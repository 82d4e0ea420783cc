//! Obstacles and the workspace: malformed, overlapping the task, and the
//! points that must lie outside them.

use super::*;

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
