//! The safety gate: the pure decision logic of the safety-filter process.
//!
//! Every cycle it gets the estimate (if one arrived) and the commands that
//! arrived, and decides the one actuation the plant will see: the active
//! controller's command if it is fresh and valid (CBF-filtered), else the
//! fallback law (also CBF-filtered). It also runs the watchdogs and the live
//! swap. Time is an argument (cycle index and monotonic ns): the gate has no
//! clock, no I/O and no allocation, so it is tested by stepping it.

use slosh_model::{Input, Params, Plant, RefPoint, State};

mod types;

pub use types::*;

use crate::cbf::CbfFilter;
use crate::common::FadeOffset;
use crate::{Controller, Estimate};

#[derive(Debug, Clone, Copy)]
struct Shadow {
    id: u32,
    good: u32,
    silent: u32,
    started: u64,
}

/// A gap in the active controller's commands (cycles) after which it
/// resumes from its first command, not its average (a restart: the old
/// average is another process's).
pub const RESUME_AVERAGED_GAP: u64 = 20;

/// Swaps the gate can hold scheduled at fixed cycles.
pub const SCHEDULE: usize = 8;

/// The gate's state.
pub struct Gate {
    cfg: GateConfig,
    cbf: CbfFilter,
    plant: Plant,
    active: u32,
    shadow: Option<Shadow>,
    est: Option<Estimate>,
    /// Cycle the stored estimate is valid for (advanced by propagation).
    est_cycle: u64,
    /// Cycle of the last estimate actually received.
    received_cycle: u64,
    observer_alarm: bool,
    controller_silent: u32,
    controller_alarm: bool,
    u_prev: Input,
    /// Pass valid commands through the CBF (false: `--cbf none`, only the
    /// checks, the fallback and the actuator clamp remain).
    filtering: bool,
    /// Swaps asked for at fixed cycles: (controller id, cycle the warm-up
    /// starts).
    schedule: [Option<(u32, u64)>; SCHEDULE],
    /// The estimate of the cycle being decided was refused (non-finite).
    bad_estimate: bool,
    /// The tracking fallback: a law that follows the reference while the
    /// active controller's commands are refused (a restart is coming), on a
    /// fresh estimate; None, or braking ordered, or a propagated estimate:
    /// the braking law of the CBF filter.
    tracker: Option<Box<dyn Controller + Send>>,
    /// The reference point of the cycle being decided.
    reference: Option<RefPoint>,
    /// Brake instead of tracking (policy `stop`).
    brake: bool,
    /// The previous cycle was decided by the fallback.
    was_fallback: bool,
    /// Applied input averaged over the last cycles (τ = 10 ms): where the
    /// tracking fallback starts from.
    u_avg: Input,
    /// A controller answering again after the fallback drove is blended in
    /// from the averaged applied input, the offset fading like a swap's.
    resume: FadeOffset,
    /// The active controller's commands averaged like `u_avg`, and the
    /// last cycle one was used: after a short gap the resume offset is
    /// average to average (a chattering law's last sample is one extreme
    /// of its chatter, and one missed cycle then biased SMC by ~1 m/s²).
    cmd_avg: Input,
    cmd_cycle: Option<u64>,
    /// Weight of the newest sample in both averages (fixed period).
    avg_w: f64,
    /// Vetoes per reason.
    pub vetoes: VetoCounts,
    /// Cycles in which the fallback law drove the plant.
    pub fallback_cycles: u64,
    /// Largest |u_i| ever published.
    pub max_abs_u: f64,
    /// Alarms raised.
    pub alarms: Log<Alarm>,
    /// Swaps that ended.
    pub swaps: Log<SwapEvent>,
}

impl Gate {
    /// A gate with `active` as the controller in charge.
    pub fn new(cfg: GateConfig, cbf: CbfFilter, params: &Params, active: u32) -> Self {
        let avg_w = crate::stage::offset_weight(cfg.dt);
        Self {
            cfg,
            cbf,
            plant: Plant::new(*params),
            active,
            shadow: None,
            est: None,
            est_cycle: 0,
            received_cycle: 0,
            observer_alarm: false,
            controller_silent: 0,
            controller_alarm: false,
            u_prev: Input::zeros(),
            filtering: true,
            schedule: [None; SCHEDULE],
            bad_estimate: false,
            tracker: None,
            reference: None,
            brake: false,
            was_fallback: false,
            u_avg: Input::zeros(),
            resume: FadeOffset::default(),
            cmd_avg: Input::zeros(),
            cmd_cycle: None,
            avg_w,
            vetoes: VetoCounts::default(),
            fallback_cycles: 0,
            max_abs_u: 0.0,
            alarms: Log::default(),
            swaps: Log::default(),
        }
    }

