//! The in-process closed loop (`slosh sim`): the [`Chain`] with one
//! controller and no events, recorded cycle by cycle, and the judging of a
//! run's phases.
//!
//! One cycle k (t_k = k·dt, dt = 1/loop.rate_hz; computed as `k as f64 * dt`):
//!
//! 1. `q_k`, the plant state x_k at t_k gives q = x[0..4].
//! 2. `est_k = eso.step(dt, q_k, u_{k−1})` (u_{−1} = 0; `eso.reset(q_0)` before k = 0).
//! 3. `r_k = reference.at(t_k)`.
//! 4. `u_nom = controller.step(&est_k, &r_k, dt)`, saturated at ±limits.u_hard()
//!    as the stack's controller stage does ([`crate::stage`]): a law asking
//!    for more than the actuator gives is not refused by the filter.
//! 5. The gate: with a filter `u_k = cbf.filter(u_nom, &est_k).u`, without
//!    `u_k = u_nom`, through the actuator clamp ([`crate::plant::actuator`]).
//! 6. `d_k = noise.sample(k)` (lumped D of (2.19), held per band period).
//! 7. `plant.step(u_k, d_k)`: `loop.plant_substeps` RK4 sub-steps cover
//!    [t_k, t_{k+1}] with u and d held, the (4.4) mismatch evaluated at the
//!    sub-step times.
//! 8. `indices.push(t_k, &x_k, &r_k)`; u_{k−1} ← u_k.
//!
//! The stack's processes step the same stages in this order, so lockstep
//! reproduces a run bit for bit.

use serde::{Deserialize, Serialize};
use slosh_model::{Input, Params, RefPoint, Reference, State};
use slosh_scenario::Scenario;

use crate::cbf::CbfForm;
use crate::chain::{Chain, Cycle};
use crate::gate::Veto;
use crate::indices::IndicesSummary;
use crate::{ControlError, Estimate, Law};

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

/// Run the closed loop over the reference plus `loop.settle_s`: the
/// chain with controller 1 = `law` and no events.
pub fn run(
    scenario: &Scenario,
    reference: &dyn Reference,
    law: Law,
    cbf: Option<CbfForm>,
    seed: u64,
) -> Result<SimResult, ControlError> {
    let t_f = reference.duration();
    let params = crate::stages::params_of(scenario)?;
    let mut chain = Chain::new(scenario, law, cbf, seed, reference)?;
    let n = run_steps(scenario, t_f);
    let mut rows = Vec::with_capacity(n);
    for _ in 0..n {
        rows.push(row(&chain.cycle(reference), cbf.is_some(), &params));
    }
    let x_final = chain.axis.plant.state();
    chain.indices.set_final(&x_final);
    let stage = &chain.slots[0].stage;
    Ok(SimResult {
        controller: stage.name(),
        cbf,
        indices: chain.indices.summary(),
        steps: n,
        modified_cycles: rows.iter().filter(|r| r.modified).count(),
        refused_cycles: rows.iter().filter(|r| r.refused).count(),
        solver: stage.solver_stats(),
        rows,
        x_final,
    })
}

/// The record of one cycle (`filtered`: the run has a safety filter).
pub fn row(c: &Cycle, filtered: bool, params: &Params) -> SimRow {
    let d = &c.decision;
    SimRow {
        t: c.t,
        x: c.x,
        est: c.est,
        r: c.r,
        u_nom: c.active.map_or(Input::repeat(f64::NAN), |o| o.u),
        u: d.u,
        h: if filtered { d.h } else { f64::NAN },
        eta: slosh_model::height::eta_bar(params, c.x[0], c.x[1]),
        modified: d.veto == Some(Veto::CbfModified),
        refused: d.refused,
    }
}
