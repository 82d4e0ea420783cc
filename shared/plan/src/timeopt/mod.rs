//! The time-optimal planner (2.62)-(2.68) and its fixed-T variant.
//!
//! Problem, per axis, with the flat output z of (2.39):
//! * N segments of length h = T/N, snap z⁽⁴⁾ held constant on each: the chain
//!   of four integrators (2.53) discretised exactly (its matrix exponential,
//!   not the continuous A_flat of (2.63)).
//! * Rest at both ends: z = start/goal, ż = z̈ = z⁽³⁾ = 0; with
//!   [`ToOptions::rest_input`] also u = 0 at both ends, i.e. z⁽⁴⁾ = 0 on the
//!   first and last segment (a rest input needs zero snap there).
//! * η̄ ≤ η̄max through v = −z̈/ω²: |(v_x, v_y)| ≤ r(1 + βr²/12), r = η̄max/eta_gain
//!   (see [`FlatModel::v_bound`]), a second-order cone. On a line (2.44)-(2.50)
//!   the bound is r(1 + βr²/6) and the problem has one axis, the distance σ
//!   along the line: an LP of half the size, |σ̈| ≤ ω² V two rows instead of
//!   a cone, the per-axis limits folded into σ's (2.6× faster on table41).
//! * |q̇0,i| ≤ v_max,i and |u_i| ≤ u_max,i per axis.
//! * All of these hold for every t, not only at nodes: within a segment u
//!   is a quadratic in time, q̇0 a cubic and v a planar quadratic curve. The
//!   constraints are imposed at the nodes (both one-sided values of u) and
//!   at the interior extrema of the previous solution, and the set of
//!   interior points grows until no interior extremum violates (an exchange
//!   method for the semi-infinite problem). An extremum in a segment's outer
//!   quarter brings three more points between it and that end (there the
//!   next extremum moves halfway to the node each round). An interior excess
//!   below 0.9 of the margin is tolerated: with ρ ≤ 1 − margin (and hard
//!   limits scaled by 1 − margin at fixed T) every limit still holds
//!   strictly for every t.
//! * Obstacles grown by container radius + margin: each chord between two
//!   nodes must lie in the separating half-plane of the previous iterate's
//!   chord (sequential convexification), shifted by |u|max h²/8 so that the
//!   curve between the nodes, which departs from its chord by at most that
//!   much, clears the obstacle too. Each half-plane excludes the whole
//!   obstacle, so every iterate is collision-free, and the previous iterate
//!   stays feasible after re-linearising, so T never increases.
//!
//! At fixed T everything is an SOCP (clarabel). Minimum time: for fixed T,
//! ρ(T) = the smallest common scale of all limits that admits a trajectory
//! (an SOCP with an epigraph variable); the optimum is the smallest T with
//! ρ(T) ≤ 1, found by a safeguarded secant on log ρ vs log T (ρ ~ T⁻²),
//! bracketed, to ρ ∈ [1 − 1e-5, 1 − 1e-6], i.e. T within ~1e-5 T of the optimum.
//! Fixed T: minimise the peak of |v| (the planned η̄) with the other limits hard.
//!
//! The modules follow the method: [`assembly`] builds and solves one SOCP
//! at fixed T, [`exchange`] finds the interior points where the limits are
//! broken between nodes, [`convexify`] makes the first path and the
//! keep-out half-planes, [`search`] runs the T search over them, and
//! [`roots`] has the polynomial roots the between-node checks need. This
//! file holds the problem, its answer and the solver's variable layout,
//! which all of them share.

// Axis and derivative index loops read like the algebra they implement.
#![allow(clippy::needless_range_loop)]

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use slosh_scenario::Scenario;

use crate::flat::{FlatDerivs, FlatModel};
use crate::geometry::{self, HalfPlane, Inflated, P2};
use crate::trajectory::{Trajectory, MAX_SEGMENTS};
use crate::PlanError;

