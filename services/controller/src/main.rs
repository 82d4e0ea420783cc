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
//! Start-up is prepared off the real-time path (the launcher spawns it at
//! normal priority on the core that does not carry the chain): join, load
//! the trajectory, build the law, dry-run a copy of it on the reference (its
//! compute p99 for the launcher's CPU budget; it also touches the memory
//! the law uses), lock and pre-fault memory, then READY. `--shadow`: started
//! into a running stack (live swap, restart): no START to wait for.
//! `--from-cycle K`: prepared before the run for a swap scheduled at a
//! cycle; estimates before K are ignored (deterministic in lockstep).
//! `--inject KIND@CYCLE[+N]` (repeatable; KIND nan, huge, stale, silent, spin):
//! from cycle CYCLE (for N cycles, default to the end) the command is NaN,
//! 1e6 m/s², carries the previous cycle's seq, or is not sent at all.

use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use slosh_control::stage::{Applied, Phase};
use slosh_control::stages::make_stage;
use slosh_control::Law;
use slosh_model::{Input, Reference};
use slosh_node::args::{Common, Start};
use slosh_node::clock::{now_ns, prepare_realtime};
use slosh_node::convert::estimate_of;
use slosh_node::plans::PlanFeed;
use slosh_node::process::{main_with, wait_start, Heartbeat};
use slosh_node::stats::Latency;
use slosh_node::wait::Wait;
use slosh_node::{report, ProcError};
use slosh_scenario::{Fault, Inject};
use slosh_wire::*;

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

mod faults;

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
    let dt = 1.0 / scenario.loop_.rate_hz;
    let law = args.law.code();
    let shadow = args.shadow || args.from_cycle.is_some();
    let from_cycle = args.from_cycle.unwrap_or(0);

    let member = Member::join(&run, ProcessKind::Controller, args.id)?;
    let est_sub = member.stack().subscriber::<Estimate>()?;
    let cmd_pub = member.stack().publisher::<Command>()?;
    let traj_sub = member.stack().subscriber_quiet::<TrajectorySample>()?;
    // u_{k−1} and who produced it: a shadow's command and its bumpless start.
    let act_sub = member.stack().subscriber_quiet::<Actuation>()?;
    let mut plans = PlanFeed::wait(&member, traj_sub, Duration::from_secs(300))?;
    let build = |phase| {
        make_stage(&scenario, args.law, args.id, phase)
            .map_err(|e| ProcError::Input(format!("controller {}: {e}", args.law)))
    };
    let mut stage = build(if shadow { Phase::Shadow } else { Phase::Active })?;
    let dry_p99 = faults::dry_run(build(Phase::Active)?, plans.schedule(), dt);
    let locked = prepare_realtime();
    if let Err(e) = &locked {
        tracing::warn!("slosh-controller: {e} (memory not locked)");
    }
    let ready = Status {
        state: status_state::READY,
        id: args.id,
        memory_locked: locked.is_ok() as u32,
        compute_p99_ns: dry_p99,
        ..Default::default()
    };
    member.report(ready);
    if !args.shadow {
        wait_start(&member)?;
    }
    let mut last_act: Option<Applied> = None;
    let mut last_act_seq = NO_ACTUATION;
    let mut heartbeat = Heartbeat::new(scenario.loop_.rate_hz, locked.is_ok());
    let mut injected = 0u64;
    // The first commands (the bumpless start, reported in the JSON).
    let mut first_u = [[f64::NAN; 2]; 4];

    let mut wait = Wait::new()?;
    let on_est = wait.on(&est_sub)?;
    let on_ctl = wait.on(member.control())?;

    let mut compute = Latency::new();
    let (mut cycles, mut last_seq, mut skipped) = (0u64, None::<u64>, 0u64);
    // The loop's sends then allocate nothing (slosh_wire::variant).
    cmd_pub.warm();
    est_sub.warm();
    act_sub.warm();
    member.warm();
    let alloc0 = slosh_node::alloc::allocations();
    loop {
        let woke = wait.until(None)?;
        if woke.stop || (woke.has(on_ctl) && member.stop_requested()) {
            break;
        }
        if !woke.has(on_est) {
            continue;
        }
        est_sub.clear_events();
        // A controller that fell behind computes for the newest estimate only.
        let Some(e) = est_sub.latest().filter(|e| e.seq >= from_cycle) else {
            continue;
        };
        let recv = now_ns();
        if let Some(l) = last_seq {
            skipped += e.seq.saturating_sub(l + 1);
        }
        // Only a shadow uses u_{k−1} (the active stage ignores it).
        let was_shadow = stage.phase() == Phase::Shadow;
        let newest = match stage.phase() {
            Phase::Shadow => act_sub.latest(),
            Phase::Active => None,
        };
        if let Some(a) = newest {
            last_act = Some(Applied {
                u: Input::new(a.u[0], a.u[1]),
                active: a.active_controller,
            });
            last_act_seq = a.seq;
        }
        let est = estimate_of(&e);
        let t = e.seq as f64 * dt;
        plans.poll(t);
        let r = plans.schedule().at(t);
        // A shadow with no Actuation seen yet has nothing to be bumpless
        // to: it sends nothing.
        let Some(o) = stage.step(&est, &r, dt, last_act) else {
            continue;
        };
        let fault = Inject::at(&args.inject, e.seq);
        let (u, u_law, seq) = faults::corrupt(fault, o.u, o.u_law, e.seq);
        injected += fault.is_some() as u64;
        if (cycles as usize) < first_u.len() {
            first_u[cycles as usize] = [u.x, u.y];
        }
        cycles += 1;
        last_seq = Some(e.seq);
        heartbeat.beat(&member, cycles, e.seq, &compute);
        match fault {
            Some(Fault::Silent) => continue,
            Some(Fault::Spin) => loop {
                std::hint::spin_loop();
            },
            _ => {}
        }
        let mut chain = e.chain;
        chain.c_recv = recv;
        chain.c_pub = now_ns();
        cmd_pub
            .send(Command {
                seq,
                t,
                controller_id: args.id,
                law,
                u: [u.x, u.y],
                u_law: [u_law.x, u_law.y],
                applied_seq: if was_shadow {
                    last_act_seq
                } else {
                    NO_ACTUATION
                },
                chain,
            })
            .map_err(|err| ProcError::Failed(format!("command {}: {err}", e.seq)))?;
        compute.record_span(recv, chain.c_pub);
    }
    let loop_allocations = slosh_node::alloc::allocations() - alloc0;
    report::write(
        &out,
        &report::file::controller(args.id),
        &report::ControllerReport {
            header: report::Header::this("controller"),
            memory: report::MemoryLock::from_outcome(&locked),
            law: args.law.name().into(),
            id: args.id,
            cycles,
            loop_allocations,
            skipped_estimates: skipped,
            shadow_start: shadow,
            from_cycle: args.from_cycle,
            injected_cycles: injected,
            first_u: first_u.to_vec(),
            compute_us: compute.summary(),
            dry_run_p99_us: dry_p99 as f64 * 1e-3,
            solver: stage.solver_stats(),
            plans: (&plans).into(),
        },
    )?;
    compute.save_hgrm(&out.join(format!("controller-{}_compute.hgrm", args.id)));
    member.status(status_state::EXITED, cycles, last_seq.unwrap_or(0));
    Ok(())
}
