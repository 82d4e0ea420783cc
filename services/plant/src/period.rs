//! The plant's loop, in the stage's three steps: prepared before READY
//! (the ports, the plans, the bridge, off the real-time path), one period
//! at a time on the bridge, and the report.

use std::path::PathBuf;
use std::time::Duration;

use slosh_bridge::{Bridge, BridgeKind, Latched, ServoBridge, SimBridge};
use slosh_control::indices::Indices;
use slosh_control::sim::{run_steps, PhaseJudge};
use slosh_control::stages::{end_of, make_plant, params_of, PlantStage};
use slosh_model::{Input, Params, Reference};
use slosh_node::clock::{now_ns, SleepMode};
use slosh_node::pace::Pacer;
use slosh_node::plans::PlanFeed;
use slosh_node::process::{ready_realtime, wait_start, Heartbeat};
use slosh_node::{report, ProcError};
use slosh_scenario::Scenario;
use slosh_wire::*;

use crate::bridge::{bridge_error, ethercat_bridge};
use crate::stats::{Counts, Hops, Row};
use crate::wait::{wait_for_recorder, Waiting};
use crate::Args;

/// Every plan held is a phase of the scenario's moves (allocation-free;
/// a scenario has at most as many moves as a schedule holds plans).
fn take_phases(judge: &mut PhaseJudge, plans: &PlanFeed) {
    for tr in plans.schedule().plans() {
        let _ = judge.plan(tr.t0, tr.duration(), tr.goal);
    }
}

/// New plans in the schedule: judge to the last one's end (and each phase);
/// returns that end.
fn on_new_plans(plans: &PlanFeed, indices: &mut Indices, phases: Option<&mut PhaseJudge>) -> f64 {
    let (t_end, goal) = end_of(plans.schedule());
    indices.set_plan(t_end, goal);
    if let Some(j) = phases {
        take_phases(j, plans);
    }
    t_end
}

pub struct Plant<'m> {
    member: &'m Member,
    args: &'m Args,
    scenario: Scenario,
    out: PathBuf,
    realtime: bool,
    dt: f64,
    period_ns: u64,
    seed: u64,
    meas: Pub<Measurement>,
    act: Sub<Actuation>,
    /// Lockstep with the flight recorder: its statuses, and the last
    /// measurement it holds.
    recorder: Option<Sub<Status>>,
    recorded: u64,
    plans: PlanFeed,
    indices: Indices,
    phases: Option<PhaseJudge>,
    params: Params,
    bridge: Bridge,
    locked: Result<(), String>,
    /// START's argument: the cycles planned (0: until stopped).
    planned: u64,
    /// Cycles to run; with `follow_plan` the last plan's end moves it.
    n: u64,
    follow_plan: bool,
    rows: Vec<Row>,
    miss_ns: Vec<u64>,
    hops: Hops,
    waiting: Waiting,
    pacer: Pacer,
    watchdog_ns: u64,
    safety_timeout: u64,
    u_prev: Input,
    c: Counts,
    cycles: u64,
    stopped: bool,
    heartbeat: Heartbeat,
    safe: Latched,
    safe_request: bool,
    u_hard: f64,
}

