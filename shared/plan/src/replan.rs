//! Replanning while the container moves: a new goal, and obstacles added,
//! from the reference state of the plan in force at a switch time t_s.
//!
//! The thesis plans offline only. Here the new plan is the time-optimal
//! problem (2.62)-(2.68) under the scenario's limits, with its start not at
//! rest but at the old plan's z, ż, z̈, z⁽³⁾ at t_s (so q_r, q̇_r and q̈_r are
//! continuous), and its first snap within reach of the old plan's snap just
//! before t_s (so u_r = q̈0_r, which depends on z⁽⁴⁾, changes at the switch
//! by no more than the old plan's largest change over one cycle). For
//! a segmented old plan t_s is moved to the next break of the old plan at or
//! after the requested time, where the old snap itself jumps; a smooth old
//! plan switches at the requested time. The new plan carries t0 = t_s; the
//! loop takes it from the first cycle with t ≥ t_s.

use std::str::FromStr;
use std::time::Instant;

use slosh_model::{Params, Reference};
use slosh_scenario::{Obstacle, Point, Scenario};

use crate::timeopt::{self, Initial, ToOptions, ToProblem};
use crate::trajectory::{Trajectory, KIND_SEGMENTS};
use crate::{check, inflation, FlatModel, Plan, PlanError};

/// A request to change the goal (and add obstacles) during the move.
#[derive(Debug, Clone, PartialEq)]
pub struct Retarget {
    /// New goal of the container (m).
    pub goal: [f64; 2],
    /// Obstacles added to the scenario's (m).
    pub obstacles: Vec<Obstacle>,
    /// Earliest switch time on the run's clock (s).
    pub at: f64,
}

/// Parse `X,Y` (m).
pub fn parse_point(s: &str) -> Result<[f64; 2], String> {
    let v = parse_numbers(s, 2).map_err(|e| format!("'{s}': {e} (expected X,Y)"))?;
    Ok([v[0], v[1]])
}

/// The fields of each obstacle kind, named and ordered as in the scenario
/// TOML (`[[obstacles]]`).
const RECT_FIELDS: [&str; 4] = ["x_min", "x_max", "y_min", "y_max"];
const CIRCLE_FIELDS: [&str; 3] = ["cx", "cy", "r"];
const OBSTACLE_FORMS: &str =
    "rect:x_min,x_max,y_min,y_max or circle:cx,cy,r (values in that order, or named as in the scenario: circle:cx=0.4,cy=0.1,r=0.05)";

/// Parse an obstacle (m): `rect:x_min,x_max,y_min,y_max` or `circle:cx,cy,r`,
/// the values in the scenario's field order or named by its fields.
pub fn parse_obstacle(s: &str) -> Result<Obstacle, String> {
    let (kind, values) = s
        .split_once(':')
        .ok_or_else(|| format!("'{s}': expected {OBSTACLE_FORMS}"))?;
    let o = match kind.trim() {
        "rect" => {
            let v = parse_fields(values, &RECT_FIELDS).map_err(|e| format!("'{s}': {e}"))?;
            if !(v[0] < v[1] && v[2] < v[3]) {
                return Err(format!("'{s}': needs x_min < x_max and y_min < y_max"));
            }
            Obstacle::Rect {
                x_min: v[0],
                x_max: v[1],
                y_min: v[2],
                y_max: v[3],
            }
        }
        "circle" => {
            let v = parse_fields(values, &CIRCLE_FIELDS).map_err(|e| format!("'{s}': {e}"))?;
            if v[2] <= 0.0 {
                return Err(format!("'{s}': radius r must be > 0"));
            }
            Obstacle::Circle {
                cx: v[0],
                cy: v[1],
                r: v[2],
            }
        }
        other => {
            return Err(format!(
                "'{s}': unknown obstacle kind '{other}' (rect or circle)"
            ))
        }
    };
    Ok(o)
}

