//! slosh-eso: the extended state observer process.
//!
//! Sleeps on the Measurement listener (a silence longer than the plant's
//! watchdog is counted); for every Measurement{k} it runs
//! `est_k = eso.step(dt, q_k, u_{k−1})` with the observer built (and reset
//! to q_0) by `stages::make_eso`, as the in-process loops build it, and
//! publishes Estimate{k}.
//!
//! `--restart` (a lost observer replaced mid-run, prepared off the chain):
//! it takes the dead one's Estimate slot, locks its memory, starts from the
//! first live measurement moving with the plan's velocity and runs on
//! `faults.swap_warmup_cycles` consecutive measurements without publishing;
//! then READY (the launcher gives it the chain's placement) and it
//! publishes from the next one.

use std::time::Duration;

use clap::Parser;
use slosh_control::stages::make_eso;
use slosh_model::{Input, Reference, Q4};
use slosh_node::args::{Common, Start};
use slosh_node::clock::now_ns;
use slosh_node::clock::prepare_realtime;
use slosh_node::plans::PlanFeed;
use slosh_node::process::{main_with, ready_realtime, wait_start, Heartbeat};
use slosh_node::stats::Latency;
use slosh_node::wait::Wait;
use slosh_node::{report, ProcError};
use slosh_wire::*;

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

/// The Estimate service allows one publisher: a restart waits until the
/// dead observer's port has been removed (dead-node cleanup), at most 2 s.
fn take_estimate_slot(member: &Member) -> Result<Pub<Estimate>, ProcError> {
    let t0 = std::time::Instant::now();
    loop {
        match member.stack().publisher::<Estimate>() {
            Ok(p) => return Ok(p),
            Err(e) if t0.elapsed() > Duration::from_secs(2) => {
                return Err(ProcError::Failed(format!(
                    "the lost observer's Estimate slot is still taken: {e}"
                )))
            }
            Err(_) => {
                member.stack().remove_dead_nodes();
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
}

fn run(args: Args) -> Result<(), ProcError> {
    let Start { scenario, run, out } = args.common.start()?;
    // The stage exactly as the in-process loop builds it (reset to q_0).
    let mut eso = make_eso(&scenario).map_err(|e| ProcError::Input(e.to_string()))?;
    let dt = 1.0 / scenario.loop_.rate_hz;

    let member = Member::join(&run, ProcessKind::Eso, 0)?;
    let meas = member.stack().subscriber::<Measurement>()?;
    let est_pub = if args.restart {
        take_estimate_slot(&member)?
    } else {
        member.stack().publisher::<Estimate>()?
    };
    // Restart: the plan's velocity at the first measurement, and the
    // cycles still to warm up before the first estimate is published.
    let (locked, mut plan, mut warm) = if args.restart {
        let traj_sub = member.stack().subscriber_quiet::<TrajectorySample>()?;
        let traj = PlanFeed::wait(&member, traj_sub, Duration::from_secs(60))?;
        let locked = prepare_realtime();
        let warm = scenario.faults.swap_warmup_cycles.max(1);
        (locked, Some(traj), warm)
    } else {
        let locked = ready_realtime(&member);
        wait_start(&member)?;
        (locked, None, 0)
    };

    // No measurement for this long = the plant is silent (counted).
    let silence_ns =
        ((scenario.faults.observer_timeout_cycles.max(1) as f64 * dt).max(0.05) * 1e9) as u64;
    let mut wait = Wait::new()?;
    let on_meas = wait.on(&meas)?;
    let on_ctl = wait.on(member.control())?;

    let mut heartbeat = Heartbeat::new(scenario.loop_.rate_hz, locked.is_ok());
    let mut compute = Latency::new();
    let (mut cycles, mut last_seq, mut silent, mut skipped) = (0u64, None::<u64>, 0u64, 0u64);
    let mut started = false;
    let mut last_meas_ns = now_ns();
    // The loop's sends then allocate nothing (slosh_wire::variant).
    est_pub.warm();
    meas.warm();
    member.warm();
    let alloc0 = slosh_node::alloc::allocations();
    loop {
        let woke = wait.until(Some(last_meas_ns + silence_ns))?;
        if woke.stop || (woke.has(on_ctl) && member.stop_requested()) {
            break;
        }
        if woke.timed_out() {
            if started {
                silent += 1;
            }
            last_meas_ns = now_ns();
            continue;
        }
        if !woke.has(on_meas) {
            continue;
        }
        meas.clear_events();
        while let Some(m) = meas.next() {
            let recv = now_ns();
            last_meas_ns = recv;
            let q = Q4::new(m.q[0], m.q[1], m.q[2], m.q[3]);
            started = true;
            if let Some(traj) = &mut plan {
                // Warming up: (re)start on any gap, publish nothing.
                if last_seq.is_none_or(|l| m.seq != l + 1) {
                    traj.poll(m.t);
                    let dq = traj.schedule().at(m.t).dq;
                    eso.reset_moving(q, dq);
                    warm = scenario.faults.swap_warmup_cycles.max(1);
                } else {
                    eso.step(dt, q, Input::new(m.u_applied[0], m.u_applied[1]));
                    warm -= 1;
                }
                last_seq = Some(m.seq);
                if warm == 0 {
                    plan = None;
                    member.report(Status {
                        state: status_state::READY,
                        memory_locked: locked.is_ok() as u32,
                        ..Default::default()
                    });
                }
                continue;
            }
            if let Some(l) = last_seq {
                skipped += m.seq.saturating_sub(l + 1);
            }
            let e = eso.step(dt, q, Input::new(m.u_applied[0], m.u_applied[1]));
            let mut chain = m.chain;
            chain.e_recv = recv;
            chain.e_pub = now_ns();
            est_pub
                .send(Estimate {
                    seq: m.seq,
                    t: m.t,
                    q1: e.q1.into(),
                    q2: e.q2.into(),
                    q3: e.q3.into(),
                    chain,
                })
                .map_err(|err| ProcError::Failed(format!("estimate {}: {err}", m.seq)))?;
            compute.record_span(recv, chain.e_pub);
            cycles += 1;
            heartbeat.beat(&member, cycles, m.seq, &compute);
            last_seq = Some(m.seq);
        }
    }
    let loop_allocations = slosh_node::alloc::allocations() - alloc0;
    compute.save_hgrm(&out.join("eso_compute.hgrm"));
    report::write(
        &out,
        report::file::ESO,
        &report::EsoReport {
            header: report::Header::this("eso"),
            memory: report::MemoryLock::from_outcome(&locked),
            cycles,
            loop_allocations,
            skipped_measurements: skipped,
            plant_silent_events: silent,
            restart: args.restart,
            compute_us: compute.summary(),
        },
    )?;
    member.status(status_state::EXITED, cycles, last_seq.unwrap_or(0));
    Ok(())
}
