//! A drive standing in fault between runs: kept until `slosh drive
//! reset`, and a drive in use refused.

use super::*;

/// A drive that stays on (as the real one does): the test makes the
/// namespace and the link and starts slosh-drive-sim itself, the profile has
/// no `[virtual_rig]`; the drive outlives each command.
struct StandingDrive {
    names: Names,
    profile: PathBuf,
    log: PathBuf,
    child: Option<std::process::Child>,
}

impl StandingDrive {
    fn start(tag: &str, scenario_text: &str, inject: &[&str]) -> Self {
        need_root();
        let n = names(tag);
        let dir = scratch(&format!("rig-{tag}"));
        let (scenario, with_rig) = write_files(&dir, &n);
        std::fs::write(&scenario, scenario_text).unwrap();
        let text = std::fs::read_to_string(&with_rig).unwrap();
        let profile = dir.join("rig.toml");
        std::fs::write(&profile, text.split("[virtual_rig]").next().unwrap()).unwrap();
        let ip = |args: &[&str]| {
            let o = Command::new("ip")
                .args(args)
                .output()
                .expect("ip (iproute2)");
            assert!(
                o.status.success(),
                "ip {args:?}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        };
        let mut me = Self {
            names: n,
            profile,
            log: dir.join("drive.json"),
            child: None,
        };
        let n = &me.names;
        ip(&["netns", "add", &n.ns]);
        ip(&[
            "link", "add", &n.host, "type", "veth", "peer", "name", &n.drive,
        ]);
        ip(&["link", "set", &n.drive, "netns", &n.ns]);
        ip(&["link", "set", &n.host, "up"]);
        ip(&["-n", &n.ns, "link", "set", &n.drive, "up"]);
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", &n.ns])
            .arg(bin("slosh-drive-sim"))
            .args(["--interface", &n.drive, "--scenario"])
            .arg(&scenario)
            .args(["--direction", "-1", "--log"])
            .arg(&me.log);
        for i in inject {
            cmd.args(["--inject", i]);
        }
        me.child = Some(cmd.spawn().expect("slosh-drive-sim"));
        me
    }

    fn slosh(&self, args: &[&str]) -> std::process::Output {
        let child = Command::new(bin("slosh"))
            .args(args)
            .arg("--profile")
            .arg(&self.profile)
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        wait_output(child, Duration::from_secs(120), "slosh")
    }

    /// `slosh drive status --json`: exit code and report.
    fn status(&self) -> (Option<i32>, Value) {
        let o = self.slosh(&["drive", "status", "--json"]);
        let v = serde_json::from_slice(&o.stdout).unwrap_or_else(|_| {
            panic!(
                "no JSON (exit {:?}): {}",
                o.status.code(),
                String::from_utf8_lossy(&o.stderr)
            )
        });
        (o.status.code(), v)
    }

    /// Stop the drive; its log.
    fn stop(&mut self) -> Value {
        if let Some(mut c) = self.child.take() {
            // `ip netns exec` execs the drive: the child is the drive.
            // SAFETY: plain kill(2) on our child's pid.
            unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
            let _ = c.wait();
        }
        serde_json::from_str(&std::fs::read_to_string(&self.log).expect("the drive's log")).unwrap()
    }
}

impl Drop for StandingDrive {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        drop(Cleanup(&self.names));
    }
}

/// Whether someone holds an flock on `path` (from /proc/locks).
fn flocked(path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    let Ok(m) = std::fs::metadata(path) else {
        return false;
    };
    let ino = format!(":{}", m.ino());
    std::fs::read_to_string("/proc/locks")
        .unwrap()
        .lines()
        .any(|l| l.contains("FLOCK") && l.split_whitespace().any(|w| w.ends_with(&ino)))
}

#[test]
fn a_latched_fault_stays_until_slosh_drive_reset_and_a_drive_in_use_is_refused() {
    let _g = serial();
    let mut d = StandingDrive::start("rs", &sec42_out(), &["drive-fault@0.5:7305"]);
    let out = scratch("rig-rs-out");
    let o = out.display().to_string();
    let run = |tag: &str| {
        let name = run_name(tag);
        d.slosh(&[
            "run",
            &scenario_path(&d),
            "--controller",
            "lqr",
            "--json",
            "--run",
            &name,
            "--out",
            &o,
        ])
    };
    // The fault mid-move: latched, exit 3.
    let first = run("rs1");
    assert_eq!(
        first.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let r: Value = serde_json::from_slice(&first.stdout).unwrap();
    assert_eq!(r["bridge"]["fault"]["code"], 0x7305, "{}", r["bridge"]);
    let stopped_at = f(&r["bridge"]["drive"]["position_counts"]);
    // It stays: status says so (exit 3), and the next run is refused before
    // the loop, naming the code and the way out.
    let (code, s) = d.status();
    assert_eq!((code, s["state"].as_str()), (Some(3), Some("fault")), "{s}");
    assert_eq!(s["error_code"], 0x7305);
    assert_eq!(
        (
            s["identity"]["vendor"].as_u64(),
            s["identity"]["product"].as_u64()
        ),
        (Some(0x83), Some(0x07))
    );
    let refused = run("rs2");
    let err = String::from_utf8_lossy(&refused.stderr);
    assert_ne!(refused.status.code(), Some(0), "{err}");
    assert!(
        err.contains("0x7305") && err.contains("slosh drive reset"),
        "{err}"
    );
    // The operator's reset clears it.
    let reset = d.slosh(&["drive", "reset", "--json"]);
    assert_eq!(
        reset.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&reset.stderr)
    );
    let v: Value = serde_json::from_slice(&reset.stdout).unwrap();
    assert_eq!(
        (v["cleared"].as_u64(), v["state"].as_str()),
        (Some(0x7305), Some("switch on disabled")),
        "{v}"
    );
    // The next run moves the container, and while it holds the interface a
    // second main device is refused.
    let lock = Path::new("/run/lock").join(format!("slosh-ethercat-{}.lock", d.names.host));
    let name = run_name("rs3");
    let mut child = Command::new(bin("slosh"))
        .args(["run", &scenario_path(&d), "--profile"])
        .arg(&d.profile)
        .args(["--controller", "lqr", "--json", "--run", &name, "--out", &o])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while !flocked(&lock)
        && t0.elapsed() < Duration::from_secs(30)
        && child.try_wait().unwrap().is_none()
    {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(flocked(&lock), "the run never took {}", lock.display());
    let busy = d.slosh(&["drive", "status"]);
    let why = String::from_utf8_lossy(&busy.stderr);
    assert_eq!(busy.status.code(), Some(1), "{why}");
    assert!(why.contains("in use by another slosh"), "{why}");
    let third = wait_output(child, Duration::from_secs(120), "slosh run after the reset");
    let r: Value = serde_json::from_slice(&third.stdout)
        .unwrap_or_else(|_| panic!("{}", String::from_utf8_lossy(&third.stderr)));
    let code = third.status.code();
    assert!(
        code == Some(0) || code == Some(3) && kinds(&r) == [NOISE],
        "exit {code:?}: {:?}",
        r["violations"]
    );
    // Homed where the first run stopped (no home_counts): the move is 0.8 m
    // from there, in counts with the configured direction.
    let log = d.stop();
    let moved = (f(&log["position_counts"]) - stopped_at) / (DIRECTION * COUNTS_PER_M);
    assert!((moved - 0.8).abs() < 2e-3, "the second move was {moved} m");
    let words = controlwords(&log);
    assert_eq!(
        words.iter().filter(|w| *w & 0x80 != 0).count(),
        1,
        "one reset, by the operator: {words:x?}"
    );
    drop(d);
    let n = names("rs");
    assert!(leftovers(&n).is_empty(), "left behind: {:?}", leftovers(&n));
}

fn scenario_path(d: &StandingDrive) -> String {
    d.profile
        .with_file_name("scenario.toml")
        .display()
        .to_string()
}
