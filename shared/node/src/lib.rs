//! slosh-node: the runtime every process of the slosh stack shares, so a
//! service main holds only what is its own.
//!
//! * [`args`]: the arguments every service takes.
//! * [`pace`]: the fixed-period pacer of the plant and the canary.
//! * [`plans`]: the first plan and the replans, held in place, switched by cycle.
//! * [`process`]: errors and exit codes, `main_with`, parent-death signal,
//!   umask, waiting for the trajectory and START, statistics files.
//! * [`clock`]: CLOCK_MONOTONIC, absolute-deadline sleeps, placement,
//!   memory locking and pre-faulting.
//! * [`wait`]: the loops' allocation-free wait (one futex_waitv over the
//!   sources' doorbells, with its deadline).
//! * [`runner`]: the loop of every stage woken by samples, written once.
//! * [`stats`]: hdrhistogram summaries and `.hgrm` percentile files.
//! * [`alloc`]: the counting allocator (allocations inside the loop).
//! * [`report`]: the typed statistics every process hands to the launcher.
//! * [`log`]: `-v`/`-q` for every process (tracing, iceoryx2's level).
//! * [`convert`]: wire samples to stage inputs and a decision to Actuation.
//!
//! The contract between the processes (samples, services, layout tag) is
//! `slosh-wire`; this crate only uses it.
#![warn(missing_docs)]

pub mod alloc;
pub mod args;
pub mod clock;
pub mod convert;
pub mod log;
pub mod pace;
pub mod plans;
pub mod process;
pub mod report;
pub mod runner;
pub mod stats;
pub mod wait;

pub use process::ProcError;
