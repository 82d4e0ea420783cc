//! slosh-plan's integration tests: one test binary (each file was one; linked once, the
//! suite builds minutes faster). `cargo test -p PKG --test suite NAME::`
//! runs one file's tests.

mod baseline;
mod common;
mod flat;
mod line;
mod moves;
mod r2r;
mod replan;
mod timeopt;
