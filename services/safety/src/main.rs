//! slosh-safety: the safety filter, the only publisher of Actuation.
//!
//! The decisions are `slosh_control::gate::Gate`'s (pure, stepped, tested in
//! slosh-control): per cycle k it takes the commands that answer Estimate{k}
//! and the newest estimate, vetoes what is non-finite, out of bounds, stale,
//! from a controller that is not the active one, or modified by the CBF, and
//! publishes the one Actuation{k} the plant applies (CBF-filtered command or
//! CBF-filtered fallback law, always finite and within the actuator bound).
//! This process only decides *when* cycle k is complete (cycle.rs).
//! `--swap-at ID@CYCLE` schedules the warm-up of a controller prepared
//! before the run (`slosh run --swap LAW@T`); Control SWAP starts one now
//! (a live `slosh swap`), CANCEL_SWAP drops one whose process died. Swaps,
//! alarms and silent controllers are reported as Status samples.

mod cycle;
mod decide;
mod filter;
mod ports;
#[cfg(test)]
mod tests;

use clap::Parser;
use slosh_control::cbf::parse_filter;
use slosh_control::stages::make_gate;
use slosh_control::CbfForm;
use slosh_node::args::{Common, Start};
use slosh_node::process::main_with;
use slosh_node::{runner, ProcError};
use slosh_wire::*;

use filter::Setup;

/// The safety filter process of the slosh stack.
#[derive(Parser)]
#[command(name = "slosh-safety", version, about)]
struct Args {
    #[command(flatten)]
    common: Common,
    /// CBF form: closed-form, qp or none.
    #[arg(long, default_value = "closed-form", value_parser = clap::builder::ValueParser::new(parse_filter))]
    cbf: std::option::Option<CbfForm>,
    /// Id of the controller whose commands are applied first.
    #[arg(long, default_value_t = 1)]
    active: u32,
    /// realtime (give up on a command at 70 % of the period) or lockstep
    /// (wait for commands; 500 ms give-up for a dead controller).
    #[arg(long, default_value = "realtime", value_parser = clap::builder::ValueParser::new(str::parse::<Mode>))]
    mode: Mode,
    /// Scheduled warm-up of controller ID from cycle CYCLE (repeatable).
    #[arg(long = "swap-at", value_parser = clap::builder::ValueParser::new(parse_swap_at))]
    swap_at: Vec<(u32, u64)>,
}

fn parse_swap_at(s: &str) -> Result<(u32, u64), String> {
    let (id, k) = s
        .split_once('@')
        .ok_or_else(|| format!("'{s}' is not ID@CYCLE"))?;
    let id: u32 = id
        .parse()
        .map_err(|_| format!("id '{id}' is not a number"))?;
    let k: u64 = k
        .parse()
        .map_err(|_| format!("cycle '{k}' is not a number"))?;
    if id == 0 {
        return Err("id 0 is the fallback".into());
    }
    Ok((id, k))
}

#[global_allocator]
static ALLOC: slosh_node::alloc::Counting = slosh_node::alloc::Counting;

fn main() {
    main_with("slosh-safety", || run(Args::parse()))
}

fn run(args: Args) -> Result<(), ProcError> {
    let Start { scenario, run, out } = args.common.start()?;
    let rate = scenario.loop_.rate_hz;
    let realtime = args.mode == Mode::Realtime;
    // The gate exactly as the in-process gated loop builds it.
    let mut gate =
        make_gate(&scenario, args.cbf, realtime).map_err(|e| ProcError::Input(e.to_string()))?;
    for &(id, k) in &args.swap_at {
        if !gate.schedule_swap(id, k) {
            return Err(ProcError::Input(format!(
                "--swap-at: at most {} scheduled swaps",
                slosh_control::gate::SCHEDULE
            )));
        }
    }
    let member = Member::join(&run, ProcessKind::Safety, 0)?;
    let set = Setup {
        form: args.cbf,
        active_first: args.active,
        out,
    };
    let filter = filter::prepare(&member, gate, rate, realtime, set)?;
    runner::run(&member, rate, filter.locked(), filter)
}
