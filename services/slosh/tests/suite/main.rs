//! The command line's tests: one test binary (each file was one; linked once, the
//! suite builds minutes faster). `cargo test -p PKG --test suite NAME::`
//! runs one file's tests.

mod cli_completions;
mod cli_doctor;
mod cli_errors;
mod cli_exit_codes;
mod cli_model;
mod cli_moves;
mod cli_plot;
mod cli_retarget;
mod cli_set;
mod cli_sim;
mod cli_simulate_input;
mod cli_version;
