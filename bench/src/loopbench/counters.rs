//! Syscalls and context switches per cycle of one lane: `perf stat`
//! attached to the lane's processes (the plant, this process, and its
//! stage processes) while it runs an untimed block. Counted apart from the
//! timed blocks so that perf's tracepoint costs no latency there.

use std::process::{Command, Stdio};
use std::time::Duration;

use serde_json::{json, Value};

/// The events counted, as perf names them.
const EVENTS: [&str; 2] = ["raw_syscalls:sys_enter", "context-switches"];

/// Run `block` (it runs `cycles` cycles) with perf attached to `pids`;
/// the counts divided by `cycles`. Null (with the reason) when perf cannot
/// count here.
pub fn per_cycle(
    pids: &[u32],
    cycles: u64,
    block: impl FnOnce() -> Result<(), String>,
) -> Result<Value, String> {
    let list = pids
        .iter()
        .map(u32::to_string)
        .collect::<Vec<_>>()
        .join(",");
    let perf = Command::new("perf")
        .args(["stat", "-x", ",", "-e", &EVENTS.join(","), "-p", &list])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn();
    let Ok(perf) = perf else {
        block()?;
        return Ok(json!({"error": "perf is not installed"}));
    };
    // perf attaches before it counts; it says nothing when it has.
    std::thread::sleep(Duration::from_millis(300));
    let ran = block();
    // SAFETY: kill(2) on our own child, which we have not reaped yet.
    unsafe { libc::kill(perf.id() as i32, libc::SIGINT) };
    let out = perf.wait_with_output().map_err(|e| format!("perf: {e}"))?;
    ran?;
    let text = String::from_utf8_lossy(&out.stderr);
    let count = |event: &str| -> Option<f64> {
        text.lines().find_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f.len() > 2 && f[2] == event)
                .then(|| f[0].parse::<f64>().ok())
                .flatten()
        })
    };
    match (count(EVENTS[0]), count(EVENTS[1])) {
        (Some(sys), Some(cs)) => Ok(json!({
            "syscalls": sys / cycles as f64,
            "context_switches": cs / cycles as f64,
            "cycles": cycles,
            "processes": pids.len(),
        })),
        _ => Ok(json!({"error": format!("perf counted nothing: {}", text.trim())})),
    }
}
