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

use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use serde_json::json;
use slosh_control::cbf::parse_filter;
use slosh_control::gate::{AlarmKind, CommandIn, Gate, SwapOutcome, Veto};
use slosh_control::gated::make_gate;
use slosh_control::CbfForm;
use slosh_model::{Input, Reference, Q4};
use slosh_scenario::Scenario;
use slosh_wire::actuation_flags::{MODIFIED, REFUSED, SILENT, VETO};
use slosh_wire::clock::now_ns;
use slosh_wire::process::{
    main_with, out_dir, ready_realtime, wait_start, wait_trajectory, write_json, Heartbeat,
};
use slosh_wire::stats::Latency;
use slosh_wire::wake::WakeAt;
use slosh_wire::*;

/// The safety filter process of the slosh stack.
#[derive(Parser)]
#[command(name = "slosh-safety", version, about)]
struct Args {
    /// Run name (services slosh/<run>/...).
    #[arg(long)]
    run: String,
    /// Scenario TOML.
    #[arg(long)]
    scenario: PathBuf,
    /// CBF form: closed-form, qp or none.
    #[arg(long, default_value = "closed-form", value_parser = clap::builder::ValueParser::new(parse_filter))]
    cbf: std::option::Option<CbfForm>,
    /// Id of the controller whose commands are applied first.
    #[arg(long, default_value_t = 1)]
    active: u32,
    /// realtime or lockstep.
    /// realtime (give up on a command at 70 % of the period) or lockstep
    /// (wait for commands; 500 ms give-up for a dead controller).
    #[arg(long, default_value = "realtime", value_parser = clap::builder::ValueParser::new(str::parse::<Mode>))]
    mode: Mode,
    /// Directory for statistics (default runs/<run>).
    #[arg(long)]
    out: Option<PathBuf>,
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

fn to_est(e: &Estimate) -> slosh_control::Estimate {
    slosh_control::Estimate {
        q1: Q4::from(e.q1),
        q2: Q4::from(e.q2),
        q3: Q4::from(e.q3),
    }
}

/// Commands at most per cycle (active, shadow, strangers).
const SLOTS: usize = 8;

/// The cycle being collected.
struct Pending {
    k: u64,
    /// Plant's Measurement{k} publish stamp (the realtime give-up origin).
    m_pub: u64,
    first_seen: u64,
    chain: Chain,
    cmds: [CommandIn; SLOTS],
    n: usize,
    /// When the active controller's answer arrived (lockstep shadow wait).
    active_at: Option<u64>,
}

impl Pending {
    fn new(k: u64, chain: Chain, now: u64) -> Self {
        let none = CommandIn {
            controller_id: 0,
            seq: 0,
            u: Input::zeros(),
            u_law: Input::zeros(),
            published_ns: 0,
        };
        Self {
            k,
            m_pub: chain.m_pub,
            first_seen: now,
            chain,
            cmds: [none; SLOTS],
            n: 0,
            active_at: None,
        }
    }

    fn push(&mut self, c: &Command, active: u32, now: u64) {
        if self.n < SLOTS {
            self.cmds[self.n] = CommandIn {
                controller_id: c.controller_id,
                seq: c.seq,
                u: Input::new(c.u[0], c.u[1]),
                u_law: Input::new(c.u_law[0], c.u_law[1]),
                published_ns: c.chain.c_pub,
            };
            self.n += 1;
        }
        if c.controller_id == active {
            self.chain = c.chain;
            self.active_at.get_or_insert(now);
        }
    }

    fn has(&self, id: u32) -> bool {
        self.cmds[..self.n].iter().any(|c| c.controller_id == id)
    }
}

#[derive(Default)]
struct Counts {
    cycles: u64,
    shadow: u64,
    late: u64,
    propagated: u64,
}

/// The deciding half: the gate plus its inputs and outputs.
struct Fx<'a> {
    gate: Gate,
    member: &'a Member,
    est_sub: &'a Sub<Estimate>,
    act_pub: &'a Pub<Actuation>,
    reference: &'a Trajectory,
    held_est: Option<Estimate>,
    fed_seq: Option<u64>,
    alarms_seen: usize,
    n: Counts,
    compute: Latency,
    dt: f64,
}

