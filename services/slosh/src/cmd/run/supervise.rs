//! Start-up and supervision of a run: spawn every process off the chain,
//! wait until each is prepared (READY), place it, START, then turn status
//! samples, child exits and `slosh swap` requests into events for the
//! [`Supervisor`] and execute the actions it returns, with the CPU budget
//! deciding where a controller runs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use slosh_control::gated::{cycle_of, warmup_start};
use slosh_control::sim::run_steps;
use slosh_control::Law;
use slosh_model::Reference;
use slosh_node::clock::now_ns;
use slosh_scenario::Scenario;
use slosh_wire::{
    control_kind, Control, Life, Member, ProcessKind, RunName, Said, Status, Sub, TrajectorySample,
};

use super::args::{Args, Mode, Placement};
use super::children::{reap, spawn, stop_all};
use super::exec::Exec;
use super::supervisor::{Action, Event, Origin, Policy, Supervisor};
use super::{canary, live_status, probe, rundir, swap_gains_path, Outcome};
use crate::CliError;

/// Share of the period the chain's core may spend computing (sum of the
/// stages' compute p99): a controller whose p99 would push the chain past
/// it stays on the other core (cross-core hops instead of a late chain).
pub const CHAIN_BUDGET: f64 = 0.5;

/// Share of the period a controller's own compute p99 may take at all: a
/// law slower than this fits on no core and its swap is refused.
pub const LAW_BUDGET: f64 = 0.9;

/// How long the active controller may stay silent (the fallback law
/// drives meanwhile) before the scenario's policy acts.
const SILENCE_GRACE_NS: u64 = 200_000_000;

/// A swap prepared before the run: its law, the switch cycle and the
/// first cycle of its warm-up.
#[derive(Debug, Clone, Copy)]
pub struct Scheduled {
    law: Law,
    switch_at: u64,
    from: u64,
}

/// Check `--swap LAW@T` against the scenario: the warm-up of each must fit
/// after the start and after the previous switch.
pub fn schedule(swaps: &[(Law, f64)], scenario: &Scenario) -> Result<Vec<Scheduled>, CliError> {
    let rate = scenario.loop_.rate_hz;
    let warmup = scenario.faults.swap_warmup_cycles.max(1);
    let mut v: Vec<(Law, f64)> = swaps.to_vec();
    v.sort_by(|a, b| a.1.total_cmp(&b.1));
    let mut out: Vec<Scheduled> = Vec::new();
    for (law, t) in v {
        let switch_at = cycle_of(t, rate);
        let from = warmup_start(switch_at, warmup);
        let earliest = out.last().map_or(1, |p| p.switch_at + 1);
        if from < earliest {
            return Err(CliError::Input(format!(
                "--swap {law}@{t}: its {warmup}-cycle warm-up (faults.swap_warmup_cycles) must start after {}",
                if out.is_empty() { "cycle 0".to_string() } else { format!("the previous switch (cycle {})", earliest - 1) }
            )));
        }
        out.push(Scheduled {
            law,
            switch_at,
            from,
        });
    }
    Ok(out)
}

/// Everything a run is launched with.
pub struct Launch<'a> {
    pub a: &'a Args,
    pub scenario: &'a Scenario,
    pub run: &'a RunName,
    pub out: &'a Path,
    pub bins: &'a Path,
    pub placement: &'a Placement,
    pub fifo: Option<i32>,
    pub scheduled: Vec<Scheduled>,
}

impl Launch<'_> {
    pub fn common(&self) -> Vec<String> {
        vec![
            "--run".into(),
            self.run.as_str().into(),
            "--scenario".into(),
            self.a.scenario_run.display().to_string(),
            "--out".into(),
            self.out.display().to_string(),
        ]
    }

    pub fn controller_args(&self, law: Law, id: u32, extra: &[String]) -> Vec<String> {
        let mut v = self.common();
        v.extend([
            "--law".into(),
            law.name().into(),
            "--id".into(),
            id.to_string(),
        ]);
        v.extend(extra.iter().cloned());
        v
    }
}

