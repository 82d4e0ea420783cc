//! Realtime runs: statistics, the rig task, placement and memory locking.

use super::*;

#[test]
fn realtime_run_completes_with_statistics() {
    let _serial = serial();
    let run = run_name("rt");
    let out = scratch("rt");
    let out_s = out.display().to_string();
    let r = slosh_run_json(
        &[
            &sec43(),
            "--controller",
            "tsmc",
            "--cbf",
            "closed-form",
            "--duration",
            "2",
            "--run",
            &run,
            "--out",
            &out_s,
            "--json",
        ],
        Duration::from_secs(90),
    );
    assert_eq!(r["run"].as_str(), Some(run.as_str()));
    assert_eq!(r["mode"].as_str(), Some("realtime"));
    // 2 s at the scenario's 1 kHz.
    assert_eq!(r["cycles"].as_u64(), Some(2000));
    let procs = r["processes"].as_array().expect("processes");
    let names: Vec<&str> = procs.iter().filter_map(|p| p["name"].as_str()).collect();
    for n in ["planner", "plant", "eso", "controller", "safety"] {
        assert!(names.contains(&n), "{n} missing from {names:?}");
    }
    // Misses split into the stack's and the machine's, and every cycle is
    // either actuated in time (has an end-to-end sample) or a miss.
    let misses = r["deadline_misses"].as_u64().unwrap();
    assert_eq!(
        r["misses_stack"].as_u64().unwrap() + r["misses_machine"].as_u64().unwrap(),
        misses
    );
    assert_eq!(r["latency_us"]["count"].as_u64().unwrap() + misses, 2000);
    for k in ["p50", "p99", "p999", "p9999", "max"] {
        let v = f(&r["latency_us"][k]);
        assert!(v > 0.0, "latency_us.{k} = {v}");
        assert!(f(&r["canary_us"][k]) >= 0.0);
    }
    // The probe estimate is four probe wake-ups plus the compute p50s.
    let compute: f64 = ["plant", "eso", "controller", "safety"]
        .iter()
        .map(|s| f(&r["compute_us"][s]["p50"]))
        .sum();
    let est = f(&r["probe_estimate_us"]);
    let want = 4.0 * f(&r["wake_probe_us"]["p50"]) + compute;
    assert!(
        (est - want).abs() < 1e-6,
        "probe estimate {est}, want {want}"
    );
    // Percentiles are ordered (no timing is asserted: that is bench/'s job).
    assert!(f(&r["latency_us"]["p50"]) <= f(&r["latency_us"]["p99"]));
    assert!(f(&r["latency_us"]["p99"]) <= f(&r["latency_us"]["max"]));
    for hop in [
        "plant_to_eso",
        "eso_to_controller",
        "controller_to_safety",
        "safety_to_plant",
    ] {
        assert!(f(&r["hops_us"][hop]["p50"]) > 0.0, "hop {hop}");
        assert!(
            out.join(format!("hop_{hop}.hgrm")).is_file(),
            "hop_{hop}.hgrm"
        );
    }
    for file in [
        "e2e.hgrm",
        "canary.hgrm",
        "plant.json",
        "eso.json",
        "safety.json",
        "run.json",
    ] {
        assert!(out.join(file).is_file(), "{file} not written");
    }
    let hgrm = std::fs::read_to_string(out.join("e2e.hgrm")).unwrap();
    assert!(hgrm.contains("Percentile") && hgrm.contains("Total count"));
    assert!(r["vetoes"].as_u64().is_some());
    assert!(f(&r["max_eta"]) >= 0.0 && f(&r["eta_max"]) > 0.0);
    assert!(r["indices"]["x0"]["ise"].is_number());
    assert_memory_reported(&r, None);
    assert_the_loop_allocates_nothing(&out);
    assert!(shm_files(&run).is_empty(), "{:?}", shm_files(&run));
}

