//! What `slosh doctor` checks: whether this machine can hold the 1 kHz
//! loop (cores, SCHED_FIFO, locked memory, /dev/shm, the clock, the
//! binaries' layout tag, the runs' canary) and what a launch profile's
//! bridge needs of it. Each check says what it found and what is needed;
//! the command line prints them.

mod system;

use std::path::Path;

use serde::Serialize;
use serde_json::{json, Value};
use slosh_node::clock::cpus;
use slosh_node::process::WIRE_TAG_FLAG;
use slosh_wire::LAYOUT_TAG;

use crate::canary::Canary;
use crate::placement::Placement;
use system::*;

pub use system::try_fifo;

/// Memory a real-time process may lock: 17-18 MiB measured per process of
/// sec43 (VmLck), with room for the LMPC and larger trajectories.
pub const MEMLOCK_NEED: u64 = 64 << 20;
/// Free /dev/shm a run needs: its segments are a few MiB; with margin.
pub const SHM_NEED: u64 = 64 << 20;
/// The canary's p99 lateness must leave most of the 1 ms period.
pub const CANARY_P99_MAX_US: f64 = 300.0;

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

pub fn requirement(ok: bool, found: Value, need: impl Into<String>) -> Check {
    Check {
        required: true,
        ok,
        found,
        need: need.into(),
    }
}

pub fn info(found: Value, note: impl Into<String>) -> Check {
    Check {
        required: false,
        ok: true,
        found,
        need: note.into(),
    }
}

/// The machine's checks: `bins` holds the process binaries `binaries`,
/// `fifo` is the priority a run asks for; the canary runs `canary_s` s
/// where `placement` puts a run's, at `canary_fifo`.
pub fn machine_checks(
    bins: &Path,
    binaries: &[&str],
    fifo: i32,
    canary_s: f64,
    placement: &Placement,
    canary_fifo: Option<i32>,
) -> Vec<(&'static str, Check)> {
    let mut checks: Vec<(&'static str, Check)> = Vec::new();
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
    let tried = try_fifo(fifo);
    checks.push((
        "rt_priority",
        requirement(
            tried.is_ok(),
            json!({"rlimit_rtprio": rt_soft, "cap_sys_nice": nice, "fifo_try": tried.as_ref().err()}),
            format!("SCHED_FIFO {fifo} permitted (root, CAP_SYS_NICE or RLIMIT_RTPRIO >= {fifo})"),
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
    checks.push(("layout_tag", layout_check(bins, binaries)));
    checks.push(("canary", canary_check(canary_s, placement, canary_fifo)));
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
    checks
}

/// What a launch profile's bridge needs of this machine.
pub fn profile_checks(
    ethercat: Option<&slosh_bridge::ethercat::EthercatConfig>,
    virtual_rig: bool,
) -> Vec<(&'static str, Check)> {
    let mut v = Vec::new();
    let Some(ec) = ethercat else {
        return v;
    };
    if virtual_rig {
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
fn layout_check(bins: &Path, binaries: &[&str]) -> Check {
    let ours = format!("{LAYOUT_TAG:016x}");
    let mut found = serde_json::Map::new();
    let mut ok = true;
    for name in binaries {
        let tag = std::process::Command::new(bins.join(name))
            .arg(WIRE_TAG_FLAG)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
        ok &= tag.as_deref() == Some(ours.as_str());
        found.insert(
            (*name).into(),
            json!(tag.unwrap_or_else(|| "missing".into())),
        );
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
