//! Injected controller faults: vetoed, counted, fallen back from, and the
//! silence policies.

use super::*;

#[test]
fn every_injection_is_vetoed_counted_and_never_reaches_the_plant() {
    let _serial = serial();
    let run = run_name("inj");
    let out = scratch("inj");
    let out_s = out.display().to_string();
    let r = slosh_run_json(
        &[
            &sec43(),
            "--mode",
            "lockstep",
            "--cbf",
            "closed-form",
            "--run",
            &run,
            "--out",
            &out_s,
            "--inject",
            "nan@2000+40",
            "--inject",
            "huge@3000+30",
            "--inject",
            "stale@4000+20",
            "--json",
        ],
        Duration::from_secs(180),
    );
    let v = &r["vetoes_by_reason"];
    eprintln!("vetoes {v}");
    assert_eq!(v["non_finite"].as_u64(), Some(40));
    assert_eq!(v["out_of_bounds"].as_u64(), Some(30));
    assert_eq!(v["stale"].as_u64(), Some(20));
    assert!(r["fallback_cycles"].as_u64().unwrap() >= 90);
    assert_eq!(r["plant_non_finite_received"].as_u64(), Some(0));
    assert_eq!(r["plant_beyond_bound_received"].as_u64(), Some(0));
    let u_hard = 4.0 * 0.5;
    assert!(f(&r["max_abs_u_applied"]) <= u_hard);
    assert!(f(&r["max_eta"]) <= f(&r["eta_max"]));
}

/// Stale commands are vetoed and counted as the stack's; a controller
/// gone silent is replaced by the fallback, then restarted by policy.
#[test]
fn stale_then_silent_controller_falls_back_and_is_restarted() {
    let _serial = serial();
    let run = run_name("sil");
    let out = scratch("sil");
    let out_s = out.display().to_string();
    let r = slosh_run_json(
        &[
            &sec43(),
            "--cbf",
            "closed-form",
            "--run",
            &run,
            "--out",
            &out_s,
            "--no-probe",
            "--inject",
            "stale@1000+10",
            "--inject",
            "stale@1500+10",
            "--inject",
            "silent@2500",
            "--duration",
            "8",
            "--json",
        ],
        Duration::from_secs(120),
    );
    // The injected stale commands are the stack's, also when the canary
    // was late elsewhere in the run: a stale veto is excused only inside
    // the machine's own stalls (two windows of 10, so one stall cannot
    // cover both).
    let stale = r["vetoes_by_reason"]["stale"].as_u64().unwrap();
    let stale_stack = r["stale_stack"].as_u64().expect("a canary ran");
    assert!(stale >= 20, "stale vetoes {stale}");
    assert!(
        stale_stack >= 10,
        "{stale_stack} of {stale} stale vetoes the stack's (canary {})",
        r["canary_us"]
    );
    assert!(r["vetoes_by_reason"]["missing"].as_u64().unwrap() >= 5);
    assert!(r["fallback_cycles"].as_u64().unwrap() >= 5);
    let alarms = r["alarms"].as_array().unwrap();
    assert!(
        alarms
            .iter()
            .any(|a| a["text"].as_str().unwrap_or("").contains("silent")),
        "{alarms:?}"
    );
    // Policy restart: a new TSMC took over.
    let swaps = r["swaps"].as_array().unwrap();
    assert!(
        swaps
            .iter()
            .any(|s| s["outcome"] == "switched" && s["to"] == "tsmc"),
        "{swaps:?}"
    );
    assert!(f(&r["max_eta"]) <= f(&r["eta_max"]));
}

/// One lost SMC command (SMC chatters ±1 m/s² from cycle to cycle): the
/// fallback drives that cycle, SMC resumes from the averaged input without
/// a bias, and the move ends on the goal with the CBF never braking. In
/// lockstep it is deterministic; before the averaged resume it ended 71 mm
/// off (the realtime swap test's 85-354 mm after a single missed cycle).
#[test]
fn one_lost_smc_command_leaves_the_move_on_target() {
    let _serial = serial();
    let run = run_name("lost1");
    let out = scratch("lost1");
    let out_s = out.display().to_string();
    let r = slosh_run_json(
        &[
            &sec43(),
            "--mode",
            "lockstep",
            "--controller",
            "smc",
            "--run",
            &run,
            "--out",
            &out_s,
            "--inject",
            "silent@3000+1",
            "--json",
        ],
        Duration::from_secs(120),
    );
    assert_eq!(
        r["vetoes_by_reason"]["missing"], 1,
        "{}",
        r["vetoes_by_reason"]
    );
    assert_eq!(r["fallback_cycles"], 1);
    assert_eq!(r["vetoes_by_reason"]["cbf_modified"], 0);
    assert_move_as_good_as_without_faults(&r);
    // Deterministic: within 2 mm (20 mm is realtime's tolerance).
    assert!(f(&r["final_error"]) <= 2e-3, "{}", r["final_error"]);
}

#[test]
fn policy_swap_to_and_stop_act_on_a_silent_controller() {
    let _serial = serial();
    // swap-to: a TSMC takes over from the silent LQR.
    let scn = sec43_with_policy("pswap", "{ swap-to = \"tsmc\" }");
    let (run, out) = (run_name("pswap"), scratch("pswap"));
    let r = slosh_run_json(
        &[
            &scn,
            "--controller",
            "lqr",
            "--cbf",
            "closed-form",
            "--run",
            &run,
            "--out",
            &out.display().to_string(),
            "--no-probe",
            "--inject",
            "silent@2500",
            "--duration",
            "8",
            "--json",
        ],
        Duration::from_secs(120),
    );
    let swaps = r["swaps"].as_array().unwrap();
    assert!(
        swaps
            .iter()
            .any(|s| s["from"] == "lqr" && s["to"] == "tsmc" && s["outcome"] == "switched"),
        "{swaps:?}"
    );
    assert!(f(&r["max_eta"]) <= f(&r["eta_max"]));
    // stop: the silent controller is stopped; the CBF-filtered fallback
    // brakes the container to rest and keeps it there.
    let scn = sec43_with_policy("pstop", "\"stop\"");
    let (run, out) = (run_name("pstop"), scratch("pstop"));
    let r = slosh_run_json(
        &[
            &scn,
            "--cbf",
            "closed-form",
            "--run",
            &run,
            "--out",
            &out.display().to_string(),
            "--no-probe",
            "--inject",
            "silent@2500",
            "--duration",
            "9",
            "--json",
        ],
        Duration::from_secs(120),
    );
    assert!(r["swaps"].as_array().unwrap().is_empty());
    assert!(
        r["fallback_cycles"].as_u64().unwrap() >= 5000,
        "{}",
        r["fallback_cycles"]
    );
    let v = r["v_final"].as_array().unwrap();
    assert!(
        f(&v[0]).abs() < 0.02 && f(&v[1]).abs() < 0.02,
        "at rest: {v:?}"
    );
    assert!(f(&r["max_eta"]) <= f(&r["eta_max"]));
}