mod assembly;
mod convexify;
mod exchange;
mod roots;
mod search;

use exchange::Points;
pub(crate) use search::too_long;

/// Solver options.
#[derive(Debug, Clone, PartialEq)]
pub struct ToOptions {
    /// Require u = 0 at both ends (zero snap on the first and last segment), so
    /// that every derivative of z up to the 4th is zero at both ends.
    pub rest_input: bool,
    /// Enforce the limits between nodes, not only at them.
    pub between_nodes: bool,
    /// Largest ρ accepted at the returned T is 1 − `rho_margin`.
    pub rho_margin: f64,
    /// Sequential-convexification iterations at most.
    pub max_scp_iters: usize,
    /// Exchange (interior-point) rounds at most per convexification.
    pub max_exchange_rounds: usize,
    /// Minimum time only: after solving the stated problem (on the
    /// approximate model), run u_r open loop through the nonlinear plant
    /// and, while the true η̄ exceeds η̄max, re-plan with η̄max scaled down by
    /// the excess (see [`crate::plan_scenario`]).
    pub guard_true_eta: bool,
    /// clarabel's iterative refinement (off: the same T* to < 1e-6 s in
    /// well under the time; on: the earlier setting, for the benchmark).
    pub refine: bool,
    /// Minimum time: certify the optimum by one more solve just below T*
    /// when the search has no infeasible T within 1e-4 s (off: the true-η̄
    /// guard's re-plans, whose T is a safety margin, not an optimum).
    pub certify: bool,
}

impl Default for ToOptions {
    fn default() -> Self {
        Self {
            rest_input: true,
            between_nodes: true,
            rho_margin: 1e-6,
            max_scp_iters: 40,
            max_exchange_rounds: 12,
            guard_true_eta: true,
            refine: false,
            certify: true,
        }
    }
}

/// A time-optimal planning problem.
#[derive(Debug, Clone)]
pub struct ToProblem {
    /// Model constants.
    pub model: FlatModel,
    /// Start (m).
    pub start: P2,
    /// Goal (m).
    pub goal: P2,
    /// N.
    pub segments: usize,
    /// Acceleration bound per axis (m/s²).
    pub u_max: [f64; 2],
    /// Velocity bound per axis (m/s).
    pub v_max: [f64; 2],
    /// η̄ max (m).
    pub eta_max: f64,
    /// Obstacles, grown.
    pub obstacles: Vec<Inflated>,
    /// Where the container's centre may go: [x_min, x_max, y_min, y_max],
    /// the workspace shrunk by the container radius.
    pub workspace: Option<[f64; 4]>,
    /// Initial guess through this point, if any.
    pub via: Option<P2>,
    /// A replan's start: moving, not at rest (`None`: rest at `start`).
    pub initial: Option<Initial>,
    /// First guess: follow this polyline from `start` before heading for
    /// the goal (a replan: where the old plan's momentum carries it), its
    /// points `guess_prefix_dt` apart in time: the first guess's nodes on it
    /// are placed by time, not by arc length, so the first keep-out
    /// half-planes belong to where the container will be at each node.
    pub guess_prefix: Vec<P2>,
    /// Time between the points of `guess_prefix` (s).
    pub guess_prefix_dt: f64,
    /// Options.
    pub options: ToOptions,
}

/// The start of a replan: the flat output where the old plan is at the
/// switch, and the range the first segment's snap may take (near the old
/// plan's, so u does not jump at the switch by more than the old plan's
/// largest change over one cycle; see `replan`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Initial {
    /// z, ż, z̈, z⁽³⁾ per axis.
    pub z: [[f64; 4]; 2],
    /// [lo, hi] of z⁽⁴⁾ on the first segment, per axis.
    pub snap: [[f64; 2]; 2],
}

