//! slosh-record's integration tests: one test binary (each file was one; linked once, the
//! suite builds minutes faster). `cargo test -p PKG --test suite NAME::`
//! runs one file's tests.

mod common;
mod fuzz;
mod log;
mod mcap;
