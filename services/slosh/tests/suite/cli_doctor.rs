//! `slosh doctor`: its JSON, and exit 3 naming each requirement the machine
//! fails (forced here: no memory-lock allowance, binaries of another build).

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;

const CHECKS: [&str; 11] = [
    "cpus",
    "rt_priority",
    "memlock",
    "shm",
    "clock_resolution",
    "layout_tag",
    "canary",
    "kernel",
    "governor",
    "isolated_cores",
    "smt",
];

fn doctor(cmd: &mut Command) -> (Output, Value) {
    doctor_with(cmd, &[])
}

/// `slosh doctor --json` (a short canary) with `extra` arguments.
fn doctor_with(cmd: &mut Command, extra: &[&std::ffi::OsStr]) -> (Output, Value) {
    let exe = Path::new(env!("CARGO_BIN_EXE_slosh"));
    let bins = exe.parent().unwrap().display().to_string();
    let o = cmd
        .args(["doctor", "--json", "--canary-s", "0.2", "--bin-dir", &bins])
        .args(extra)
        .output()
        .expect("run slosh doctor");
    let v: Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!(
            "{e}: {} / {}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        )
    });
    (o, v)
}

fn failed_lines(o: &Output) -> Vec<String> {
    String::from_utf8_lossy(&o.stderr)
        .lines()
        .filter(|l| l.starts_with("slosh doctor: "))
        .map(String::from)
        .collect()
}

#[test]
fn the_report_has_every_check_and_its_exit_code_follows_it() {
    let (o, v) = doctor(&mut Command::new(env!("CARGO_BIN_EXE_slosh")));
    assert_eq!(v["schema"], 1);
    for k in CHECKS {
        let c = &v["checks"][k];
        assert!(
            c["required"].is_boolean() && c["ok"].is_boolean(),
            "{k}: {c}"
        );
        assert!(
            c["need"].is_string() && c.get("found").is_some(),
            "{k}: {c}"
        );
    }
    assert!(v["checks"]["cpus"]["found"].as_u64().unwrap() >= 1);
    assert!(
        v["checks"]["canary"]["found"]["lateness_us"]["count"]
            .as_u64()
            .unwrap()
            > 0
    );
    // Where a run's canary goes by default: the chain's CPU, FIFO 50
    // (CI runs as root; on one CPU the kernel places it).
    let canary = &v["checks"]["canary"]["found"];
    if v["checks"]["cpus"]["found"].as_u64().unwrap() >= 2 {
        assert_eq!(canary["cpu"], 1, "{canary}");
    }
    if v["checks"]["rt_priority"]["ok"] == true {
        assert_eq!(canary["fifo"], 50, "{canary}");
    }
    // This build's own binaries carry its tag.
    assert_eq!(
        v["checks"]["layout_tag"]["ok"], true,
        "{}",
        v["checks"]["layout_tag"]
    );
    let failed = v["violations"].as_array().unwrap().len();
    let code = o.status.code();
    if v["ok"] == true {
        assert_eq!((code, failed), (Some(0), 0));
    } else {
        // This machine may fail a requirement (a noisy canary): then exit
        // 3 with one stderr line per failed requirement.
        assert_eq!(code, Some(3));
        assert_eq!(
            failed_lines(&o).len(),
            failed,
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}

#[test]
fn no_memory_lock_allowance_fails_the_memlock_requirement() {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_slosh"));
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            let zero = libc::rlimit {
                rlim_cur: 0,
                rlim_max: 0,
            };
            if libc::setrlimit(libc::RLIMIT_MEMLOCK, &zero) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // Root keeps CAP_IPC_LOCK across exec unless it leaves the
            // bounding set (not permitted, and not needed, for other users).
            libc::prctl(libc::PR_CAPBSET_DROP, 14, 0, 0, 0);
            Ok(())
        });
    }
    let (o, v) = doctor(&mut cmd);
    let m = &v["checks"]["memlock"];
    assert_eq!(
        (m["ok"].as_bool(), m["required"].as_bool()),
        (Some(false), Some(true)),
        "{m}"
    );
    assert_eq!(m["found"]["rlimit_memlock"], "0 MiB", "{m}");
    assert_eq!(m["found"]["cap_ipc_lock"], false, "{m}");
    assert_eq!(o.status.code(), Some(3));
    assert_eq!(v["ok"], false);
    let lines = failed_lines(&o);
    assert!(
        lines
            .iter()
            .any(|l| l.starts_with("slosh doctor: memlock: ")),
        "{lines:?}"
    );
    assert!(v["violations"]
        .as_array()
        .unwrap()
        .iter()
        .any(|x| x["kind"] == "memlock"));
}

