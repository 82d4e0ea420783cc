//! `slosh doctor [--json]`: can this machine run the 1 kHz loop? Checks the
//! requirements (CPUs, real-time priority, memory locking, /dev/shm, clock
//! resolution, the installed binaries' layout tag, the runs' canary on the
//! chain's core) and reports what matters for latency without being
//! required (kernel and preemption model, governor, isolated cores, SMT).
//! Exit 0 when every requirement holds, 3 with each failed one on its own
//! stderr line.

mod system;

use std::path::PathBuf;

use serde::Serialize;
use serde_json::{json, Value};
use slosh_node::clock::cpus;
use slosh_node::process::WIRE_TAG_FLAG;
use slosh_wire::LAYOUT_TAG;

use super::run::{DEFAULT_FIFO, PROCESS_BINARIES};
use crate::CliError;
use slosh_launch::canary::Canary;
use slosh_launch::placement::{parse_affinity, Placement, DEFAULT_AFFINITY};
use system::*;

/// Memory a real-time process may lock: 17-18 MiB measured per process of
/// sec43 (VmLck), with room for the LMPC and larger trajectories.
const MEMLOCK_NEED: u64 = 64 << 20;
/// Free /dev/shm a run needs: its segments are a few MiB; with margin.
const SHM_NEED: u64 = 64 << 20;
/// The canary's p99 lateness must leave most of the 1 ms period.
const CANARY_P99_MAX_US: f64 = 300.0;

/// Arguments of `slosh doctor`.
#[derive(clap::Args)]
pub struct Args {
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Length of the canary measurement (s). The default is about a sec43
    /// run: the runs' canary lasts the run, and a shorter one sees too few
    /// of the machine's rare late wake-ups to agree with it.
    #[arg(long, default_value_t = 12.0)]
    pub canary_s: f64,
    /// Where the process binaries are (default: next to this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Also check what this launch profile needs: for an EtherCAT drive,
    /// its interface (there and up), raw sockets, io_uring where chosen,
    /// interrupt coalescing; for a virtual rig, iproute2 and root. The
    /// canary then runs where the profile puts a run's, at its priority.
    #[arg(long)]
    pub profile: Option<PathBuf>,
}

/// One check: what was found and, for a requirement, whether it holds.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    /// A requirement (a failure makes the exit code 3) or information.
    pub required: bool,
    /// The requirement holds (always true for information).
    pub ok: bool,
    /// What was found.
    pub found: Value,
    /// What is needed, or what the finding means.
    pub need: String,
}

fn requirement(ok: bool, found: Value, need: impl Into<String>) -> Check {
    Check {
        required: true,
        ok,
        found,
        need: need.into(),
    }
}

fn info(found: Value, note: impl Into<String>) -> Check {
    Check {
        required: false,
        ok: true,
        found,
        need: note.into(),
    }
}

