//! slosh-safety: the safety filter, the only publisher of Actuation.
//!
//! The decisions are `slosh_control::gate::Gate`'s (pure, stepped, tested in
//! slosh-control): per cycle k it takes the commands that answer Estimate{k}
//! and the newest estimate, vetoes what is non-finite, out of bounds, stale,
//! from a controller that is not the active one, or modified by the CBF, and
//! publishes the one Actuation{k} the plant applies (CBF-filtered command or
//! CBF-filtered fallback law, always finite and within the actuator bound).
//! This process only decides *when* cycle k is complete:
//!
//! * the active controller's Command{k} arrived and, during a swap, the
//!   shadow's Command{k} too (realtime: the shadow gets at most 20 % of a
//!   period more than the active one; a later shadow command counts as
//!   missing for its warm-up, the chain does not wait for it); or
//! * give-up: realtime at 70 % of the period after the plant published
//!   Measurement{k} (the plant needs Actuation{k} by the next period); in
//!   lockstep 500 ms after the cycle was first seen (a dead controller),
//!   for the shadow as for the active one (deterministic swaps).
//!
//! `--swap-at ID@CYCLE` schedules the warm-up of a controller prepared
//! before the run (`slosh run --swap LAW@T`); Control SWAP starts one now
//! (a live `slosh swap`), CANCEL_SWAP drops one whose process died.
//!
//! Cycle k is learnt from the commands, or from the Measurement (quiet
//! subscriber) when no command comes (controller or observer dead). Swaps,
//! alarms and silent controllers are reported to the launcher as Status
//! samples; everything is logged in safety.json.

mod cycle;
mod decide;
mod ports;
#[cfg(test)]
mod tests;

use std::time::Duration;

use clap::Parser;
use slosh_control::cbf::parse_filter;
use slosh_control::stages::make_gate;
use slosh_control::CbfForm;
use slosh_node::args::{Common, Start};
use slosh_node::clock::now_ns;
use slosh_node::plans::PlanFeed;
use slosh_node::process::{main_with, ready_realtime, wait_start, Heartbeat};
use slosh_node::wait::Wait;
use slosh_node::{report, ProcError};
use slosh_wire::*;

use cycle::{Collector, Timing};
use decide::Fx;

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
    let form = args.cbf;
    let rate = scenario.loop_.rate_hz;
    let period_ns = (1e9 / rate).round() as u64;
    let realtime = args.mode == Mode::Realtime;
    // The gate exactly as the in-process gated loop builds it.
    let mut gate =
        make_gate(&scenario, form, realtime).map_err(|e| ProcError::Input(e.to_string()))?;
    for &(id, k) in &args.swap_at {
        if !gate.schedule_swap(id, k) {
            return Err(ProcError::Input(format!(
                "--swap-at: at most {} scheduled swaps",
                slosh_control::gate::SCHEDULE
            )));
        }
    }

    let member = Member::join(&run, ProcessKind::Safety, 0)?;
    let cmd_sub = member.stack().subscriber::<Command>()?;
    let est_sub = member.stack().subscriber_quiet::<Estimate>()?;
    let meas_sub = member.stack().subscriber_quiet::<Measurement>()?;
    // Taking the one publisher slot of Actuation: a second filter (or any
    // other would-be driver of the plant) fails here, and if one holds the
    // slot already, this filter refuses to start.
    let act_pub = member.stack().publisher::<Actuation>()?;
    // The fallback tracks the plan while a replacement controller comes.
    let traj_sub = member.stack().subscriber_quiet::<TrajectorySample>()?;
    let plans = PlanFeed::wait(&member, traj_sub, Duration::from_secs(300))?;
    let locked = ready_realtime(&member);
    let _start = wait_start(&member)?;

    let mut wait = Wait::new()?;
    let on_cmd = wait.on(&cmd_sub)?;
    let on_ctl = wait.on(member.control())?;

    let timing = Timing::new(period_ns, realtime);
    let mut heartbeat = Heartbeat::new(rate, locked.is_ok());
    // The loop's sends then allocate nothing (slosh_wire::variant).
    act_pub.warm();
    cmd_sub.warm();
    est_sub.warm();
    meas_sub.warm();
    member.warm();
    let io = ports::Shm {
        member: &member,
        est_sub,
        act_pub,
        plans,
    };
    let mut fx = Fx::new(gate, io, 1.0 / rate);
    let mut cycles = Collector::default();
    let mut stop = false;
    let mut inbox: [Command; 16] = [Command::default(); 16];
    let alloc0 = slosh_node::alloc::allocations();

    while !stop {
        // Wakes on a command, a Control sample or the give-up instant.
        let woke = wait.until(Some(cycles.next_wake(&timing, now_ns())))?;
        if woke.stop {
            break;
        }
        let mut got = 0usize;
        if woke.has(on_cmd) {
            cmd_sub.clear_events();
            while let Some(c) = cmd_sub.next() {
                if got < inbox.len() {
                    inbox[got] = c;
                    got += 1;
                }
            }
        }
        if woke.has(on_ctl) {
            while let Some(c) = member.next_control() {
                stop |= fx.on_control(&c, cycles.next_k());
            }
        }
        if stop {
            break;
        }
        let now = now_ns();
        cycles.intake(&mut fx, &inbox[..got], now)?;
        cycles.learn(meas_sub.latest(), now);
        if let Some(k) = cycles.decide_if_due(&mut fx, &timing, now)? {
            heartbeat.beat(&member, fx.n.cycles, k, &fx.compute);
        }
    }
    let loop_allocations = slosh_node::alloc::allocations() - alloc0;
    let plans = (&fx.io.plans).into();
    let result = fx.report(form, args.active, &locked, loop_allocations, plans);
    report::write(&out, report::file::SAFETY, &result)?;
    fx.compute.save_hgrm(&out.join("safety_compute.hgrm"));
    member.status(
        status_state::EXITED,
        fx.n.cycles,
        cycles.last_decided().unwrap_or(0),
    );
    Ok(())
}
