//! `slosh plan SCENARIO [--json] [--out TRAJ.csv]`: plan with the scenario's method.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;
use slosh_model::Reference;
use slosh_plan::moves;
use slosh_plan::{plan_scenario, Plan, PlanError};
use slosh_scenario::Scenario;

use crate::cmd::verdict::{plan_violation, print_verdict, verdict, Violation};
use crate::CliError;

/// Arguments of `slosh plan`.
#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
    #[arg(long = "set", value_name = "FIELD=VALUE", help = crate::cmd::scenario_set::HELP, value_parser = slosh_scenario::Override::parse)]
    pub set: Vec<slosh_scenario::Override>,
    /// Print exactly one JSON object instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// Write the reference at 1 ms: t,x0,y0,dx0,dy0,ux,uy,x1,y1,eta (SI units).
    #[arg(long, value_name = "TRAJ.csv")]
    pub out: Option<PathBuf>,
}

#[derive(Serialize)]
struct Report<'a> {
    schema: u32,
    violations: Vec<Violation>,
    scenario: &'a str,
    method: &'a str,
    /// Unit direction of the move when the straight-line flat output
    /// (2.44)-(2.50) was used, null when per axis.
    line: Option<[f64; 2]>,
    t_f: f64,
    segments: usize,
    solve_ms: f64,
    socp_solves: usize,
    /// Where planning spent its time: SOCPs solved, wall, build and solve ms per stage.
    stages: &'a [slosh_plan::PlanStage],
    feasible: bool,
    max_eta_planned: f64,
    eta_max: f64,
    min_clearance: Option<f64>,
    max_abs_u: [f64; 2],
    max_abs_v: [f64; 2],
    /// Optimum T of the stated problem on the approximate model (time-optimal only).
    t_f_nominal: Option<f64>,
    /// η̄max planned with / the plan's limit (< 1 when the true-η̄ guard acted).
    eta_guard: f64,
    /// Minimum time: the η̄ bound planned for (m), eta_max less
    /// planner.eta_margin (the closed loop's room), times eta_guard.
    eta_planned_for: Option<f64>,
    /// Peak true η̄, u_r open loop through the nonlinear plant over [0, t_f + 2 s].
    max_eta_true: f64,
    /// eta_max − max_eta_true (m).
    true_eta_margin: f64,
}

/// Map a planner error: what the scenario asks for is exit 2, a failed
/// solve exit 1 ([`PlanError::is_input`]; the planner process maps alike).
pub fn plan_error(file: &Path, e: PlanError) -> CliError {
    let msg = format!("{}: {e}", file.display());
    if e.is_input() {
        CliError::Input(msg)
    } else {
        CliError::Failed(msg)
    }
}

/// Write the 1 ms reference as CSV atomically (temp file in the same directory, then rename).
pub fn write_csv(path: &Path, plan: &Plan) -> Result<(), CliError> {
    write_reference_csv(path, &*plan.trajectory)
}

/// [`write_csv`] of any reference (a schedule of a scenario's moves).
fn write_reference_csv(path: &Path, tr: &dyn Reference) -> Result<(), CliError> {
    let header = ["t", "x0", "y0", "dx0", "dy0", "ux", "uy", "x1", "y1", "eta"];
    crate::csv_out::write_atomic(path, &header, |w| {
        let n = (tr.duration() / 1e-3).round() as usize;
        for i in 0..=n {
            let t = i as f64 * 1e-3;
            let r = tr.at(t);
            let row = [
                t, r.q[2], r.q[3], r.dq[2], r.dq[3], r.u.x, r.u.y, r.q[0], r.q[1], r.eta,
            ];
            w.write_record(row.iter().map(|v| format!("{:.9e}", v + 0.0)))?;
        }
        Ok(())
    })
}

/// `slosh plan` of a scenario with moves: every phase's plan, in turn.
fn run_phases(a: &Args, s: &Scenario) -> Result<(), CliError> {
    let phases = moves::plan_phases(s).map_err(|e| plan_error(&a.scenario, e))?;
    if let Some(out) = &a.out {
        let sch = moves::schedule(&phases).map_err(|e| plan_error(&a.scenario, e))?;
        write_reference_csv(out, &sch)?;
    }
    let mut broken: Vec<Violation> = Vec::new();
    let mut reports = Vec::new();
    for (i, p) in phases.iter().enumerate() {
        let v: Vec<Violation> = plan_violation(s, &p.plan).into_iter().collect();
        broken.extend(v.iter().map(|x| Violation {
            text: format!("phase {}: {}", i + 1, x.text),
            ..x.clone()
        }));
        reports.push((p, report_of(s, &p.plan, v)));
    }
    if a.json {
        let phases: Vec<serde_json::Value> = reports
            .iter()
            .map(|(p, r)| {
                let mut v = serde_json::to_value(r).unwrap_or_default();
                if let Some(o) = v.as_object_mut() {
                    o.insert("from".into(), serde_json::json!(p.from));
                    o.insert("goal".into(), serde_json::json!(p.goal));
                    o.insert("t0".into(), serde_json::json!(p.t0));
                    o.insert("dwell_s".into(), serde_json::json!(p.dwell_s));
                }
                v
            })
            .collect();
        let v = serde_json::json!({
            "schema": 1,
            "violations": broken,
            "scenario": s.name,
            "phases": phases,
        });
        println!("{v}");
        return verdict(&broken);
    }
    let mut o = std::io::stdout().lock();
    let _ = writeln!(
        o,
        "scenario {} ({}): {} moves, one plan each",
        s.name,
        a.scenario.display(),
        phases.len()
    );
    for (i, (p, r)) in reports.iter().enumerate() {
        let _ = writeln!(
            o,
            "phase {}: ({}, {}) -> ({}, {}) from t = {:.4} s, then {} s at rest",
            i + 1,
            p.from[0],
            p.from[1],
            p.goal[0],
            p.goal[1],
            p.t0,
            p.dwell_s
        );
        print_report(&mut o, s, r);
    }
    if let Some(out) = &a.out {
        let _ = writeln!(o, "  wrote            {}", out.display());
    }
    print_verdict(&broken)
}

