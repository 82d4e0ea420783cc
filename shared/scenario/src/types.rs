//! The scenario data: plain serde structs, all SI units.

use serde::{Deserialize, Serialize};
pub use slosh_model::ModelConfig;

/// A 2D point (m).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Point {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
}

/// One complete scenario: container, limits, task, planner, control, loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name, used in run names and reports.
    #[serde(default = "default_name")]
    pub name: String,
    /// Container and liquid.
    #[serde(default)]
    pub model: ModelConfig,
    /// Actuator and sloshing limits.
    #[serde(default)]
    pub limits: Limits,
    /// Container start position (m).
    pub start: Point,
    /// Container goal position (m). With `moves`, where the run ends: it
    /// may be left out (it is then the last move's goal) or must be that.
    #[serde(default)]
    pub goal: Point,
    /// Optional multi-phase task: the moves after `start`, in order. Each
    /// phase is planned as its own move (the scenario's planner) from the
    /// previous goal to its goal, the phases one after the other with the
    /// container at rest at each goal for its dwell. Empty: the single
    /// move start -> goal.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub moves: Vec<Move>,
    /// Optional intermediate point of the via-point path (2.59)-(2.61).
    #[serde(default)]
    pub via: Option<Point>,
    /// Keep-out regions for the container centre.
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    /// Planner choice and settings.
    #[serde(default)]
    pub planner: Planner,
    /// Observer settings.
    #[serde(default)]
    pub eso: Eso,
    /// Controller gains.
    #[serde(default)]
    pub controller: Controllers,
    /// CBF safety filter settings.
    #[serde(default)]
    pub cbf: Cbf,
    /// Disturbance and model mismatch of the simulated plant.
    #[serde(default)]
    pub disturbance: Disturbance,
    /// Loop timing.
    #[serde(default, rename = "loop")]
    pub loop_: Loop,
    /// Fault handling of the multi-process stack.
    #[serde(default)]
    pub faults: Faults,
}

/// Most moves a scenario may list: the plans a run holds at once
/// (`slosh_reference::SCHEDULE_CAPACITY`).
pub const MAX_MOVES: usize = 4;

/// One phase of a multi-phase task: a move to `goal`, then a rest there.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Move {
    /// Where the phase ends, the container at rest (m).
    pub goal: Point,
    /// Time at rest at `goal` before the next move starts (s). The last
    /// move is followed by `loop.settle_s` instead, so its dwell is 0.
    #[serde(default)]
    pub dwell_s: f64,
}

impl Scenario {
    /// The single-move scenario of each phase, with the dwell after it:
    /// `start` the previous goal, `goal` the move's, no moves. Without
    /// moves, the scenario itself with no dwell.
    pub fn phases(&self) -> Vec<(Scenario, f64)> {
        if self.moves.is_empty() {
            return vec![(self.clone(), 0.0)];
        }
        let mut from = self.start;
        self.moves
            .iter()
            .map(|m| {
                let mut p = self.clone();
                p.moves.clear();
                p.start = from;
                p.goal = m.goal;
                from = m.goal;
                (p, m.dwell_s)
            })
            .collect()
    }
}

fn default_name() -> String {
    "scenario".into()
}

/// Limits the plan and the safety filter respect.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Container acceleration bound per axis |ux|, |uy| (m/s²).
    #[serde(deserialize_with = "crate::validate::exact")]
    pub u_max: [f64; 2],
    /// Container velocity bound per axis (m/s). Table 4.1 gives none; the
    /// default 3 m/s is a belt-drive figure that does not bind in the thesis cases.
    #[serde(deserialize_with = "crate::validate::exact")]
    pub v_max: [f64; 2],
    /// Maximum sloshing height η̄ max (m).
    pub eta_max: f64,
    /// Actuator bound the safety filter enforces on any command (m/s²);
    /// commands beyond it are vetoed. Defaults to 4 × u_max when 0.
    pub u_hard: f64,
    /// The rig's travel: the whole container (its centre and radius R)
    /// stays inside on every plan and replan. None: unbounded.
    pub workspace: Option<Workspace>,
}

