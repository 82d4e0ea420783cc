//! `slosh compare SCENARIO [--json]`: the Section 4.1 open-loop comparison of
//! 2-1-2, ZV, ZVD, rest-to-rest and time-optimal references over the same
//! distance and time, through the nonlinear plant (DP54). With the
//! scenario's moves (Section 4.2), per phase, each method's run going on
//! from one phase into the next.

use std::path::PathBuf;

use serde_json::{json, Map, Value};
use slosh_plan::compare::{method_name, section41, Comparison, Row};
use slosh_plot::{open_loop_figures, Scene, Series};
use slosh_scenario::Scenario;

use crate::cmd::plan::plan_error;
use crate::CliError;

/// Arguments of `slosh compare`.
#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (TOML); T is planner.t_f, or the time-optimal T if unset.
    pub scenario: PathBuf,
    #[arg(long = "set", value_name = "FIELD=VALUE", help = crate::cmd::scenario_set::HELP, value_parser = slosh_scenario::Override::parse)]
    pub set: Vec<slosh_scenario::Override>,
    /// Print exactly one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Residual window after arrival (s).
    #[arg(long, default_value_t = 2.0)]
    pub window: f64,
    /// Draw Fig. 4.1-4.4 (position, velocity, acceleration, sloshing
    /// height of every method overlaid; PNG and SVG) into DIR.
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
    #[command(flatten)]
    pub canvas: crate::cmd::plot::CanvasArgs,
}

/// A method's open-loop run as a plot series.
fn series_of(r: &Row) -> Series {
    let t: Vec<f64> = r.run.iter().map(|s| s.t).collect();
    let mut series = Series::new(method_name(r.key), t);
    let col = |i: usize| r.run.iter().map(|s| s.x[i]).collect::<Vec<f64>>();
    series.q = [0, 1, 2, 3].map(col);
    series.dq = [4, 5, 6, 7].map(col);
    series.eta = r.run.iter().map(|s| s.eta).collect();
    series.u = [0, 1].map(|a| r.u.iter().map(|u| u[a]).collect());
    series
}

/// Each phase of a scenario's moves: per method the peak η̄ of the move and
/// the residual after it, up to the next move (the last: `window`).
fn phases_json(c: &Comparison) -> Value {
    let phases: Vec<Value> = c
        .phases
        .iter()
        .map(|p| {
            let mut methods = Map::new();
            for &(key, during, after) in &p.eta {
                methods.insert(
                    key.into(),
                    json!({"max_eta_mm": during * 1e3, "residual_eta_mm": after * 1e3}),
                );
            }
            json!({
                "from": p.from,
                "goal": p.goal,
                "t0": p.t0,
                "t_f": p.t_f,
                "t_eval": p.t_eval,
                "distance": p.distance,
                "a_212": p.a_212,
                "v_212": p.v_212,
                "to_limits_relaxed": p.to_limits_relaxed,
                "methods": Value::Object(methods),
            })
        })
        .collect();
    Value::Array(phases)
}

fn print_phases(s: &Scenario, c: &Comparison) {
    println!(
        "scenario {}: {} moves, open loop through the nonlinear plant (DP54), one run per method over all of them",
        s.name,
        c.phases.len()
    );
    for (i, p) in c.phases.iter().enumerate() {
        println!(
            "phase {}: ({}, {}) -> ({}, {}), {:.3} m in T = {:.4} s from t = {:.4} s; 2-1-2 at {:.3} m/s², cruise {:.3} m/s",
            i + 1,
            p.from[0],
            p.from[1],
            p.goal[0],
            p.goal[1],
            p.distance,
            p.t_f,
            p.t0,
            p.a_212,
            p.v_212
        );
        println!(
            "  {:<6} {:>14} {:>18}",
            "method", "max eta (mm)", "residual eta (mm)"
        );
        for &(key, during, after) in &p.eta {
            println!(
                "  {:<12} {:>14.4} {:>18.5}",
                method_name(key),
                during * 1e3,
                after * 1e3
            );
        }
        println!(
            "  residual = max eta after the arrival at {:.4} s up to {:.4} s{}",
            p.t0 + p.t_f,
            p.t_eval,
            if i + 1 < c.phases.len() {
                " (the next move's start: it carries the rest)"
            } else {
                ""
            }
        );
    }
    if c.to_limits_relaxed {
        println!("TO without u/v limits in some phase (they admit no motion in T)");
    }
}

