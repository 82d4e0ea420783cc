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
//! One file (~1000 lines, a fifth of them its certification helpers): the
//! problem assembly, the exchange loop, the T search and the between-node
//! checks share one segment state; the planned rewrite for speed (structure
//! reuse across the T search) is where it splits.

// Axis and derivative index loops read like the algebra they implement.
#![allow(clippy::needless_range_loop)]

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use slosh_scenario::Scenario;

use crate::flat::{FlatDerivs, FlatModel};
use crate::geometry::{self, HalfPlane, Inflated, P2};
use crate::trajectory::{Trajectory, MAX_SEGMENTS};
use crate::PlanError;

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

/// Longest segment, in sloshing periods, the hint asks for. Failures were
/// seen from about 1.1 (R = 0.1 m) or 1.3 (R = 0.05 m) periods a segment on;
/// half a period plans both.
const HINT_PERIODS_PER_SEGMENT: f64 = 0.5;

/// A failed search whose segments are long against the sloshing period
/// (from at least `t_least` s over `n`) is a planner.segments problem: the
/// nodes cannot follow the liquid, and the T search runs away (a 300 m move
/// at 200 segments: clarabel fails at T = 427 s).
fn too_few_segments(e: PlanError, t_least: f64, n: usize, period: f64) -> PlanError {
    let per_segment = t_least / n as f64;
    let solver_failed = matches!(e, PlanError::Solver(_) | PlanError::LimitsContradictory(_));
    if !solver_failed || per_segment <= HINT_PERIODS_PER_SEGMENT * period {
        return e;
    }
    let wanted = (t_least / (HINT_PERIODS_PER_SEGMENT * period) / 50.0).ceil() * 50.0;
    PlanError::Invalid {
        field: "planner.segments",
        reason: format!(
            "{n} are too few for this move of about {t_least:.0} s: {per_segment:.2} s a segment against a sloshing period of {period:.2} s; raise it to about {wanted:.0} (the search failed: {e})"
        ),
    }
}

