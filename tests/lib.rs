//! Helpers of the cross-process integration tests (see stack/): locate the
//! real binaries, run them with a timeout, read /proc.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The repository root (this crate lives in tests/).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// A thesis scenario file of deploy/scenarios.
pub fn scenario(name: &str) -> PathBuf {
    repo_root()
        .join("deploy/scenarios")
        .join(format!("{name}.toml"))
}

/// target/<profile>/ of the running test executable (target/<profile>/deps/..),
/// where `cargo build --workspace [--release]` put the process binaries.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current_exe");
    let deps = exe.parent().expect("deps dir");
    let dir = deps.parent().expect("profile dir").to_path_buf();
    for b in [
        "slosh",
        "slosh-plant",
        "slosh-eso",
        "slosh-controller",
        "slosh-safety",
        "slosh-planner",
    ] {
        assert!(
            dir.join(b).is_file(),
            "{} is missing: run `cargo build --workspace` (with the same profile) before these tests",
            dir.join(b).display()
        );
    }
    dir
}

/// Path of one binary.
pub fn bin(name: &str) -> PathBuf {
    bin_dir().join(name)
}

/// A run name unique to this test process and tag.
pub fn run_name(tag: &str) -> String {
    format!("t{}-{tag}", std::process::id())
}

/// A fresh scratch directory.
pub fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("slosh-it-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

/// Wait for a child with a timeout; kills it (and fails) on timeout.
pub fn wait_output(mut child: Child, timeout: Duration, what: &str) -> Output {
    let t0 = Instant::now();
    loop {
        match child.try_wait().expect("try_wait") {
            Some(_) => return child.wait_with_output().expect("output"),
            None if t0.elapsed() > timeout => {
                let _ = child.kill();
                let o = child.wait_with_output().expect("output");
                panic!(
                    "{what} did not finish within {timeout:?}; stderr: {}",
                    String::from_utf8_lossy(&o.stderr)
                );
            }
            None => std::thread::sleep(Duration::from_millis(20)),
        }
    }
}

/// Start `slosh run` with arguments, stdout/stderr captured.
pub fn spawn_slosh_run(args: &[&str]) -> Child {
    Command::new(bin("slosh"))
        .arg("run")
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn slosh run")
}

/// Violations a test run may end with besides those it expects:
/// stack-attributed deadline misses. This VM loses its CPUs for 10-250 ms
/// now and then; misses are measured in bench/ (`bench/scripts/
/// swap_kill.py`, `stack_latency`), not asserted by tests.
pub const NOISE: &str = "deadline_misses";

/// A finished `slosh run`/`slosh sim`: exit 0 with no violations, or exit
/// 3 whose violations are all of the kinds `allowed` (or [`NOISE`]); any
/// other exit fails. Returns the JSON if the command printed it.
pub fn finished(o: &Output, allowed: &[&str]) -> Option<serde_json::Value> {
    let err = String::from_utf8_lossy(&o.stderr);
    let json: Option<serde_json::Value> = serde_json::from_slice(&o.stdout).ok();
    let kinds: Vec<String> = match &json {
        Some(v) => v["violations"]
            .as_array()
            .map(|a| {
                a.iter()
                    .map(|x| x["kind"].as_str().unwrap_or("?").to_string())
                    .collect()
            })
            .unwrap_or_default(),
        // Without --json: the one stderr line, reason by reason.
        None => err
            .lines()
            .find_map(|l| l.strip_prefix("slosh: limits broken: "))
            .map(|l| {
                l.split("; ")
                    .map(|r| {
                        if r.contains("stack-attributed deadline misses") {
                            NOISE.to_string()
                        } else {
                            r.to_string()
                        }
                    })
                    .collect()
            })
            .unwrap_or_default(),
    };
    match o.status.code() {
        Some(0) => assert!(kinds.is_empty(), "exit 0 with violations {kinds:?}"),
        Some(3) => assert!(
            !kinds.is_empty()
                && kinds
                    .iter()
                    .all(|k| k == NOISE || allowed.contains(&k.as_str())),
            "exit 3 with violations {kinds:?} (allowed {allowed:?}): {err}"
        ),
        c => panic!("exit {c:?}: {err}"),
    }
    json
}

/// Run `slosh run ... --json` to completion and parse its one JSON object
/// (exit 0, or 3 for deadline misses only: [`finished`]).
pub fn slosh_run_json(args: &[&str], timeout: Duration) -> serde_json::Value {
    let o = wait_output(spawn_slosh_run(args), timeout, "slosh run");
    finished(&o, &[]).unwrap_or_else(|| {
        panic!(
            "slosh run {args:?} printed no JSON: {}",
            String::from_utf8_lossy(&o.stdout)
        )
    })
}

/// Files of a run's iceoryx2 domain still present.
pub fn shm_files(run: &str) -> Vec<String> {
    let run = slosh_wire::RunName::new(run).expect("a valid run name");
    slosh_wire::run_files(&run)
        .iter()
        .map(|p| p.display().to_string())
        .collect()
}

/// Pids of the direct children of `parent` (from /proc/*/stat).
pub fn children_of(parent: u32) -> Vec<u32> {
    let mut v = Vec::new();
    if let Ok(rd) = std::fs::read_dir("/proc") {
        for e in rd.flatten() {
            let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
                continue;
            };
            let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
                continue;
            };
            // Field 4 (after the parenthesised comm) is the ppid.
            if let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r) {
                let f: Vec<&str> = rest.split_whitespace().collect();
                if f.get(1).and_then(|p| p.parse::<u32>().ok()) == Some(parent) {
                    v.push(pid);
                }
            }
        }
    }
    v
}

