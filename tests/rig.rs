//! The whole stack drives the simulated R88D-KN04H-ECT over EtherCAT on a
//! virtual rig (`[virtual_rig]`: a veth pair into a network namespace the
//! launcher makes), and the drive's own log says what the container did.
//! Needs root (namespaces, raw sockets): CI runs as root; without it these
//! tests fail and say so.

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

#[test]
fn the_stack_moves_the_container_0_8_m_over_ethercat_on_a_virtual_rig() {
    let _g = serial();
    let (code, r, drive, n) = run_rig("ok", &[]);
    let _clean = Cleanup(&n);
    // Exit 0, or 3 for deadline misses only: this VM loses its CPUs now and
    // then (misses are measured in bench/, as in the other stack tests).
    assert!(
        code == Some(0) || code == Some(3) && kinds(&r) == [NOISE],
        "exit {code:?}: {:?}",
        r["violations"]
    );
    assert_eq!(r["bridge"]["kind"], "ethercat");
    assert!(r["bridge"]["fault"].is_null(), "{}", r["bridge"]);
    assert_eq!(r["bridge"]["liquid"], "model");
    let d = &r["bridge"]["drive"];
    assert_eq!(d["exchanges"], r["cycles"], "one exchange per cycle: {d}");
    // What the drive did, from its own log: the container's true position
    // and sloshing, and the encoder in counts with the configured direction.
    let x = f(&drive["x0"]);
    assert!((x - 0.8).abs() < 2e-3, "the container ended at {x} m");
    let eta = f(&drive["eta_peak"]);
    assert!(eta > 0.01 && eta <= 0.05, "true peak sloshing {eta} m");
    let counts = f(&drive["position_counts"]) - OFFSET;
    assert!(
        (counts - DIRECTION * 0.8 * COUNTS_PER_M).abs() < 2e-3 * COUNTS_PER_M,
        "{counts} counts for 0.8 m"
    );
    // A smooth command: with the encoder's lagging x0 fed back raw, every
    // law chattered at ±u_hard (32.4 m/s² here) on this rig; with reads
    // not dated to t_k, LQR spiked to 9.4-17.8; with a first-order pull a
    // stall of the VM spiked it to 8.7-25.9; 5.92-5.93 with the
    // second-order correction (the plan's own peak is about 6).
    let u = f(&plant_report("ok")["max_abs_u_applied"]);
    assert!(u <= 8.1, "largest |u| applied {u} m/s² (u_max 8.1)");
    let following = f(&d["following_peak_m"]);
    assert!(
        following > 0.0 && following < 5e-3,
        "following error peak {following} m (limit 10 mm)"
    );
    // The model-based liquid estimate followed the true liquid.
    assert!(
        (f(&r["max_eta"]) - eta).abs() < 2e-3,
        "estimated {} vs true {eta}",
        r["max_eta"]
    );
    // PRE-OP: the revision 2 PDOs and mode 9, before SAFE-OP.
    let ev = drive["events"].as_array().unwrap();
    let safe_op = ev
        .iter()
        .position(|e| e["event"] == "al" && e["to"] == 4)
        .expect("SAFE-OP");
    let writes: Vec<(u64, u64, u64)> = ev[..safe_op]
        .iter()
        .filter(|e| e["event"] == "sdo_write" && e["abort"] == 0)
        .map(|e| {
            (
                e["index"].as_u64().unwrap(),
                e["sub"].as_u64().unwrap(),
                e["value"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        writes,
        [
            (0x1C12, 0, 0),
            (0x1C12, 1, 0x1702),
            (0x1C12, 0, 1),
            (0x1C13, 0, 0),
            (0x1C13, 1, 0x1B04),
            (0x1C13, 0, 1),
            (0x6060, 0, 9)
        ]
    );
    assert_eq!(
        controlwords(&drive),
        [0x00, 0x06, 0x07, 0x0F, 0x07, 0x06, 0x00]
    );
    assert_eq!(drive["al_state"], 1, "the drive is back in INIT");
    assert!(leftovers(&n).is_empty(), "left behind: {:?}", leftovers(&n));
}

/// A real-time hog on the loop's core (SCHED_FIFO above the stack) stalls
/// the plant 2.5 ms every 100 ms: each stall re-phases the plant's schedule
/// while the drive holds its set-point, and the container really is ahead
/// of the model by up to 4 mm. The move still ends at 0.8 m and the input
/// stays within u_max: the bridge's correction enters as a small
/// acceleration (it was a one-cycle jolt, and LQR swung to u_hard, 32.4).
#[test]
fn stalls_of_the_plant_mid_move_neither_spike_u_nor_move_the_goal() {
    let _g = serial();
    let (code, r, drive, n) = run_rig_with("st", &[], &sec42_out(), |pid| {
        std::thread::spawn(move || hog(pid, 1, Duration::from_micros(2500)));
    });
    let _clean = Cleanup(&n);
    assert!(
        code == Some(0) || code == Some(3) && kinds(&r) == [NOISE],
        "exit {code:?}: {:?}",
        r["violations"]
    );
    assert!(r["bridge"]["fault"].is_null(), "{}", r["bridge"]);
    let plant = plant_report("st");
    assert!(
        f(&plant["rephased_periods"]) >= 10.0,
        "the hog stalled the plant: {} periods re-phased",
        plant["rephased_periods"]
    );
    let x = f(&drive["x0"]);
    assert!((x - 0.8).abs() < 2e-3, "the container ended at {x} m");
    let u = f(&plant["max_abs_u_applied"]);
    assert!(u <= 8.1, "largest |u| applied {u} m/s² (u_max 8.1)");
    assert!(leftovers(&n).is_empty(), "left behind: {:?}", leftovers(&n));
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
    // (as faults.rs judges a safe stop: below 0.02 m/s).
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

#[test]
fn sec42_both_phases_on_the_virtual_rig_end_within_2_mm_of_each_goal() {
    let _g = serial();
    let text = std::fs::read_to_string(scenario("sec42")).unwrap();
    let (code, r, drive, n) = run_rig_with("42", &[], &text, |_| {});
    let _clean = Cleanup(&n);
    assert!(
        code == Some(0) || code == Some(3) && kinds(&r) == [NOISE],
        "exit {code:?}: {:?}",
        r["violations"]
    );
    let phases = r["phase_errors"].as_array().expect("phase_errors");
    assert_eq!(phases.len(), 2, "{phases:?}");
    for (i, p) in phases.iter().enumerate() {
        let e = f(&p["error"]);
        assert!(e <= 2e-3, "phase {} ends {e} m off: {p}", i + 1);
    }
    assert!(f(&r["max_eta"]) <= 0.05, "peak {}", r["max_eta"]);
    // Back at 0 m, at rest, by the drive's own account.
    let x = f(&drive["x0"]);
    assert!(x.abs() < 2e-3, "the container ended at {x} m");
    let eta = f(&drive["eta_peak"]);
    assert!(eta > 0.01 && eta <= 0.05, "true peak sloshing {eta} m");
    assert!(leftovers(&n).is_empty(), "left behind: {:?}", leftovers(&n));
}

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
