//! The loop's stages behind one trait, and the in-process chain that steps
//! them in the processes' order.
//!
//! Every stage of the loop is a [`Stage`]: the observer ([`Observer`]), a
//! controller id with its law ([`ControllerStage`]), the safety gate
//! ([`Gate`]) and the simulated axis ([`SimAxis`]). The processes step the
//! same values through the same trait, and so do `slosh replay` and the
//! loop benchmark; [`Chain`] is the one in-process executor, used by
//! `slosh sim` ([`crate::sim::run`]) and by the gated loop with swaps and
//! kills ([`crate::gated::run`]).
//!
//! One cycle k, as the processes do it: the plant's measurement q_k; the
//! observer steps with the input the plant applied, u_{k−1}; every live
//! controller stage steps on the estimate with the newest actuation
//! (u_{k−1} and the id it came from); the gate decides Actuation{k} from
//! their commands; the plant applies it over [t_k, t_{k+1}].

use slosh_model::{Input, RefPoint, Reference, State, Q4};
use slosh_scenario::Scenario;

use crate::cbf::CbfForm;
use crate::eso::{Eso, Estimate};
use crate::gate::{CommandIn, Decision, Gate};
use crate::indices::Indices;
use crate::plant::SimAxis;
use crate::stage::{Applied, ControllerStage, Phase, StageOut};
use crate::stages::{make_eso, make_gate, make_plant, make_stage, PlantStage};
use crate::{ControlError, Law};

/// One stage of the loop: given cycle k's inputs, its outputs. A step
/// allocates nothing, does no I/O and never panics; what it needs beyond
/// its inputs (its period, its gains) it holds from construction, which is
/// the off-the-real-time-path part.
pub trait Stage {
    /// What cycle k gives it.
    type In<'a>;
    /// What it answers.
    type Out;
    /// Step cycle `k`.
    fn step(&mut self, k: u64, input: Self::In<'_>) -> Self::Out;
}

/// The observer at its loop period.
#[derive(Debug, Clone)]
pub struct Observer {
    /// The ESO.
    pub eso: Eso,
    dt: f64,
}

impl Observer {
    /// `eso` stepped every `dt` s.
    pub fn new(eso: Eso, dt: f64) -> Self {
        Self { eso, dt }
    }
}

/// What the observer is given: the measurement and the input the plant
/// applied over the last period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObserverIn {
    /// q_k = [x1, y1, x0, y0].
    pub q: Q4,
    /// u_{k−1} as applied.
    pub u_applied: Input,
}

impl Stage for Observer {
    type In<'a> = ObserverIn;
    type Out = Estimate;

    #[inline]
    fn step(&mut self, _k: u64, i: ObserverIn) -> Estimate {
        self.eso.step(self.dt, i.q, i.u_applied)
    }
}

/// What a controller stage is given.
#[derive(Debug, Clone, Copy)]
pub struct ControllerIn<'a> {
    /// The estimate of cycle k.
    pub est: &'a Estimate,
    /// The reference at t_k.
    pub r: &'a RefPoint,
    /// The newest actuation the plant applied (None: none seen yet).
    pub applied: Option<Applied>,
}

/// What the safety gate is given for cycle k.
#[derive(Debug, Clone, Copy)]
pub struct SafetyIn<'a> {
    /// A newly received estimate and the cycle it is of (None: none new).
    pub estimate: Option<(u64, Estimate)>,
    /// The reference at t_k.
    pub r: RefPoint,
    /// Now (ns; the commands' age is judged against it).
    pub now_ns: u64,
    /// The commands collected for cycle k.
    pub cmds: &'a [CommandIn],
}

impl Stage for Gate {
    type In<'a> = SafetyIn<'a>;
    type Out = Decision;

    #[inline]
    fn step(&mut self, k: u64, i: SafetyIn<'_>) -> Decision {
        if let Some((seq, e)) = i.estimate {
            self.on_estimate(seq, e);
        }
        self.set_reference(i.r);
        self.decide(k, i.now_ns, i.cmds)
    }
}

/// A controller stage in the chain from cycle `from` to `until`
/// (exclusive), with the cycles whose commands are lost.
pub struct Slot {
    /// The stage.
    pub stage: ControllerStage,
    /// Its first cycle.
    pub from: u64,
    /// The cycle it no longer runs at (retired or killed).
    pub until: u64,
    /// Cycle ranges [a, b) whose commands never reach the gate.
    pub lost: Vec<(u64, u64)>,
}

