//! What a run is launched with: every choice the command line made, in
//! the form the processes take it.

use std::path::PathBuf;

use slosh_bridge::BridgeKind;
use slosh_control::gated::{cycle_of, warmup_start};
use slosh_control::{CbfForm, Law};
use slosh_plan::replan::Retarget;
use slosh_scenario::Scenario;
use slosh_wire::{Mode, RunName};

use crate::{LaunchError, Placement};

/// A swap prepared before the run: its law, the switch cycle and the
/// first cycle of its warm-up.
#[derive(Debug, Clone, Copy)]
pub struct Scheduled {
    pub law: Law,
    pub switch_at: u64,
    pub from: u64,
}

/// Check `--swap LAW@T` against the scenario: the warm-up of each must fit
/// after the start and after the previous switch.
pub fn schedule(swaps: &[(Law, f64)], scenario: &Scenario) -> Result<Vec<Scheduled>, LaunchError> {
    let rate = scenario.loop_.rate_hz;
    let warmup = scenario.faults.swap_warmup_cycles.max(1);
    let mut v: Vec<(Law, f64)> = swaps.to_vec();
    v.sort_by(|a, b| a.1.total_cmp(&b.1));
    let mut out: Vec<Scheduled> = Vec::new();
    for (law, t) in v {
        let switch_at = cycle_of(t, rate);
        let from = warmup_start(switch_at, warmup);
        let earliest = out.last().map_or(1, |p| p.switch_at + 1);
        if from < earliest {
            return Err(LaunchError::Input(format!(
                "--swap {law}@{t}: its {warmup}-cycle warm-up (faults.swap_warmup_cycles) must start after {}",
                if out.is_empty() { "cycle 0".to_string() } else { format!("the previous switch (cycle {})", earliest - 1) }
            )));
        }
        out.push(Scheduled {
            law,
            switch_at,
            from,
        });
    }
    Ok(out)
}

/// Everything a run is launched with.
#[derive(Debug, Clone)]
pub struct Spec {
    /// The scenario, loaded (with its overrides).
    pub scenario: Scenario,
    /// The file the processes read it from.
    pub scenario_file: PathBuf,
    /// The scenario as the user named it, for `slosh ps` (with its `--set`).
    pub scenario_shown: String,
    pub set_shown: Vec<String>,
    pub run: RunName,
    /// The run directory (reports, rows).
    pub out: PathBuf,
    /// Where the process binaries are.
    pub bins: PathBuf,
    pub placement: Placement,
    /// The chain's SCHED_FIFO priority (None: normal).
    pub fifo: Option<i32>,
    pub mode: Mode,
    /// The law of controller 1.
    pub controller: Law,
    pub cbf: Option<CbfForm>,
    pub seed: u64,
    pub spin_us: u64,
    pub bridge: BridgeKind,
    /// The profile the plant reads `[bridge.ethercat]` from.
    pub bridge_profile: Option<PathBuf>,
    /// The plant writes its rows.
    pub plant_rows: bool,
    /// Flight log file.
    pub record: Option<PathBuf>,
    /// Live view address.
    pub live: Option<String>,
    /// How long the live view stays open after the run (s).
    pub live_grace_s: f64,
    /// Gains file of every controller.
    pub gains: Option<PathBuf>,
    /// `--inject` of controller 1, and of every swapped-in one.
    pub inject: Vec<String>,
    pub inject_swap: Vec<String>,
    pub allow_infeasible: bool,
    pub retarget: Vec<Retarget>,
    /// Run this long (s) instead of to the plan's end.
    pub duration: Option<f64>,
    /// Run until stopped.
    pub hold: bool,
    /// Measure the wake-up floor before START (realtime).
    pub probe: bool,
    pub scheduled: Vec<Scheduled>,
    /// The build's git revision, for the recorder's header.
    pub git_rev: String,
}

impl Spec {
    /// The arguments every process takes.
    pub fn common(&self) -> Vec<String> {
        vec![
            "--run".into(),
            self.run.as_str().into(),
            "--scenario".into(),
            self.scenario_file.display().to_string(),
            "--out".into(),
            self.out.display().to_string(),
        ]
    }

    /// Controller `id`'s arguments.
    pub fn controller_args(&self, law: Law, id: u32, extra: &[String]) -> Vec<String> {
        let mut v = self.common();
        v.extend([
            "--law".into(),
            law.name().into(),
            "--id".into(),
            id.to_string(),
        ]);
        v.extend(extra.iter().cloned());
        v
    }

    /// A swapped-in controller's arguments beyond its law and id.
    pub fn swap_extra(&self, gains: Option<&PathBuf>) -> Vec<String> {
        let mut extra = Vec::new();
        if let Some(g) = gains.or(self.gains.as_ref()) {
            extra.extend(["--gains".into(), g.display().to_string()]);
        }
        for i in &self.inject_swap {
            extra.extend(["--inject".into(), i.clone()]);
        }
        extra
    }
}
