//! The Section 4.1 comparison: 2-1-2, ZV, ZVD, rest-to-rest and time-optimal
//! references over the same straight-line distance and the same time, each
//! applied open loop to the nonlinear plant (2.19).

use slosh_model::{Params, Reference};
use slosh_scenario::Scenario;

use crate::baseline::{Baseline, Shaper};
use crate::sim::{eta_metrics, simulate_open_loop, Sample};
use crate::timeopt::{self, ToOptions, ToProblem};
use crate::{FlatModel, PlanError, Trajectory};

/// One row of the comparison.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// `212`, `zv`, `zvd`, `r2r` or `to`.
    pub key: &'static str,
    /// Maximum true η̄ during the move [0, T] (m).
    pub max_eta: f64,
    /// Maximum true η̄ over the `window` after arrival (m): the residual amplitude.
    pub residual_eta: f64,
    /// Peak |u| per axis of the reference (m/s²).
    pub peak_u: [f64; 2],
    /// Peak |q̇0| per axis of the reference (m/s).
    pub peak_v: [f64; 2],
    /// The open-loop run through the nonlinear plant, every 1 ms (the
    /// figures of Section 4.1).
    pub run: Vec<Sample>,
    /// The reference's input at each sample of `run` (m/s²).
    pub u: Vec<[f64; 2]>,
}

/// The whole comparison.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// Transfer time used (s).
    pub t_f: f64,
    /// Straight-line distance (m).
    pub distance: f64,
    /// Residual window after arrival (s).
    pub window: f64,
    /// Peak line acceleration of the 2-1-2 base profile (m/s²).
    pub a_212: f64,
    /// The TO ran without the acceleration/velocity limits (they admit no motion in T).
    pub to_limits_relaxed: bool,
    /// Rows in the order 212, zv, zvd, r2r, to.
    pub rows: Vec<Row>,
}

/// Run the comparison for a scenario: T is `planner.t_f`, or the minimum time
/// of the time-optimal planner when that is not given.
pub fn section41(s: &Scenario, window: f64) -> Result<Comparison, PlanError> {
    let params = Params::from_config(&s.model).map_err(|e| PlanError::Invalid {
        field: "model",
        reason: e.to_string(),
    })?;
    let model = FlatModel::from_params(&params).with_line(crate::line::direction(s));
    let start = [s.start.x, s.start.y];
    let goal = [s.goal.x, s.goal.y];
    let d = (goal[0] - start[0]).hypot(goal[1] - start[1]);
    let mut prob = ToProblem::from_scenario(s, &model, ToOptions::default())?;
    let (t_f, to_traj, relaxed) = match s.planner.t_f {
        Some(t) => match timeopt::min_peak_eta(&prob, t) {
            Ok(sol) => (t, sol.trajectory, false),
            Err(PlanError::LimitsContradictory(_)) => {
                prob.u_max = [1e6; 2];
                prob.v_max = [1e6; 2];
                (t, timeopt::min_peak_eta(&prob, t)?.trajectory, true)
            }
            Err(e) => return Err(e),
        },
        None => {
            let sol = timeopt::min_time(&prob)?;
            (sol.t_f, sol.trajectory, false)
        }
    };
    let dir = [(goal[0] - start[0]) / d, (goal[1] - start[1]) / d];
    let a_line = Baseline::line_accel(dir, s.limits.u_max);
    let (w, z) = (params.omega1, params.zeta1);
    let b212 = Baseline::p212(start, goal, t_f, a_line, 0.0)?;
    let a_212 = b212.base.a;
    let zv = Baseline::shaped(start, goal, t_f, a_line, 0.0, Some(Shaper::Zv), w, z)?;
    let zvd = Baseline::shaped(start, goal, t_f, a_line, 0.0, Some(Shaper::Zvd), w, z)?;
    let alpha = crate::r2r::r2r_coefficients(s.planner.r)?;
    let r2r = Trajectory::r2r(&model, start, goal, t_f, s.planner.r, &alpha, None)?;
    let t_end = t_f + window;
    let dt = 1e-3;
    let mut rows = Vec::new();
    for (key, b) in [("212", &b212), ("zv", &zv), ("zvd", &zvd)] {
        let run = simulate_open_loop(&params, start, |t| b.u(t), &b.breaks(), t_end, dt)?;
        let (m, r) = eta_metrics(&run, t_f, window);
        let u = run
            .iter()
            .map(|s| {
                let u = b.u(s.t);
                [u.x, u.y]
            })
            .collect();
        let (pu, pv) = peaks_of(
            |t| {
                let l = b.line(t);
                (
                    [l[2] * dir[0], l[2] * dir[1]],
                    [l[1] * dir[0], l[1] * dir[1]],
                )
            },
            t_f,
        );
        rows.push(Row {
            key,
            max_eta: m,
            residual_eta: r,
            peak_u: pu,
            peak_v: pv,
            run,
            u,
        });
    }
    for (key, tr) in [("r2r", &*r2r), ("to", &*to_traj)] {
        let breaks: Vec<f64> = if tr.kind == crate::trajectory::KIND_SEGMENTS {
            tr.breaks[..=tr.n_segments as usize].to_vec()
        } else {
            vec![0.0, t_f]
        };
        let run = simulate_open_loop(&params, start, |t| tr.at(t).u, &breaks, t_end, dt)?;
        let (m, r) = eta_metrics(&run, t_f, window);
        let u = run
            .iter()
            .map(|s| {
                let u = tr.at(s.t).u;
                [u.x, u.y]
            })
            .collect();
        let (pu, pv) = peaks_of(
            |t| {
                let p = tr.at(t);
                ([p.u.x, p.u.y], [p.dq[2], p.dq[3]])
            },
            t_f,
        );
        rows.push(Row {
            key,
            max_eta: m,
            residual_eta: r,
            peak_u: pu,
            peak_v: pv,
            run,
            u,
        });
    }
    Ok(Comparison {
        t_f,
        distance: d,
        window,
        a_212,
        to_limits_relaxed: relaxed,
        rows,
    })
}

fn peaks_of(f: impl Fn(f64) -> ([f64; 2], [f64; 2]), t_f: f64) -> ([f64; 2], [f64; 2]) {
    let n = (t_f / 1e-3).ceil() as usize;
    let mut pu = [0.0f64; 2];
    let mut pv = [0.0f64; 2];
    for i in 0..=n {
        let (u, v) = f((i as f64 * 1e-3).min(t_f));
        for a in 0..2 {
            pu[a] = pu[a].max(u[a].abs());
            pv[a] = pv[a].max(v[a].abs());
        }
    }
    (pu, pv)
}
