//! Where each process goes: `--affinity NAME=CPU,...`, the chain's core
//! and the one beside it.

use std::collections::BTreeMap;

use slosh_node::clock::cpus;
use slosh_wire::ProcessKind;

use crate::supervisor::Role;
use crate::LaunchError;

/// The placement measured best on the 2-core machine (docs/results.md, "Loop latency"):
/// the whole chain and the canary on CPU 1 (a wake-up on the same core
/// costs a few µs, across cores tens), planner and launcher on CPU 0.
pub const DEFAULT_AFFINITY: &str =
    "plant=1,eso=1,controller=1,safety=1,canary=1,planner=0,launcher=0";

/// Where each process goes.
#[derive(Debug, Clone, Default)]
pub struct Placement {
    /// CPU per process name.
    pub cpu: BTreeMap<String, usize>,
}

const PLACEABLE: [&str; 7] = [
    "plant",
    "eso",
    "controller",
    "safety",
    "planner",
    "canary",
    "launcher",
];

/// Parse `--affinity` (`none` or empty: the kernel places everything).
pub fn parse_affinity(s: &str) -> Result<Placement, LaunchError> {
    let mut p = Placement::default();
    let n = cpus();
    // The default needs two CPUs; on one, leave placement to the kernel.
    if s.trim().is_empty() || s == "none" || (s == DEFAULT_AFFINITY && n < 2) {
        return Ok(p);
    }
    for item in s.split(',') {
        let (k, v) = item
            .split_once('=')
            .ok_or_else(|| LaunchError::Input(format!("--affinity: '{item}' is not NAME=CPU")))?;
        let k = k.trim();
        if !PLACEABLE.contains(&k) {
            return Err(LaunchError::Input(format!(
                "--affinity: unknown process '{k}', expected one of {}",
                PLACEABLE.join(", ")
            )));
        }
        let cpu: usize = v.trim().parse().map_err(|_| {
            LaunchError::Input(format!("--affinity: CPU '{v}' of {k} is not a number"))
        })?;
        if cpu >= n {
            return Err(LaunchError::Input(format!(
                "--affinity: CPU {cpu} of {k} does not exist (this machine has {n})"
            )));
        }
        p.cpu.insert(k.to_string(), cpu);
    }
    Ok(p)
}

impl Placement {
    /// The CPU that carries the chain (the plant's), if placed.
    pub fn chain_cpu(&self) -> Option<usize> {
        self.cpu.get("plant").copied()
    }

    /// The CPU that does not carry the chain: where processes are prepared
    /// (the launcher's, else the planner's, else any other than the chain's).
    pub fn off_chain_cpu(&self) -> Option<usize> {
        let chain = self.chain_cpu()?;
        self.cpu
            .get("launcher")
            .or_else(|| self.cpu.get("planner"))
            .copied()
            .filter(|c| *c != chain)
            .or_else(|| (0..cpus()).find(|c| *c != chain))
    }

    /// The CPU of process `kind` (None: left to the kernel).
    pub fn cpu_of(&self, kind: ProcessKind) -> Option<usize> {
        self.cpu.get(kind.name()).copied()
    }

    /// CPU and SCHED_FIFO priority of `role` for process `kind`.
    pub fn of_role(
        &self,
        role: Role,
        kind: ProcessKind,
        fifo: Option<i32>,
    ) -> (Option<usize>, Option<i32>) {
        match role {
            Role::Chain => (self.cpu_of(kind), fifo),
            Role::Beside => (self.off_chain_cpu(), fifo),
            Role::Off => (self.off_chain_cpu(), None),
        }
    }
}