/// An axis-aligned region of the plane (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Workspace {
    /// Left edge (m).
    pub x_min: f64,
    /// Right edge (m).
    pub x_max: f64,
    /// Bottom edge (m).
    pub y_min: f64,
    /// Top edge (m).
    pub y_max: f64,
}

impl Workspace {
    /// How far a disc of radius `r` centred at `p` stays inside (m);
    /// negative: that far outside.
    pub fn margin(&self, p: Point, r: f64) -> f64 {
        (p.x - self.x_min - r)
            .min(self.x_max - r - p.x)
            .min(p.y - self.y_min - r)
            .min(self.y_max - r - p.y)
    }
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            u_max: [0.5, 0.5],
            v_max: [3.0, 3.0],
            eta_max: 0.0025,
            u_hard: 0.0,
            workspace: None,
        }
    }
}

impl Limits {
    /// The actuator bound in use by the safety filter (m/s²).
    pub fn u_hard(&self) -> f64 {
        if self.u_hard > 0.0 {
            self.u_hard
        } else {
            4.0 * self.u_max[0].max(self.u_max[1])
        }
    }
}

/// A keep-out region; obstacles are inflated by the container radius plus
/// [`Planner::margin`] before planning. Written as a table with
/// `kind = "rect"` or `kind = "circle"` and that kind's fields.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Obstacle {
    /// Axis-aligned rectangle x_min < x < x_max, y_min < y < y_max (2.65).
    Rect {
        /// Left edge (m).
        x_min: f64,
        /// Right edge (m).
        x_max: f64,
        /// Bottom edge (m).
        y_min: f64,
        /// Top edge (m).
        y_max: f64,
    },
    /// Disc (x − cx)² + (y − cy)² < r² (2.67).
    Circle {
        /// Centre x (m).
        cx: f64,
        /// Centre y (m).
        cy: f64,
        /// Radius (m).
        r: f64,
    },
}

/// The obstacle as written: one flat table, so that a bad or missing field is
/// reported by name (serde's internally tagged enums lose the field path).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ObstacleToml {
    kind: ObstacleKind,
    x_min: Option<f64>,
    x_max: Option<f64>,
    y_min: Option<f64>,
    y_max: Option<f64>,
    cx: Option<f64>,
    cy: Option<f64>,
    r: Option<f64>,
}

#[derive(Deserialize)]
#[serde(rename_all = "snake_case")]
enum ObstacleKind {
    Rect,
    Circle,
}

impl TryFrom<ObstacleToml> for Obstacle {
    type Error = String;

    fn try_from(o: ObstacleToml) -> Result<Self, String> {
        let need = |v: Option<f64>, name: &str| v.ok_or_else(|| format!("missing field `{name}`"));
        let forbid = |fields: [(Option<f64>, &str); 4], kind: &str| match fields
            .iter()
            .find(|(v, _)| v.is_some())
        {
            Some((_, name)) => Err(format!(
                "unknown field `{name}`, not a field of kind = \"{kind}\""
            )),
            None => Ok(()),
        };
        match o.kind {
            ObstacleKind::Rect => {
                forbid([(o.cx, "cx"), (o.cy, "cy"), (o.r, "r"), (None, "")], "rect")?;
                Ok(Obstacle::Rect {
                    x_min: need(o.x_min, "x_min")?,
                    x_max: need(o.x_max, "x_max")?,
                    y_min: need(o.y_min, "y_min")?,
                    y_max: need(o.y_max, "y_max")?,
                })
            }
            ObstacleKind::Circle => {
                forbid(
                    [
                        (o.x_min, "x_min"),
                        (o.x_max, "x_max"),
                        (o.y_min, "y_min"),
                        (o.y_max, "y_max"),
                    ],
                    "circle",
                )?;
                Ok(Obstacle::Circle {
                    cx: need(o.cx, "cx")?,
                    cy: need(o.cy, "cy")?,
                    r: need(o.r, "r")?,
                })
            }
        }
    }
}

impl<'de> Deserialize<'de> for Obstacle {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        ObstacleToml::deserialize(d)?
            .try_into()
            .map_err(serde::de::Error::custom)
    }
}

