//! `slosh sim SCENARIO --controller LAW [--cbf FORM] [--seed N] [--json] [--out RUN.csv]`:
//! plan the scenario, then run the closed loop (plant, ESO, controller,
//! optional CBF filter) in-process at the loop rate and print the indices.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::cmd::verdict::{
    phase_violations, plan_violation, print_verdict, replan_violations, verdict, violations,
    RunEnd, Violation,
};
use serde::Serialize;
use slosh_control::gated::{self, LoopEvent};
use slosh_control::sim::{self, PhaseEnd, PhaseError, SimResult};
use slosh_control::{AxisIndices, CbfForm, Law};
use slosh_model::Reference;
use slosh_plan::moves::{self, Phase};
use slosh_plan::plan_scenario;
use slosh_plan::replan::{plan_retargets, ReplanOutcome, Retarget};
use slosh_plan::Trajectory;
use slosh_reference::Schedule;
use slosh_scenario::Scenario;

use crate::cmd::plan::plan_error;
use crate::CliError;

/// Arguments of `slosh sim`.
#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
    #[arg(long = "set", value_name = "FIELD=VALUE", help = crate::cmd::scenario_set::HELP, value_parser = slosh_scenario::Override::parse)]
    pub set: Vec<slosh_scenario::Override>,
    /// Tracking law: tsmc, smc, lqr or lmpc (default: the scenario's
    /// controller.law, tsmc unless it says).
    #[arg(long = "controller", value_parser = crate::cmd::values::law())]
    pub controller_arg: Option<Law>,
    /// The law in use: `--controller`, else the scenario's.
    #[arg(skip)]
    pub controller: Law,
    /// CBF safety filter: closed-form (3.68)-(3.70), qp (3.67) or none.
    // `std::option::Option`: clap's value is the Option (none = no filter).
    #[arg(long, default_value = "closed-form", value_parser = crate::cmd::values::filter())]
    pub cbf: std::option::Option<CbfForm>,
    /// Disturbance seed (default: the scenario's disturbance.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print exactly one JSON object instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// Write every cycle as CSV (SI units).
    #[arg(long, value_name = "RUN.csv")]
    pub out: Option<PathBuf>,
    /// Write every cycle in the flight recorder's format (`slosh export`
    /// reads it; the same format as `slosh run --record`).
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Draw the run's figures (PNG and SVG) into DIR; the log they are
    /// drawn from is --record's, or DIR/<scenario>.slog.
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
    #[command(flatten)]
    pub canvas: crate::cmd::plot::CanvasArgs,
    /// Live swap so that LAW is active from plan time SECONDS (repeatable):
    /// the loop then runs through the safety gate exactly as
    /// `slosh run --mode lockstep --swap` does.
    #[arg(long = "swap", value_parser = clap::builder::ValueParser::new(crate::cmd::run::parse_swap))]
    pub swap: Vec<(Law, f64)>,
    /// Kill the active controller at plan time SECONDS (repeatable): the
    /// fallback drives, a restart of the same law takes over.
    #[arg(long = "kill")]
    pub kill: Vec<f64>,
    /// Replan at plan time T to goal X,Y, adding obstacles
    /// (`X,Y@T[;rect:x_min,x_max,y_min,y_max][;circle:cx,cy,r]`, repeatable):
    /// time-optimal from the reference state at the switch; a request
    /// that cannot be planned leaves the old plan (exit 3, `replan`).
    #[arg(long = "retarget", value_parser = clap::builder::ValueParser::new(|s: &str| s.parse::<Retarget>()))]
    pub retarget: Vec<Retarget>,
}

/// The first plan and the scheduled replans after it, planned ahead.
pub fn schedule_of(
    s: &Scenario,
    plan: &slosh_plan::Plan,
    retargets: &[Retarget],
) -> (Schedule<Box<Trajectory>>, Vec<ReplanOutcome>) {
    let dt = 1.0 / s.loop_.rate_hz;
    let (plans, outcomes) = plan_retargets(s, &plan.trajectory, dt, retargets);
    let mut schedule = Schedule::new(plan.trajectory.clone());
    for p in plans {
        // plan_retargets returns at most one plan per request, in order.
        let _ = schedule.offer(p.trajectory, 0.0);
    }
    (schedule, outcomes)
}

#[derive(Serialize)]
struct Indices4 {
    x1: AxisIndices,
    y1: AxisIndices,
    x0: AxisIndices,
    y0: AxisIndices,
}