/// The first child of `parent` running the executable `exe`, waited for
/// up to `timeout` (a panic naming it after that).
pub fn child_named(parent: u32, exe: &str, timeout: Duration) -> u32 {
    let t0 = std::time::Instant::now();
    loop {
        let found = children_of(parent)
            .into_iter()
            .find(|p| exe_name(*p).as_deref() == Some(exe));
        if let Some(p) = found {
            return p;
        }
        assert!(t0.elapsed() < timeout, "no {exe} child of {parent}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The executable's file name of a process.
pub fn exe_name(pid: u32) -> Option<String> {
    std::fs::read_link(format!("/proc/{pid}/exe"))
        .ok()
        .and_then(|p| p.file_name().map(|f| f.to_string_lossy().into_owned()))
}

/// Socket inodes open in a process.
pub fn socket_inodes(pid: u32) -> Vec<u64> {
    let mut v = Vec::new();
    if let Ok(rd) = std::fs::read_dir(format!("/proc/{pid}/fd")) {
        for e in rd.flatten() {
            if let Ok(t) = std::fs::read_link(e.path()) {
                let t = t.to_string_lossy().into_owned();
                if let Some(n) = t.strip_prefix("socket:[").and_then(|s| s.strip_suffix(']')) {
                    if let Ok(i) = n.parse() {
                        v.push(i);
                    }
                }
            }
        }
    }
    v
}

/// Inodes of every IP (TCP/UDP, v4/v6) socket on the machine.
pub fn ip_socket_inodes() -> Vec<u64> {
    let mut v = Vec::new();
    for f in [
        "/proc/net/tcp",
        "/proc/net/tcp6",
        "/proc/net/udp",
        "/proc/net/udp6",
    ] {
        if let Ok(text) = std::fs::read_to_string(f) {
            for line in text.lines().skip(1) {
                if let Some(i) = line.split_whitespace().nth(9).and_then(|s| s.parse().ok()) {
                    v.push(i);
                }
            }
        }
    }
    v
}

/// Run one stack test at a time: every stack pins its chain to the same core
/// with SCHED_FIFO, so two at once would starve each other on 2 cores. Hold
/// the guard for the whole test.
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}
