//! Lyapunov-based MPC (3.29): one QP per cycle over the next N inputs,
//! answered by the first of four solvers that can.
//!
//! * `problem`: the problem: the condensed prediction of the linearised
//!   model, the box, the η̄ cones (with one slack σ priced by an exact L1
//!   penalty) and the Lyapunov contraction against SMC, set each cycle in
//!   named pieces;
//! * `cascade`: which solver answers (cone-free active set, Newton on the
//!   binding set, conic interior point, clarabel) and the fallbacks;
//! * `clarabel_qp`: the problem in clarabel's conic form, the reference.
//!
//! A cycle whose state is already beyond the η̄ limit is solved with σ > 0
//! and counted in [`Lmpc::slack_cycles`]. If no solver answers, the
//! saturated SMC command is applied and counted in [`Lmpc::failures`].

use slosh_model::{Input, Params, RefPoint};

use crate::common::FadeOffset;
use crate::{ControlError, Controller, Estimate};

mod cascade;
mod clarabel_qp;
mod problem;

use cascade::Cascade;
use problem::Problem;

/// LMPC controller.
pub struct Lmpc {
    problem: Problem,
    cascade: Cascade,
    fade: FadeOffset,
    failures: u64,
    solves: u64,
    /// Which solver answers.
    pub solver: LmpcSolver,
}

/// The solver of the LMPC's QP.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LmpcSolver {
    /// Active set on the box + Lyapunov row; when a cone binds, the
    /// structured interior-point solver on the binding cones; clarabel when
    /// neither answers (η̄ slack needed, or no convergence).
    Fast,
    /// The cascade without the structured interior point: when Newton on
    /// the binding set does not answer, clarabel (to measure what the
    /// interior point earns; `cargo bench --bench lmpc_solvers`).
    FastNoConic,
    /// clarabel for every solve (the reference).
    Clarabel,
}

impl Lmpc {
    /// Build from the scenario's LMPC settings, the SMC gains of the Lyapunov
    /// constraint, and the limits.
    pub fn new(
        c: &slosh_scenario::Lmpc,
        smc: &slosh_scenario::Smc,
        limits: &slosh_scenario::Limits,
        params: &Params,
    ) -> Result<Self, ControlError> {
        let problem = Problem::new(c, smc, limits, params)?;
        let cascade = Cascade::new(&problem)?;
        Ok(Self {
            problem,
            cascade,
            fade: FadeOffset::default(),
            failures: 0,
            solves: 0,
            solver: LmpcSolver::Fast,
        })
    }

    /// The Lyapunov row of the last solve (g₀, g₁, d) and the fast path's
    /// multiplier of it.
    pub fn lyapunov_row(&self) -> ([f64; 3], f64) {
        let pb = &self.problem;
        ([pb.g[0], pb.g[1], pb.d], self.cascade.row_multiplier())
    }

    /// Solves answered by the cone-free active-set path.
    pub fn fast_solves(&self) -> u64 {
        self.cascade.fast_solves
    }

    /// Of [`Lmpc::cone_solves`], those answered by Newton on the last
    /// cycle's binding set (the rest by the interior-point method).
    pub fn newton_solves(&self) -> u64 {
        self.cascade.newton_solves
    }

    /// Solves answered by the structured interior-point solver (binding
    /// cones); the rest of [`Lmpc::solves`] went to clarabel.
    pub fn cone_solves(&self) -> u64 {
        self.cascade.cone_solves
    }

    /// The last solve: (ũ₀..ũ_{N−1} then σ, objective ½zᵀPz + qᵀz, largest
    /// constraint violation).
    pub fn last_solution(&self) -> (&[f64], f64, f64) {
        let last = &self.cascade.last;
        (&last.0, last.1, last.2)
    }

    /// How much the last optimum falls, at most to first order, per unit
    /// of constraint violation (the multipliers of what binds, a cone's per
    /// unit of ‖p‖ − r): what a point infeasible by v can undercut it by is
    /// about v times this. Known for the Newton path, else 0.
    pub fn last_price(&self) -> f64 {
        self.cascade.last_price
    }

    /// Solves that failed (the saturated SMC law was applied instead).
    pub fn failures(&self) -> u64 {
        self.failures
    }

    /// Cycles in which the η̄ constraint could not be met (slack σ > 0).
    pub fn slack_cycles(&self) -> u64 {
        self.cascade.slack_cycles
    }

    /// Interior-point iterations summed over all solves.
    pub fn iterations(&self) -> u64 {
        self.cascade.iterations
    }

    /// Solves attempted.
    pub fn solves(&self) -> u64 {
        self.solves
    }

    /// Horizon (steps) and prediction step (s).
    pub fn horizon(&self) -> (usize, f64) {
        (self.problem.n, self.problem.h)
    }

    fn law(&mut self, est: &Estimate, r: &RefPoint) -> Input {
        let ur = r.u;
        let Some(u_smc) = self.problem.set_cycle(est, r) else {
            return self.problem.sat(ur);
        };
        self.solves += 1;
        match self.cascade.solve(&self.problem, self.solver, ur) {
            Some(u) => u,
            None => {
                self.failures += 1;
                u_smc
            }
        }
    }
}

impl Controller for Lmpc {
    fn step(&mut self, est: &Estimate, r: &RefPoint, dt: f64) -> Input {
        let u = self.law(est, r);
        self.fade.apply(u, dt)
    }
    fn init_bumpless(&mut self, offset: Input) {
        self.fade.start(offset);
    }
    fn name(&self) -> &'static str {
        "lmpc"
    }
    fn solver_stats(&self) -> Option<crate::SolverStats> {
        let c = &self.cascade;
        Some(crate::SolverStats {
            solves: self.solves,
            failures: self.failures,
            slack_cycles: c.slack_cycles,
            conic_solves: c.cone_solves,
            clarabel_solves: self.solves - c.fast_solves - c.cone_solves,
        })
    }
}