#[derive(Serialize)]
struct Report<'a> {
    schema: u32,
    violations: Vec<Violation>,
    scenario: &'a str,
    /// The `--set` overrides applied to the file, as `field=value`.
    set: Vec<String>,
    controller: &'a str,
    cbf: Option<&'a str>,
    seed: u64,
    /// The (first) plan's transfer time; with moves, the first move's.
    t_f: f64,
    /// Arrival of the last plan (t_f without replans or moves).
    t_end: f64,
    replans: &'a [ReplanOutcome],
    /// With the scenario's moves: each phase's goal, arrival, and the
    /// container's error at the end of its dwell (the last: arrival +
    /// loop.settle_s), with its peak and residual sloshing.
    #[serde(skip_serializing_if = "Option::is_none")]
    phase_errors: Option<Vec<PhaseError>>,
    indices: Indices4,
    max_eta: f64,
    eta_max: f64,
    violation_s: f64,
    final_error: f64,
    residual_eta: f64,
    /// The 8 states at the end, as `slosh run --json` reports them.
    x_final: [f64; 8],
    min_h: Option<f64>,
    modified_cycles: usize,
    refused_cycles: usize,
    steps: usize,
    plan_ms: f64,
    wall_ms: f64,
    peak_rss_kb: Option<u64>,
    /// LMPC solves, failed solves (the saturated SMC law applied) and
    /// cycles that needed the η̄ slack; null for the other laws.
    lmpc_solves: Option<u64>,
    lmpc_failures: Option<u64>,
    slack_cycles: Option<u64>,
    /// Of the solves: answered by the structured interior-point solver
    /// (η̄ cones binding) and by clarabel (slack, or no convergence).
    lmpc_conic_solves: Option<u64>,
    lmpc_clarabel_solves: Option<u64>,
}

/// Peak resident set size of this process (VmHWM of /proc/self/status), kB.
pub fn peak_rss_kb() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Write the run as CSV atomically (temp file in the same directory, then rename).
fn write_csv(path: &Path, res: &SimResult) -> Result<(), CliError> {
    let header = [
        "t", "x1", "y1", "x0", "y0", "dx1", "dy1", "dx0", "dy0", "x1_r", "y1_r", "x0_r", "y0_r",
        "ux_nom", "uy_nom", "ux", "uy", "eta", "eta_r", "h", "modified", "refused", "dx1_hat",
        "dy1_hat", "dx0_hat", "dy0_hat",
    ];
    crate::csv_out::write_atomic(path, &header, |w| {
        for r in &res.rows {
            let mut row: Vec<String> = Vec::with_capacity(header.len());
            row.push(format!("{:.6}", r.t));
            row.extend(r.x.iter().map(|v| format!("{v:.9e}")));
            row.extend(r.r.q.iter().map(|v| format!("{v:.9e}")));
            row.extend(
                [r.u_nom.x, r.u_nom.y, r.u.x, r.u.y, r.eta, r.r.eta, r.h]
                    .iter()
                    .map(|v| format!("{v:.9e}")),
            );
            row.push((r.modified as u8).to_string());
            row.push((r.refused as u8).to_string());
            row.extend(r.est.q2.iter().map(|v| format!("{v:.9e}")));
            w.write_record(&row)?;
        }
        Ok(())
    })
}

/// What the gated loop follows: the plan, its schedule with the replans,
/// and the moves' phases.
struct Planned<'a> {
    plan: &'a slosh_plan::Plan,
    schedule: &'a Schedule<Box<Trajectory>>,
    replans: &'a [ReplanOutcome],
    phases: Option<&'a [Phase]>,
}