/// The solution.
#[derive(Debug, Clone)]
pub struct ToSolution {
    /// The trajectory.
    pub trajectory: Box<Trajectory>,
    /// T (s).
    pub t_f: f64,
    /// Epigraph value at T: the common limit scale (min time) or the peak
    /// |v| / v_bound (fixed T).
    pub rho: f64,
    /// Largest T seen with ρ > 1 − margin (min time), a lower bracket:
    /// within 1e-4 s of `t_f` with [`ToOptions::certify`].
    pub t_lower: f64,
    /// SOCPs solved.
    pub solves: usize,
    /// Wall time assembling them, summed (ms).
    pub build_ms: f64,
    /// Wall time in clarabel (set-up and solve), summed (ms).
    pub socp_ms: f64,
    /// Convexification iterations.
    pub scp_iters: usize,
    /// Interior constraint points added by the exchange.
    pub interior_points: usize,
    /// For [`min_time_warm`].
    pub warm: WarmStart,
}

impl ToProblem {
    /// The problem a scenario states.
    pub fn from_scenario(
        s: &Scenario,
        model: &FlatModel,
        options: ToOptions,
    ) -> Result<Self, PlanError> {
        let n = s.planner.segments;
        if !(10..=MAX_SEGMENTS).contains(&n) {
            return Err(PlanError::Invalid {
                field: "planner.segments",
                reason: format!("must be in 10..={MAX_SEGMENTS}, got {n}"),
            });
        }
        for a in 0..2 {
            for (field, v) in [
                ("limits.u_max", s.limits.u_max[a]),
                ("limits.v_max", s.limits.v_max[a]),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(PlanError::LimitsContradictory(format!(
                        "{field}[{a}] must be finite and > 0, got {v}"
                    )));
                }
            }
        }
        let em = s.limits.eta_max;
        if !(em.is_finite() && em > 0.0) {
            return Err(PlanError::LimitsContradictory(format!(
                "limits.eta_max must be finite and > 0, got {em}"
            )));
        }
        let inflate = crate::inflation(s);
        Ok(Self {
            model: *model,
            start: [s.start.x, s.start.y],
            goal: [s.goal.x, s.goal.y],
            segments: n,
            u_max: s.limits.u_max,
            v_max: s.limits.v_max,
            // The closed loop's room (planner.eta_margin).
            eta_max: em * (1.0 - s.planner.eta_margin),
            obstacles: s
                .obstacles
                .iter()
                .map(|o| Inflated::new(o, inflate))
                .collect(),
            via: s.via.map(|p| [p.x, p.y]),
            workspace: s.limits.workspace.map(|w| {
                let r = s.model.radius;
                [w.x_min + r, w.x_max - r, w.y_min + r, w.y_max - r]
            }),
            initial: None,
            guess_prefix: Vec::new(),
            guess_prefix_dt: 0.0,
            options,
        })
    }
}

/// Minimum transfer time.
pub fn min_time(p: &ToProblem) -> Result<ToSolution, PlanError> {
    Solver::new(p, Mode::MinTime)?.run(None, None)
}

/// Minimum transfer time, starting from a previous solution of a nearby
/// problem (same N and obstacles, e.g. a slightly different η̄ max).
pub fn min_time_warm(p: &ToProblem, warm: &WarmStart) -> Result<ToSolution, PlanError> {
    Solver::new(p, Mode::MinTime)?.run(None, Some(warm))
}

/// Fixed transfer time `t_f`: minimise the peak planned η̄.
pub fn min_peak_eta(p: &ToProblem, t_f: f64) -> Result<ToSolution, PlanError> {
    Solver::new(p, Mode::MinPeakEta)?.run(Some(t_f), None)
}

/// What a solve leaves for the next one: interior constraint points, the
/// node positions (for the keep-out half-planes), T and d log ρ / d log T.
#[derive(Debug, Clone)]
pub struct WarmStart {
    pts: Points,
    positions: Vec<P2>,
    t: f64,
    slope: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    MinTime,
    MinPeakEta,
}

