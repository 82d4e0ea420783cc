//! The observer's loop: one Estimate{k} per Measurement{k}, or, for a
//! restart, the warm-up on live measurements before the first.

use std::path::PathBuf;
use std::time::Duration;

use slosh_control::chain::{Observer as Stage, ObserverIn, Stage as _};
use slosh_model::{Input, Reference, Q4};
use slosh_node::clock::now_ns;
use slosh_node::plans::PlanFeed;
use slosh_node::runner::{Beat, Looped};
use slosh_node::stats::Latency;
use slosh_node::wait::{Source, Wait, Woke};
use slosh_node::{report, ProcError};
use slosh_wire::*;

/// A restart's warm-up: the plan (its velocity at the first measurement)
/// and the consecutive measurements still to run on before READY.
pub struct Warmup {
    pub plan: PlanFeed,
    pub left: u32,
    pub cycles: u32,
}

/// The ports, the observer and where the report goes.
pub struct Ports<'m> {
    pub member: &'m Member,
    pub meas: Sub<Measurement>,
    pub est_pub: Pub<Estimate>,
    pub out: PathBuf,
}

pub struct Observer<'m> {
    io: Ports<'m>,
    stage: Stage,
    /// No measurement for this long: the plant is silent (counted).
    silence_ns: u64,
    warmup: Option<Warmup>,
    locked: Result<(), String>,
    restart: bool,
    on_meas: Option<Source>,
    compute: Latency,
    cycles: u64,
    last_seq: Option<u64>,
    silent: u64,
    skipped: u64,
    started: bool,
    last_meas_ns: u64,
}

impl<'m> Observer<'m> {
    /// `warmup`: a restart's; `locked`: the memory lock's outcome.
    pub fn new(
        io: Ports<'m>,
        stage: Stage,
        scenario: &slosh_scenario::Scenario,
        warmup: Option<Warmup>,
        locked: Result<(), String>,
    ) -> Self {
        let dt = 1.0 / scenario.loop_.rate_hz;
        let silence_s = (scenario.faults.observer_timeout_cycles.max(1) as f64 * dt).max(0.05);
        Self {
            io,
            stage,
            silence_ns: (silence_s * 1e9) as u64,
            restart: warmup.is_some(),
            warmup,
            locked,
            on_meas: None,
            compute: Latency::new(),
            cycles: 0,
            last_seq: None,
            silent: 0,
            skipped: 0,
            started: false,
            last_meas_ns: 0,
        }
    }

    /// One measurement of the warm-up: (re)start on any gap, publish nothing.
    fn warm_up(&mut self, m: &Measurement, q: Q4) {
        let Some(w) = &mut self.warmup else { return };
        if self.last_seq.is_none_or(|l| m.seq != l + 1) {
            w.plan.poll(m.t);
            let dq = w.plan.schedule().at(m.t).dq;
            self.stage.eso.reset_moving(q, dq);
            w.left = w.cycles;
        } else {
            let u_applied = Input::new(m.u_applied[0], m.u_applied[1]);
            self.stage.step(m.seq, ObserverIn { q, u_applied });
            w.left -= 1;
        }
        self.last_seq = Some(m.seq);
        if w.left == 0 {
            self.warmup = None;
            self.io.member.report(Status {
                state: Life::Ready.code(),
                memory_locked: self.locked.is_ok() as u32,
                ..Default::default()
            });
        }
    }
}

impl Looped for Observer<'_> {
    fn sources(&mut self, wait: &mut Wait) -> Result<(), ProcError> {
        self.on_meas = Some(wait.on(&self.io.meas)?);
        self.last_meas_ns = now_ns();
        Ok(())
    }

    fn warm(&self) {
        self.io.est_pub.warm();
        self.io.meas.warm();
    }

    fn wake_at(&mut self, _now: u64) -> Option<u64> {
        Some(self.last_meas_ns + self.silence_ns)
    }

    fn on_wake(&mut self, woke: &Woke, beat: &mut Beat) -> Result<(), ProcError> {
        if woke.timed_out() {
            if self.started {
                self.silent += 1;
            }
            self.last_meas_ns = now_ns();
            return Ok(());
        }
        if !self.on_meas.is_some_and(|s| woke.has(s)) {
            return Ok(());
        }
        self.io.meas.clear_events();
        while let Some(m) = self.io.meas.next() {
            let recv = now_ns();
            self.last_meas_ns = recv;
            let q = Q4::new(m.q[0], m.q[1], m.q[2], m.q[3]);
            self.started = true;
            if self.warmup.is_some() {
                self.warm_up(&m, q);
                continue;
            }
            if let Some(l) = self.last_seq {
                self.skipped += m.seq.saturating_sub(l + 1);
            }
            let u_applied = Input::new(m.u_applied[0], m.u_applied[1]);
            let e = self.stage.step(m.seq, ObserverIn { q, u_applied });
            let mut chain = m.chain;
            chain.e_recv = recv;
            chain.e_pub = now_ns();
            self.io
                .est_pub
                .send(Estimate {
                    seq: m.seq,
                    t: m.t,
                    q1: e.q1.into(),
                    q2: e.q2.into(),
                    q3: e.q3.into(),
                    chain,
                })
                .map_err(|err| ProcError::Failed(format!("estimate {}: {err}", m.seq)))?;
            self.compute.record_span(recv, chain.e_pub);
            self.cycles += 1;
            beat.beat(self.cycles, m.seq, &self.compute);
            self.last_seq = Some(m.seq);
        }
        Ok(())
    }

    fn finish(self, loop_allocations: u64) -> Result<(u64, u64), ProcError> {
        self.compute
            .save_hgrm(&self.io.out.join("eso_compute.hgrm"));
        report::write(
            &self.io.out,
            report::file::ESO,
            &report::EsoReport {
                header: report::Header::this("eso"),
                memory: report::MemoryLock::from_outcome(&self.locked),
                cycles: self.cycles,
                loop_allocations,
                skipped_measurements: self.skipped,
                plant_silent_events: self.silent,
                restart: self.restart,
                compute_us: self.compute.summary(),
            },
        )?;
        Ok((self.cycles, self.last_seq.unwrap_or(0)))
    }
}

/// The Estimate service allows one publisher: a restart waits until the
/// dead observer's port has been removed (dead-node cleanup), at most 2 s.
pub fn take_estimate_slot(member: &Member) -> Result<Pub<Estimate>, ProcError> {
    let t0 = std::time::Instant::now();
    loop {
        match member.stack().publisher::<Estimate>() {
            Ok(p) => return Ok(p),
            Err(e) if t0.elapsed() > Duration::from_secs(2) => {
                return Err(ProcError::Failed(format!(
                    "the lost observer's Estimate slot is still taken: {e}"
                )))
            }
            Err(_) => {
                member.stack().remove_dead_nodes();
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
}