/// The comparison (and its figures with `--plot`).
fn compare(a: &Args) -> Result<(Scenario, Comparison), CliError> {
    if !(a.window.is_finite() && a.window > 0.0) {
        return Err(CliError::Input(format!(
            "--window: must be finite and > 0, got {}",
            a.window
        )));
    }
    let s = crate::cmd::scenario_set::load(&a.scenario, &a.set)?.scenario;
    let canvas = a.canvas.canvas()?;
    let c = section41(&s, a.window).map_err(|e| plan_error(&a.scenario, e))?;
    if let Some(dir) = &a.plot {
        let series: Vec<Series> = c.rows.iter().map(series_of).collect();
        let files = open_loop_figures(&series, &Scene::from_scenario(&s), dir, &canvas)
            .map_err(|e| CliError::Failed(format!("--plot: {e}")))?;
        tracing::info!("{} figures in {}", files.len(), dir.display());
    }
    Ok((s, c))
}

/// `slosh compare --json`'s object (also `slosh report`'s Section 4.1).
pub fn result(a: &Args) -> Result<Value, CliError> {
    let (s, c) = compare(a)?;
    Ok(json_of(&s, &c))
}

fn json_of(s: &Scenario, c: &Comparison) -> Value {
    let mut m = Map::new();
    // A comparison judges nothing: every method gets the same T, so a
    // baseline (or r2r at the time-optimal T) above η̄ max is the finding.
    m.insert("schema".into(), json!(1));
    m.insert("violations".into(), json!([]));
    m.insert("scenario".into(), json!(s.name));
    m.insert("t_f".into(), json!(c.t_f));
    m.insert("distance".into(), json!(c.distance));
    m.insert("window_s".into(), json!(c.window));
    m.insert("a_212".into(), json!(c.a_212));
    m.insert("to_limits_relaxed".into(), json!(c.to_limits_relaxed));
    for r in &c.rows {
        m.insert(
            r.key.into(),
            json!({
                "name": method_name(r.key),
                "max_eta_mm": r.max_eta * 1e3,
                "residual_eta_mm": r.residual_eta * 1e3,
                "peak_u": r.peak_u,
                "peak_v": r.peak_v,
            }),
        );
    }
    if !s.moves.is_empty() {
        m.insert("phases".into(), phases_json(c));
    }
    Value::Object(m)
}

/// Run `slosh compare`.
pub fn run(a: Args) -> Result<(), CliError> {
    let (s, c) = compare(&a)?;
    if a.json {
        println!("{}", json_of(&s, &c));
        return Ok(());
    }
    if !s.moves.is_empty() {
        print_phases(&s, &c);
        return Ok(());
    }
    println!(
        "scenario {}: {:.3} m in T = {:.4} s, open loop through the nonlinear plant (DP54)",
        s.name, c.distance, c.t_f
    );
    println!(
        "{:<12} {:>14} {:>18} {:>16} {:>14}",
        "method", "max eta (mm)", "residual eta (mm)", "peak |u| (m/s²)", "peak |v| (m/s)"
    );
    for r in &c.rows {
        println!(
            "{:<12} {:>14.4} {:>18.5} {:>16.3} {:>14.3}",
            method_name(r.key),
            r.max_eta * 1e3,
            r.residual_eta * 1e3,
            r.peak_u[0].max(r.peak_u[1]),
            r.peak_v[0].max(r.peak_v[1])
        );
    }
    println!(
        "residual = max eta over {:.1} s after arrival; 2-1-2 peak line acceleration {:.3} m/s²{}",
        c.window,
        c.a_212,
        if c.to_limits_relaxed {
            "; TO without u/v limits (they admit no motion in T)"
        } else {
            ""
        }
    );
    Ok(())
}