impl Slot {
    /// A stage running from cycle `from` on.
    pub fn from(stage: ControllerStage, from: u64) -> Self {
        Self {
            stage,
            from,
            until: u64::MAX,
            lost: Vec::new(),
        }
    }

    fn runs_at(&self, k: u64) -> bool {
        self.from <= k && k < self.until
    }

    fn lost_at(&self, k: u64) -> bool {
        self.lost.iter().any(|&(a, b)| a <= k && k < b)
    }
}

/// What one cycle of the chain did.
#[derive(Debug, Clone, Copy)]
pub struct Cycle {
    /// The cycle.
    pub k: u64,
    /// t_k (s).
    pub t: f64,
    /// The plant's true state x_k.
    pub x: State,
    /// The estimate of cycle k.
    pub est: Estimate,
    /// The reference at t_k.
    pub r: RefPoint,
    /// The command of the controller in charge as the cycle began (None:
    /// it sent none).
    pub active: Option<StageOut>,
    /// The gate's decision, Actuation{k}.
    pub decision: Decision,
}

/// Every stage of the loop, stepped in the processes' order.
pub struct Chain {
    /// The simulated axis.
    pub axis: SimAxis,
    /// Tables 4.2/4.3 indices on the true states.
    pub indices: Indices,
    /// The observer.
    pub observer: Observer,
    /// The controller stages (the first is controller 1).
    pub slots: Vec<Slot>,
    /// The safety gate.
    pub gate: Gate,
    /// u_{k−1} as applied and who produced it.
    pub applied: Option<Applied>,
    q: Q4,
    cmds: Vec<CommandIn>,
    dt: f64,
}

impl Chain {
    /// The chain of `scenario` with controller 1 = `law` active, the gate
    /// with `cbf` (None: filtering off), the disturbance of `seed`; the
    /// indices judge the run against where `reference` ends.
    pub fn new(
        scenario: &Scenario,
        law: Law,
        cbf: Option<CbfForm>,
        seed: u64,
        reference: &dyn Reference,
    ) -> Result<Self, ControlError> {
        let PlantStage { axis, indices } = make_plant(scenario, seed, reference)?;
        let dt = 1.0 / scenario.loop_.rate_hz;
        Ok(Self {
            q: axis.plant.measure(),
            axis,
            indices,
            observer: Observer::new(make_eso(scenario)?, dt),
            slots: vec![Slot::from(make_stage(scenario, law, 1, Phase::Active)?, 0)],
            gate: make_gate(scenario, cbf, false)?,
            applied: None,
            cmds: Vec::with_capacity(crate::gate::SCHEDULE + 2),
            dt,
        })
    }

    /// Room for `n` controller stages' commands a cycle (no allocation in
    /// [`Chain::cycle`] afterwards).
    pub fn reserve_commands(&mut self, n: usize) {
        self.cmds.reserve(n.saturating_sub(self.cmds.len()));
    }

    /// u_{k−1} as applied (zero before the first cycle).
    pub fn u_prev(&self) -> Input {
        self.applied.map_or(Input::zeros(), |a| a.u)
    }

    /// Run cycle k = the plant's current cycle.
    pub fn cycle(&mut self, reference: &dyn Reference) -> Cycle {
        let k = self.axis.plant.cycle();
        let t = k as f64 * self.dt;
        let x = self.axis.plant.state();
        let u_applied = self.u_prev();
        let est = self.observer.step(
            k,
            ObserverIn {
                q: self.q,
                u_applied,
            },
        );
        let r = reference.at(t);
        let in_charge = self.gate.active();
        let mut active = None;
        self.cmds.clear();
        for s in self.slots.iter_mut().filter(|s| s.runs_at(k)) {
            let input = ControllerIn {
                est: &est,
                r: &r,
                applied: self.applied,
            };
            let Some(o) = s.stage.step(k, input) else {
                continue;
            };
            if s.lost_at(k) {
                continue;
            }
            let id = s.stage.id();
            if id == in_charge {
                active = Some(o);
            }
            self.cmds.push(CommandIn {
                controller_id: id,
                seq: k,
                u: o.u,
                u_law: o.u_law,
                published_ns: 0,
            });
        }
        let decision = self.gate.step(
            k,
            SafetyIn {
                estimate: Some((k, est)),
                r,
                now_ns: 0,
                cmds: &self.cmds,
            },
        );
        self.q = self.axis.step(k, decision.u);
        self.indices.push(t, &x, &r);
        self.applied = Some(Applied {
            u: decision.u,
            active: if decision.fallback {
                0
            } else {
                decision.active
            },
        });
        Cycle {
            k,
            t,
            x,
            est,
            r,
            active,
            decision,
        }
    }
}
