//! slosh-replay: the loop's chain and flight-recorder logs: a log replayed
//! offline through the loop's stages (`slosh replay`), and an in-process
//! run written as a log (`slosh sim --record`).
//!
//! * [`log`]: the log read into the run's scenario, settings and samples.
//! * [`chain`]: the observer, the controllers and the safety gate, built
//!   as the processes build them and stepped through the same
//!   [`slosh_control::chain::Stage`] trait, each fed what its process was
//!   fed.
//! * [`agree`]: the replayed samples against the recorded ones, bit for
//!   bit, and the replayed chain written as a log.
//! * [`sim_log`]: the in-process loop's cycles written as the stack's
//!   processes would have published them.
#![warn(missing_docs)]

pub mod agree;
pub mod chain;
pub mod log;
pub mod sim_log;

pub use chain::{replay, Replayed};
pub use log::Log;

/// A replay that cannot be done.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    /// The log or the settings asked for are not usable (the caller's input).
    #[error("{0}")]
    Input(String),
    /// Writing a log failed.
    #[error("{0}")]
    Failed(String),
}