/// The values of `fields`, in their order: given positionally (`1,2,3`) or
/// each named once (`r=3,cx=1,cy=2`).
fn parse_fields(s: &str, fields: &[&str]) -> Result<Vec<f64>, String> {
    if !s.contains('=') {
        return parse_numbers(s, fields.len()).map_err(|e| format!("{e} ({})", fields.join(", ")));
    }
    let mut v = vec![None; fields.len()];
    for item in s.split(',') {
        let (name, value) = item
            .split_once('=')
            .ok_or_else(|| format!("'{}': name every value or none", item.trim()))?;
        let name = name.trim();
        let i = fields
            .iter()
            .position(|f| *f == name)
            .ok_or_else(|| format!("unknown field '{name}', expected {}", fields.join(", ")))?;
        if v[i].is_some() {
            return Err(format!("field '{name}' given twice"));
        }
        v[i] = Some(parse_numbers(value, 1).map_err(|e| format!("{name}: {e}"))?[0]);
    }
    fields
        .iter()
        .zip(v)
        .map(|(f, x)| x.ok_or_else(|| format!("missing field '{f}'")))
        .collect()
}

fn parse_numbers(s: &str, n: usize) -> Result<Vec<f64>, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| {
            p.trim()
                .parse::<f64>()
                .map_err(|_| format!("'{}' is not a number", p.trim()))
        })
        .collect::<Result<_, _>>()?;
    if v.len() != n {
        return Err(format!("{} numbers, expected {n}", v.len()));
    }
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        return Err(format!("{x} is not finite"));
    }
    Ok(v)
}

/// `X,Y@T[;rect:…][;circle:…]`: the goal, the switch time (s) and obstacles
/// to add.
impl FromStr for Retarget {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let mut parts = s.split(';');
        let head = parts.next().unwrap_or_default();
        let (goal, at) = head
            .split_once('@')
            .ok_or_else(|| format!("'{s}': expected X,Y@T[;rect:…|;circle:…]"))?;
        let at: f64 = at
            .trim()
            .parse()
            .map_err(|_| format!("'{s}': time '{at}' is not a number"))?;
        if !(at.is_finite() && at >= 0.0) {
            return Err(format!("'{s}': time must be finite and >= 0"));
        }
        Ok(Self {
            goal: parse_point(goal)?,
            obstacles: parts.map(parse_obstacle).collect::<Result<_, _>>()?,
            at,
        })
    }
}

/// The `X,Y@T[;…]` form [`Retarget::from_str`] reads (f64 printed exactly).
impl std::fmt::Display for Retarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{},{}@{}", self.goal[0], self.goal[1], self.at)?;
        for o in &self.obstacles {
            match *o {
                Obstacle::Rect {
                    x_min,
                    x_max,
                    y_min,
                    y_max,
                } => write!(f, ";rect:{x_min},{x_max},{y_min},{y_max}")?,
                Obstacle::Circle { cx, cy, r } => write!(f, ";circle:{cx},{cy},{r}")?,
            }
        }
        Ok(())
    }
}

/// The scenario a replan solves: start at the reference position at the
/// switch, the new goal, the scenario's obstacles plus the added ones.
pub fn retargeted_scenario(s: &Scenario, from: [f64; 2], r: &Retarget) -> Scenario {
    let mut s2 = s.clone();
    s2.start = Point {
        x: from[0],
        y: from[1],
    };
    s2.goal = Point {
        x: r.goal[0],
        y: r.goal[1],
    };
    s2.via = None;
    s2.obstacles.extend(r.obstacles.iter().cloned());
    s2
}

/// When a replan of `current` requested for `at` takes over: the next
/// break of a segmented plan at or after `at` (its snap jumps there
/// anyway), else `at`; never before `at`.
pub fn switch_time(current: &Trajectory, at: f64) -> f64 {
    let local = at - current.t0;
    if current.kind != KIND_SEGMENTS || local <= 0.0 || local >= current.t_f {
        return at;
    }
    let n = current.n_segments as usize;
    let b = &current.breaks[..=n];
    let k = b.partition_point(|&x| x < local);
    current.t0 + b[k.min(n)]
}

/// The largest |Δu_r| (either axis) between consecutive cycles of a plan.
pub fn largest_cycle_du(tr: &Trajectory, dt: f64) -> f64 {
    let n = (tr.t_f / dt).ceil() as usize + 1;
    let mut prev = tr.at(tr.t0).u;
    let mut du: f64 = 0.0;
    for k in 1..=n {
        let u = tr.at(tr.t0 + k as f64 * dt).u;
        du = du.max((u.x - prev.x).abs()).max((u.y - prev.y).abs());
        prev = u;
    }
    du
}

/// Time between the points of the momentum path (s).
const MOMENTUM_DT: f64 = 0.02;