/// `slosh sim` with swaps or kills: the gated loop.
fn run_gated(
    a: &Args,
    s: &Scenario,
    seed: u64,
    planned: Planned,
    mut sink: Sink,
) -> Result<(), CliError> {
    let Planned {
        plan,
        schedule,
        replans,
        phases,
    } = planned;
    slosh_launch::schedule(&a.swap, s)?;
    let mut events: Vec<LoopEvent> = a
        .swap
        .iter()
        .map(|&(law, at)| LoopEvent::Swap { law, at })
        .collect();
    for &at in &a.kill {
        if !(at.is_finite() && at >= 0.0) {
            return Err(CliError::Input(format!(
                "--kill: must be a plan time >= 0 s, got {at}"
            )));
        }
        events.push(LoopEvent::Kill { at });
    }
    let t0 = Instant::now();
    let res = gated::run(s, schedule, a.controller, a.cbf, seed, &events)
        .map_err(|e| CliError::Input(format!("{}: {e}", a.scenario.display())))?;
    let wall_ms = t0.elapsed().as_secs_f64() * 1e3;
    let i = res.indices;
    let swaps: Vec<serde_json::Value> = res
        .swaps
        .iter()
        .map(|w| serde_json::json!({"cycle": w.cycle, "from_id": w.from, "to_id": w.to, "du": w.du, "outcome": w.outcome}))
        .collect();
    let mut broken = violations(s, &end_of(&i));
    match phases {
        // The gated loop keeps no per-cycle states: each phase's plan is
        // judged, its end is not (the last one's is the final error).
        Some(ph) => broken.extend(phase_violations(s, ph, &[])),
        None => broken.extend(plan_violation(s, plan)),
    }
    broken.extend(replan_violations(replans));
    let v = serde_json::json!({
        "schema": 1,
        "violations": broken,
        "scenario": s.name,
        "set": crate::cmd::scenario_set::echo(&a.set),
        "controller": a.controller.name(),
        "cbf": a.cbf.map(|c| c.name()),
        "seed": seed,
        "t_f": plan.t_f,
        "t_end": schedule.duration(),
        "replans": replans,
        "indices": {"x1": i.x1, "y1": i.y1, "x0": i.x0, "y0": i.y0},
        "max_eta": i.max_eta,
        "eta_max": i.eta_max,
        "violation_s": i.violation_s,
        "final_error": i.final_error,
        "residual_eta": i.residual_eta,
        "x_final": state_array(&res.x_final),
        "swaps": swaps,
        "vetoes_by_reason": res.vetoes,
        "fallback_cycles": res.fallback_cycles,
        "lmpc_solves": res.solver.map(|s| s.solves),
        "lmpc_failures": res.solver.map(|s| s.failures),
        "slack_cycles": res.solver.map(|s| s.slack_cycles),
        "lmpc_conic_solves": res.solver.map(|s| s.conic_solves),
        "lmpc_clarabel_solves": res.solver.map(|s| s.clarabel_solves),
        "max_du_at_switch": res.max_du_at_switch,
        "steps": res.u.len(),
        "plan_ms": plan.solve_ms,
        "wall_ms": wall_ms,
    });
    if a.json {
        sink.emit(&v)?;
        return verdict(&broken);
    }
    println!(
        "scenario {} ({}), controller {} with {} event(s), cbf {}, seed {}",
        s.name,
        crate::cmd::scenario_set::shown(&a.scenario, &a.set),
        a.controller,
        events.len(),
        slosh_control::cbf::filter_name(a.cbf),
        seed
    );
    print_replans(replans);
    for w in &res.swaps {
        println!(
            "  swap at cycle {:>6}: controller {} -> {} {:?}, |du| {:.2e} m/s²",
            w.cycle, w.from, w.to, w.outcome, w.du
        );
    }
    println!(
        "  max eta {:.4} mm (limit {:.4} mm)  final error {:.4} mm  fallback cycles {}",
        i.max_eta * 1e3,
        i.eta_max * 1e3,
        i.final_error * 1e3,
        res.fallback_cycles
    );
    print_verdict(&broken)
}

/// Where each phase is judged: its goal, arrival and the end of its dwell
/// (the last: its arrival plus loop.settle_s).
fn phase_ends(phases: &[Phase]) -> Vec<PhaseEnd> {
    phases
        .iter()
        .map(|p| PhaseEnd {
            goal: p.goal,
            t0: p.t0,
            t_end: p.t_end(),
            t_eval: p.t_eval,
        })
        .collect()
}

fn print_phases(o: &mut impl Write, pe: &[PhaseError]) {
    let _ = writeln!(
        o,
        "  phase  goal (m)           arrival (s)  judged (s)  error (mm)  max eta (mm)  residual eta (mm)"
    );
    for (n, p) in pe.iter().enumerate() {
        let _ = writeln!(
            o,
            "  {:<5}  ({:>7.4}, {:>7.4})  {:>11.4}  {:>10.4}  {:>10.4}  {:>12.4}  {:>17.4}",
            n + 1,
            p.goal[0],
            p.goal[1],
            p.t_end,
            p.t_eval,
            p.error * 1e3,
            p.max_eta * 1e3,
            p.residual_eta * 1e3
        );
    }
}

