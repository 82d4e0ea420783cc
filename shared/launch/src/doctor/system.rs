//! What `slosh doctor` reads from the machine: /proc, /sys, rlimits,
//! capabilities, statvfs and the clock. Each function answers one question
//! and never fails (a missing file is "n/a").

use std::path::Path;

/// CAP_IPC_LOCK (mlockall beyond RLIMIT_MEMLOCK).
pub const CAP_IPC_LOCK: u32 = 14;
/// CAP_SYS_NICE (SCHED_FIFO beyond RLIMIT_RTPRIO).
pub const CAP_SYS_NICE: u32 = 23;

/// A sysfs/procfs file, trimmed; None if absent or empty.
pub fn read(path: &str) -> Option<String> {
    let s = std::fs::read_to_string(Path::new(path)).ok()?;
    let s = s.trim();
    (!s.is_empty()).then(|| s.to_string())
}

/// (soft limit, hard limit) of an rlimit; None = unlimited.
pub fn rlimit(resource: libc::__rlimit_resource_t) -> (Option<u64>, Option<u64>) {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: r is a valid, writable rlimit.
    unsafe { libc::getrlimit(resource, &mut r) };
    let f = |v: libc::rlim_t| (v != libc::RLIM_INFINITY).then_some(v);
    (f(r.rlim_cur), f(r.rlim_max))
}

/// Whether this process has capability `cap` in its effective set.
pub fn has_capability(cap: u32) -> bool {
    read("/proc/self/status")
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("CapEff:"))
                .and_then(|h| u64::from_str_radix(h.trim(), 16).ok())
        })
        .is_some_and(|eff| eff & (1u64 << cap) != 0)
}

/// Kernel release and version (uname -r, uname -v).
pub fn kernel() -> (String, String) {
    // SAFETY: utsname is plain data; uname fills it.
    let mut u: libc::utsname = unsafe { core::mem::zeroed() };
    // SAFETY: u is a valid, writable utsname.
    unsafe { libc::uname(&mut u) };
    let s = |f: &[libc::c_char]| {
        let b: Vec<u8> = f
            .iter()
            .take_while(|c| **c != 0)
            .map(|c| *c as u8)
            .collect();
        String::from_utf8_lossy(&b).into_owned()
    };
    (s(&u.release), s(&u.version))
}

/// The preemption model: `PREEMPT_RT`, `PREEMPT_DYNAMIC (<mode>)`,
/// `PREEMPT`, or `none/voluntary` from the version string.
pub fn preemption(version: &str) -> String {
    if read("/sys/kernel/realtime").as_deref() == Some("1") || version.contains("PREEMPT_RT") {
        return "PREEMPT_RT".into();
    }
    if version.contains("PREEMPT_DYNAMIC") {
        // The active mode is the bracketed one, e.g. "none voluntary (full)".
        let mode = read("/sys/kernel/debug/sched/preempt")
            .and_then(|m| {
                let a = m.find('(')?;
                let b = m[a..].find(')')?;
                Some(m[a + 1..a + b].to_string())
            })
            .unwrap_or_else(|| "mode unknown".into());
        return format!("PREEMPT_DYNAMIC ({mode})");
    }
    if version.contains("PREEMPT") {
        return "PREEMPT".into();
    }
    "none/voluntary".into()
}

/// Resolution of CLOCK_MONOTONIC (ns).
pub fn clock_resolution_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: ts is a valid, writable timespec.
    unsafe { libc::clock_getres(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// (size, free) of the file system at `path` (bytes).
pub fn fs_space(path: &str) -> Option<(u64, u64)> {
    let c = std::ffi::CString::new(path).ok()?;
    // SAFETY: statvfs is plain data; statvfs fills it.
    let mut v: libc::statvfs = unsafe { core::mem::zeroed() };
    // SAFETY: c is a valid C string and v a valid, writable statvfs.
    if unsafe { libc::statvfs(c.as_ptr(), &mut v) } != 0 {
        return None;
    }
    let f = v.f_frsize;
    Some((v.f_blocks * f, v.f_bavail * f))
}

/// Whether a thread of this process may take SCHED_FIFO at `priority`:
/// tried on a short-lived thread (the limit and capabilities say what
/// should work; the try says what does).
pub fn try_fifo(priority: i32) -> Result<(), String> {
    std::thread::spawn(move || slosh_node::clock::set_fifo(0, priority))
        .join()
        .unwrap_or_else(|_| Err("probe thread panicked".into()))
}

/// Bytes as MiB text ("unlimited" for None).
pub fn mib(v: Option<u64>) -> String {
    match v {
        Some(b) => format!("{:.0} MiB", b as f64 / (1 << 20) as f64),
        None => "unlimited".into(),
    }
}