impl Obstacle {
    /// Signed distance from p to the obstacle grown by `inflate` (negative inside).
    pub fn clearance(&self, p: Point, inflate: f64) -> f64 {
        match *self {
            Obstacle::Rect {
                x_min,
                x_max,
                y_min,
                y_max,
            } => {
                let dx = (x_min - inflate - p.x).max(p.x - x_max - inflate);
                let dy = (y_min - inflate - p.y).max(p.y - y_max - inflate);
                if dx <= 0.0 && dy <= 0.0 {
                    dx.max(dy)
                } else {
                    dx.max(0.0).hypot(dy.max(0.0))
                }
            }
            Obstacle::Circle { cx, cy, r } => (p.x - cx).hypot(p.y - cy) - (r + inflate),
        }
    }
}

/// Which planner produces the reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlanMethod {
    /// Time-optimal flatness-based trajectory with obstacles (2.62)-(2.68).
    TimeOptimal,
    /// Polynomial rest-to-rest (2.56)-(2.58), straight line or through `via`.
    RestToRest,
}

/// Whether a move along a straight line uses the line's flat output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LineFlatOutput {
    /// The straight-line flat output (2.44)-(2.50) when start, goal and the
    /// via point are collinear and there are no obstacles; else per axis.
    #[default]
    Auto,
    /// Always the per-axis cubic (2.32)-(2.33).
    Off,
}

/// Planner settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Planner {
    /// Method.
    pub method: PlanMethod,
    /// Number of segments N of the time-optimal problem.
    pub segments: usize,
    /// Fixed transfer time T (s): the time-optimal planner then minimises
    /// the peak η̄ instead of T; required for rest-to-rest.
    pub t_f: Option<f64>,
    /// Order r of the rest-to-rest polynomial (r = 3 for this system).
    pub r: usize,
    /// Safety margin added to the container radius when inflating obstacles (m).
    pub margin: f64,
    /// Share of `limits.eta_max` a minimum-time plan leaves to the closed
    /// loop: the plan rides η̄max·(1 − eta_margin), so the tracking error's
    /// own sloshing does not meet the safety filter at every cycle (0 plans
    /// the thesis' stated problem, at η̄max itself).
    pub eta_margin: f64,
    /// Accept a plan that breaks a limit (an experiment that relies on the
    /// closed loop, e.g. the CBF, to keep it): no exit 3 for the plan, and
    /// `slosh run` runs it.
    pub allow_infeasible: bool,
    /// A live replan (`slosh retarget`) switches this long after the
    /// loop's time at the request (s): the planner's time to plan, with
    /// room. A plan not ready by then is refused and the old one goes on.
    pub replan_lead_s: f64,
    /// `auto` (default) or `off`: see [`LineFlatOutput`].
    pub line_flat_output: LineFlatOutput,
}

impl Default for Planner {
    fn default() -> Self {
        Self {
            method: PlanMethod::TimeOptimal,
            segments: 200,
            t_f: None,
            r: 3,
            margin: 0.05,
            eta_margin: 0.1,
            allow_infeasible: false,
            replan_lead_s: 1.0,
            line_flat_output: LineFlatOutput::Auto,
        }
    }
}

/// Extended state observer (3.3)/(3.4); Chapter 4 values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Eso {
    /// Linear (3.4) or nonlinear fal-type (3.3).
    pub kind: EsoKind,
    /// σ1, σ2, σ3 of (3.4) (the thesis' α1, α2, α3 of Ch. 4).
    #[serde(deserialize_with = "crate::validate::exact")]
    pub sigma: [f64; 3],
    /// δ of (3.4) (the thesis' ε of Ch. 4).
    pub delta: f64,
    /// fal exponent a and linear zone d of the nonlinear ESO.
    pub fal_alpha: f64,
    /// fal linear zone half-width.
    pub fal_delta: f64,
}

/// ESO variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EsoKind {
    /// Linear ESO (3.4).
    Linear,
    /// Nonlinear ESO (3.3) with fal-type g_i.
    Nonlinear,
}

impl Default for Eso {
    fn default() -> Self {
        Self {
            kind: EsoKind::Linear,
            sigma: [50.0, 50.0, 100.0],
            delta: 0.0005,
            fal_alpha: 0.5,
            fal_delta: 0.01,
        }
    }
}

