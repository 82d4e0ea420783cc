//! What the supervisor hears ([`Event`]) and what it tells the launcher to
//! do ([`Action`]).

use std::path::PathBuf;

use slosh_control::Law;
use slosh_wire::ProcessKind;

/// Where a swap request came from (for the reply and the alarm text).
#[derive(Debug, Clone, PartialEq)]
pub enum Origin {
    /// `slosh swap`, answered with [`Action::Reply`] carrying this seq.
    Cli(u64),
    /// The fault policy (restart or swap-to of a lost controller).
    Policy,
}

/// Something the launcher observed.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A process is prepared (READY), with its compute p99 (ns; a
    /// controller's from its dry run, 0 if it has none).
    Ready {
        kind: ProcessKind,
        id: u32,
        compute_p99_ns: u64,
    },
    /// A heartbeat's compute p99 (ns) of a running process.
    Compute {
        kind: ProcessKind,
        id: u32,
        compute_p99_ns: u64,
    },
    /// The safety filter made `to` active at `cycle`.
    Switched { from: u32, to: u32, cycle: u64 },
    /// The safety filter refused the swap to `to` at `cycle`.
    Refused { to: u32, cycle: u64 },
    /// The safety filter reports the active controller `id` silent.
    Silent { id: u32, cycle: u64 },
    /// ... and back.
    Recovered { id: u32 },
    /// A child process exited (`code` None: killed by a signal).
    Exited {
        kind: ProcessKind,
        id: u32,
        code: Option<i32>,
        cycle: u64,
    },
    /// Swap to `law` (gains file for the new process, if any).
    Request {
        law: Law,
        gains: Option<PathBuf>,
        origin: Origin,
    },
    /// The safety filter receives no estimates (the observer is alive but
    /// silent, or lost).
    ObserverSilent { cycle: u64 },
    /// The safety filter receives estimates again.
    ObserverRecovered { cycle: u64 },
    /// Time passed (nothing else happened).
    Tick,
}

/// Where a process runs; the executor turns it into a CPU and a priority.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// A chain stage: its own CPU (`--affinity`) at the chain's priority.
    Chain,
    /// Beside the chain: the other core at the chain's priority.
    Beside,
    /// Off the chain at normal priority.
    Off,
}

/// Why the run cannot go on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Failure {
    /// A process exited before it reported READY.
    #[error("{} exited during startup ({}); see its message above", kind.name(), how(*code))]
    StartupExit {
        kind: ProcessKind,
        id: u32,
        code: Option<i32>,
    },
    /// Processes still not READY when start-up timed out.
    #[error("not ready after {after_s} s: {}", names(missing))]
    NotReady {
        missing: Vec<ProcessKind>,
        after_s: u64,
    },
    /// The plant stopped with an error during the run.
    #[error("plant stopped during the run ({}); see its message above", how(*code))]
    PlantStopped { code: Option<i32> },
}

/// "exit code N" or "killed".
pub fn how(code: Option<i32>) -> String {
    code.map_or_else(|| "killed".to_string(), |c| format!("exit code {c}"))
}

fn names(kinds: &[ProcessKind]) -> String {
    kinds
        .iter()
        .map(|k| k.name())
        .collect::<Vec<_>>()
        .join(", ")
}

/// What the launcher must do, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Every expected process is prepared and placed: start the loop.
    Proceed,
    /// Give process (`kind`, `id`) the placement of `role` (`at`: the
    /// step of its life, `why`: for the report).
    Place {
        kind: ProcessKind,
        id: u32,
        at: &'static str,
        role: Role,
        why: String,
    },
    /// Start controller `id` (`law`) off the chain, at normal priority.
    Spawn {
        id: u32,
        law: Law,
        gains: Option<PathBuf>,
    },
    /// Place shadow `id` beside the chain and ask the safety filter to warm
    /// it up.
    Shadow { id: u32 },
    /// Tell `slosh swap` the swap to `id` was refused (as the safety
    /// filter tells a refusal).
    AnnounceRefusal { id: u32 },
    /// Cancel the warm-up of `id` in the safety filter (its process died).
    AbortSwap { id: u32 },
    /// Move `id` off the chain and below the chain's priority, then stop it.
    Retire { id: u32 },
    /// Tell the safety filter's fallback to brake to rest (no controller
    /// is coming back).
    Brake,
    /// Start a replacement observer off the chain, at normal priority.
    SpawnObserver,
    /// Start the planner again (late joiners need its plan).
    SpawnPlanner,
    /// This process's exit is a fault the run goes on without: it does not
    /// fail the run's final exit check.
    Faulted { kind: ProcessKind, id: u32 },
    /// Report.
    Alarm { cycle: u64, text: String },
    /// Answer `slosh swap` request `seq` with the id started (0: refused).
    Reply { seq: u64, id: u32 },
    /// The plant finished the move: the run ends.
    Finish,
    /// The run cannot go on.
    Fail(Failure),
}
