//! Every stage of the loop built from a scenario, once: the in-process
//! chain ([`crate::chain::Chain`]), `slosh replay`, the loop benchmark and
//! the stack's processes use these same constructors, so a process runs
//! exactly the stage the in-process loop runs.

use slosh_model::{Params, Reference};
use slosh_scenario::{Law, Scenario};

use crate::cbf::{CbfFilter, CbfForm};
use crate::chain::Observer;
use crate::eso::Eso;
use crate::gate::{Gate, GateConfig};
use crate::indices::Indices;
use crate::plant::{PlantSim, SimAxis, WhiteNoise};
use crate::stage::{ControllerStage, Phase};
use crate::{make_controller, ControlError};

/// The plant with its disturbance and the indices judged on its true state.
pub struct PlantStage {
    /// The simulated plant at the scenario's start with the disturbance
    /// of `seed`.
    pub axis: SimAxis,
    /// Tables 4.2/4.3 indices for a plan arriving at `t_f`.
    pub indices: Indices,
}

/// The model parameters of a scenario.
pub fn params_of(scenario: &Scenario) -> Result<Params, ControlError> {
    Params::from_config(&scenario.model).map_err(|e| ControlError::config("model", e.to_string()))
}

/// The plant as the plant process builds it; its indices judge the run
/// against where `reference` ends (its last plan's goal and arrival).
pub fn make_plant(
    scenario: &Scenario,
    seed: u64,
    reference: &dyn Reference,
) -> Result<PlantStage, ControlError> {
    let (t_f, goal) = end_of(reference);
    let params = params_of(scenario)?;
    let rate = scenario.loop_.rate_hz;
    if !(rate.is_finite() && rate > 0.0) {
        return Err(ControlError::config(
            "loop.rate_hz",
            format!("must be finite and > 0, got {rate}"),
        ));
    }
    Ok(PlantStage {
        axis: SimAxis {
            plant: PlantSim::new(scenario, &params),
            noise: WhiteNoise::new(&scenario.disturbance, rate, seed)?,
        },
        indices: Indices::new(&params, scenario.limits.eta_max, t_f, goal, 1.0 / rate),
    })
}

/// Where a reference ends: its arrival time and the container's position there.
pub fn end_of(reference: &dyn Reference) -> (f64, (f64, f64)) {
    let t_f = reference.duration();
    let q = reference.at(t_f).q;
    (t_f, (q[2], q[3]))
}

/// The gate settings the safety-filter process uses (lockstep has no wall
/// clock to be late against).
pub fn gate_config(scenario: &Scenario, realtime: bool) -> GateConfig {
    let f = &scenario.faults;
    let rate = scenario.loop_.rate_hz;
    let period_ns = (1e9 / rate).round() as u64;
    GateConfig {
        dt: 1.0 / rate,
        controller_timeout: f.controller_timeout_cycles.max(1),
        observer_timeout: f.observer_timeout_cycles.max(1),
        warmup: f.swap_warmup_cycles.max(1),
        track_propagated: f.track_propagated_cycles,
        max_age_ns: if realtime {
            2 * period_ns
        } else {
            u64::MAX / 4
        },
    }
}

/// The gate as the safety-filter process builds it: the CBF of `form`, or
/// without one (`None`) a closed-form filter kept for the bounds and the
/// fallback law with filtering off.
pub fn make_gate(
    scenario: &Scenario,
    form: Option<CbfForm>,
    realtime: bool,
) -> Result<Gate, ControlError> {
    let params = params_of(scenario)?;
    let dt = 1.0 / scenario.loop_.rate_hz;
    let cbf = CbfFilter::new(
        form.unwrap_or(CbfForm::ClosedForm),
        &scenario.cbf,
        &scenario.limits,
        &params,
    )?;
    let cbf = match form {
        Some(_) => cbf.with_eso(scenario.cbf.robust, &scenario.eso, dt),
        None => cbf,
    };
    let mut gate = Gate::new(gate_config(scenario, realtime), cbf, &params, 1);
    gate.set_filtering(form.is_some());
    // LQR follows the reference while a controller is replaced: it is
    // stateless (a fresh start costs nothing) and recovers from the largest
    // errors of the four laws (tests/gated.rs).
    gate.set_tracker(make_controller(Law::Lqr, scenario, &params)?);
    Ok(gate)
}

/// The observer as the observer process builds it: reset to the measured
/// start (the container at rest at `start`).
pub fn make_eso(scenario: &Scenario) -> Result<Eso, ControlError> {
    let params = params_of(scenario)?;
    let mut eso = Eso::new(&scenario.eso, &params)?;
    eso.reset(PlantSim::new(scenario, &params).measure());
    Ok(eso)
}

/// The observer stage: [`make_eso`]'s observer at the loop period.
pub fn make_observer(scenario: &Scenario) -> Result<Observer, ControlError> {
    Ok(Observer::new(
        make_eso(scenario)?,
        1.0 / scenario.loop_.rate_hz,
    ))
}

/// A controller stage of `law` with id `id` as the controller process
/// builds it.
pub fn make_stage(
    scenario: &Scenario,
    law: Law,
    id: u32,
    phase: Phase,
) -> Result<ControllerStage, ControlError> {
    let params = params_of(scenario)?;
    Ok(ControllerStage::new(
        make_controller(law, scenario, &params)?,
        id,
        phase,
        scenario.limits.u_hard(),
        1.0 / scenario.loop_.rate_hz,
    ))
}
