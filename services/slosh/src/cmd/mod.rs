//! Subcommands, one module each.

pub mod compare;
pub mod doctor;
pub mod drive;
pub mod export;
pub mod gains;
pub mod model;
pub mod plan;
pub mod plot;
pub mod ps;
pub mod replay;
pub mod report;
pub mod retarget;
pub mod run;
pub mod scenario_set;
pub mod seconds;
pub mod sim;
pub mod simulate_input;
pub mod swap;
pub mod values;
pub mod verdict;