impl Fx<'_> {
    /// Decide and publish Actuation{p.k}; report swaps and alarms.
    fn decide(&mut self, p: &Pending, now: u64) -> Result<Option<Veto>, ProcError> {
        if let Some(e) = self.est_sub.latest() {
            self.held_est = Some(e);
        }
        // Feed each received estimate once (re-feeding an old one would
        // restart the gate's propagation from it).
        if let Some(e) = self.held_est {
            if e.seq <= p.k && self.fed_seq.is_none_or(|f| e.seq > f) {
                self.gate.on_estimate(e.seq, to_est(&e));
                self.fed_seq = Some(e.seq);
            }
        }
        self.gate
            .set_reference(self.reference.at(p.k as f64 * self.dt));
        let before = self.gate.active();
        let d = self.gate.decide(p.k, now, &p.cmds[..p.n]);
        let mut flags = 0;
        match d.veto {
            Some(Veto::CbfModified) => flags |= MODIFIED,
            Some(Veto::Missing) => flags |= VETO | SILENT,
            Some(_) => flags |= VETO | REFUSED,
            None => {}
        }
        if d.fallback {
            flags |= VETO;
        }
        let u_nominal = p.cmds[..p.n]
            .iter()
            .find(|c| c.controller_id == d.active)
            .map_or([f64::NAN; 2], |c| [c.u.x, c.u.y]);
        let mut chain = p.chain;
        chain.a_recv = now;
        chain.a_pub = now_ns();
        self.act_pub
            .send(Actuation {
                seq: p.k,
                t: p.k as f64 * self.dt,
                u: [d.u.x, d.u.y],
                u_nominal,
                h: d.h,
                flags,
                active_controller: if d.fallback { 0 } else { d.active },
                chain,
            })
            .map_err(|e| ProcError::Failed(format!("actuation {}: {e}", p.k)))?;
        self.compute.record_span(now, chain.a_pub);
        self.n.cycles += 1;
        self.n.propagated += d.propagated as u64;
        // Report what the launcher acts on.
        if let Some(ev) = d.swap {
            let state = match ev.outcome {
                SwapOutcome::Switched => status_state::SWITCHED,
                _ => status_state::SWAP_REFUSED,
            };
            self.member.report(Status {
                state,
                id: ev.to,
                prev_id: before,
                du: ev.du,
                last_seq: ev.cycle,
                ..Default::default()
            });
        }
        let mut new_alarms = 0;
        for a in self.gate.alarms.iter().skip(self.alarms_seen) {
            new_alarms += 1;
            match a.kind {
                AlarmKind::ControllerSilent => self.member.status_with(
                    status_state::CONTROLLER_SILENT,
                    self.gate.active(),
                    0,
                    a.cycle,
                ),
                AlarmKind::ControllerRecovered => self.member.status_with(
                    status_state::CONTROLLER_RECOVERED,
                    self.gate.active(),
                    0,
                    a.cycle,
                ),
                AlarmKind::ObserverSilent => {
                    self.member
                        .status_with(status_state::OBSERVER_SILENT, 0, 0, a.cycle)
                }
                AlarmKind::ObserverRecovered => {
                    self.member
                        .status_with(status_state::OBSERVER_RECOVERED, 0, 0, a.cycle)
                }
                _ => {}
            }
        }
        self.alarms_seen += new_alarms;
        Ok(d.veto)
    }
}

#[global_allocator]
static ALLOC: slosh_wire::alloc::Counting = slosh_wire::alloc::Counting;

fn main() {
    main_with("slosh-safety", || run(Args::parse()))
}

