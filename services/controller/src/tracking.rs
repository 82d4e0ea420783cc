//! The controller's loop: for the newest Estimate{k}, the law's Command{k}
//! (a shadow's is bumpless to u_{k−1}, the newest Actuation).

use std::path::PathBuf;
use std::time::Duration;

use slosh_control::chain::{ControllerIn, Stage};
use slosh_control::stage::{Applied, ControllerStage, Phase};
use slosh_control::stages::make_stage;
use slosh_control::Law;
use slosh_model::{Input, Reference};
use slosh_node::clock::{now_ns, prepare_realtime};
use slosh_node::convert::estimate_of;
use slosh_node::plans::PlanFeed;
use slosh_node::process::wait_start;
use slosh_node::runner::{Beat, Looped};
use slosh_node::stats::Latency;
use slosh_node::wait::{Source, Wait, Woke};
use slosh_node::{report, ProcError};
use slosh_scenario::{Fault, Inject, Scenario};
use slosh_wire::*;

use crate::faults;

/// The ports, the plans and where the report goes.
pub struct Ports {
    pub est_sub: Sub<Estimate>,
    pub cmd_pub: Pub<Command>,
    /// u_{k−1} and who produced it: a shadow's command and its bumpless start.
    pub act_sub: Sub<Actuation>,
    pub plans: PlanFeed,
    pub out: PathBuf,
}

/// Which law, and how the launcher started it.
pub struct How {
    pub law: Law,
    pub id: u32,
    /// Started into a running stack (live swap, restart): no START.
    pub live: bool,
    /// Prepared before the run for a swap scheduled at this cycle.
    pub from_cycle: Option<u64>,
    pub inject: Vec<Inject>,
}

/// Start-up, off the real-time path: the ports, the trajectory, the law,
/// its dry run (the compute p99 for the launcher's CPU budget; it also
/// touches the memory the law uses), the memory lock, READY, then START
/// unless started live.
pub fn prepare(
    member: &Member,
    scenario: &Scenario,
    how: How,
    out: PathBuf,
) -> Result<Tracker, ProcError> {
    let dt = 1.0 / scenario.loop_.rate_hz;
    let shadow = how.live || how.from_cycle.is_some();
    let est_sub = member.stack().subscriber::<Estimate>()?;
    let cmd_pub = member.stack().publisher::<Command>()?;
    let traj_sub = member.stack().subscriber_quiet::<TrajectorySample>()?;
    let act_sub = member.stack().subscriber_quiet::<Actuation>()?;
    let plans = PlanFeed::wait(member, traj_sub, Duration::from_secs(300))?;
    let build = |phase| {
        make_stage(scenario, how.law, how.id, phase)
            .map_err(|e| ProcError::Input(format!("controller {}: {e}", how.law)))
    };
    let stage = build(if shadow { Phase::Shadow } else { Phase::Active })?;
    let dry_p99_ns = faults::dry_run(build(Phase::Active)?, plans.schedule(), dt);
    let locked = prepare_realtime();
    if let Err(e) = &locked {
        tracing::warn!("slosh-controller: {e} (memory not locked)");
    }
    member.report(Status {
        state: Life::Ready.code(),
        id: how.id,
        memory_locked: locked.is_ok() as u32,
        compute_p99_ns: dry_p99_ns,
        ..Default::default()
    });
    if !how.live {
        wait_start(member)?;
    }
    let io = Ports {
        est_sub,
        cmd_pub,
        act_sub,
        plans,
        out,
    };
    let set = Setup {
        law: how.law,
        id: how.id,
        dt,
        from_cycle: how.from_cycle,
        shadow_start: shadow,
        inject: how.inject,
        dry_p99_ns,
        locked,
    };
    Ok(Tracker::new(io, set, stage))
}

/// Who this controller is and how it was started.
pub struct Setup {
    pub law: Law,
    pub id: u32,
    pub dt: f64,
    /// Estimates before this cycle are ignored (a scheduled swap).
    pub from_cycle: Option<u64>,
    pub shadow_start: bool,
    pub inject: Vec<Inject>,
    pub dry_p99_ns: u64,
    pub locked: Result<(), String>,
}

pub struct Tracker {
    io: Ports,
    set: Setup,
    stage: ControllerStage,
    on_est: Option<Source>,
    last_act: Option<Applied>,
    last_act_seq: u64,
    injected: u64,
    /// The first commands (the bumpless start, reported in the JSON).
    first_u: [[f64; 2]; 4],
    compute: Latency,
    cycles: u64,
    last_seq: Option<u64>,
    skipped: u64,
}

impl Tracker {
    /// Whether its memory is locked.
    pub fn locked(&self) -> bool {
        self.set.locked.is_ok()
    }