/// Gains of every controller law; Chapter 4 values as defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Controllers {
    /// The law `slosh run` and `slosh sim` use without `--controller`
    /// (tsmc, smc, lqr or lmpc; default tsmc).
    pub law: crate::Law,
    /// Terminal sliding mode control (3.32)-(3.36).
    pub tsmc: Tsmc,
    /// Sliding mode control (3.20)-(3.23).
    pub smc: Smc,
    /// LQR on (4.1)-(4.2).
    pub lqr: Lqr,
    /// Lyapunov MPC (3.29).
    pub lmpc: Lmpc,
}

/// TSMC gains (Chapter 4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Tsmc {
    /// k_s = k_1 + k_2 of (3.32)-(3.33), the gain on the tracking error.
    #[serde(deserialize_with = "crate::validate::exact")]
    pub k_s: [f64; 4],
    /// k_p = k_1 k_2 of (3.32)-(3.33), the gain on the error integral.
    #[serde(deserialize_with = "crate::validate::exact")]
    pub k_p: [f64; 4],
    /// λ.
    #[serde(deserialize_with = "crate::validate::exact")]
    pub lambda: [f64; 4],
    /// μ1 (the |s|^α term).
    #[serde(deserialize_with = "crate::validate::exact")]
    pub mu1: [f64; 4],
    /// μ2 (the sign term).
    #[serde(deserialize_with = "crate::validate::exact")]
    pub mu2: [f64; 4],
    /// Exponent α, 0 < α < 1.
    pub alpha: f64,
    /// Boundary layer width of sgn (0: pure sign).
    pub boundary_layer: f64,
}

impl Default for Tsmc {
    fn default() -> Self {
        Self {
            k_s: [2.625, 2.625, 0.5, 0.5],
            k_p: [0.7875; 4],
            lambda: [1.575, 1.575, 0.3, 0.3],
            mu1: [4.2, 4.2, 0.8, 0.8],
            mu2: [0.015, 0.015, 0.3, 0.3],
            alpha: 0.3,
            boundary_layer: 0.0,
        }
    }
}

/// SMC gains (Chapter 4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Smc {
    /// λ of (3.20).
    #[serde(deserialize_with = "crate::validate::exact")]
    pub lambda: [f64; 4],
    /// μ1 of (3.22).
    #[serde(deserialize_with = "crate::validate::exact")]
    pub mu1: [f64; 4],
    /// μ2 of (3.22).
    #[serde(deserialize_with = "crate::validate::exact")]
    pub mu2: [f64; 4],
    /// Boundary layer width replacing sgn(s) by sat(s/φ) (0: pure sign).
    pub boundary_layer: f64,
}

impl Default for Smc {
    fn default() -> Self {
        Self {
            lambda: [1.1, 1.1, 0.2, 0.2],
            mu1: [2.75, 2.75, 0.5, 0.5],
            mu2: [1.5, 1.5, 0.5, 0.5],
            boundary_layer: 0.0,
        }
    }
}

/// LQR weights (Chapter 4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Lqr {
    /// Diagonal of Q over [q, q̇].
    #[serde(deserialize_with = "crate::validate::exact")]
    pub q: [f64; 8],
    /// R = r I2.
    pub r: f64,
    /// Add the ESO's disturbance compensation of Chapter 4.
    pub compensate: bool,
}

impl Default for Lqr {
    fn default() -> Self {
        Self {
            q: [1000.0, 1000.0, 100.0, 100.0, 5.0, 5.0, 5.0, 5.0],
            r: 0.01,
            compensate: true,
        }
    }
}

/// Lyapunov MPC settings. Q_mpc of Chapter 4 has 7 entries for 8 states; the
/// default repeats the last (5) for ẏ0. The horizon, 8 steps of 12.5 ms
/// (0.1 s), keeps the per-cycle solve p99 under 500 µs on this machine.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Lmpc {
    /// Diagonal of Q_mpc over [q, q̇].
    #[serde(deserialize_with = "crate::validate::exact")]
    pub q: [f64; 8],
    /// Diagonal of R_mpc.
    #[serde(deserialize_with = "crate::validate::exact")]
    pub r: [f64; 2],
    /// Prediction horizon (steps).
    pub horizon: usize,
    /// Prediction step (s).
    pub step: f64,
    /// Enforce η̄ ≤ η̄ max as a hard constraint.
    pub eta_constraint: bool,
    /// The box on every predicted input: `u-max` (3.29)'s |u| ≤ limits.u_max
    /// per axis, or `u-hard` (limits.u_hard, the actuator's bound, which
    /// leaves feedback room above a plan that rides u_max).
    pub input_bound: LmpcInputBound,
}

