//! The bridge the profile names: the simulated plant, or the EtherCAT
//! drive with its liquid model from the scenario.

use slosh_bridge::ethercat::{EthercatBridge, Link, Setup};
use slosh_bridge::{BridgeError, BridgeSection};
use slosh_model::{Params, Reference};
use slosh_node::plans::PlanFeed;
use slosh_node::ProcError;
use slosh_scenario::Scenario;

/// A bridge error as the process' error: a bad profile is the caller's
/// input (exit 2), a device that fails is a failure (exit 1).
pub fn bridge_error(e: BridgeError) -> ProcError {
    match e {
        BridgeError::Config(m) => ProcError::Input(m),
        BridgeError::Device(m) => ProcError::Failed(m),
    }
}

/// The EtherCAT bridge of the profile at `profile`, its liquid model from
/// the scenario; the exchange thread placed as the profile says.
pub fn ethercat_bridge(
    profile: Option<&std::path::Path>,
    scenario: &Scenario,
    params: &Params,
    plans: &PlanFeed,
) -> Result<EthercatBridge, ProcError> {
    let path = profile.ok_or_else(|| {
        ProcError::Input("--bridge ethercat needs --bridge-profile (the launch profile)".into())
    })?;
    let choice = BridgeSection::from_profile(path).map_err(ProcError::Input)?;
    let cfg = choice.ethercat.ok_or_else(|| {
        ProcError::Input(format!(
            "{}: bridge.kind is not \"ethercat\"",
            path.display()
        ))
    })?;
    // The rig drives x only: a plan that moves y cannot run on it.
    let schedule = plans.schedule();
    let t_f = schedule.duration();
    let y0 = scenario.start.y;
    let moves_y = (0..=200).any(|i| (schedule.at(t_f * i as f64 / 200.0).q[3] - y0).abs() > 1e-9);
    let setup = Setup {
        params: *params,
        start: [scenario.start.x, scenario.start.y],
        dt: 1.0 / scenario.loop_.rate_hz,
        substeps: scenario.loop_.plant_substeps,
        u_bound: scenario.limits.u_hard(),
        moves_y,
    };
    let (cpu, fifo) = (cfg.exchange_cpu, cfg.exchange_fifo);
    let on_thread = std::sync::Arc::new(move || slosh_node::clock::place_thread(cpu, fifo));
    Ok(EthercatBridge::new(
        cfg,
        setup,
        Link::Interface { on_thread },
    ))
}
