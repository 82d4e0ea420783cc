//! The Section 4.1 comparison: 2-1-2, ZV, ZVD, rest-to-rest and time-optimal
//! references over the same straight-line distance and the same time, each
//! applied open loop to the nonlinear plant (2.19). A scenario with moves
//! (Section 4.2's 0 -> 0.8 -> 0 m) is compared phase by phase in one run per
//! method, the sloshing one phase leaves carried into the next.

use slosh_model::{Input, Params, Reference};
use slosh_scenario::Scenario;

use crate::baseline::{Baseline, Shaper};
use crate::sim::{eta_metrics, simulate_open_loop, Sample};
use crate::timeopt::{self, ToOptions, ToProblem};
use crate::{FlatModel, PlanError, Trajectory};

/// Every compared method in table order: its key (JSON, file names) and
/// its name (tables, legends).
pub const METHODS: [(&str, &str); 5] = [
    ("212", "2-1-2"),
    ("zv", "ZV shaper"),
    ("zvd", "ZVD shaper"),
    ("r2r", "rest-to-rest"),
    ("to", "time-optimal"),
];

/// The name of method `key` (the key itself if it is none of [`METHODS`]).
pub fn method_name(key: &str) -> &str {
    METHODS.iter().find(|m| m.0 == key).map_or(key, |m| m.1)
}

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

/// One phase of the comparison (a scenario's move): every method moves
/// over the same distance in the same T; the run goes on from the phase
/// before, so its residual sloshing is carried in.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseCompare {
    /// Start and goal of the move (m).
    pub from: [f64; 2],
    /// Goal (m).
    pub goal: [f64; 2],
    /// Start of the move on the run's clock (s).
    pub t0: f64,
    /// Transfer time of the move (s).
    pub t_f: f64,
    /// End of the phase's residual window (s): where the next move starts,
    /// or the arrival plus `window` for the last.
    pub t_eval: f64,
    /// Straight-line distance (m).
    pub distance: f64,
    /// Peak line acceleration of the 2-1-2 base profile (m/s²).
    pub a_212: f64,
    /// Cruise velocity of the 2-1-2 base profile (m/s).
    pub v_212: f64,
    /// The TO ran without the acceleration/velocity limits.
    pub to_limits_relaxed: bool,
    /// Per method (same keys and order as [`Comparison::rows`]): max η̄
    /// during the move [t0, t0 + T] and max η̄ after it up to `t_eval` (m).
    pub eta: Vec<(&'static str, f64, f64)>,
}

/// The whole comparison.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// Transfer time used (s); the first move's with `moves`.
    pub t_f: f64,
    /// Straight-line distance (m); the first move's with `moves`.
    pub distance: f64,
    /// Residual window after arrival (s).
    pub window: f64,
    /// Peak line acceleration of the 2-1-2 base profile (m/s²); the first move's.
    pub a_212: f64,
    /// The TO ran without the acceleration/velocity limits (they admit no
    /// motion in T) in some phase.
    pub to_limits_relaxed: bool,
    /// Rows in the order 212, zv, zvd, r2r, to. With `moves`: max η̄ over
    /// every move up to the last arrival, residual over `window` after it,
    /// peaks over all moves, the run over all of them.
    pub rows: Vec<Row>,
    /// Each phase (one without `moves`).
    pub phases: Vec<PhaseCompare>,
}

/// One method's reference for one phase, in the phase's local time.
enum Method {
    Shaped(Baseline),
    Flat(Box<Trajectory>),
}

impl Method {
    fn u(&self, t: f64) -> Input {
        match self {
            Method::Shaped(b) => b.u(t),
            Method::Flat(tr) => tr.at(t).u,
        }
    }

    fn breaks(&self, t_f: f64) -> Vec<f64> {
        match self {
            Method::Shaped(b) => b.breaks(),
            Method::Flat(tr) if tr.kind == crate::trajectory::KIND_SEGMENTS => {
                tr.breaks[..=tr.n_segments as usize].to_vec()
            }
            Method::Flat(_) => vec![0.0, t_f],
        }
    }

    /// Peak |u| and |q̇0| per axis over [0, T].
    fn peaks(&self, t_f: f64) -> ([f64; 2], [f64; 2]) {
        match self {
            Method::Shaped(b) => peaks_of(
                |t| {
                    let l = b.line(t);
                    let dir = b.dir;
                    (
                        [l[2] * dir[0], l[2] * dir[1]],
                        [l[1] * dir[0], l[1] * dir[1]],
                    )
                },
                t_f,
            ),
            Method::Flat(tr) => peaks_of(
                |t| {
                    let p = tr.at(t);
                    ([p.u.x, p.u.y], [p.dq[2], p.dq[3]])
                },
                t_f,
            ),
        }
    }
}

