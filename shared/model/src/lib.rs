//! slosh-model: the nonlinear mass-spring-damper model of liquid sloshing in a
//! cylindrical container, first mode only (thesis Chapter 2).
//!
//! * [`params`]: parameters from geometry and liquid, (2.1)-(2.4), (2.16).
//! * [`dynamics`]: the nonlinear 2D equations of motion (2.11)/(2.19).
//! * [`height`]: sloshing height (2.16) and wall heights (2.18).
//! * [`linear`]: the linearised model (4.1)-(4.2).
//! * [`integrate`]: fixed-step RK4 and adaptive Dormand-Prince 5(4).
//!
//! Everything here is plain maths: no clocks, threads or I/O, and the
//! per-step functions do not allocate.
#![warn(missing_docs)]

pub mod dynamics;
pub mod height;
pub mod integrate;
pub mod linear;
pub mod nan_null;
pub mod params;
pub mod reference;

pub use dynamics::{Input, Plant, PlantOptions, State, Q4};
pub use params::{ModelConfig, ParamError, Params};
pub use reference::{RefPoint, Reference};
