//! Killed processes: every SIGKILL ends as the fault model says, and a
//! runaway stage dies with its launcher.

use super::*;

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
    let controller = child_named(launcher, "slosh-controller", Duration::from_secs(60));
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
