//! What every process hands to the launcher when it exits: one typed
//! statistics file per process (`<out>/<process>.json`), written whole or
//! not at all ([`write`]) and read back typed ([`read`]). The JSON keys are
//! the ones users and scripts already read; a NaN is written as `null` and
//! read back as NaN.

use std::collections::BTreeMap;
use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use slosh_control::gate::{AlarmKind, SwapEvent, VetoCounts};
use slosh_control::indices::IndicesSummary;
use slosh_model::nan_null;

use crate::process::{write_json, ProcError};
use crate::stats::Summary;

/// Statistics file names, one per process kind.
pub mod file {
    /// The plant's.
    pub const PLANT: &str = "plant.json";
    /// The observer's.
    pub const ESO: &str = "eso.json";
    /// The safety filter's.
    pub const SAFETY: &str = "safety.json";
    /// The planner's.
    pub const PLANNER: &str = "planner.json";
    /// Controller `id`'s.
    pub fn controller(id: u32) -> String {
        format!("controller-{id}.json")
    }
}

/// Whether a real-time process locked its memory, or why not.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MemoryLock {
    /// mlockall succeeded (and the stack was pre-faulted).
    pub memory_locked: bool,
    /// Why not, when it did not.
    pub memory_lock_error: Option<String>,
}

impl MemoryLock {
    /// From the outcome of `clock::prepare_realtime`.
    pub fn from_outcome(r: &Result<(), String>) -> Self {
        Self {
            memory_locked: r.is_ok(),
            memory_lock_error: r.as_ref().err().cloned(),
        }
    }
}

/// The fields every report starts with.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// `plant`, `eso`, `controller`, `safety` or `planner`.
    pub process: String,
    /// Its pid.
    pub pid: u32,
}

impl Header {
    /// This process, as `process`.
    pub fn this(process: &str) -> Self {
        Self {
            process: process.into(),
            pid: std::process::id(),
        }
    }
}

/// The replans a stage took (see [`crate::plans::PlanFeed`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PlanStats {
    /// Replans taken.
    pub replans: u64,
    /// Replans that arrived after their switch time (this stage switched late).
    pub late: u64,
    /// Plan samples refused (malformed, or the schedule full).
    pub refused: u64,
    /// Cancels taken (the plan in force published again).
    #[serde(default)]
    pub cancels: u64,
}

impl From<&crate::plans::PlanFeed> for PlanStats {
    fn from(f: &crate::plans::PlanFeed) -> Self {
        Self {
            replans: f.replans,
            late: f.late,
            refused: f.refused,
            cancels: f.cancels,
        }
    }
}

/// One replan request and what became of it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ReplanRecord {
    /// Request id (0: scheduled with `--retarget`).
    pub request: u64,
    /// A cancel (`slosh retarget --cancel`): `goal` is the goal in force
    /// again, `t_s` the dropped switch.
    #[serde(default)]
    pub cancel: bool,
    /// New goal (m).
    pub goal: [f64; 2],
    /// Obstacles the request added.
    pub obstacles_added: usize,
    /// Earliest switch time asked for (s).
    pub requested_at: f64,
    /// Switch time t_s (s).
    pub t_s: Option<f64>,
    /// First cycle on the new plan.
    pub switch_cycle: Option<u64>,
    /// The new plan's end (s).
    pub t_end: Option<f64>,
    /// Published (the old plan goes on otherwise).
    pub accepted: bool,
    /// Why not.
    pub reason: String,
    /// Planning time (ms).
    pub solve_ms: f64,
    /// SOCPs solved.
    pub socp_solves: usize,
    /// Live requests: from the request being sent to the plan published (ms).
    pub latency_ms: Option<f64>,
}