/// Run `slosh doctor`.
pub fn run(a: Args) -> Result<(), CliError> {
    if !(a.canary_s.is_finite() && a.canary_s > 0.0 && a.canary_s <= 600.0) {
        return Err(CliError::Input(format!(
            "--canary-s: must be in (0, 600] s, got {}",
            a.canary_s
        )));
    }
    let bins = match &a.bin_dir {
        Some(d) => d.clone(),
        None => std::env::current_exe()
            .ok()
            .and_then(|e| e.parent().map(PathBuf::from))
            .unwrap_or_else(|| PathBuf::from(".")),
    };
    let mut checks: Vec<(&str, Check)> = Vec::new();
    let n = cpus();
    checks.push((
        "cpus",
        requirement(
            n >= 2,
            json!(n),
            "2 or more: one carries the chain, one the rest",
        ),
    ));
    let (rt_soft, _) = rlimit(libc::RLIMIT_RTPRIO);
    let nice = has_capability(CAP_SYS_NICE);
    let fifo = try_fifo(DEFAULT_FIFO);
    checks.push((
        "rt_priority",
        requirement(
            fifo.is_ok(),
            json!({"rlimit_rtprio": rt_soft, "cap_sys_nice": nice, "fifo_try": fifo.as_ref().err()}),
            format!("SCHED_FIFO {DEFAULT_FIFO} permitted (root, CAP_SYS_NICE or RLIMIT_RTPRIO >= {DEFAULT_FIFO})"),
        ),
    ));
    let (ml_soft, _) = rlimit(libc::RLIMIT_MEMLOCK);
    let ipc_lock = has_capability(CAP_IPC_LOCK);
    let enough = ml_soft.is_none_or(|b| b >= MEMLOCK_NEED);
    checks.push((
        "memlock",
        requirement(
            enough || ipc_lock,
            json!({"rlimit_memlock": mib(ml_soft), "cap_ipc_lock": ipc_lock}),
            format!(
                "RLIMIT_MEMLOCK >= {} per process (or CAP_IPC_LOCK): every real-time process locks its memory",
                mib(Some(MEMLOCK_NEED))
            ),
        ),
    ));
    let shm = fs_space("/dev/shm");
    checks.push((
        "shm",
        requirement(
            shm.is_some_and(|(_, free)| free >= SHM_NEED),
            json!(shm.map(|(size, free)| json!({"size": mib(Some(size)), "free": mib(Some(free))}))),
            format!("/dev/shm mounted with {} free", mib(Some(SHM_NEED))),
        ),
    ));
    let res = clock_resolution_ns();
    checks.push((
        "clock_resolution",
        requirement(
            res <= 1000,
            json!(res),
            "CLOCK_MONOTONIC resolution <= 1000 ns (high-resolution timers)",
        ),
    ));
    checks.push(("layout_tag", layout_check(&bins)));
    let profile = a
        .profile
        .as_ref()
        .map(|p| super::run::profile::Profile::load(p))
        .transpose()?;
    // The canary where a run (with this profile) puts it, at its priority
    // where that is permitted.
    let affinity = profile.as_ref().and_then(|p| p.placement.as_ref()).map_or(
        DEFAULT_AFFINITY.to_string(),
        super::run::profile::affinity_of,
    );
    let placement = parse_affinity(&affinity)?;
    let want_fifo = profile
        .as_ref()
        .and_then(|p| p.fifo)
        .unwrap_or(DEFAULT_FIFO);
    let canary_fifo = (want_fifo > 0 && try_fifo(want_fifo).is_ok()).then_some(want_fifo);
    checks.push(("canary", canary_check(a.canary_s, &placement, canary_fifo)));
    let (release, version) = kernel();
    checks.push((
        "kernel",
        info(
            json!({"release": release, "version": version, "preemption": preemption(&version)}),
            "PREEMPT_RT lowers the timer lateness the canary measures",
        ),
    ));
    checks.push((
        "governor",
        info(
            json!(read(
                "/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor"
            )),
            "performance avoids frequency ramps (none: no cpufreq, e.g. a VM)",
        ),
    ));
    checks.push((
        "isolated_cores",
        info(
            json!({"isolated": read("/sys/devices/system/cpu/isolated"),
                   "nohz_full": read("/sys/devices/system/cpu/nohz_full")}),
            "an isolated core (isolcpus=, nohz_full=) for the chain, see deploy/README.md",
        ),
    ));
    checks.push((
        "smt",
        info(
            json!({"active": read("/sys/devices/system/cpu/smt/active"),
                   "cpu0_siblings": read("/sys/devices/system/cpu/cpu0/topology/thread_siblings_list")}),
            "the chain's core should not share a physical core with a busy sibling",
        ),
    ));
    if let Some(profile) = &profile {
        checks.extend(profile_checks(profile));
    }
    report(a.json, &checks)
}

