//! slosh-control: the closed-loop algorithms of thesis Chapter 3.
//!
//! * [`eso`]: linear (3.4) and nonlinear fal-type (3.3) extended state observer.
//! * [`smc`], [`tsmc`], [`lqr`], [`lmpc`]: tracking controllers behind the
//!   [`Controller`] trait, built by [`make_controller`].
//! * [`cbf`]: the CBF safety filter (3.55)-(3.70), closed form and QP.
//! * [`sim`]: the in-process closed loop; its stages are public so a process
//!   can run exactly one of them.
//! * [`gate`]: the safety gate: veto, watchdogs, fallback and live swap,
//!   stepped by cycle (the safety-filter process runs it).
//! * [`indices`]: ISE/ITSE/IAE/ITAE and the sloshing figures.
//!
//! Per-cycle methods are allocation-free (LMPC and the CBF-QP reuse one
//! clarabel solver and only overwrite its data), never panic and do no I/O.
#![warn(missing_docs)]

pub mod cbf;
mod common;
pub mod eso;
pub mod flatref;
pub mod gate;
pub mod indices;
pub mod lmpc;
pub mod lqr;
pub mod mj;
pub mod sim;
pub mod smc;
pub mod tsmc;

use std::fmt;
use std::str::FromStr;

pub use cbf::{CbfFilter, CbfForm, CbfOutput, Refusal};
pub use eso::{Eso, Estimate};
pub use indices::{AxisIndices, Indices, IndicesSummary};
pub use sim::{PlantSim, SimResult, SimRow, WhiteNoise};
pub use slosh_model::{Input, Params, RefPoint, Reference, Q4};

/// A controller, observer or filter that cannot be built from its settings.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// A setting is out of range: the scenario field and the reason.
    #[error("{field}: {reason}")]
    Config {
        /// Dotted scenario field, e.g. `eso.sigma`.
        field: &'static str,
        /// Why it was refused.
        reason: String,
    },
    /// A numerical method failed (Riccati iteration, QP setup).
    #[error("{0}")]
    Numerical(String),
}

impl ControlError {
    pub(crate) fn config(field: &'static str, reason: impl Into<String>) -> Self {
        Self::Config {
            field,
            reason: reason.into(),
        }
    }
}

/// A tracking law: from the state estimate and the reference point to the
/// container acceleration command. Implementations are allocation-free.
pub trait Controller {
    /// One control period: the command for this cycle. `dt` is the period (s).
    fn step(&mut self, est: &Estimate, r: &RefPoint, dt: f64) -> Input;
    /// Prepare a live swap: set integrators / warm starts so that the first
    /// command after this call is ≈ `u_prev` (what the plant is applying).
    fn init_bumpless(&mut self, est: &Estimate, r: &RefPoint, u_prev: Input);
    /// Short name ("tsmc", "smc", "lqr", "lmpc").
    fn name(&self) -> &'static str;
}

/// The four tracking laws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Law {
    /// Terminal sliding mode control (3.32)-(3.36).
    Tsmc,
    /// Sliding mode control (3.20)-(3.23).
    Smc,
    /// LQR on the linearised model (4.1)-(4.3) with disturbance compensation.
    Lqr,
    /// Lyapunov MPC (3.29).
    Lmpc,
}

impl Law {
    /// All laws, in the thesis' table order.
    pub const ALL: [Law; 4] = [Law::Tsmc, Law::Lmpc, Law::Smc, Law::Lqr];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Law::Tsmc => "tsmc",
            Law::Smc => "smc",
            Law::Lqr => "lqr",
            Law::Lmpc => "lmpc",
        }
    }
}

impl fmt::Display for Law {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Law {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "tsmc" => Ok(Law::Tsmc),
            "smc" => Ok(Law::Smc),
            "lqr" => Ok(Law::Lqr),
            "lmpc" => Ok(Law::Lmpc),
            other => Err(format!(
                "unknown controller '{other}', expected tsmc, smc, lqr or lmpc"
            )),
        }
    }
}

/// Build a controller with the scenario's gains.
pub fn make_controller(
    law: Law,
    scenario: &slosh_scenario::Scenario,
    params: &Params,
) -> Result<Box<dyn Controller + Send>, ControlError> {
    let c = &scenario.controller;
    Ok(match law {
        Law::Tsmc => Box::new(tsmc::Tsmc::new(&c.tsmc, params)?),
        Law::Smc => Box::new(smc::Smc::new(&c.smc, params)?),
        Law::Lqr => Box::new(lqr::Lqr::new(&c.lqr, params)?),
        Law::Lmpc => Box::new(lmpc::Lmpc::new(&c.lmpc, &c.smc, &scenario.limits, params)?),
    })
}