/// The move takes at least `t` s, more than a run's `longest`.
pub(crate) fn too_long(t: f64, longest: f64) -> PlanError {
    PlanError::Invalid {
        field: "limits",
        reason: format!(
            "this move takes at least {t:.0} s at limits.u_max and limits.v_max, more than the {longest:.0} s a run can carry"
        ),
    }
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

/// Where interior constraints are imposed: (segment, τ/h).
#[derive(Debug, Clone, Default)]
struct Points {
    u: Vec<(usize, f64)>,
    vel: Vec<(usize, f64)>,
    eta: Vec<(usize, f64)>,
}

impl Points {
    fn len(&self) -> usize {
        self.u.len() + self.vel.len() + self.eta.len()
    }

    /// Take these points in too.
    fn add(&mut self, v: Points) {
        self.u.extend(v.u);
        self.vel.extend(v.vel);
        self.eta.extend(v.eta);
    }

    /// These points minus those already in `have` (same segment, τ/h within 1e-9).
    fn without(self, have: &Points) -> Points {
        let f = |new: Vec<(usize, f64)>, old: &[(usize, f64)]| -> Vec<(usize, f64)> {
            new.into_iter()
                .filter(|&(k, x)| !old.iter().any(|&(k2, x2)| k2 == k && (x2 - x).abs() < 1e-9))
                .collect()
        };
        Points {
            u: f(self.u, &have.u),
            vel: f(self.vel, &have.vel),
            eta: f(self.eta, &have.eta),
        }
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

#[derive(Default)]
struct Block {
    rows: usize,
    i: Vec<usize>,
    j: Vec<usize>,
    v: Vec<f64>,
    b: Vec<f64>,
}

impl Block {
    /// Row: Σ c x (scaled by `w`) with right-hand side b·w.
    fn row(&mut self, e: &Lin, b: f64, w: f64) {
        for &(j, c) in e {
            if c != 0.0 {
                self.i.push(self.rows);
                self.j.push(j);
                self.v.push(c * w);
            }
        }
        self.b.push(b * w);
        self.rows += 1;
    }
}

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

    fn build_and_solve(
        &mut self,
        t_f: f64,
        pts: &Points,
        planes: &[Vec<HalfPlane>],
    ) -> Result<NodeSol, PlanError> {
        let t_build = std::time::Instant::now();
        let n = self.n;
        let h = t_f / n as f64;
        let nv = self.nvar();
        let tv = self.tv();
        let m = self.p.model;
        let mut eq = Block::default();
        // Exact ZOH of the 4-integrator chain: z⁽ʲ⁾(k+1) = Σ_{i≥j} h^{i−j}/(i−j)! z⁽ⁱ⁾(k).
        for k in 0..n {
            for a in 0..self.na {
                for j in 0..4 {
                    let mut e = self.zexpr(k, a, h, j);
                    for x in e.iter_mut() {
                        x.1 = -x.1;
                    }
                    e.push((self.xi(k + 1, a, j), self.sc[j]));
                    eq.row(&e, 0.0, 1.0 / self.sc[j]);
                }
            }
        }
        let mut ineq = Block::default();
        let [z_start, z_goal] = self.ends();
        let snap0 = self.p.initial.as_ref().map(|i| self.first_snap(i));
        for a in 0..self.na {
            for (k, z) in [(0, z_start[a]), (n, z_goal[a])] {
                for (j, &zj) in z.iter().enumerate() {
                    eq.row(&vec![(self.xi(k, a, j), self.sc[j])], zj, 1.0 / self.sc[j]);
                }
            }
            match &snap0 {
                Some(snap) => {
                    let [lo, hi] = snap[a];
                    let e = vec![(self.sv(0, a), self.sc[4])];
                    if hi - lo <= 1e-12 * self.sc[4] {
                        eq.row(&e, 0.5 * (lo + hi), 1.0 / self.sc[4]);
                    } else {
                        ineq.row(&e, hi, 1.0 / self.sc[4]);
                        ineq.row(&vec![(self.sv(0, a), -self.sc[4])], -lo, 1.0 / self.sc[4]);
                    }
                }
                None if self.p.options.rest_input => {
                    eq.row(&vec![(self.sv(0, a), 1.0)], 0.0, 1.0);
                }
                None => {}
            }
            if self.p.options.rest_input {
                eq.row(&vec![(self.sv(n - 1, a), 1.0)], 0.0, 1.0);
            }
        }
        let min_time = self.mode == Mode::MinTime;
        // Hard limits (fixed T) keep the same relative margin the T search keeps on ρ.
        let hard = 1.0 - self.p.options.rho_margin;
        let bound = |blk: &mut Block, e: Lin, lim: f64| {
            // |e| ≤ lim (· t in min-time mode).
            for sgn in [1.0, -1.0] {
                let mut r: Lin = e.iter().map(|&(j, c)| (j, sgn * c)).collect();
                let rhs = if min_time {
                    r.push((tv, -lim));
                    0.0
                } else {
                    lim * hard
                };
                blk.row(&r, rhs, 1.0 / lim);
            }
        };
        let (u_lim, v_lim) = (self.u_lim, self.v_lim);
        for k in 0..n {
            for a in 0..self.na {
                for tau in [0.0, h] {
                    bound(&mut ineq, self.combo(k, a, tau, 2), u_lim[a]);
                }
                if k > 0 {
                    bound(&mut ineq, self.combo(k, a, 0.0, 1), v_lim[a]);
                }
            }
        }
        for &(k, f) in &pts.u {
            for a in 0..self.na {
                bound(&mut ineq, self.combo(k, a, f * h, 2), u_lim[a]);
            }
        }
        for &(k, f) in &pts.vel {
            for a in 0..self.na {
                bound(&mut ineq, self.combo(k, a, f * h, 1), v_lim[a]);
            }
        }
        // Keep-out: both ends of chord k in its half-plane, tightened for the bulge.
        let umax = self.p.u_max[0].hypot(self.p.u_max[1]);
        let bulge = umax * h * h / 8.0;
        for (k, hs) in planes.iter().enumerate() {
            for hp in hs {
                for node in [k, k + 1] {
                    let mut e = Lin::new();
                    let mut off = 0.0;
                    for i in 0..2 {
                        let (q, q0) = self.position(node, i);
                        e.extend(q.into_iter().map(|(j, c)| (j, -hp.n[i] * c)));
                        off += hp.n[i] * q0;
                    }
                    ineq.row(&e, off - (hp.d + bulge), 1.0 / self.sc[0]);
                }
            }
        }
        // Workspace: every node inside, by the bulge (a box is convex, so
        // each chord is, and the curve departs from it by at most that).
        if let Some([x0, x1, y0, y1]) = self.p.workspace {
            let lim = [[x0, x1], [y0, y1]];
            for k in 1..n {
                for (i, [lo, hi]) in lim.into_iter().enumerate() {
                    let (e, q0) = self.position(k, i);
                    if e.iter().all(|&(_, c)| c == 0.0) {
                        continue; // a line along the other axis
                    }
                    let neg: Lin = e.iter().map(|&(j, c)| (j, -c)).collect();
                    ineq.row(&e, hi - q0 - bulge, 1.0 / self.sc[0]);
                    ineq.row(&neg, -(lo - q0 + bulge), 1.0 / self.sc[0]);
                }
            }
        }
        // η̄: (V ω² t, z̈_x, z̈_y) ∈ SOC, scaled by 1/S2; on a line the two
        // rows |σ̈| ≤ V ω² t.
        let mut soc = Block::default();
        let w2 = m.omega1 * m.omega1;
        let ws = 1.0 / self.sc[2];
        let mut n_soc = 0;
        let line = self.na == 1;
        let mut eta_at = |soc: &mut Block, ineq: &mut Block, k: usize, tau: f64| {
            if line {
                for sgn in [1.0, -1.0] {
                    let mut e: Lin = self
                        .zexpr(k, 0, tau, 2)
                        .into_iter()
                        .map(|(j, c)| (j, sgn * c))
                        .collect();
                    e.push((tv, -self.vb * w2));
                    ineq.row(&e, 0.0, ws);
                }
                return;
            }
            soc.row(&vec![(tv, -self.vb * w2)], 0.0, ws);
            for a in 0..2 {
                let e: Lin = self
                    .zexpr(k, a, tau, 2)
                    .into_iter()
                    .map(|(j, c)| (j, -c))
                    .collect();
                soc.row(&e, 0.0, ws);
            }
            n_soc += 1;
        };
        for k in 1..n {
            eta_at(&mut soc, &mut ineq, k, 0.0);
        }
        for &(k, f) in &pts.eta {
            eta_at(&mut soc, &mut ineq, k, f * h);
        }
        // Assemble [eq; ineq; soc].
        let (ne, ni) = (eq.rows, ineq.rows);
        let mut ai = eq.i;
        let mut aj = eq.j;
        let mut av = eq.v;
        let mut b = eq.b;
        ai.extend(ineq.i.iter().map(|r| r + ne));
        aj.extend(ineq.j);
        av.extend(ineq.v);
        b.extend(ineq.b);
        ai.extend(soc.i.iter().map(|r| r + ne + ni));
        aj.extend(soc.j);
        av.extend(soc.v);
        b.extend(soc.b);
        let mrows = b.len();
        let amat = CscMatrix::new_from_triplets(mrows, nv, ai, aj, av);
        let pmat = CscMatrix::<f64>::zeros((nv, nv));
        let mut q = vec![0.0; nv];
        q[tv] = 1.0;
        let mut cones = vec![
            SupportedConeT::ZeroConeT(ne),
            SupportedConeT::NonnegativeConeT(ni),
        ];
        cones.extend(std::iter::repeat_n(
            SupportedConeT::SecondOrderConeT(3),
            n_soc,
        ));
        // Iterative refinement off by default: half of clarabel's time here
        // went to the refinement's extra solves and products, and T* moves
        // by < 1e-6 s without it (table41: 6.0140234 s either way).
        let settings = DefaultSettings {
            verbose: false,
            max_iter: 200,
            iterative_refinement_enable: self.p.options.refine,
            ..DefaultSettings::default()
        };
        let built = t_build.elapsed().as_secs_f64() * 1e3;
        let t_solve = std::time::Instant::now();
        let mut solver = DefaultSolver::new(&pmat, &q, &amat, &b, &cones, settings)
            .map_err(|e| PlanError::Solver(format!("clarabel setup: {e:?}")))?;
        solver.solve();
        self.solves += 1;
        self.build_ms += built;
        self.socp_ms += t_solve.elapsed().as_secs_f64() * 1e3;
        {
            tracing::debug!(
                "socp T = {t_f:.7}: {:?} t = {:.9} in {} iterations, {:.1} ms ({} rows, {} vars)",
                solver.solution.status,
                solver.solution.x[tv],
                solver.solution.iterations,
                solver.solution.solve_time * 1e3,
                mrows,
                nv
            );
        }
        let st = solver.solution.status;
        match st {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                return Err(PlanError::LimitsContradictory(format!(
                    "no trajectory meets the acceleration/velocity limits{} in T = {t_f:.4} s",
                    if planes.is_empty() {
                        ""
                    } else {
                        " and keep-out constraints"
                    }
                )))
            }
            other => {
                return Err(PlanError::Solver(format!(
                    "clarabel status {other:?} at T = {t_f:.4} s"
                )))
            }
        }
        Ok(self.node_sol(&solver.solution.x, h))
    }

    /// A solution vector in physical x and y.
    fn node_sol(&self, x: &[f64], h: f64) -> NodeSol {
        let n = self.n;
        // Decision axis a's z⁽ʲ⁾ into physical axis i.
        let phys = |v: [f64; 2], i: usize, j: usize| match self.p.model.line {
            None => v[i],
            Some(d) => (if j == 0 { self.p.start[i] } else { 0.0 }) + d[i] * v[0],
        };
        let get = |idx: &dyn Fn(usize) -> usize, j: usize| {
            let mut v = [0.0; 2];
            for (a, va) in v.iter_mut().enumerate().take(self.na) {
                *va = x[idx(a)] * self.sc[j];
            }
            v
        };
        let xi = (0..=n)
            .map(|k| {
                let mut v = [[0.0; 4]; 2];
                for j in 0..4 {
                    let z = get(&|a| self.xi(k, a, j), j);
                    for (i, vi) in v.iter_mut().enumerate() {
                        vi[j] = phys(z, i, j);
                    }
                }
                v
            })
            .collect();
        let s = (0..n)
            .map(|k| {
                let z = get(&|a| self.sv(k, a), 4);
                [phys(z, 0, 4), phys(z, 1, 4)]
            })
            .collect();
        NodeSol {
            xi,
            s,
            t: x[self.tv()],
            h,
        }
    }

    /// Interior extrema of the previous solution that violate a limit.
    fn violations(&self, sol: &NodeSol, tol: f64) -> Points {
        let m = &self.p.model;
        let (c1, c2) = (m.c1(), m.c2());
        let h = sol.h;
        let hard = 1.0 - self.p.options.rho_margin;
        let scale = |lim: f64, is_eta: bool| {
            if self.mode == Mode::MinTime || is_eta {
                lim * sol.t
            } else {
                lim * hard
            }
        };
        let mut out = Points::default();
        for k in 0..self.n {
            let s = sol.s[k];
            let x = sol.xi[k];
            let mut u_hit = false;
            let mut v_hit = false;
            for a in 0..2 {
                let [_, z1, z2, z3] = x[a];
                let sa = s[a];
                // u(τ) = u0 + u1 τ + u2 τ²: stationary where u1 + 2 u2 τ = 0.
                let u0 = z2 + c1 * z3 + c2 * sa;
                let u1 = z3 + c1 * sa;
                let u2 = 0.5 * sa;
                let ub = scale(self.p.u_max[a], false);
                if u2 != 0.0 {
                    let tau = -u1 / (2.0 * u2);
                    if tau > 0.0 && tau < h {
                        let val = u0 + u1 * tau + u2 * tau * tau;
                        if val.abs() > ub * (1.0 + tol) && !u_hit {
                            refined_point(&mut out.u, k, tau / h);
                            u_hit = true;
                        }
                    }
                }
                // q̇0(τ): stationary where u(τ) = 0.
                let vb = scale(self.p.v_max[a], false);
                for tau in quad_roots(u2, u1, u0, 0.0, h) {
                    let val = z1
                        + c1 * z2
                        + c2 * z3
                        + (z2 + c1 * z3 + c2 * sa) * tau
                        + (z3 + c1 * sa) * tau * tau / 2.0
                        + sa * tau * tau * tau / 6.0;
                    if val.abs() > vb * (1.0 + tol) && !v_hit {
                        refined_point(&mut out.vel, k, tau / h);
                        v_hit = true;
                    }
                }
            }
            // |w(τ)|², w = z̈(τ) = A + Bτ + Cτ²/2: stationary where w·w' = 0.
            let (ax, bx, cx) = (x[0][2], x[0][3], s[0]);
            let (ay, by, cy) = (x[1][2], x[1][3], s[1]);
            let d0 = ax * bx + ay * by;
            let d1 = ax * cx + ay * cy + bx * bx + by * by;
            let d2 = 1.5 * (bx * cx + by * cy);
            let d3 = 0.5 * (cx * cx + cy * cy);
            let wb = scale(self.vb, true) * m.omega1 * m.omega1;
            let mut worst: Option<(f64, f64)> = None;
            for tau in cubic_roots([d0, d1, d2, d3], 0.0, h) {
                let wx = ax + bx * tau + 0.5 * cx * tau * tau;
                let wy = ay + by * tau + 0.5 * cy * tau * tau;
                let val = wx.hypot(wy);
                if val > wb * (1.0 + tol) && worst.is_none_or(|w| val > w.1) {
                    worst = Some((tau, val));
                }
            }
            if let Some((tau, _)) = worst {
                refined_point(&mut out.eta, k, tau / h);
            }
        }
        out
    }

    fn planes_for(&self, pos: &[P2]) -> Vec<Vec<HalfPlane>> {
        if self.p.obstacles.is_empty() {
            return Vec::new();
        }
        pos.windows(2)
            .map(|w| {
                self.p
                    .obstacles
                    .iter()
                    .map(|o| o.separating(w[0], w[1]))
                    .collect()
            })
            .collect()
    }

    fn initial_path(&self) -> Result<Vec<P2>, PlanError> {
        let p = self.p;
        let obs = &p.obstacles;
        if let Some(&from) = p.guess_prefix.last() {
            let extra = 0.05f64.max(0.02 * obs.iter().map(|o| o.rho).fold(0.0, f64::max));
            let tail = if obs.is_empty() {
                vec![from, p.goal]
            } else {
                geometry::visibility_path(from, p.goal, obs, extra, p.workspace).ok_or_else(
                    || {
                        PlanError::GoalUnreachable(
                            "no collision-free path around the obstacles".into(),
                        )
                    },
                )?
            };
            let mut path = vec![p.start];
            path.extend(p.guess_prefix.iter().copied().filter(|q| *q != p.start));
            path.extend(tail.into_iter().skip(1));
            return Ok(path);
        }
        let poly = match p.via {
            Some(v)
                if obs.is_empty()
                    || [[p.start, v], [v, p.goal]].iter().all(|s| {
                        obs.iter().all(|o| {
                            let (a, c) = o.closest_to_segment(s[0], s[1]);
                            (a[0] - c[0]).hypot(a[1] - c[1]) > o.rho
                        })
                    }) =>
            {
                vec![p.start, v, p.goal]
            }
            _ if obs.is_empty() => vec![p.start, p.goal],
            _ => {
                let extra = 0.05f64.max(0.02 * obs.iter().map(|o| o.rho).fold(0.0, f64::max));
                geometry::visibility_path(p.start, p.goal, obs, extra, p.workspace).ok_or_else(
                    || {
                        PlanError::GoalUnreachable(
                            "no collision-free path around the obstacles".into(),
                        )
                    },
                )?
            }
        };
        Ok(poly)
    }

    /// A first guess for T: bang-bang at the binding acceleration over a
    /// path of length `len`, plus a sloshing period.
    fn first_t_guess(&self, len: f64) -> f64 {
        let m = self.p.model;
        // The decision axes' limits (on a line, those along it).
        let (u, v) = (&self.u_lim[..self.na], &self.v_lim[..self.na]);
        let a_eff =
            (m.omega1 * m.omega1 * self.vb).min(u.iter().copied().fold(f64::INFINITY, f64::min));
        let vmin = v.iter().copied().fold(f64::INFINITY, f64::min);
        let t_move = if (len * a_eff).sqrt() <= vmin {
            2.0 * (len / a_eff).sqrt()
        } else {
            len / vmin + vmin / a_eff
        };
        t_move + 2.0 * std::f64::consts::PI / m.omega1
    }

    /// The N + 1 first-guess nodes for a replan over `t_guess`: on the
    /// momentum prefix by time, then evenly along the rest of `poly`.
    fn timed_guess(&self, poly: &[P2], t_guess: f64) -> Vec<P2> {
        let pre = &self.p.guess_prefix;
        let dt = self.p.guess_prefix_dt;
        let pre_dur = dt * (pre.len() - 1) as f64;
        // `poly` is the prefix (which starts at `start`), then the tail.
        let tail = &poly[(pre.len() - 1).min(poly.len() - 1)..];
        let rest = (t_guess - pre_dur).max(1e-9);
        let n = self.n;
        let on_tail = geometry::resample(tail, n);
        (0..=n)
            .map(|k| {
                let t = t_guess * k as f64 / n as f64;
                if t <= pre_dur {
                    let f = t / dt;
                    let i = (f.floor() as usize).min(pre.len() - 1);
                    let j = (i + 1).min(pre.len() - 1);
                    let w = f - i as f64;
                    [
                        pre[i][0] + w * (pre[j][0] - pre[i][0]),
                        pre[i][1] + w * (pre[j][1] - pre[i][1]),
                    ]
                } else {
                    let f = ((t - pre_dur) / rest).clamp(0.0, 1.0);
                    on_tail[((f * n as f64).round() as usize).min(n)]
                }
            })
            .collect()
    }

    fn run(self, fixed_t: Option<f64>, warm: Option<&WarmStart>) -> Result<ToSolution, PlanError> {
        let poly = self.initial_path()?;
        let len = geometry::length(&poly);
        let t_least = fixed_t.unwrap_or_else(|| self.first_t_guess(len));
        // A run carries at most this long a move; searching past it took
        // 10-20 s for a plan no run could use (v_max = 0.012 m/s: 938 s).
        let longest = slosh_scenario::bound::DURATION_S;
        if fixed_t.is_none() && t_least > longest {
            return Err(too_long(t_least, longest));
        }
        let (n, period) = (self.n, 2.0 * std::f64::consts::PI / self.p.model.omega1);
        self.search(poly, len, fixed_t, warm)
            .map_err(|e| too_few_segments(e, t_least, n, period))
    }

    fn search(
        mut self,
        poly: Vec<P2>,
        len: f64,
        fixed_t: Option<f64>,
        warm: Option<&WarmStart>,
    ) -> Result<ToSolution, PlanError> {
        let warm = warm.filter(|w| w.positions.len() == self.n + 1);
        let mut planes = match warm {
            Some(w) => self.planes_for(&w.positions),
            None if !self.p.guess_prefix.is_empty() && self.p.guess_prefix_dt > 0.0 => {
                let t_guess = self.first_t_guess(len);
                self.planes_for(&self.timed_guess(&poly, t_guess))
            }
            None => self.planes_for(&geometry::resample(&poly, self.n)),
        };
        let mut pts = warm.map_or_else(Points::default, |w| w.pts.clone());
        let m = self.p.model;
        let margin = self.p.options.rho_margin;
        let target_hi = 1.0 - margin;
        let target_lo = 1.0 - 10.0 * margin;
        let mut t_cur = fixed_t.unwrap_or_else(|| self.first_t_guess(len));
        let mut t_lower = 0.0f64;
        let mut last: Option<NodeSol> = None;
        let mut scp_iters = 0;
        let mut prev_t = f64::INFINITY;
        let mut slope = warm.map_or(-2.0, |w| w.slope);
        if let (Some(w), None) = (warm, fixed_t) {
            t_cur = w.t;
        }
        // While the path still moves a lot, solve each convexification only
        // roughly (T within ~0.1 %, no exchange): the half-planes change anyway.
        let max_it = self.p.options.max_scp_iters.max(1);
        let mut loose = !planes.is_empty() && warm.is_none();
        for it in 0..max_it {
            scp_iters = it + 1;
            if it + 1 == max_it {
                loose = false;
            }
            let lo_now = if loose { 1.0 - 3e-3 } else { target_lo };
            // Exchange rounds at these half-planes.
            let mut sol;
            let mut rounds = 0;
            loop {
                sol = match fixed_t {
                    Some(t) => self.build_and_solve(t, &pts, &planes)?,
                    None if loose => {
                        // One solve per convexification while the path moves:
                        // its shape is what the next half-planes need, and
                        // the secant step in log-log sets the next T.
                        let s = self.build_and_solve(t_cur, &pts, &planes)?;
                        let aim = (lo_now * target_hi).sqrt();
                        t_cur = secant_t(t_cur, s.t, aim, slope).clamp(0.25 * t_cur, 4.0 * t_cur);
                        s
                    }
                    None => {
                        let exchange = !loose && self.p.options.between_nodes;
                        let (t, s, lo, sl) = self.search_t(
                            t_cur, slope, lo_now, target_hi, &mut pts, &planes, exchange,
                        )?;
                        t_cur = t;
                        // A lower bracket stays one when constraints are added.
                        t_lower = if lo < t { t_lower.max(lo) } else { t_lower };
                        slope = sl;
                        s
                    }
                };
                rounds += 1;
                if loose
                    || !self.p.options.between_nodes
                    || rounds > self.p.options.max_exchange_rounds
                {
                    break;
                }
                // Interior excess below 0.9 of the margin on ρ still leaves every
                // limit strictly met: ρ (1 + tol) ≤ (1 − m)(1 + 0.9 m) < 1.
                let v = self.violations(&sol, 0.9 * margin);
                {
                    tracing::debug!(
                        "exchange: {} u, {} velocity, {} eta points violate",
                        v.u.len(),
                        v.vel.len(),
                        v.eta.len()
                    );
                }
                if v.len() == 0 {
                    break;
                }
                // Add every extremum above a quarter of the margin, not only
                // those that violate: the next round then finds fewer.
                let v = self.violations(&sol, 0.25 * margin).without(&pts);
                pts.add(v);
            }
            let pos = sol.positions(&m);
            let moved = last.as_ref().map_or(f64::INFINITY, |l| {
                l.positions(&m)
                    .iter()
                    .zip(&pos)
                    .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
                    .fold(0.0, f64::max)
            });
            let obj = if fixed_t.is_some() { sol.t } else { t_cur };
            {
                tracing::debug!(
                    "scp {it}: T = {t_cur:.6} rho = {:.8} moved = {moved:.2e} pts = {} solves = {}",
                    sol.t,
                    pts.len(),
                    self.solves
                );
            }
            last = Some(sol);
            let was_loose = loose;
            if moved < 2e-2 {
                loose = false;
            }
            // Converged when the objective stays: every iterate keeps out of
            // the obstacles (it meets its own half-planes), and once T is
            // optimal the path can wander among equally fast ones for many
            // more solves (a wall across a replan's path: 11 solves of
            // moves of 0.01-4 mm at the same T).
            if planes.is_empty() || (!was_loose && (prev_t - obj).abs() <= 1e-7 * obj.abs()) {
                break;
            }
            // A loose iterate's T is the secant's guess, not a converged
            // objective: convergence needs two non-loose iterates agreeing.
            prev_t = if was_loose { f64::INFINITY } else { obj };
            planes = self.planes_for(&pos);
            // New half-planes: earlier brackets do not carry over.
            t_lower = 0.0;
        }
        let mut sol = last.ok_or_else(|| PlanError::Solver("no iterate".into()))?;
        let t_f = fixed_t.unwrap_or(t_cur);
        if fixed_t.is_none() && self.p.options.certify && t_f - t_lower > 1e-4 {
            // Certify: just below t_f no trajectory meets the limits.
            let tc = t_f - 5e-5;
            let below = self.build_and_solve(tc, &pts, &planes)?;
            if below.t > 1.0 {
                t_lower = tc;
            }
        }
        // The boundary conditions hold to solver precision: store them exactly.
        for a in 0..2 {
            match &self.p.initial {
                Some(i) => {
                    sol.xi[0][a] = i.z[a];
                    let [lo, hi] = i.snap[a];
                    sol.s[0][a] = sol.s[0][a].clamp(lo, hi);
                }
                None => {
                    sol.xi[0][a] = [self.p.start[a], 0.0, 0.0, 0.0];
                    if self.p.options.rest_input {
                        sol.s[0][a] = 0.0;
                    }
                }
            }
            if self.p.options.rest_input {
                sol.s[self.n - 1][a] = 0.0;
            }
        }
        let mut seg: Vec<[FlatDerivs; 2]> = (0..self.n)
            .map(|k| {
                let f = |a: usize| {
                    let x = sol.xi[k][a];
                    [x[0], x[1], x[2], x[3], sol.s[k][a]]
                };
                [f(0), f(1)]
            })
            .collect();
        let breaks: Vec<f64> = (0..=self.n)
            .map(|k| t_f * k as f64 / self.n as f64)
            .collect();
        if let Some(d) = m.line {
            crate::line::onto(&mut seg, self.p.start, d);
        }
        let trajectory = Trajectory::segments(&m, self.p.start, self.p.goal, &breaks, &seg)?;
        let warm = WarmStart {
            positions: sol.positions(&m),
            pts: pts.clone(),
            t: t_f,
            slope,
        };
        Ok(ToSolution {
            warm,
            trajectory,
            t_f,
            rho: sol.t,
            t_lower,
            solves: self.solves,
            build_ms: self.build_ms,
            socp_ms: self.socp_ms,
            scp_iters,
            interior_points: pts.len(),
        })
    }

    /// Smallest T with ρ(T) ≤ hi (aiming into [lo, hi]); returns (T, solution,
    /// largest T seen with ρ > hi, d log ρ / d log T). With `exchange`, a
    /// solve within 0.1 % of ρ = 1 adds its interior extrema to `pts` when
    /// one violates (as the exchange after the search does, but before the
    /// last secant steps): that solve and the feasible ones before it no
    /// longer count as feasible, an infeasible T stays infeasible.
    #[allow(clippy::too_many_arguments)]
    fn search_t(
        &mut self,
        t0: f64,
        slope0: f64,
        lo: f64,
        hi: f64,
        pts: &mut Points,
        planes: &[Vec<HalfPlane>],
        exchange: bool,
    ) -> Result<(f64, NodeSol, f64, f64), PlanError> {
        let margin = self.p.options.rho_margin;
        let aim = (lo * hi).sqrt();
        let mut below: Option<(f64, f64, NodeSol)> = None; // feasible: (T, ρ, sol)
        let mut above: Option<(f64, f64)> = None; // infeasible: (T, ρ)
        let mut t = t0;
        let mut slope = slope0;
        let mut prev: Option<(f64, f64)> = None;
        let mut side_count = 0i32;
        for _ in 0..60 {
            let sol = self.build_and_solve(t, pts, planes)?;
            let r = sol.t;
            if !(r.is_finite() && r > 0.0) {
                return Err(PlanError::Solver(format!("epigraph value {r} at T = {t}")));
            }
            let mut grew = false;
            if exchange && r.ln().abs() < 1e-3 && self.violations(&sol, 0.9 * margin).len() > 0 {
                let v = self.violations(&sol, 0.25 * margin).without(pts);
                tracing::debug!("exchange in the search: {} points", v.len());
                grew = v.len() > 0;
                pts.add(v);
                if grew {
                    below = None;
                }
            }
            let mut flat = false;
            if let Some((tp, rp)) = prev {
                let s = (r.ln() - rp.ln()) / (t.ln() - tp.ln());
                if s.is_finite() && s < -0.05 {
                    slope = s.clamp(-8.0, -0.3);
                }
                flat = s.abs() < 0.05;
            }
            prev = Some((t, r));
            if r <= hi && grew {
                // ρ(T) ≥ r with the new points: neither side known; the
                // secant step below re-solves near this T.
            } else if r <= hi {
                if below.as_ref().is_none_or(|b| t < b.0) {
                    below = Some((t, r, sol));
                }
                side_count = if side_count > 0 { side_count + 1 } else { 1 };
            } else {
                if above.is_none_or(|a| t > a.0) {
                    above = Some((t, r));
                }
                side_count = if side_count < 0 { side_count - 1 } else { -1 };
            }
            if let Some((tb, rb, _)) = &below {
                if *rb >= lo {
                    break;
                }
                if let Some((ta, _)) = above {
                    if tb - ta <= 1e-9 * tb {
                        break;
                    }
                }
            }
            // Secant step in log-log towards ρ = aim.
            let mut tn = secant_t(t, r, aim, slope);
            if let (Some((tb, rb, _)), Some((ta, ra))) = (&below, above) {
                // Bracketed: regula falsi in log-log, Illinois-style pull when one side repeats.
                let (la, lb) = (ta.ln(), tb.ln());
                let (fa, fb) = (ra.ln() - aim.ln(), rb.ln() - aim.ln());
                let mut w = fa / (fa - fb);
                if side_count >= 2 {
                    w *= 0.5;
                } else if side_count <= -2 {
                    w = 1.0 - 0.5 * (1.0 - w);
                }
                let w = w.clamp(0.02, 0.98);
                let x = la + w * (lb - la);
                tn = x.exp();
                let _ = rb;
            } else {
                tn = tn.clamp(0.25 * t, 4.0 * t);
                // ρ flat in T (a limit pinned by a replan's start, below
                // `lo`) makes the secant crawl: step at least 2 % until
                // bracketed.
                if flat && r < lo {
                    tn = tn.min(0.98 * t);
                } else if flat && r > hi {
                    tn = tn.max(1.02 * t);
                }
            }
            if tn > 1e5 {
                return Err(PlanError::LimitsContradictory(
                    "no trajectory meets the limits even for T = 1e5 s".into(),
                ));
            }
            t = tn;
        }
        let (tb, _, sol) =
            below.ok_or_else(|| PlanError::Solver("T search did not converge".into()))?;
        Ok((tb, sol, above.map_or(0.0, |a| a.0), slope))
    }
}

/// The T where ρ would be `aim`, from ρ(`t`) = `r` and d log ρ / d log T =
/// `slope` (a secant step in log-log).
fn secant_t(t: f64, r: f64, aim: f64, slope: f64) -> f64 {
    t * ((aim.ln() - r.ln()) / slope).exp()
}

/// An interior point f = τ/h of segment k; in the outer quarter also the
/// points 1/2, 3/4 and 7/8 of the way to the nearer end: an extremum there
/// tends to the node, halving its distance each exchange round.
fn refined_point(out: &mut Vec<(usize, f64)>, k: usize, f: f64) {
    out.push((k, f));
    for w in [0.5, 0.75, 0.875] {
        if f > 0.75 {
            out.push((k, f + w * (1.0 - f)));
        } else if f < 0.25 {
            out.push((k, f * (1.0 - w)));
        }
    }
}

/// Real roots of c2 τ² + c1 τ + c0 in (lo, hi).
fn quad_roots(c2: f64, c1: f64, c0: f64, lo: f64, hi: f64) -> Vec<f64> {
    let mut r = Vec::new();
    if c2.abs() < 1e-300 {
        if c1 != 0.0 {
            r.push(-c0 / c1);
        }
    } else {
        let disc = c1 * c1 - 4.0 * c2 * c0;
        if disc >= 0.0 {
            let sq = disc.sqrt();
            let qq = -0.5 * (c1 + c1.signum() * sq);
            if qq != 0.0 {
                r.push(qq / c2);
                r.push(c0 / qq);
            } else {
                r.push(0.0);
            }
        }
    }
    r.retain(|&x| x > lo && x < hi);
    r
}

/// Real roots of Σ c_i τ^i (degree ≤ 3) in (lo, hi): split at the roots of
/// the derivative, then bisect each monotone piece.
fn cubic_roots(c: [f64; 4], lo: f64, hi: f64) -> Vec<f64> {
    let f = |x: f64| c[0] + x * (c[1] + x * (c[2] + x * c[3]));
    let mut knots = vec![lo];
    let mut crit = quad_roots(3.0 * c[3], 2.0 * c[2], c[1], lo, hi);
    crit.sort_by(f64::total_cmp);
    knots.extend(crit);
    knots.push(hi);
    let mut out = Vec::new();
    for w in knots.windows(2) {
        let (mut a, mut b) = (w[0], w[1]);
        let (mut fa, fb) = (f(a), f(b));
        if fa == 0.0 && a > lo {
            out.push(a);
            continue;
        }
        if fa * fb >= 0.0 {
            continue;
        }
        for _ in 0..100 {
            let mid = 0.5 * (a + b);
            let fm = f(mid);
            if (fm < 0.0) == (fa < 0.0) {
                a = mid;
                fa = fm;
            } else {
                b = mid;
            }
            if b - a <= 1e-15 * (hi - lo).max(1e-300) {
                break;
            }
        }
        out.push(0.5 * (a + b));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cubic_roots_finds_all_three() {
        // (x − 0.1)(x − 0.5)(x − 0.8)
        let c = [-0.04, 0.53, -1.4, 1.0];
        let r = cubic_roots(c, 0.0, 1.0);
        assert_eq!(r.len(), 3);
        for (x, e) in r.iter().zip([0.1, 0.5, 0.8]) {
            assert!((x - e).abs() < 1e-12, "{x} vs {e}");
        }
    }
}