fn run(args: Args) -> Result<(), ProcError> {
    let scenario = Scenario::load(&args.scenario).map_err(|e| ProcError::Input(e.to_string()))?;
    let form = args.cbf;
    let rate = scenario.loop_.rate_hz;
    let dt = 1.0 / rate;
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
    let run = RunName::new(&args.run)?;
    let out = out_dir(&args.out, run.as_str())?;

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
    let traj = wait_trajectory(&member, &traj_sub, Duration::from_secs(300))?;
    let locked = ready_realtime(&member);
    let _start = wait_start(&member)?;

    let ws = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| ProcError::Failed(format!("waitset: {e}")))?;
    let g_cmd = ws
        .attach_notification(cmd_sub.listener().expect("listener"))
        .map_err(|e| ProcError::Failed(format!("waitset: {e}")))?;
    let g_ctl = ws
        .attach_notification(member.control().listener().expect("listener"))
        .map_err(|e| ProcError::Failed(format!("waitset: {e}")))?;
    // Give-ups wake on this timer: a WaitSet timeout is whole milliseconds.
    let wake = WakeAt::new().map_err(ProcError::Failed)?;
    let g_wake = ws
        .attach_notification(&wake)
        .map_err(|e| ProcError::Failed(format!("waitset: {e}")))?;

    let give_up_rt = period_ns * 7 / 10;
    // While the active controller is known silent (dead, starved) waiting
    // 70 % of the period for it only eats the plant's margin: a VM hiccup of
    // 0.2 ms then made the fallback's actuation late. A controller or shadow
    // that answers does so within ~0.1 ms of the estimate.
    let give_up_silent = period_ns * 2 / 5;
    let shadow_wait_rt = period_ns / 5;
    let give_up_lock: u64 = 500_000_000;
    let mut heartbeat = Heartbeat::new(rate, locked.is_ok());
    // When cycle p is complete or given up (realtime: the plant's deadline,
    // the shadow at most shadow_wait_rt behind the active command).
    let deadline = |p: &Pending, silent: bool| -> u64 {
        if realtime {
            let hard = p.m_pub + if silent { give_up_silent } else { give_up_rt };
            match p.active_at {
                Some(t) => hard.min(t + shadow_wait_rt),
                None => hard,
            }
        } else {
            p.first_seen + give_up_lock
        }
    };

    let mut fx = Fx {
        gate,
        member: &member,
        est_sub: &est_sub,
        act_pub: &act_pub,
        reference: &traj.payload().trajectory,
        held_est: None,
        fed_seq: None,
        alarms_seen: 0,
        n: Counts::default(),
        compute: Latency::new(),
        dt,
    };
    let mut pending: Option<Pending> = None;
    let mut last_decided: Option<u64> = None;
    let mut last_m_pub = 0u64;
    let mut silent_mode = false;
    let mut stop = false;
    let mut inbox: [Command; 16] = [Command::default(); 16];
    let alloc0 = slosh_wire::alloc::allocations();

    while !stop {
        let now = now_ns();
        let wake_at = match &pending {
            Some(p) => deadline(p, silent_mode),
            // The next measurement's give-up; while that measurement is
            // overdue (the plant is late) look again every tenth of a period.
            None if realtime && silent_mode => {
                (last_m_pub + period_ns + give_up_silent).max(now + period_ns / 10)
            }
            None => now + 2 * period_ns,
        };
        // Always sleep a little: at the chain's FIFO priority a wake-up in
        // the past with nothing to decide would spin and starve the plant
        // (on the same core) of the CPU it needs to send the measurement.
        let wake_at = wake_at.max(now + 20_000);
        wake.arm_at(wake_at);
        // Backstop only; the timer wakes on the instant.
        let timeout = Duration::from_nanos(wake_at.saturating_sub(now) + 2 * period_ns);
        let mut got = 0usize;
        let r = ws.wait_and_process_once_with_timeout(
            |id| {
                if id.has_event_from(&g_wake) {
                    wake.clear();
                }
                if id.has_event_from(&g_cmd) {
                    cmd_sub.clear_events();
                    while let Some(c) = cmd_sub.next() {
                        if got < inbox.len() {
                            inbox[got] = c;
                            got += 1;
                        }
                    }
                }
                if id.has_event_from(&g_ctl) {
                    while let Some(c) = fx.member.next_control() {
                        match c.kind {
                            control_kind::STOP => stop = true,
                            control_kind::SWAP => {
                                let k = last_decided.map_or(0, |l| l + 1);
                                fx.gate.request_swap(c.arg as u32, k);
                            }
                            control_kind::BRAKE => fx.gate.brake(),
                            control_kind::CANCEL_SWAP => {
                                let k = last_decided.map_or(0, |l| l + 1);
                                if let Some(ev) = fx.gate.cancel_swap(c.arg as u32, k) {
                                    fx.member.report(Status {
                                        state: status_state::SWAP_REFUSED,
                                        id: ev.to,
                                        prev_id: ev.from,
                                        last_seq: k,
                                        ..Default::default()
                                    });
                                }
                            }
                            _ => {}
                        }
                    }
                }
                CallbackProgression::Continue
            },
            timeout,
        );
        match r {
            Ok(WaitSetRunResult::Interrupt) | Ok(WaitSetRunResult::TerminationRequest) => {
                stop = true
            }
            Err(e) => return Err(ProcError::Failed(format!("waitset: {e}"))),
            _ => {}
        }
        if stop {
            break;
        }
        let now = now_ns();
        for c in &inbox[..got] {
            let active = fx.gate.active();
            let done = last_decided.is_some_and(|l| c.seq <= l);
            // The cycle this command answers: its seq, or for a command
            // that answers a newer measurement but carries an old seq (a
            // stale command) the first cycle not yet decided. A command
            // that simply came after its own cycle was decided is late and
            // dropped: letting it answer the next cycle would make that
            // cycle decide early, the next command late, and so on (bursts
            // of hundreds of stale vetoes after one hiccup).
            let k = if done {
                if c.controller_id != active || c.chain.m_pub <= last_m_pub {
                    fx.n.late += 1;
                    continue;
                }
                last_decided.map_or(0, |l| l + 1)
            } else {
                c.seq
            };
            match &pending {
                Some(p) if p.k == k => {}
                Some(p) if p.k > k => {
                    fx.n.late += 1;
                    continue;
                }
                _ => {
                    if let Some(p) = pending.take() {
                        fx.decide(&p, now)?;
                        last_decided = Some(p.k);
                        last_m_pub = p.m_pub;
                    }
                    pending = Some(Pending::new(k, c.chain, now));
                }
            }
            if let Some(p) = pending.as_mut() {
                if c.controller_id != fx.gate.active() {
                    fx.n.shadow += 1;
                }
                p.push(c, fx.gate.active(), now);
            }
        }
        if pending.is_none() {
            // No command: learn the cycle from the plant (dead controller
            // or observer).
            if let Some(m) = meas_sub.latest() {
                if last_decided.is_none_or(|l| m.seq > l) {
                    pending = Some(Pending::new(m.seq, m.chain, now));
                }
            }
        }
        let Some(p) = pending.as_ref() else { continue };
        let active = fx.gate.active();
        let answered = p.has(active) && fx.gate.shadow_at(p.k).is_none_or(|s| p.has(s));
        if !(answered || now >= deadline(p, silent_mode)) {
            continue;
        }
        let p = pending.take().expect("pending");
        let veto = fx.decide(&p, now)?;
        last_decided = Some(p.k);
        last_m_pub = p.m_pub;
        silent_mode = veto == Some(Veto::Missing);
        heartbeat.beat(&member, fx.n.cycles, p.k, &fx.compute);
    }
    let Fx {
        gate, n, compute, ..
    } = fx;
    drop(g_cmd);
    drop(g_ctl);
    drop(g_wake);
    let loop_allocations = slosh_wire::alloc::allocations() - alloc0;
    let alarms: Vec<_> = gate
        .alarms
        .iter()
        .map(|a| json!({"cycle": a.cycle, "source": "safety", "kind": a.kind, "text": a.kind.text()}))
        .collect();
    let swaps: Vec<_> = gate
        .swaps
        .iter()
        .map(|s| json!({"cycle": s.cycle, "from": s.from, "to": s.to, "du": s.du, "outcome": s.outcome}))
        .collect();
    let v = gate.vetoes;
    write_json(
        &out,
        "safety.json",
        &json!({
            "process": "safety",
            "pid": std::process::id(),
            "memory_locked": locked.is_ok(),
            "memory_lock_error": locked.as_ref().err(),
            "cbf": match form { Some(f) => f.name(), None => "none" },
            "active_first": args.active,
            "active_last": gate.active(),
            "cycles": n.cycles,
            "loop_allocations": loop_allocations,
            "vetoes": v.total(),
            "vetoes_by_reason": v,
            "modified": v.cbf_modified,
            "fallback_cycles": gate.fallback_cycles,
            "propagated_cycles": n.propagated,
            "max_abs_u_applied": gate.max_abs_u,
            "shadow_commands": n.shadow,
            "late_commands": n.late,
            "alarms": alarms,
            "alarms_dropped": gate.alarms.dropped(),
            "swaps": swaps,
            "compute_us": compute.summary(),
        }),
    )?;
    compute.write_hgrm(&out.join("safety_compute.hgrm")).ok();
    member.status(status_state::EXITED, n.cycles, last_decided.unwrap_or(0));
    Ok(())
}
