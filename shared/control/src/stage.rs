//! The controller stage as both the in-process loop and the controller
//! process run it: one tracking law, either active (its output is applied)
//! or a shadow warming up for a live swap.
//!
//! A shadow runs its law on every estimate from its first cycle (so its
//! filters and integrals are warm when it takes over) but sends
//! u = u_{k−1}, the input the plant applies now: the command the safety gate
//! applies at the switch cycle therefore equals the previous input. The
//! first cycle it sees its own id on the applied actuation it sends its
//! law's output plus the offset ū_applied − ū_law, both averaged over the
//! shadow's last cycles (τ = 10 ms), which then fades
//! ([`Controller::init_bumpless`], τ = 50 ms). Averaged, not the last sample:
//! a chattering law (SMC's switching term alternates by ~2 m/s² from cycle
//! to cycle) taking over from itself gets no offset at all, where the last
//! sample would inject one chatter amplitude as a slow bias.
//!
//! Every law output is saturated at the actuator bound (the plant would
//! clip it anyway), so neither a shadow nor a swapped-in law is judged on a
//! value the actuator never applies; a non-finite output stays non-finite
//! and is vetoed by the gate.

use slosh_model::Input;

use crate::chain::{ControllerIn, Stage};
use crate::Controller;

/// The input the plant applied last and which controller produced it
/// (0: the safety filter's fallback).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Applied {
    /// u_{k−1} (m/s²), after the filter and the actuator bound.
    pub u: Input,
    /// Controller id the safety filter took it from.
    pub active: u32,
}

/// What the stage publishes for one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageOut {
    /// The command offered to the safety filter.
    pub u: Input,
    /// The law's own (saturated) output this cycle.
    pub u_law: Input,
}

/// Active or shadow.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Its commands are applied.
    Active,
    /// Warming up: it sends u_{k−1} until the gate makes it active.
    Shadow,
}

/// Averaging time of the shadow's offset estimate (s).
pub const OFFSET_TAU: f64 = 0.01;

/// Weight of the newest sample in an average over [`OFFSET_TAU`] at
/// period `dt` (the shadow's and the gate's averages alike).
#[inline]
pub fn offset_weight(dt: f64) -> f64 {
    1.0 - (-dt / OFFSET_TAU).exp()
}

/// One controller id with its law.
pub struct ControllerStage {
    law: Box<dyn Controller + Send>,
    id: u32,
    phase: Phase,
    u_bound: f64,
    dt: f64,
    /// Shadow: averaged applied input and own law output.
    avg: Option<(Input, Input)>,
}

impl ControllerStage {
    /// Its law's optimiser record (LMPC), if any.
    pub fn solver_stats(&self) -> Option<crate::SolverStats> {
        self.law.solver_stats()
    }

    /// A stage for controller `id` (≥ 1) stepped every `dt` s whose
    /// outputs saturate at ±`u_bound` per axis (the actuator bound,
    /// `limits.u_hard()`).
    pub fn new(
        law: Box<dyn Controller + Send>,
        id: u32,
        phase: Phase,
        u_bound: f64,
        dt: f64,
    ) -> Self {
        Self {
            law,
            id,
            phase,
            u_bound,
            dt,
            avg: None,
        }
    }

    /// Controller id.
    pub fn id(&self) -> u32 {
        self.id
    }

    /// Current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Law name.
    pub fn name(&self) -> &'static str {
        self.law.name()
    }
}

impl Stage for ControllerStage {
    type In<'a> = ControllerIn<'a>;
    type Out = Option<StageOut>;

    /// One cycle on the estimate and the reference; `applied` is the
    /// newest actuation the plant applied. None when there is nothing to
    /// publish (a shadow that has not seen an actuation yet has nothing to
    /// be bumpless to).
    fn step(&mut self, _k: u64, i: ControllerIn<'_>) -> Option<StageOut> {
        let dt = self.dt;
        let u_law = saturate(self.law.step(i.est, i.r, dt), self.u_bound);
        if self.phase == Phase::Shadow {
            let a = i.applied?;
            if a.active != self.id {
                // Average what the plant applied against what this law says.
                let w = offset_weight(dt);
                let (ua, ul) = self.avg.get_or_insert((a.u, u_law));
                if u_law.iter().all(|v| v.is_finite()) {
                    *ua += (a.u - *ua) * w;
                    *ul += (u_law - *ul) * w;
                }
                return Some(StageOut { u: a.u, u_law });
            }
            // Made active by the gate: take over with the averaged offset.
            let offset = self.avg.map_or(a.u - u_law, |(ua, ul)| ua - ul);
            self.law.init_bumpless(offset);
            self.phase = Phase::Active;
            let u = saturate(u_law + offset, self.u_bound);
            return Some(StageOut { u, u_law });
        }
        Some(StageOut { u: u_law, u_law })
    }
}