fn print_replans(replans: &[ReplanOutcome]) {
    for o in replans {
        match (o.accepted, o.t_s, o.t_end) {
            (true, Some(ts), Some(te)) => println!(
                "  replan to ({}, {}) asked for {} s: switch at {:.4} s, arrival {:.3} s, planned in {:.0} ms",
                o.goal[0], o.goal[1], o.requested_at, ts, te, o.solve_ms
            ),
            _ => println!(
                "  replan to ({}, {}) asked for {} s refused: {}",
                o.goal[0], o.goal[1], o.requested_at, o.reason
            ),
        }
    }
}

fn state_array(x: &slosh_model::State) -> [f64; 8] {
    let mut a = [0.0; 8];
    a.copy_from_slice(x.as_slice());
    a
}

/// The limits a simulation is judged by (no safe stop, no deadlines).
fn end_of(i: &slosh_control::IndicesSummary) -> RunEnd {
    RunEnd {
        max_eta: i.max_eta,
        final_error: Some(i.final_error),
        safe_stop_from: None,
        misses_stack: None,
    }
}

/// Run `slosh sim`.
/// Where `slosh sim --json`'s object goes.
pub enum Sink<'a> {
    /// Printed on stdout.
    Stdout,
    /// Kept for the caller (`slosh report`).
    Keep(&'a mut Option<serde_json::Value>),
}

impl Sink<'_> {
    fn emit<T: serde::Serialize>(&mut self, v: &T) -> Result<(), CliError> {
        let failed = |e: serde_json::Error| CliError::Failed(e.to_string());
        match self {
            Sink::Stdout => {
                let text = serde_json::to_string(v).map_err(failed)?;
                let _ = writeln!(std::io::stdout().lock(), "{text}");
            }
            Sink::Keep(slot) => **slot = Some(serde_json::to_value(v).map_err(failed)?),
        }
        Ok(())
    }
}

/// Run `slosh sim`.
pub fn run(a: Args) -> Result<(), CliError> {
    run_to(a, Sink::Stdout)
}

