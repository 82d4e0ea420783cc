//! slosh-controller: one tracking law as a process.
//!
//! Gets the planner's trajectory (history sample, read in place from shared
//! memory), then sleeps on the Estimate listener; for Estimate{k} it
//! evaluates the reference at t_k, runs the law and publishes Command{k}
//! tagged with its `--id`. The safety filter applies only the active id; any
//! other runs in shadow.
//!
//! `--shadow`: started during a run (live swap): no START to wait for. It
//! runs its law on every estimate and publishes commands tagged with its id
//! carrying u = u_{k−1} (the newest Actuation: what the plant applies) and
//! u_law = its own output (validated by the safety filter during warm-up),
//! so the command applied at the switch equals the previous input. When it
//! sees the Actuation name it active it calls
//! `Controller::init_bumpless(est, ref, u_prev)` and from then on sends its
//! law's output, the offset to u_prev fading (τ = 50 ms).
//! `--inject KIND@CYCLE[+N]` (repeatable; KIND nan, huge, stale, silent):
//! from cycle CYCLE (for N cycles, default to the end) the command is NaN,
//! 1e6 m/s², carries the previous cycle's seq, or is not sent at all.

use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use iceoryx2::prelude::*;
use serde_json::json;
use slosh_control::sim::ClosedLoop;
use slosh_control::Law;
use slosh_model::{Input, Reference, Q4};
use slosh_scenario::Scenario;
use slosh_wire::clock::now_ns;
use slosh_wire::process::{main_with, out_dir, wait_start, wait_trajectory, write_json};
use slosh_wire::stats::Latency;
use slosh_wire::*;

/// A controller process of the slosh stack.
#[derive(Parser)]
#[command(name = "slosh-controller", version, about)]
struct Args {
    /// Run name (services slosh/<run>/...).
    #[arg(long)]
    run: String,
    /// Scenario TOML.
    #[arg(long)]
    scenario: PathBuf,
    /// Tracking law: tsmc, smc, lqr or lmpc.
    #[arg(long, default_value = "tsmc")]
    law: Law,
    /// Controller id carried in its commands (1..).
    #[arg(long, default_value_t = 1)]
    id: u32,
    /// Directory for statistics (default runs/<run>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Started into a running stack (live swap): no START, bumpless start.
    #[arg(long)]
    shadow: bool,
    /// Fault injection KIND@CYCLE[+N] (KIND: nan, huge, stale, silent); repeatable.
    #[arg(long = "inject", value_parser = clap::builder::ValueParser::new(parse_inject))]
    inject: Vec<Inject>,
    /// Controller gains TOML (the [controller] table of a scenario, e.g.
    /// `[tsmc] ...`), replacing the scenario's.
    #[arg(long)]
    gains: Option<PathBuf>,
}

/// What an injected fault does to the command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fault {
    Nan,
    Huge,
    Stale,
    Silent,
}

/// One injection: `fault` over cycles [from, from + len).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Inject {
    fault: Fault,
    from: u64,
    len: u64,
}

fn parse_inject(s: &str) -> Result<Inject, String> {
    let (kind, at) = s
        .split_once('@')
        .ok_or_else(|| format!("'{s}' is not KIND@CYCLE[+N]"))?;
    let fault = match kind {
        "nan" => Fault::Nan,
        "huge" => Fault::Huge,
        "stale" => Fault::Stale,
        "silent" => Fault::Silent,
        k => {
            return Err(format!(
                "unknown fault '{k}', expected nan, huge, stale or silent"
            ))
        }
    };
    let (from, len) = match at.split_once('+') {
        Some((a, b)) => (a, Some(b)),
        None => (at, None),
    };
    let from: u64 = from
        .parse()
        .map_err(|_| format!("cycle '{from}' of '{s}' is not a number"))?;
    let len = match len {
        Some(b) => b
            .parse()
            .map_err(|_| format!("length '{b}' of '{s}' is not a number"))?,
        None => u64::MAX,
    };
    Ok(Inject { fault, from, len })
}

fn fault_at(inj: &[Inject], k: u64) -> Option<Fault> {
    inj.iter()
        .find(|i| k >= i.from && k - i.from < i.len)
        .map(|i| i.fault)
}

