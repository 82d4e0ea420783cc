//! slosh-plan: flatness-based motion planning for the sloshing container
//! (thesis Chapter 2.3-2.5) and the classic baselines of Section 4.1.
//!
//! * [`r2r`]: rest-to-rest polynomials of any order (2.56)-(2.58) and the
//!   via-point path (2.59)-(2.61).
//! * [`timeopt`]: the time-optimal planner with obstacles (2.62)-(2.68) on
//!   clarabel, and its fixed-T variant that minimises the peak η̄.
//! * [`baseline`]: 2-1-2 profile and ZV/ZVD input shapers.
//! * [`line`]: when a move along a straight line uses the line's flat
//!   output (2.44)-(2.50) instead of the per-axis one.
//! * [`trajectory`], [`flat`]: the fixed-capacity [`Trajectory`] every planner
//!   returns and the flat map, from `slosh-reference`.
//!
//! Entry points: [`plan_scenario`] (one move), [`moves::plan_phases`] (every phase).
#![warn(missing_docs)]

pub mod baseline;
pub mod check;
pub mod compare;
pub mod geometry;
pub mod line;
pub mod moves;
pub mod r2r;
pub mod replan;
pub mod sim;
pub mod timeopt;

use std::time::Instant;

use slosh_model::Params;
use slosh_scenario::{PlanMethod, Point, Scenario};

// The trajectory and its evaluation live in slosh-reference (the process
// contract carries them); re-exported under their old paths.
pub use slosh_reference::{flat, trajectory};
pub use slosh_reference::{FlatDerivs, FlatModel, Trajectory, TrajectoryData, MAX_SEGMENTS};

/// Why no plan was produced. Every message is one line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A scenario field the planner cannot use.
    #[error("{field}: {reason}")]
    Invalid {
        /// Dotted field path, e.g. `planner.t_f`.
        field: &'static str,
        /// Why.
        reason: String,
    },
    /// The goal cannot be reached (inside an obstacle, or walled off).
    #[error("infeasible: goal unreachable: {0}")]
    GoalUnreachable(String),
    /// The limits admit no motion (e.g. the fixed T is too short for them).
    #[error("infeasible: limits contradictory: {0}")]
    LimitsContradictory(String),
    /// The start lies inside an (inflated) obstacle.
    #[error("infeasible: start inside obstacle {index} (clearance {clearance:.4} m after inflation by {inflate:.3} m)")]
    StartInsideObstacle {
        /// Index in `obstacles`.
        index: usize,
        /// Signed clearance (negative: inside).
        clearance: f64,
        /// Inflation used (m).
        inflate: f64,
    },
    /// The numerical solver failed.
    #[error("solver failure: {0}")]
    Solver(String),
    /// A received trajectory sample is malformed.
    #[error("invalid trajectory: {0}")]
    InvalidTrajectory(String),
}

impl PlanError {
    /// The scenario asks for what cannot be planned (a field, the goal,
    /// the start or the limits), as opposed to the numerics failing on a
    /// problem that has an answer. Every command that plans says so the
    /// same way: bad input (exit 2) or a failure (exit 1).
    pub fn is_input(&self) -> bool {
        !matches!(self, PlanError::Solver(_))
    }
}

impl From<slosh_reference::TrajectoryError> for PlanError {
    fn from(e: slosh_reference::TrajectoryError) -> Self {
        match e {
            slosh_reference::TrajectoryError::Invalid { field, reason } => {
                PlanError::Invalid { field, reason }
            }
            slosh_reference::TrajectoryError::Malformed(m) => PlanError::InvalidTrajectory(m),
        }
    }
}