/// Run `slosh sim`, its `--json` object going to `sink`.
pub fn run_to(mut a: Args, mut sink: Sink) -> Result<(), CliError> {
    let loaded = crate::cmd::scenario_set::load(&a.scenario, &a.set)?;
    a.canvas.canvas()?;
    let s = loaded.scenario;
    a.controller = a.controller_arg.unwrap_or(s.controller.law);
    let seed = a.seed.unwrap_or(s.disturbance.seed);
    // With moves: one plan per phase, all of them in the schedule.
    let phases = if s.moves.is_empty() {
        None
    } else {
        if !a.retarget.is_empty() {
            return Err(CliError::Input(
                "--retarget: not with a scenario's moves yet (each move is a plan already)".into(),
            ));
        }
        Some(moves::plan_phases(&s).map_err(|e| plan_error(&a.scenario, e))?)
    };
    let (plan, schedule, replans) = match &phases {
        None => {
            let plan = plan_scenario(&s).map_err(|e| plan_error(&a.scenario, e))?;
            let (schedule, replans) = schedule_of(&s, &plan, &a.retarget);
            (plan, schedule, replans)
        }
        Some(ph) => {
            let schedule = moves::schedule(ph).map_err(|e| plan_error(&a.scenario, e))?;
            (ph[0].plan.clone(), schedule, Vec::new())
        }
    };
    if !a.swap.is_empty() || !a.kill.is_empty() {
        if a.record.is_some() || a.plot.is_some() {
            return Err(CliError::Input(
                "--record, --plot: not with --swap or --kill yet (record a lockstep slosh run instead)"
                    .into(),
            ));
        }
        let planned = Planned {
            plan: &plan,
            schedule: &schedule,
            replans: &replans,
            phases: phases.as_deref(),
        };
        return run_gated(&a, &s, seed, planned, sink);
    }
    let t0 = Instant::now();
    let res = sim::run(&s, &schedule, a.controller, a.cbf, seed)
        .map_err(|e| CliError::Input(format!("{}: {e}", a.scenario.display())))?;
    let wall_ms = t0.elapsed().as_secs_f64() * 1e3;
    if let Some(out) = &a.out {
        write_csv(out, &res)?;
    }
    let record = a
        .record
        .clone()
        .or_else(|| a.plot.as_ref().map(|d| d.join(format!("{}.slog", s.name))));
    if let Some(dir) = &a.plot {
        slosh_outfile::prepare_dir(dir).map_err(|e| CliError::Input(format!("--plot {e}")))?;
    }
    if let Some(file) = &record {
        let run = slosh_replay::sim_log::SimRun {
            scenario_path: &a.scenario,
            scenario_text: &loaded.text,
            name: &s.name,
            law: a.controller,
            cbf: slosh_control::cbf::filter_name(a.cbf),
            u_hard: s.limits.u_hard(),
            rate_hz: s.loop_.rate_hz,
            git_rev: env!("SLOSH_GIT_REV"),
        };
        slosh_replay::sim_log::write(file, &run, &schedule, &res)?;
        if let Some(dir) = &a.plot {
            crate::cmd::run::plot_note(file, dir, &a.canvas);
        }
    }
    let i = res.indices;
    let min_h = a
        .cbf
        .map(|_| res.rows.iter().map(|r| r.h).fold(f64::INFINITY, f64::min));
    let phase_errors = phases
        .as_deref()
        .map(|ph| sim::phase_errors(&res, &phase_ends(ph)));
    let mut broken = violations(&s, &end_of(&i));
    match (&phases, &phase_errors) {
        (Some(ph), Some(pe)) => broken.extend(phase_violations(&s, ph, pe)),
        _ => broken.extend(plan_violation(&s, &plan)),
    }
    broken.extend(replan_violations(&replans));
    let r = Report {
        schema: 1,
        violations: broken.clone(),
        scenario: &s.name,
        set: crate::cmd::scenario_set::echo(&a.set),
        controller: res.controller,
        cbf: a.cbf.map(|c| c.name()),
        seed,
        t_f: plan.t_f,
        t_end: schedule.duration(),
        replans: &replans,
        phase_errors,
        indices: Indices4 {
            x1: i.x1,
            y1: i.y1,
            x0: i.x0,
            y0: i.y0,
        },
        max_eta: i.max_eta,
        eta_max: i.eta_max,
        violation_s: i.violation_s,
        final_error: i.final_error,
        residual_eta: i.residual_eta,
        x_final: state_array(&res.x_final),
        min_h,
        modified_cycles: res.modified_cycles,
        refused_cycles: res.refused_cycles,
        steps: res.steps,
        plan_ms: plan.solve_ms,
        wall_ms,
        peak_rss_kb: peak_rss_kb(),
        lmpc_solves: res.solver.map(|s| s.solves),
        lmpc_failures: res.solver.map(|s| s.failures),
        slack_cycles: res.solver.map(|s| s.slack_cycles),
        lmpc_conic_solves: res.solver.map(|s| s.conic_solves),
        lmpc_clarabel_solves: res.solver.map(|s| s.clarabel_solves),
    };
    if a.json {
        sink.emit(&r)?;
        return verdict(&broken);
    }
    let mut o = std::io::stdout().lock();
    let _ = writeln!(
        o,
        "scenario {} ({}), controller {}, cbf {}, seed {}",
        r.scenario,
        crate::cmd::scenario_set::shown(&a.scenario, &a.set),
        r.controller,
        r.cbf.unwrap_or("none"),
        seed
    );
    print_replans(&replans);
    if let Some(pe) = &r.phase_errors {
        print_phases(&mut o, pe);
    }
    let _ = writeln!(o, "  output   ISE          ITSE         IAE          ITAE");
    for (n, x) in [("x1", &i.x1), ("y1", &i.y1), ("x0", &i.x0), ("y0", &i.y0)] {
        let _ = writeln!(
            o,
            "  {n:<6}   {:.4e}   {:.4e}   {:.4e}   {:.4e}",
            x.ise, x.itse, x.iae, x.itae
        );
    }
    let _ = writeln!(
        o,
        "  max eta          {:.4} mm (limit {:.4} mm), above the limit {:.3} s",
        r.max_eta * 1e3,
        r.eta_max * 1e3,
        r.violation_s
    );
    let _ = writeln!(o, "  final error      {:.4} mm", r.final_error * 1e3);
    let _ = writeln!(
        o,
        "  residual eta     {:.4} mm (after the arrival at {:.4} s)",
        r.residual_eta * 1e3,
        r.t_end
    );
    if let Some(h) = r.min_h {
        let _ = writeln!(
            o,
            "  filter           modified {} cycles, refused {}, min h {:.3e}",
            r.modified_cycles, r.refused_cycles, h
        );
    }
    let _ = writeln!(o, "  steps            {}", r.steps);
    let _ = writeln!(
        o,
        "  wall             {:.1} ms (plan {:.1} ms)",
        r.wall_ms, r.plan_ms
    );
    if let Some(kb) = r.peak_rss_kb {
        let _ = writeln!(o, "  peak RSS         {kb} kB");
    }
    if let Some(out) = &a.out {
        let _ = writeln!(o, "  wrote            {}", out.display());
    }
    print_verdict(&broken)
}
