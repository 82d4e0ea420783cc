//! The result of `slosh run`: every process' statistics read back and the
//! JSON object (the human tables are [`super::human`]).

use std::path::Path;

use std::collections::BTreeMap;

use serde::Serialize;
use serde_json::{json, Value};
use slosh_control::gate::VetoCounts;
use slosh_control::indices::AxisIndices;
use slosh_control::SolverStats;
use slosh_node::report::{
    self, AlarmRecord, ControllerReport, EsoReport, MemoryLock, PlannerReport, PlantReport,
    ReplanRecord, SafetyReport,
};
use slosh_node::stats::Summary;
use slosh_wire::RunName;

use super::{Args, Mode, Outcome};
use crate::cmd::verdict::{
    phase_end_violations, reasons, replan_refused, verdict, verdict_line, violations, RunEnd,
    Violation,
};
use crate::CliError;
use slosh_launch::canary;
use slosh_scenario::Scenario;

/// iceoryx2 files of this run still present (the test of a clean stop).
pub fn shm_leftovers(run: &RunName) -> Vec<String> {
    slosh_wire::run_files(run)
        .iter()
        .map(|p| p.display().to_string())
        .collect()
}

/// One process of the run and how it ended.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessEnd {
    pub name: String,
    pub pid: u32,
    pub exit_code: Option<i32>,
}

/// A swap as the run JSON reports it (laws by name and by id).
#[derive(Debug, Clone, Serialize)]
pub struct SwapRecord {
    pub cycle: u64,
    pub from: Option<&'static str>,
    pub to: Option<&'static str>,
    pub from_id: u32,
    pub to_id: u32,
    pub du: f64,
    pub outcome: slosh_control::gate::SwapOutcome,
}

/// The indices of Tables 4.2/4.3 per output.
#[derive(Debug, Clone, Serialize)]
pub struct AxisTable {
    pub x1: AxisIndices,
    pub y1: AxisIndices,
    pub x0: AxisIndices,
    pub y0: AxisIndices,
}

/// `slosh run --json` (and `<out>/run.json`).
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    pub schema: u32,
    pub violations: Vec<Violation>,
    pub run: String,
    pub mode: &'static str,
    pub scenario: String,
    /// The `--set` overrides, as `field=value` (the effective scenario is
    /// `<out>/scenario.toml`).
    pub set: Vec<String>,
    pub controller: &'static str,
    pub cbf: Option<&'static str>,
    pub processes: Vec<ProcessEnd>,
    pub cycles: u64,
    pub deadline_misses: u64,
    pub misses_stack: u64,
    pub misses_machine: u64,
    /// Stale vetoes the canary was not late around (within the two periods
    /// a command may age): the stack's, not the machine's. Realtime only.
    pub stale_stack: Option<u64>,
    pub latency_us: Summary,
    pub hops_us: BTreeMap<String, Summary>,
    pub compute_us: BTreeMap<String, Summary>,
    pub plant_wake_late_us: Summary,
    /// The bridge's measure: on a drive, the EtherCAT exchange (inside
    /// compute_plant; the simulation's is a copy).
    pub bridge_exchange_us: Summary,
    pub canary_us: Option<Summary>,
    pub canary_rephased_periods: Option<u64>,
    pub plant_rephased_periods: u64,
    pub wake_probe_us: Option<Summary>,
    pub wake_probe_error: Option<String>,
    /// Four probe wake-ups plus the stages' compute, p50s: an estimate of
    /// the chain's cost, not a bound (the loop's hot wake-ups can beat the
    /// probe's). The measured floor is `slosh-bench floor`'s.
    pub probe_estimate_us: Option<f64>,
    pub vetoes: Option<u64>,
    pub modified_cycles: Option<u64>,
    pub max_eta: f64,
    pub eta_max: f64,
    pub final_error: f64,
    /// With the scenario's moves, as `slosh sim` reports them: each
    /// phase's goal, arrival, and the container's error at the end of its
    /// dwell (the last: arrival + loop.settle_s), with its peak and
    /// residual sloshing, on the plant's true state.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub phase_errors: Option<Vec<slosh_control::sim::PhaseError>>,
    pub indices: AxisTable,
    pub t_f: f64,
    pub placement: Value,
    pub interrupted: bool,
    pub shm_leftovers: Vec<String>,
    pub out: String,
    pub wall_s: f64,
    pub vetoes_by_reason: VetoCounts,
    pub fallback_cycles: Option<u64>,
    pub active_last: Option<u32>,
    pub swaps: Vec<SwapRecord>,
    /// Replan requests (scheduled and live) and what became of them.
    pub replans: Vec<ReplanRecord>,
    pub alarms: Vec<AlarmRecord>,
    pub max_abs_u_applied: f64,
    pub max_abs_u_gate: Option<f64>,
    pub plant_non_finite_received: u64,
    pub plant_beyond_bound_received: u64,
    pub safe_stop_from: Option<u64>,
    pub v_final: [f64; 2],
    pub x_final: Vec<f64>,
    /// Which bridge drove the axes and how it ended.
    pub bridge: slosh_bridge::BridgeStatus,
    pub health: Value,
    /// Whether every real-time process locked its memory, or why not.
    pub memory: BTreeMap<String, MemoryLock>,
    /// LMPC solves, failed solves and slack cycles over every controller
    /// of the run (null when no LMPC ran).
    pub lmpc_solves: Option<u64>,
    pub lmpc_failures: Option<u64>,
    pub slack_cycles: Option<u64>,
    /// Of the solves: by the structured interior-point solver, by clarabel.
    pub lmpc_conic_solves: Option<u64>,
    pub lmpc_clarabel_solves: Option<u64>,
    /// The flight recorder's file, records, bytes, samples kept and lost
    /// per topic (null without `--record`).
    pub recorder: Option<Value>,
}