/// A plan and what it cost.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The reference (fixed capacity, ~180 kB, hence boxed).
    pub trajectory: Box<Trajectory>,
    /// `"time-optimal"`, `"min-peak-eta"` (time-optimal machinery with T fixed),
    /// `"rest-to-rest"` or `"rest-to-rest-via"`.
    pub method: &'static str,
    /// Transfer time (s).
    pub t_f: f64,
    /// Segments of the representation (N for the time-optimal planner, 1 for r2r).
    pub segments: usize,
    /// Wall time of planning (ms).
    pub solve_ms: f64,
    /// Peak planned η̄ (m), dense check at 1 ms.
    pub max_eta_planned: f64,
    /// Smallest clearance of the container centre to an inflated obstacle (m),
    /// dense check at 1 ms; `None` without obstacles.
    pub min_clearance: Option<f64>,
    /// Every limit holds (η̄, u, velocity, obstacles), dense check at 1 ms.
    pub feasible: bool,
    /// The limits the plan breaks, one line each (empty when feasible).
    pub infeasible_because: Vec<String>,
    /// Peaks of the dense check.
    pub peaks: check::Peaks,
    /// Smallest margin of the container inside `limits.workspace` (m),
    /// dense check at 1 ms; `None` without a workspace.
    pub workspace_margin: Option<f64>,
    /// SOCPs solved (0 for r2r).
    pub socp_solves: usize,
    /// Minimum time only: the optimum T of the stated problem (2.64) on the
    /// approximate model, before the true-η̄ guard (equal to `t_f` when the
    /// guard did not act).
    pub t_f_nominal: Option<f64>,
    /// η̄max actually planned with divided by the plan's limit (1: unguarded).
    pub eta_guard: f64,
    /// Minimum time only: the η̄ bound the plan was made for (m),
    /// `limits.eta_max·(1 − planner.eta_margin)·eta_guard`.
    pub eta_planned_for: Option<f64>,
    /// Peak true η̄ with u_r applied open loop to the nonlinear plant (2.19)
    /// from rest, over [0, t_f + 2 s] (m).
    pub max_eta_true: f64,
    /// Where planning spent its time, stage by stage.
    pub stages: Vec<PlanStage>,
}

/// One stage of planning: the SOCPs it solved and what they cost.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PlanStage {
    /// `search` (the minimum-T search, or the fixed-T solve), `eta_guard`
    /// (re-plans while the true η̄ exceeds η̄max, with their open-loop
    /// runs), `check` (the returned plan's open-loop run and dense check).
    pub name: &'static str,
    /// SOCPs solved.
    pub solves: usize,
    /// Wall time (ms).
    pub ms: f64,
    /// Of it: assembling the SOCPs (ms) ...
    pub build_ms: f64,
    /// ... and in clarabel, set-up and solve (ms); the rest is the stage's
    /// own work (open-loop runs, checks, the T search's bookkeeping).
    pub socp_ms: f64,
}

impl PlanStage {
    pub(crate) fn of(name: &'static str, t0: Instant, sol: Option<&timeopt::ToSolution>) -> Self {
        Self {
            name,
            solves: sol.map_or(0, |s| s.solves),
            ms: t0.elapsed().as_secs_f64() * 1e3,
            build_ms: sol.map_or(0.0, |s| s.build_ms),
            socp_ms: sol.map_or(0.0, |s| s.socp_ms),
        }
    }
}

/// The limits of `s` the dense-check peaks break, one line each.
pub(crate) fn broken_limits(pk: &check::Peaks, s: &Scenario) -> Vec<String> {
    let tol = 1e-9;
    let mut v = Vec::new();
    if pk.eta > s.limits.eta_max * (1.0 + tol) {
        v.push(format!(
            "planned peak sloshing {:.3} mm > limits.eta_max {:.3} mm",
            pk.eta * 1e3,
            s.limits.eta_max * 1e3
        ));
    }
    for (a, axis) in ["x", "y"].iter().enumerate() {
        if pk.u[a] > s.limits.u_max[a] * (1.0 + tol) {
            v.push(format!(
                "planned |u_{axis}| {:.3} m/s² > limits.u_max {:.3}",
                pk.u[a], s.limits.u_max[a]
            ));
        }
        if pk.v[a] > s.limits.v_max[a] * (1.0 + tol) {
            v.push(format!(
                "planned |v_{axis}| {:.3} m/s > limits.v_max {:.3}",
                pk.v[a], s.limits.v_max[a]
            ));
        }
    }
    if pk.clearance < -tol {
        v.push(format!(
            "the plan enters an inflated obstacle by {:.1} mm",
            -pk.clearance * 1e3
        ));
    }
    v
}

