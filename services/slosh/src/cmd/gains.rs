//! `slosh gains SCENARIO [--json]`: the controller and observer gains a
//! scenario puts in use (LQR K from the Riccati equation, ESO poles, the
//! TSMC/SMC/LMPC/CBF settings), with the comparison to the thesis' (4.3).

use std::io::Write;
use std::path::PathBuf;

use nalgebra::{SMatrix, SVector};
use serde::Serialize;
use slosh_control::lqr::{care_residual, gain_sloshing_first, lqr_gain, K_43};
use slosh_control::Eso;
use slosh_model::linear::{a_linear, b_linear};
use slosh_model::Params;
use slosh_scenario::{Lmpc, Smc, Tsmc};

use crate::CliError;

/// Arguments of `slosh gains`.
#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
    #[arg(long = "set", value_name = "FIELD=VALUE", help = crate::cmd::scenario_set::HELP, value_parser = slosh_scenario::Override::parse)]
    pub set: Vec<slosh_scenario::Override>,
    /// Print exactly one JSON object instead of the summary.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Report<'a> {
    scenario: &'a str,
    /// K (2×8, rows) for x = [x1, y1, x0, y0, ẋ1, ẏ1, ẋ0, ẏ0], u = −K x.
    lqr_k: [[f64; 8]; 2],
    lqr_q: [f64; 8],
    lqr_r: f64,
    lqr_are_residual: f64,
    lqr_closed_loop_poles: Vec<[f64; 2]>,
    lqr_compensate: bool,
    /// (4.3) as printed, and the closest reproduction found.
    thesis_k43: [[f64; 8]; 2],
    k43_reproduction: K43Repro,
    eso_kind: &'a str,
    eso_sigma: [f64; 3],
    eso_delta: f64,
    /// Continuous error poles eig(A)/δ of (3.7), [re, im] (rad/s).
    eso_poles: Vec<[f64; 2]>,
    /// Corrector gain (l1, l2, l3) of the discrete observer at the loop rate.
    eso_discrete_gain: [f64; 3],
    tsmc: Tsmc,
    smc: Smc,
    lmpc: Lmpc,
    cbf_c_eps: f64,
    cbf_alpha: f64,
    rate_hz: f64,
}

#[derive(Serialize)]
struct K43Repro {
    note: &'static str,
    state_order: [&'static str; 8],
    r: f64,
    k: [[f64; 8]; 2],
    max_abs_diff_to_printed: f64,
}

fn rows(k: &SMatrix<f64, 2, 8>) -> [[f64; 8]; 2] {
    let mut o = [[0.0; 8]; 2];
    for (i, row) in o.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = k[(i, j)];
        }
    }
    o
}

