//! slosh-plant: the plant / servo bridge process. It owns the clock.
//!
//! Each period k it samples the bridge, stamps and publishes Measurement{k}
//! (with the input applied over the previous period), waits (WaitSet on the
//! Actuation listener) for Actuation{k}, applies it over [t_k, t_{k+1}], and
//! records the end-to-end latency, every hop and the deadline misses.
//!
//! * realtime: period k starts at the absolute CLOCK_MONOTONIC instant
//!   t0 + k·T (clock_nanosleep TIMER_ABSTIME, optional final spin);
//!   Actuation{k} is needed before period k+1 starts, else it is a deadline
//!   miss and the previous input is held. After `faults.safety_timeout_cycles`
//!   misses in a row (the safety filter is silent) the bridge runs its own
//!   safe stop ([`bridge::SafeStop`], a ZV-shaped deceleration to rest
//!   tuned to ω1, ζ1, within u_max, then a slow hold) and stays in it; the
//!   launcher's `stop` policy sends SAFE_STOP for the same. If the plant itself
//!   wakes more than a period late (the machine lost the CPU), the schedule
//!   is re-phased instead of running the lost periods back to back.
//! * lockstep: the next period starts as soon as Actuation{k} arrived; same
//!   scenario and seed give the same trajectory as `slosh sim`.

mod bridge;

use std::path::PathBuf;
use std::time::Duration;

use bridge::{SafeStop, ServoBridge, SimBridge};
use clap::Parser;
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetAttachmentError, WaitSetRunResult};
use serde_json::json;
use slosh_control::sim::ClosedLoop;
use slosh_control::Law;
use slosh_model::{Input, Reference};
use slosh_scenario::Scenario;
use slosh_wire::clock::{now_ns, sleep_until, SleepMode, Woke};
use slosh_wire::process::{
    main_with, out_dir, ready_realtime, wait_start, wait_trajectory, write_json, Heartbeat,
};
use slosh_wire::stats::Latency;
use slosh_wire::wake::WakeAt;
use slosh_wire::*;

/// The plant / servo bridge process of the slosh stack.
#[derive(Parser)]
#[command(name = "slosh-plant", version, about)]
struct Args {
    /// Run name (services slosh/<run>/...).
    #[arg(long)]
    run: String,
    /// Scenario TOML.
    #[arg(long)]
    scenario: PathBuf,
    /// realtime or lockstep.
    /// realtime or lockstep.
    #[arg(long, default_value = "realtime", value_parser = clap::builder::ValueParser::new(str::parse::<Mode>))]
    mode: Mode,
    /// Directory for statistics (default runs/<run>).
    #[arg(long)]
    out: Option<PathBuf>,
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
}

/// Per-hop and per-stage histograms (ns).
struct Hops {
    e2e: Latency,
    plant_to_eso: Latency,
    eso_to_controller: Latency,
    controller_to_safety: Latency,
    safety_to_plant: Latency,
    eso: Latency,
    controller: Latency,
    safety: Latency,
    plant: Latency,
    wake_late: Latency,
}

impl Hops {
    fn new() -> Self {
        Self {
            e2e: Latency::new(),
            plant_to_eso: Latency::new(),
            eso_to_controller: Latency::new(),
            controller_to_safety: Latency::new(),
            safety_to_plant: Latency::new(),
            eso: Latency::new(),
            controller: Latency::new(),
            safety: Latency::new(),
            plant: Latency::new(),
            wake_late: Latency::new(),
        }
    }

    #[inline]
    fn record(&mut self, c: &Chain, recv: u64) {
        self.e2e.record_span(c.m_pub, recv);
        self.plant_to_eso.record_span(c.m_pub, c.e_recv);
        self.eso.record_span(c.e_recv, c.e_pub);
        self.eso_to_controller.record_span(c.e_pub, c.c_recv);
        self.controller.record_span(c.c_recv, c.c_pub);
        self.controller_to_safety.record_span(c.c_pub, c.a_recv);
        self.safety.record_span(c.a_recv, c.a_pub);
        self.safety_to_plant.record_span(c.a_pub, recv);
    }