fn law_code(l: Law) -> u32 {
    (match l {
        Law::Tsmc => samples::Law::Tsmc,
        Law::Smc => samples::Law::Smc,
        Law::Lqr => samples::Law::Lqr,
        Law::Lmpc => samples::Law::Lmpc,
    }) as u32
}

/// Estimates a swapped-in law runs on before it publishes (the gate's
/// shadow grace is 4 warm-ups + 1000 cycles).
const PRIME_CYCLES: u32 = 20;

#[global_allocator]
static ALLOC: slosh_wire::alloc::Counting = slosh_wire::alloc::Counting;

fn main() {
    main_with("slosh-controller", || run(Args::parse()))
}

fn run(args: Args) -> Result<(), ProcError> {
    if args.id == 0 {
        return Err(ProcError::Input(
            "--id: must be >= 1 (0 means the fallback)".into(),
        ));
    }
    let mut scenario =
        Scenario::load(&args.scenario).map_err(|e| ProcError::Input(e.to_string()))?;
    if let Some(g) = &args.gains {
        let text = std::fs::read_to_string(g)
            .map_err(|e| ProcError::Input(format!("--gains {}: {e}", g.display())))?;
        scenario.controller = toml::from_str(&text)
            .map_err(|e| ProcError::Input(format!("--gains {}: {e}", g.display())))?;
    }
    let dt = 1.0 / scenario.loop_.rate_hz;
    let run = RunName::new(&args.run)?;
    let out = out_dir(&args.out, run.as_str())?;
    let law = law_code(args.law);

    let member = Member::join(&run, ProcessKind::Controller, args.id)?;
    let est_sub = member.stack().subscriber::<Estimate>()?;
    let cmd_pub = member.stack().publisher::<Command>()?;
    let traj_sub = member.stack().subscriber_quiet::<TrajectorySample>()?;
    // u_{k−1} for the bumpless start of a swapped-in controller.
    let act_sub = if args.shadow {
        Some(member.stack().subscriber_quiet::<Actuation>()?)
    } else {
        None
    };
    let traj = wait_trajectory(&member, &traj_sub, Duration::from_secs(300))?;
    let reference = &traj.payload().trajectory;
    // The stage exactly as the in-process loop builds it.
    let mut ctrl = ClosedLoop::new(&scenario, args.law, None, 0, reference.duration())
        .map_err(|e| ProcError::Input(format!("controller {}: {e}", args.law)))?
        .controller;
    if args.shadow {
        member.status(status_state::READY, 0, 0);
    } else {
        wait_start(&member)?;
    }
    let mut need_init = args.shadow;
    let mut last_act: Option<Actuation> = None;
    let mut primed = 0u32;
    let heartbeat_every = (scenario.loop_.rate_hz / 10.0).round().max(1.0) as u64;
    let mut injected = 0u64;
    // The first commands (the bumpless start, reported in the JSON).
    let mut first_u = [[f64::NAN; 2]; 4];

    let ws = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| ProcError::Failed(format!("waitset: {e}")))?;
    let g_est = ws
        .attach_notification(est_sub.listener().expect("listener"))
        .map_err(|e| ProcError::Failed(format!("waitset: {e}")))?;
    let g_ctl = ws
        .attach_notification(member.control().listener().expect("listener"))
        .map_err(|e| ProcError::Failed(format!("waitset: {e}")))?;

    let mut compute = Latency::new();
    let (mut cycles, mut last_seq, mut skipped) = (0u64, None::<u64>, 0u64);
    let mut stop = false;
    let mut fail: Option<String> = None;
    let alloc0 = slosh_wire::alloc::allocations();
    while !stop {
        let r = ws.wait_and_process_once(|id| {
            if id.has_event_from(&g_est) {
                est_sub.clear_events();
                // A controller that fell behind computes for the newest
                // estimate only.
                if let Some(e) = est_sub.latest() {
                    let recv = now_ns();
                    if let Some(l) = last_seq {
                        skipped += e.seq.saturating_sub(l + 1);
                    }
                    let est = slosh_control::Estimate {
                        q1: Q4::from(e.q1),
                        q2: Q4::from(e.q2),
                        q3: Q4::from(e.q3),
                    };
                    let t = e.seq as f64 * dt;
                    let r = reference.at(t);
                    // A shadow runs its law (validated on u_law) but sends
                    // the input the plant applies now, u_{k−1}; once the
                    // safety filter made it active it arms the bumpless
                    // start from the newest Actuation and fades from there.
                    let mut u_send = None;
                    if need_init {
                        let latest = act_sub.as_ref().and_then(|a| a.latest());
                        if let Some(a) = latest {
                            last_act = Some(a);
                        }
                        match last_act {
                            Some(a) if a.active_controller == args.id => {
                                ctrl.init_bumpless(&est, &r, Input::new(a.u[0], a.u[1]));
                                need_init = false;
                            }
                            Some(a) => u_send = Some(Input::new(a.u[0], a.u[1])),
                            None => {}
                        }
                    }
                    let u_law = ctrl.step(&est, &r, dt);
                    primed += 1;
                    // A cold law's first outputs (filters starting from
                    // zero) are not its verdict: prime before publishing.
                    if need_init && (u_send.is_none() || primed <= PRIME_CYCLES) {
                        // No Actuation seen yet: nothing to be bumpless to.
                        return CallbackProgression::Continue;
                    }
                    let mut u = u_send.unwrap_or(u_law);
                    let mut u_law = u_law;
                    let mut seq = e.seq;
                    let fault = fault_at(&args.inject, e.seq);
                    match fault {
                        Some(Fault::Nan) => {
                            u = Input::new(f64::NAN, f64::NAN);
                            u_law = u;
                        }
                        Some(Fault::Huge) => {
                            u = Input::new(1e6, -1e6);
                            u_law = u;
                        }
                        Some(Fault::Stale) => seq = e.seq.saturating_sub(1),
                        _ => {}
                    }
                    injected += fault.is_some() as u64;
                    if (cycles as usize) < first_u.len() {
                        first_u[cycles as usize] = [u.x, u.y];
                    }
                    cycles += 1;
                    last_seq = Some(e.seq);
                    if cycles.is_multiple_of(heartbeat_every) {
                        member.status(status_state::RUNNING, cycles, e.seq);
                    }
                    if fault == Some(Fault::Silent) {
                        return CallbackProgression::Continue;
                    }
                    let mut chain = e.chain;
                    chain.c_recv = recv;
                    chain.c_pub = now_ns();
                    if let Err(err) = cmd_pub.send(Command {
                        seq,
                        t,
                        controller_id: args.id,
                        law,
                        u: [u.x, u.y],
                        u_law: [u_law.x, u_law.y],
                        chain,
                    }) {
                        fail = Some(format!("command {}: {err}", e.seq));
                        return CallbackProgression::Stop;
                    }
                    compute.record_span(recv, chain.c_pub);
                }
            }
            if id.has_event_from(&g_ctl) && member.stop_requested() {
                stop = true;
            }
            CallbackProgression::Continue
        });
        stop |= slosh_wire::process::wake_outcome(r)?;
        if let Some(f) = fail.take() {
            return Err(ProcError::Failed(f));
        }
    }
    drop(g_est);
    drop(g_ctl);
    let loop_allocations = slosh_wire::alloc::allocations() - alloc0;
    write_json(
        &out,
        &format!("controller-{}.json", args.id),
        &json!({
            "process": "controller",
            "pid": std::process::id(),
            "law": args.law.name(),
            "id": args.id,
            "cycles": cycles,
            "loop_allocations": loop_allocations,
            "skipped_estimates": skipped,
            "shadow_start": args.shadow,
            "injected_cycles": injected,
            "first_u": first_u.iter().map(|u| json!(u)).collect::<Vec<_>>(),
            "compute_us": compute.summary(),
        }),
    )?;
    compute
        .write_hgrm(&out.join(format!("controller-{}_compute.hgrm", args.id)))
        .ok();
    member.status(status_state::EXITED, cycles, last_seq.unwrap_or(0));
    Ok(())
}