/// The LMPC's input box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LmpcInputBound {
    /// |u| ≤ limits.u_max per axis, as (3.29) states.
    #[default]
    UMax,
    /// |u| ≤ limits.u_hard (the actuator bound every controller meets).
    UHard,
}

impl Default for Lmpc {
    fn default() -> Self {
        Self {
            q: [1000.0, 1000.0, 100.0, 100.0, 5.0, 5.0, 5.0, 5.0],
            r: [0.1, 0.1],
            horizon: 8,
            step: 0.0125,
            eta_constraint: true,
            input_bound: LmpcInputBound::UMax,
        }
    }
}

/// CBF safety filter settings (3.55)-(3.70).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Cbf {
    /// c_ε of (3.55), weight of the velocity term (s²).
    pub c_eps: f64,
    /// α_cbf of γ(h) = α_cbf h (1/s).
    pub alpha: f64,
    /// Use the ESO-robust margin of (3.59).
    pub robust: bool,
}

impl Default for Cbf {
    fn default() -> Self {
        Self {
            c_eps: 1e-4,
            alpha: 20.0,
            robust: false,
        }
    }
}

/// Disturbance of the simulated plant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Disturbance {
    /// Seed of the white-noise generator.
    pub seed: u64,
    /// Standard deviation σ of the lumped disturbance D per component (m/s²);
    /// 0 switches it off.
    pub sigma: f64,
    /// Band limit of the noise (Hz): white noise held for 1/(2 band) s.
    pub band_hz: f64,
    /// Apply the multiplicative (4.4) mismatch to the plant.
    pub mismatch: bool,
}

impl Default for Disturbance {
    fn default() -> Self {
        Self {
            seed: 1,
            sigma: 0.0,
            band_hz: 50.0,
            mismatch: false,
        }
    }
}

/// Loop timing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Loop {
    /// Control rate (Hz).
    pub rate_hz: f64,
    /// RK4 sub-steps of the plant per control period.
    pub plant_substeps: usize,
    /// Time simulated after the planned arrival (s), to see residual sloshing.
    pub settle_s: f64,
    /// Final container position error a run may end with (m); beyond it
    /// `slosh run` and `slosh sim` exit 3.
    pub goal_tolerance_m: f64,
    /// Stack-attributed deadline misses a realtime run may have; beyond it
    /// `slosh run` exits 3.
    pub max_stack_misses: u64,
}

impl Default for Loop {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            plant_substeps: 4,
            settle_s: 2.0,
            goal_tolerance_m: 0.02,
            max_stack_misses: 0,
        }
    }
}

/// What the supervisor does when the active controller goes silent.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SilencePolicy {
    /// Restart the same law.
    Restart,
    /// Swap to the named law.
    SwapTo(String),
    /// Stop the run (safe stop).
    Stop,
}

/// Fault handling of the multi-process stack.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Faults {
    /// Cycles without a fresh command before the fallback takes over.
    pub controller_timeout_cycles: u32,
    /// Cycles without an estimate before the safety filter propagates its own.
    pub observer_timeout_cycles: u32,
    /// Cycles without actuation before the plant runs its safe stop.
    pub safety_timeout_cycles: u32,
    /// Cycles of fresh valid shadow commands before a swap takes effect.
    pub swap_warmup_cycles: u32,
    /// Cycles the fallback keeps tracking the plan on the safety filter's
    /// own propagated estimate (the observer is silent: a restarted one is
    /// coming); after them it brakes to rest.
    pub track_propagated_cycles: u32,
    /// What to do when the controller is silent.
    pub on_controller_silent: SilencePolicy,
}

impl Default for Faults {
    fn default() -> Self {
        Self {
            controller_timeout_cycles: 5,
            observer_timeout_cycles: 5,
            safety_timeout_cycles: 20,
            swap_warmup_cycles: 50,
            track_propagated_cycles: 1000,
            on_controller_silent: SilencePolicy::Restart,
        }
    }
}