/// Node states and snaps of a solution, physical units.
#[derive(Debug, Clone)]
struct NodeSol {
    /// xi[k][a] = [z, ż, z̈, z⁽³⁾], k = 0..=N.
    xi: Vec<[[f64; 4]; 2]>,
    /// s[k][a], k = 0..N.
    s: Vec<[f64; 2]>,
    /// Epigraph variable.
    t: f64,
    h: f64,
}

impl NodeSol {
    fn positions(&self, m: &FlatModel) -> Vec<P2> {
        self.xi
            .iter()
            .map(|x| {
                let q = |a: usize| x[a][0] + m.c1() * x[a][1] + m.c2() * x[a][2];
                [q(0), q(1)]
            })
            .collect()
    }
}

struct Solver<'a> {
    p: &'a ToProblem,
    mode: Mode,
    n: usize,
    /// Decision axes: x and y, or on a line (2.44)-(2.50) one, the distance
    /// σ from `start` along the line's unit direction (z = start + σ d):
    /// half the variables and no cones (|v| is |σ̈|/ω²), the same optimum.
    na: usize,
    /// u and q̇0 bounds per decision axis (on a line the tighter of
    /// u_max,i / |d_i|).
    u_lim: [f64; 2],
    v_lim: [f64; 2],
    vb: f64,
    /// Variable scales S_j for z⁽ʲ⁾, j = 0..4.
    sc: [f64; 5],
    solves: usize,
    /// Wall time assembling the SOCPs, and in clarabel (set-up and solve),
    /// summed (ms).
    build_ms: f64,
    socp_ms: f64,
}

/// A linear expression Σ c_i x_i.
type Lin = Vec<(usize, f64)>;

impl<'a> Solver<'a> {
    fn new(p: &'a ToProblem, mode: Mode) -> Result<Self, PlanError> {
        let m = &p.model;
        if m.omega1.is_nan() || m.omega1 <= 0.0 {
            return Err(PlanError::Invalid {
                field: "model",
                reason: "omega1 must be > 0".into(),
            });
        }
        let d = (p.goal[0] - p.start[0]).hypot(p.goal[1] - p.start[1]);
        // A moving start still has to stop at the goal, even where it is.
        if d.is_nan() || (d <= 1e-9 && p.initial.is_none()) {
            return Err(PlanError::Invalid {
                field: "goal",
                reason: "equals start: nothing to plan".into(),
            });
        }
        let vb = m.v_bound(p.eta_max);
        let w2 = m.omega1 * m.omega1;
        let a = (w2 * vb).min(p.u_max[0].max(p.u_max[1]));
        let l = d.max(0.1);
        let (na, u_lim, v_lim) = match m.line {
            None => (2, p.u_max, p.v_max),
            Some(dir) => {
                let lim = |b: [f64; 2]| {
                    (0..2)
                        .filter(|&i| dir[i].abs() > 1e-15)
                        .map(|i| b[i] / dir[i].abs())
                        .fold(f64::INFINITY, f64::min)
                };
                (1, [lim(p.u_max); 2], [lim(p.v_max); 2])
            }
        };
        Ok(Self {
            p,
            mode,
            n: p.segments,
            na,
            u_lim,
            v_lim,
            vb,
            sc: [l, (l * a).sqrt(), a, a * m.omega1, a * w2],
            solves: 0,
            build_ms: 0.0,
            socp_ms: 0.0,
        })
    }

    // Variables: per segment k the node state [z, ż, z̈, z⁽³⁾] per decision
    // axis, then its snap per axis; node N's state; the epigraph t last.
    fn nvar(&self) -> usize {
        5 * self.na * self.n + 4 * self.na + 1
    }
    fn xi(&self, k: usize, a: usize, j: usize) -> usize {
        5 * self.na * k + 4 * a + j
    }
    fn sv(&self, k: usize, a: usize) -> usize {
        5 * self.na * k + 4 * self.na + a
    }
    fn tv(&self) -> usize {
        5 * self.na * self.n + 4 * self.na
    }