    /// Give the fallback a tracking law (built once: the per-cycle step
    /// must not allocate). Without one the fallback always brakes.
    pub fn set_tracker(&mut self, law: Box<dyn Controller + Send>) {
        self.tracker = Some(law);
    }

    /// The reference point of the cycle about to be decided (for the
    /// tracking fallback).
    pub fn set_reference(&mut self, r: RefPoint) {
        self.reference = Some(r);
    }

    /// From now on the fallback brakes the container to rest (policy
    /// `stop`: no controller is coming back).
    pub fn brake(&mut self) {
        self.brake = true;
    }

    /// The fallback command: track the reference while a replacement is
    /// expected and the estimate is the observer's or was propagated for at
    /// most `track_propagated` cycles (the container's kinematics are exact
    /// in the model; a restarted observer is coming); else brake. The
    /// tracker starts bumplessly from u_{k−1} and is saturated at the bound.
    fn fallback(&mut self, k: u64, est: &Estimate, propagated: bool) -> Input {
        let dt = self.cfg.dt;
        let u_avg = self.u_avg;
        let first = !self.was_fallback;
        let trusted = !propagated
            || k.saturating_sub(self.received_cycle) <= self.cfg.track_propagated as u64;
        if let (Some(law), Some(r), false, true) =
            (self.tracker.as_mut(), self.reference, self.brake, trusted)
        {
            let mut u = law.step(est, &r, dt);
            if first {
                // From the averaged applied input, not the last sample (a
                // chattering law's last sample is one extreme of its chatter).
                law.init_bumpless(u_avg - u);
                u = u_avg;
            }
            if u.iter().all(|v| v.is_finite()) {
                let b = self.cbf.u_hard();
                return u.map(|v| v.clamp(-b, b));
            }
        }
        self.cbf.fallback(est)
    }

    /// Switch the CBF off (valid commands pass unmodified; vetoed ones
    /// still get the unfiltered fallback law and the actuator clamp).
    pub fn set_filtering(&mut self, on: bool) {
        self.filtering = on;
    }

    /// Schedule the warm-up of controller `to` to start at cycle `at`
    /// (deterministic swaps: the switch follows `warmup` cycles later if
    /// every shadow command is good). False if the schedule is full.
    pub fn schedule_swap(&mut self, to: u32, at: u64) -> bool {
        match self.schedule.iter_mut().find(|s| s.is_none()) {
            Some(slot) => {
                *slot = Some((to, at));
                true
            }
            None => false,
        }
    }

    /// Cancel everything about controller `to` (its process died): its
    /// scheduled warm-up, and the warm-up under way if it is its.
    pub fn cancel_swap(&mut self, to: u32, cycle: u64) -> Option<SwapEvent> {
        for s in self.schedule.iter_mut() {
            if s.is_some_and(|(id, _)| id == to) {
                *s = None;
            }
        }
        if self.shadow.is_some_and(|s| s.id == to) {
            return self.abort_swap(cycle);
        }
        None
    }

    /// Abort the swap under way (its shadow process died): logged as
    /// refused at `cycle`, the active controller stays.
    pub fn abort_swap(&mut self, cycle: u64) -> Option<SwapEvent> {
        let sh = self.shadow.take()?;
        let ev = SwapEvent {
            cycle,
            from: self.active,
            to: sh.id,
            du: 0.0,
            outcome: SwapOutcome::RefusedSilent,
        };
        self.swaps.push(ev);
        self.alarms.push(Alarm {
            cycle,
            kind: AlarmKind::SwapRefused,
        });
        Some(ev)
    }

    /// The input applied last (u_{k−1}).
    pub fn u_prev(&self) -> Input {
        self.u_prev
    }

    /// Controller id in charge.
    pub fn active(&self) -> u32 {
        self.active
    }