#[test]
fn binaries_of_another_build_fail_the_layout_tag_requirement() {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_slosh"));
    // The hidden test hook makes every process binary present another tag.
    cmd.env("SLOSH_WIRE_TAG_OVERRIDE", "00000000deadbeef");
    let (o, v) = doctor(&mut cmd);
    let t = &v["checks"]["layout_tag"];
    assert_eq!(t["ok"], false, "{t}");
    assert_eq!(t["found"]["slosh-plant"], "00000000deadbeef", "{t}");
    assert_eq!(o.status.code(), Some(3));
    let lines = failed_lines(&o);
    assert!(
        lines
            .iter()
            .any(|l| l.starts_with("slosh doctor: layout_tag: ")),
        "{lines:?}"
    );
}

#[test]
fn the_human_table_is_rounded_and_says_what_to_do_about_a_failure() {
    let exe = Path::new(env!("CARGO_BIN_EXE_slosh"));
    let bins = exe.parent().unwrap().display().to_string();
    let o = Command::new(exe)
        .env("SLOSH_WIRE_TAG_OVERRIDE", "00000000deadbeef")
        .args(["doctor", "--canary-s", "0.2", "--bin-dir", &bins])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(3), "{text}");
    // No raw JSON, no 15-digit floats.
    assert!(!text.contains('{') && !text.contains('"'), "{text}");
    let canary = text
        .lines()
        .find(|l| l.contains(" canary "))
        .expect("canary line");
    let mean = canary
        .split("mean ")
        .nth(1)
        .and_then(|r| r.split([',', ']']).next())
        .unwrap();
    assert!(
        mean.split('.').nth(1).is_none_or(|d| d.len() <= 1),
        "{canary}"
    );
    // The failed check is followed by what to do about it.
    let lines: Vec<&str> = text.lines().collect();
    let at = lines
        .iter()
        .position(|l| l.starts_with("FAIL  layout_tag"))
        .expect("FAIL line");
    assert!(
        lines[at + 1].contains("what to do: build the workspace again"),
        "{text}"
    );
}

#[test]
fn the_canary_runs_where_the_profile_puts_a_runs_canary() {
    let dir = std::env::temp_dir().join(format!("slosh-doctor-canary-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let profile = dir.join("placed.toml");
    std::fs::write(
        &profile,
        "fifo = 0
[placement]
plant = 0
canary = 0
",
    )
    .unwrap();
    let (_, v) = doctor_with(
        &mut Command::new(env!("CARGO_BIN_EXE_slosh")),
        &["--profile".as_ref(), profile.as_os_str()],
    );
    let canary = &v["checks"]["canary"]["found"];
    assert_eq!(canary["cpu"], 0, "{canary}");
    assert!(canary["fifo"].is_null(), "{canary}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_drive_profile_whose_interface_is_missing_fails_naming_it() {
    let dir = std::env::temp_dir().join(format!("slosh-doctor-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let profile = dir.join("drive.toml");
    std::fs::write(
        &profile,
        "[bridge]\nkind = \"ethercat\"\n[bridge.ethercat]\ninterface = \"slnoif9\"\n\
         pulses_per_rev = 1048576\ntravel_per_rev = 0.1\nsoft_limits = [0.0, 0.8]\n",
    )
    .unwrap();
    let (o, v) = doctor_with(
        &mut Command::new(env!("CARGO_BIN_EXE_slosh")),
        &["--profile".as_ref(), profile.as_os_str()],
    );
    let c = &v["checks"]["ethercat_interface"];
    assert_eq!(c["required"], true, "{v}");
    assert_eq!(c["ok"], false, "{c}");
    assert_eq!(c["found"]["exists"], false, "{c}");
    assert_eq!(o.status.code(), Some(3));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("ethercat_interface: found") && err.contains("slnoif9"),
        "{err}"
    );
    for check in ["raw_socket", "io_uring", "interrupt_coalescing"] {
        assert!(v["checks"][check].is_object(), "{check} missing: {v}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