/// What a launch profile's bridge needs of this machine.
fn profile_checks(p: &super::run::profile::Profile) -> Vec<(&'static str, Check)> {
    let mut v = Vec::new();
    let Some(ec) = &p.ethercat else {
        return v;
    };
    if p.virtual_rig.is_some() {
        let ip = std::process::Command::new("ip")
            .arg("-V")
            .output()
            .is_ok_and(|o| o.status.success());
        v.push((
            "virtual_rig",
            requirement(
                ip && unsafe { libc::geteuid() } == 0,
                json!({"iproute2": ip, "root": unsafe { libc::geteuid() } == 0}),
                "root and iproute2 (ip) to make the namespace and the veth pair",
            ),
        ));
        return v;
    }
    let iface = &ec.interface;
    let dir = std::path::Path::new("/sys/class/net").join(iface);
    let flags = read(&format!("/sys/class/net/{iface}/flags"))
        .and_then(|f| u32::from_str_radix(f.trim().trim_start_matches("0x"), 16).ok());
    let up = flags.is_some_and(|f| f & libc::IFF_UP as u32 != 0);
    v.push((
        "ethercat_interface",
        requirement(
            dir.exists() && up,
            json!({"interface": iface, "exists": dir.exists(), "up": up,
                   "operstate": read(&format!("/sys/class/net/{iface}/operstate")).map(|s| s.trim().to_string())}),
            format!("interface {iface} present and up (ip link set {iface} up)"),
        ),
    ));
    // SAFETY: a plain socket(2) that is closed at once.
    let fd = unsafe { libc::socket(libc::AF_PACKET, libc::SOCK_RAW, (0x88A4u16).to_be() as i32) };
    let raw = fd >= 0;
    let why = (!raw).then(|| std::io::Error::last_os_error().to_string());
    if raw {
        // SAFETY: fd is ours.
        unsafe { libc::close(fd) };
    }
    v.push((
        "raw_socket",
        requirement(
            raw,
            json!({"opened": raw, "error": why}),
            "raw Ethernet sockets (root or CAP_NET_RAW)",
        ),
    ));
    let uring = io_uring_allowed();
    let need_uring = ec.transport == slosh_bridge::ethercat::Transport::IoUring;
    let note = "io_uring: only needed with transport = \"io_uring\"";
    v.push((
        "io_uring",
        if need_uring {
            requirement(uring.is_ok(), json!(uring.as_ref().err()), note)
        } else {
            info(json!(uring.is_ok()), note)
        },
    ));
    let coalesce = std::process::Command::new("ethtool")
        .args(["-c", iface])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| {
            String::from_utf8_lossy(&o.stdout)
                .lines()
                .filter(|l| l.starts_with("rx-usecs:") || l.starts_with("tx-usecs:"))
                .map(|l| l.split_whitespace().collect::<Vec<_>>().join(" "))
                .collect::<Vec<_>>()
        });
    v.push((
        "interrupt_coalescing",
        info(
            json!(coalesce),
            format!("rx-usecs 0 answers each frame at once (ethtool -C {iface} rx-usecs 0; null: ethtool missing or not supported)"),
        ),
    ));
    v
}

/// Whether this process may set up an io_uring (seccomp and
/// kernel.io_uring_disabled can forbid it).
fn io_uring_allowed() -> Result<(), String> {
    let mut params = [0u8; 120];
    // SAFETY: io_uring_setup(2) with a zeroed params struct of its size.
    let fd = unsafe { libc::syscall(libc::SYS_io_uring_setup, 1u32, params.as_mut_ptr()) };
    if fd < 0 {
        return Err(std::io::Error::last_os_error().to_string());
    }
    // SAFETY: fd is ours.
    unsafe { libc::close(fd as i32) };
    Ok(())
}

/// Every process binary answers `--wire-tag` with this build's tag.
fn layout_check(bins: &std::path::Path) -> Check {
    let ours = format!("{LAYOUT_TAG:016x}");
    let mut found = serde_json::Map::new();
    let mut ok = true;
    for name in PROCESS_BINARIES {
        let tag = std::process::Command::new(bins.join(name))
            .arg(WIRE_TAG_FLAG)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
        ok &= tag.as_deref() == Some(ours.as_str());
        found.insert(name.into(), json!(tag.unwrap_or_else(|| "missing".into())));
    }
    requirement(
        ok,
        Value::Object(found),
        format!(
            "every process binary in {} built with tag {ours}",
            bins.display()
        ),
    )
}

