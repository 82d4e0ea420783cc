//! The command line: bad options, Ctrl-C, `--set`.

use super::*;

#[test]
fn bad_options_exit_2_with_one_line() {
    let _serial = serial();
    let dir = scratch("badopts");
    let gains = dir.join("gains.toml");
    std::fs::write(&gains, "[tsmc]\nk1 = -1.0\n").unwrap();
    let gains_s = gains.display().to_string();
    let empty_bins = dir.join("no-binaries");
    std::fs::create_dir_all(&empty_bins).unwrap();
    let empty_s = empty_bins.display().to_string();
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    let missing_s = dir.join("missing-profile.toml").display().to_string();
    let bad_cpu_s = write("bad-cpu.toml", "[placement]\nplant = 99\n");
    let bad_fifo_s = write("bad-fifo.toml", "fifo = 120\n");
    let bad_key_s = write("bad-key.toml", "nice = 5\n");
    let bad_bridge_s = write("bad-bridge.toml", "[bridge]\nkind = \"ethercat\"\n");
    let bad_counts_s = write(
        "bad-counts.toml",
        "[bridge]\nkind = \"ethercat\"\n[bridge.ethercat]\ninterface = \"eth9\"\n\
         pulses_per_rev = 0\ntravel_per_rev = 0.1\nsoft_limits = [0.0, 1.0]\n",
    );
    // A log whose directory would have to be inside a regular file.
    let under_a_file_s = dir.join("gains.toml/x.slog").display().to_string();
    for (i, (args, needle)) in [
        (vec!["--affinity", "plant=99"], "--affinity"),
        (vec!["--affinity", "pump=0"], "unknown process 'pump'"),
        (vec!["--fifo", "120"], "--fifo"),
        (vec!["--duration", "0"], "--duration"),
        (
            vec!["--hold", "--mode", "lockstep"],
            "--hold: only in realtime mode",
        ),
        (
            vec!["--hold", "--duration", "5"],
            "--hold: runs until stopped",
        ),
        (
            vec!["--record", &under_a_file_s],
            "gains.toml: not a directory",
        ),
        (vec!["--run", "bad/name"], "--run"),
        (vec!["--inject", "boom@10"], "--inject"),
        (vec!["--inject-swap", "nan@"], "--inject"),
        (vec!["--gains", &gains_s], "gains.toml"),
        (vec!["--bin-dir", &empty_s], "slosh-plant"),
        (vec!["--profile", &missing_s], "missing-profile.toml"),
        (
            vec!["--profile", &bad_cpu_s],
            "placement: CPU 99 of plant does not exist",
        ),
        (
            vec!["--profile", &bad_fifo_s],
            "fifo: must be 0 (off) or 1..=99",
        ),
        (vec!["--profile", &bad_key_s], "bad-key.toml: nice"),
        (
            vec!["--profile", &bad_bridge_s],
            "bad-bridge.toml: bridge.ethercat: kind = \"ethercat\" needs a [bridge.ethercat] table",
        ),
        (
            vec!["--profile", &bad_counts_s],
            "bad-counts.toml: bridge.ethercat.pulses_per_rev: must be in (0, 1e9], got 0",
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let run = run_name(&format!("bad{i}"));
        let out = dir.join(format!("out{i}"));
        let out_s = out.display().to_string();
        let mut all = vec![sec43(), "--out".into(), out_s];
        if !args.contains(&"--run") {
            all.extend(["--run".into(), run.clone()]);
        }
        all.extend(args.iter().map(|s| s.to_string()));
        let refs: Vec<&str> = all.iter().map(String::as_str).collect();
        let o = wait_output(spawn_slosh_run(&refs), Duration::from_secs(30), "slosh run");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        // Refused before any process of the run started: none wrote its
        // statistics and the run has no iceoryx2 files.
        assert!(
            !out.join("planner.json").exists(),
            "{args:?}: a process ran"
        );
        assert!(
            shm_files(&run).is_empty(),
            "{args:?}: {:?}",
            shm_files(&run)
        );
    }
}

/// Ctrl-C mid-move: exit 130, and both the summary's last line and the
/// error line say where the run stopped and that its figures are of the
/// part that ran (before: exit 0 and "final error 9202.27 mm", the
/// interruption only in the JSON). The JSON still says `interrupted`.
#[test]
fn ctrl_c_mid_move_exits_130_and_the_verdict_says_interrupted() {
    let _serial = serial();
    for json in [false, true] {
        let tag = if json { "intj" } else { "inth" };
        let run = run_name(tag);
        let out = scratch(tag).display().to_string();
        let log = format!("{out}/flight.slog");
        let mut args = vec![sec43(), "--run".into(), run, "--out".into(), out];
        if json {
            args.push("--json".into());
        } else {
            // The summary says where the log is and what it lost.
            args.extend(["--record".into(), log.clone()]);
        }
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let child = spawn_slosh_run(&args);
        // Start-up takes ~1 s; sec43's move 10.15 s.
        std::thread::sleep(Duration::from_secs(5));
        // SAFETY: plain kill(2) of our own child.
        assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
        let o = wait_output(child, Duration::from_secs(60), "slosh run, Ctrl-C");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(130), "{err}");
        let last_err = err.lines().last().unwrap_or_default();
        assert!(
            last_err.starts_with("slosh: interrupted at cycle ")
                && last_err.contains("the move did not finish"),
            "{err}"
        );
        let stdout = String::from_utf8_lossy(&o.stdout);
        if json {
            let v: Value = serde_json::from_str(&stdout).expect("one JSON object");
            assert_eq!(v["interrupted"], true);
            let cycles = v["cycles"].as_u64().unwrap();
            assert!(
                cycles > 0 && (cycles as f64) < f(&v["t_f"]) * 1000.0,
                "{cycles} cycles"
            );
        } else {
            let last = stdout.lines().last().unwrap_or_default();
            assert!(
                last.starts_with("verdict: INTERRUPTED at cycle "),
                "{stdout}"
            );
            let recorded = stdout
                .lines()
                .find(|l| l.starts_with(&format!("recorded {log}: ")))
                .unwrap_or_else(|| panic!("no 'recorded {log}' line: {stdout}"));
            assert!(
                recorded.contains(" records, ") && recorded.contains(" MB; lost "),
                "{recorded}"
            );
        }
    }
    // The moment its first child exists (the launcher is still starting):
    // exit 130 with its line and nothing of the run left. Before, iceoryx2's
    // handler was not yet installed and SIGINT killed the launcher outright.
    let run = run_name("int-start");
    let out = scratch("int-start").display().to_string();
    let child = spawn_slosh_run(&[&sec43(), "--run", &run, "--out", &out]);
    let t0 = std::time::Instant::now();
    while children_of(child.id()).is_empty() {
        assert!(t0.elapsed() < Duration::from_secs(30), "no child started");
        std::thread::sleep(Duration::from_millis(1));
    }
    // SAFETY: plain kill(2) of our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let o = wait_output(child, Duration::from_secs(60), "slosh run, early Ctrl-C");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{err}");
    let last_err = err.lines().last().unwrap_or_default();
    assert!(last_err.starts_with("slosh: interrupted "), "{err}");
    assert!(shm_files(&run).is_empty(), "{:?}", shm_files(&run));
}

