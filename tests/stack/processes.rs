//! Every stage its own process over iceoryx2; stacks side by side; a
//! process of another layout refused.

use super::*;

#[test]
fn every_stage_is_its_own_process_talking_through_iceoryx2() {
    let _serial = serial();
    let run = run_name("procs");
    let out = scratch("procs");
    let out_s = out.display().to_string();
    let child = spawn_slosh_run(&[
        &sec43(),
        "--duration",
        "6",
        "--run",
        &run,
        "--out",
        &out_s,
        "--json",
        "--no-probe",
    ]);
    let launcher = child.id();
    let shm = format!("/dev/shm/slosh_{run}_");
    // Wait until the five children run and have mapped the run's segments.
    let want = [
        "slosh-planner",
        "slosh-plant",
        "slosh-eso",
        "slosh-controller",
        "slosh-safety",
    ];
    let t0 = std::time::Instant::now();
    let kids = loop {
        let kids = children_of(launcher);
        let mapped = kids.iter().all(|p| {
            std::fs::read_to_string(format!("/proc/{p}/maps"))
                .map(|m| m.contains(&shm))
                .unwrap_or(false)
        });
        let named: Vec<String> = kids.iter().filter_map(|p| exe_name(*p)).collect();
        if mapped && want.iter().all(|w| named.iter().any(|n| n == w)) {
            break kids;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "children: {named:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let ip = ip_socket_inodes();
    let mut seen = Vec::new();
    for pid in &kids {
        let name = exe_name(*pid).unwrap();
        seen.push(name.clone());
        // One OS process per stage, single-threaded: no threads standing in.
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
        assert!(
            status
                .lines()
                .any(|l| l.split_whitespace().collect::<Vec<_>>() == ["Threads:", "1"]),
            "{name} is not single-threaded"
        );
        // Its data goes through the run's shared memory...
        let maps = std::fs::read_to_string(format!("/proc/{pid}/maps")).unwrap();
        assert!(maps.contains(&shm), "{name} maps no segment of the run");
        // ...and no IP socket is open (iceoryx2's events are unix sockets).
        for s in socket_inodes(*pid) {
            assert!(!ip.contains(&s), "{name} has an IP socket");
        }
    }
    seen.sort();
    seen.dedup();
    assert_eq!(seen.len(), 5, "{seen:?}");
    let o = wait_output(child, Duration::from_secs(60), "slosh run");
    let r = finished(&o, &[]).expect("json");
    // The pids the launcher reports are the ones /proc showed.
    for p in r["processes"].as_array().unwrap() {
        assert!(kids.contains(&(p["pid"].as_u64().unwrap() as u32)));
    }
    // Every cycle of the chain crossed all four processes: the hops count
    // equals the actuated cycles, but for the cycles the safety filter
    // decided without the controller's command (one that came too late on
    // a hiccup of the VM: the fallback's actuation carries no hop stamps).
    let n = r["latency_us"]["count"].as_u64().unwrap();
    let fallback = r["fallback_cycles"].as_u64().unwrap();
    assert!(n > 0);
    assert!(fallback * 100 <= n, "fallback in {fallback} of {n} cycles");
    for hop in [
        "plant_to_eso",
        "eso_to_controller",
        "controller_to_safety",
        "safety_to_plant",
    ] {
        let c = r["hops_us"][hop]["count"].as_u64().unwrap();
        assert!(
            c <= n && c + fallback >= n,
            "{hop}: {c} of {n} (fallback {fallback})"
        );
    }
    assert!(shm_files(&run).is_empty(), "{:?}", shm_files(&run));
}

#[test]
fn two_stacks_side_by_side_do_not_cross_talk() {
    let _serial = serial();
    // Two stacks at once with different run names and different laws; each
    // must reproduce its own in-process loop exactly.
    let (ra, rb) = (run_name("sideA"), run_name("sideB"));
    let (oa, ob) = (scratch("sideA"), scratch("sideB"));
    let (oa_s, ob_s) = (oa.display().to_string(), ob.display().to_string());
    let s = sec43();
    let a = spawn_slosh_run(&[
        &s,
        "--mode",
        "lockstep",
        "--controller",
        "tsmc",
        "--cbf",
        "closed-form",
        "--run",
        &ra,
        "--out",
        &oa_s,
        "--json",
    ]);
    let b = spawn_slosh_run(&[
        &s,
        "--mode",
        "lockstep",
        "--controller",
        "smc",
        "--cbf",
        "none",
        "--run",
        &rb,
        "--out",
        &ob_s,
        "--json",
    ]);
    let oa = wait_output(a, Duration::from_secs(120), "stack A");
    let ob = wait_output(b, Duration::from_secs(120), "stack B");
    let ja = finished(&oa, &[]).expect("json");
    let jb = finished(&ob, &[]).expect("json");
    assert_indices_equal(
        &ja,
        &in_process(Law::Tsmc, Some(CbfForm::ClosedForm)).indices,
    );
    assert_indices_equal(&jb, &in_process(Law::Smc, None).indices);
    // And the two runs really differ (so equality above is not trivial).
    assert_ne!(ja["indices"]["x0"]["ise"], jb["indices"]["x0"]["ise"]);
    assert!(shm_files(&ra).is_empty() && shm_files(&rb).is_empty());
}

#[test]
fn a_second_realtime_stack_takes_the_free_core_and_says_so() {
    let _serial = serial();
    let (ra, rb) = (run_name("firstrt"), run_name("secondrt"));
    let (oa, ob) = (scratch("firstrt"), scratch("secondrt"));
    let (oa_s, ob_s) = (oa.display().to_string(), ob.display().to_string());
    let s = sec43();
    let a = spawn_slosh_run(&[
        &s,
        "--duration",
        "8",
        "--run",
        &ra,
        "--out",
        &oa_s,
        "--no-probe",
        "--json",
    ]);
    // The first one supervises (its status file names its chain's core).
    let t0 = Instant::now();
    loop {
        let ps = Command::new(bin("slosh"))
            .args(["ps", "--json"])
            .output()
            .unwrap();
        let v: serde_json::Value = serde_json::from_slice(&ps.stdout).unwrap_or_default();
        let supervising = v["runs"].as_array().is_some_and(|r| {
            r.iter()
                .any(|r| r["run"] == ra.as_str() && r.get("starting").is_none())
        });
        if supervising {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "{ra} never ran: {v}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let b = spawn_slosh_run(&[
        &s,
        "--duration",
        "1",
        "--run",
        &rb,
        "--out",
        &ob_s,
        "--no-probe",
        "--json",
    ]);
    let ob_out = wait_output(b, Duration::from_secs(120), "the second stack");
    let jb = finished(&ob_out, &[]).expect("the second run's JSON");
    let err = String::from_utf8_lossy(&ob_out.stderr);
    assert!(
        err.contains(&format!(
            "run {ra} runs its chain on CPU 1 at SCHED_FIFO too: this run's chain goes to CPU 0"
        )),
        "{err}"
    );
    for stage in ["plant", "eso", "controller-1", "safety"] {
        assert_eq!(
            jb["placement"][stage]["cpu"], 0,
            "{stage}: {}",
            jb["placement"][stage]
        );
    }
    assert_eq!(jb["cycles"], 1000, "{jb}");
    // The first one kept its core and completed its run.
    let oa_out = wait_output(a, Duration::from_secs(120), "the first stack");
    let ja = finished(&oa_out, &[]).expect("the first run's JSON");
    assert_eq!(ja["placement"]["plant"]["cpu"], 1, "{}", ja["placement"]);
    assert_eq!(ja["cycles"], 8000, "{ja}");
    assert!(!String::from_utf8_lossy(&oa_out.stderr).contains("SCHED_FIFO too"));
}

#[test]
fn a_process_with_another_layout_tag_is_refused() {
    let _serial = serial();
    let run = run_name("tag");
    let out = scratch("tag");
    let rn = slosh_wire::RunName::new(&run).unwrap();
    {
        // A stack built from these sources holds the services...
        let stack = slosh_wire::Stack::join(&rn, "test").expect("join");
        let _services = stack.open_all().expect("open");
        // ...and an ESO built "from other sources" (hidden test hook) asks to join.
        let o = Command::new(bin("slosh-eso"))
            .args([
                "--run",
                &run,
                "--scenario",
                &sec43(),
                "--out",
                &out.display().to_string(),
            ])
            .env(slosh_wire::tag::TAG_OVERRIDE_ENV, "00000000deadbeef")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn slosh-eso");
        let o = wait_output(o, Duration::from_secs(30), "slosh-eso");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "stderr: {err}");
        let ours = format!("{:016x}", slosh_wire::LAYOUT_TAG);
        assert!(err.contains("wire layout tag mismatch"), "stderr: {err}");
        assert!(
            err.contains("00000000deadbeef") && err.contains(&ours),
            "stderr: {err}"
        );
        assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    }
    assert!(slosh_wire::release_run(&rn).unwrap());
    assert!(shm_files(&run).is_empty(), "{:?}", shm_files(&run));
}