/// The plan's margin inside `limits.workspace` over [t_begin, t_end] (None
/// without one), and the broken limit if it leaves it.
pub(crate) fn workspace_check(
    s: &Scenario,
    r: &impl slosh_model::Reference,
    t_begin: f64,
    t_end: f64,
) -> (Option<f64>, Option<String>) {
    let Some(w) = s.limits.workspace else {
        return (None, None);
    };
    let m = check::workspace_margin(r, t_begin, t_end, 1e-3, &w, s.model.radius);
    let broken = (m < -1e-9).then(|| {
        format!(
            "the container leaves limits.workspace by {:.1} mm",
            -m * 1e3
        )
    });
    (Some(m), broken)
}

/// Relative margin the true-η̄ guard keeps below η̄max.
const GUARD_MARGIN: f64 = 1e-5;

/// Inflation of every obstacle: container radius plus the planner margin.
pub fn inflation(s: &Scenario) -> f64 {
    s.model.radius + s.planner.margin
}

/// Plan the scenario with its planner settings.
///
/// Time-optimal without `planner.t_f`: minimum T (2.64), see [`timeopt`];
/// then, with [`timeopt::ToOptions::guard_true_eta`] (default), u_r is run
/// open loop through the nonlinear plant and, while the true η̄ exceeds
/// η̄max (the plan is exact only on the approximate model (2.38); the
/// neglected d1 is O(ε³)), η̄max is scaled down by the excess and the plan
/// redone: `t_f_nominal` is the stated problem's optimum, `t_f` the returned
/// plan's. Time-optimal with `planner.t_f`: same constraints, T fixed, peak η̄
/// minimised. Rest-to-rest: (2.58) on the straight line, or through `via`
/// (2.60), over `planner.t_f`. `feasible` is the dense (1 ms) check of every
/// limit on the returned reference. A move along a straight line without
/// obstacles uses the line's flat output (see [`line::direction`]).
pub fn plan_scenario(s: &Scenario) -> Result<Plan, PlanError> {
    plan_scenario_with(s, &timeopt::ToOptions::default())
}