/// Clip each finite component to ±bound; NaN stays NaN (the gate vetoes it).
#[inline]
pub(crate) fn saturate(u: Input, bound: f64) -> Input {
    u.map(|v| {
        if v.is_finite() {
            v.clamp(-bound, bound)
        } else {
            f64::NAN
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Estimate;
    use slosh_model::RefPoint;

    struct Const(Input, Input);
    impl Controller for Const {
        fn step(&mut self, _: &Estimate, _: &RefPoint, _: f64) -> Input {
            let u = self.0 + self.1;
            self.1 = Input::zeros();
            u
        }
        fn init_bumpless(&mut self, offset: Input) {
            self.1 = offset;
        }
        fn name(&self) -> &'static str {
            "const"
        }
    }

    fn est() -> Estimate {
        Estimate::default()
    }

    fn step(s: &mut ControllerStage, r: &RefPoint, applied: Option<Applied>) -> Option<StageOut> {
        let est = est();
        Stage::step(
            s,
            0,
            ControllerIn {
                est: &est,
                r,
                applied,
            },
        )
    }

    #[test]
    fn a_shadow_sends_the_applied_input_until_it_is_made_active() {
        let law = Box::new(Const(Input::new(9.0, -0.3), Input::zeros()));
        let mut s = ControllerStage::new(law, 2, Phase::Shadow, 2.0, 1e-3);
        let r = RefPoint::default();
        assert_eq!(step(&mut s, &r, None), None);
        let a = Applied {
            u: Input::new(0.1, 0.2),
            active: 1,
        };
        let o = step(&mut s, &r, Some(a)).unwrap();
        assert_eq!(o.u, a.u);
        // Saturated at the bound, not judged on 9 m/s².
        assert_eq!(o.u_law, Input::new(2.0, -0.3));
        // Made active: the first command equals the applied input (the
        // averages of a constant are the constant).
        let mine = Applied { active: 2, ..a };
        let o = step(&mut s, &r, Some(mine)).unwrap();
        assert_eq!(s.phase(), Phase::Active);
        assert!((o.u - a.u).amax() < 1e-12, "{}", o.u);
        // The test double adds the offset to its next output once (a real
        // law fades it), saturated: then the law alone.
        let o = step(&mut s, &r, Some(mine)).unwrap();
        assert_eq!(o.u, Input::new(2.0, 0.2));
        let o = step(&mut s, &r, Some(mine)).unwrap();
        assert_eq!(o.u, Input::new(2.0, -0.3));
    }

    #[test]
    fn a_chattering_law_taking_over_from_itself_gets_no_offset() {
        // Output alternating between two values, as SMC's switching term.
        struct Chatter(bool, Input);
        impl Controller for Chatter {
            fn step(&mut self, _: &Estimate, _: &RefPoint, _: f64) -> Input {
                self.0 = !self.0;
                let u = if self.0 {
                    Input::new(1.4, -0.5)
                } else {
                    Input::new(-0.6, 1.5)
                };
                u + core::mem::take(&mut self.1)
            }
            fn init_bumpless(&mut self, offset: Input) {
                self.1 = offset;
            }
            fn name(&self) -> &'static str {
                "chatter"
            }
        }
        let mut old = Chatter(false, Input::zeros());
        let mut s = ControllerStage::new(
            Box::new(Chatter(false, Input::zeros())),
            2,
            Phase::Shadow,
            2.0,
            1e-3,
        );
        let r = RefPoint::default();
        let mut applied = None;
        for _ in 0..200 {
            step(&mut s, &r, applied);
            applied = Some(Applied {
                u: old.step(&est(), &r, 1e-3),
                active: 1,
            });
        }
        let a = applied.unwrap();
        let o = step(&mut s, &r, Some(Applied { active: 2, ..a })).unwrap();
        assert!((o.u - o.u_law).amax() < 0.1, "offset {}", o.u - o.u_law);
    }

    #[test]
    fn nan_survives_saturation() {
        let u = saturate(Input::new(f64::NAN, 5.0), 2.0);
        assert!(u[0].is_nan());
        assert_eq!(u[1], 2.0);
    }
}
