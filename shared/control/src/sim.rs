//! The in-process closed loop and its stages.
//!
//! One cycle k (t_k = k·dt, dt = 1/loop.rate_hz; computed as `k as f64 * dt`):
//!
//! 1. `q_k = plant.measure()`: the plant state x_k at t_k gives q = x[0..4].
//! 2. `est_k = eso.step(dt, q_k, u_{k−1})` (u_{−1} = 0; `eso.reset(q_0)` before k = 0).
//! 3. `r_k = reference.at(t_k)`.
//! 4. `u_nom = controller.step(&est_k, &r_k, dt)`, saturated at ±limits.u_hard()
//!    as the stack's controller stage does ([`crate::stage`]): a law asking
//!    for more than the actuator gives is not refused by the filter.
//! 5. With a filter: `u_k = cbf.filter(u_nom, &est_k).u`; without: `u_k = u_nom`.
//! 6. `d_k = noise.sample(k)` (lumped D of (2.19), held per band period).
//! 7. `plant.step(u_k, d_k)`: the actuator saturates u_k to ±limits.u_hard()
//!    per axis ([`actuator`]), then `loop.plant_substeps` RK4 sub-steps cover
//!    [t_k, t_{k+1}] with u and d held, the (4.4) mismatch evaluated at the
//!    sub-step times.
//! 8. `indices.push(t_k, &x_k, &r_k)`; u_{k−1} ← u_k.
//!
//! Every stage is a plain call on a public struct, so the multi-process stack
//! reproduces a run bit for bit by calling the same functions in this order.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use slosh_model::dynamics::Mismatch;
use slosh_model::{Input, Params, Plant, PlantOptions, RefPoint, Reference, State, Q4};
use slosh_scenario::Scenario;

use crate::cbf::{CbfFilter, CbfForm};
use crate::indices::{Indices, IndicesSummary};
use crate::{make_controller, ControlError, Controller, Eso, Estimate, Law};

/// The actuator: non-finite components become 0, the rest saturate at ±bound.
#[inline]
pub fn actuator(u: Input, bound: f64) -> Input {
    u.map(|v| {
        if v.is_finite() {
            v.clamp(-bound, bound)
        } else {
            0.0
        }
    })
}

/// The simulated plant: nonlinear (2.19) with the scenario's mismatch option.
#[derive(Debug, Clone)]
pub struct PlantSim {
    plant: Plant,
    x: State,
    k: u64,
    dt: f64,
    substeps: usize,
    u_bound: f64,
}

impl PlantSim {
    /// At rest at the scenario's start position.
    pub fn new(scenario: &Scenario, params: &Params) -> Self {
        let options = PlantOptions {
            mismatch: scenario.disturbance.mismatch.then(Mismatch::default),
        };
        let mut x = State::zeros();
        x[2] = scenario.start.x;
        x[3] = scenario.start.y;
        Self {
            plant: Plant {
                params: *params,
                options,
            },
            x,
            k: 0,
            dt: 1.0 / scenario.loop_.rate_hz,
            substeps: scenario.loop_.plant_substeps.max(1),
            u_bound: scenario.limits.u_hard(),
        }
    }

    /// Current state x_k.
    pub fn state(&self) -> State {
        self.x
    }

    /// Overwrite the state (tests, restarts).
    pub fn set_state(&mut self, x: State) {
        self.x = x;
    }

    /// Cycle index k of the current state.
    pub fn cycle(&self) -> u64 {
        self.k
    }

    /// Time t_k = k·dt of the current state.
    pub fn time(&self) -> f64 {
        self.k as f64 * self.dt
    }

    /// Measured q = [x1, y1, x0, y0].
    pub fn measure(&self) -> Q4 {
        self.x.fixed_rows::<4>(0).into_owned()
    }

    /// Advance one period with command u (through the actuator) and lumped D.
    pub fn step(&mut self, u: Input, d: Q4) {
        let u = actuator(u, self.u_bound);
        let t = self.time();
        let plant = self.plant;
        let mut f = |tt: f64, x: &State| plant.deriv(tt, x, &u, &d);
        self.x = slosh_model::integrate::rk4_substeps(&mut f, t, &self.x, self.dt, self.substeps);
        self.k += 1;
    }
}

/// Band-limited white noise: i.i.d. normal input-acceleration disturbance w
/// (σ per axis) held for 1/(2·band) s, entering as the lumped D = −J w, so
/// the plant sees the container acceleration u + w. Random access: the value
/// of hold interval j comes from a ChaCha8 stream (seed, j), so `sample(k)` is
/// the same whatever order it is called in.
#[derive(Debug, Clone)]
pub struct WhiteNoise {
    seed: u64,
    normal: Option<Normal<f64>>,
    hold_cycles: u64,
    cached: Option<(u64, Q4)>,
}

