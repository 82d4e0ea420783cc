//! Live swap, veto, watchdogs and crash cleanliness with the real processes
//! (`cargo build --workspace` first). No wall-clock assertions: deadline
//! misses are reported, not asserted.
//!
//! Long (~700 lines) because each fault of DESIGN.md's model is one test
//! with its own run and its own outcome assertions; the shared set-up lives
//! in tests/lib.rs.

use std::time::Duration;

use serde_json::Value;
use slosh_integration::*;

fn sec43() -> String {
    scenario("sec43").display().to_string()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Bound on |Δu| at a switch (m/s²). During warm-up the shadow sends
/// u = u_{k−1} (the newest Actuation it saw) and is refused only if its
/// law's own output is not finite; the gate applies the shadow's command at the switch, so
/// |Δu| = |CBF(u_{k−1}) − u_{k−1}| = 0 while the CBF is inactive. If
/// Actuation{k−1} reached the shadow late (realtime), it sent u_{k−2} and
/// |Δu| ≤ |u_{k−1} − u_{k−2}|, one period's change of a smooth law
/// (≲ 1e-2 m/s² here). After the switch the law's offset to u_{k−1} fades
/// with τ = 50 ms (init_bumpless at activation), so u stays continuous.
const DU_BOUND: f64 = 0.05;

#[test]
fn swap_tsmc_lmpc_or_lqr_smc_realtime_switches_bumplessly() {
    let _serial = serial();
    let run = run_name("swap");
    let out = scratch("swap");
    let out_s = out.display().to_string();
    // LMPC holds 1 kHz in the release build (compute p99 ~320 µs, measured)
    // but not in the debug build (p99 6.7 ms): there LQR is the middle law.
    let middle = if cfg!(debug_assertions) {
        "lqr"
    } else {
        "lmpc"
    };
    let swap1 = format!("{middle}@3");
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
            "--swap",
            &swap1,
            "--swap",
            "smc@6",
            "--json",
        ],
        Duration::from_secs(120),
    );
    let swaps = r["swaps"].as_array().expect("swaps");
    eprintln!(
        "swaps {swaps:?} deadline misses {} (stack {})",
        r["deadline_misses"], r["misses_stack"]
    );
    let got: Vec<(&str, &str, &str)> = swaps
        .iter()
        .map(|s| {
            (
                s["from"].as_str().unwrap(),
                s["to"].as_str().unwrap(),
                s["outcome"].as_str().unwrap(),
            )
        })
        .collect();
    // Any further entry can only be a policy restart (same law) after a
    // hiccup of the noisy VM.
    assert_eq!(
        got[..2.min(got.len())],
        [("tsmc", middle, "switched"), (middle, "smc", "switched")]
    );
    assert!(got[2..].iter().all(|(a, b, _)| a == b), "{got:?}");
    for s in swaps {
        assert!(f(&s["du"]) < DU_BOUND, "|du| at the switch: {s}");
        assert!(s["cycle"].as_u64().unwrap() >= 3000);
    }
    assert_move_as_good_as_without_faults(&r);
    assert!(f(&r["max_abs_u_applied"]) <= 2.0 + 1e-12);
    assert!(r["shm_leftovers"].as_array().unwrap().is_empty());
    // The LMPC's solver record reaches the run's JSON (from its report).
    if middle == "lmpc" {
        let solves = r["lmpc_solves"].as_u64().expect("lmpc_solves");
        assert!(
            solves >= 3000,
            "LMPC ran from its warm-up at ~3 s to 6 s: {solves}"
        );
        assert!(r["lmpc_failures"].as_u64().unwrap() <= solves);
        assert!(r["slack_cycles"].as_u64().unwrap() <= solves);
    }
}

