//! The filter's loop in the process: the commands that woke it go to the
//! collector, which decides each cycle through [`Fx`] when it is complete
//! or its give-up instant has passed.

use std::path::PathBuf;
use std::time::Duration;

use slosh_control::gate::Gate;
use slosh_control::CbfForm;
use slosh_node::clock::now_ns;
use slosh_node::plans::PlanFeed;
use slosh_node::process::{ready_realtime, wait_start};
use slosh_node::runner::{Beat, Looped};
use slosh_node::wait::{Source, Wait, Woke};
use slosh_node::{report, ProcError};
use slosh_wire::*;

use crate::cycle::{Collector, Timing};
use crate::decide::Fx;
use crate::ports::Shm;

/// Commands taken per wake at most.
const INBOX: usize = 16;

/// What the report names besides the decisions.
pub struct Setup {
    pub form: Option<CbfForm>,
    pub active_first: u32,
    pub out: PathBuf,
}

pub struct Filter<'m> {
    fx: Fx<Shm<'m>>,
    cmd_sub: Sub<Command>,
    /// Cycle k when no command comes (controller or observer dead).
    meas_sub: Sub<Measurement>,
    timing: Timing,
    set: Setup,
    locked: Result<(), String>,
    cycles: Collector,
    on_cmd: Option<Source>,
    inbox: [Command; INBOX],
}

/// Start-up: the ports, the plans (the fallback tracks the plan while a
/// replacement controller comes), the memory lock, READY, START.
pub fn prepare<'m>(
    member: &'m Member,
    gate: Gate,
    rate_hz: f64,
    realtime: bool,
    set: Setup,
) -> Result<Filter<'m>, ProcError> {
    let cmd_sub = member.stack().subscriber::<Command>()?;
    let est_sub = member.stack().subscriber_quiet::<Estimate>()?;
    let meas_sub = member.stack().subscriber_quiet::<Measurement>()?;
    // Taking the one publisher slot of Actuation: a second filter (or any
    // other would-be driver of the plant) fails here, and if one holds the
    // slot already, this filter refuses to start.
    let act_pub = member.stack().publisher::<Actuation>()?;
    let traj_sub = member.stack().subscriber_quiet::<TrajectorySample>()?;
    let plans = PlanFeed::wait(member, traj_sub, Duration::from_secs(300))?;
    let locked = ready_realtime(member);
    wait_start(member)?;
    let io = Shm {
        member,
        est_sub,
        act_pub,
        plans,
    };
    Ok(Filter {
        fx: Fx::new(gate, io, 1.0 / rate_hz),
        cmd_sub,
        meas_sub,
        timing: Timing::new((1e9 / rate_hz).round() as u64, realtime),
        set,
        locked,
        cycles: Collector::default(),
        on_cmd: None,
        inbox: [Command::default(); INBOX],
    })
}

impl Filter<'_> {
    /// Whether its memory is locked.
    pub fn locked(&self) -> bool {
        self.locked.is_ok()
    }
}

impl Looped for Filter<'_> {
    fn sources(&mut self, wait: &mut Wait) -> Result<(), ProcError> {
        self.on_cmd = Some(wait.on(&self.cmd_sub)?);
        Ok(())
    }

    fn warm(&self) {
        self.fx.io.act_pub.warm();
        self.cmd_sub.warm();
        self.fx.io.est_sub.warm();
        self.meas_sub.warm();
    }

    /// A command, a Control sample or the give-up instant.
    fn wake_at(&mut self, now: u64) -> Option<u64> {
        Some(self.cycles.next_wake(&self.timing, now))
    }

    fn on_control(&mut self, c: &Control) -> bool {
        self.fx.on_control(c, self.cycles.next_k())
    }

    fn on_wake(&mut self, woke: &Woke, beat: &mut Beat) -> Result<(), ProcError> {
        let mut got = 0usize;
        if self.on_cmd.is_some_and(|s| woke.has(s)) {
            self.cmd_sub.clear_events();
            while let Some(c) = self.cmd_sub.next() {
                if got < self.inbox.len() {
                    self.inbox[got] = c;
                    got += 1;
                }
            }
        }
        let now = now_ns();
        self.cycles.intake(&mut self.fx, &self.inbox[..got], now)?;
        self.cycles.learn(self.meas_sub.latest(), now);
        if let Some(k) = self.cycles.decide_if_due(&mut self.fx, &self.timing, now)? {
            beat.beat(self.fx.n.cycles, k, &self.fx.compute);
        }
        Ok(())
    }

    fn finish(self, loop_allocations: u64) -> Result<(u64, u64), ProcError> {
        let (fx, set) = (&self.fx, &self.set);
        let plans = (&fx.io.plans).into();
        let result = fx.report(
            set.form,
            set.active_first,
            &self.locked,
            loop_allocations,
            plans,
        );
        report::write(&set.out, report::file::SAFETY, &result)?;
        fx.compute.save_hgrm(&set.out.join("safety_compute.hgrm"));
        Ok((fx.n.cycles, self.cycles.last_decided().unwrap_or(0)))
    }
}
