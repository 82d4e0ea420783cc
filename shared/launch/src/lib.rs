//! The launcher of the multi-process stack, as a library: `slosh run` is a
//! thin command over it.
//!
//! A run is described by a [`Spec`]; [`supervise`] starts every process
//! off the chain's core, waits until each is prepared, places it, sends
//! START and supervises the loop until the plant is done. The policy
//! (start-up, the CPU budget, swaps, restarts, every child's exit) is the
//! pure [`Supervisor`], tested by stepping; [`exec`] only does the I/O.
//!
//! - [`children`]: spawning, placing and reaping the processes;
//! - [`placement`]: which CPU each process gets (`--affinity`);
//! - [`lock`], [`rundir`], [`live_status`]: the run's name, its private
//!   runtime directory and the status `slosh ps` reads;
//! - [`probe`], [`canary`]: the wake-up floor and the machine's own
//!   lateness, measured beside the run;
//! - [`virtual_rig`]: a simulated EtherCAT drive in a network namespace.

pub mod canary;
pub mod children;
pub mod doctor;
mod exec;
pub mod live_status;
pub mod lock;
pub mod placement;
pub mod probe;
pub mod rundir;
mod spec;
pub mod supervise;
pub mod supervisor;
pub mod virtual_rig;

pub use lock::{RequestTurn, RunLock};
pub use placement::{parse_affinity, Placement};
pub use spec::{schedule, Scheduled, Spec};
pub use supervise::{supervise, Outcome};
pub use supervisor::{Failure, Supervisor};

/// Why a launch or a run failed.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The caller's input is wrong (a run name taken, a bad swap time, a
    /// file refused): field and reason in one line.
    #[error("{0}")]
    Input(String),
    /// Something failed while launching or running.
    #[error("{0}")]
    Failed(String),
    /// A request waited past its time for its turn; nothing was sent.
    #[error("{0}")]
    Busy(String),
    /// The supervisor ended the run (a process lost at start-up, the plant
    /// stopped).
    #[error(transparent)]
    Ended(#[from] Failure),
    /// Stopped by a signal: where, and what that means for the result.
    #[error("{0}")]
    Interrupted(String),
}
