//! Start-up and supervision of a run: spawn every process off the chain,
//! turn status samples, child exits and `slosh swap` requests into events
//! for the [`Supervisor`] (which decides when every process is prepared,
//! where it runs, and what each exit means) and execute the actions it
//! returns until the run ends.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use slosh_control::sim::run_steps;
use slosh_control::Law;
use slosh_model::Reference;
use slosh_node::clock::now_ns;
use slosh_wire::{control_kind, Control, Member, Mode, ProcessKind, Status, Sub, TrajectorySample};

use crate::canary::{self, CanaryLog};
use crate::children::{reap, stop_all, Reaped};
use crate::exec::Exec;
use crate::supervisor::{Action, Event, Origin, Policy, Supervisor};
use crate::{live_status, probe, rundir, LaunchError, Spec};

/// How long the active controller may stay silent (the fallback law
/// drives meanwhile) before the scenario's policy acts.
const SILENCE_GRACE_NS: u64 = 200_000_000;

/// How long every process may take to be prepared (the planner plans a
/// time-optimal trajectory meanwhile).
const STARTUP_NS: u64 = 300_000_000_000;

/// What the supervised run produced, before its files are read.
pub struct Outcome {
    /// How every process ended.
    pub processes: Vec<Reaped>,
    /// Law of every controller id started.
    pub laws: BTreeMap<u32, Law>,
    /// The launcher's own alarms (process exits, policy actions).
    pub alarms: Vec<slosh_node::report::AlarmRecord>,
    /// Health of every process (heartbeats, last state, exit).
    pub health: Value,
    /// Where each process ran and why.
    pub placement: Value,
    pub canary: Option<CanaryLog>,
    pub probe: Option<slosh_node::stats::Summary>,
    pub probe_error: Option<String>,
    pub period_ns: u64,
    pub interrupted: bool,
}

fn listener<T: slosh_wire::services::Topical>(
    s: &Sub<T>,
) -> Result<&iceoryx2::port::listener::Listener<slosh_wire::Slosh>, LaunchError> {
    s.listener()
        .ok_or_else(|| LaunchError::Failed("subscriber without a listener".into()))
}

fn wire(e: slosh_wire::WireError) -> LaunchError {
    LaunchError::Failed(e.to_string())
}

/// Every process of the run, with its arguments, in start order.
fn processes(l: &Spec, sup: &mut Supervisor) -> Vec<(ProcessKind, u32, Vec<String>)> {
    let mode = l.mode.name().to_string();
    let mut plant_args = l.common();
    plant_args.extend([
        "--mode".into(),
        mode.clone(),
        "--seed".into(),
        l.seed.to_string(),
        "--spin-us".into(),
        l.spin_us.to_string(),
        "--bridge".into(),
        l.bridge.name().into(),
    ]);
    if let Some(p) = &l.bridge_profile {
        plant_args.extend(["--bridge-profile".into(), p.display().to_string()]);
    }
    if l.plant_rows {
        plant_args.push("--record".into());
    }
    if l.record.is_some() && l.mode != Mode::Realtime {
        plant_args.push("--paced-by-recorder".into());
    }
    let mut first_extra: Vec<String> = Vec::new();
    for i in &l.inject {
        first_extra.extend(["--inject".into(), i.clone()]);
    }
    let mut safety_args = l.common();
    safety_args.extend([
        "--cbf".into(),
        l.cbf.map(|c| c.name()).unwrap_or("none").to_string(),
        "--active".into(),
        "1".into(),
        "--mode".into(),
        mode,
    ]);
    // Scheduled swaps: their controllers are prepared with the others.
    let mut prepared: Vec<(u32, Law, u64)> = Vec::new();
    for s in &l.scheduled {
        let id = sup.reserve(s.law);
        safety_args.extend(["--swap-at".into(), format!("{id}@{}", s.from)]);
        prepared.push((id, s.law, s.from));
    }
    let mut planner_args = l.common();
    if l.allow_infeasible {
        planner_args.push("--allow-infeasible".into());
    }
    for r in &l.retarget {
        planner_args.extend(["--retarget".into(), r.to_string()]);
    }
    let mut plan = vec![
        (ProcessKind::Planner, 0, planner_args),
        (ProcessKind::Plant, 0, plant_args),
        (ProcessKind::Eso, 0, l.common()),
        (
            ProcessKind::Controller,
            1,
            l.controller_args(l.controller, 1, &first_extra),
        ),
        (ProcessKind::Safety, 0, safety_args),
    ];
    if l.record.is_some() || l.live.is_some() {
        let mut v = l.common();
        if let Some(file) = &l.record {
            v.extend(["--file".into(), file.display().to_string()]);
        }
        if let Some(addr) = &l.live {
            v.extend(["--live".into(), addr.clone()]);
            v.extend(["--live-grace".into(), l.live_grace_s.to_string()]);
            tracing::info!("live view on ws://{addr} (Foxglove: Open connection)");
        }
        v.extend([
            "--git-rev".into(),
            l.git_rev.clone(),
            "--mode".into(),
            l.mode.to_string(),
            "--controller".into(),
            l.controller.name().into(),
            "--cbf".into(),
            slosh_control::cbf::filter_name(l.cbf).into(),
        ]);
        plan.push((ProcessKind::Recorder, 0, v));
    }
    for (id, law, from) in prepared {
        let mut extra = vec!["--from-cycle".to_string(), from.to_string()];
        extra.extend(l.swap_extra(None));
        plan.push((
            ProcessKind::Controller,
            id,
            l.controller_args(law, id, &extra),
        ));
    }
    plan
}