/// The plant / servo bridge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantReport {
    /// Who wrote it.
    #[serde(flatten)]
    pub header: Header,
    /// Its memory lock.
    #[serde(flatten)]
    pub memory: MemoryLock,
    /// `realtime` or `lockstep`.
    pub mode: String,
    /// Cycles run.
    pub cycles: u64,
    /// Cycles START asked for.
    pub planned_cycles: u64,
    /// Stopped before `planned_cycles` (STOP or a signal).
    pub stopped_early: bool,
    /// The loop period (ns).
    pub period_ns: u64,
    /// CLOCK_MONOTONIC instant of cycle 0 (ns).
    pub t0_ns: u64,
    /// Periods whose Actuation arrived after the deadline.
    pub deadline_misses: u64,
    /// Those deadlines (ns, the first ones up to a capacity).
    pub miss_deadlines_ns: Vec<u64>,
    /// Actuations that arrived after their period.
    pub late_actuations: u64,
    /// Periods skipped after a stall (the clock re-phased).
    pub rephased_periods: u64,
    /// Cycles braked by the plant's own safe stop.
    pub safe_stop_cycles: u64,
    /// Cycle the safe stop began at.
    pub safe_stop_from: Option<u64>,
    /// Largest |u| applied (m/s²).
    #[serde(deserialize_with = "nan_null::f64")]
    pub max_abs_u_applied: f64,
    /// The servo's bound (m/s²).
    pub u_max: f64,
    /// Actuations with a non-finite input (held instead).
    pub non_finite_received: u64,
    /// Actuations beyond the servo's bound (clamped).
    pub beyond_bound_received: u64,
    /// Container velocity at the end (m/s).
    #[serde(deserialize_with = "nan_null::pair")]
    pub v_final: [f64; 2],
    /// Final spin before each period (µs).
    pub spin_us: u64,
    /// Heap allocations inside the loop.
    pub loop_allocations: u64,
    /// Disturbance seed.
    pub seed: u64,
    /// The plan's duration (s).
    pub t_f: f64,
    /// Latency histograms by name (`e2e`, `hop_*`, `compute_*`, µs).
    pub hist: BTreeMap<String, Summary>,
    /// Tables 4.2/4.3 indices on the true state.
    pub indices: IndicesSummary,
    /// The 8 states at the end.
    #[serde(deserialize_with = "nan_null::vec")]
    pub x_final: Vec<f64>,
    /// Replans taken.
    #[serde(default)]
    pub plans: PlanStats,
    /// With the scenario's moves: how each phase ended, judged on the true
    /// state as `slosh sim` judges it (`slosh_control::sim::PhaseJudge`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phase_errors: Option<Vec<slosh_control::sim::PhaseError>>,
    /// Which bridge drove the axes and how it ended.
    pub bridge: slosh_bridge::BridgeStatus,
}

/// The extended state observer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EsoReport {
    /// Who wrote it.
    #[serde(flatten)]
    pub header: Header,
    /// Its memory lock.
    #[serde(flatten)]
    pub memory: MemoryLock,
    /// Estimates published.
    pub cycles: u64,
    /// Heap allocations inside the loop.
    pub loop_allocations: u64,
    /// Measurements it fell behind on.
    pub skipped_measurements: u64,
    /// Times the plant fell silent.
    pub plant_silent_events: u64,
    /// Started as a replacement (`--restart`).
    pub restart: bool,
    /// Compute time per cycle (µs).
    pub compute_us: Summary,
}

/// A controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerReport {
    /// Who wrote it.
    #[serde(flatten)]
    pub header: Header,
    /// Its memory lock.
    #[serde(flatten)]
    pub memory: MemoryLock,
    /// Its law.
    pub law: String,
    /// Its controller id.
    pub id: u32,
    /// Commands computed.
    pub cycles: u64,
    /// Heap allocations inside the loop.
    pub loop_allocations: u64,
    /// Estimates it fell behind on.
    pub skipped_estimates: u64,
    /// Started as a shadow (swap, restart).
    pub shadow_start: bool,
    /// Scheduled swap: estimates before this cycle were ignored.
    pub from_cycle: Option<u64>,
    /// Cycles a fault was injected on.
    pub injected_cycles: u64,
    /// Its first commands (m/s², NaN where none was sent).
    #[serde(deserialize_with = "nan_null::pairs")]
    pub first_u: Vec<[f64; 2]>,
    /// Compute time per cycle (µs).
    pub compute_us: Summary,
    /// Compute p99 of the dry run before READY (µs).
    pub dry_run_p99_us: f64,
    /// The LMPC's solver record over the run (null for the other laws).
    #[serde(default)]
    pub solver: Option<slosh_control::SolverStats>,
    /// Replans taken.
    #[serde(default)]
    pub plans: PlanStats,
}

/// One alarm as a report carries it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlarmRecord {
    /// Cycle it was raised at.
    pub cycle: u64,
    /// `safety` or `launcher`.
    pub source: String,
    /// What happened (the safety filter's alarms).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kind: Option<AlarmKind>,
    /// One line for a human.
    pub text: String,
}

