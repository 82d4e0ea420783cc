//! The whole stack drives the simulated R88D-KN04H-ECT over EtherCAT on a
//! virtual rig (`[virtual_rig]`: a veth pair into a network namespace the
//! launcher makes), and the drive's own log says what the container did.
//! Needs root (namespaces, raw sockets): CI runs as root; without it these
//! tests fail and say so.
//! Grouped: moves (and stalls), the faults the bridge latches, and a drive
//! left standing in fault between runs.

mod drive;
mod faults;
mod moves;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use serde_json::Value;
use slosh_integration::*;

/// Section 4.2's first move alone (deploy/scenarios/sec42-out.toml): it
/// ends at 0.8 m, where the encoder's counts are checked.
fn sec42_out() -> String {
    std::fs::read_to_string(scenario("sec42-out")).unwrap()
}

const COUNTS_PER_M: f64 = 1_048_576.0 / 0.1;
const DIRECTION: f64 = -1.0;
/// The simulated encoder's count at x = 0 (slosh_drive_sim::Mechanics).
const OFFSET: f64 = 123_456.0;

fn need_root() {
    // SAFETY: geteuid has no preconditions.
    let uid = unsafe { libc::geteuid() };
    assert_eq!(
        uid, 0,
        "the virtual rig needs root to make a network namespace and open raw sockets (CI runs as root)"
    );
}

/// Names unique to this test process: its own namespace and interfaces.
struct Names {
    ns: String,
    host: String,
    drive: String,
}

fn names(tag: &str) -> Names {
    let id = std::process::id() % 100_000;
    Names {
        ns: format!("slt{id}{tag}"),
        host: format!("slt{id}{tag}h"),
        drive: format!("slt{id}{tag}d"),
    }
}

fn write_files(dir: &Path, n: &Names) -> (PathBuf, PathBuf) {
    // The caller writes the scenario.
    let scenario = dir.join("scenario.toml");
    let profile = dir.join("virtual-rig.toml");
    std::fs::write(
        &profile,
        format!(
            r#"
fifo = 50
mlockall = true
[placement]
plant = 1
eso = 1
controller = 1
safety = 1
canary = 1
planner = 0
launcher = 0
[bridge]
kind = "ethercat"
[bridge.ethercat]
interface = "{host}"
pulses_per_rev = 1048576
travel_per_rev = 0.1
direction = -1
soft_limits = [-0.05, 0.85]
exchange_cpu = 1
exchange_fifo = 50
[virtual_rig]
namespace = "{ns}"
drive_interface = "{drive}"
drive_cpu = 0
drive_fifo = 40
"#,
            host = n.host,
            ns = n.ns,
            drive = n.drive
        ),
    )
    .unwrap();
    (scenario, profile)
}

/// Whatever a run left, removed even when the test fails.
struct Cleanup<'a>(&'a Names);

impl Drop for Cleanup<'_> {
    fn drop(&mut self) {
        let lock = format!("/run/lock/slosh-ethercat-{}.lock", self.0.host);
        let _ = std::fs::remove_file(lock);
        let _ = Command::new("ip")
            .args(["link", "del", &self.0.host])
            .output();
        let _ = Command::new("ip")
            .args(["netns", "del", &self.0.ns])
            .output();
    }
}

fn leftovers(n: &Names) -> Vec<String> {
    let mut v = Vec::new();
    if Path::new("/sys/class/net").join(&n.host).exists() {
        v.push(format!("link {}", n.host));
    }
    if Path::new("/run/netns").join(&n.ns).exists() {
        v.push(format!("namespace {}", n.ns));
    }
    v
}

/// `slosh run` on the virtual rig: its exit code, JSON and the drive's log.
fn run_rig(tag: &str, extra: &[&str]) -> (Option<i32>, Value, Value, Names) {
    run_rig_with(tag, extra, &sec42_out(), |_| {})
}

/// Same, on `scenario_text`; `during(launcher pid)` runs while it runs.
fn run_rig_with(
    tag: &str,
    extra: &[&str],
    scenario_text: &str,
    during: impl FnOnce(u32),
) -> (Option<i32>, Value, Value, Names) {
    need_root();
    let n = names(tag);
    let dir = scratch(&format!("rig-{tag}"));
    let (scenario, profile) = write_files(&dir, &n);
    std::fs::write(&scenario, scenario_text).unwrap();
    let out = dir.join("out");
    let run = run_name(&format!("rig{tag}"));
    let (s, p, o) = (
        scenario.display().to_string(),
        profile.display().to_string(),
        out.display().to_string(),
    );
    let mut args = vec![
        s.as_str(),
        "--profile",
        &p,
        "--controller",
        "lqr",
        "--json",
        "--run",
        &run,
        "--out",
        &o,
    ];
    args.extend(extra);
    let child = spawn_slosh_run(&args);
    during(child.id());
    let o = wait_output(
        child,
        Duration::from_secs(120),
        "slosh run on the virtual rig",
    );
    let json: Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|_| {
        panic!(
            "no JSON (exit {:?}): {}",
            o.status.code(),
            String::from_utf8_lossy(&o.stderr)
        )
    });
    let drive: Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("drive.json")).expect("the drive wrote its log"),
    )
    .unwrap();
    assert!(
        shm_files(&run).is_empty(),
        "shared memory left: {:?}",
        shm_files(&run)
    );
    (o.status.code(), json, drive, n)
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// The run's alarm texts.
fn alarms(r: &Value) -> Vec<&str> {
    r["alarms"]
        .as_array()
        .map(|a| a.iter().filter_map(|v| v["text"].as_str()).collect())
        .unwrap_or_default()
}

/// The plant's safe stop is reported with `cause` and no other.
fn safe_stop_alarm_says(r: &Value, cause: &str) {
    let stops: Vec<&str> = alarms(r)
        .into_iter()
        .filter(|t| t.contains("plant safe stop"))
        .collect();
    assert_eq!(
        stops,
        [format!("{cause}: plant safe stop")],
        "{}",
        r["alarms"]
    );
}

fn kinds(r: &Value) -> Vec<&str> {
    r["violations"]
        .as_array()
        .map(|a| a.iter().filter_map(|v| v["kind"].as_str()).collect())
        .unwrap_or_default()
}

fn controlwords(drive: &Value) -> Vec<u64> {
    drive["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["event"] == "controlword")
        .map(|e| e["value"].as_u64().unwrap())
        .collect()
}

/// Spin for `stall` on `cpu` at SCHED_FIFO 70 every 100 ms while process
/// `pid` lives.
fn hog(pid: u32, cpu: usize, stall: Duration) {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; the calls only read
    // the set and the parameter given.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        assert_eq!(
            libc::sched_setaffinity(0, std::mem::size_of_val(&set), &set),
            0
        );
        let param = libc::sched_param { sched_priority: 70 };
        assert_eq!(libc::sched_setscheduler(0, libc::SCHED_FIFO, &param), 0);
    }
    let alive = format!("/proc/{pid}");
    while Path::new(&alive).exists() {
        let t = std::time::Instant::now();
        while t.elapsed() < stall {
            std::hint::spin_loop();
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The plant's own report of the run tagged `tag`.
fn plant_report(tag: &str) -> Value {
    let path = std::env::temp_dir()
        .join(format!("slosh-it-{}-rig-{tag}", std::process::id()))
        .join("out/plant.json");
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}