/// Start, supervise and stop one run; `progress(cycle, of)` hears the
/// plant's progress (of = 0: until STOP).
pub fn supervise(l: &Spec, progress: &mut dyn FnMut(u64, u64)) -> Result<Outcome, LaunchError> {
    // The launcher holds every service for the whole run, so the processes
    // can come and go (a swap) without the services disappearing.
    let member = Member::join(&l.run, ProcessKind::Launcher, 0).map_err(wire)?;
    let _services = member.stack().open_all().map_err(wire)?;
    let status: Sub<Status> = member.stack().subscriber::<Status>().map_err(wire)?;
    let control = member.stack().publisher::<Control>().map_err(wire)?;
    let traj_sub = member
        .stack()
        .subscriber_quiet::<TrajectorySample>()
        .map_err(wire)?;
    let requests: Sub<Control> = member.stack().subscriber::<Control>().map_err(wire)?;

    let realtime = l.mode == Mode::Realtime;
    let rate = l.scenario.loop_.rate_hz;
    let period_ns = (1e9 / rate).round() as u64;
    let mut sup = Supervisor::new(
        l.controller,
        Policy {
            on_silent: l.scenario.faults.on_controller_silent.clone(),
            grace_ns: SILENCE_GRACE_NS,
            gains: l.gains.clone(),
            max_attempts: 3,
            period_ns,
            startup_ns: STARTUP_NS,
        },
    );
    let plan = processes(l, &mut sup);
    let mut x = Exec {
        spec: l,
        children: Vec::new(),
        control: &control,
        status_pub: member.stack().publisher::<Status>().ok(),
        control_seq: 0,
        sup,
        health: BTreeMap::new(),
        locked: BTreeMap::new(),
        alarms: Vec::new(),
        replies: 0,
        last_cycle: 0,
        proceed: false,
        ended: None,
    };
    // Stops and reaps what was started, then `e`.
    let fail_early = |x: &mut Exec, e: LaunchError| -> Result<Outcome, LaunchError> {
        stop_all(x.control, &mut x.control_seq);
        reap(&mut x.children, Duration::from_millis(1500));
        Err(e)
    };
    for (kind, id, args) in &plan {
        if let Err(e) = x.start(*kind, *id, args) {
            return fail_early(&mut x, e);
        }
    }

    // Start-up: every process reports READY when prepared (the planner
    // after planning, the others after joining, building and locking
    // memory); the supervisor then places each and lets the run proceed.
    while !x.proceed {
        while let Some(s) = status.next() {
            x.on_status(&s);
        }
        x.check_children();
        x.step(Event::Tick);
        if let Some(Err(f)) = x.ended.take() {
            return fail_early(&mut x, f.into());
        }
        if x.proceed {
            break;
        }
        if member
            .stack()
            .node()
            .wait(Duration::from_millis(5))
            .is_err()
        {
            return fail_early(
                &mut x,
                LaunchError::Interrupted("during start-up, before the loop ran".into()),
            );
        }
    }
    status.clear_events();
    let t_ready = Instant::now();
    let traj = loop {
        if let Some(t) = traj_sub.next_in_place() {
            break t;
        }
        if t_ready.elapsed() > Duration::from_secs(10) {
            return fail_early(&mut x, LaunchError::Failed("no trajectory".into()));
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    // Scheduled replans come after the first plan: the run follows the last.
    let mut t_f = traj.payload().trajectory.duration();
    drop(traj);
    while let Some(t) = traj_sub.next_in_place() {
        t_f = t_f.max(t.payload().trajectory.duration());
    }
    // 0 = until STOP (--hold).
    let cycles = match l.duration {
        _ if l.hold => 0,
        Some(d) => (d * rate).ceil().max(1.0) as u64,
        None => run_steps(&l.scenario, t_f) as u64,
    };
    // What the canary keeps: a held run keeps the first 10^7 periods.
    let cycles_kept = if l.hold { 10_000_000 } else { cycles };
    let chain_cpu = l.placement.chain_cpu();
    let (probe, probe_error) = if realtime && l.probe {
        match probe::wake_probe(&l.run, chain_cpu, l.fifo, 1000, Duration::from_micros(500)) {
            Ok(p) => (Some(p.summary()), None),
            Err(e) => (None, Some(e)),
        }
    } else {
        (None, None)
    };

    // START: period 0 begins 20 ms from now (every process is idle by then).
    let t0 = now_ns() + 20_000_000;
    let canary = realtime.then(|| {
        canary::Canary::beside_chain(
            t0,
            period_ns,
            &l.placement,
            l.fifo,
            (cycles_kept as usize).min(10_000_000) + 1000,
        )
    });
    x.control_seq += 1;
    control
        .send(Control {
            seq: x.control_seq,
            stamp_ns: now_ns(),
            kind: control_kind::START,
            target: 0,
            arg: cycles,
            arg_ns: t0,
            // Without --duration the plant runs to the last plan's end.
            arg_f64: if l.duration.is_none() && !l.hold {
                control_kind::START_FOLLOW_PLAN
            } else {
                0.0
            },
        })
        .map_err(|e| LaunchError::Failed(format!("START: {e}")))?;

    // `slosh ps` and `slosh status` read what the launcher sees.
    let started_ms = live_status::unix_ms();
    let mut status_due = Instant::now();
    progress(0, cycles);
    // Supervise: sleep on the Status and request listeners until the plant
    // is done, Ctrl-C, a failure or the wall-clock limit.
    let mut limit = if l.hold {
        Duration::MAX
    } else if realtime {
        Duration::from_secs_f64(cycles as f64 / rate + 30.0)
    } else {
        Duration::from_secs(1800)
    };
    let t_run = Instant::now();
    let wait_failed = |e: slosh_node::ProcError| LaunchError::Failed(e.to_string());
    let mut wait = slosh_node::wait::Wait::new().map_err(wait_failed)?;
    let g = wait.listener(listener(&status)?).map_err(wait_failed)?;
    let g_req = wait.listener(listener(&requests)?).map_err(wait_failed)?;
    let plant_pid = x.pid_of(ProcessKind::Plant, 0).unwrap_or(0);
    let mut interrupted = false;
    let mut failure: Option<LaunchError> = None;
    loop {
        let woke = match wait.within(Duration::from_millis(20)) {
            Ok(w) => w,
            Err(e) => {
                failure = Some(LaunchError::Failed(e.to_string()));
                break;
            }
        };
        if woke.stop {
            interrupted = true;
            break;
        }
        if woke.has(g) {
            status.clear_events();
            while let Some(s) = status.next() {
                if s.pid == plant_pid {
                    match s.said() {
                        Some(slosh_wire::Said::Life(
                            slosh_wire::Life::Exited | slosh_wire::Life::Done,
                        )) => {
                            x.ended.get_or_insert(Ok(()));
                        }
                        Some(slosh_wire::Said::Life(slosh_wire::Life::Running)) => {
                            progress(s.last_seq.min(cycles), cycles)
                        }
                        _ => {}
                    }
                }
                x.on_status(&s);
            }
        }
        if woke.has(g_req) {
            requests.clear_events();
            while let Some(c) = requests.next() {
                if c.kind == control_kind::SWAP_REQUEST && c.target == ProcessKind::Launcher as u32
                {
                    on_request(&mut x, &c);
                }
            }
        }
        x.step(Event::Tick);
        if Instant::now() >= status_due {
            if let Err(e) = live_status::write(&l.run, &run_status(&x, cycles, started_ms)) {
                tracing::debug!("status file: {e}");
            }
            status_due = Instant::now() + Duration::from_millis(live_status::EVERY_MS);
        }
        if x.ended.is_none() {
            x.check_children();
        }
        match x.ended.take() {
            Some(Ok(())) => break,
            Some(Err(f)) => {
                failure = Some(f.into());
                break;
            }
            None => {}
        }
        // A live replan moves the end of the move (and of the run).
        while let Some(t) = traj_sub.next_in_place() {
            let end = t.payload().trajectory.duration();
            if realtime && l.duration.is_none() && !l.hold && end > t_f {
                limit += Duration::from_secs_f64(end - t_f);
                t_f = end;
            }
        }
        if t_run.elapsed() > limit {
            // What the launcher saw last, so that a stalled run says where.
            let st = run_status(&x, cycles, started_ms);
            let running: Vec<&str> = st
                .processes
                .iter()
                .filter(|p| p.running)
                .map(|p| p.name.as_str())
                .collect();
            failure = Some(LaunchError::Failed(format!(
                "the run did not finish within {} s: newest cycle reported {} of {}, still running: {}; alarms {}{}",
                limit.as_secs(),
                st.cycle,
                st.cycles,
                running.join(", "),
                st.alarms,
                st.last_alarm.map(|a| format!(", last: {a}")).unwrap_or_default()
            )));
            break;
        }
    }
    // The canary measures the loop's periods, not the teardown: the
    // children exiting (unlocking and unmapping their memory) stall the
    // chain's core for 6-13 ms just after the last period of every run.
    // Up to the end of the last period a process reported (the plant's
    // last cycle when it finished).
    let end_ns = t0.saturating_add((x.last_cycle + 1).saturating_mul(period_ns));
    let canary = canary.map(|c| c.finish_before(end_ns));
    if let Some((at, woke)) = canary
        .as_ref()
        .and_then(|c| c.late_spans.iter().max_by_key(|(at, woke)| woke - at))
    {
        tracing::debug!(
            "canary: latest wake-up {:.0} µs late, in period {} of {cycles}",
            (woke - at) as f64 / 1e3,
            at.saturating_sub(t0) / period_ns
        );
    }
    stop_all(x.control, &mut x.control_seq);
    let grace = Duration::from_secs_f64(if l.live.is_some() {
        l.live_grace_s
    } else {
        0.0
    });
    if !grace.is_zero() && !interrupted {
        tracing::info!(
            "the live view stays open {:.0} s after the run (Ctrl-C closes it)",
            grace.as_secs_f64()
        );
    }
    // The recorder is not asked to stop before its grace is over.
    let processes = reap(&mut x.children, Duration::from_millis(2500) + grace);
    if let Some(f) = failure {
        return Err(f);
    }
    for (c, r) in x.children.iter().zip(&processes) {
        if r.code != Some(0) && !interrupted && !c.faulted {
            return Err(LaunchError::Failed(format!(
                "{} exited with {}; see its message above",
                c.key(),
                r.code
                    .map(|c| c.to_string())
                    .unwrap_or_else(|| "a signal".into())
            )));
        }
    }
    let now = now_ns();
    let health: Value = x
        .children
        .iter()
        .zip(&processes)
        .map(|(c, r)| {
            let h = x.health.get(&r.pid);
            json!({
                "name": c.kind.name(), "pid": r.pid, "id": c.id, "exit_code": r.code, "faulted": c.faulted,
                "heartbeats": h.map_or(0, |h| h.0), "last_state": h.map(|h| h.1),
                "last_heartbeat_age_ms": h.map(|h| (now.saturating_sub(h.2)) as f64 * 1e-6),
                "memory_locked": x.locked.get(&r.pid),
            })
        })
        .collect::<Vec<_>>()
        .into();
    let placement: Value = x
        .children
        .iter()
        .map(|c| {
            let last = c.placed.last();
            (
                c.key(),
                json!({
                    "pid": c.pid(),
                    "cpu": last.and_then(|p| p.cpu),
                    "fifo": last.and_then(|p| p.fifo),
                    "why": last.map(|p| p.why.clone()),
                    "errors": c.placed.iter().flat_map(|p| p.errors.clone()).collect::<Vec<_>>(),
                    "memory_locked": x.locked.get(&c.pid()),
                    "history": c.placed,
                }),
            )
        })
        .collect::<serde_json::Map<_, _>>()
        .into();
    Ok(Outcome {
        processes,
        laws: x.sup.laws().clone(),
        alarms: x.alarms,
        health,
        placement,
        canary,
        probe,
        probe_error,
        period_ns,
        interrupted,
    })
}

/// A `slosh swap` request: step the supervisor with it.
fn on_request(x: &mut Exec, c: &Control) {
    match Law::from_code(c.arg as u32) {
        Some(law) => {
            // `slosh swap --gains` leaves its file under this name (only a
            // regular file of this user counts).
            let gains: Option<PathBuf> = rundir::swap_gains_path(&x.spec.run, c.seq)
                .ok()
                .filter(|p| rundir::read_private(p).is_some());
            x.step(Event::Request {
                law,
                gains,
                origin: Origin::Cli(c.seq),
            });
        }
        None => x.execute(vec![Action::Reply { seq: c.seq, id: 0 }]),
    }
}

/// The run as `slosh ps` and `slosh status` show it.
fn run_status(x: &Exec, cycles: u64, started_ms: u64) -> live_status::RunStatus {
    let l = x.spec;
    let active = x.sup.active();
    let law = |id: u32| x.sup.laws().get(&id).map_or("fallback", |l| l.name());
    live_status::RunStatus {
        schema: 1,
        run: l.run.as_str().into(),
        launcher_pid: std::process::id(),
        mode: l.mode.name().into(),
        scenario: l.scenario_shown.clone(),
        set: l.set_shown.clone(),
        active_id: active,
        active_law: law(active).into(),
        swapping_to: x.sup.swapping(),
        cycle: x.last_cycle,
        cycles,
        hold: l.hold,
        rate_hz: l.scenario.loop_.rate_hz,
        chain_cpu: l.placement.chain_cpu(),
        fifo: l.fifo,
        processes: x
            .children
            .iter()
            .map(|c| live_status::ProcessState {
                name: c.kind.name().into(),
                id: c.id,
                pid: c.pid(),
                running: c.exited.is_none(),
                retired: c.kind == ProcessKind::Controller && x.sup.was_retired(c.id),
            })
            .collect(),
        alarms: x.alarms.len(),
        last_alarm: x.alarms.last().map(|r| r.text.clone()),
        started_unix_ms: started_ms,
        updated_unix_ms: live_status::unix_ms(),
    }
}
