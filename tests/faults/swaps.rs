//! Live swaps: bumpless switches, many requests, refusals, `slosh swap`.

use super::*;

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
    // in-process loop is checked in tests/stack.)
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