    fn all(&self) -> [(&'static str, &Latency); 10] {
        [
            ("e2e", &self.e2e),
            ("hop_plant_to_eso", &self.plant_to_eso),
            ("hop_eso_to_controller", &self.eso_to_controller),
            ("hop_controller_to_safety", &self.controller_to_safety),
            ("hop_safety_to_plant", &self.safety_to_plant),
            ("compute_eso", &self.eso),
            ("compute_controller", &self.controller),
            ("compute_safety", &self.safety),
            ("compute_plant", &self.plant),
            ("plant_wake_late", &self.wake_late),
        ]
    }
}

/// One recorded cycle (only with --record).
#[derive(Clone, Copy)]
struct Row {
    t: f64,
    x: [f64; 8],
    u: [f64; 2],
    flags: u32,
}

#[global_allocator]
static ALLOC: slosh_wire::alloc::Counting = slosh_wire::alloc::Counting;

fn main() {
    main_with("slosh-plant", || run(Args::parse()))
}

fn run(args: Args) -> Result<(), ProcError> {
    let scenario = Scenario::load(&args.scenario).map_err(|e| ProcError::Input(e.to_string()))?;
    let run = RunName::new(&args.run)?;
    let out = out_dir(&args.out, run.as_str())?;
    let realtime = args.mode == Mode::Realtime;
    let seed = args.seed.unwrap_or(scenario.disturbance.seed);

    let member = Member::join(&run, ProcessKind::Plant, 0)?;
    let meas = member.stack().publisher::<Measurement>()?;
    let act = member.stack().subscriber::<Actuation>()?;
    let traj_sub = member.stack().subscriber_quiet::<TrajectorySample>()?;
    let traj = wait_trajectory(&member, &traj_sub, Duration::from_secs(300))?;
    let reference = &traj.payload().trajectory;

    let rate = scenario.loop_.rate_hz;
    let dt = 1.0 / rate;
    let period_ns = (1e9 / rate).round() as u64;
    let t_f = reference.duration();
    // The plant, disturbance and indices exactly as the in-process loop
    // builds them.
    let cl = ClosedLoop::new(&scenario, Law::Tsmc, None, seed, t_f)
        .map_err(|e| ProcError::Input(e.to_string()))?;
    let mut indices = cl.indices;
    let params = slosh_model::Params::from_config(&scenario.model)
        .map_err(|e| ProcError::Input(e.to_string()))?;
    let mut bridge = SimBridge::new(cl.plant, cl.noise);
    let sleep_mode = if args.spin_us > 0 {
        SleepMode::SleepSpin {
            spin_ns: args.spin_us * 1000,
        }
    } else {
        SleepMode::Sleep
    };

    let locked = ready_realtime(&member);
    let start = wait_start(&member)?;
    let n = if start.arg == 0 { u64::MAX } else { start.arg };
    let cap = n.min(10_000_000) as usize;
    let mut rows: Vec<Row> = if args.record {
        Vec::with_capacity(cap)
    } else {
        Vec::new()
    };
    let mut miss_ns: Vec<u64> = Vec::with_capacity(cap.min(1 << 20));
    let mut hops = Hops::new();
    let ws = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| ProcError::Failed(format!("waitset: {e}")))?;
    let wsf = |e: WaitSetAttachmentError| ProcError::Failed(format!("waitset: {e}"));
    let g_act = ws
        .attach_notification(act.listener().expect("listener"))
        .map_err(wsf)?;
    let g_ctl = ws
        .attach_notification(member.control().listener().expect("listener"))
        .map_err(wsf)?;
    // The realtime wait ends on this timer: a WaitSet timeout is whole
    // milliseconds, so waiting for `need_by` with one started the next
    // period up to 1 ms late (and the periods after it, until re-phased).
    let timer = WakeAt::new().map_err(ProcError::Failed)?;
    let g_wake = ws.attach_notification(&timer).map_err(wsf)?;

