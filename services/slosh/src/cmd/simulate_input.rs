//! `slosh simulate-input SCENARIO --input U.csv --out X.csv`: the nonlinear
//! plant (2.19) from rest at the scenario start under a given container
//! acceleration profile, linearly interpolated between the input rows.

use std::path::{Path, PathBuf};

use serde::Serialize;
use slosh_model::dynamics::Mismatch;
use slosh_model::height::eta_bar;
use slosh_model::integrate::{rk4_substeps, Dp54, Dp54Settings};
use slosh_model::{Input, Params, Plant, PlantOptions, State, Q4};

use crate::CliError;

/// Which integrator advances the plant between input rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Integrator {
    /// Fixed-step RK4, 1e-4 s sub-steps (or loop.plant_substeps per row
    /// interval if that is finer).
    Rk4,
    /// Adaptive Dormand-Prince 5(4), rtol 1e-10, restarted at every row.
    Dp54,
}

/// Arguments of `slosh simulate-input`.
#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (TOML): model, start position, (4.4) mismatch on/off.
    /// The scenario's white noise is not applied (the run is deterministic).
    pub scenario: PathBuf,
    #[arg(long = "set", value_name = "FIELD=VALUE", help = crate::cmd::scenario_set::HELP, value_parser = slosh_scenario::Override::parse)]
    pub set: Vec<slosh_scenario::Override>,
    /// Input CSV with header row and columns t,ux,uy (s, m/s²); t strictly
    /// increasing; u is linearly interpolated between rows.
    #[arg(long)]
    pub input: PathBuf,
    /// Output CSV: t,x1,y1,x0,y0,dx1,dy1,dx0,dy0,eta at the input times (SI).
    #[arg(long)]
    pub out: PathBuf,
    /// Integrator.
    #[arg(long, value_enum, default_value_t = Integrator::Dp54)]
    pub integrator: Integrator,
    /// Print a one-object JSON summary instead of the one-line summary.
    #[arg(long)]
    pub json: bool,
}

/// RK4 sub-step bound (s).
const RK4_MAX_STEP: f64 = 1e-4;

/// The input profile: strictly increasing times and the input at each.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    /// Times (s).
    pub t: Vec<f64>,
    /// Container acceleration at each time (m/s²).
    pub u: Vec<Input>,
}

/// One output row.
#[derive(Serialize)]
struct Row {
    t: f64,
    x1: f64,
    y1: f64,
    x0: f64,
    y0: f64,
    dx1: f64,
    dy1: f64,
    dx0: f64,
    dy0: f64,
    eta: f64,
}

fn row(p: &Params, t: f64, x: &State) -> Row {
    Row {
        t,
        x1: x[0],
        y1: x[1],
        x0: x[2],
        y0: x[3],
        dx1: x[4],
        dy1: x[5],
        dx0: x[6],
        dy0: x[7],
        eta: eta_bar(p, x[0], x[1]),
    }
}

/// Read and check an input profile; errors name the file, line and column.
pub fn read_profile(path: &Path) -> Result<Profile, CliError> {
    let file = path.display().to_string();
    let input = |m: String| CliError::Input(format!("{file}: {m}"));
    let mut rd = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .from_path(path)
        .map_err(|e| input(format!("(file): {}", csv_reason(&e))))?;
    let headers = rd
        .headers()
        .map_err(|e| input(format!("line 1 (header): {}", csv_reason(&e))))?
        .clone();
    let mut cols = [0usize; 3];
    for (c, name) in cols.iter_mut().zip(["t", "ux", "uy"]) {
        *c = headers.iter().position(|h| h == name).ok_or_else(|| {
            input(format!(
                "line 1 (header): missing column {name:?} (need t,ux,uy, got {:?})",
                headers.iter().collect::<Vec<_>>().join(",")
            ))
        })?;
    }
    let mut prof = Profile {
        t: Vec::new(),
        u: Vec::new(),
    };
    for rec in rd.records() {
        let rec = rec.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line());
            input(format!("line {line}: {}", csv_reason(&e)))
        })?;
        let line = rec.position().map_or(0, |p| p.line());
        let mut v = [0.0; 3];
        for ((x, &c), name) in v.iter_mut().zip(&cols).zip(["t", "ux", "uy"]) {
            let s = rec.get(c).unwrap_or("");
            *x = s
                .parse::<f64>()
                .map_err(|_| input(format!("line {line}, column {name}: not a number: {s:?}")))?;
            if !x.is_finite() {
                return Err(input(format!(
                    "line {line}, column {name}: must be finite, got {s}"
                )));
            }
        }
        if let Some(&prev) = prof.t.last() {
            if v[0] <= prev {
                return Err(input(format!(
                    "line {line}, column t: must be > the previous t {prev} (strictly increasing), got {}",
                    v[0]
                )));
            }
        }
        prof.t.push(v[0]);
        prof.u.push(Input::new(v[1], v[2]));
    }
    if prof.t.is_empty() {
        return Err(input(
            "no data rows (need a header t,ux,uy and at least one row)".into(),
        ));
    }
    Ok(prof)
}