fn listener<T: slosh_wire::services::Topical>(
    s: &Sub<T>,
) -> Result<&iceoryx2::port::listener::Listener<slosh_wire::Slosh>, CliError> {
    s.listener()
        .ok_or_else(|| CliError::Failed("subscriber without a listener".into()))
}

fn wire(e: slosh_wire::WireError) -> CliError {
    CliError::Failed(e.to_string())
}

/// Start, supervise and stop one run.
pub fn supervise(l: &Launch) -> Result<Outcome, CliError> {
    let a = l.a;
    let scenario = l.scenario;
    // The launcher holds every service for the whole run, so the processes
    // can come and go (a swap) without the services disappearing.
    let member = Member::join(l.run, ProcessKind::Launcher, 0).map_err(wire)?;
    let _services = member.stack().open_all().map_err(wire)?;
    let status: Sub<Status> = member.stack().subscriber::<Status>().map_err(wire)?;
    let control = member.stack().publisher::<Control>().map_err(wire)?;
    let traj_sub = member
        .stack()
        .subscriber_quiet::<TrajectorySample>()
        .map_err(wire)?;
    let requests: Sub<Control> = member.stack().subscriber::<Control>().map_err(wire)?;

    let realtime = a.mode == Mode::Realtime;
    let mode = a.mode.name().to_string();
    let seed = a.seed.unwrap_or(scenario.disturbance.seed).to_string();
    let cbf = a.cbf.map(|c| c.name()).unwrap_or("none").to_string();
    let mut plant_args = l.common();
    plant_args.extend([
        "--mode".into(),
        mode.clone(),
        "--seed".into(),
        seed,
        "--spin-us".into(),
        a.spin_us.to_string(),
        "--bridge".into(),
        a.bridge.name().into(),
    ]);
    if let Some(p) = &a.bridge_profile {
        plant_args.extend(["--bridge-profile".into(), p.display().to_string()]);
    }
    if a.plant_rows {
        plant_args.push("--record".into());
    }
    if a.record.is_some() && a.mode != Mode::Realtime {
        plant_args.push("--paced-by-recorder".into());
    }
    let mut sup = Supervisor::new(
        a.controller,
        Policy {
            on_silent: scenario.faults.on_controller_silent.clone(),
            grace_ns: SILENCE_GRACE_NS,
            gains: a.gains.clone(),
            max_attempts: 3,
        },
    );
    let mut first_extra: Vec<String> = Vec::new();
    for i in &a.inject {
        first_extra.extend(["--inject".into(), i.clone()]);
    }
    let mut safety_args = l.common();
    safety_args.extend([
        "--cbf".into(),
        cbf,
        "--active".into(),
        "1".into(),
        "--mode".into(),
        mode,
    ]);
    // Scheduled swaps: their controllers are prepared with the others.
    let mut prepared: Vec<(u32, Scheduled)> = Vec::new();
    for s in &l.scheduled {
        let id = sup.reserve(s.law);
        safety_args.extend(["--swap-at".into(), format!("{id}@{}", s.from)]);
        prepared.push((id, *s));
    }
    let mut plan: Vec<(&'static str, u32, Vec<String>)> = vec![
        ("planner", 0, {
            let mut v = l.common();
            if l.a.allow_infeasible {
                v.push("--allow-infeasible".into());
            }
            for r in &l.a.retarget {
                v.extend(["--retarget".into(), r.to_string()]);
            }
            v
        }),
        ("plant", 0, plant_args),
        ("eso", 0, l.common()),
        (
            "controller",
            1,
            l.controller_args(a.controller, 1, &first_extra),
        ),
        ("safety", 0, safety_args),
    ];
    if a.record.is_some() || a.live.is_some() {
        let mut v = l.common();
        if let Some(file) = &a.record {
            v.extend(["--file".into(), file.display().to_string()]);
        }
        if let Some(addr) = &a.live {
            v.extend(["--live".into(), addr.clone()]);
            tracing::info!("live view on ws://{addr} (Foxglove: Open connection)");
        }
        v.extend([
            "--git-rev".into(),
            env!("SLOSH_GIT_REV").into(),
            "--mode".into(),
            a.mode.to_string(),
            "--controller".into(),
            a.controller.name().into(),
            "--cbf".into(),
            slosh_control::cbf::filter_name(a.cbf).into(),
        ]);
        plan.push(("recorder", 0, v));
    }
    for (id, s) in &prepared {
        let mut extra = vec!["--from-cycle".to_string(), s.from.to_string()];
        if let Some(g) = &a.gains {
            extra.extend(["--gains".into(), g.display().to_string()]);
        }
        for i in &a.inject_swap {
            extra.extend(["--inject".into(), i.clone()]);
        }
        plan.push(("controller", *id, l.controller_args(s.law, *id, &extra)));
    }
    let rate = scenario.loop_.rate_hz;
    let period_ns = (1e9 / rate).round() as u64;
    let mut x = Exec {
        l,
        children: Vec::new(),
        control: &control,
        status_pub: member.stack().publisher::<Status>().ok(),
        control_seq: 0,
        sup,
        p99: BTreeMap::new(),
        health: BTreeMap::new(),
        locked: BTreeMap::new(),
        alarms: Vec::new(),
        replies: 0,
        last_cycle: 0,
        period_ns,
    };
    let fail_early = |x: &mut Exec, msg: String| -> Result<Outcome, CliError> {
        stop_all(x.control, &mut x.control_seq);
        reap(&mut x.children, Duration::from_secs(3));
        if msg.contains("(exit code 2)") {
            Err(CliError::Input(msg))
        } else if msg.starts_with("planner") && msg.contains("(exit code 3)") {
            Err(CliError::Violated(
                "the planner refused an infeasible plan (its reasons are above; --allow-infeasible runs it anyway)".into(),
            ))
        } else {
            Err(CliError::Failed(msg))
        }
    };
    for (name, id, args) in &plan {
        match spawn(l.bins, name, *id, args, l.placement) {
            Ok(s) => x.children.push(s),
            Err(e) => {
                stop_all(x.control, &mut x.control_seq);
                reap(&mut x.children, Duration::from_secs(3));
                return Err(e);
            }
        }
    }

    // Wait until every process reported READY (prepared: the planner after
    // planning, the others after joining, building and locking memory);
    // only then does each get its real-time placement.
    let mut ready: Vec<bool> = vec![false; x.children.len()];
    let t_ready = Instant::now();
    while !ready.iter().all(|r| *r) {
        while let Some(s) = status.next() {
            if s.said() == Some(Said::Life(Life::Ready)) {
                if let Some(i) = x.children.iter().position(|c| c.pid() == s.pid) {
                    ready[i] = true;
                    x.locked.insert(s.pid, s.memory_locked != 0);
                    if s.compute_p99_ns > 0 {
                        x.p99.insert(s.pid, s.compute_p99_ns);
                    }
                }
            }
        }
        let exited = x.children.iter_mut().find_map(|c| {
            c.child
                .try_wait()
                .ok()
                .flatten()
                .map(|st| (c.name, st.code()))
        });
        if let Some((name, code)) = exited {
            let msg = format!(
                "{name} exited during startup ({}); see its message above",
                code.map(|c| format!("exit code {c}"))
                    .unwrap_or_else(|| "killed".into())
            );
            return fail_early(&mut x, msg);
        }
        if member
            .stack()
            .node()
            .wait(Duration::from_millis(5))
            .is_err()
        {
            // Stops and reaps the children; its own error is not the story.
            let _ = fail_early(&mut x, String::new());
            return Err(CliError::Interrupted(
                "during start-up, before the loop ran".into(),
            ));
        }
        if t_ready.elapsed() > Duration::from_secs(300) {
            let missing: Vec<_> = x
                .children
                .iter()
                .zip(&ready)
                .filter(|(_, r)| !**r)
                .map(|(c, _)| c.name)
                .collect();
            return fail_early(
                &mut x,
                format!("not ready after 300 s: {}", missing.join(", ")),
            );
        }
    }
    status.clear_events();
    for c in x.children.iter_mut() {
        match (c.name, c.id) {
            // Off the chain at normal priority, where they were started.
            ("planner", _) | ("recorder", _) => {}
            ("controller", id) if id != 1 => c.place(
                "ready",
                l.placement.off_chain_cpu(),
                l.fifo,
                "prepared for a scheduled swap: shadows on the other core at the chain's priority"
                    .into(),
            ),
            (name, _) => c.place(
                "ready",
                l.placement.cpu.get(name).copied(),
                l.fifo,
                "chain stage".into(),
            ),
        }
    }
    let traj = loop {
        if let Some(t) = traj_sub.next_in_place() {
            break t;
        }
        if t_ready.elapsed() > Duration::from_secs(310) {
            return fail_early(&mut x, "no trajectory".into());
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
    let cycles = match a.duration {
        _ if a.hold => 0,
        Some(d) => (d * rate).ceil().max(1.0) as u64,
        None => run_steps(scenario, t_f) as u64,
    };
    // What the canary keeps: a held run keeps the first 10^7 periods.
    let cycles_kept = if a.hold { 10_000_000 } else { cycles };
    let chain_cpu = l.placement.chain_cpu();
    let (probe, probe_error) = if realtime && !a.no_probe {
        match probe::wake_probe(l.run, chain_cpu, l.fifo, 1000, Duration::from_micros(500)) {
            Ok(p) => (Some(p.summary()), None),
            Err(e) => (None, Some(e)),
        }
    } else {
        (None, None)
    };

    // START: period 0 begins 20 ms from now (every process is idle by then).
    let t0 = now_ns() + 20_000_000;
    let canary = realtime.then(|| {
        canary::Canary::start(
            t0,
            period_ns,
            l.placement.cpu.get("canary").copied().or(chain_cpu),
            l.fifo,
            period_ns / 4,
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
            arg_f64: if a.duration.is_none() && !a.hold {
                control_kind::START_FOLLOW_PLAN
            } else {
                0.0
            },
        })
        .map_err(|e| CliError::Failed(format!("START: {e}")))?;

    // `slosh ps` and `slosh status` read what the launcher sees.
    let started_ms = live_status::unix_ms();
    let mut status_due = Instant::now();
    // The move's progress (cycles the plant has run) on a terminal.
    let bar = crate::cmd::progress::bar(cycles, "cycles", a.json || a.hold);
    // Supervise: sleep on the Status and request listeners until the plant
    // is done, Ctrl-C, a failure or the wall-clock limit.
    let mut limit = if a.hold {
        Duration::MAX
    } else if realtime {
        Duration::from_secs_f64(cycles as f64 / rate + 30.0)
    } else {
        Duration::from_secs(1800)
    };
    let t_run = Instant::now();
    let wait_failed = |e: slosh_node::ProcError| CliError::Failed(e.to_string());
    let mut wait = slosh_node::wait::Wait::new().map_err(wait_failed)?;
    let g = wait.listener(listener(&status)?).map_err(wait_failed)?;
    let g_req = wait.listener(listener(&requests)?).map_err(wait_failed)?;
    let plant_pid = x.pid_of("plant", 0).unwrap_or(0);
    let mut interrupted = false;
    let mut failure: Option<String> = None;
    loop {
        let mut got: Vec<Status> = Vec::new();
        let mut reqs: Vec<Control> = Vec::new();
        let woke = match wait.within(Duration::from_millis(20)) {
            Ok(w) => w,
            Err(e) => {
                failure = Some(e.to_string());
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
                got.push(s);
            }
        }
        if woke.has(g_req) {
            requests.clear_events();
            while let Some(c) = requests.next() {
                if c.kind == control_kind::SWAP_REQUEST && c.target == ProcessKind::Launcher as u32
                {
                    reqs.push(c);
                }
            }
        }
        let mut plant_done = false;
        for s in &got {
            match (s.pid == plant_pid, s.said()) {
                (true, Some(Said::Life(Life::Exited | Life::Done))) => plant_done = true,
                (true, Some(Said::Life(Life::Running))) => bar.set_position(s.last_seq.min(cycles)),
                _ => {}
            }
            x.on_status(s);
        }
        for c in &reqs {
            match Law::from_code(c.arg as u32) {
                Some(law) => {
                    // `slosh swap --gains` leaves its file under this name
                    // (only a regular file of this user counts).
                    let gains: Option<PathBuf> = swap_gains_path(l.run, c.seq)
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
        x.step(Event::Tick);
        if Instant::now() >= status_due {
            if let Err(e) = live_status::write(l.run, &run_status(&x, cycles, started_ms)) {
                tracing::debug!("status file: {e}");
            }
            status_due = Instant::now() + Duration::from_millis(live_status::EVERY_MS);
        }
        if plant_done {
            break;
        }
        match x.check_children() {
            Ok(true) => break,
            Ok(false) => {}
            Err(f) => {
                failure = Some(f);
                break;
            }
        }
        // A live replan moves the end of the move (and of the run).
        while let Some(t) = traj_sub.next_in_place() {
            let end = t.payload().trajectory.duration();
            if realtime && a.duration.is_none() && !a.hold && end > t_f {
                limit += Duration::from_secs_f64(end - t_f);
                t_f = end;
            }
        }
        if t_run.elapsed() > limit {
            failure = Some(format!(
                "the run did not finish within {} s",
                limit.as_secs()
            ));
            break;
        }
    }
    bar.finish_and_clear();
    stop_all(x.control, &mut x.control_seq);
    let processes = reap(&mut x.children, Duration::from_secs(5));
    let canary = canary.map(|c| c.finish());
    if let Some(f) = failure {
        return Err(CliError::Failed(f));
    }
    for (c, (name, _, code)) in x.children.iter().zip(&processes) {
        if *code != Some(0) && !interrupted && !c.faulted {
            return Err(CliError::Failed(format!(
                "{name} exited with {}; see its message above",
                code.map(|c| c.to_string())
                    .unwrap_or_else(|| "a signal".into())
            )));
        }
    }
    let now = now_ns();
    let health: Value = x
        .children
        .iter()
        .zip(&processes)
        .map(|(c, (name, pid, code))| {
            let h = x.health.get(pid);
            json!({
                "name": name, "pid": pid, "id": c.id, "exit_code": code, "faulted": c.faulted,
                "heartbeats": h.map_or(0, |h| h.0), "last_state": h.map(|h| h.1),
                "last_heartbeat_age_ms": h.map(|h| (now.saturating_sub(h.2)) as f64 * 1e-6),
                "memory_locked": x.locked.get(pid),
            })
        })
        .collect::<Vec<_>>()
        .into();
    let placement: Value = x
        .children
        .iter()
        .map(|c| {
            let key = if c.name == "controller" {
                format!("controller-{}", c.id)
            } else {
                c.name.to_string()
            };
            let last = c.placed.last();
            (
                key,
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

/// The run as `slosh ps` and `slosh status` show it.
fn run_status(x: &Exec, cycles: u64, started_ms: u64) -> live_status::RunStatus {
    let a = x.l.a;
    let active = x.sup.active();
    let law = |id: u32| x.sup.laws().get(&id).map_or("fallback", |l| l.name());
    live_status::RunStatus {
        schema: 1,
        run: x.l.run.as_str().into(),
        launcher_pid: std::process::id(),
        mode: a.mode.name().into(),
        scenario: a.scenario.display().to_string(),
        set: crate::cmd::scenario_set::echo(&a.set),
        active_id: active,
        active_law: law(active).into(),
        swapping_to: x.sup.swapping(),
        cycle: x.last_cycle,
        cycles,
        hold: a.hold,
        rate_hz: x.l.scenario.loop_.rate_hz,
        processes: x
            .children
            .iter()
            .map(|c| live_status::ProcessState {
                name: c.name.into(),
                id: c.id,
                pid: c.pid(),
                running: c.exited.is_none(),
                retired: c.name == "controller" && x.sup.was_retired(c.id),
            })
            .collect(),
        alarms: x.alarms.len(),
        last_alarm: x.alarms.last().map(|r| r.text.clone()),
        started_unix_ms: started_ms,
        updated_unix_ms: live_status::unix_ms(),
    }
}
