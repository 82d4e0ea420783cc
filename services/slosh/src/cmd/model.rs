//! `slosh model SCENARIO [--json]`: the derived mode-1 parameters.

use std::f64::consts::PI;
use std::path::PathBuf;

use serde::Serialize;
use slosh_model::Params;
use slosh_scenario::Scenario;

use crate::CliError;

/// Arguments of `slosh model`.
#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
    #[arg(long = "set", value_name = "FIELD=VALUE", help = crate::cmd::scenario_set::HELP, value_parser = slosh_scenario::Override::parse)]
    pub set: Vec<slosh_scenario::Override>,
    /// Print exactly one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Everything `--json` prints (SI units).
#[derive(Serialize)]
struct Report {
    scenario: String,
    radius: f64,
    fill_height: f64,
    g: f64,
    m_f: f64,
    m1: f64,
    m1_over_mf: f64,
    omega1: f64,
    zeta1: f64,
    zeta1_eq24: f64,
    zeta1_source: &'static str,
    beta: f64,
    alpha_over_r2: f64,
    eta_gain: f64,
    eta_max: f64,
    eta_max_bound: f64,
    natural_period_s: f64,
    damped_period_s: f64,
}

fn report(s: &Scenario, p: &Params) -> Report {
    let omega_d = p.omega1 * (1.0 - p.zeta1 * p.zeta1).sqrt();
    Report {
        scenario: s.name.clone(),
        radius: p.radius,
        fill_height: p.fill_height,
        g: p.g,
        m_f: p.m_f,
        m1: p.m1,
        m1_over_mf: p.m1_over_mf(),
        omega1: p.omega1,
        zeta1: p.zeta1,
        zeta1_eq24: p.zeta1_eq24,
        zeta1_source: if s.model.zeta_override.is_some() {
            "override"
        } else {
            "eq. 2.4"
        },
        beta: p.beta,
        alpha_over_r2: p.alpha_over_r2,
        eta_gain: p.eta_gain,
        eta_max: s.limits.eta_max,
        eta_max_bound: p.eta_max_bound(s.model.wall_height),
        natural_period_s: 2.0 * PI / p.omega1,
        damped_period_s: 2.0 * PI / omega_d,
    }
}

/// Six decimals, or scientific notation where that would hide the digits.
fn num(v: f64) -> String {
    if v != 0.0 && (v.abs() < 1e-2 || v.abs() >= 1e6) {
        format!("{v:.5e}")
    } else {
        format!("{v:.6}")
    }
}

/// Run `slosh model`.
pub fn run(a: Args) -> Result<(), CliError> {
    let s = crate::cmd::scenario_set::load(&a.scenario, &a.set)?.scenario;
    // `load` validated the model, so this cannot fail; map it anyway.
    let p = Params::from_config(&s.model)
        .map_err(|e| CliError::Input(format!("{}: model.{e}", a.scenario.display())))?;
    let r = report(&s, &p);
    if a.json {
        let text = serde_json::to_string(&r).map_err(|e| CliError::Failed(e.to_string()))?;
        println!("{text}");
        return Ok(());
    }
    println!("scenario {} ({})", r.scenario, a.scenario.display());
    let rows: [(&str, f64, &str, &str); 16] = [
        ("R", r.radius, "m", "container radius"),
        ("h", r.fill_height, "m", "fill height"),
        ("g", r.g, "m/s²", ""),
        ("m_F", r.m_f, "kg", "liquid mass rho pi R^2 h"),
        ("m1", r.m1, "kg", "sloshing mass (2.2)"),
        ("m1/m_F", r.m1_over_mf, "-", ""),
        ("omega1", r.omega1, "rad/s", "natural frequency (2.3)"),
        ("zeta1", r.zeta1, "-", r.zeta1_source),
        ("zeta1 (2.4)", r.zeta1_eq24, "-", "damping ratio of (2.4)"),
        ("beta", r.beta, "1/m^2", "omega1^4 / g^2"),
        (
            "alpha/R^2",
            r.alpha_over_r2,
            "1/m^2",
            "spring nonlinearity (2.11)",
        ),
        ("eta gain", r.eta_gain, "-", "eta = gain * r1 (2.16)"),
        ("eta_max", r.eta_max, "m", "limit of the scenario"),
        (
            "eta_max bound",
            r.eta_max_bound,
            "m",
            "largest eta_max the model can mean",
        ),
        ("period", r.natural_period_s, "s", "2 pi / omega1"),
        (
            "damped period",
            r.damped_period_s,
            "s",
            "2 pi / (omega1 sqrt(1 - zeta1^2))",
        ),
    ];
    for (name, v, unit, note) in rows {
        println!("  {name:<14} {:>14} {unit:<6} {note}", num(v));
    }
    Ok(())
}