    let mut t0 = if realtime {
        start.arg_ns.max(now_ns())
    } else {
        0
    };
    let watchdog_ns = (args.watchdog_s * 1e9) as u64;
    let safety_timeout = scenario.faults.safety_timeout_cycles.max(1) as u64;
    let mut u_prev = Input::zeros();
    let (mut misses, mut late_actuations, mut rephased_periods) = (0u64, 0u64, 0u64);
    let (mut consecutive, mut safe_stops) = (0u64, 0u64);
    let mut cycles = 0u64;
    let mut stopped = false;
    let mut heartbeat = Heartbeat::new(rate, locked.is_ok());
    // The safe stop, once entered: (first cycle, plan).
    let mut safe: Option<(u64, SafeStop)> = None;
    let mut safe_request = false;
    // Deceleration of the safe stop: within u_max, and its own transient
    // within half of η̄ max (the liquid may already slosh when it starts).
    let a_budget = SafeStop::a_for_budget(
        0.5 * scenario.limits.eta_max,
        params.omega1,
        params.eta_gain,
    );
    let a_stop = [
        scenario.limits.u_max[0].min(a_budget),
        scenario.limits.u_max[1].min(a_budget),
    ];
    let (mut max_abs_u, mut non_finite_received, mut beyond_bound_received) = (0.0f64, 0u64, 0u64);
    let u_bound = scenario.limits.u_max[0].max(scenario.limits.u_max[1]);
    let u_hard = scenario.limits.u_hard();