/// `slosh run --set`: every process reads the overridden scenario (the
/// container ends at the new goal, not at sec43's (10, 2)), the run
/// directory keeps it as scenario.toml and the JSON echoes the override.
#[test]
fn a_run_with_set_drives_the_overridden_scenario() {
    let _serial = serial();
    let run = run_name("set");
    let out = scratch("set");
    let out_s = out.display().to_string();
    let r = slosh_run_json(
        &[
            &sec43(),
            "--mode",
            "lockstep",
            "--set",
            "goal={x = 0.5, y = 0.1}",
            "--set",
            "controller.law=lqr",
            "--run",
            &run,
            "--out",
            &out_s,
            "--json",
        ],
        Duration::from_secs(120),
    );
    // Without --controller the run takes the scenario's law.
    assert_eq!(r["controller"], "lqr");
    let (x, y) = (f(&r["x_final"][2]), f(&r["x_final"][3]));
    assert!(
        (x - 0.5).abs() < 1e-3 && (y - 0.1).abs() < 1e-3,
        "ended at ({x}, {y})"
    );
    assert_eq!(
        r["set"],
        serde_json::json!(["goal={ x = 0.5, y = 0.1 }", "controller.law=\"lqr\""])
    );
    let kept = Scenario::load(out.join("scenario.toml")).unwrap();
    assert_eq!((kept.goal.x, kept.goal.y), (0.5, 0.1));
    // A later run without --set in the same directory leaves no stale copy.
    let r = slosh_run_json(
        &[
            &sec43(),
            "--mode",
            "lockstep",
            "--duration",
            "0.5",
            "--run",
            &run,
            "--out",
            &out_s,
            "--json",
        ],
        Duration::from_secs(120),
    );
    assert_eq!(r["set"], serde_json::json!([]));
    assert_eq!(r["controller"], "tsmc");
    assert!(!out.join("scenario.toml").exists());
    let _ = std::fs::remove_dir_all(&out);
}

/// A run whose plant stops making progress (SIGSTOP: a process stuck in a
/// wait, as issue 28's unreproduced hang looked) is ended by the
/// launcher's wall-clock limit, which says how far the loop got and who
/// still ran, and the stuck process is killed, leaving nothing behind.
#[test]
fn a_stalled_plant_ends_the_run_naming_how_far_it_got() {
    let _serial = serial();
    let run = run_name("stall");
    let out = scratch("stall").display().to_string();
    let args = [
        sec43().as_str(),
        "--run",
        &run,
        "--out",
        &out,
        "--duration",
        "1",
    ]
    .map(String::from);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let child = spawn_slosh_run(&args);
    let launcher = child.id();
    let plant = child_named(launcher, "slosh-plant", Duration::from_secs(30));
    // Into the loop (start-up takes ~1 s), then freeze the plant.
    std::thread::sleep(Duration::from_millis(1500));
    // SAFETY: plain kill(2) of our own grandchild.
    assert_eq!(unsafe { libc::kill(plant as i32, libc::SIGSTOP) }, 0);
    // The limit is the run's cycles plus 30 s.
    let o = wait_output(child, Duration::from_secs(90), "slosh run, stalled plant");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let line = err
        .lines()
        .find(|l| l.contains("the run did not finish within 31 s"))
        .unwrap_or_else(|| panic!("no limit message: {err}"));
    // How far it got: somewhere in the 1000 cycles, not at the end.
    let newest: u64 = line
        .split("newest cycle reported ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no cycle in: {line}"));
    assert!(newest < 1000, "{line}");
    assert!(
        line.contains("of 1000") && line.contains("still running: ") && line.contains("plant"),
        "{line}"
    );
    // The frozen plant was killed and the run's files are gone.
    assert!(
        !std::path::Path::new(&format!("/proc/{plant}")).exists(),
        "plant {plant} left running"
    );
    assert!(shm_files(&run).is_empty(), "{:?}", shm_files(&run));
}
