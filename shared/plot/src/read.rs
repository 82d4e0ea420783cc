//! Reading a recorded run into a [`Series`]: the log itself, or the CSV
//! files `slosh export LOG --csv DIR` wrote from it (the same numbers).

use std::collections::BTreeMap;
use std::path::Path;

use slosh_model::{Params, RefPoint, Reference};
use slosh_record::{Reader, Sample};
use slosh_scenario::Scenario;
use slosh_wire::{Actuation, Estimate, Measurement, Trajectory};

use crate::scene::{params, reason, scenario_of_header};
use crate::series::{Series, X1};
use crate::PlotError;

/// The samples of one cycle.
#[derive(Default)]
struct Cycle {
    m: Option<Measurement>,
    e: Option<Estimate>,
    a: Option<Actuation>,
}

/// The plans of a run, each in force from its t0; a replan replaces those
/// starting at or after its t0 (`slosh_reference::Schedule`'s rule, without
/// its capacity: a log holds any number of replans).
#[derive(Default)]
struct Plans(Vec<Box<Trajectory>>);

impl Plans {
    fn offer(&mut self, p: Box<Trajectory>) {
        let keep = self.0.partition_point(|q| q.t0 < p.t0);
        self.0.truncate(keep);
        self.0.push(p);
    }
}

impl Reference for Plans {
    fn at(&self, t: f64) -> RefPoint {
        let i = self.0.partition_point(|p| p.t0 <= t).saturating_sub(1);
        self.0[i].at(t)
    }

    fn duration(&self) -> f64 {
        self.0.last().map_or(0.0, |p| p.duration())
    }
}

impl Series {
    /// Read a flight-recorder log (`slosh run --record`, `slosh sim
    /// --record`) in one pass, matching samples by cycle (seq). The label
    /// is the controller (and the CBF form); η̄ uses the scenario in the
    /// header; the reference is the plans the log holds. A truncated log
    /// is read up to its last whole record.
    pub fn from_log(path: &Path) -> Result<Self, PlotError> {
        let reader = Reader::open(path).map_err(|e| PlotError::read(path, reason(e)))?;
        let header = reader.header().clone();
        let params = params(&scenario_of_header(path, &header)?, path)?;
        let mut cycles = BTreeMap::<u64, Cycle>::new();
        let mut plans = Plans::default();
        for r in reader {
            match r.sample {
                Sample::Measurement(m) => cycles.entry(m.seq).or_default().m = Some(m),
                Sample::Estimate(e) => cycles.entry(e.seq).or_default().e = Some(e),
                // The safety filter's output: what the plant got, whichever
                // controller (or the fallback) produced it.
                Sample::Actuation(a) => cycles.entry(a.seq).or_default().a = Some(a),
                Sample::Plan(p) => {
                    let tr = p
                        .trajectory()
                        .filter(|tr| tr.validate().is_ok())
                        .ok_or_else(|| {
                            PlotError::read(
                                path,
                                format!("plan {}: not a trajectory of this build", p.seq),
                            )
                        })?;
                    plans.offer(tr);
                }
                _ => {}
            }
        }
        let label = if header.cbf.is_empty() || header.cbf == "none" {
            header.controller.clone()
        } else {
            format!("{} + CBF {}", header.controller, header.cbf)
        };
        // A replay's states are the log's: said in the legend, so that
        // identical state panels are not read as identical control.
        let label = if header.is_replay() {
            format!("{label} (replay: recorded states)")
        } else {
            label
        };
        let plans = (!plans.0.is_empty()).then_some(&plans);
        Ok(assemble(label, &cycles, &params, plans))
    }