/// The CBF safety filter and swap gate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SafetyReport {
    /// Who wrote it.
    #[serde(flatten)]
    pub header: Header,
    /// Its memory lock.
    #[serde(flatten)]
    pub memory: MemoryLock,
    /// `closed-form`, `qp` or `none`.
    pub cbf: String,
    /// Controller id active at the start.
    pub active_first: u32,
    /// Controller id active at the end (0: the fallback).
    pub active_last: u32,
    /// Actuations published.
    pub cycles: u64,
    /// Heap allocations inside the loop.
    pub loop_allocations: u64,
    /// Commands vetoed, all reasons.
    pub vetoes: u64,
    /// Vetoes per reason.
    pub vetoes_by_reason: VetoCounts,
    /// Cycles the CBF changed the command.
    pub modified: u64,
    /// Cycles the fallback law drove.
    pub fallback_cycles: u64,
    /// Cycles decided on a propagated estimate.
    pub propagated_cycles: u64,
    /// Largest |u| the gate let through (m/s²).
    #[serde(deserialize_with = "nan_null::f64")]
    pub max_abs_u_applied: f64,
    /// Shadow commands received.
    pub shadow_commands: u64,
    /// Commands that came after the give-up.
    pub late_commands: u64,
    /// Alarms, by cycle.
    pub alarms: Vec<AlarmRecord>,
    /// Alarms beyond the log's capacity.
    pub alarms_dropped: u64,
    /// Swap attempts.
    pub swaps: Vec<SwapEvent>,
    /// Compute time per cycle (µs).
    pub compute_us: Summary,
    /// Replans taken.
    #[serde(default)]
    pub plans: PlanStats,
    /// When each stale veto was decided (CLOCK_MONOTONIC ns; the first
    /// 4096).
    #[serde(default)]
    pub stale_ns: Vec<u64>,
}

/// What the planner made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanInfo {
    /// Planning method.
    pub method: String,
    /// Transfer time (s).
    pub t_f: f64,
    /// Segments of the representation.
    pub segments: usize,
    /// Planning time (ms).
    pub solve_ms: f64,
    /// Largest planned η̄ (m).
    pub max_eta_planned: f64,
    /// Every limit holds on the plan.
    pub feasible: bool,
    /// The limits it breaks.
    pub infeasible_because: Vec<String>,
}

/// The planner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannerReport {
    /// Who wrote it.
    #[serde(flatten)]
    pub header: Header,
    /// The plan it published (with moves: the first phase's).
    pub plan: PlanInfo,
    /// With the scenario's moves: every phase's plan, in order (the first
    /// is `plan`); empty without.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub phases: Vec<PlanInfo>,
    /// Replan requests, scheduled and live, in order.
    #[serde(default)]
    pub replans: Vec<ReplanRecord>,
}

/// Write `report` to `<dir>/<name>`, whole or not at all.
pub fn write<T: Serialize>(dir: &Path, name: &str, report: &T) -> Result<(), ProcError> {
    let value = serde_json::to_value(report)
        .map_err(|e| ProcError::Failed(format!("{}: {e}", dir.join(name).display())))?;
    write_json(dir, name, &value)
}

/// Read `<dir>/<name>` back typed; the error names the file and the field.
pub fn read<T: DeserializeOwned>(dir: &Path, name: &str) -> Result<T, String> {
    let p = dir.join(name);
    let text = std::fs::read_to_string(&p)
        .map_err(|e| format!("{}: {e} (the process wrote no statistics)", p.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", p.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_report_reads_back_as_written_even_with_nan() {
        let dir = std::env::temp_dir().join(format!("slosh-report-{}", std::process::id()));
        // A report goes into a directory the process prepared (out_dir).
        slosh_outfile::prepare_dir(&dir).unwrap();
        let r = ControllerReport {
            header: Header::this("controller"),
            memory: MemoryLock::from_outcome(&Err("mlockall: EPERM".into())),
            law: "tsmc".into(),
            id: 2,
            cycles: 10,
            loop_allocations: 0,
            skipped_estimates: 1,
            shadow_start: true,
            from_cycle: None,
            injected_cycles: 0,
            first_u: vec![[1.0, f64::NAN]],
            compute_us: Summary::default(),
            dry_run_p99_us: 3.5,
            solver: None,
            plans: PlanStats {
                cancels: 0,
                replans: 1,
                late: 0,
                refused: 0,
            },
        };
        write(&dir, &file::controller(2), &r).unwrap();
        let back: ControllerReport = read(&dir, "controller-2.json").unwrap();
        assert!(back.first_u[0][1].is_nan());
        let mut same = back.clone();
        same.first_u = r.first_u.clone();
        same.first_u[0][1] = 0.0;
        let mut orig = r.clone();
        orig.first_u[0][1] = 0.0;
        assert_eq!(same, orig);
        assert_eq!(
            back.memory.memory_lock_error.as_deref(),
            Some("mlockall: EPERM")
        );
        // The keys scripts read are the flat ones.
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("controller-2.json")).unwrap())
                .unwrap();
        assert_eq!(v["process"], "controller");
        assert_eq!(v["memory_locked"], false);
        let e = read::<PlantReport>(&dir, "controller-2.json").unwrap_err();
        assert!(
            e.contains("controller-2.json") && e.contains("missing field"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
