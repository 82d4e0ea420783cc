//! Subcommands, one module each.

pub mod model;
pub mod simulate_input;
pub mod plan;
pub mod compare;
