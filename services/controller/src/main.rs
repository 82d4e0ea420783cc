//! slosh-controller: one tracking law as a process.
//!
//! Gets the planner's trajectory (history sample, read in place from shared
//! memory), then sleeps on the Estimate listener; for Estimate{k} it
//! evaluates the reference at t_k, steps its stage and publishes Command{k}
//! tagged with its `--id`. The law runs inside
//! `slosh_control::stage::ControllerStage`, exactly as the in-process loop
//! runs it: active, or a shadow warming up for a live swap (it sends
//! u_{k−1}, the newest Actuation, until the safety filter names it active,
//! then starts bumplessly).
//!
//! Start-up is prepared off the real-time path (`tracking::prepare`).
//! `--shadow`: started into a running stack (live swap, restart): no START
//! to wait for.
//! `--from-cycle K`: prepared before the run for a swap scheduled at a
//! cycle; estimates before K are ignored (deterministic in lockstep).
//! `--inject KIND@CYCLE[+N]` (repeatable; KIND nan, huge, stale, silent, spin):
//! from cycle CYCLE (for N cycles, default to the end) the command is NaN,
//! 1e6 m/s², carries the previous cycle's seq, or is not sent at all.

mod faults;
mod tracking;

use std::path::PathBuf;

use clap::Parser;
use slosh_control::Law;
use slosh_node::args::{Common, Start};
use slosh_node::process::main_with;
use slosh_node::{runner, ProcError};
use slosh_scenario::Inject;
use slosh_wire::*;

use tracking::How;

/// A controller process of the slosh stack.
#[derive(Parser)]
#[command(name = "slosh-controller", version, about)]
struct Args {
    #[command(flatten)]
    common: Common,
    /// Tracking law: tsmc, smc, lqr or lmpc.
    #[arg(long, default_value = "tsmc")]
    law: Law,
    /// Controller id carried in its commands (1..).
    #[arg(long, default_value_t = 1)]
    id: u32,
    /// Started into a running stack (live swap, restart): no START, shadow first.
    #[arg(long)]
    shadow: bool,
    /// Prepared before the run for a scheduled swap: shadow from cycle K
    /// (estimates before it are ignored).
    #[arg(long)]
    from_cycle: Option<u64>,
    /// Fault injection KIND@CYCLE[+N] (KIND: nan, huge, stale, silent, spin); repeatable.
    #[arg(long = "inject", value_parser = clap::builder::ValueParser::new(parse_inject))]
    inject: Vec<Inject>,
    /// Controller gains TOML (the [controller] table of a scenario, e.g.
    /// `[tsmc] ...`), replacing the scenario's.
    #[arg(long)]
    gains: Option<PathBuf>,
}

fn parse_inject(s: &str) -> Result<Inject, String> {
    Inject::parse(s)
}

#[global_allocator]
static ALLOC: slosh_node::alloc::Counting = slosh_node::alloc::Counting;

fn main() {
    main_with("slosh-controller", || run(Args::parse()))
}

fn run(args: Args) -> Result<(), ProcError> {
    if args.id == 0 {
        return Err(ProcError::Input(
            "--id: must be >= 1 (0 means the fallback)".into(),
        ));
    }
    let Start {
        mut scenario,
        run,
        out,
    } = args.common.start()?;
    if let Some(g) = &args.gains {
        scenario.controller = slosh_scenario::Controllers::load(g)
            .map_err(|e| ProcError::Input(format!("--gains: {e}")))?;
    }
    let member = Member::join(&run, ProcessKind::Controller, args.id)?;
    let how = How {
        law: args.law,
        id: args.id,
        live: args.shadow,
        from_cycle: args.from_cycle,
        inject: args.inject,
    };
    let tracker = tracking::prepare(&member, &scenario, how, out)?;
    runner::run(&member, scenario.loop_.rate_hz, tracker.locked(), tracker)
}