    let alloc0 = slosh_wire::alloc::allocations();
    for k in 0..n {
        let mut deadline = t0 + k * period_ns;
        if realtime
            && sleep_until(deadline, sleep_mode) == Woke::Interrupted
            && member.stack().node().wait(Duration::ZERO).is_err()
        {
            stopped = true;
            break;
        }
        let wake = now_ns();
        if realtime {
            let late = wake.saturating_sub(deadline);
            hops.wake_late.record(late.max(1));
            if late > period_ns {
                // The machine lost the CPU for more than a period: shift the
                // schedule so that this period starts now.
                let skip = late / period_ns;
                rephased_periods += skip;
                t0 += skip * period_ns;
                deadline += skip * period_ns;
            }
        }
        let t = k as f64 * dt;
        let x = bridge.state();
        let q = bridge.measure();
        let m_pub = now_ns();
        meas.send(Measurement {
            seq: k,
            t,
            q: [q[0], q[1], q[2], q[3]],
            u_applied: [u_prev.x, u_prev.y],
            deadline_ns: if realtime { deadline } else { 0 },
            chain: Chain {
                m_pub,
                ..Default::default()
            },
        })
        .map_err(|e| ProcError::Failed(format!("measurement {k}: {e}")))?;
        let mut plant_ns = now_ns() - wake;

        // Wait for Actuation{k}.
        let need_by = deadline + period_ns;
        let give_up = m_pub + watchdog_ns;
        let mut got: Option<(Actuation, u64)> = None;
        if realtime {
            timer.arm_at(need_by);
        }
        loop {
            let now = now_ns();
            let remaining = if realtime {
                need_by.saturating_sub(now)
            } else {
                give_up.saturating_sub(now)
            };
            if remaining == 0 {
                break;
            }
            // Realtime: the timer ends the wait on time, this is a backstop.
            let timeout = if realtime {
                remaining + period_ns
            } else {
                remaining
            };
            let r = ws.wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(&g_wake) {
                        timer.clear();
                    }
                    if id.has_event_from(&g_act) {
                        act.clear_events();
                        while let Some(a) = act.next() {
                            if a.seq == k {
                                got = Some((a, now_ns()));
                            } else if a.seq < k {
                                late_actuations += 1;
                            }
                        }
                    }
                    if id.has_event_from(&g_ctl) {
                        while let Some(c) = member.next_control() {
                            if c.kind == control_kind::STOP {
                                stopped = true;
                            } else if c.kind == control_kind::SAFE_STOP {
                                safe_request = true;
                            }
                        }
                    }
                    CallbackProgression::Continue
                },
                Duration::from_nanos(timeout),
            );
            match r {
                Ok(WaitSetRunResult::Interrupt) | Ok(WaitSetRunResult::TerminationRequest) => {
                    stopped = true
                }
                Err(e) => return Err(ProcError::Failed(format!("waitset: {e}"))),
                _ => {}
            }
            if got.is_some() || stopped {
                break;
            }
        }
        if stopped {
            break;
        }
        let apply_start = now_ns();
        let (u, flags) = match got {
            Some((a, recv)) => {
                hops.record(&a.chain, recv);
                consecutive = 0;
                // The plant's own record of what reached it.
                if !(a.u[0].is_finite() && a.u[1].is_finite()) {
                    non_finite_received += 1;
                } else if a.u[0].abs().max(a.u[1].abs()) > u_hard {
                    beyond_bound_received += 1;
                }
                (Input::new(a.u[0], a.u[1]), a.flags)
            }
            None if !realtime => {
                return Err(ProcError::Failed(format!(
                "lockstep: no Actuation for cycle {k} within {} s (is the safety filter running?)",
                args.watchdog_s
            )))
            }
            None => {
                misses += 1;
                if miss_ns.len() < miss_ns.capacity() {
                    miss_ns.push(need_by);
                }
                consecutive += 1;
                if consecutive >= safety_timeout {
                    safe_request = true;
                }
                (u_prev, u32::MAX)
            }
        };
        if safe_request && safe.is_none() {
            safe = Some((
                k,
                SafeStop::plan(
                    bridge.container_velocity(),
                    a_stop,
                    params.omega1,
                    params.zeta1,
                ),
            ));
            member.status(status_state::SAFE_STOP, cycles, k);
        }
        // Once in the safe stop the bridge stays in it (latched).
        let (u, flags) = match &safe {
            Some((k0, stop)) => {
                safe_stops += 1;
                let tau = (k - k0) as f64 * dt;
                (
                    stop.input(tau, dt, bridge.container_velocity(), scenario.limits.u_max),
                    u32::MAX,
                )
            }
            None => (u, flags),
        };
        max_abs_u = max_abs_u.max(u.x.abs().max(u.y.abs()));
        bridge.apply(k, u);
        indices.push(t, &x, &reference.at(t));
        plant_ns += now_ns() - apply_start;
        hops.plant.record(plant_ns.max(1));
        if args.record && rows.len() < rows.capacity() {
            let mut xa = [0.0; 8];
            xa.copy_from_slice(x.as_slice());
            rows.push(Row {
                t,
                x: xa,
                u: [u.x, u.y],
                flags,
            });
        }
        u_prev = u;
        cycles = k + 1;
        heartbeat.beat(&member, cycles, k, &hops.plant);
    }
    let loop_allocations = slosh_wire::alloc::allocations() - alloc0;
    drop(g_act);
    drop(g_ctl);
    drop(g_wake);

    let x_final = bridge.state();
    indices.set_final(&x_final);
    let ind = indices.summary();
    let mut hop_json = serde_json::Map::new();
    for (name, h) in hops.all() {
        hop_json.insert(name.into(), json!(h.summary()));
        h.write_hgrm(&out.join(format!("{name}.hgrm")))
            .map_err(|e| ProcError::Failed(format!("{name}.hgrm: {e}")))?;
    }
    let result = json!({
        "process": "plant",
        "pid": std::process::id(),
        "memory_locked": locked.is_ok(),
        "memory_lock_error": locked.as_ref().err(),
        "mode": args.mode.name(),
        "cycles": cycles,
        "planned_cycles": start.arg,
        "stopped_early": stopped,
        "period_ns": period_ns,
        "t0_ns": t0,
        "deadline_misses": misses,
        "miss_deadlines_ns": miss_ns,
        "late_actuations": late_actuations,
        "rephased_periods": rephased_periods,
        "safe_stop_cycles": safe_stops,
        "safe_stop_from": safe.map(|(k, _)| k),
        "max_abs_u_applied": max_abs_u,
        "u_max": u_bound,
        "non_finite_received": non_finite_received,
        "beyond_bound_received": beyond_bound_received,
        "v_final": bridge.container_velocity(),
        "spin_us": args.spin_us,
        "loop_allocations": loop_allocations,
        "seed": seed,
        "t_f": t_f,
        "hist": hop_json,
        "indices": ind,
        "x_final": x_final.as_slice(),
    });
    write_json(&out, "plant.json", &result)?;
    if args.record {
        let rows_json: Vec<_> = rows
            .iter()
            .map(|r| json!({"t": r.t, "x": r.x, "u": r.u, "flags": r.flags}))
            .collect();
        write_json(&out, "plant_rows.json", &json!(rows_json))?;
    }
    member.status(status_state::EXITED, cycles, cycles.saturating_sub(1));
    Ok(())
}
