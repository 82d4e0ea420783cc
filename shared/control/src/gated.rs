//! The in-process loop through the safety gate: scheduled live swaps and
//! controller kills, deterministic, in exactly the order of the stack's
//! processes, so `slosh run --mode lockstep --swap LAW@T` equals
//! `slosh sim --swap LAW@T` bit for bit.
//!
//! Each cycle is one [`Chain::cycle`], in the processes' order.
//!
//! While the active controller is lost the gate's fallback follows the
//! reference with LQR (on the observer's estimate; it brakes on a
//! propagated one).
//!
//! A swap to `law` at plan time T switches at cycle k_T = round(T·rate): the
//! new stage starts as a shadow at k_T − warmup + 1 and the gate's warm-up
//! is scheduled there. A kill of the active controller at K silences it from
//! cycle K on; the gate's fallback drives until the replacement (the same
//! law, started `restart_delay` cycles later, as the launcher's restart
//! policy does) has warmed up and taken over.

use slosh_model::{Input, Reference};
use slosh_scenario::Scenario;

use crate::cbf::CbfForm;
use crate::chain::{Chain, Slot};
use crate::gate::{SwapEvent, VetoCounts};
use crate::indices::IndicesSummary;
use crate::sim::run_steps;
use crate::stage::Phase;
use crate::stages::make_stage;
use crate::{ControlError, Law};

/// Something that happens to the controllers during a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoopEvent {
    /// Swap to `law` so that it is active from plan time `at` (s).
    Swap {
        /// The new law.
        law: Law,
        /// Plan time of the switch (s).
        at: f64,
    },
    /// The active controller dies at plan time `at` (s) and is restarted.
    Kill {
        /// Plan time of the kill (s).
        at: f64,
    },
    /// The active controller's commands of `cycles` cycles from plan time
    /// `at` are lost (a dropped sample, a preempted process; `--inject
    /// silent@K+N`): it keeps stepping, the gate's fallback drives meanwhile.
    Silent {
        /// Plan time of the first lost command (s).
        at: f64,
        /// Commands lost.
        cycles: u64,
    },
}

/// Cycles between a kill and the start of the replacement's warm-up (the
/// launcher's reaction plus a process start, as measured in the stack).
pub const RESTART_DELAY_CYCLES: u64 = 150;

/// Result of a gated run.
#[derive(Debug, Clone)]
pub struct GatedResult {
    /// Indices (final error, η̄ max, ISE...).
    pub indices: IndicesSummary,
    /// Every swap that ended.
    pub swaps: Vec<SwapEvent>,
    /// Vetoes per reason.
    pub vetoes: VetoCounts,
    /// Cycles the fallback drove.
    pub fallback_cycles: u64,
    /// Applied u of every cycle (the bit-for-bit record).
    pub u: Vec<Input>,
    /// Final plant state.
    pub x_final: slosh_model::State,
    /// Largest |Δu| between consecutive cycles at a switch cycle.
    pub max_du_at_switch: f64,
    /// The LMPC stages' solver record, summed (None without an LMPC).
    pub solver: Option<crate::SolverStats>,
}

/// The cycle at which a plan time falls.
pub fn cycle_of(t: f64, rate_hz: f64) -> u64 {
    (t * rate_hz).round().max(0.0) as u64
}

/// First cycle of the shadow warm-up for a switch at cycle `k_switch`
/// (the gate switches on the `warmup`-th good command).
pub fn warmup_start(k_switch: u64, warmup: u32) -> u64 {
    (k_switch + 1).saturating_sub(warmup.max(1) as u64)
}

/// Run the gated loop over the reference plus `loop.settle_s` with
/// controller 1 = `law` and the events in time order.
pub fn run(
    scenario: &Scenario,
    reference: &dyn Reference,
    law: Law,
    cbf: Option<CbfForm>,
    seed: u64,
    events: &[LoopEvent],
) -> Result<GatedResult, ControlError> {
    let rate = scenario.loop_.rate_hz;
    let n = run_steps(scenario, reference.duration()) as u64;
    let warmup = scenario.faults.swap_warmup_cycles.max(1);
    let mut chain = Chain::new(scenario, law, cbf, seed, reference)?;
    // Plan the stages: who runs from which cycle to which.
    let mut current = (1u32, law);
    let mut sorted: Vec<LoopEvent> = events.to_vec();
    sorted.sort_by(|a, b| at(a).total_cmp(&at(b)));
    let mut next_id = 2u32;
    for ev in &sorted {
        let (new_law, k_switch, kill_at) = match *ev {
            LoopEvent::Silent { at, cycles } => {
                let k = cycle_of(at, rate);
                if let Some(s) = slot_of(&mut chain, current.0) {
                    s.lost.push((k, k + cycles));
                }
                continue;
            }
            LoopEvent::Swap { law, at } => (law, cycle_of(at, rate), None),
            LoopEvent::Kill { at } => {
                let k = cycle_of(at, rate);
                (
                    current.1,
                    k + RESTART_DELAY_CYCLES + warmup as u64 - 1,
                    Some(k),
                )
            }
        };
        let id = next_id;
        next_id += 1;
        let from = warmup_start(k_switch, warmup);
        if let Some(s) = slot_of(&mut chain, current.0) {
            // The old one runs until the switch (or dies at the kill).
            s.until = kill_at.unwrap_or(k_switch + 1);
        }
        let stage = make_stage(scenario, new_law, id, Phase::Shadow)?;
        chain.slots.push(Slot::from(stage, from));
        chain.gate.schedule_swap(id, from);
        current = (id, new_law);
    }
    chain.reserve_commands(chain.slots.len());
    let mut us = Vec::with_capacity(n as usize);
    let mut max_du_at_switch: f64 = 0.0;
    for _ in 0..n {
        let u_prev = chain.u_prev();
        let c = chain.cycle(reference);
        let d = c.decision;
        if d.swap.is_some() {
            max_du_at_switch = max_du_at_switch.max((d.u - u_prev).norm());
        }
        us.push(d.u);
    }
    let x_final = chain.axis.plant.state();
    chain.indices.set_final(&x_final);
    let gate = &chain.gate;
    Ok(GatedResult {
        indices: chain.indices.summary(),
        swaps: gate.swaps.iter().copied().collect(),
        vetoes: gate.vetoes,
        fallback_cycles: gate.fallback_cycles,
        u: us,
        x_final,
        max_du_at_switch,
        solver: chain.slots.iter().fold(None, |acc, s| {
            crate::SolverStats::sum(acc, s.stage.solver_stats())
        }),
    })
}

/// The slot of controller `id`.
fn slot_of(chain: &mut Chain, id: u32) -> Option<&mut Slot> {
    chain.slots.iter_mut().find(|s| s.stage.id() == id)
}

fn at(e: &LoopEvent) -> f64 {
    match e {
        LoopEvent::Swap { at, .. } | LoopEvent::Kill { at } | LoopEvent::Silent { at, .. } => *at,
    }
}