/// The memory lock of every real-time process that wrote its report.
/// Every controller's report in `out`, keyed `controller-<id>`.
fn controller_reports(out: &Path) -> Vec<(String, ControllerReport)> {
    let files = std::fs::read_dir(out).into_iter().flatten().flatten();
    let mut v: Vec<(String, ControllerReport)> = files
        .filter_map(|f| {
            let name = f.file_name().to_string_lossy().into_owned();
            let key = name.strip_suffix(".json")?.to_string();
            key.strip_prefix("controller-")?;
            Some((key, report::read(out, &name).ok()?))
        })
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

fn memory_of(
    out: &Path,
    plant: &PlantReport,
    safety: Option<&SafetyReport>,
    controllers: &[(String, ControllerReport)],
) -> BTreeMap<String, MemoryLock> {
    let mut m = BTreeMap::new();
    m.insert("plant".to_string(), plant.memory.clone());
    if let Some(s) = safety {
        m.insert("safety".to_string(), s.memory.clone());
    }
    if let Ok(e) = report::read::<EsoReport>(out, report::file::ESO) {
        m.insert("eso".to_string(), e.memory);
    }
    for (key, c) in controllers {
        m.insert(key.clone(), c.memory.clone());
    }
    m
}

pub fn report(
    a: &Args,
    scenario: &Scenario,
    run: &RunName,
    out: &Path,
    o: Outcome,
    leftovers: Vec<String>,
    wall_s: f64,
) -> Result<(), CliError> {
    let plant: PlantReport = report::read(out, report::file::PLANT).map_err(CliError::Failed)?;
    // The safety filter may have been killed (its report is then missing).
    let safety: Option<SafetyReport> = report::read(out, report::file::SAFETY).ok();
    let replans = report::read::<PlannerReport>(out, report::file::PLANNER)
        .map(|p| p.replans)
        .unwrap_or_default();
    let hist = &plant.hist;
    let controllers = controller_reports(out);
    let solver = controllers
        .iter()
        .fold(None, |acc, (_, c)| SolverStats::sum(acc, c.solver));
    let deadline_misses = plant.deadline_misses;
    // (machine, stack) of `total` events whose first times are `kept`;
    // those beyond the kept list (its capacity) count as the stack's.
    let split = |kept: &[u64], total: u64, window_ns: u64| match &o.canary {
        Some(c) => {
            let (m, s) = canary::attribute(kept, &c.late_spans, window_ns);
            (m, s + total.saturating_sub(kept.len() as u64))
        }
        None => (0, total),
    };
    let (machine, stack) = split(&plant.miss_deadlines_ns, deadline_misses, o.period_ns);
    // Stale vetoes the same way, over the two periods a command may age.
    let stale_stack = match (&o.canary, &safety) {
        (Some(_), Some(s)) => Some(split(&s.stale_ns, s.vetoes_by_reason.stale, 2 * o.period_ns).1),
        _ => None,
    };
    let canary_summary = o.canary.as_ref().map(|c| c.lateness.summary());
    if let Some(c) = &o.canary {
        c.lateness.save_hgrm(&out.join("canary.hgrm"));
        for e in &c.errors {
            tracing::warn!("placement of the canary not applied: {e}");
        }
    }
    let pick = |prefix: &str| -> BTreeMap<String, Summary> {
        hist.iter()
            .filter_map(|(k, v)| Some((k.strip_prefix(prefix)?.to_string(), *v)))
            .collect()
    };
    let hops_us = pick("hop_");
    let compute_us = pick("compute_");
    // Four wake-ups on the chain's core plus the stages' compute time,
    // medians, both from this run.
    let estimate = o
        .probe
        .map(|p| 4.0 * p.p50 + compute_us.values().map(|v| v.p50).sum::<f64>());
    let get = |k: &str| hist.get(k).copied().unwrap_or_default();
    let ind = &plant.indices;
    let law_of = |id: u32| o.laws.get(&id).map(|l| l.name());
    let swaps = safety
        .iter()
        .flat_map(|s| &s.swaps)
        .map(|w| SwapRecord {
            cycle: w.cycle,
            from: law_of(w.from),
            to: law_of(w.to),
            from_id: w.from,
            to_id: w.to,
            du: w.du,
            outcome: w.outcome,
        })
        .collect();
    let mut alarms: Vec<AlarmRecord> = safety.iter().flat_map(|s| s.alarms.clone()).collect();
    alarms.extend(o.alarms.iter().cloned());
    alarms.sort_by_key(|a| a.cycle);
    // The goal is judged only if the run lasted the whole move.
    let ran_s = plant.cycles as f64 * o.period_ns as f64 * 1e-9;
    let whole_move = ran_s + 1e-9 >= plant.t_f;
    // A run stopped early judges the phases that ended before it did.
    let phases_reached = plant.phase_errors.as_ref().map_or(0, |pe| {
        let dt = o.period_ns as f64 * 1e-9;
        match whole_move {
            true => pe.len(),
            false => pe
                .iter()
                .take_while(|e| e.t_eval + 0.5 * dt < ran_s)
                .count(),
        }
    });
    let recorder = recorder_report(out);
    let verdict_on = RunEnd {
        max_eta: ind.max_eta,
        final_error: whole_move.then_some(ind.final_error),
        safe_stop_from: plant.safe_stop_from,
        misses_stack: (a.mode == Mode::Realtime).then_some(stack),
    };
    let result = RunReport {
        schema: 1,
        violations: {
            let mut v = violations(scenario, &verdict_on);
            if let Some(pe) = &plant.phase_errors {
                v.extend(phase_end_violations(scenario, pe, phases_reached));
            }
            // Scheduled ones only: a refused live request is the
            // requester's exit 3 (as a refused `slosh swap` is).
            v.extend(
                replans
                    .iter()
                    .filter(|r| !r.accepted && r.request == 0)
                    .map(|r| replan_refused(r.goal, r.requested_at, &r.reason)),
            );
            v.extend(
                plant
                    .bridge
                    .fault
                    .as_ref()
                    .map(crate::cmd::verdict::bridge_fault),
            );
            if a.record.is_some() {
                v.extend(crate::cmd::verdict::recording_incomplete(&recorder_end(
                    &o,
                    recorder.as_ref(),
                )));
            }
            v
        },
        run: run.as_str().into(),
        mode: a.mode.name(),
        scenario: a.scenario.display().to_string(),
        set: crate::cmd::scenario_set::echo(&a.set),
        controller: a.controller.name(),
        cbf: a.cbf.map(|c| c.name()),
        processes: o
            .processes
            .iter()
            .map(|r| ProcessEnd {
                name: r.kind.name().into(),
                pid: r.pid,
                exit_code: r.code,
            })
            .collect(),
        cycles: plant.cycles,
        deadline_misses,
        misses_stack: stack,
        misses_machine: machine,
        stale_stack,
        latency_us: get("e2e"),
        hops_us,
        compute_us,
        plant_wake_late_us: get("plant_wake_late"),
        bridge_exchange_us: get("bridge_exchange"),
        canary_us: canary_summary,
        canary_rephased_periods: o.canary.as_ref().map(|c| c.rephased),
        plant_rephased_periods: plant.rephased_periods,
        wake_probe_us: o.probe,
        wake_probe_error: o.probe_error.clone(),
        probe_estimate_us: estimate,
        vetoes: safety.as_ref().map(|s| s.vetoes),
        modified_cycles: safety.as_ref().map(|s| s.modified),
        max_eta: ind.max_eta,
        eta_max: ind.eta_max,
        final_error: ind.final_error,
        phase_errors: plant.phase_errors.clone(),
        indices: AxisTable {
            x1: ind.x1,
            y1: ind.y1,
            x0: ind.x0,
            y0: ind.y0,
        },
        t_f: plant.t_f,
        placement: o.placement.clone(),
        interrupted: o.interrupted,
        shm_leftovers: leftovers.clone(),
        out: out.display().to_string(),
        wall_s,
        vetoes_by_reason: safety
            .as_ref()
            .map(|s| s.vetoes_by_reason)
            .unwrap_or_default(),
        fallback_cycles: safety.as_ref().map(|s| s.fallback_cycles),
        active_last: safety.as_ref().map(|s| s.active_last),
        swaps,
        replans,
        alarms,
        max_abs_u_applied: plant.max_abs_u_applied,
        max_abs_u_gate: safety.as_ref().map(|s| s.max_abs_u_applied),
        plant_non_finite_received: plant.non_finite_received,
        plant_beyond_bound_received: plant.beyond_bound_received,
        safe_stop_from: plant.safe_stop_from,
        v_final: plant.v_final,
        x_final: plant.x_final.clone(),
        bridge: plant.bridge,
        health: o.health.clone(),
        memory: memory_of(out, &plant, safety.as_ref(), &controllers),
        lmpc_solves: solver.map(|s| s.solves),
        lmpc_failures: solver.map(|s| s.failures),
        slack_cycles: solver.map(|s| s.slack_cycles),
        lmpc_conic_solves: solver.map(|s| s.conic_solves),
        lmpc_clarabel_solves: solver.map(|s| s.clarabel_solves),
        recorder,
    };
    slosh_node::report::write(out, "run.json", &result)
        .map_err(|e| CliError::Failed(e.to_string()))?;
    // A signal is how a held run ends; any other run it cut short.
    let cut = (o.interrupted && !a.hold).then(|| {
        let mut text = format!(
            "at cycle {} ({:.2} s of the {:.2} s move): the move did not finish, so the final error and indices are of the part that ran",
            result.cycles,
            result.cycles as f64 * o.period_ns as f64 * 1e-9,
            result.t_f
        );
        if !result.violations.is_empty() {
            text += &format!("; limits broken before: {}", reasons(&result.violations));
        }
        text
    });
    if a.json {
        println!(
            "{}",
            serde_json::to_string(&result).map_err(|e| CliError::Failed(e.to_string()))?
        );
    } else {
        let value = json!(result);
        super::human::print_human(
            &value,
            &json!(hist),
            canary_summary.as_ref(),
            o.probe.as_ref(),
        );
        match &cut {
            Some(text) => println!("verdict: INTERRUPTED {text}"),
            None => println!("{}", verdict_line(&result.violations)),
        }
    }
    if !leftovers.is_empty() {
        return Err(CliError::Failed(format!(
            "{} iceoryx2 file(s) of run {} left behind: {}",
            leftovers.len(),
            run.as_str(),
            leftovers.join(" ")
        )));
    }
    match cut {
        Some(text) => Err(CliError::Interrupted(text)),
        None => verdict(&result.violations),
    }
}

pub(super) fn summary_of(v: &Value) -> Summary {
    serde_json::from_value(v.clone()).unwrap_or_default()
}

/// How the recorder ended: the cycle it exited at mid-run, its exit code,
/// what the log lost (from [`recorder_report`]).
fn recorder_end(o: &Outcome, report: Option<&Value>) -> crate::cmd::verdict::RecorderEnd {
    let recorder = o
        .processes
        .iter()
        .find(|r| r.kind == slosh_wire::ProcessKind::Recorder);
    let stopped_at = recorder.and_then(|r| r.exited_at);
    let exit_code = recorder.and_then(|r| r.code);
    let lost = report
        .and_then(|r| r["lost"].as_object())
        .map_or(0, |m| m.values().filter_map(Value::as_u64).sum());
    crate::cmd::verdict::RecorderEnd {
        stopped_at,
        exit_code,
        lost,
    }
}

/// The recorder's report with `lost` per loop topic: what the stages
/// published (their own counts) minus what the log kept. A gap in a
/// topic's sequence that no stage published is not a loss.
fn recorder_report(out: &Path) -> Option<Value> {
    let read = |name: &str| -> Option<Value> {
        serde_json::from_str(&std::fs::read_to_string(out.join(name)).ok()?).ok()
    };
    let mut r = read("recorder.json")?;
    let cycles = |v: Option<Value>| v.and_then(|v| v["cycles"].as_u64());
    let commands: u64 = std::fs::read_dir(out)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let n = e.file_name().to_string_lossy().into_owned();
            (n.starts_with("controller-") && n.ends_with(".json"))
                .then(|| cycles(read(&n)))
                .flatten()
        })
        .sum();
    let published = [
        ("measurement", cycles(read("plant.json"))),
        ("estimate", cycles(read("eso.json"))),
        ("command", Some(commands)),
        ("actuation", cycles(read("safety.json"))),
    ];
    let mut lost = serde_json::Map::new();
    for (topic, sent) in published {
        let kept = r["kept"][topic].as_u64().unwrap_or(0);
        if let Some(sent) = sent {
            lost.insert(topic.into(), json!(sent.saturating_sub(kept)));
        }
    }
    r["lost"] = Value::Object(lost);
    Some(r)
}
