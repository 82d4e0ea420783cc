//! slosh-reference: the planned trajectory as every process of the loop
//! reads it, without the optimiser that made it.
//!
//! * [`flat`]: the approximate flat output (2.39) and its inverse
//!   (2.40)-(2.43), (2.51)-(2.52): reference states and inputs from z(t).
//! * [`polynomial`]: evaluation of the rest-to-rest polynomial (2.56) and
//!   the via cubic (2.59).
//! * [`trajectory`]: the fixed-capacity, plain-old-data [`Trajectory`] the
//!   planner fills and publishes as one shared-memory sample.
//! * [`schedule`]: the first plan and the replans after it, switched at
//!   the same cycle by every stage.
//!
//! `slosh-plan` (which solves for trajectories) and `slosh-wire` (which
//! carries them) both depend on this crate, so the process contract does
//! not depend on the optimiser.
#![warn(missing_docs)]

pub mod flat;
pub mod polynomial;
pub mod schedule;
pub mod trajectory;

pub use flat::{FlatDerivs, FlatModel};
pub use schedule::{first_cycle_at, Schedule, ScheduleError, SCHEDULE_CAPACITY};
pub use trajectory::{Trajectory, TrajectoryData, MAX_SEGMENTS};

/// Why a trajectory could not be built or was refused. One line each.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// A planner setting the representation cannot hold.
    #[error("{field}: {reason}")]
    Invalid {
        /// Dotted field path, e.g. `planner.r`.
        field: &'static str,
        /// Why.
        reason: String,
    },
    /// A received sample is malformed (version, counts, non-finite values).
    #[error("invalid trajectory: {0}")]
    Malformed(String),
}
