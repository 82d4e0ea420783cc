//! The loop's three stage computations on a [`Frame`], built by the same
//! constructors as the stack's processes (`slosh_control::stages`): the
//! benchmark moves real work, not empty messages.

use slosh_control::cbf::CbfForm;
use slosh_control::chain::{ControllerIn, Observer, ObserverIn, SafetyIn, Stage as _};
use slosh_control::gate::{CommandIn, Gate};
use slosh_control::stage::{Applied, ControllerStage, Phase};
use slosh_control::stages::{make_gate, make_observer, make_stage};
use slosh_control::Law;
use slosh_model::{Input, Reference, Q4};
use slosh_reference::Trajectory;
use slosh_scenario::Scenario;
use slosh_wire::{Actuation, Command, Estimate, NO_ACTUATION};

use super::frame::Frame;

/// Which stage a process (or an in-process call) runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Role {
    /// The extended state observer.
    Eso,
    /// The control law (TSMC by default).
    Controller,
    /// The CBF safety filter and gate.
    Safety,
}

impl Role {
    /// The three stages in chain order.
    pub const CHAIN: [Role; 3] = [Role::Eso, Role::Controller, Role::Safety];

    /// Name used for sockets and processes.
    pub fn name(self) -> &'static str {
        match self {
            Role::Eso => "eso",
            Role::Controller => "controller",
            Role::Safety => "safety",
        }
    }
}

/// What a stage needs to be (re)built.
#[derive(Clone)]
pub struct Setup {
    /// The scenario.
    pub scenario: Scenario,
    /// The move's reference.
    pub reference: Box<Trajectory>,
    /// Controller law.
    pub law: Law,
    /// CBF form.
    pub cbf: CbfForm,
}

impl Setup {
    /// Load and plan `scenario` (every process plans it itself: the same
    /// deterministic plan everywhere, no file to pass around).
    pub fn plan(path: &std::path::Path, law: Law, cbf: CbfForm) -> Result<Self, String> {
        let scenario = Scenario::load(path).map_err(|e| e.to_string())?;
        let plan = slosh_plan::plan_scenario(&scenario).map_err(|e| e.to_string())?;
        Ok(Self {
            scenario,
            reference: plan.trajectory,
            law,
            cbf,
        })
    }

    /// Loop period (s).
    pub fn dt(&self) -> f64 {
        1.0 / self.scenario.loop_.rate_hz
    }
}

/// One stage, ready to step.
pub enum Stage {
    /// Observer.
    Eso(Box<Observer>),
    /// Controller.
    Controller(Box<ControllerStage>),
    /// Safety filter.
    Safety(Box<Gate>),
}

impl Stage {
    /// A fresh stage of `role` at the start of the move.
    pub fn new(role: Role, s: &Setup) -> Result<Self, String> {
        let e = |e: slosh_control::ControlError| e.to_string();
        Ok(match role {
            Role::Eso => Stage::Eso(Box::new(make_observer(&s.scenario).map_err(e)?)),
            Role::Controller => Stage::Controller(Box::new(
                make_stage(&s.scenario, s.law, 1, Phase::Active).map_err(e)?,
            )),
            Role::Safety => Stage::Safety(Box::new(
                // Without the wall-clock age check: the benchmark's result is
                // then the same on every transport (tests/cli.rs compares).
                make_gate(&s.scenario, Some(s.cbf), false).map_err(e)?,
            )),
        })
    }

    /// Fill this stage's part of `f` (cycle `f.seq`, received at
    /// `recv_ns`) and stamp it.
    pub fn step(&mut self, f: &mut Frame, s: &Setup, recv_ns: u64) {
        let now_ns = recv_ns;
        let k = f.seq;
        let t = f.m.t;
        match self {
            Stage::Eso(eso) => {
                let m = &f.m;
                let q = Q4::new(m.q[0], m.q[1], m.q[2], m.q[3]);
                let u_applied = Input::new(m.u_applied[0], m.u_applied[1]);
                let e = eso.step(k, ObserverIn { q, u_applied });
                f.e = Estimate {
                    seq: k,
                    t,
                    q1: e.q1.into(),
                    q2: e.q2.into(),
                    q3: e.q3.into(),
                    chain: f.m.chain,
                };
                f.e.chain.e_recv = recv_ns;
                f.e.chain.e_pub = slosh_node::clock::now_ns();
            }
            Stage::Controller(stage) => {
                let est = estimate_of(&f.e);
                // `f.a` still holds the previous cycle's actuation.
                let applied = (k > 0).then(|| Applied {
                    u: Input::new(f.a.u[0], f.a.u[1]),
                    active: f.a.active_controller,
                });
                let r = s.reference.at(t);
                let input = ControllerIn {
                    est: &est,
                    r: &r,
                    applied,
                };
                let (u, u_law) = match stage.step(k, input) {
                    Some(o) => (o.u, o.u_law),
                    None => (Input::zeros(), Input::zeros()),
                };
                f.c = Command {
                    seq: k,
                    t,
                    controller_id: 1,
                    law: s.law.code(),
                    u: [u[0], u[1]],
                    u_law: [u_law[0], u_law[1]],
                    applied_seq: NO_ACTUATION,
                    chain: f.e.chain,
                };
                f.c.chain.c_recv = recv_ns;
                f.c.chain.c_pub = slosh_node::clock::now_ns();
            }
            Stage::Safety(gate) => {
                let cmd = CommandIn {
                    controller_id: f.c.controller_id,
                    seq: k,
                    u: Input::new(f.c.u[0], f.c.u[1]),
                    u_law: Input::new(f.c.u_law[0], f.c.u_law[1]),
                    published_ns: f.c.chain.c_pub,
                };
                let d = gate.step(
                    k,
                    SafetyIn {
                        estimate: Some((k, estimate_of(&f.e))),
                        r: s.reference.at(t),
                        now_ns,
                        cmds: &[cmd],
                    },
                );
                f.a = Actuation {
                    seq: k,
                    t,
                    u: [d.u[0], d.u[1]],
                    u_nominal: f.c.u,
                    h: d.h,
                    flags: 0,
                    active_controller: if d.fallback { 0 } else { d.active },
                    chain: f.c.chain,
                    basis: slosh_node::convert::basis_of(&d, &[cmd], Some(k)),
                };
                f.a.chain.a_recv = recv_ns;
                f.a.chain.a_pub = slosh_node::clock::now_ns();
            }
        }
    }
}

fn estimate_of(e: &Estimate) -> slosh_control::eso::Estimate {
    slosh_control::eso::Estimate {
        q1: Q4::from(e.q1),
        q2: Q4::from(e.q2),
        q3: Q4::from(e.q3),
    }
}

/// The three stages in one process (the in-process transport).
pub struct Chain {
    stages: Vec<Stage>,
}

impl Chain {
    /// Fresh stages at the start of the move.
    pub fn new(s: &Setup) -> Result<Self, String> {
        Ok(Self {
            stages: Role::CHAIN
                .iter()
                .map(|&r| Stage::new(r, s))
                .collect::<Result<_, _>>()?,
        })
    }

    /// All three stages, in order.
    pub fn step(&mut self, f: &mut Frame, s: &Setup) {
        for st in &mut self.stages {
            st.step(f, s, slosh_node::clock::now_ns());
        }
    }
}
