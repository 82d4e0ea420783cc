//! Replanning in the running stack: scheduled (`slosh run --retarget`,
//! deterministic, equal to the in-process loop) and live (`slosh retarget`
//! while the realtime loop runs). Judged on where the container ends.

use std::process::{Command, Output};
use std::time::Duration;

use serde_json::Value;
use slosh_control::{sim, CbfForm, Law};
use slosh_integration::*;
use slosh_plan::replan::{plan_retargets, Retarget};
use slosh_reference::Schedule;
use slosh_scenario::Scenario;

fn sec43() -> String {
    scenario("sec43").display().to_string()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn distance_to(v: &Value, goal: [f64; 2]) -> f64 {
    (f(&v["x_final"][2]) - goal[0]).hypot(f(&v["x_final"][3]) - goal[1])
}

fn read(out: &std::path::Path, name: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(out.join(name)).unwrap()).unwrap()
}

#[test]
fn a_scheduled_retarget_in_lockstep_equals_the_in_process_loop() {
    let _serial = serial();
    let run = run_name("rtls");
    let out = scratch("rtls");
    let r = slosh_run_json(
        &[
            &sec43(),
            "--mode",
            "lockstep",
            "--retarget",
            "9,4@3",
            "--run",
            &run,
            "--out",
            &out.display().to_string(),
            "--json",
        ],
        Duration::from_secs(180),
    );
    let s = Scenario::load(scenario("sec43")).unwrap();
    let plan = slosh_plan::plan_scenario(&s).unwrap();
    let rt: Retarget = "9,4@3".parse().unwrap();
    let (plans, _) = plan_retargets(&s, &plan.trajectory, 1e-3, &[rt]);
    let mut schedule = Schedule::new(plan.trajectory);
    for p in plans {
        schedule.offer(p.trajectory, 0.0).unwrap();
    }
    let g = sim::run(
        &s,
        &schedule,
        Law::Tsmc,
        Some(CbfForm::ClosedForm),
        s.disturbance.seed,
    )
    .unwrap();
    for i in 0..8 {
        assert_eq!(
            f(&r["x_final"][i]).to_bits(),
            g.x_final[i].to_bits(),
            "x_final[{i}]"
        );
    }
    assert_eq!(r["cycles"].as_u64(), Some(g.steps as u64));
    // Deterministic: the new goal within 2 mm (20 mm is realtime's tolerance).
    let d = distance_to(&r, [9.0, 4.0]);
    assert!(d <= 2e-3, "{d} m from the new goal");
    let rp = &r["replans"][0];
    assert_eq!(rp["accepted"], true);
    let k = rp["switch_cycle"].as_u64().unwrap();
    assert!((3000..3200).contains(&k), "switch cycle {k}");
    // Every stage took the replan, none late.
    for p in ["plant.json", "safety.json", "controller-1.json"] {
        let st = read(&out, p);
        assert_eq!(st["plans"]["replans"], 1, "{p}: {}", st["plans"]);
        assert_eq!(st["plans"]["late"], 0, "{p}");
    }
}