    /// Read `measurement.csv` (required), `estimate.csv` and
    /// `actuation.csv` from a `slosh export --csv` directory. The CSVs carry
    /// no plan: set the reference with [`Series::set_reference`] if you
    /// have it. The label is the directory's name.
    pub fn from_csv_dir(dir: &Path, scenario: &Scenario) -> Result<Self, PlotError> {
        let params = params(scenario, dir)?;
        let mut cycles = BTreeMap::<u64, Cycle>::new();
        let m = dir.join("measurement.csv");
        let rows = csv_rows(&m, &["seq", "t_s", "x1_m", "y1_m", "x0_m", "y0_m"])?
            .ok_or_else(|| PlotError::read(&m, "no such file"))?;
        for r in rows {
            cycles.entry(r[0] as u64).or_default().m = Some(Measurement {
                seq: r[0] as u64,
                t: r[1],
                q: [r[2], r[3], r[4], r[5]],
                ..Default::default()
            });
        }
        let cols = [
            "seq", "t_s", "x1_m", "y1_m", "x0_m", "y0_m", "dx1_mps", "dy1_mps", "dx0_mps",
            "dy0_mps",
        ];
        for r in csv_rows(&dir.join("estimate.csv"), &cols)?.unwrap_or_default() {
            cycles.entry(r[0] as u64).or_default().e = Some(Estimate {
                seq: r[0] as u64,
                t: r[1],
                q1: [r[2], r[3], r[4], r[5]],
                q2: [r[6], r[7], r[8], r[9]],
                ..Default::default()
            });
        }
        let cols = [
            "seq",
            "t_s",
            "u_x_mps2",
            "u_y_mps2",
            "u_nominal_x_mps2",
            "u_nominal_y_mps2",
            "flags",
        ];
        for r in csv_rows(&dir.join("actuation.csv"), &cols)?.unwrap_or_default() {
            cycles.entry(r[0] as u64).or_default().a = Some(Actuation {
                seq: r[0] as u64,
                t: r[1],
                u: [r[2], r[3]],
                u_nominal: [r[4], r[5]],
                flags: r[6] as u32,
                ..Default::default()
            });
        }
        let label = dir
            .file_name()
            .map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into());
        Ok(assemble(label, &cycles, &params, None))
    }
}

/// The columns `want` of every row of a CSV file as f64 (integers up to
/// 2⁵³ are exact); None if the file does not exist.
fn csv_rows(path: &Path, want: &[&str]) -> Result<Option<Vec<Vec<f64>>>, PlotError> {
    let mut r = match csv::Reader::from_path(path) {
        Ok(r) => r,
        Err(e) => match e.kind() {
            csv::ErrorKind::Io(io) if io.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            _ => return Err(PlotError::read(path, e)),
        },
    };
    let head = r.headers().map_err(|e| PlotError::read(path, e))?.clone();
    let idx = want
        .iter()
        .map(|w| {
            head.iter()
                .position(|h| h == *w)
                .ok_or_else(|| PlotError::read(path, format!("no column {w}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut rows = Vec::new();
    for (n, rec) in r.records().enumerate() {
        let rec = rec.map_err(|e| PlotError::read(path, e))?;
        let row = idx
            .iter()
            .zip(want)
            .map(|(&i, w)| {
                let cell = rec.get(i).unwrap_or("");
                cell.parse::<f64>().map_err(|_| {
                    PlotError::read(
                        path,
                        format!("row {}: {w}: {cell:?} is not a number", n + 2),
                    )
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        rows.push(row);
    }
    Ok(Some(rows))
}

/// The columns of the cycles, in seq order; NaN where a sample is missing.
fn assemble(
    label: String,
    cycles: &BTreeMap<u64, Cycle>,
    params: &Params,
    plans: Option<&Plans>,
) -> Series {
    let c: Vec<&Cycle> = cycles.values().collect();
    let nan = f64::NAN;
    let col = |f: &dyn Fn(&Cycle) -> Option<f64>| -> Vec<f64> {
        c.iter().map(|c| f(c).unwrap_or(nan)).collect()
    };
    let t = col(&|c| c.m.map(|m| m.t).or(c.e.map(|e| e.t)).or(c.a.map(|a| a.t)));
    let mut s = Series::new(label, t);
    s.q = std::array::from_fn(|i| col(&|c| c.m.map(|m| m.q[i])));
    if c.iter().any(|c| c.e.is_some()) {
        s.dq = std::array::from_fn(|i| col(&|c| c.e.map(|e| e.q2[i])));
        s.q_err = std::array::from_fn(|i| col(&|c| Some(c.e?.q1[i] - c.m?.q[i])));
        let d = s.differences();
        s.dq_err = std::array::from_fn(|i| s.dq[i].iter().zip(&d[i]).map(|(e, d)| e - d).collect());
    } else {
        s.differentiate();
    }
    if c.iter().any(|c| c.a.is_some()) {
        s.u = std::array::from_fn(|i| col(&|c| c.a.map(|a| a.u[i])));
        s.u_nominal = std::array::from_fn(|i| col(&|c| c.a.map(|a| a.u_nominal[i])));
        s.flags = c.iter().map(|c| c.a.map_or(0, |a| a.flags)).collect();
    }
    if !s.q[X1].is_empty() {
        s.set_eta(params);
    }
    if let Some(p) = plans {
        s.set_reference(p);
    }
    s
}
