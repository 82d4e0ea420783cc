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
//!   tuned to ω1, ζ1, within u_max, then a slow hold) and stays in it; a
//!   Control SAFE_STOP would force it (nothing sends one: the launcher's
//!   `stop` policy brakes through the safety filter, BRAKE). If the plant itself
//!   wakes more than a period late (the machine lost the CPU), the schedule
//!   is re-phased instead of running the lost periods back to back.
//! * lockstep: the next period starts as soon as Actuation{k} arrived; same
//!   scenario and seed give the same trajectory as `slosh sim`.

mod stats;
mod wait;

use std::time::Duration;

use clap::Parser;
use slosh_bridge::ethercat::{EthercatBridge, Link, Setup};
use slosh_bridge::{Bridge, BridgeKind, BridgeSection, Latched, ServoBridge, SimBridge};
use slosh_control::sim::{run_steps, PhaseJudge};
use slosh_control::stages::{end_of, make_plant, params_of, PlantStage};
use slosh_model::{Input, Reference};
use slosh_node::args::{Common, Start};
use slosh_node::clock::{now_ns, SleepMode};
use slosh_node::pace::Pacer;
use slosh_node::plans::PlanFeed;
use slosh_node::process::{main_with, ready_realtime, wait_start, Heartbeat};
use slosh_node::{report, ProcError};
use slosh_wire::*;
use stats::{Counts, Hops, Row};
use wait::Waiting;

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

/// Cycles a lockstep plant may run ahead of the recorder (a quarter of its
/// buffer).
const RECORDER_LAG: u64 = (slosh_wire::services::RECORDER_BUFFER / 4) as u64;

#[global_allocator]
static ALLOC: slosh_node::alloc::Counting = slosh_node::alloc::Counting;

fn main() {
    main_with("slosh-plant", || run(Args::parse()))
}

/// Lockstep: wait until the recorder has drained up to `k − RECORDER_LAG`
/// (its RUNNING status carries the last measurement it holds).
fn wait_for_recorder(
    status: &Sub<Status>,
    member: &Member,
    k: u64,
    recorded: &mut u64,
    watchdog_s: f64,
) -> Result<(), ProcError> {
    let t0 = std::time::Instant::now();
    loop {
        while let Some(s) = status.next() {
            if s.process == ProcessKind::Recorder as u32 && s.state == status_state::RUNNING {
                *recorded = (*recorded).max(s.last_seq);
            }
        }
        if k < *recorded + RECORDER_LAG {
            return Ok(());
        }
        if t0.elapsed().as_secs_f64() > watchdog_s {
            return Err(ProcError::Failed(format!(
                "lockstep: the recorder has not drained cycle {} within {watchdog_s} s",
                k - RECORDER_LAG
            )));
        }
        if member
            .stack()
            .node()
            .wait(Duration::from_micros(200))
            .is_err()
        {
            return Ok(());
        }
    }
}

fn bridge_error(e: slosh_bridge::BridgeError) -> ProcError {
    match e {
        slosh_bridge::BridgeError::Config(m) => ProcError::Input(m),
        slosh_bridge::BridgeError::Device(m) => ProcError::Failed(m),
    }
}

