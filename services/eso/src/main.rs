//! slosh-eso: the extended state observer process.
//!
//! Sleeps on the Measurement listener (a silence longer than the plant's
//! watchdog is counted); for every Measurement{k} it runs
//! `est_k = eso.step(dt, q_k, u_{k−1})` with the observer stage built (and
//! reset to q_0) by `stages::make_observer`, as the in-process loops build it, and
//! publishes Estimate{k}.
//!
//! `--restart` (a lost observer replaced mid-run, prepared off the chain):
//! it takes the dead one's Estimate slot, locks its memory, starts from the
//! first live measurement moving with the plan's velocity and runs on
//! `faults.swap_warmup_cycles` consecutive measurements without publishing;
//! then READY (the launcher gives it the chain's placement) and it
//! publishes from the next one.

mod observer;

use std::time::Duration;

use clap::Parser;
use slosh_control::stages::make_observer;
use slosh_node::args::{Common, Start};
use slosh_node::clock::prepare_realtime;
use slosh_node::plans::PlanFeed;
use slosh_node::process::{main_with, ready_realtime, wait_start};
use slosh_node::{runner, ProcError};
use slosh_wire::*;

use observer::{Observer, Ports, Warmup};

/// The observer process of the slosh stack.
#[derive(Parser)]
#[command(name = "slosh-eso", version, about)]
struct Args {
    #[command(flatten)]
    common: Common,
    /// Replace a lost observer during the run (warm up, then publish).
    #[arg(long)]
    restart: bool,
}

#[global_allocator]
static ALLOC: slosh_node::alloc::Counting = slosh_node::alloc::Counting;

fn main() {
    main_with("slosh-eso", || run(Args::parse()))
}

fn run(args: Args) -> Result<(), ProcError> {
    let Start { scenario, run, out } = args.common.start()?;
    // The stage exactly as the in-process loop builds it (reset to q_0).
    let eso = make_observer(&scenario).map_err(|e| ProcError::Input(e.to_string()))?;
    let member = Member::join(&run, ProcessKind::Eso, 0)?;
    let meas = member.stack().subscriber::<Measurement>()?;
    let est_pub = if args.restart {
        observer::take_estimate_slot(&member)?
    } else {
        member.stack().publisher::<Estimate>()?
    };
    let (locked, warmup) = if args.restart {
        let traj_sub = member.stack().subscriber_quiet::<TrajectorySample>()?;
        let plan = PlanFeed::wait(&member, traj_sub, Duration::from_secs(60))?;
        let locked = prepare_realtime();
        let cycles = scenario.faults.swap_warmup_cycles.max(1);
        (
            locked,
            Some(Warmup {
                plan,
                left: cycles,
                cycles,
            }),
        )
    } else {
        let locked = ready_realtime(&member);
        wait_start(&member)?;
        (locked, None)
    };
    let is_locked = locked.is_ok();
    let io = Ports {
        member: &member,
        meas,
        est_pub,
        out,
    };
    let stage = Observer::new(io, eso, &scenario, warmup, locked);
    runner::run(&member, scenario.loop_.rate_hz, is_locked, stage)
}