impl<'m> Plant<'m> {
    /// Everything before the loop: join's ports, the plans, the plant and
    /// its judges, the bridge prepared (a device that is not there or not
    /// the expected one stops the run before it starts), READY, START,
    /// the bridge enabled.
    pub fn prepare(
        member: &'m Member,
        args: &'m Args,
        scenario: Scenario,
        out: PathBuf,
    ) -> Result<Self, ProcError> {
        let realtime = args.mode == Mode::Realtime;
        let seed = args.seed.unwrap_or(scenario.disturbance.seed);
        let meas = member.stack().publisher::<Measurement>()?;
        let act = member.stack().subscriber::<Actuation>()?;
        let traj_sub = member.stack().subscriber_quiet::<TrajectorySample>()?;
        let recorder = (args.paced_by_recorder && !realtime)
            .then(|| member.stack().subscriber_quiet::<Status>())
            .transpose()?;
        let mut plans = PlanFeed::wait(member, traj_sub, Duration::from_secs(300))?;
        let rate = scenario.loop_.rate_hz;
        let bad = |e: slosh_control::ControlError| ProcError::Input(e.to_string());
        let PlantStage { axis, mut indices } =
            make_plant(&scenario, seed, plans.schedule()).map_err(bad)?;
        let params = params_of(&scenario).map_err(bad)?;
        // With moves every plan is a phase (the planner refuses replans
        // then), judged as `slosh sim` judges it.
        let mut phases = (!scenario.moves.is_empty()).then(|| {
            let mut j = PhaseJudge::new(scenario.loop_.settle_s);
            take_phases(&mut j, &plans);
            j
        });
        let mut bridge = Bridge::new(match args.bridge {
            BridgeKind::Sim => Box::new(SimBridge::new(axis)),
            BridgeKind::Ethercat => {
                let profile = args.bridge_profile.as_deref();
                Box::new(ethercat_bridge(profile, &scenario, &params, &plans)?)
                    as Box<dyn ServoBridge>
            }
        });
        bridge.prepare().map_err(bridge_error)?;
        let sleep_mode = match args.spin_us {
            0 => SleepMode::Sleep,
            us => SleepMode::SleepSpin { spin_ns: us * 1000 },
        };
        let locked = ready_realtime(member);
        let start = wait_start(member)?;
        bridge.enable().map_err(bridge_error)?;
        let mut n = if start.arg == 0 { u64::MAX } else { start.arg };
        // The run ends loop.settle_s after the last plan's end (a replan
        // moves it).
        let follow_plan = start.arg != 0 && start.arg_f64 == control_kind::START_FOLLOW_PLAN;
        // Every plan published before READY (a scenario's later phases) is
        // here by START: take them now, so the run's length and the
        // record's room cover them all.
        if plans.poll(0.0) > 0 {
            on_new_plans(&plans, &mut indices, phases.as_mut());
        }
        if follow_plan {
            n = run_steps(&scenario, plans.schedule().duration()) as u64;
        }
        let cap = n.min(10_000_000) as usize;
        let period_ns = (1e9 / rate).round() as u64;
        let (lim, p) = (&scenario.limits, &params);
        let safe = Latched::new(lim.eta_max, lim.u_max, p.omega1, p.zeta1, p.eta_gain);
        Ok(Self {
            member,
            realtime,
            dt: 1.0 / rate,
            period_ns,
            seed,
            waiting: Waiting::new(&act, member)?,
            meas,
            act,
            recorder,
            recorded: 0,
            indices,
            phases,
            params,
            bridge,
            heartbeat: Heartbeat::new(rate, locked.is_ok()),
            locked,
            planned: start.arg,
            n,
            follow_plan,
            rows: Vec::with_capacity(if args.record { cap } else { 0 }),
            miss_ns: Vec::with_capacity(cap.min(1 << 20)),
            hops: Hops::new(),
            pacer: Pacer::new(start.arg_ns.max(now_ns()), period_ns, sleep_mode),
            watchdog_ns: (args.watchdog_s * 1e9) as u64,
            safety_timeout: scenario.faults.safety_timeout_cycles.max(1) as u64,
            u_prev: Input::zeros(),
            c: Counts::default(),
            cycles: 0,
            stopped: false,
            safe,
            safe_request: false,
            u_hard: scenario.limits.u_hard(),
            plans,
            scenario,
            out,
            args,
        })
    }

    /// The loop until the planned cycles are done or a stop, then the
    /// report and EXITED.
    pub fn run(mut self) -> Result<(), ProcError> {
        // The loop's sends then allocate nothing (slosh_wire::variant).
        self.meas.warm();
        self.act.warm();
        if let Some(st) = &self.recorder {
            st.warm();
        }
        self.member.warm();
        let alloc0 = slosh_node::alloc::allocations();
        let mut k = 0u64;
        while k < self.n {
            if !self.period(k)? {
                self.stopped = true;
                break;
            }
            k += 1;
        }
        let loop_allocations = slosh_node::alloc::allocations() - alloc0;
        self.finish(loop_allocations)
    }