/// The EtherCAT bridge of the profile, its liquid model from the scenario;
/// the exchange thread placed as the profile says.
fn ethercat_bridge(
    args: &Args,
    scenario: &slosh_scenario::Scenario,
    params: &slosh_model::Params,
    plans: &PlanFeed,
) -> Result<EthercatBridge, ProcError> {
    let path = args.bridge_profile.as_deref().ok_or_else(|| {
        ProcError::Input("--bridge ethercat needs --bridge-profile (the launch profile)".into())
    })?;
    let choice = BridgeSection::from_profile(path).map_err(ProcError::Input)?;
    let cfg = choice.ethercat.ok_or_else(|| {
        ProcError::Input(format!(
            "{}: bridge.kind is not \"ethercat\"",
            path.display()
        ))
    })?;
    // The rig drives x only: a plan that moves y cannot run on it.
    let schedule = plans.schedule();
    let t_f = schedule.duration();
    let y0 = scenario.start.y;
    let moves_y = (0..=200).any(|i| (schedule.at(t_f * i as f64 / 200.0).q[3] - y0).abs() > 1e-9);
    let setup = Setup {
        params: *params,
        start: [scenario.start.x, scenario.start.y],
        dt: 1.0 / scenario.loop_.rate_hz,
        substeps: scenario.loop_.plant_substeps,
        u_bound: scenario.limits.u_hard(),
        moves_y,
    };
    let (cpu, fifo) = (cfg.exchange_cpu, cfg.exchange_fifo);
    let on_thread = std::sync::Arc::new(move || slosh_node::clock::place_thread(cpu, fifo));
    Ok(EthercatBridge::new(
        cfg,
        setup,
        Link::Interface { on_thread },
    ))
}

/// Every plan held is a phase of the scenario's moves (allocation-free;
/// a scenario has at most as many moves as a schedule holds plans).
fn take_phases(judge: &mut PhaseJudge, plans: &PlanFeed) {
    for tr in plans.schedule().plans() {
        let _ = judge.plan(tr.t0, tr.duration(), tr.goal);
    }
}

/// New plans in the schedule: judge to the last one's end (and each phase);
/// returns that end.
fn on_new_plans(
    plans: &PlanFeed,
    indices: &mut slosh_control::indices::Indices,
    phases: Option<&mut PhaseJudge>,
) -> f64 {
    let (t_end, goal) = end_of(plans.schedule());
    indices.set_plan(t_end, goal);
    if let Some(j) = phases {
        take_phases(j, plans);
    }
    t_end
}