/// `slosh retarget --run RUN --json ARGS` (it waits for a run that is
/// still starting).
fn retarget(run: &str, args: &[&str]) -> Output {
    Command::new(bin("slosh"))
        .args(["retarget", "--run", run, "--json"])
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn a_live_retarget_mid_move_ends_at_the_new_goal_and_bad_ones_leave_the_plan() {
    let _serial = serial();
    let run = run_name("rtlive");
    let out = scratch("rtlive");
    let child = spawn_slosh_run(&[
        &sec43(),
        "--run",
        &run,
        "--out",
        &out.display().to_string(),
        "--json",
    ]);
    // Refused, the old plan goes on: a goal inside the obstacle, and a lead
    // shorter than the planner's 20 ms guard.
    let inside = retarget(&run, &["--goal", "1.5,3"]);
    assert_eq!(inside.status.code(), Some(3), "{inside:?}");
    let v: Value = serde_json::from_slice(&inside.stdout).unwrap();
    assert_eq!(v["accepted"], false);
    assert!(
        v["reason"]
            .as_str()
            .unwrap()
            .contains("goal inside obstacle"),
        "{v}"
    );
    // The loop is running by now (START follows READY within 0.1 s).
    std::thread::sleep(Duration::from_millis(1500));
    let late = retarget(&run, &["--goal", "9,4", "--lead", "0.001"]);
    assert_eq!(late.status.code(), Some(3));
    let v: Value = serde_json::from_slice(&late.stdout).unwrap();
    assert!(v["reason"].as_str().unwrap().starts_with("late"), "{v}");
    let accept = |args: &[&str]| -> Value {
        let o = retarget(&run, args);
        assert_eq!(
            o.status.code(),
            Some(0),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        serde_json::from_slice(&o.stdout).unwrap()
    };
    // Taken while the container moves: a replan pending 4 s ahead, then
    // one switching before it, which replaces it (the run must not end
    // at (6, 6)).
    let far = accept(&["--goal", "6,6", "--lead", "4"]);
    let v = accept(&["--goal", "9,4"]);
    let t_s = f(&v["t_s"]);
    assert!(t_s < f(&far["t_s"]), "{v} switches after {far}");
    // Once (9, 4) is in force (its switch is at most a segment after 1 s
    // from the request): a replan pending 2 s ahead, cancelled. The run
    // must not end at (7, 1); a second cancel finds nothing pending.
    std::thread::sleep(Duration::from_millis(1300));
    let dropped = accept(&["--goal", "7,1", "--lead", "2"]);
    let cancel = accept(&["--cancel"]);
    assert_eq!(cancel["cancel"], true);
    assert_eq!(f(&cancel["t_s"]), f(&dropped["t_s"]), "{cancel}");
    assert_eq!(cancel["goal"], serde_json::json!([9.0, 4.0]), "{cancel}");
    let again = retarget(&run, &["--cancel"]);
    assert_eq!(again.status.code(), Some(3), "{again:?}");
    let v: Value = serde_json::from_slice(&again.stdout).unwrap();
    assert_eq!(v["reason"], "no replan is pending", "{v}");

    let o = wait_output(child, Duration::from_secs(120), "slosh run");
    let r = finished(&o, &[]).expect("run JSON");
    assert!(t_s < f(&r["t_f"]) - 2.0, "switch at {t_s} s: not mid-move");
    assert!(
        distance_to(&r, [9.0, 4.0]) <= 0.020,
        "x_final {}",
        r["x_final"]
    );
    assert!(f(&r["max_eta"]) <= f(&r["eta_max"]));
    let replans = r["replans"].as_array().unwrap();
    let accepted: Vec<&Value> = replans.iter().filter(|p| p["accepted"] == true).collect();
    // inside, late, (6,6), (9,4), (7,1), the cancel and the refused cancel.
    assert_eq!((replans.len(), accepted.len()), (7, 4), "{replans:?}");
    assert!(
        accepted.iter().all(|p| f(&p["latency_ms"]) > 0.0),
        "{accepted:?}"
    );
    for p in ["plant.json", "safety.json", "controller-1.json"] {
        let plans = &read(&out, p)["plans"];
        assert_eq!(
            (&plans["replans"], &plans["cancels"], &plans["late"]),
            (&3.into(), &1.into(), &0.into()),
            "{p}"
        );
    }
}

#[test]
fn a_held_run_takes_a_new_move_after_the_first_ended_and_stops_on_sigint() {
    let _serial = serial();
    let run = run_name("hold");
    let out = scratch("hold");
    let scenario = Scenario::load(sec43()).unwrap();
    let first_t_f = slosh_plan::plan_scenario(&scenario).unwrap().t_f;
    // Without --hold the run would have ended here.
    let first_end = first_t_f + scenario.loop_.settle_s;
    let child = spawn_slosh_run(&[
        &sec43(),
        "--hold",
        "--run",
        &run,
        "--out",
        &out.display().to_string(),
        "--json",
    ]);
    let pid = child.id() as i32;
    // Wait for the loop (a probe answers once the run holds its lock), then
    // past the first move's end and settling: the container rests at the goal.
    let probe = retarget(&run, &["--goal", "1.5,3"]);
    assert_eq!(probe.status.code(), Some(3), "{probe:?}");
    std::thread::sleep(Duration::from_secs_f64(first_end + 1.5));
    assert!(child_alive(pid), "a held run must outlive its first move");
    let ok = retarget(&run, &["--goal", "9,3"]);
    assert_eq!(
        ok.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let v: Value = serde_json::from_slice(&ok.stdout).unwrap();
    let (t_s, t_end) = (f(&v["t_s"]), f(&v["t_end"]));
    assert!(
        t_s > first_end,
        "the new move starts after the first ended ({t_s} s)"
    );
    // The answer comes about one lead before t_s: wait for the new move's
    // end plus settling, then stop the service as systemd would.
    std::thread::sleep(Duration::from_secs_f64(t_end - t_s + 3.0));
    // SAFETY: plain kill(2) of our own child.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGINT) }, 0);
    let o = wait_output(child, Duration::from_secs(30), "slosh run --hold");
    let r = finished(&o, &[]).expect("run JSON");
    assert!(
        distance_to(&r, [9.0, 3.0]) <= 0.020,
        "x_final {}",
        r["x_final"]
    );
    assert!(f(&r["max_eta"]) <= f(&r["eta_max"]));
    assert!(f(&r["final_error"]) <= 0.020, "{}", r["final_error"]);
    let replans = r["replans"].as_array().unwrap();
    assert_eq!(
        replans.iter().filter(|p| p["accepted"] == true).count(),
        1,
        "{replans:?}"
    );
    // The loop ran past both moves: it was held, not ended by the plan.
    assert!(f(&r["cycles"]) / 1000.0 > t_end, "{} cycles", r["cycles"]);
}

fn child_alive(pid: i32) -> bool {
    // SAFETY: signal 0 only checks that the process exists.
    let exists = unsafe { libc::kill(pid, 0) } == 0;
    let zombie = std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| s.contains(") Z "))
        .unwrap_or(true);
    exists && !zombie
}
