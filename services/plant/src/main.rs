//! slosh-plant: the plant / servo bridge process. It owns the clock.
//!
//! Each period k it samples the bridge, stamps and publishes Measurement{k}
//! (with the input applied over the previous period), waits (epoll on the
//! Actuation listener) for Actuation{k}, applies it over [t_k, t_{k+1}], and
//! records the end-to-end latency, every hop and the deadline misses.
//!
//! * realtime: period k starts at the absolute CLOCK_MONOTONIC instant
//!   t0 + k·T (clock_nanosleep TIMER_ABSTIME, optional final spin);
//!   Actuation{k} is needed before period k+1 starts, else it is a deadline
//!   miss and the previous input is held. After `faults.safety_timeout_cycles`
//!   misses in a row (the safety filter is silent) the bridge runs its own
//!   safe stop ([`slosh_bridge::SafeStop`], a ZV-shaped deceleration to rest
//!   tuned to ω1, ζ1, within u_max, then a slow hold) and stays in it, as
//!   after a fault the bridge latched; it tells the launcher which (the
//!   launcher's `stop` policy brakes through the safety filter instead,
//!   BRAKE). If the plant itself wakes more than a period late (the machine
//!   lost the CPU), the schedule is re-phased instead of running the lost
//!   periods back to back.
//! * lockstep: the next period starts as soon as Actuation{k} arrived; same
//!   scenario and seed give the same trajectory as `slosh sim`.

mod bridge;
mod period;
mod stats;
mod wait;

use clap::Parser;
use slosh_bridge::BridgeKind;
use slosh_node::args::{Common, Start};
use slosh_node::process::main_with;
use slosh_node::ProcError;
use slosh_wire::*;

/// The plant / servo bridge process of the slosh stack.
#[derive(Parser)]
#[command(name = "slosh-plant", version, about)]
struct Args {
    #[command(flatten)]
    common: Common,
    /// realtime or lockstep.
    #[arg(long, default_value = "realtime", value_parser = clap::builder::ValueParser::new(str::parse::<Mode>))]
    mode: Mode,
    /// Disturbance seed (default: the scenario's disturbance.seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Sleep to this many µs before each deadline, then spin (0 = sleep only).
    #[arg(long, default_value_t = 0)]
    spin_us: u64,
    /// Write every cycle's state and input to <out>/plant_rows.json.
    #[arg(long)]
    record: bool,
    /// Lockstep: fail when Actuation{k} has not arrived after this many s.
    #[arg(long, default_value_t = 10.0)]
    watchdog_s: f64,
    /// Lockstep with the flight recorder: never run more than
    /// `RECORDER_LAG` cycles ahead of what it has drained, so a lockstep
    /// log is loss-free however slow the recorder's core is.
    #[arg(long)]
    paced_by_recorder: bool,
    /// What drives the axes (the launch profile's `[bridge] kind`).
    #[arg(long, default_value = "sim", value_parser = clap::builder::ValueParser::new(str::parse::<BridgeKind>))]
    bridge: BridgeKind,
    /// The launch profile whose `[bridge.ethercat]` configures the drive.
    #[arg(long)]
    bridge_profile: Option<std::path::PathBuf>,
}

#[global_allocator]
static ALLOC: slosh_node::alloc::Counting = slosh_node::alloc::Counting;

fn main() {
    main_with("slosh-plant", || run(Args::parse()))
}

fn run(args: Args) -> Result<(), ProcError> {
    let Start { scenario, run, out } = args.common.start()?;
    let member = Member::join(&run, ProcessKind::Plant, 0)?;
    period::Plant::prepare(&member, &args, scenario, out)?.run()
}
