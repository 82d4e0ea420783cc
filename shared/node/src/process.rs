//! What every slosh process does the same way: errors and exit codes,
//! logging, waiting for the trajectory and for START, statistics files.

use core::time::Duration;
use std::path::{Path, PathBuf};

use iceoryx2::sample::Sample;

use crate::stats::Latency;
use slosh_wire::samples::*;
use slosh_wire::services::{Member, Sub, WireError};
use slosh_wire::{Life, Status};

/// A process failure: bad input or a refused connection (exit 2), or a
/// failure while running (exit 1).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProcError {
    /// Bad arguments, scenario, or a stack that refuses us.
    #[error("{0}")]
    Input(String),
    /// Failed while running.
    #[error("{0}")]
    Failed(String),
    /// A signal or STOP arrived before the run started: leave quietly.
    #[error("stopped")]
    Stopped,
    /// Done, but the result breaks a limit (the planner's infeasible plan).
    #[error("{0}")]
    Violated(String),
}

impl From<WireError> for ProcError {
    /// A refused name or a stack built from other sources is the caller's
    /// input (exit 2); iceoryx2 failing to open or create is a failure (1).
    fn from(e: WireError) -> Self {
        match e {
            WireError::RunName { .. } | WireError::TagMismatch { .. } => {
                ProcError::Input(e.to_string())
            }
            WireError::Service { .. } | WireError::Node(_) => ProcError::Failed(e.to_string()),
        }
    }
}

impl From<slosh_wire::SendError> for ProcError {
    fn from(e: slosh_wire::SendError) -> Self {
        ProcError::Failed(e.to_string())
    }
}

/// Whether the signal that interrupted a wait was SIGINT or SIGTERM.
pub fn interrupted_by_termination() -> bool {
    iceoryx2_bb_posix::signal::SignalHandler::termination_requested()
}

impl ProcError {
    /// Exit code: 2 input/refused, 1 failed, 0 stopped.
    pub fn exit_code(&self) -> i32 {
        match self {
            ProcError::Input(_) => 2,
            ProcError::Failed(_) => 1,
            ProcError::Stopped => 0,
            ProcError::Violated(_) => 3,
        }
    }
}

/// Run a process' body: one line on stderr and the exit code on failure.
pub fn main_with(program: &str, body: impl FnOnce() -> Result<(), ProcError>) -> ! {
    // `slosh doctor` asks every installed binary for the tag it was built with.
    if std::env::args().nth(1).as_deref() == Some(WIRE_TAG_FLAG) {
        println!("{}", slosh_wire::wire_tag());
        std::process::exit(0);
    }
    // The launcher's -v/-q; iceoryx2's own log off unless -v.
    crate::log::init_from_env();
    owner_only();
    if let Err(e) = die_with_launcher() {
        eprintln!("{program}: {e}");
        std::process::exit(1);
    }
    let code = match body() {
        Ok(()) => 0,
        Err(ProcError::Stopped) => 0,
        Err(e) => {
            eprintln!("{program}: {e}");
            e.exit_code()
        }
    };
    std::process::exit(code)
}

/// The only argument with which a process prints its layout tag and exits.
pub const WIRE_TAG_FLAG: &str = "--wire-tag";

/// Environment variable through which the launcher gives its pid to the
/// processes it starts.
pub const LAUNCHER_PID_ENV: &str = "SLOSH_LAUNCHER_PID";

/// Started by a launcher (`SLOSH_LAUNCHER_PID` set): get SIGTERM (a clean
/// stop) when it dies, even by SIGKILL, so no orphan keeps the run's services
/// or the one Actuation publisher slot busy. Set here rather than between
/// fork and exec: a `pre_exec` hook makes the launcher fork (copying its
/// page tables while its canary thread waits on the chain's core) instead of
/// posix_spawn (vfork).
fn die_with_launcher() -> Result<(), String> {
    let Ok(v) = std::env::var(LAUNCHER_PID_ENV) else {
        return Ok(());
    };
    let launcher: i32 = v
        .parse()
        .map_err(|_| format!("{LAUNCHER_PID_ENV}: not a pid: '{v}'"))?;
    // SAFETY: prctl only sets this process' parent-death signal.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) };
    bound_realtime_runaway();
    // The launcher may have died before the prctl: then nobody reaps us.
    if std::os::unix::process::parent_id() as i32 != launcher {
        return Err("the launcher exited before this process started".into());
    }
    Ok(())
}

/// A SCHED_FIFO thread may run this long without blocking before the
/// kernel kills the process: every stage blocks once a cycle (1 ms), so
/// only a runaway gets near it.
pub const RUNAWAY_RT_LIMIT_US: u64 = 1_000_000;

/// A stage that spins at SCHED_FIFO starves its core's other stages, which
/// then cannot act on the launcher's death signal or a STOP, and it never
/// looks at its own: RLIMIT_RTTIME makes the kernel SIGKILL it, whoever is
/// scheduled (soft = hard: no SIGXCPU and no core file first).
fn bound_realtime_runaway() {
    let lim = libc::rlimit {
        rlim_cur: RUNAWAY_RT_LIMIT_US,
        rlim_max: RUNAWAY_RT_LIMIT_US,
    };
    // SAFETY: setrlimit reads the struct; a failure leaves the limit unset,
    // which is how every process ran before.
    if unsafe { libc::setrlimit(libc::RLIMIT_RTTIME, &lim) } != 0 {
        tracing::warn!(
            "RLIMIT_RTTIME: {}: a runaway real-time stage will not be killed",
            std::io::Error::last_os_error()
        );
    }
}