impl WhiteNoise {
    /// From the scenario's disturbance settings at control rate `rate_hz`.
    pub fn new(
        d: &slosh_scenario::Disturbance,
        rate_hz: f64,
        seed: u64,
    ) -> Result<Self, ControlError> {
        if !d.sigma.is_finite() || d.sigma < 0.0 {
            return Err(ControlError::config(
                "disturbance.sigma",
                format!("must be finite and >= 0, got {}", d.sigma),
            ));
        }
        if !d.band_hz.is_finite() || d.band_hz <= 0.0 {
            return Err(ControlError::config(
                "disturbance.band_hz",
                format!("must be finite and > 0, got {}", d.band_hz),
            ));
        }
        let hold_cycles = (rate_hz / (2.0 * d.band_hz)).round().max(1.0) as u64;
        let normal = if d.sigma > 0.0 {
            Some(
                Normal::new(0.0, d.sigma)
                    .map_err(|e| ControlError::config("disturbance.sigma", e.to_string()))?,
            )
        } else {
            None
        };
        Ok(Self {
            seed,
            normal,
            hold_cycles,
            cached: None,
        })
    }

    /// Cycles each value is held.
    pub fn hold_cycles(&self) -> u64 {
        self.hold_cycles
    }

    /// The input-acceleration noise w of cycle k (m/s²).
    pub fn sample_input(&mut self, k: u64) -> Input {
        let d = self.sample(k);
        Input::new(d[2], d[3])
    }

    /// The lumped D of cycle k.
    pub fn sample(&mut self, k: u64) -> Q4 {
        let Some(normal) = self.normal else {
            return Q4::zeros();
        };
        let j = k / self.hold_cycles;
        if let Some((cj, d)) = self.cached {
            if cj == j {
                return d;
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(j);
        let wx = normal.sample(&mut rng);
        let wy = normal.sample(&mut rng);
        // D = −J w with J = [−I; I]: M q̈ = J(u + w) − C q̇ − G.
        let d = Q4::new(wx, wy, -wx, -wy);
        self.cached = Some((j, d));
        d
    }
}

/// One recorded cycle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SimRow {
    /// t_k (s).
    pub t: f64,
    /// Plant state x_k.
    pub x: State,
    /// Estimate at t_k.
    pub est: Estimate,
    /// Reference at t_k.
    pub r: RefPoint,
    /// Nominal controller command.
    pub u_nom: Input,
    /// Command sent to the plant (after the filter).
    pub u: Input,
    /// h(x̂) of the filter (NaN without a filter).
    pub h: f64,
    /// η̄ of the true state (m).
    pub eta: f64,
    /// The filter modified the command.
    pub modified: bool,
    /// The filter refused the nominal command.
    pub refused: bool,
}

/// A closed-loop run.
#[derive(Debug, Clone)]
pub struct SimResult {
    /// Controller name.
    pub controller: &'static str,
    /// Safety filter, if any.
    pub cbf: Option<CbfForm>,
    /// Indices of the run.
    pub indices: IndicesSummary,
    /// Cycles run.
    pub steps: usize,
    /// Cycles in which the filter modified the command.
    pub modified_cycles: usize,
    /// Cycles in which the filter refused the nominal command.
    pub refused_cycles: usize,
    /// Every cycle.
    pub rows: Vec<SimRow>,
    /// The LMPC's solver record (None for the other laws).
    pub solver: Option<crate::SolverStats>,
    /// Final plant state.
    pub x_final: State,
}

/// All stages of the loop, owned together.
pub struct ClosedLoop {
    /// Plant.
    pub plant: PlantSim,
    /// Observer.
    pub eso: Eso,
    /// Tracking law.
    pub controller: Box<dyn Controller + Send>,
    /// Safety filter.
    pub cbf: Option<CbfFilter>,
    /// Disturbance.
    pub noise: WhiteNoise,
    /// Indices.
    pub indices: Indices,
    /// u_{k−1}.
    pub u_prev: Input,
    params: Params,
    dt: f64,
}

impl ClosedLoop {
    /// Build every stage from the scenario; the indices judge the run
    /// against where `reference` ends.
    pub fn new(
        scenario: &Scenario,
        law: Law,
        cbf: Option<CbfForm>,
        seed: u64,
        reference: &dyn Reference,
    ) -> Result<Self, ControlError> {
        let params = crate::stages::params_of(scenario)?;
        let crate::stages::PlantStage {
            plant,
            noise,
            indices,
        } = crate::stages::make_plant(scenario, seed, reference)?;
        let dt = 1.0 / scenario.loop_.rate_hz;
        let eso = crate::stages::make_eso(scenario)?;
        let controller = make_controller(law, scenario, &params)?;
        let cbf = match cbf {
            Some(form) => Some(
                CbfFilter::new(form, &scenario.cbf, &scenario.limits, &params)?.with_eso(
                    scenario.cbf.robust,
                    &scenario.eso,
                    dt,
                ),
            ),
            None => None,
        };
        Ok(Self {
            plant,
            eso,
            controller,
            cbf,
            noise,
            indices,
            u_prev: Input::zeros(),
            params,
            dt,
        })
    }

