//! The child processes of a run: started off the real-time path, placed
//! when prepared, moved off the chain before they are stopped, reaped.
//!
//! Every child starts at normal priority on the core that does not carry
//! the chain (exec, linking, joining the stack, building its stage and
//! locking its memory never compete with the running chain); only once it
//! reported READY does it get the placement its role asks for.

use std::path::Path;
use std::process::{Child, Command as Proc, Stdio};
use std::time::{Duration, Instant};

use serde::Serialize;
use slosh_node::clock::{now_ns, set_affinity, set_fifo, set_normal};
use slosh_node::process::LAUNCHER_PID_ENV;
use slosh_wire::{control_kind, Control, ProcessKind, Pub};

use crate::supervisor::Role;
use crate::{LaunchError, Placement};

/// One placement decision, kept for the report ("where each process ran
/// and why").
#[derive(Debug, Clone, Serialize)]
pub struct Placed {
    /// What happened: spawn, ready, shadow, promote, retire.
    pub at: &'static str,
    /// CPU pinned to (None: left to the kernel).
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority (None: normal).
    pub fifo: Option<i32>,
    /// Why there.
    pub why: String,
    /// What the kernel refused, if anything.
    pub errors: Vec<String>,
}

/// A started child.
pub struct Spawned {
    /// What it is.
    pub kind: ProcessKind,
    /// The process.
    pub child: Child,
    /// Controller id (controllers), else 0.
    pub id: u32,
    /// Exited during the run (a fault): excluded from the final exit check.
    pub faulted: bool,
    /// How it ended, once reaped mid-run.
    pub exited: Option<Exit>,
    /// Placement history.
    pub placed: Vec<Placed>,
}

impl Spawned {
    /// OS pid.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Whether it is process (`kind`, `id`) and still running.
    pub fn is(&self, kind: ProcessKind, id: u32) -> bool {
        self.kind == kind && self.id == id && self.exited.is_none()
    }

    /// Its name in reports: `controller-<id>` for controllers.
    pub fn key(&self) -> String {
        match self.kind {
            ProcessKind::Controller => format!("controller-{}", self.id),
            k => k.name().to_string(),
        }
    }

    /// Give it the placement of `role`.
    pub fn place_as(
        &mut self,
        at: &'static str,
        role: Role,
        p: &Placement,
        fifo: Option<i32>,
        why: String,
    ) {
        let (cpu, fifo) = p.of_role(role, self.kind, fifo);
        self.place(at, cpu, fifo, why);
    }

    /// Pin to `cpu` with SCHED_FIFO `fifo` (None: normal priority).
    pub fn place(&mut self, at: &'static str, cpu: Option<usize>, fifo: Option<i32>, why: String) {
        let pid = self.pid() as i32;
        let mut errors = Vec::new();
        if let Some(c) = cpu {
            if let Err(e) = set_affinity(pid, c) {
                errors.push(e);
            }
        }
        let r = match fifo {
            Some(p) => set_fifo(pid, p),
            None => set_normal(pid),
        };
        if let Err(e) = r {
            errors.push(e);
        }
        for e in &errors {
            tracing::warn!("placement of {} ({at}) not applied: {e}", self.key());
        }
        self.placed.push(Placed {
            at,
            cpu,
            fifo,
            why,
            errors,
        });
    }
}

/// Start `bins/slosh-<kind>` with `args`, off the chain at normal priority.
pub fn spawn(
    bins: &Path,
    kind: ProcessKind,
    id: u32,
    args: &[String],
    placement: &Placement,
) -> Result<Spawned, LaunchError> {
    let exe = bins.join(format!("slosh-{}", kind.name()));
    let mut cmd = Proc::new(&exe);
    // No pre_exec hook: std then starts the child with posix_spawn (vfork),
    // which does not copy the launcher's page tables; the child sets its own
    // parent-death signal (slosh_node::process).
    cmd.env(LAUNCHER_PID_ENV, std::process::id().to_string());
    let child = cmd
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|e| LaunchError::Failed(format!("cannot start {}: {e}", exe.display())))?;
    let mut s = Spawned {
        kind,
        child,
        id,
        faulted: false,
        exited: None,
        placed: Vec::new(),
    };
    let cpu = if kind == ProcessKind::Planner {
        placement.cpu_of(kind)
    } else {
        placement.off_chain_cpu()
    };
    s.place(
        "spawn",
        cpu,
        None,
        "prepared off the chain's core at normal priority".into(),
    );
    Ok(s)
}

/// Send STOP to everyone.
pub fn stop_all(control: &Pub<Control>, seq: &mut u64) {
    *seq += 1;
    let _ = control.send(Control {
        seq: *seq,
        stamp_ns: now_ns(),
        kind: control_kind::STOP,
        ..Default::default()
    });
}

/// How a child ended.
#[derive(Debug, Clone)]
pub struct Reaped {
    pub kind: ProcessKind,
    pub id: u32,
    pub pid: u32,
    /// None: killed by a signal.
    pub code: Option<i32>,
    /// Exited during the run, at this cycle (None: it ran to the end).
    pub exited_at: Option<u64>,
}

/// A process that exited during the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exit {
    /// Exit code (None: killed by a signal).
    pub code: Option<i32>,
    /// The cycle the launcher had seen when it found the process exited.
    pub cycle: u64,
}

/// Wait for every child: SIGTERM to those left after `term_after`,
/// SIGKILL after twice that.
pub fn reap(children: &mut [Spawned], term_after: Duration) -> Vec<Reaped> {
    let timeout = 2 * term_after;
    let t0 = Instant::now();
    let mut codes: Vec<Option<Option<i32>>> = vec![None; children.len()];
    let mut termed = false;
    loop {
        for (i, c) in children.iter_mut().enumerate() {
            if codes[i].is_none() {
                if let Some(e) = c.exited {
                    codes[i] = Some(e.code);
                } else if let Ok(Some(st)) = c.child.try_wait() {
                    codes[i] = Some(st.code());
                }
            }
        }
        if codes.iter().all(Option::is_some) || t0.elapsed() > timeout {
            break;
        }
        // A process started just before STOP (a late swap) may have missed
        // it: SIGTERM is a termination request iceoryx2 turns into a clean
        // stop.
        if !termed && t0.elapsed() > term_after {
            termed = true;
            for (i, c) in children.iter().enumerate() {
                if codes[i].is_none() {
                    // SAFETY: kill(2) of our own child.
                    unsafe { libc::kill(c.child.id() as i32, libc::SIGTERM) };
                }
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    for (i, c) in children.iter_mut().enumerate() {
        if codes[i].is_none() {
            tracing::warn!("{} did not stop, killing it", c.key());
            let _ = c.child.kill();
            codes[i] = Some(c.child.wait().ok().and_then(|s| s.code()));
        }
    }
    children
        .iter()
        .zip(codes)
        .map(|(c, code)| Reaped {
            kind: c.kind,
            id: c.id,
            pid: c.child.id(),
            code: code.flatten(),
            exited_at: c.exited.map(|e| e.cycle),
        })
        .collect()
}