    fn new(io: Ports, set: Setup, stage: ControllerStage) -> Self {
        Self {
            io,
            set,
            stage,
            on_est: None,
            last_act: None,
            last_act_seq: NO_ACTUATION,
            injected: 0,
            first_u: [[f64::NAN; 2]; 4],
            compute: Latency::new(),
            cycles: 0,
            last_seq: None,
            skipped: 0,
        }
    }
}

impl Looped for Tracker {
    fn sources(&mut self, wait: &mut Wait) -> Result<(), ProcError> {
        self.on_est = Some(wait.on(&self.io.est_sub)?);
        Ok(())
    }

    fn warm(&self) {
        self.io.cmd_pub.warm();
        self.io.est_sub.warm();
        self.io.act_sub.warm();
    }

    fn on_wake(&mut self, woke: &Woke, beat: &mut Beat) -> Result<(), ProcError> {
        if !self.on_est.is_some_and(|s| woke.has(s)) {
            return Ok(());
        }
        self.io.est_sub.clear_events();
        // A controller that fell behind computes for the newest estimate only.
        let from = self.set.from_cycle.unwrap_or(0);
        let Some(e) = self.io.est_sub.latest().filter(|e| e.seq >= from) else {
            return Ok(());
        };
        let recv = now_ns();
        if let Some(l) = self.last_seq {
            self.skipped += e.seq.saturating_sub(l + 1);
        }
        // Only a shadow uses u_{k−1} (the active stage ignores it).
        let was_shadow = self.stage.phase() == Phase::Shadow;
        let newest = match self.stage.phase() {
            Phase::Shadow => self.io.act_sub.latest(),
            Phase::Active => None,
        };
        if let Some(a) = newest {
            self.last_act = Some(Applied {
                u: Input::new(a.u[0], a.u[1]),
                active: a.active_controller,
            });
            self.last_act_seq = a.seq;
        }
        let est = estimate_of(&e);
        let dt = self.set.dt;
        let t = e.seq as f64 * dt;
        self.io.plans.poll(t);
        let r = self.io.plans.schedule().at(t);
        // A shadow with no Actuation seen yet has nothing to be bumpless
        // to: it sends nothing.
        let input = ControllerIn {
            est: &est,
            r: &r,
            applied: self.last_act,
        };
        let Some(o) = self.stage.step(e.seq, input) else {
            return Ok(());
        };
        let fault = Inject::at(&self.set.inject, e.seq);
        let (u, u_law, seq) = faults::corrupt(fault, o.u, o.u_law, e.seq);
        self.injected += fault.is_some() as u64;
        if let Some(first) = self.first_u.get_mut(self.cycles as usize) {
            *first = [u.x, u.y];
        }
        self.cycles += 1;
        self.last_seq = Some(e.seq);
        beat.beat(self.cycles, e.seq, &self.compute);
        match fault {
            Some(Fault::Silent) => return Ok(()),
            Some(Fault::Spin) => loop {
                std::hint::spin_loop();
            },
            _ => {}
        }
        let mut chain = e.chain;
        chain.c_recv = recv;
        chain.c_pub = now_ns();
        self.io
            .cmd_pub
            .send(Command {
                seq,
                t,
                controller_id: self.set.id,
                law: self.set.law.code(),
                u: [u.x, u.y],
                u_law: [u_law.x, u_law.y],
                applied_seq: if was_shadow {
                    self.last_act_seq
                } else {
                    NO_ACTUATION
                },
                chain,
            })
            .map_err(|err| ProcError::Failed(format!("command {}: {err}", e.seq)))?;
        self.compute.record_span(recv, chain.c_pub);
        Ok(())
    }

    fn finish(self, loop_allocations: u64) -> Result<(u64, u64), ProcError> {
        let (set, out) = (&self.set, &self.io.out);
        report::write(
            out,
            &report::file::controller(set.id),
            &report::ControllerReport {
                header: report::Header::this("controller"),
                memory: report::MemoryLock::from_outcome(&set.locked),
                law: set.law.name().into(),
                id: set.id,
                cycles: self.cycles,
                loop_allocations,
                skipped_estimates: self.skipped,
                shadow_start: set.shadow_start,
                from_cycle: set.from_cycle,
                injected_cycles: self.injected,
                first_u: self.first_u.to_vec(),
                compute_us: self.compute.summary(),
                dry_run_p99_us: set.dry_p99_ns as f64 * 1e-3,
                solver: self.stage.solver_stats(),
                plans: (&self.io.plans).into(),
            },
        )?;
        self.compute
            .save_hgrm(&out.join(format!("controller-{}_compute.hgrm", set.id)));
        Ok((self.cycles, self.last_seq.unwrap_or(0)))
    }
}
