//! `slosh sim --retarget X,Y@T[;obstacle…]`: a replan during the move, planned
//! from the reference state at the switch. Judged on where the container
//! ends, its sloshing, and the path against every obstacle.

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

fn scenario(name: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join(format!("../../deploy/scenarios/{name}.toml"))
        .display()
        .to_string()
}

fn sim(args: &[&str]) -> (Output, Value) {
    let o = Command::new(env!("CARGO_BIN_EXE_slosh"))
        .args(["sim", &scenario("sec43"), "--controller", "tsmc", "--json"])
        .args(args)
        .output()
        .expect("run slosh sim");
    let v = serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stderr)));
    (o, v)
}

fn distance_to(v: &Value, goal: [f64; 2]) -> f64 {
    let x = v["x_final"].as_array().unwrap();
    let (x0, y0) = (x[2].as_f64().unwrap(), x[3].as_f64().unwrap());
    (x0 - goal[0]).hypot(y0 - goal[1])
}

#[test]
fn a_new_goal_at_3_s_and_at_6_s_is_reached_within_limits() {
    for at in ["3", "6"] {
        let (o, v) = sim(&["--retarget", &format!("9,4@{at}")]);
        assert_eq!(o.status.code(), Some(0), "{v}");
        let r = &v["replans"][0];
        assert_eq!(r["accepted"], true, "{r}");
        let ts = r["t_s"].as_f64().unwrap();
        assert!(ts >= at.parse::<f64>().unwrap(), "{r}");
        let d = distance_to(&v, [9.0, 4.0]);
        assert!(d <= 0.020, "ended {d} m from the new goal");
        assert!(v["max_eta"].as_f64().unwrap() <= v["eta_max"].as_f64().unwrap());
        assert!(v["t_end"].as_f64().unwrap() > ts);
    }
}

#[test]
fn a_wall_across_the_old_path_is_avoided_by_the_container() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("run.csv");
    // sec43's plan passes below the rectangle and crosses x = 6.1 at y ≈ −0.45.
    let (o, v) = sim(&[
        "--retarget",
        "10,2@3;rect:6,6.2,-1.5,0.5",
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{v}");
    assert!(distance_to(&v, [10.0, 2.0]) <= 0.020);
    // R + planner.margin = 0.1 m; the container follows its plan to far
    // better than the 10 mm kept in hand here.
    let grow = 0.05 + 0.05 - 0.01;
    let mut rd = csv::Reader::from_path(&csv).unwrap();
    let h = rd.headers().unwrap().clone();
    let col = |n: &str| h.iter().position(|c| c == n).unwrap();
    let (ix, iy) = (col("x0"), col("y0"));
    let mut crossed_before = false;
    for rec in rd.records() {
        let rec = rec.unwrap();
        let (x, y): (f64, f64) = (rec[ix].parse().unwrap(), rec[iy].parse().unwrap());
        for (x0, x1, y0, y1) in [(6.0, 6.2, -1.5, 0.5), (1.0, 2.0, 1.0, 5.0)] {
            let dx = (x0 - x).max(x - x1).max(0.0);
            let dy = (y0 - y).max(y - y1).max(0.0);
            assert!(dx.hypot(dy) > grow, "container at ({x}, {y}) too close");
        }
        crossed_before |= (6.0..6.2).contains(&x);
    }
    assert!(crossed_before, "the container went past the wall");
    // Without the replan the container goes through where the wall is.
    let plain_csv = dir.path().join("plain.csv");
    let (_, plain) = sim(&["--out", plain_csv.to_str().unwrap()]);
    assert_eq!(plain["replans"].as_array().map(Vec::len), Some(0));
    let mut rd = csv::Reader::from_path(&plain_csv).unwrap();
    let through = rd.records().any(|r| {
        let r = r.unwrap();
        let (x, y): (f64, f64) = (r[ix].parse().unwrap(), r[iy].parse().unwrap());
        (6.0..6.2).contains(&x) && (-1.5..0.5).contains(&y)
    });
    assert!(through, "the wall is not across the old path");
}

#[test]
fn a_replan_that_cannot_be_planned_leaves_the_old_plan_and_exits_3() {
    // The new goal lies inside the obstacle: refused, the move goes on.
    let (o, v) = sim(&["--retarget", "1.5,3@3"]);
    assert_eq!(o.status.code(), Some(3), "{v}");
    let kinds: Vec<&str> = v["violations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["kind"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["replan"]);
    assert!(v["replans"][0]["reason"]
        .as_str()
        .unwrap()
        .contains("goal inside obstacle"));
    assert!(distance_to(&v, [10.0, 2.0]) <= 0.020);
}

#[test]
fn a_bad_retarget_is_refused_naming_the_flag() {
    let o = Command::new(env!("CARGO_BIN_EXE_slosh"))
        .args(["sim", &scenario("sec43"), "--controller", "tsmc"])
        .args(["--retarget", "9,4@soon"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("--retarget") && e.contains("not a number"),
        "{e}"
    );
}