fn run(args: Args) -> Result<(), ProcError> {
    let Start { scenario, run, out } = args.common.start()?;
    let realtime = args.mode == Mode::Realtime;
    let seed = args.seed.unwrap_or(scenario.disturbance.seed);

    let member = Member::join(&run, ProcessKind::Plant, 0)?;
    let meas = member.stack().publisher::<Measurement>()?;
    let act = member.stack().subscriber::<Actuation>()?;
    let traj_sub = member.stack().subscriber_quiet::<TrajectorySample>()?;
    let recorder = (args.paced_by_recorder && !realtime)
        .then(|| member.stack().subscriber_quiet::<Status>())
        .transpose()?;
    let mut recorded: u64 = 0;
    let mut plans = PlanFeed::wait(&member, traj_sub, Duration::from_secs(300))?;

    let rate = scenario.loop_.rate_hz;
    let dt = 1.0 / rate;
    let period_ns = (1e9 / rate).round() as u64;
    let bad = |e: slosh_control::ControlError| ProcError::Input(e.to_string());
    let PlantStage {
        plant,
        noise,
        mut indices,
    } = make_plant(&scenario, seed, plans.schedule()).map_err(bad)?;
    let params = params_of(&scenario).map_err(bad)?;
    // With moves every plan is a phase (the planner refuses replans then),
    // judged as `slosh sim` judges it.
    let mut phases = (!scenario.moves.is_empty()).then(|| {
        let mut j = PhaseJudge::new(scenario.loop_.settle_s);
        take_phases(&mut j, &plans);
        j
    });
    let mut bridge = Bridge::new(match args.bridge {
        BridgeKind::Sim => Box::new(SimBridge::new(plant, noise)),
        BridgeKind::Ethercat => {
            Box::new(ethercat_bridge(&args, &scenario, &params, &plans)?) as Box<dyn ServoBridge>
        }
    });
    // Off the real-time path, before READY: a device that is not there or
    // not the expected one stops the run before it starts.
    bridge.prepare().map_err(bridge_error)?;
    let sleep_mode = match args.spin_us {
        0 => SleepMode::Sleep,
        us => SleepMode::SleepSpin { spin_ns: us * 1000 },
    };

    let locked = ready_realtime(&member);
    let start = wait_start(&member)?;
    bridge.enable().map_err(bridge_error)?;
    let mut n = if start.arg == 0 { u64::MAX } else { start.arg };
    // The run ends loop.settle_s after the last plan's end (a replan moves it).
    let follow_plan = start.arg != 0 && start.arg_f64 == control_kind::START_FOLLOW_PLAN;
    // Every plan published before READY (a scenario's later phases) is
    // here by START: take them now, so the run's length and the record's
    // room cover them all.
    if plans.poll(0.0) > 0 {
        on_new_plans(&plans, &mut indices, phases.as_mut());
    }
    if follow_plan {
        n = run_steps(&scenario, plans.schedule().duration()) as u64;
    }
    let cap = n.min(10_000_000) as usize;
    let mut rows: Vec<Row> = Vec::with_capacity(if args.record { cap } else { 0 });
    let mut miss_ns: Vec<u64> = Vec::with_capacity(cap.min(1 << 20));
    let mut hops = Hops::new();
    let waiting = Waiting::new(&act, &member)?;

    let mut pacer = Pacer::new(start.arg_ns.max(now_ns()), period_ns, sleep_mode);
    let watchdog_ns = (args.watchdog_s * 1e9) as u64;
    let safety_timeout = scenario.faults.safety_timeout_cycles.max(1) as u64;
    let mut u_prev = Input::zeros();
    let mut c = Counts::default();
    let mut cycles = 0u64;
    let mut stopped = false;
    let mut heartbeat = Heartbeat::new(rate, locked.is_ok());
    let (lim, p) = (&scenario.limits, &params);
    let mut safe = Latched::new(lim.eta_max, lim.u_max, p.omega1, p.zeta1, p.eta_gain);
    let mut safe_request = false;
    let u_hard = scenario.limits.u_hard();

    // The loop's sends then allocate nothing (slosh_wire::variant).
    meas.warm();
    act.warm();
    if let Some(st) = &recorder {
        st.warm();
    }
    member.warm();
    let alloc0 = slosh_node::alloc::allocations();
    let mut k = 0u64;
    while k < n {
        let (deadline, wake) = if realtime {
            // A signal that is not a termination only interrupts the sleep.
            let tick = loop {
                match pacer.wait(k) {
                    Some(t) => break Some(t),
                    None if member.stack().node().wait(Duration::ZERO).is_err() => break None,
                    None => {}
                }
            };
            let Some(tick) = tick else {
                stopped = true;
                break;
            };
            hops.wake_late.record(tick.late.max(1));
            (tick.deadline, tick.woke)
        } else {
            (0, now_ns())
        };
        if let Some(st) = &recorder {
            wait_for_recorder(st, &member, k, &mut recorded, args.watchdog_s)?;
        }
        let t = k as f64 * dt;
        if plans.poll(t) > 0 {
            let t_end = on_new_plans(&plans, &mut indices, phases.as_mut());
            if follow_plan {
                n = run_steps(&scenario, t_end) as u64;
            }
        }
        let t_exchange = now_ns();
        let late = realtime.then(|| Duration::from_nanos(t_exchange.saturating_sub(deadline)));
        let q = bridge.measure(late);
        hops.exchange.record((now_ns() - t_exchange).max(1));
        // After the measurement: a drive's state is its encoders' of now.
        let x = bridge.state();
        let m_pub = now_ns();
        meas.send(Measurement {
            seq: k,
            t,
            q: [q[0], q[1], q[2], q[3]],
            u_applied: [u_prev.x, u_prev.y],
            deadline_ns: deadline,
            chain: Chain {
                m_pub,
                ..Default::default()
            },
        })?;
        let mut plant_ns = now_ns() - wake;

        // Wait for Actuation{k}: realtime until the next period starts.
        let need_by = deadline + period_ns;
        let w = if realtime {
            waiting.actuation(&act, &member, k, need_by)?
        } else {
            waiting.actuation(&act, &member, k, m_pub.saturating_add(watchdog_ns))?
        };
        c.late_actuations += w.late;
        safe_request |= w.safe_stop;
        if w.stop {
            stopped = true;
            break;
        }
        let apply_start = now_ns();
        let (u, flags) = match w.got {
            Some((a, recv)) => {
                hops.record(&a.chain, recv);
                c.received(&a, u_hard);
                (Input::new(a.u[0], a.u[1]), a.flags)
            }
            None if !realtime => {
                return Err(ProcError::Failed(format!(
                "lockstep: no Actuation for cycle {k} within {} s (is the safety filter running?)",
                args.watchdog_s
            )))
            }
            None => {
                c.misses += 1;
                if miss_ns.len() < miss_ns.capacity() {
                    miss_ns.push(need_by);
                }
                c.consecutive += 1;
                safe_request |= c.consecutive >= safety_timeout;
                (u_prev, u32::MAX)
            }
        };
        // A fault the bridge latched (a drive fault, lost process data, a
        // soft limit) brakes like a silent safety filter.
        safe_request |= bridge.fault().is_some();
        if safe_request && safe.enter(k, &x) {
            member.status(status_state::SAFE_STOP, cycles, k);
        }
        // Once in the safe stop the bridge stays in it (latched).
        let (u, flags) = match safe.input(k, dt, bridge.container_velocity()) {
            Some(u) => {
                c.safe_stops += 1;
                (u, u32::MAX)
            }
            None => (u, flags),
        };
        c.max_abs_u = c.max_abs_u.max(u.x.abs().max(u.y.abs()));
        bridge.apply(k, u);
        indices.push(t, &x, &plans.schedule().at(t));
        if let Some(j) = phases.as_mut() {
            j.push(t, &x, slosh_model::height::eta_bar(&params, x[0], x[1]));
        }
        plant_ns += now_ns() - apply_start;
        hops.plant.record(plant_ns.max(1));
        if rows.len() < rows.capacity() {
            let mut xa = [0.0; 8];
            xa.copy_from_slice(x.as_slice());
            let u = [u.x, u.y];
            rows.push(Row { t, x: xa, u, flags });
        }
        u_prev = u;
        cycles = k + 1;
        heartbeat.beat(&member, cycles, k, &hops.plant);
        k += 1;
    }
    let loop_allocations = slosh_node::alloc::allocations() - alloc0;
    drop(waiting);
    bridge.disable();

    let x_final = bridge.state();
    indices.set_final(&x_final);
    let result = report::PlantReport {
        header: report::Header::this("plant"),
        memory: report::MemoryLock::from_outcome(&locked),
        mode: args.mode.name().into(),
        cycles,
        planned_cycles: start.arg,
        stopped_early: stopped,
        period_ns,
        t0_ns: if realtime { pacer.t0() } else { 0 },
        deadline_misses: c.misses,
        miss_deadlines_ns: miss_ns,
        late_actuations: c.late_actuations,
        rephased_periods: pacer.rephased,
        safe_stop_cycles: c.safe_stops,
        safe_stop_from: safe.active.map(|(k, _)| k),
        max_abs_u_applied: c.max_abs_u,
        u_max: scenario.limits.u_max[0].max(scenario.limits.u_max[1]),
        non_finite_received: c.non_finite_received,
        beyond_bound_received: c.beyond_bound_received,
        v_final: bridge.container_velocity(),
        spin_us: args.spin_us,
        loop_allocations,
        seed,
        t_f: plans.schedule().duration(),
        hist: hops.summaries(&out)?,
        indices: indices.summary(),
        x_final: x_final.as_slice().to_vec(),
        plans: (&plans).into(),
        phase_errors: phases.as_ref().map(|j| j.finish(&x_final)),
        bridge: bridge.status(),
    };
    report::write(&out, report::file::PLANT, &result)?;
    if args.record {
        report::write(&out, "plant_rows.json", &rows)?;
    }
    member.status(status_state::EXITED, cycles, cycles.saturating_sub(1));
    Ok(())
}