/// Make every file this process creates owner-only (umask 077). iceoryx2
/// 0.10 already creates its shm segments 0600, service files 0400 and
/// sockets 0600 whatever the umask (tests/faults checks under umask 000);
/// this also covers its directories and our statistics.
pub fn owner_only() {
    // SAFETY: umask only sets the process' file creation mask.
    unsafe {
        libc::umask(0o077);
    }
}

/// Wait (startup, not the hot path) for the planner's trajectory; the
/// sample stays in shared memory and is read in place for the whole run.
pub fn wait_trajectory(
    member: &Member,
    sub: &Sub<TrajectorySample>,
    timeout: Duration,
) -> Result<Sample<slosh_wire::Slosh, TrajectorySample, ()>, ProcError> {
    let t0 = std::time::Instant::now();
    loop {
        if let Some(s) = sub.next_in_place() {
            s.payload()
                .trajectory
                .validate()
                .map_err(|e| ProcError::Failed(format!("trajectory from the planner: {e}")))?;
            return Ok(s);
        }
        if let Some(c) = member.next_control() {
            if c.kind == control_kind::STOP {
                return Err(ProcError::Stopped);
            }
        }
        if member
            .stack()
            .node()
            .wait(Duration::from_millis(2))
            .is_err()
        {
            return Err(ProcError::Stopped);
        }
        if t0.elapsed() > timeout {
            return Err(ProcError::Failed(format!(
                "no trajectory from the planner within {} s",
                timeout.as_secs()
            )));
        }
    }
}

/// What a real-time process does when it is prepared: lock and pre-fault
/// its memory ([`crate::clock::prepare_realtime`]), then report READY with
/// the outcome. Returns the outcome (Err: why the memory is not locked; the
/// run goes on and the reason is reported).
pub fn ready_realtime(member: &Member) -> Result<(), String> {
    let locked = crate::clock::prepare_realtime();
    member.report(Status {
        state: Life::Ready.code(),
        id: member.id(),
        memory_locked: locked.is_ok() as u32,
        ..Default::default()
    });
    locked
}

/// Block on the Control listener until START (returned) or STOP / a
/// signal ([`ProcError::Stopped`]). READY must have been reported.
pub fn wait_start(member: &Member) -> Result<Control, ProcError> {
    let mut wait = crate::wait::Wait::new()?;
    let on_ctl = wait.on(member.control())?;
    loop {
        let woke = wait.within(Duration::from_millis(500))?;
        if woke.stop {
            return Err(ProcError::Stopped);
        }
        if !woke.has(on_ctl) {
            continue;
        }
        while let Some(c) = member.next_control() {
            match c.kind {
                control_kind::START => return Ok(c),
                control_kind::STOP => return Err(ProcError::Stopped),
                _ => {}
            }
        }
    }
}

/// Where a process writes its statistics: `--out`, else `runs/<run>`;
/// created owner-only if missing, refused if someone else could write to it.
pub fn out_dir(out: &Option<PathBuf>, run: &str) -> Result<PathBuf, ProcError> {
    let dir = out.clone().unwrap_or_else(|| Path::new("runs").join(run));
    slosh_outfile::prepare_dir(&dir).map_err(|e| ProcError::Input(e.to_string()))?;
    Ok(dir)
}

/// Write `value` as pretty JSON to `<dir>/<name>`, whole or not at all (the
/// launcher never reads half a file), never through a link.
pub fn write_json(dir: &Path, name: &str, value: &serde_json::Value) -> Result<(), ProcError> {
    let p = dir.join(name);
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| ProcError::Failed(format!("{}: {e}", p.display())))?;
    slosh_outfile::write(&p, text.as_bytes()).map_err(|e| ProcError::Failed(e.to_string()))
}

/// A stage's RUNNING heartbeat: a status every tenth of a second of cycles
/// carrying its compute p99 (recomputed once a second: the histogram walk
/// costs some µs) and whether its memory is locked.
pub struct Heartbeat {
    every: u64,
    p99_every: u64,
    p99_ns: u64,
    locked: bool,
}

impl Heartbeat {
    /// For a loop at `rate_hz`; `locked`: the outcome of [`ready_realtime`].
    pub fn new(rate_hz: f64, locked: bool) -> Self {
        let every = (rate_hz / 10.0).round().max(1.0) as u64;
        Self {
            every,
            p99_every: every * 10,
            p99_ns: 0,
            locked,
        }
    }

    /// Call once per cycle after `cycles` cycles; publishes when due.
    #[inline]
    pub fn beat(&mut self, member: &Member, cycles: u64, last_seq: u64, compute: &Latency) {
        if cycles == 0 || !cycles.is_multiple_of(self.every) {
            return;
        }
        if cycles == self.every || cycles.is_multiple_of(self.p99_every) {
            self.p99_ns = compute.p99_ns();
        }
        member.report(Status {
            state: Life::Running.code(),
            id: member.id(),
            cycles,
            last_seq,
            memory_locked: self.locked as u32,
            compute_p99_ns: self.p99_ns,
            ..Default::default()
        });
    }
}