/// The runs' canary (the same placement, priority and late threshold, see
/// `Canary::beside_chain`) for `secs`: the machine's own floor.
fn canary_check(secs: f64, placement: &Placement, fifo: Option<i32>) -> Check {
    let period = 1_000_000;
    let t0 = slosh_node::clock::now_ns() + 10 * period;
    let c = Canary::beside_chain(t0, period, placement, fifo, 1024);
    std::thread::sleep(std::time::Duration::from_secs_f64(secs + 0.01));
    let log = c.finish();
    let s = log.lateness.summary();
    requirement(
        s.count > 0 && s.p99 <= CANARY_P99_MAX_US,
        json!({"cpu": placement.canary_cpu(), "fifo": fifo, "seconds": secs, "lateness_us": s,
               "rephased_periods": log.rephased, "errors": log.errors}),
        format!("1 kHz wake-up lateness p99 <= {CANARY_P99_MAX_US} µs on the chain's core"),
    )
}

/// What to do about a failed check.
fn hint(name: &str) -> &'static str {
    match name {
        "cpus" => "run on a machine with two cores or more (the chain needs one to itself)",
        "rt_priority" => "run as root, or give the user CAP_SYS_NICE or an rtprio limit of 50 (deploy/README.md)",
        "memlock" => "raise the memlock limit (ulimit -l, or memlock in /etc/security/limits.conf) or run as root",
        "shm" => "give /dev/shm more room: mount -o remount,size=256M /dev/shm",
        "clock_resolution" => "boot a kernel with high-resolution timers (CONFIG_HIGH_RES_TIMERS)",
        "layout_tag" => "build the workspace again: cargo build --workspace --release",
        "canary" => "the machine wakes this core late: stop what else runs on it, isolate a core and use the performance governor (deploy/README.md), then check again",
        _ => "see deploy/README.md for what the rig's profile needs",
    }
}

/// A finding for people: numbers rounded, objects as `key value` pairs.
fn shown(v: &Value) -> String {
    match v {
        Value::Null => "none".into(),
        Value::Number(n) if n.is_f64() => {
            let x = n.as_f64().unwrap_or(f64::NAN);
            if x.abs() >= 100.0 {
                format!("{x:.0}")
            } else {
                format!("{x:.1}")
            }
        }
        Value::String(t) => t.clone(),
        Value::Array(a) if a.is_empty() => "none".into(),
        Value::Array(a) => a.iter().map(shown).collect::<Vec<_>>().join(", "),
        Value::Object(m) => m
            .iter()
            .map(|(k, v)| match v {
                Value::Object(_) => format!("{k} [{}]", shown(v)),
                _ => format!("{k} {}", shown(v)),
            })
            .collect::<Vec<_>>()
            .join(", "),
        other => other.to_string(),
    }
}

fn report(as_json: bool, checks: &[(&str, Check)]) -> Result<(), CliError> {
    let failed: Vec<String> = checks
        .iter()
        .filter(|(_, c)| c.required && !c.ok)
        .map(|(name, c)| format!("{name}: found {}, need {}", shown(&c.found), c.need))
        .collect();
    if as_json {
        let map: serde_json::Map<String, Value> = checks
            .iter()
            .map(|(k, c)| (k.to_string(), json!(c)))
            .collect();
        let violations: Vec<Value> = checks
            .iter()
            .filter(|(_, c)| c.required && !c.ok)
            .map(|(name, c)| json!({"kind": name, "text": c.need}))
            .collect();
        println!(
            "{}",
            json!({"schema": 1, "ok": failed.is_empty(), "checks": map, "violations": violations})
        );
    } else {
        for (name, c) in checks {
            let mark = match (c.required, c.ok) {
                (false, _) => "info",
                (true, true) => "ok",
                (true, false) => "FAIL",
            };
            println!("{mark:<4}  {name:<18} {}  ({})", shown(&c.found), c.need);
            if c.required && !c.ok {
                println!("      {:<18} what to do: {}", "", hint(name));
            }
        }
    }
    for f in &failed {
        eprintln!("slosh doctor: {f}");
    }
    if failed.is_empty() {
        Ok(())
    } else {
        Err(CliError::Violated(format!(
            "{} requirement(s) of the loop not met",
            failed.len()
        )))
    }
}