fn report_of<'a>(s: &'a Scenario, plan: &'a Plan, broken: Vec<Violation>) -> Report<'a> {
    Report {
        schema: 1,
        violations: broken,
        scenario: &s.name,
        method: plan.method,
        line: plan.trajectory.model().line,
        t_f: plan.t_f,
        segments: plan.segments,
        solve_ms: plan.solve_ms,
        socp_solves: plan.socp_solves,
        stages: &plan.stages,
        feasible: plan.feasible,
        max_eta_planned: plan.max_eta_planned,
        eta_max: s.limits.eta_max,
        min_clearance: plan.min_clearance,
        max_abs_u: plan.peaks.u,
        max_abs_v: plan.peaks.v,
        t_f_nominal: plan.t_f_nominal,
        eta_guard: plan.eta_guard,
        eta_planned_for: plan.eta_planned_for,
        max_eta_true: plan.max_eta_true,
        true_eta_margin: s.limits.eta_max - plan.max_eta_true,
    }
}

/// Run `slosh plan`.
pub fn run(a: Args) -> Result<(), CliError> {
    let s = crate::cmd::scenario_set::load(&a.scenario, &a.set)?.scenario;
    if !s.moves.is_empty() {
        return run_phases(&a, &s);
    }
    let plan = plan_scenario(&s).map_err(|e| plan_error(&a.scenario, e))?;
    if let Some(out) = &a.out {
        write_csv(out, &plan)?;
    }
    let broken: Vec<Violation> = plan_violation(&s, &plan).into_iter().collect();
    let r = report_of(&s, &plan, broken.clone());
    if a.json {
        let text = serde_json::to_string(&r).map_err(|e| CliError::Failed(e.to_string()))?;
        println!("{text}");
        return verdict(&broken);
    }
    let mut o = std::io::stdout().lock();
    let _ = writeln!(o, "scenario {} ({})", r.scenario, a.scenario.display());
    print_report(&mut o, &s, &r);
    if let Some(out) = &a.out {
        let _ = writeln!(o, "  wrote            {}", out.display());
    }
    print_verdict(&broken)
}

/// The summary of one plan, after its heading line.
fn print_report(o: &mut impl Write, s: &Scenario, r: &Report) {
    let _ = writeln!(o, "  method           {}", r.method);
    match r.line {
        Some(d) => {
            let _ = writeln!(
                o,
                "  flat output      straight line (2.44)-(2.50), direction ({:.6}, {:.6})",
                d[0], d[1]
            );
        }
        None => {
            let _ = writeln!(o, "  flat output      per axis (2.32)-(2.33)");
        }
    }
    let _ = writeln!(o, "  t_f              {:.6} s", r.t_f);
    if let Some(t) = r.t_f_nominal {
        let _ = writeln!(
            o,
            "  t_f nominal      {t:.6} s (stated problem, approximate model; guard x{:.6} on eta_max)",
            r.eta_guard
        );
    }
    let _ = writeln!(o, "  segments         {}", r.segments);
    let _ = writeln!(
        o,
        "  solve            {:.1} ms ({} SOCPs)",
        r.solve_ms, r.socp_solves
    );
    for st in r.stages {
        let _ = writeln!(
            o,
            "    {:<12} {:>3} SOCPs {:>8.1} ms (build {:.1}, clarabel {:.1})",
            st.name, st.solves, st.ms, st.build_ms, st.socp_ms
        );
    }
    let _ = writeln!(
        o,
        "  max eta planned  {:.4} mm (limit {:.4} mm)",
        r.max_eta_planned * 1e3,
        r.eta_max * 1e3
    );
    if let Some(e) = r.eta_planned_for {
        let _ = writeln!(
            o,
            "  planned for      eta <= {:.4} mm (planner.eta_margin {} leaves the closed loop room)",
            e * 1e3,
            s.planner.eta_margin
        );
    }
    let _ = writeln!(
        o,
        "  max eta true     {:.4} mm (nonlinear plant, open loop; margin {:.4} mm)",
        r.max_eta_true * 1e3,
        r.true_eta_margin * 1e3
    );
    let _ = writeln!(
        o,
        "  max |u|          {:.4}, {:.4} m/s²",
        r.max_abs_u[0], r.max_abs_u[1]
    );
    let _ = writeln!(
        o,
        "  max |v|          {:.4}, {:.4} m/s",
        r.max_abs_v[0], r.max_abs_v[1]
    );
    match r.min_clearance {
        Some(c) => {
            let _ = writeln!(o, "  min clearance    {c:.4} m (after inflation)");
        }
        None => {
            let _ = writeln!(o, "  min clearance    - (no obstacles)");
        }
    }
    let _ = writeln!(o, "  feasible         {}", r.feasible);
}