/// [`plan_scenario`] with explicit time-optimal solver options.
pub fn plan_scenario_with(s: &Scenario, opts: &timeopt::ToOptions) -> Result<Plan, PlanError> {
    if !s.moves.is_empty() {
        return Err(PlanError::Invalid {
            field: "moves",
            reason: format!(
                "{} moves are planned one per phase (slosh sim, compare and plan follow them); this plans a single move",
                s.moves.len()
            ),
        });
    }
    let t0 = Instant::now();
    let params = Params::from_config(&s.model).map_err(|e| PlanError::Invalid {
        field: "model",
        reason: e.to_string(),
    })?;
    let model = FlatModel::from_params(&params).with_line(line::direction(s));
    let inflate = inflation(s);
    check_endpoints(s, inflate)?;
    let start = [s.start.x, s.start.y];
    let goal = [s.goal.x, s.goal.y];
    let mut t_f_nominal = None;
    let mut eta_guard = 1.0;
    let mut eta_planned_for = None;
    let mut stages = Vec::new();
    // The true-η̄ guard's last open-loop run is of the returned plan: the
    // check below reuses its peak instead of running it again.
    let mut true_peak: Option<f64> = None;
    let (traj, method, segments, solves) = match s.planner.method {
        PlanMethod::RestToRest => {
            let t_f = s.planner.t_f.ok_or(PlanError::Invalid {
                field: "planner.t_f",
                reason: "rest-to-rest needs a transfer time".into(),
            })?;
            positive_time(t_f)?;
            let r = s.planner.r;
            let alpha = r2r::r2r_coefficients(r)?;
            let via = s
                .via
                .map(|v| r2r::via_cubic(start, goal, [v.x, v.y]))
                .transpose()?;
            let m = if via.is_some() {
                "rest-to-rest-via"
            } else {
                "rest-to-rest"
            };
            (
                Trajectory::r2r(&model, start, goal, t_f, r, &alpha, via)?,
                m,
                1,
                0,
            )
        }
        PlanMethod::TimeOptimal => {
            let prob = timeopt::ToProblem::from_scenario(s, &model, opts.clone())?;
            match s.planner.t_f {
                None => {
                    let t_stage = Instant::now();
                    let mut sol = timeopt::min_time(&prob)?;
                    stages.push(PlanStage::of("search", t_stage, Some(&sol)));
                    let mut solves = sol.solves;
                    t_f_nominal = Some(sol.t_f);
                    let t_stage = Instant::now();
                    let mut guard = PlanStage::of("eta_guard", t_stage, None);
                    if opts.guard_true_eta {
                        // The plan meets η̄max on the approximate model (2.38); the
                        // neglected d1 (O(ε³)) can push the true η̄ just over it.
                        let lim = prob.eta_max * (1.0 - GUARD_MARGIN);
                        for _ in 0..6 {
                            let peak = sim::peak_eta(&params, &sol.trajectory, 2.0)?;
                            true_peak = Some(peak);
                            if peak <= lim {
                                break;
                            }
                            true_peak = None;
                            eta_guard *= lim / peak * (1.0 - GUARD_MARGIN);
                            let mut p2 = prob.clone();
                            p2.eta_max = prob.eta_max * eta_guard;
                            p2.options.certify = false;
                            sol = timeopt::min_time_warm(&p2, &sol.warm)?;
                            solves += sol.solves;
                            guard.solves += sol.solves;
                            guard.build_ms += sol.build_ms;
                            guard.socp_ms += sol.socp_ms;
                        }
                    }
                    eta_planned_for = Some(prob.eta_max * eta_guard);
                    guard.ms = t_stage.elapsed().as_secs_f64() * 1e3;
                    stages.push(guard);
                    (sol.trajectory, "time-optimal", prob.segments, solves)
                }
                Some(t_f) => {
                    positive_time(t_f)?;
                    let t_stage = Instant::now();
                    let sol = timeopt::min_peak_eta(&prob, t_f)?;
                    stages.push(PlanStage::of("search", t_stage, Some(&sol)));
                    (sol.trajectory, "min-peak-eta", prob.segments, sol.solves)
                }
            }
        }
    };
    // The search may end past the bound its first guess was under.
    let longest = slosh_scenario::bound::DURATION_S;
    if traj.t_f > longest {
        return Err(timeopt::too_long(traj.t_f, longest));
    }
    let solve_ms = t0.elapsed().as_secs_f64() * 1e3;
    let t_check = Instant::now();
    let max_eta_true = match true_peak {
        Some(p) => p,
        None => sim::peak_eta(&params, &traj, 2.0)?,
    };
    let pk = check::peaks(&*traj, 1e-3, &s.obstacles, inflate);
    let mut broken = broken_limits(&pk, s);
    let (workspace_margin, outside) =
        workspace_check(s, &*traj, 0.0, slosh_model::Reference::duration(&*traj));
    broken.extend(outside);
    let feasible = broken.is_empty();
    stages.push(PlanStage::of("check", t_check, None));
    Ok(Plan {
        t_f: traj.t_f,
        trajectory: traj,
        method,
        segments,
        solve_ms,
        max_eta_planned: pk.eta,
        min_clearance: (!s.obstacles.is_empty()).then_some(pk.clearance),
        feasible,
        infeasible_because: broken,
        peaks: pk,
        workspace_margin,
        socp_solves: solves,
        t_f_nominal,
        eta_guard,
        eta_planned_for,
        max_eta_true,
        stages,
    })
}

fn positive_time(t_f: f64) -> Result<(), PlanError> {
    if !(t_f.is_finite() && t_f > 0.0) {
        return Err(PlanError::Invalid {
            field: "planner.t_f",
            reason: format!("must be finite and > 0, got {t_f}"),
        });
    }
    Ok(())
}

pub(crate) fn check_endpoints(s: &Scenario, inflate: f64) -> Result<(), PlanError> {
    if let Some(w) = s.limits.workspace {
        let m = w.margin(s.goal, s.model.radius);
        if m < 0.0 {
            return Err(PlanError::GoalUnreachable(format!(
                "goal ({}, {}) puts the container {:.3} m outside limits.workspace",
                s.goal.x, s.goal.y, -m
            )));
        }
    }
    for (i, o) in s.obstacles.iter().enumerate() {
        let c = o.clearance(s.start, inflate);
        if c <= 0.0 {
            return Err(PlanError::StartInsideObstacle {
                index: i,
                clearance: c,
                inflate,
            });
        }
        let c = o.clearance(s.goal, inflate);
        if c <= 0.0 {
            return Err(PlanError::GoalUnreachable(format!(
                "goal inside obstacle {i} (clearance {c:.4} m after inflation by {inflate:.3} m)"
            )));
        }
    }
    let _ = Point::default();
    Ok(())
}