    /// Run one cycle (the module-level order) and return its record.
    pub fn cycle(&mut self, reference: &dyn Reference) -> SimRow {
        let k = self.plant.cycle();
        let t = k as f64 * self.dt;
        let x = self.plant.state();
        let q = self.plant.measure();
        let est = self.eso.step(self.dt, q, self.u_prev);
        let r = reference.at(t);
        let u_nom =
            crate::stage::saturate(self.controller.step(&est, &r, self.dt), self.plant.u_bound);
        let (u, h, modified, refused) = match self.cbf.as_mut() {
            Some(f) => {
                let o = f.filter(u_nom, &est);
                (o.u, o.h, o.modified, o.refused.is_some())
            }
            None => (u_nom, f64::NAN, false, false),
        };
        let d = self.noise.sample(k);
        self.plant.step(u, d);
        self.indices.push(t, &x, &r);
        // The observer sees what the plant applied (as the stack's does).
        self.u_prev = actuator(u, self.plant.u_bound);
        SimRow {
            t,
            x,
            est,
            r,
            u_nom,
            u,
            h,
            eta: slosh_model::height::eta_bar(&self.params, x[0], x[1]),
            modified,
            refused,
        }
    }
}

/// Where one phase of a multi-phase run is judged.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PhaseEnd {
    /// The phase's goal (m).
    pub goal: [f64; 2],
    /// Start of its move on the run's clock (s).
    pub t0: f64,
    /// When its plan arrives (s).
    pub t_end: f64,
    /// When it is judged (s): the end of its dwell, or for the last phase
    /// its arrival plus `loop.settle_s`.
    pub t_eval: f64,
}

/// How a phase of a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PhaseError {
    /// The phase's goal (m).
    pub goal: [f64; 2],
    /// When its plan arrives (s).
    pub t_end: f64,
    /// When the error is taken (s): the first cycle at or after
    /// [`PhaseEnd::t_eval`], or the run's end.
    pub t_eval: f64,
    /// |container position − goal| at `t_eval` (m).
    #[serde(deserialize_with = "slosh_model::nan_null::f64")]
    pub error: f64,
    /// Largest true η̄ over [t0, t_eval] (m).
    #[serde(deserialize_with = "slosh_model::nan_null::f64")]
    pub max_eta: f64,
    /// Largest true η̄ over [t_end, t_eval] (m): the sloshing the move left.
    #[serde(deserialize_with = "slosh_model::nan_null::f64")]
    pub residual_eta: f64,
}

/// Phases a [`PhaseJudge`] holds: a scenario's most moves.
pub const MAX_PHASES: usize = slosh_scenario::MAX_MOVES;

#[derive(Debug, Clone, Copy)]
struct Judged {
    end: PhaseEnd,
    max_eta: f64,
    residual_eta: f64,
    /// The cycle it was judged at: (t, container position).
    at: Option<(f64, [f64; 2])>,
}

/// Judges the phases of a run cycle by cycle, as [`phase_errors`] judges
/// the finished rows (that function is this judge over them): the plant
/// process keeps one, so `slosh run` reports what `slosh sim` does.
/// Allocation-free after construction.
#[derive(Debug, Clone)]
pub struct PhaseJudge {
    settle_s: f64,
    phases: Vec<Judged>,
    /// t of the first two cycles pushed and of the last.
    t_first: [Option<f64>; 2],
    t_last: Option<f64>,
}

impl PhaseJudge {
    /// No phase yet; the last phase is judged `settle_s` after its arrival.
    pub fn new(settle_s: f64) -> Self {
        Self {
            settle_s,
            phases: Vec::with_capacity(MAX_PHASES),
            t_first: [None; 2],
            t_last: None,
        }
    }

    /// Judge exactly `ends`.
    pub fn with_ends(ends: &[PhaseEnd]) -> Self {
        let mut j = Self::new(0.0);
        j.phases.extend(ends.iter().map(|&end| Judged {
            end,
            max_eta: 0.0,
            residual_eta: 0.0,
            at: None,
        }));
        j
    }