    /// Period k: measure, publish Measurement{k}, wait for Actuation{k}
    /// (realtime: until the next period starts), apply it, or hold the
    /// last input on a miss, or the safe stop. False: stopped.
    fn period(&mut self, k: u64) -> Result<bool, ProcError> {
        let realtime = self.realtime;
        let (deadline, wake) = if realtime {
            // A signal that is not a termination only interrupts the sleep.
            let tick = loop {
                match self.pacer.wait(k) {
                    Some(t) => break Some(t),
                    None if self.member.stack().node().wait(Duration::ZERO).is_err() => break None,
                    None => {}
                }
            };
            let Some(tick) = tick else {
                return Ok(false);
            };
            self.hops.wake_late.record(tick.late.max(1));
            (tick.deadline, tick.woke)
        } else {
            (0, now_ns())
        };
        if let Some(st) = &self.recorder {
            let watchdog_s = self.args.watchdog_s;
            wait_for_recorder(st, self.member, k, &mut self.recorded, watchdog_s)?;
        }
        let t = k as f64 * self.dt;
        if self.plans.poll(t) > 0 {
            let t_end = on_new_plans(&self.plans, &mut self.indices, self.phases.as_mut());
            if self.follow_plan {
                self.n = run_steps(&self.scenario, t_end) as u64;
            }
        }
        let t_exchange = now_ns();
        let late = realtime.then(|| Duration::from_nanos(t_exchange.saturating_sub(deadline)));
        let q = self.bridge.measure(late);
        self.hops.exchange.record((now_ns() - t_exchange).max(1));
        // After the measurement: a drive's state is its encoders' of now.
        let x = self.bridge.state();
        let m_pub = now_ns();
        let u_prev = self.u_prev;
        self.meas.send(Measurement {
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

        let need_by = deadline + self.period_ns;
        let until = if realtime {
            need_by
        } else {
            m_pub.saturating_add(self.watchdog_ns)
        };
        let w = self.waiting.actuation(&self.act, self.member, k, until)?;
        self.c.late_actuations += w.late;
        if w.stop {
            return Ok(false);
        }
        let apply_start = now_ns();
        let (u, flags) = match w.got {
            Some((a, recv)) => {
                self.hops.record(&a.chain, recv);
                self.c.received(&a, self.u_hard);
                (Input::new(a.u[0], a.u[1]), a.flags)
            }
            None if !realtime => {
                return Err(ProcError::Failed(format!(
                "lockstep: no Actuation for cycle {k} within {} s (is the safety filter running?)",
                self.args.watchdog_s
            )))
            }
            None => {
                self.c.misses += 1;
                if self.miss_ns.len() < self.miss_ns.capacity() {
                    self.miss_ns.push(need_by);
                }
                self.c.consecutive += 1;
                self.safe_request |= self.c.consecutive >= self.safety_timeout;
                (u_prev, u32::MAX)
            }
        };
        // A fault the bridge latched (a drive fault, lost process data, a
        // soft limit) brakes like a silent safety filter.
        let faulted = self.bridge.fault().is_some();
        self.safe_request |= faulted;
        if self.safe_request && self.safe.enter(k, &x) {
            let cause = if faulted {
                SafeStopCause::BridgeFault
            } else {
                SafeStopCause::SafetySilent
            };
            self.member
                .report(Status::event(StageEvent::SafeStop { cause, cycle: k }));
        }
        // Once in the safe stop the bridge stays in it (latched).
        let v = self.bridge.container_velocity();
        let (u, flags) = match self.safe.input(k, self.dt, v) {
            Some(u) => {
                self.c.safe_stops += 1;
                (u, u32::MAX)
            }
            None => (u, flags),
        };
        self.c.max_abs_u = self.c.max_abs_u.max(u.x.abs().max(u.y.abs()));
        self.bridge.apply(k, u);
        self.indices.push(t, &x, &self.plans.schedule().at(t));
        if let Some(j) = self.phases.as_mut() {
            j.push(
                t,
                &x,
                slosh_model::height::eta_bar(&self.params, x[0], x[1]),
            );
        }
        plant_ns += now_ns() - apply_start;
        self.hops.plant.record(plant_ns.max(1));
        if self.rows.len() < self.rows.capacity() {
            let mut xa = [0.0; 8];
            xa.copy_from_slice(x.as_slice());
            let u = [u.x, u.y];
            self.rows.push(Row { t, x: xa, u, flags });
        }
        self.u_prev = u;
        self.cycles = k + 1;
        self.heartbeat
            .beat(self.member, self.cycles, k, &self.hops.plant);
        Ok(true)
    }

    /// Disable the bridge, write plant.json (and the rows), EXITED.
    fn finish(mut self, loop_allocations: u64) -> Result<(), ProcError> {
        self.bridge.disable();
        let x_final = self.bridge.state();
        self.indices.set_final(&x_final);
        let (args, lim) = (self.args, &self.scenario.limits);
        let result = report::PlantReport {
            header: report::Header::this("plant"),
            memory: report::MemoryLock::from_outcome(&self.locked),
            mode: args.mode.name().into(),
            cycles: self.cycles,
            planned_cycles: self.planned,
            stopped_early: self.stopped,
            period_ns: self.period_ns,
            t0_ns: if self.realtime { self.pacer.t0() } else { 0 },
            deadline_misses: self.c.misses,
            miss_deadlines_ns: std::mem::take(&mut self.miss_ns),
            late_actuations: self.c.late_actuations,
            rephased_periods: self.pacer.rephased,
            safe_stop_cycles: self.c.safe_stops,
            safe_stop_from: self.safe.active.map(|(k, _)| k),
            max_abs_u_applied: self.c.max_abs_u,
            u_max: lim.u_max[0].max(lim.u_max[1]),
            non_finite_received: self.c.non_finite_received,
            beyond_bound_received: self.c.beyond_bound_received,
            v_final: self.bridge.container_velocity(),
            spin_us: args.spin_us,
            loop_allocations,
            seed: self.seed,
            t_f: self.plans.schedule().duration(),
            hist: self.hops.summaries(&self.out)?,
            indices: self.indices.summary(),
            x_final: x_final.as_slice().to_vec(),
            plans: (&self.plans).into(),
            phase_errors: self.phases.as_ref().map(|j| j.finish(&x_final)),
            bridge: self.bridge.status(),
        };
        report::write(&self.out, report::file::PLANT, &result)?;
        if args.record {
            report::write(&self.out, "plant_rows.json", &self.rows)?;
        }
        let last = self.cycles.saturating_sub(1);
        self.member.status(Life::Exited, self.cycles, last);
        Ok(())
    }
}