    /// Start and goal states [z, ż, z̈, z⁽³⁾] per decision axis.
    fn ends(&self) -> [[[f64; 4]; 2]; 2] {
        let p = self.p;
        let z0 = |a: usize| match &p.initial {
            Some(i) => i.z[a],
            None => [p.start[a], 0.0, 0.0, 0.0],
        };
        match p.model.line {
            None => [
                [z0(0), z0(1)],
                [[p.goal[0], 0.0, 0.0, 0.0], [p.goal[1], 0.0, 0.0, 0.0]],
            ],
            Some(d) => {
                let (zx, zy) = (z0(0), z0(1));
                let mut s = [0.0; 4];
                for j in 0..4 {
                    let o = if j == 0 { p.start } else { [0.0; 2] };
                    s[j] = (zx[j] - o[0]) * d[0] + (zy[j] - o[1]) * d[1];
                }
                let len = (p.goal[0] - p.start[0]) * d[0] + (p.goal[1] - p.start[1]) * d[1];
                [[s, [0.0; 4]], [[len, 0.0, 0.0, 0.0], [0.0; 4]]]
            }
        }
    }

    /// A replan's first-snap range per decision axis (on a line: where
    /// σ⁽⁴⁾ d lies in every axis' range).
    fn first_snap(&self, i: &Initial) -> [[f64; 2]; 2] {
        match self.p.model.line {
            None => i.snap,
            Some(d) => {
                let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
                for a in 0..2 {
                    if d[a].abs() > 1e-15 {
                        let [l, h] = i.snap[a].map(|v| v / d[a]);
                        lo = lo.max(l.min(h));
                        hi = hi.min(l.max(h));
                    }
                }
                // Disjoint only by rounding (the old plan is on the line too).
                if lo > hi {
                    let mid = 0.5 * (lo + hi);
                    (lo, hi) = (mid, mid);
                }
                [[lo, hi], [0.0; 2]]
            }
        }
    }

    /// The container position q0 of physical axis i at node k: a linear
    /// expression plus a constant.
    fn position(&self, k: usize, i: usize) -> (Lin, f64) {
        match self.p.model.line {
            None => (self.combo(k, i, 0.0, 0), 0.0),
            Some(d) => {
                let e = self.combo(k, 0, 0.0, 0);
                (
                    e.into_iter().map(|(j, c)| (j, c * d[i])).collect(),
                    self.p.start[i],
                )
            }
        }
    }

    /// z⁽ᵐ⁾ of axis a at time τ into segment k (k = N only with τ = 0).
    fn zexpr(&self, k: usize, a: usize, tau: f64, m: usize) -> Lin {
        let mut e = Lin::with_capacity(5);
        let mut fact = 1.0;
        let mut pw = 1.0;
        for j in m..=4 {
            if j > m {
                fact *= (j - m) as f64;
                pw *= tau;
            }
            let c = self.sc[j] * pw / fact;
            if j < 4 {
                e.push((self.xi(k, a, j), c));
            } else if k < self.n {
                e.push((self.sv(k, a), c));
            }
        }
        e
    }

    fn combo(&self, k: usize, a: usize, tau: f64, m0: usize) -> Lin {
        // z⁽ᵐ⁰⁾ + c1 z⁽ᵐ⁰⁺¹⁾ + c2 z⁽ᵐ⁰⁺²⁾: q0 (m0 = 0), q̇0 (1), u (2).
        let (c1, c2) = (self.p.model.c1(), self.p.model.c2());
        let mut e = self.zexpr(k, a, tau, m0);
        for (f, m) in [(c1, m0 + 1), (c2, m0 + 2)] {
            for (j, c) in self.zexpr(k, a, tau, m) {
                e.push((j, c * f));
            }
        }
        e
    }
}