    /// Controller id warming up in shadow, if any.
    pub fn shadow(&self) -> Option<u32> {
        self.shadow.map(|s| s.id)
    }

    /// The shadow whose command cycle `k` will judge: the one under way,
    /// or one scheduled to start by `k` (the safety filter waits for it).
    pub fn shadow_at(&self, k: u64) -> Option<u32> {
        self.shadow().or_else(|| {
            self.schedule
                .iter()
                .flatten()
                .filter(|(_, at)| *at <= k)
                .map(|(id, _)| *id)
                .next_back()
        })
    }

    /// The active controller is silent past the timeout (the supervisor
    /// should restart or replace it).
    pub fn controller_silent(&self) -> bool {
        self.controller_alarm
    }

    /// Start a swap to controller `to` at `cycle`; a swap already under way
    /// is replaced. Asking for the active id does nothing.
    pub fn request_swap(&mut self, to: u32, cycle: u64) {
        if to != self.active && to != 0 {
            self.shadow = Some(Shadow {
                id: to,
                good: 0,
                silent: 0,
                started: cycle,
            });
        }
    }

    /// The estimate for cycle `k` arrived. A non-finite one is refused
    /// (counted as `bad_estimate` when cycle k is decided): the gate then
    /// acts on its propagation of the last good estimate.
    pub fn on_estimate(&mut self, k: u64, est: Estimate) {
        let finite = est
            .q1
            .iter()
            .chain(est.q2.iter())
            .chain(est.q3.iter())
            .all(|v| v.is_finite());
        if !finite {
            self.bad_estimate = true;
            return;
        }
        self.est = Some(est);
        self.est_cycle = k;
        self.received_cycle = k;
    }

    /// A shadow's verdict: its law's own output must be finite, and the
    /// command it sends (u_{k−1}) fresh and valid.
    fn classify_shadow(&self, c: &CommandIn, k: u64, now_ns: u64) -> Option<Veto> {
        if !c.u_law.iter().all(|v| v.is_finite()) {
            return Some(Veto::NonFinite);
        }
        self.classify(c, k, now_ns)
    }

    fn classify(&self, c: &CommandIn, k: u64, now_ns: u64) -> Option<Veto> {
        if c.seq != k || now_ns.saturating_sub(c.published_ns) > self.cfg.max_age_ns {
            Some(Veto::Stale)
        } else if !c.u.iter().all(|v| v.is_finite()) {
            Some(Veto::NonFinite)
        } else if c.u.amax() > self.cbf.u_hard() {
            Some(Veto::OutOfBounds)
        } else {
            None
        }
    }

    /// The estimate to act on at cycle `k`: the received one, or after the
    /// observer timeout the last one propagated by the model with u_{k−1}.
    fn estimate(&mut self, k: u64) -> (Option<Estimate>, bool) {
        let Some(est) = self.est else {
            return (None, false);
        };
        if k == self.received_cycle {
            if self.observer_alarm {
                self.observer_alarm = false;
                self.alarms.push(Alarm {
                    cycle: k,
                    kind: AlarmKind::ObserverRecovered,
                });
            }
            return (Some(est), false);
        }
        let missed = k.saturating_sub(self.received_cycle);
        if missed >= self.cfg.observer_timeout as u64 && !self.observer_alarm {
            self.observer_alarm = true;
            self.alarms.push(Alarm {
                cycle: k,
                kind: AlarmKind::ObserverSilent,
            });
        }
        if k <= self.est_cycle {
            return (Some(est), true);
        }
        // Propagate one period: the stored estimate advances by one cycle.
        // q̂3 = f_q(q̂) + d̂ (3.2): the model part is recomputed at the new
        // state, the disturbance estimate d̂ = q̂3 − f_q is held, so the CBF
        // keeps the spring and damping terms it reasons with.
        let mut x = State::zeros();
        x.fixed_rows_mut::<4>(0).copy_from(&est.q1);
        x.fixed_rows_mut::<4>(4).copy_from(&est.q2);
        let zero = slosh_model::Q4::zeros();
        let u0 = Input::zeros();
        let plant = self.plant;
        let f_q = |s: &State| -> slosh_model::Q4 {
            plant
                .deriv(0.0, s, &u0, &zero)
                .fixed_rows::<4>(4)
                .into_owned()
        };
        let d_hat = est.q3 - f_q(&x);
        let d_hat = if d_hat.iter().all(|v| v.is_finite()) {
            d_hat
        } else {
            zero
        };
        let u = self.u_prev;
        let mut f = |t: f64, s: &State| {
            let mut ds = plant.deriv(t, s, &u, &zero);
            for i in 0..4 {
                ds[4 + i] += d_hat[i];
            }
            ds
        };
        let x1 = slosh_model::integrate::rk4_step(&mut f, 0.0, &x, self.cfg.dt);
        let next = Estimate {
            q1: x1.fixed_rows::<4>(0).into_owned(),
            q2: x1.fixed_rows::<4>(4).into_owned(),
            q3: f_q(&x1) + d_hat,
        };
        self.est = Some(next);
        self.est_cycle = k;
        (Some(next), true)
    }

