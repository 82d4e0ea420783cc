//! What the stack refuses: a second launcher, a rogue publisher, other
//! users' access to its shared memory.

use super::*;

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
