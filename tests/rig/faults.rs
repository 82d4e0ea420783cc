//! The faults the bridge latches, each ending in the plant's safe stop
//! with the axis at rest, and a missing interface named before the loop.

use super::*;

#[test]
fn a_drive_fault_mid_move_is_latched_with_its_code_exit_3_and_the_axis_at_rest() {
    let _g = serial();
    let (code, r, drive, n) = run_rig("df", &["--inject-drive", "drive-fault@0.5:7305"]);
    let _clean = Cleanup(&n);
    assert_eq!(code, Some(3), "{r}");
    assert_eq!(r["bridge"]["fault"]["kind"], "drive");
    assert_eq!(r["bridge"]["fault"]["code"], 0x7305);
    assert!(kinds(&r).contains(&"bridge_fault"), "{:?}", kinds(&r));
    safe_stop_alarm_says(&r, "servo bridge fault");
    assert_eq!(drive["power"], "fault", "never reset");
    assert!(
        controlwords(&drive).iter().all(|cw| cw & 0x80 == 0),
        "no fault reset sent: {:?}",
        controlwords(&drive)
    );
    let v = f(&drive["v0"]);
    assert!(v.abs() < 1e-6, "the axis is at rest: {v} m/s");
    let x = f(&drive["x0"]);
    assert!(x > 0.05 && x < 0.8, "stopped mid-move at {x} m");
    assert!(leftovers(&n).is_empty(), "left behind: {:?}", leftovers(&n));
}

#[test]
fn fifty_ms_of_dropped_frames_latch_lost_process_data_exit_3() {
    let _g = serial();
    let (code, r, drive, n) = run_rig("ll", &["--inject-drive", "link-loss@0.5+0.05"]);
    let _clean = Cleanup(&n);
    assert_eq!(code, Some(3), "{r}");
    assert_eq!(
        r["bridge"]["fault"]["kind"], "process_data",
        "{}",
        r["bridge"]
    );
    safe_stop_alarm_says(&r, "servo bridge fault");
    assert!(
        f(&drive["dropped"]) >= 20.0,
        "frames dropped: {}",
        drive["dropped"]
    );
    // 50 ms is inside the drive's 100 ms watchdog: the link comes back and
    // the plant's safe stop brakes through CSV, then holds with u = -v/1 s
    // (as tests/faults judges a safe stop: below 0.02 m/s).
    let v = f(&drive["v0"]);
    assert!(v.abs() < 0.005, "the axis is at rest: {v} m/s");
    // The loss begins at full speed (1.76 m/s): 50 ms coasting, then the
    // safe stop's deceleration is budgeted by eta_max, so the axis stops
    // ~0.4 m later, past the 0.8 m goal (0.87 m seen): soft limits must
    // leave that room (deploy/README.md).
    let x = f(&drive["x0"]);
    assert!(x > 0.5 && x < 0.95, "stopped at {x} m");
    assert!(leftovers(&n).is_empty(), "left behind: {:?}", leftovers(&n));
}

#[test]
fn a_missing_interface_is_named_before_the_loop() {
    need_root();
    let dir = scratch("rig-noif");
    std::fs::write(dir.join("s.toml"), sec42_out()).unwrap();
    let profile = dir.join("p.toml");
    std::fs::write(
        &profile,
        "[bridge]\nkind = \"ethercat\"\n[bridge.ethercat]\ninterface = \"slnoif0\"\n\
         pulses_per_rev = 1048576\ntravel_per_rev = 0.1\nsoft_limits = [-0.05, 0.85]\n",
    )
    .unwrap();
    let s = dir.join("s.toml").display().to_string();
    let p = profile.display().to_string();
    let out = dir.join("out").display().to_string();
    let run = run_name("rignoif");
    let o = wait_output(
        spawn_slosh_run(&[&s, "--profile", &p, "--run", &run, "--out", &out]),
        Duration::from_secs(60),
        "slosh run without the interface",
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_ne!(o.status.code(), Some(0));
    assert!(err.contains("slnoif0: no such interface"), "{err}");
    assert!(shm_files(&run).is_empty());
}

#[test]
fn a_silent_safety_filter_stops_the_axis_through_the_zv_safe_stop() {
    let _g = serial();
    // A slow move (6 s for 0.8 m) so that the kill lands mid-move.
    let slow = sec42_out().replace("t_f = 1.0 ", "t_f = 6.0 ");
    assert!(slow.contains("t_f = 6.0"), "the slow move");
    let (code, r, drive, n) = run_rig_with("ss", &[], &slow, |launcher| {
        let t0 = std::time::Instant::now();
        let safety = loop {
            let v = children_of(launcher)
                .into_iter()
                .find(|p| exe_name(*p).as_deref() == Some("slosh-safety"));
            if let Some(v) = v {
                // Everyone is READY and moving 2 s after it exists.
                if t0.elapsed() > Duration::from_secs(2) {
                    break v;
                }
            }
            assert!(
                t0.elapsed() < Duration::from_secs(60),
                "slosh-safety never started"
            );
            std::thread::sleep(Duration::from_millis(50));
        };
        std::thread::sleep(Duration::from_secs(1));
        // SAFETY: plain kill(2) of our own grandchild.
        let rc = unsafe { libc::kill(safety as i32, libc::SIGKILL) };
        assert_eq!(rc, 0, "kill slosh-safety {safety}");
    });
    let _clean = Cleanup(&n);
    assert_eq!(code, Some(3), "{r}");
    assert!(
        r["safe_stop_from"].is_u64(),
        "plant safe stop: {}",
        r["safe_stop_from"]
    );
    safe_stop_alarm_says(&r, "safety filter silent");
    let v = f(&drive["v0"]);
    assert!(v.abs() < 0.005, "the axis is at rest: {v} m/s");
    let x = f(&drive["x0"]);
    assert!(x > 0.0 && x < 0.8, "stopped mid-move at {x} m");
    // The stop starts from where the liquid leans (a stop that took it as
    // hanging at rest peaked at 52.3 mm here once).
    assert!(
        f(&r["max_eta"]) <= f(&r["eta_max"]),
        "peak {} over {}",
        r["max_eta"],
        r["eta_max"]
    );
    assert!(leftovers(&n).is_empty(), "left behind: {:?}", leftovers(&n));
}
