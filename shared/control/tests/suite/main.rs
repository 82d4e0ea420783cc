//! slosh-control's integration tests: one test binary (each file was one; linked once, the
//! suite builds minutes faster). `cargo test -p PKG --test suite NAME::`
//! runs one file's tests.

mod cbf;
mod eso;
mod gate;
mod gated;
mod lmpc_solvers;
mod lqr;
mod moves;
mod sim;
mod tracking;