/// Where the old plan goes from t_s for as long as braking at u_max would
/// take (capped at its end), stopping short of any added obstacle: the first
/// guess starts along it, so the first keep-out half-planes agree with the
/// container's momentum (a straight guess from a state that curves round
/// an obstacle admits no trajectory at any T).
fn momentum_path(
    current: &Trajectory,
    t_s: f64,
    u_max: [f64; 2],
    added: &[Obstacle],
    inflate: f64,
) -> Vec<[f64; 2]> {
    let v = current.at(t_s).dq;
    let t_brake = v[2].hypot(v[3]) / u_max[0].min(u_max[1]);
    let t_end = (t_s + t_brake).min(current.duration());
    let mut path = Vec::new();
    let mut t = t_s;
    while t <= t_end {
        let q = current.at(t).q;
        let p = Point { x: q[2], y: q[3] };
        if added.iter().any(|o| o.clearance(p, inflate) <= 0.0) {
            break;
        }
        path.push([q[2], q[3]]);
        t += MOMENTUM_DT;
    }
    path
}

/// Plan the move from `current` (the plan in force at the switch) to the
/// new goal; `dt` is the loop period. The returned plan starts at its t0.
pub fn replan(
    s: &Scenario,
    current: &Trajectory,
    dt: f64,
    r: &Retarget,
) -> Result<Plan, PlanError> {
    let t_start = Instant::now();
    let mut t_s = switch_time(current, r.at);
    // clarabel now and then stops on a NumericalError from one switch
    // state; the old plan's next break is as good a start.
    let mut tries = 0;
    loop {
        match replan_from(s, current, dt, r, t_s, t_start) {
            Err(PlanError::Solver(_)) if tries < 2 && t_s < current.duration() => {
                tries += 1;
                t_s = switch_time(current, t_s + dt);
            }
            other => return other,
        }
    }
}

fn replan_from(
    s: &Scenario,
    current: &Trajectory,
    dt: f64,
    r: &Retarget,
    t_s: f64,
    t_start: Instant,
) -> Result<Plan, PlanError> {
    let params = Params::from_config(&s.model).map_err(|e| PlanError::Invalid {
        field: "model",
        reason: e.to_string(),
    })?;
    let (zx, zy) = current.flat_at(t_s);
    let from = [zx[0], zy[0]];
    let s2 = retargeted_scenario(s, from, r);
    let inflate = inflation(&s2);
    crate::check_endpoints(&s2, inflate)?;
    let moving = t_s < current.duration();
    // Its own mode: the line's flat output only on a line (new goal, obstacles)
    // that the moving start runs along. Not from a per-axis plan in motion:
    // the maps differ by O(β|p|³) in x1, which would step the reference.
    let line = crate::line::direction(&s2).filter(|&d| {
        !moving
            || (current.model().line.is_some()
                && (1..4).all(|j| crate::line::along([zx[j], zy[j]], d)))
    });
    let model = FlatModel::from_params(&params).with_line(line);
    let mut prob = ToProblem::from_scenario(&s2, &model, ToOptions::default())?;
    if moving {
        let before = current.flat_at(t_s - dt);
        // u_r = z̈ + c1 z⁽³⁾ + c2 z⁽⁴⁾: a snap within w of the old one just
        // before t_s moves u_r there by at most 90 % of the old plan's own
        // largest change over one cycle (the rest is for the drift within
        // the cycle). Fixing the snap exactly would pin the first segment's
        // u on a bang arc, and no T would meet the limits.
        let w = 0.9 * largest_cycle_du(current, dt) / model.c2();
        let range = |b: f64| [b - w, b + w];
        prob.initial = Some(Initial {
            z: [[zx[0], zx[1], zx[2], zx[3]], [zy[0], zy[1], zy[2], zy[3]]],
            snap: [range(before.0[4]), range(before.1[4])],
        });
    }
    if moving {
        prob.guess_prefix = momentum_path(current, t_s, s2.limits.u_max, &r.obstacles, inflate);
        prob.guess_prefix_dt = MOMENTUM_DT;
    }
    let t_search = std::time::Instant::now();
    let sol = timeopt::min_time(&prob)?;
    let search = crate::PlanStage::of("search", t_search, Some(&sol));
    let mut traj = sol.trajectory;
    traj.t0 = t_s;
    let solve_ms = t_start.elapsed().as_secs_f64() * 1e3;
    let pk = check::peaks_between(&*traj, t_s, traj.duration(), 1e-3, &s2.obstacles, inflate);
    let mut broken = crate::broken_limits(&pk, &s2);
    let (workspace_margin, outside) = crate::workspace_check(&s2, &*traj, t_s, traj.duration());
    broken.extend(outside);
    Ok(Plan {
        t_f: traj.t_f,
        trajectory: traj,
        method: "replan-time-optimal",
        segments: prob.segments,
        solve_ms,
        max_eta_planned: pk.eta,
        min_clearance: (!s2.obstacles.is_empty()).then_some(pk.clearance),
        feasible: broken.is_empty(),
        infeasible_because: broken,
        peaks: pk,
        workspace_margin,
        socp_solves: sol.solves,
        t_f_nominal: Some(sol.t_f),
        eta_guard: 1.0,
        eta_planned_for: Some(prob.eta_max),
        // The open-loop true-η̄ check starts from rest; a replan does not.
        max_eta_true: f64::NAN,
        stages: vec![search],
    })
}

