//! Fixed-size zero-copy samples and service names of the slosh loop.
//!
//! * [`samples`]: the `#[repr(C)]` samples exchanged through iceoryx2 shared
//!   memory (Measurement, Estimate, Command, Actuation, Trajectory,
//!   Control), each with `seq` and CLOCK_MONOTONIC stamps.
//! * [`status`]: the Status sample, and what it says (life cycle, stage
//!   event, reply), decoded and encoded in one place.
//! * [`tag`]: the layout/version tag every service carries as an attribute.
//! * [`services`]: service names derived from a run name, the services'
//!   settings, and opening them with the tag check (the loop contract).
//! * [`doorbell`]: the futex event that wakes a receiver.
//! * [`mode`]: the loop mode every process of a run is started in.
//! * [`stamp`]: the CLOCK_MONOTONIC clock of every stamp.
//!
//! The process runtime (exit codes, pacing, memory locking, statistics,
//! reports) is `slosh-node`; this crate is only the contract between the
//! processes. The hot-path types are plain data; everything that allocates
//! (opening services) happens before the first or after the last cycle.
#![warn(missing_docs)]

pub mod doorbell;
pub mod mode;
pub mod samples;
pub mod services;
pub mod stamp;
pub mod status;
pub mod tag;
pub mod variant;

pub use mode::Mode;
pub use samples::*;
pub use services::{
    clear_run, explain, release_run, run_files, Member, Pub, RunName, SendError, Stack, Sub, Topic,
    WireError,
};
pub use status::*;
pub use tag::{wire_tag, LAYOUT_TAG};
pub use variant::Slosh;