/// Run `slosh gains`.
pub fn run(a: Args) -> Result<(), CliError> {
    let s = crate::cmd::scenario_set::load(&a.scenario, &a.set)?.scenario;
    let file = a.scenario.display().to_string();
    let p =
        Params::from_config(&s.model).map_err(|e| CliError::Input(format!("{file}: model.{e}")))?;
    let l = &s.controller.lqr;
    let (k, x) = lqr_gain(&p, &l.q, l.r).map_err(|e| CliError::Input(format!("{file}: {e}")))?;
    let am = a_linear(&p);
    let bm = b_linear();
    let qm = SMatrix::<f64, 8, 8>::from_diagonal(&SVector::<f64, 8>::from(l.q));
    let rm = SMatrix::<f64, 2, 2>::identity() * l.r;
    let res = care_residual(&am, &bm, &qm, &rm, &x).norm() / x.norm().max(1e-300);
    let cl = (am - bm * k).complex_eigenvalues();
    let mut cl: Vec<[f64; 2]> = cl.iter().map(|c| [c.re, c.im]).collect();
    cl.sort_by(|u, v| u[0].total_cmp(&v[0]).then(u[1].total_cmp(&v[1])));
    let k43 = gain_sloshing_first(&p, &l.q, 1.0).map_err(|e| CliError::Failed(e.to_string()))?;
    let k43r = rows(&k43);
    let diff = k43r
        .iter()
        .flatten()
        .zip(K_43.iter().flatten())
        .map(|(u, v)| (u - v).abs())
        .fold(0.0, f64::max);
    let eso = Eso::new(&s.eso, &p).map_err(|e| CliError::Input(format!("{file}: {e}")))?;
    let poles: Vec<[f64; 2]> = eso.poles().iter().map(|c| [c.re, c.im]).collect();
    let g = eso.discrete_gain(1.0 / s.loop_.rate_hz);
    let r = Report {
        scenario: &s.name,
        lqr_k: rows(&k),
        lqr_q: l.q,
        lqr_r: l.r,
        lqr_are_residual: res,
        lqr_closed_loop_poles: cl,
        lqr_compensate: l.compensate,
        thesis_k43: K_43,
        k43_reproduction: K43Repro {
            note: "(4.3) is the LQR gain for R = 1 (not 0.01) with the state ordered sloshing first; in the stated order it is not stabilising",
            state_order: ["x1", "y1", "dx1", "dy1", "x0", "y0", "dx0", "dy0"],
            r: 1.0,
            k: k43r,
            max_abs_diff_to_printed: diff,
        },
        eso_kind: match s.eso.kind {
            slosh_scenario::EsoKind::Linear => "linear",
            slosh_scenario::EsoKind::Nonlinear => "nonlinear",
        },
        eso_sigma: s.eso.sigma,
        eso_delta: s.eso.delta,
        eso_poles: poles,
        eso_discrete_gain: [g[0], g[1], g[2]],
        tsmc: s.controller.tsmc,
        smc: s.controller.smc,
        lmpc: s.controller.lmpc,
        cbf_c_eps: s.cbf.c_eps,
        cbf_alpha: s.cbf.alpha,
        rate_hz: s.loop_.rate_hz,
    };
    if a.json {
        let text = serde_json::to_string(&r).map_err(|e| CliError::Failed(e.to_string()))?;
        let _ = writeln!(std::io::stdout().lock(), "{text}");
        return Ok(());
    }
    let mut o = std::io::stdout().lock();
    let _ = writeln!(o, "scenario {} ({file})", r.scenario);
    let _ = writeln!(
        o,
        "  LQR Q = diag{:?}, R = {} I, x = [x1 y1 x0 y0 dx1 dy1 dx0 dy0]",
        r.lqr_q, r.lqr_r
    );
    for row in &r.lqr_k {
        let _ = writeln!(
            o,
            "    K  [{}]",
            row.iter()
                .map(|v| format!("{v:9.3}"))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
    let _ = writeln!(o, "    ARE relative residual {:.2e}", r.lqr_are_residual);
    let _ = writeln!(
        o,
        "    (4.3) = LQR with R = 1, state order [x1 y1 dx1 dy1 x0 y0 dx0 dy0]: K row 1 [{}] (max diff to printed {:.3})",
        k43r[0].iter().map(|v| format!("{v:.2}")).collect::<Vec<_>>().join(" "),
        diff
    );
    let _ = writeln!(
        o,
        "  ESO {} sigma {:?} delta {}: poles {}",
        r.eso_kind,
        r.eso_sigma,
        r.eso_delta,
        r.eso_poles
            .iter()
            .map(|p| format!("{:.1}{:+.1}i", p[0], p[1]))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let t = &r.tsmc;
    let _ = writeln!(
        o,
        "  TSMC k_s {:?} k_p {:?} lambda {:?} mu1 {:?} mu2 {:?} alpha {}",
        t.k_s, t.k_p, t.lambda, t.mu1, t.mu2, t.alpha
    );
    let m = &r.smc;
    let _ = writeln!(
        o,
        "  SMC  lambda {:?} mu1 {:?} mu2 {:?} boundary layer {}",
        m.lambda, m.mu1, m.mu2, m.boundary_layer
    );
    let _ = writeln!(
        o,
        "  LMPC horizon {} step {} s, Q {:?} R {:?}",
        r.lmpc.horizon, r.lmpc.step, r.lmpc.q, r.lmpc.r
    );
    let _ = writeln!(o, "  CBF  c_eps {} alpha {}", r.cbf_c_eps, r.cbf_alpha);
    Ok(())
}