    /// Decide the actuation of cycle `k` from the commands that arrived.
    pub fn decide(&mut self, k: u64, now_ns: u64, cmds: &[CommandIn]) -> Decision {
        for i in 0..SCHEDULE {
            if let Some((id, at)) = self.schedule[i] {
                if at <= k {
                    self.schedule[i] = None;
                    self.request_swap(id, k);
                }
            }
        }
        let judged = self.shadow();
        let d = self.decide_on(k, now_ns, cmds);
        Decision {
            shadow: judged,
            ..d
        }
    }

    fn decide_on(&mut self, k: u64, now_ns: u64, cmds: &[CommandIn]) -> Decision {
        if core::mem::take(&mut self.bad_estimate) {
            self.vetoes.add(Veto::BadEstimate);
        }
        let (est, propagated) = self.estimate(k);
        let Some(est) = est else {
            // No estimate has ever arrived: hold still.
            return self.finish(
                k,
                Input::zeros(),
                f64::NAN,
                Some(Veto::Missing),
                true,
                None,
                false,
            );
        };
        // The active controller's latest command, and the shadow's.
        let mut active_cmd = None;
        let mut shadow_cmd = None;
        for c in cmds {
            if c.controller_id == self.active {
                active_cmd = Some(*c);
            } else if Some(c.controller_id) == self.shadow.map(|s| s.id) {
                shadow_cmd = Some(*c);
            } else {
                self.vetoes.add(Veto::WrongController);
            }
        }
        let swap = self.advance_swap(k, now_ns, shadow_cmd, &est);
        if let Some(ev) = swap {
            if ev.outcome == SwapOutcome::Switched {
                active_cmd = shadow_cmd;
            }
        }
        let veto = match active_cmd {
            None => Some(Veto::Missing),
            Some(c) => self.classify(&c, k, now_ns),
        };
        self.watch_controller(k, veto);
        match (veto, active_cmd) {
            (None, Some(c)) if !self.filtering => {
                let c = self.resumed(k, c);
                let h = self.cbf.h(&est);
                let mut swap = swap;
                if let Some(ev) = swap.as_mut().filter(|e| e.outcome == SwapOutcome::Switched) {
                    ev.du = (c.u - self.u_prev).norm();
                }
                self.finish(k, c.u, h, None, false, swap, propagated)
            }
            (v, _) if !self.filtering => {
                let fb = self.fallback(k, &est, propagated);
                let h = self.cbf.h(&est);
                self.finish(k, fb, h, v, true, swap, propagated)
            }
            (None, Some(c)) => {
                let c = self.resumed(k, c);
                let o = self.cbf.filter(c.u, &est);
                let veto = o.modified.then_some(Veto::CbfModified);
                let mut swap = swap;
                if let Some(ev) = swap.as_mut().filter(|e| e.outcome == SwapOutcome::Switched) {
                    ev.du = (o.u - self.u_prev).norm();
                }
                let d = self.finish(k, o.u, o.h, veto, false, swap, propagated);
                Decision {
                    refused: o.refused.is_some(),
                    ..d
                }
            }
            (v, _) => {
                let fb = self.fallback(k, &est, propagated);
                let o = self.cbf.filter(fb, &est);
                let d = self.finish(k, o.u, o.h, v, true, swap, propagated);
                Decision {
                    refused: o.refused.is_some(),
                    ..d
                }
            }
        }
    }