/// What a swap or a restart must leave: the move completed on target
/// (final error ≤ 20 mm as the issue asks; bench/scripts/swap_kill.py
/// measures ≤ 2.2 mm over 30 runs, but one two-swap test run ended beyond
/// 5 mm, not yet explained), η̄ within its limit, no plant safe stop, and no
/// command that arrived too late unless the machine itself stalled then
/// (this VM loses its CPUs for 10-250 ms now and then; then every process
/// is late and the canary shows it: `stale_stack` counts the others).
/// Until the launcher `child` has started its safety filter.
fn wait_for_safety(child: &std::process::Child) {
    let t0 = std::time::Instant::now();
    while !children_of(child.id())
        .iter()
        .any(|p| exe_name(*p).as_deref() == Some("slosh-safety"))
    {
        assert!(t0.elapsed() < Duration::from_secs(60), "no slosh-safety");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn assert_move_as_good_as_without_faults(r: &Value) {
    assert!(
        f(&r["final_error"]) <= 0.02,
        "final error {} m; swaps {} alarms {}",
        r["final_error"],
        r["swaps"],
        r["alarms"]
    );
    assert!(f(&r["max_eta"]) <= f(&r["eta_max"]), "eta {}", r["max_eta"]);
    assert!(
        r["safe_stop_from"].is_null(),
        "plant safe stop at {}",
        r["safe_stop_from"]
    );
    // A swap or a restart costs the loop no deadline of its own: at most
    // what this VM's own stalls leave attributed to the stack.
    let stack = r["misses_stack"].as_u64().unwrap_or(0);
    assert!(
        stack <= 2 * STACK_MISS_NOISE,
        "{stack} stack-attributed misses"
    );
    // A stale command is excused only where the machine itself stalled:
    // the launcher attributes each stale veto as it does a deadline miss
    // (the canary late within the two periods the command aged).
    // (No canary in lockstep: no stale veto at all.)
    let stale_stack = r["stale_stack"]
        .as_u64()
        .unwrap_or_else(|| r["vetoes_by_reason"]["stale"].as_u64().unwrap());
    assert!(
        stale_stack == 0,
        "{stale_stack} stale vetoes while the canary was on time: {} (misses stack {}, machine {})",
        r["vetoes_by_reason"],
        r["misses_stack"],
        r["misses_machine"]
    );
}

#[test]
fn two_slosh_swap_requests_mid_move_end_on_target() {
    let _serial = serial();
    let run = run_name("swap2");
    let out = scratch("swap2");
    let out_s = out.display().to_string();
    let middle = if cfg!(debug_assertions) {
        "lqr"
    } else {
        "lmpc"
    };
    let child = spawn_slosh_run(&[
        &sec43(),
        "--cbf",
        "closed-form",
        "--run",
        &run,
        "--out",
        &out_s,
        "--no-probe",
        "--json",
    ]);
    wait_for_safety(&child);
    let swap = |to: &str| {
        let o = std::process::Command::new(bin("slosh"))
            .args(["swap", "--run", &run, "--to", to, "--json"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(o.status.success(), "swap to {to}: {err}");
        let v: Value = serde_json::from_slice(&o.stdout).expect("json");
        assert_eq!(v["outcome"], "switched", "{v}");
        assert_eq!(
            (
                v["schema"].as_u64(),
                v["violations"].as_array().map(Vec::len)
            ),
            (Some(1), Some(0)),
            "{v}"
        );
        v
    };
    std::thread::sleep(Duration::from_secs(3));
    swap(middle);
    std::thread::sleep(Duration::from_secs(2));
    swap("smc");
    let o = wait_output(child, Duration::from_secs(120), "slosh run");
    let r = finished(&o, &[]).expect("json");
    let to: Vec<&str> = r["swaps"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["outcome"] == "switched")
        .map(|s| s["to"].as_str().unwrap())
        .collect();
    assert_eq!(to, [middle, "smc"], "{}", r["swaps"]);
    assert_move_as_good_as_without_faults(&r);
}

#[test]
fn twenty_swap_requests_at_once_take_turns_and_the_move_ends_on_target() {
    // Before: 17 of 20 failed with iceoryx2's ExceedsMaxSupported... (exit 1).
    let _serial = serial();
    let run = run_name("swap20");
    let out = scratch("swap20");
    let out_s = out.display().to_string();
    let child = spawn_slosh_run(&[
        &sec43(),
        "--run",
        &run,
        "--out",
        &out_s,
        "--no-probe",
        "--duration",
        "30",
        "--json",
    ]);
    wait_for_safety(&child);
    std::thread::sleep(Duration::from_secs(3));
    let tools: Vec<_> = (0..20)
        .map(|i| {
            let to = if i % 2 == 0 { "lqr" } else { "smc" };
            std::process::Command::new(bin("slosh"))
                .args(["swap", "--run", &run, "--to", to, "--json"])
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let mut switched = 0;
    for t in tools {
        let o = t.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        match o.status.code() {
            Some(0) => {
                let v: Value = serde_json::from_slice(&o.stdout).expect("json");
                assert_eq!(v["outcome"], "switched", "{v}");
                switched += 1;
            }
            // Refused: with one line saying why.
            Some(3) => assert_eq!(err.trim().lines().count(), 1, "{err}"),
            c => panic!("swap exit {c:?}: {err}"),
        }
    }
    let o = wait_output(child, Duration::from_secs(120), "slosh run");
    let r = finished(&o, &[]).expect("json");
    let done = r["swaps"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["outcome"] == "switched")
        .count();
    assert_eq!(done, switched, "{}", r["swaps"]);
    assert!(switched >= 10, "{switched} of 20 switched");
    assert_move_as_good_as_without_faults(&r);
}

#[test]
fn a_refused_swap_leaves_the_old_controller_active() {
    let _serial = serial();
    let run = run_name("refuse");
    let out = scratch("refuse");
    let out_s = out.display().to_string();
    // The new SMC's law output is NaN from its first command (injected):
    // its warm-up fails at once.
    let r = slosh_run_json(
        &[
            &sec43(),
            "--no-probe",
            "--cbf",
            "closed-form",
            "--run",
            &run,
            "--out",
            &out_s,
            "--swap",
            "smc@3",
            "--inject-swap",
            "nan@0",
            "--json",
        ],
        Duration::from_secs(180),
    );
    let swaps = r["swaps"].as_array().unwrap();
    assert_eq!(swaps.len(), 1, "{swaps:?}");
    assert_eq!(swaps[0]["outcome"], "refused_invalid");
    assert_eq!(
        (swaps[0]["from"].as_str(), swaps[0]["to"].as_str()),
        (Some("tsmc"), Some("smc"))
    );
    // The shadow's commands were never applied: TSMC drove to the end and
    // reached the goal as it does alone. (Realtime: a release lockstep run
    // ends before a shadow process is up; the lockstep equality with the
    // in-process loop is tests/stack.rs'.)
    assert_eq!(r["active_last"].as_u64(), Some(1));
    assert!(
        f(&r["final_error"]) < 1e-3,
        "final error {}",
        r["final_error"]
    );
    assert!(f(&r["max_eta"]) <= f(&r["eta_max"]));
    // The shadow's invalid commands were judged as a shadow's, not vetoed
    // as the active controller's.
    let v = &r["vetoes_by_reason"];
    assert_eq!(
        (v["non_finite"].as_u64(), v["out_of_bounds"].as_u64()),
        (Some(0), Some(0))
    );
}

#[test]
fn slosh_swap_talks_to_the_running_launcher() {
    let _serial = serial();
    let run = run_name("cli");
    let out = scratch("cli");
    let out_s = out.display().to_string();
    // Not running within --timeout: a clear refusal.
    let t0 = std::time::Instant::now();
    let o = std::process::Command::new(bin("slosh"))
        .args(["swap", "--run", &run, "--to", "lqr", "--timeout", "0.5"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not running (waited 0.5 s"));
    assert!(t0.elapsed() >= Duration::from_millis(500), "did not wait");
    let child = spawn_slosh_run(&[
        &sec43(),
        "--cbf",
        "closed-form",
        "--run",
        &run,
        "--out",
        &out_s,
        "--no-probe",
        "--duration",
        "8",
        "--record",
        &out.join("cli.slog").display().to_string(),
        "--json",
    ]);
    wait_for_safety(&child);
    std::thread::sleep(Duration::from_secs(3));
    // `slosh status` and `slosh ps` see the run as its launcher does.
    let st = status_of(&run);
    assert_eq!(
        (st["active_law"].as_str(), st["active_id"].as_u64()),
        (Some("tsmc"), Some(1)),
        "{st}"
    );
    assert_eq!(st["mode"], "realtime");
    let up: Vec<&str> = st["processes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["running"] == true)
        .filter_map(|p| p["name"].as_str())
        .collect();
    for name in ["planner", "plant", "eso", "controller", "safety"] {
        assert!(up.contains(&name), "{name} not running: {st}");
    }
    assert!(st["cycle"].as_u64().unwrap() > 1000, "{st}");
    let o = std::process::Command::new(bin("slosh"))
        .args(["ps", "--json"])
        .output()
        .unwrap();
    let ps: Value = serde_json::from_slice(&o.stdout).expect("ps json");
    assert!(
        ps["runs"]
            .as_array()
            .unwrap()
            .iter()
            .any(|r| r["run"] == run.as_str()),
        "{ps}"
    );
    // A swap whose new controller dies before it switches is answered at
    // once with the reason (it was answered only at --timeout, 20 s here).
    let swap = std::process::Command::new(bin("slosh"))
        .args([
            "swap",
            "--run",
            &run,
            "--to",
            "lmpc",
            "--json",
            "--timeout",
            "20",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    let shadow = loop {
        let is_shadow = |p: &u32| {
            std::fs::read(format!("/proc/{p}/cmdline"))
                .is_ok_and(|c| c.windows(7).any(|w| w == b"--id\x002\x00"))
        };
        if let Some(p) = children_of(child.id()).into_iter().find(is_shadow) {
            break p;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "no shadow started");
        std::thread::sleep(Duration::from_millis(2));
    };
    assert_eq!(exe_name(shadow).as_deref(), Some("slosh-controller"));
    unsafe { libc::kill(shadow as i32, libc::SIGKILL) };
    let o = wait_output(swap, Duration::from_secs(30), "slosh swap");
    assert!(
        t0.elapsed() < Duration::from_secs(10),
        "answered at its timeout"
    );
    assert_eq!(o.status.code(), Some(3), "{o:?}");
    let v: Value = serde_json::from_slice(&o.stdout).expect("json");
    let text = v["violations"][0]["text"].as_str().unwrap();
    assert_eq!(
        (&v["outcome"], &v["active_id"]),
        (&"aborted".into(), &1.into()),
        "{v}"
    );
    assert!(
        text.contains("aborted: shadow controller 2 (lmpc) exited (killed)"),
        "{text}"
    );
    let o = std::process::Command::new(bin("slosh"))
        .args(["swap", "--run", &run, "--to", "lqr", "--json"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    let v: Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(v["outcome"], "switched", "{v}");
    // Within a few status beats the run says LQR is in charge.
    let t0 = std::time::Instant::now();
    let st = loop {
        let st = status_of(&run);
        if st["active_law"] == "lqr" || t0.elapsed() > Duration::from_secs(3) {
            break st;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(
        (st["active_law"].as_str(), st["active_id"].as_u64()),
        (Some("lqr"), Some(3)),
        "{st}"
    );
    let o = wait_output(child, Duration::from_secs(120), "slosh run");
    // Over: `slosh status` says so (exit 2).
    let after = std::process::Command::new(bin("slosh"))
        .args(["status", "--run", &run])
        .output()
        .unwrap();
    assert_eq!(after.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&after.stderr).contains("is not running"));
    let r = finished(&o, &[]).expect("json");
    // Bumpless: the step at the switch is no larger than the old law's own
    // cycle-to-cycle change just before it (a shadow that read its u_{k−1}
    // a cycle late sends u_{k−2}; TSMC under noise moves u by up to ~0.7
    // m/s² per cycle, so a fixed small bound fails on a loaded machine).
    let k = v["cycle"].as_u64().unwrap();
    let mut acts = std::collections::BTreeMap::new();
    for rec in slosh_record::Reader::open(&out.join("cli.slog")).unwrap() {
        if let slosh_record::Sample::Actuation(a) = rec.sample {
            if a.seq + 50 >= k && a.seq < k {
                acts.insert(a.seq, a.u);
            }
        }
    }
    let own = acts
        .values()
        .zip(acts.values().skip(1))
        .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
        .fold(0.0, f64::max);
    assert!(
        acts.len() >= 40,
        "{} actuations before the switch",
        acts.len()
    );
    assert!(
        f(&v["du"]) < DU_BOUND.max(own),
        "|du| {} at the switch; the old law's own largest step {own}",
        v["du"]
    );
    // The swap the launcher reported to `slosh swap` is the one in the run's
    // record (a policy restart after a hiccup of the VM may come before it).
    let ours = r["swaps"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["to_id"] == v["id"])
        .unwrap_or_else(|| panic!("swap {} not in {}", v["id"], r["swaps"]));
    assert_eq!(ours["to"], "lqr");
    assert_eq!(ours["cycle"], v["cycle"]);
}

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

fn kill_mid_run(process: &str, tag: &str) -> Value {
    let run = run_name(tag);
    let out = scratch(tag);
    let out_s = out.display().to_string();
    let child = spawn_slosh_run(&[
        &sec43(),
        "--cbf",
        "closed-form",
        "--run",
        &run,
        "--out",
        &out_s,
        "--no-probe",
        "--duration",
        "14",
        "--json",
    ]);
    let launcher = child.id();
    // Wait until the victim runs, then give the loop ~3 s.
    let t0 = std::time::Instant::now();
    let victim = loop {
        let v = children_of(launcher)
            .into_iter()
            .find(|p| exe_name(*p).as_deref() == Some(&format!("slosh-{process}")));
        // The planner READYs only after publishing, and the launcher starts
        // the loop only when all are READY: 2 s in, everyone is running.
        if let Some(v) = v {
            if t0.elapsed() > Duration::from_secs(2) {
                break v;
            }
        }
        assert!(
            t0.elapsed() < Duration::from_secs(90),
            "{process} never started"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    std::thread::sleep(Duration::from_secs(3));
    // SAFETY: plain kill(2) of our own grandchild.
    let killed = unsafe { libc::kill(victim as i32, libc::SIGKILL) };
    assert_eq!(killed, 0, "kill of {process} ({victim}) failed");
    let o = wait_output(child, Duration::from_secs(120), "slosh run");
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "no panic: {stderr}");
    // Losing the safety filter ends in the plant's safe stop (exit 3).
    let allowed: &[&str] = if process == "safety" {
        &["safe_stop", "final_error"]
    } else {
        &[]
    };
    let r = finished(&o, allowed).expect("json");
    eprintln!(
        "{process} killed: max_eta {} v_final {} safe_stop_from {} alarms {} fallback {}",
        r["max_eta"], r["v_final"], r["safe_stop_from"], r["alarms"], r["fallback_cycles"]
    );
    assert!(
        f(&r["max_eta"]) <= f(&r["eta_max"]),
        "{process}: eta {}",
        r["max_eta"]
    );
    // A clean restart afterwards with the same run name.
    let r2 = slosh_run_json(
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
            "--duration",
            "1",
            "--json",
        ],
        Duration::from_secs(120),
    );
    assert_eq!(r2["cycles"].as_u64(), Some(1000));
    assert!(shm_files(&run).is_empty(), "{:?}", shm_files(&run));
    r
}

/// Cycle of the first alarm whose text contains `what`.
fn alarm_cycle(r: &Value, what: &str) -> u64 {
    r["alarms"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["text"].as_str().unwrap_or("").contains(what))
        .and_then(|a| a["cycle"].as_u64())
        .unwrap_or_else(|| panic!("no alarm '{what}': {}", r["alarms"]))
}

/// A process death the stack recovers from: the kill landed inside the
/// move (before t_f), recovery within `RECOVERY_CYCLES` of it, the fallback
/// drove no longer than that, and no more stack-attributed misses than
/// this VM makes by itself.
fn assert_recovered_inside_the_move(r: &Value, killed_at: u64, recovered_at: u64) {
    let t_f_cycles = (f(&r["t_f"]) * 1000.0) as u64;
    assert!(
        killed_at < t_f_cycles,
        "the kill landed at cycle {killed_at}, after the move (t_f at {t_f_cycles})"
    );
    assert!(
        recovered_at > killed_at && recovered_at - killed_at <= RECOVERY_CYCLES,
        "killed at {killed_at}, recovered at {recovered_at}"
    );
    let fallback = r["fallback_cycles"].as_u64().unwrap();
    assert!(fallback <= RECOVERY_CYCLES, "{fallback} fallback cycles");
    let stack = r["misses_stack"].as_u64().unwrap();
    assert!(stack <= STACK_MISS_NOISE, "{stack} stack-attributed misses");
}

/// Cycles from a process's death to its replacement at work (measured
/// ~105 here, the spawn and warm-up of a new process).
const RECOVERY_CYCLES: u64 = 1000;
/// Stack-attributed misses this VM makes in a 14 s run by itself (0-4 in
/// bench/scripts/swap_kill.py; a kill here gave 0-1).
const STACK_MISS_NOISE: u64 = 5;

#[test]
fn sigkill_of_each_process_ends_as_the_fault_model_says() {
    let _serial = serial();
    let r = kill_mid_run("controller", "kc");
    let switched = r["swaps"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["outcome"] == "switched")
        .and_then(|s| s["cycle"].as_u64())
        .unwrap_or_else(|| panic!("no restart: {}", r["swaps"]));
    assert_recovered_inside_the_move(&r, alarm_cycle(&r, "exited (killed)"), switched);
    assert!(
        r["swaps"]
            .as_array()
            .unwrap()
            .iter()
            .any(|s| s["outcome"] == "switched"),
        "restarted: {}",
        r["swaps"]
    );
    // The restart completes the move as if nothing happened.
    assert_move_as_good_as_without_faults(&r);
    // The observer is restarted (warmed up off the chain, then placed on
    // it) while the fallback tracks the plan; the move completes.
    let r = kill_mid_run("eso", "ke");
    let alarm = |what: &str| {
        r["alarms"]
            .as_array()
            .unwrap()
            .iter()
            .any(|a| a["text"].as_str().unwrap_or("").contains(what))
    };
    assert!(alarm("observer exited"), "alarms {}", r["alarms"]);
    assert!(alarm("estimates flow again"), "alarms {}", r["alarms"]);
    assert_recovered_inside_the_move(
        &r,
        alarm_cycle(&r, "observer exited"),
        alarm_cycle(&r, "estimates flow again"),
    );
    assert_eq!(
        r["placement"]["eso"]["why"], "restarted observer, warmed up: chain stage",
        "{}",
        r["placement"]["eso"]
    );
    assert_move_as_good_as_without_faults(&r);
    let r = kill_mid_run("safety", "ks");
    assert!(
        r["safe_stop_from"].is_u64(),
        "plant safe stop: {}",
        r["safe_stop_from"]
    );
    let v = r["v_final"].as_array().unwrap();
    assert!(
        f(&v[0]).abs() < 0.02 && f(&v[1]).abs() < 0.02,
        "container at rest: {v:?}"
    );
    let r = kill_mid_run("planner", "kp");
    let killed = alarm_cycle(&r, "planner exited");
    assert!(
        killed < (f(&r["t_f"]) * 1000.0) as u64,
        "planner killed at {killed}"
    );
    assert!(r["misses_stack"].as_u64().unwrap() <= STACK_MISS_NOISE);
    assert_move_as_good_as_without_faults(&r);
}

#[test]
fn a_second_launcher_on_the_same_run_is_refused() {
    let _serial = serial();
    let run = run_name("dup");
    let out = scratch("dup");
    let out_s = out.display().to_string();
    let first = spawn_slosh_run(&[
        &sec43(),
        "--run",
        &run,
        "--out",
        &out_s,
        "--no-probe",
        "--duration",
        "4",
        "--json",
    ]);
    std::thread::sleep(Duration::from_millis(500));
    // Its own --out, which the refusal must not create.
    let elsewhere = out.join("second");
    let second = wait_output(
        spawn_slosh_run(&[
            &sec43(),
            "--run",
            &run,
            "--out",
            &elsewhere.display().to_string(),
            "--record",
            &out.join("second-log").join("x.slog").display().to_string(),
            "--duration",
            "1",
            "--json",
        ]),
        Duration::from_secs(30),
        "second launcher",
    );
    let err = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(2), "{err}");
    assert!(err.contains("already running"), "{err}");
    for made in [elsewhere, out.join("second-log")] {
        assert!(!made.exists(), "the refused run created {}", made.display());
    }
    let o = wait_output(first, Duration::from_secs(120), "first launcher");
    finished(&o, &[]);
}

#[test]
fn a_rogue_actuation_publisher_is_refused() {
    let _serial = serial();
    use slosh_wire::{Actuation, RunName, Stack};
    let run = run_name("rogue");
    let out = scratch("rogue");
    let out_s = out.display().to_string();
    let child = spawn_slosh_run(&[
        &sec43(),
        "--run",
        &run,
        "--out",
        &out_s,
        "--no-probe",
        "--duration",
        "6",
        "--json",
    ]);
    // Wait for the stack to run (the safety filter holds the slot).
    wait_for_safety(&child);
    std::thread::sleep(Duration::from_secs(3));
    let stack = Stack::join(&RunName::new(&run).unwrap(), "rogue").expect("join");
    let e = stack
        .publisher::<Actuation>()
        .err()
        .expect("a second Actuation publisher must be refused");
    assert!(e.to_string().contains("publisher"), "{e}");
    drop(stack);
    let o = wait_output(child, Duration::from_secs(120), "slosh run");
    finished(&o, &[]);
}

#[test]
fn shared_memory_files_are_owner_only_even_under_umask_000() {
    let _serial = serial();
    use std::os::unix::fs::PermissionsExt;
    let run = run_name("mode");
    let out = scratch("mode");
    let cmd = format!(
        "umask 000; exec {} run {} --run {run} --out {} --no-probe --duration 4 --json",
        bin("slosh").display(),
        sec43(),
        out.display()
    );
    let child = std::process::Command::new("sh")
        .args(["-c", &cmd])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("sh");
    let t0 = std::time::Instant::now();
    let mut seen = Vec::new();
    while t0.elapsed() < Duration::from_secs(60) && seen.len() < 10 {
        seen = shm_files(&run);
        std::thread::sleep(Duration::from_millis(200));
    }
    std::thread::sleep(Duration::from_secs(2));
    let files = shm_files(&run);
    assert!(files.len() >= 10, "the run's files: {files:?}");
    for f in &files {
        if let Ok(m) = std::fs::metadata(f) {
            let mode = m.permissions().mode() & 0o777;
            assert_eq!(mode & 0o077, 0, "{f} has mode {mode:o}");
        }
    }
    for d in [
        "/tmp/iceoryx2",
        "/tmp/iceoryx2/services",
        "/tmp/iceoryx2/nodes",
    ] {
        if let Ok(m) = std::fs::metadata(d) {
            let mode = m.permissions().mode() & 0o777;
            assert_eq!(mode & 0o007, 0, "{d} is world-accessible: {mode:o}");
        }
    }
    let o = wait_output(child, Duration::from_secs(120), "slosh run");
    finished(&o, &[]);
}

/// sec43 with another `faults.on_controller_silent` policy.
fn sec43_with_policy(tag: &str, policy: &str) -> String {
    let text = std::fs::read_to_string(scenario("sec43")).unwrap();
    let p = scratch(&format!("{tag}-scn")).join("sec43.toml");
    std::fs::write(
        &p,
        format!("{text}\n[faults]\non_controller_silent = {policy}\n"),
    )
    .unwrap();
    p.display().to_string()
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

/// `slosh status --run RUN --json`, which must succeed.
fn status_of(run: &str) -> Value {
    let o = std::process::Command::new(bin("slosh"))
        .args(["status", "--run", run, "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("status json")
}

/// A swap sent the moment the run is launched waits for the run to take
/// requests (issue 28.4: it was exit 2 "not running", and a request sent
/// during start-up was lost), switches, and the move still arrives.
#[test]
fn a_swap_sent_with_the_launch_waits_for_the_run_and_the_move_arrives() {
    let _serial = serial();
    let run = run_name("early");
    let out = scratch("early");
    let child = spawn_slosh_run(&[
        &sec43(),
        "--set",
        "goal={x = 0.5, y = 0.1}",
        "--run",
        &run,
        "--out",
        &out.display().to_string(),
        "--no-probe",
        "--json",
    ]);
    let o = std::process::Command::new(bin("slosh"))
        .args([
            "swap",
            "--run",
            &run,
            "--to",
            "lqr",
            "--json",
            "--timeout",
            "20",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(v["outcome"], "switched", "{v}");
    let o = wait_output(child, Duration::from_secs(120), "slosh run");
    let r = finished(&o, &[]).expect("json");
    let swaps = r["swaps"].as_array().unwrap();
    assert_eq!(swaps.len(), 1, "{swaps:?}");
    assert_eq!(swaps[0]["cycle"], v["cycle"]);
    let (x, y) = (f(&r["x_final"][2]), f(&r["x_final"][3]));
    assert!(
        (x - 0.5).hypot(y - 0.1) <= 0.002,
        "ended at ({x}, {y}) under LQR"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// A controller that spins at SCHED_FIFO (injected from cycle 1500) starves
/// the chain's core, so its neighbours cannot act on the launcher's death
/// signal and it never looks at its own. With the launcher SIGKILLed, every
/// process is still gone within seconds: the kernel kills the spinner after
/// RUNAWAY_RT_LIMIT_US at FIFO (before: all of them lived on, over 60 s).
#[test]
fn a_runaway_realtime_stage_dies_with_a_killed_launcher() {
    let _serial = serial();
    let run = run_name("runaway");
    let out = scratch("runaway");
    let mut child = spawn_slosh_run(&[
        &sec43(),
        "--run",
        &run,
        "--out",
        &out.display().to_string(),
        "--no-probe",
        "--inject",
        "spin@1500",
    ]);
    let launcher = child.id();
    let t0 = std::time::Instant::now();
    // The loop's 1500th cycle is 1.5 s after START, which follows the
    // controller's start by well under a second.
    let controller = loop {
        let c = children_of(launcher)
            .into_iter()
            .find(|p| exe_name(*p).as_deref() == Some("slosh-controller"));
        if let Some(c) = c {
            break c;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "no controller");
        std::thread::sleep(Duration::from_millis(20));
    };
    let stages = children_of(launcher);
    // (CPU ticks, scheduling policy) of the controller, from /proc.
    let stat = || -> Option<(u64, String)> {
        let s = std::fs::read_to_string(format!("/proc/{controller}/stat")).ok()?;
        let f: Vec<String> = s
            .rsplit_once(')')?
            .1
            .split_whitespace()
            .map(String::from)
            .collect();
        let ticks = f[11].parse::<u64>().ok()? + f[12].parse::<u64>().ok()?;
        Some((ticks, f[38].clone()))
    };
    // Kill the launcher once the controller spins (its CPU time grows as
    // fast as the clock: 10 ticks in 100 ms), before the guard fires.
    let mut last = stat().expect("controller stat").0;
    let policy = loop {
        std::thread::sleep(Duration::from_millis(100));
        let (ticks, policy) = stat().expect("the controller died before it spun");
        if ticks >= last + 8 {
            break policy;
        }
        last = ticks;
        assert!(t0.elapsed() < Duration::from_secs(60), "never spun");
    };
    // SAFETY: plain kill(2) of our own child.
    assert_eq!(unsafe { libc::kill(launcher as i32, libc::SIGKILL) }, 0);
    let killed = std::time::Instant::now();
    // Not wait(): without the guard the launcher itself cannot finish dying
    // (its canary thread is starved on the chain's core).
    let alive = |p: &u32| {
        std::fs::read_to_string(format!("/proc/{p}/stat")).is_ok_and(|s| !s.contains(") Z "))
    };
    while stages.iter().any(alive) && killed.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let left: Vec<(u32, Option<String>)> = stages
        .iter()
        .filter(|p| alive(p))
        .map(|&p| (p, exe_name(p)))
        .collect();
    // Nothing may outlive the test whatever it finds.
    for (p, _) in &left {
        unsafe { libc::kill(*p as i32, libc::SIGKILL) };
    }
    let _ = child.wait();
    assert!(
        left.is_empty(),
        "alive 20 s after the launcher's SIGKILL: {left:?}"
    );
    assert_eq!(
        policy, "1",
        "the controller was not at SCHED_FIFO: nothing was shown"
    );
    // The run's leftovers do not block the name (a new launcher clears them).
    let r = slosh_run_json(
        &[
            &sec43(),
            "--mode",
            "lockstep",
            "--run",
            &run,
            "--out",
            &out.display().to_string(),
            "--duration",
            "1",
            "--json",
        ],
        Duration::from_secs(120),
    );
    assert_eq!(r["cycles"].as_u64(), Some(1000));
}
