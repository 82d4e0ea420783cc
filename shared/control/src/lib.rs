//! slosh-control: the closed-loop algorithms of thesis Chapter 3.
//!
//! * [`eso`]: linear (3.4) and nonlinear fal-type (3.3) extended state observer.
//! * [`smc`], [`tsmc`], [`lqr`], [`lmpc`]: tracking controllers behind the
//!   [`Controller`] trait, built by [`make_controller`].
//! * [`cbf`]: the CBF safety filter (3.55)-(3.70), closed form and QP.
//! * [`chain`]: the [`chain::Stage`] trait every stage of the loop
//!   implements, and the in-process chain that steps them in the
//!   processes' order.
//! * [`plant`]: the simulated plant, its disturbance and the actuator clamp.
//! * [`sim`]: the in-process closed loop (`slosh sim`) and phase judging.
//! * [`gate`]: the safety gate: veto, watchdogs, fallback and live swap,
//!   stepped by cycle (the safety-filter process runs it).
//! * [`stages`]: every stage built from a scenario, once (the in-process
//!   loops and the processes use the same constructors).
//! * [`stage`]: one controller id with its law, active or in shadow (the
//!   controller process runs it).
//! * [`gated`]: the in-process loop through the gate, with scheduled swaps
//!   and kills (`slosh sim --swap`), equal to the lockstep stack.
//! * [`indices`]: ISE/ITSE/IAE/ITAE and the sloshing figures.
//! * [`boxqp`], [`conenewton`], [`coneqp`]: the LMPC's structured QP
//!   solvers, on the dense Cholesky (`dense`) and the second-order cone
//!   algebra (`soc`) they share.
//!
//! Per-cycle methods are allocation-free (LMPC and the CBF-QP reuse one
//! clarabel solver and only overwrite its data), never panic and do no I/O.
#![warn(missing_docs)]

pub mod boxqp;
pub mod cbf;
pub mod chain;
mod common;
pub mod conenewton;
pub mod coneqp;
mod dense;
pub mod eso;
pub mod flatref;
pub mod gate;
pub mod gated;
pub mod indices;
pub mod lmpc;
pub mod lqr;
pub mod mj;
pub mod plant;
pub mod sim;
pub mod smc;
mod soc;
pub mod stage;
pub mod stages;
pub mod tsmc;

pub use cbf::{CbfFilter, CbfForm, CbfOutput, Refusal};
pub use eso::{Eso, Estimate};
pub use indices::{AxisIndices, Indices, IndicesSummary};
pub use plant::{PlantSim, SimAxis, WhiteNoise};
pub use sim::{SimResult, SimRow};
pub use slosh_model::{Input, Params, RefPoint, Reference, Q4};
pub use slosh_scenario::Law;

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
    /// Take over bumplessly: `offset` (what the plant applied minus this
    /// law's output, both averaged over the last cycles: see
    /// [`stage`]) is added to the following commands and fades with
    /// τ = 50 ms. No law stores it in an integral.
    fn init_bumpless(&mut self, offset: Input);
    /// Short name ("tsmc", "smc", "lqr", "lmpc").
    fn name(&self) -> &'static str;
    /// What its optimiser did, for a law that solves one per cycle (LMPC).
    fn solver_stats(&self) -> Option<SolverStats> {
        None
    }
}

/// The per-cycle optimiser's record (LMPC): a failed solve applies the
/// saturated SMC law instead, a slack cycle could not meet the η̄ cone.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SolverStats {
    /// Solves attempted.
    pub solves: u64,
    /// Solves that failed (the fallback law was applied).
    pub failures: u64,
    /// Cycles whose η̄ constraint needed the slack (σ > 0).
    pub slack_cycles: u64,
    /// Solves whose η̄ cones bound, answered by the structured
    /// interior-point solver.
    #[serde(default)]
    pub conic_solves: u64,
    /// Solves that went to the general solver (clarabel).
    #[serde(default)]
    pub clarabel_solves: u64,
}

impl SolverStats {
    /// The sum of two records (None + None = None).
    pub fn sum(a: Option<Self>, b: Option<Self>) -> Option<Self> {
        match (a, b) {
            (Some(a), Some(b)) => Some(Self {
                solves: a.solves + b.solves,
                failures: a.failures + b.failures,
                slack_cycles: a.slack_cycles + b.slack_cycles,
                conic_solves: a.conic_solves + b.conic_solves,
                clarabel_solves: a.clarabel_solves + b.clarabel_solves,
            }),
            (a, b) => a.or(b),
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