    fn advance_swap(
        &mut self,
        k: u64,
        now_ns: u64,
        cmd: Option<CommandIn>,
        _est: &Estimate,
    ) -> Option<SwapEvent> {
        let mut sh = self.shadow?;
        let verdict = cmd.map(|c| self.classify_shadow(&c, k, now_ns));
        let outcome = match verdict {
            Some(None) => {
                sh.good += 1;
                sh.silent = 0;
                (sh.good >= self.cfg.warmup).then_some(SwapOutcome::Switched)
            }
            Some(Some(Veto::NonFinite | Veto::OutOfBounds)) => Some(SwapOutcome::RefusedInvalid),
            Some(Some(_)) | None => {
                sh.good = 0;
                sh.silent += 1;
                // A shadow still starting up gets a grace period of a few
                // warm-up windows before its silence counts as failure.
                let grace = k.saturating_sub(sh.started) < 4 * self.cfg.warmup as u64 + 1000;
                (!grace && sh.silent >= self.cfg.controller_timeout)
                    .then_some(SwapOutcome::RefusedSilent)
            }
        };
        self.shadow = Some(sh);
        let outcome = outcome?;
        let ev = SwapEvent {
            cycle: k,
            from: self.active,
            to: sh.id,
            du: 0.0,
            outcome,
        };
        self.shadow = None;
        if outcome == SwapOutcome::Switched {
            self.active = sh.id;
            self.cmd_cycle = None;
            self.controller_silent = 0;
            self.controller_alarm = false;
            self.alarms.push(Alarm {
                cycle: k,
                kind: AlarmKind::SwapDone,
            });
        } else {
            self.alarms.push(Alarm {
                cycle: k,
                kind: AlarmKind::SwapRefused,
            });
        }
        Some(ev)
    }

    /// The active command as applied: right after the fallback drove, it
    /// starts from the averaged applied input (no step back to the law),
    /// saturated at the actuator bound: the offset must not turn a valid
    /// command into one the CBF refuses (its braking law then drove for
    /// the whole fade).
    fn resumed(&mut self, k: u64, mut c: CommandIn) -> CommandIn {
        let recent = self
            .cmd_cycle
            .is_some_and(|l| k.saturating_sub(l) <= RESUME_AVERAGED_GAP);
        if !recent {
            self.cmd_avg = c.u;
        }
        if self.was_fallback {
            self.resume.start(self.u_avg - self.cmd_avg);
        }
        self.cmd_avg += (c.u - self.cmd_avg) * self.avg_w;
        self.cmd_cycle = Some(k);
        c.u = crate::stage::saturate(self.resume.apply(c.u, self.cfg.dt), self.cbf.u_hard());
        c
    }

    fn watch_controller(&mut self, k: u64, veto: Option<Veto>) {
        if matches!(veto, Some(Veto::Missing | Veto::Stale)) {
            self.controller_silent = self.controller_silent.saturating_add(1);
            if self.controller_silent >= self.cfg.controller_timeout && !self.controller_alarm {
                self.controller_alarm = true;
                self.alarms.push(Alarm {
                    cycle: k,
                    kind: AlarmKind::ControllerSilent,
                });
            }
        } else {
            self.controller_silent = 0;
            if self.controller_alarm {
                self.controller_alarm = false;
                self.alarms.push(Alarm {
                    cycle: k,
                    kind: AlarmKind::ControllerRecovered,
                });
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn finish(
        &mut self,
        _k: u64,
        u: Input,
        h: f64,
        veto: Option<Veto>,
        fallback: bool,
        swap: Option<SwapEvent>,
        propagated: bool,
    ) -> Decision {
        // Last line of defence: the plant never sees a non-finite or
        // out-of-bounds value, whatever happened above.
        let u = crate::plant::actuator(u, self.cbf.u_hard());
        if let Some(v) = veto {
            self.vetoes.add(v);
        }
        if fallback {
            self.fallback_cycles += 1;
        }
        self.was_fallback = fallback;
        self.u_avg += (u - self.u_avg) * self.avg_w;
        if let Some(ev) = swap {
            self.swaps.push(ev);
        }
        self.max_abs_u = self.max_abs_u.max(u.amax());
        self.u_prev = u;
        Decision {
            u,
            h,
            veto,
            fallback,
            active: self.active,
            swap,
            propagated,
            shadow: None,
            refused: false,
        }
    }
}
