//! Fixed-size zero-copy samples and service names of the slosh loop.
//!
//! * [`samples`]: the `#[repr(C)]` samples exchanged through iceoryx2 shared
//!   memory (Measurement, Estimate, Command, Actuation, Trajectory, Status,
//!   Control), each with `seq` and CLOCK_MONOTONIC stamps.
//! * [`tag`]: the layout/version tag every service carries as an attribute.
//! * [`services`]: service names derived from a run name, the services'
//!   settings, and opening them with the tag check (the loop contract).
//! * [`clock`]: monotonic nanoseconds, absolute-deadline sleeps, placement.
//! * [`wake`]: absolute-instant wake-ups for WaitSets (sub-millisecond).
//! * [`stats`]: hdrhistogram summaries and `.hgrm` percentile files.
//!
//! The hot-path types are plain data; everything that allocates (opening
//! services, writing statistics) happens before the first or after the last
//! cycle.
#![warn(missing_docs)]

pub mod alloc;
pub mod clock;
pub mod mode;
pub mod process;
pub mod samples;
pub mod services;
pub mod stats;
pub mod tag;
pub mod wake;

pub use mode::Mode;
pub use process::ProcError;
pub use samples::*;
pub use services::{release_run, Member, Pub, RunName, Stack, Sub, Topic, WireError};
pub use tag::{wire_tag, LAYOUT_TAG};