/// Every method's reference for one single-move scenario.
struct PhaseMethods {
    t_f: f64,
    a_212: f64,
    v_212: f64,
    relaxed: bool,
    methods: Vec<(&'static str, Method)>,
}

fn phase_methods(s: &Scenario, params: &Params) -> Result<PhaseMethods, PlanError> {
    let model = FlatModel::from_params(params).with_line(crate::line::direction(s));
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
    let (a_212, v_212) = (b212.base.a, b212.base.v);
    let zv = Baseline::shaped(start, goal, t_f, a_line, 0.0, Some(Shaper::Zv), w, z)?;
    let zvd = Baseline::shaped(start, goal, t_f, a_line, 0.0, Some(Shaper::Zvd), w, z)?;
    let alpha = crate::r2r::r2r_coefficients(s.planner.r)?;
    let r2r = Trajectory::r2r(&model, start, goal, t_f, s.planner.r, &alpha, None)?;
    Ok(PhaseMethods {
        t_f,
        a_212,
        v_212,
        relaxed,
        methods: vec![
            ("212", Method::Shaped(b212)),
            ("zv", Method::Shaped(zv)),
            ("zvd", Method::Shaped(zvd)),
            ("r2r", Method::Flat(r2r)),
            ("to", Method::Flat(to_traj)),
        ],
    })
}

/// Run the comparison for a scenario: T is `planner.t_f`, or the minimum time
/// of the time-optimal planner when that is not given. With `moves`, every
/// phase is compared in turn in one continuous open-loop run per method:
/// phase i starts after phase i − 1's arrival and dwell, from whatever
/// sloshing that phase left.
pub fn section41(s: &Scenario, window: f64) -> Result<Comparison, PlanError> {
    let params = Params::from_config(&s.model).map_err(|e| PlanError::Invalid {
        field: "model",
        reason: e.to_string(),
    })?;
    let mut phases: Vec<(f64, PhaseMethods, [f64; 2], [f64; 2])> = Vec::new();
    let mut t0 = 0.0;
    let mut dwell = Vec::new();
    for (p, dwell_s) in s.phases() {
        let m = phase_methods(&p, &params)?;
        let t_next = t0 + m.t_f + dwell_s;
        phases.push((t0, m, [p.start.x, p.start.y], [p.goal.x, p.goal.y]));
        dwell.push(dwell_s);
        t0 = t_next;
    }
    // Scenario::phases gives at least one phase.
    let t_last = phases.last().map_or(0.0, |(t0, m, _, _)| t0 + m.t_f);
    let start = [s.start.x, s.start.y];
    let t_end = t_last + window;
    let dt = 1e-3;
    let n_methods = phases[0].1.methods.len();
    let mut rows = Vec::new();
    let mut phase_eta: Vec<Vec<(&'static str, f64, f64)>> = vec![Vec::new(); phases.len()];
    for k in 0..n_methods {
        let key = phases[0].1.methods[k].0;
        // The phase in force at t: the last that started by then (each
        // method's u is zero outside its own move).
        let at = |t: f64| {
            let i = phases.partition_point(|p| p.0 <= t).saturating_sub(1);
            (phases[i].0, &phases[i].1.methods[k].1)
        };
        let u = |t: f64| {
            let (t0, m) = at(t);
            m.u(t - t0)
        };
        let breaks: Vec<f64> = phases
            .iter()
            .flat_map(|(t0, m, _, _)| {
                m.methods[k]
                    .1
                    .breaks(m.t_f)
                    .into_iter()
                    .map(move |b| b + t0)
            })
            .collect();
        let run = simulate_open_loop(&params, start, u, &breaks, t_end, dt)?;
        let (m, r) = eta_metrics(&run, t_last, window);
        let uu = run
            .iter()
            .map(|s| {
                let u = u(s.t);
                [u.x, u.y]
            })
            .collect();
        let (mut pu, mut pv) = ([0.0f64; 2], [0.0f64; 2]);
        for (i, (t0, pm, _, _)) in phases.iter().enumerate() {
            let (a, b) = pm.methods[k].1.peaks(pm.t_f);
            for j in 0..2 {
                pu[j] = pu[j].max(a[j]);
                pv[j] = pv[j].max(b[j]);
            }
            let t_arr = t0 + pm.t_f;
            let t_eval = if i + 1 < phases.len() {
                phases[i + 1].0
            } else {
                t_end
            };
            let (during, after) = window_metrics(&run, *t0, t_arr, t_eval);
            phase_eta[i].push((key, during, after));
        }
        rows.push(Row {
            key,
            max_eta: m,
            residual_eta: r,
            peak_u: pu,
            peak_v: pv,
            run,
            u: uu,
        });
    }
    let n = phases.len();
    let out_phases = phases
        .iter()
        .zip(phase_eta)
        .enumerate()
        .map(|(i, ((t0, m, from, goal), eta))| PhaseCompare {
            from: *from,
            goal: *goal,
            t0: *t0,
            t_f: m.t_f,
            t_eval: if i + 1 < n {
                t0 + m.t_f + dwell[i]
            } else {
                t_end
            },
            distance: (goal[0] - from[0]).hypot(goal[1] - from[1]),
            a_212: m.a_212,
            v_212: m.v_212,
            to_limits_relaxed: m.relaxed,
            eta,
        })
        .collect::<Vec<_>>();
    let first = &out_phases[0];
    Ok(Comparison {
        t_f: first.t_f,
        distance: first.distance,
        window,
        a_212: first.a_212,
        to_limits_relaxed: out_phases.iter().any(|p| p.to_limits_relaxed),
        rows,
        phases: out_phases,
    })
}

/// Max η̄ on [t0, t_arr] and on (t_arr, t_eval] of a run.
fn window_metrics(run: &[Sample], t0: f64, t_arr: f64, t_eval: f64) -> (f64, f64) {
    let mut during = 0.0f64;
    let mut after = 0.0f64;
    for s in run {
        if s.t < t0 - 1e-12 {
            continue;
        }
        if s.t <= t_arr + 1e-12 {
            during = during.max(s.eta);
        } else if s.t <= t_eval + 1e-12 {
            after = after.max(s.eta);
        }
    }
    (during, after)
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