/// The same moves in realtime: each phase ends within 2 mm of its goal,
/// the sloshing under limits.eta_max in both; a live `slosh retarget`
/// meanwhile is refused (the run follows its moves) and changes nothing,
/// and a scheduled `--retarget` is refused before anything starts.
#[test]
fn realtime_sec42_lqr_ends_each_phase_within_2_mm_under_eta_max() {
    let _serial = serial();
    let out = scratch("rt42x");
    let o = wait_output(
        spawn_slosh_run(&[
            &sec42(),
            "--retarget",
            "0.4,0@1",
            "--run",
            &run_name("rt42x"),
            "--out",
            &out.display().to_string(),
        ]),
        Duration::from_secs(30),
        "slosh run --retarget",
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--retarget: not with") && err.contains("moves"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(!out.join("planner.json").exists(), "a process ran");

    let run = run_name("rt42");
    let out = scratch("rt42");
    let child = spawn_slosh_run(&[
        &sec42(),
        "--controller",
        "lqr",
        "--run",
        &run,
        "--out",
        &out.display().to_string(),
        "--json",
    ]);
    // Sent at the launch: the tool waits for the run to take requests.
    let asked = Command::new(bin("slosh"))
        .args(["retarget", "--run", &run, "--goal", "0.4,0", "--json"])
        .output()
        .unwrap();
    assert_eq!(asked.status.code(), Some(3), "{asked:?}");
    let v: Value = serde_json::from_slice(&asked.stdout).unwrap();
    assert_eq!(v["accepted"], false);
    let reason = v["reason"].as_str().unwrap();
    assert!(reason.contains("moves"), "{reason}");

    let o = wait_output(child, Duration::from_secs(90), "slosh run");
    let r = finished(&o, &[]).expect("json");
    assert_eq!(r["mode"].as_str(), Some("realtime"));
    assert_eq!(r["cycles"].as_u64(), Some(4500));
    let s = Scenario::load(scenario("sec42")).unwrap();
    let pe: Vec<sim::PhaseError> = serde_json::from_value(r["phase_errors"].clone()).unwrap();
    let goals: Vec<[f64; 2]> = pe.iter().map(|p| p.goal).collect();
    assert_eq!(goals, [[0.8, 0.0], [0.0, 0.0]]);
    for (i, p) in pe.iter().enumerate() {
        assert!(p.error <= 2e-3, "phase {}: {p:?}", i + 1);
        assert!(p.max_eta <= s.limits.eta_max, "phase {}: {p:?}", i + 1);
    }
    assert!(f(&r["max_eta"]) <= s.limits.eta_max);
    // The refused request is recorded; the plan went on.
    let rp = r["replans"].as_array().unwrap();
    assert_eq!(rp.len(), 1, "{rp:?}");
    assert_eq!(rp[0]["accepted"], false);
    eprintln!(
        "realtime sec42 lqr: phase errors {:.4} / {:.4} mm, peak eta {:.2} mm, {} deadline misses",
        pe[0].error * 1e3,
        pe[1].error * 1e3,
        f(&r["max_eta"]) * 1e3,
        r["deadline_misses"]
    );
    assert!(shm_files(&run).is_empty(), "{:?}", shm_files(&run));
}

#[test]
fn a_launch_profile_places_the_processes_and_a_process_that_does_not_lock_says_why() {
    let _serial = serial();
    let run = run_name("nolock");
    let out = scratch("nolock");
    let out_s = out.display().to_string();
    // Everything on CPU 0 (not the default's 1), no memory lock.
    let profile = out.join("profile.toml");
    std::fs::write(
        &profile,
        "fifo = 0\nmlockall = false\nrecorder = true\n[placement]\nplant = 0\neso = 0\ncontroller = 0\nsafety = 0\nplanner = 0\n[bridge]\nkind = \"sim\"\n",
    )
    .unwrap();
    let profile_s = profile.display().to_string();
    let r = slosh_run_json(
        &[
            &sec43(),
            "--mode",
            "lockstep",
            "--duration",
            "0.5",
            "--profile",
            &profile_s,
            "--run",
            &run,
            "--out",
            &out_s,
            "--json",
        ],
        Duration::from_secs(90),
    );
    assert_memory_reported(&r, Some(slosh_node::clock::NO_LOCK_ENV));
    // `[bridge] kind = "sim"`: the simulation ran, was disabled at the end
    // and latched no fault.
    assert_eq!(
        r["bridge"],
        serde_json::json!({"kind": "sim", "phase": "disabled", "fault": null, "liquid": "simulated"})
    );
    // `recorder = true`: the flight log in the run's directory, every
    // measurement of the 500 cycles in it.
    assert_eq!(
        r["recorder"]["file"],
        out.join("flight.slog").display().to_string()
    );
    assert_eq!(
        r["recorder"]["kept"]["measurement"], 500,
        "{}",
        r["recorder"]
    );
    assert!(out.join("flight.slog").is_file());
    for p in ["plant", "eso", "controller-1", "safety"] {
        assert_eq!(r["placement"][p]["cpu"], 0, "{p}: {}", r["placement"][p]);
        assert!(
            r["placement"][p]["fifo"].is_null(),
            "{p}: {}",
            r["placement"][p]
        );
    }
    assert!(shm_files(&run).is_empty(), "{:?}", shm_files(&run));
}