/// What became of one replan request.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReplanOutcome {
    /// The requested goal (m).
    pub goal: [f64; 2],
    /// Obstacles added by the request.
    pub obstacles_added: usize,
    /// Earliest switch time asked for (s).
    pub requested_at: f64,
    /// Switch time t_s (s), when planned.
    pub t_s: Option<f64>,
    /// The new plan's end, t_s + t_f (s).
    pub t_end: Option<f64>,
    /// Whether the new plan was taken.
    pub accepted: bool,
    /// Why not (one line), empty when accepted.
    pub reason: String,
    /// Planning time (ms).
    pub solve_ms: f64,
    /// SOCPs solved.
    pub socp_solves: usize,
    /// Peak planned η̄ of the new plan (m).
    #[serde(deserialize_with = "slosh_model::nan_null::f64")]
    pub max_eta_planned: f64,
}

impl ReplanOutcome {
    /// A request that produced no plan, or one that was not taken.
    pub fn refused(r: &Retarget, reason: String) -> Self {
        Self {
            goal: r.goal,
            obstacles_added: r.obstacles.len(),
            requested_at: r.at,
            t_s: None,
            t_end: None,
            accepted: false,
            reason,
            solve_ms: 0.0,
            socp_solves: 0,
            max_eta_planned: f64::NAN,
        }
    }
}

/// A replan of the scenario `s` (the one in force: its obstacles are kept),
/// judged: `Ok` with the plan when it is feasible (or infeasible plans
/// are allowed), else the outcome saying why not.
pub fn replan_judged(
    s: &Scenario,
    current: &Trajectory,
    dt: f64,
    r: &Retarget,
    allow_infeasible: bool,
) -> (Option<Plan>, ReplanOutcome) {
    match replan(s, current, dt, r) {
        Err(e) => (None, ReplanOutcome::refused(r, e.to_string())),
        Ok(p) => {
            let accepted = p.feasible || allow_infeasible;
            let reason = if accepted {
                String::new()
            } else {
                format!("infeasible: {}", p.infeasible_because.join("; "))
            };
            let out = ReplanOutcome {
                goal: r.goal,
                obstacles_added: r.obstacles.len(),
                requested_at: r.at,
                t_s: Some(p.trajectory.t0),
                t_end: Some(p.trajectory.duration()),
                accepted,
                reason,
                solve_ms: p.solve_ms,
                socp_solves: p.socp_solves,
                max_eta_planned: p.max_eta_planned,
            };
            (accepted.then_some(p), out)
        }
    }
}

/// Scheduled retargets planned ahead (deterministic: each from the plan in
/// force at its switch time): the plans to switch to, in order, with the
/// scenario each leaves in force, and one outcome per request.
pub fn plan_retargets(
    s: &Scenario,
    first: &Trajectory,
    dt: f64,
    retargets: &[Retarget],
) -> (Vec<Plan>, Vec<ReplanOutcome>) {
    let mut order: Vec<&Retarget> = retargets.iter().collect();
    order.sort_by(|a, b| a.at.total_cmp(&b.at));
    let mut cur = s.clone();
    let mut plans: Vec<Plan> = Vec::new();
    let mut outcomes = Vec::new();
    for r in order {
        let current = plans.last().map_or(first, |p| &*p.trajectory);
        let (plan, out) = replan_judged(&cur, current, dt, r, s.planner.allow_infeasible);
        if let Some(p) = plan {
            cur = retargeted_scenario(&cur, [p.trajectory.start[0], p.trajectory.start[1]], r);
            plans.push(p);
        }
        outcomes.push(out);
    }
    (plans, outcomes)
}