fn csv_reason(e: &csv::Error) -> String {
    match e.kind() {
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => format!("has {len} fields, the header has {expected_len}"),
        csv::ErrorKind::Io(io) => io.to_string(),
        csv::ErrorKind::Utf8 { .. } => "not valid UTF-8".into(),
        _ => e.to_string().replace('\n', " "),
    }
}

/// Integrate the plant from rest at `x_start` over the profile; one state
/// per input time. `substeps` is the scenario's loop.plant_substeps.
pub fn simulate(
    plant: &Plant,
    x_start: &State,
    prof: &Profile,
    integ: Integrator,
    substeps: usize,
) -> Result<Vec<State>, CliError> {
    let mut out = Vec::with_capacity(prof.t.len());
    let mut x = *x_start;
    out.push(x);
    let d = Q4::zeros();
    let mut dp = Dp54::new(Dp54Settings {
        rtol: 1e-10,
        atol: 1e-13,
        ..Dp54Settings::default()
    });
    for k in 1..prof.t.len() {
        let (t0, t1) = (prof.t[k - 1], prof.t[k]);
        let (u0, u1) = (prof.u[k - 1], prof.u[k]);
        let dt = t1 - t0;
        let mut f = |t: f64, x: &State| {
            let u = u0 + (u1 - u0) * ((t - t0) / dt);
            plant.deriv(t, x, &u, &d)
        };
        x = match integ {
            Integrator::Rk4 => {
                // The small slack keeps an exact multiple of the step from
                // gaining a sub-step through rounding.
                let n = ((dt / RK4_MAX_STEP) * (1.0 - 1e-12)).ceil() as usize;
                rk4_substeps(&mut f, t0, &x, dt, n.max(substeps).max(1))
            }
            Integrator::Dp54 => dp
                .integrate(&mut f, t0, &x, t1, |_| {})
                .map_err(|e| CliError::Failed(format!("dp54: {e}")))?,
        };
        if x.iter().any(|v| !v.is_finite()) {
            return Err(CliError::Failed(format!(
                "the plant state became non-finite by t = {t1} s"
            )));
        }
        out.push(x);
    }
    Ok(out)
}

fn write_rows(p: &Params, prof: &Profile, xs: &[State], out: &Path) -> Result<(), CliError> {
    let dir = match out.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = out.display();
    if !dir.is_dir() {
        return Err(CliError::Input(format!(
            "{name}: directory {} does not exist",
            dir.display()
        )));
    }
    // Write next to the target and rename at the end: nothing half-written.
    let tmp = tempfile::Builder::new()
        .prefix(".slosh-out-")
        .tempfile_in(dir)
        .map_err(|e| CliError::Input(format!("{name}: cannot write there: {e}")))?;
    let mut w = csv::Writer::from_writer(std::io::BufWriter::new(tmp.as_file()));
    for (&t, x) in prof.t.iter().zip(xs) {
        w.serialize(row(p, t, x))
            .map_err(|e| CliError::Failed(format!("{name}: {e}")))?;
    }
    w.flush()
        .map_err(|e| CliError::Failed(format!("{name}: {e}")))?;
    drop(w);
    tmp.as_file()
        .sync_all()
        .map_err(|e| CliError::Failed(format!("{name}: {e}")))?;
    tmp.persist(out)
        .map_err(|e| CliError::Failed(format!("{name}: {}", e.error)))?;
    Ok(())
}

/// Run `slosh simulate-input`.
pub fn run(a: Args) -> Result<(), CliError> {
    let s = crate::cmd::scenario_set::load(&a.scenario, &a.set)?.scenario;
    let p = Params::from_config(&s.model)
        .map_err(|e| CliError::Input(format!("{}: model.{e}", a.scenario.display())))?;
    let prof = read_profile(&a.input)?;
    let plant = Plant {
        params: p,
        options: PlantOptions {
            mismatch: s.disturbance.mismatch.then(Mismatch::default),
        },
    };
    let mut x0 = State::zeros();
    x0[2] = s.start.x;
    x0[3] = s.start.y;
    let xs = simulate(&plant, &x0, &prof, a.integrator, s.loop_.plant_substeps)?;
    write_rows(&p, &prof, &xs, &a.out)?;
    let eta_peak = xs
        .iter()
        .map(|x| eta_bar(&p, x[0], x[1]))
        .fold(0.0, f64::max);
    let t_end = *prof.t.last().unwrap_or(&0.0);
    if a.json {
        let j = serde_json::json!({
            "out": a.out.display().to_string(),
            "rows": xs.len(),
            "t_end": t_end,
            "integrator": format!("{:?}", a.integrator).to_lowercase(),
            "mismatch": s.disturbance.mismatch,
            "eta_peak": eta_peak,
            "eta_max": s.limits.eta_max,
        });
        println!("{j}");
    } else {
        println!(
            "wrote {} rows to {} (t_end {t_end} s, peak eta {:.3} mm at the rows, eta_max {:.3} mm)",
            xs.len(),
            a.out.display(),
            eta_peak * 1e3,
            s.limits.eta_max * 1e3
        );
    }
    Ok(())
}