    /// A plan of the run (start `t0`, arrival `t_end`, both on the run's
    /// clock, at rest at `goal`): each plan of a run of moves is one phase.
    /// One starting after the last phase known is a new phase, which ends
    /// the one before at its start; the newest phase is judged `settle_s`
    /// after its arrival. Plans known already (by t0) are ignored. Returns
    /// false when [`MAX_PHASES`] phases are held and a new one is refused.
    pub fn plan(&mut self, t0: f64, t_end: f64, goal: [f64; 2]) -> bool {
        let full = self.phases.len() >= MAX_PHASES;
        if let Some(last) = self.phases.last_mut() {
            if t0 <= last.end.t0 {
                return true;
            }
            if full {
                return false;
            }
            if last.at.is_none() {
                last.end.t_eval = t0;
            }
        }
        self.phases.push(Judged {
            end: PhaseEnd {
                goal,
                t0,
                t_end,
                t_eval: t_end + self.settle_s,
            },
            max_eta: 0.0,
            residual_eta: 0.0,
            at: None,
        });
        true
    }

    /// Phases known.
    pub fn len(&self) -> usize {
        self.phases.len()
    }

    /// No phase known.
    pub fn is_empty(&self) -> bool {
        self.phases.is_empty()
    }

    /// Cycle at `t`: the true state `x` there and its η̄ `eta`.
    #[inline]
    pub fn push(&mut self, t: f64, x: &State, eta: f64) {
        match self.t_first {
            [None, _] => self.t_first[0] = Some(t),
            [Some(_), None] => self.t_first[1] = Some(t),
            _ => {}
        }
        self.t_last = Some(t);
        for p in self.phases.iter_mut().filter(|p| p.at.is_none()) {
            if t >= p.end.t_eval - 1e-9 {
                p.at = Some((t, [x[2], x[3]]));
                continue;
            }
            if t >= p.end.t0 {
                if eta.is_nan() || eta > p.max_eta {
                    p.max_eta = eta;
                }
                if t >= p.end.t_end && (eta.is_nan() || eta > p.residual_eta) {
                    p.residual_eta = eta;
                }
            }
        }
    }

    /// The phases judged; those still open at the end of the run are
    /// judged on `x_final`, the state one period after the last cycle.
    pub fn finish(&self, x_final: &State) -> Vec<PhaseError> {
        let dt = match self.t_first {
            [Some(a), Some(b)] => b - a,
            _ => 0.0,
        };
        let t_fin = self.t_last.map_or(0.0, |t| t + dt);
        self.phases
            .iter()
            .map(|p| {
                let (t_eval, q) = p.at.unwrap_or((t_fin, [x_final[2], x_final[3]]));
                PhaseError {
                    goal: p.end.goal,
                    t_end: p.end.t_end,
                    t_eval,
                    error: (q[0] - p.end.goal[0]).hypot(q[1] - p.end.goal[1]),
                    max_eta: p.max_eta,
                    residual_eta: p.residual_eta,
                }
            })
            .collect()
    }
}

/// Judge each phase of a finished run on its true plant states.
pub fn phase_errors(res: &SimResult, phases: &[PhaseEnd]) -> Vec<PhaseError> {
    let mut j = PhaseJudge::with_ends(phases);
    for r in &res.rows {
        j.push(r.t, &r.x, r.eta);
    }
    j.finish(&res.x_final)
}

/// Cycles a run takes: (t_f + loop.settle_s) at the loop rate.
pub fn run_steps(scenario: &Scenario, t_f: f64) -> usize {
    ((t_f + scenario.loop_.settle_s) * scenario.loop_.rate_hz)
        .ceil()
        .max(1.0) as usize
}

/// Run the closed loop over the reference plus `loop.settle_s`.
pub fn run(
    scenario: &Scenario,
    reference: &dyn Reference,
    law: Law,
    cbf: Option<CbfForm>,
    seed: u64,
) -> Result<SimResult, ControlError> {
    let t_f = reference.duration();
    let mut cl = ClosedLoop::new(scenario, law, cbf, seed, reference)?;
    let n = run_steps(scenario, t_f);
    let mut rows = Vec::with_capacity(n);
    for _ in 0..n {
        rows.push(cl.cycle(reference));
    }
    let x_final = cl.plant.state();
    cl.indices.set_final(&x_final);
    Ok(SimResult {
        controller: cl.controller.name(),
        cbf,
        indices: cl.indices.summary(),
        steps: n,
        modified_cycles: rows.iter().filter(|r| r.modified).count(),
        refused_cycles: rows.iter().filter(|r| r.refused).count(),
        solver: cl.controller.solver_stats(),
        rows,
        x_final,
    })
}
