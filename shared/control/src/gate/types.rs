//! What goes into and out of the gate: commands, decisions, vetoes,
//! alarms, swap events, settings, and the fixed-capacity logs that keep them.

use serde::{Deserialize, Serialize};
use slosh_model::Input;

/// Entries a [`Log`] keeps.
pub const LOG: usize = 64;

/// Why a command was not applied as sent (the keys of `vetoes_by_reason`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Veto {
    /// NaN or infinite component.
    NonFinite,
    /// A component beyond the actuator bound.
    OutOfBounds,
    /// For another cycle (seq) or older than the age limit.
    Stale,
    /// From a controller that is not the active one.
    WrongController,
    /// Valid, but the CBF had to modify it (the filtered command is applied).
    CbfModified,
    /// The active controller sent nothing for this cycle.
    Missing,
    /// The estimate of this cycle was not finite: the gate acted on its
    /// own propagation of the last good one.
    BadEstimate,
}

impl Veto {
    /// Every reason, in the order the summaries list them.
    pub const ALL: [Veto; 7] = [
        Veto::NonFinite,
        Veto::OutOfBounds,
        Veto::Stale,
        Veto::WrongController,
        Veto::CbfModified,
        Veto::Missing,
        Veto::BadEstimate,
    ];

    /// Its key in `vetoes_by_reason`.
    pub fn key(self) -> &'static str {
        match self {
            Veto::NonFinite => "non_finite",
            Veto::OutOfBounds => "out_of_bounds",
            Veto::Stale => "stale",
            Veto::WrongController => "wrong_controller",
            Veto::CbfModified => "cbf_modified",
            Veto::Missing => "missing",
            Veto::BadEstimate => "bad_estimate",
        }
    }

    /// What it means, for a reader of the summary.
    pub fn meaning(self) -> &'static str {
        match self {
            Veto::NonFinite => "a NaN or infinite command",
            Veto::OutOfBounds => "a command beyond the actuator bound",
            Veto::Stale => "a command for another cycle or too old",
            Veto::WrongController => {
                "from a controller neither active nor warming up: after a swap, the retired one's last commands before it stops"
            }
            Veto::CbfModified => "valid, changed by the CBF to keep the sloshing bound",
            Veto::Missing => "nothing from the active controller in time",
            Veto::BadEstimate => "a non-finite estimate, replaced by the filter's own propagation",
        }
    }
}

/// Count of vetoes per reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct VetoCounts {
    /// NaN or infinite.
    pub non_finite: u64,
    /// Beyond the actuator bound.
    pub out_of_bounds: u64,
    /// Wrong seq or too old.
    pub stale: u64,
    /// Not from the active controller.
    pub wrong_controller: u64,
    /// Modified by the CBF.
    pub cbf_modified: u64,
    /// Nothing from the active controller.
    pub missing: u64,
    /// Non-finite estimates replaced by the gate's propagation.
    #[serde(default)]
    pub bad_estimate: u64,
}

impl VetoCounts {
    pub(super) fn add(&mut self, v: Veto) {
        match v {
            Veto::NonFinite => self.non_finite += 1,
            Veto::OutOfBounds => self.out_of_bounds += 1,
            Veto::Stale => self.stale += 1,
            Veto::WrongController => self.wrong_controller += 1,
            Veto::CbfModified => self.cbf_modified += 1,
            Veto::Missing => self.missing += 1,
            Veto::BadEstimate => self.bad_estimate += 1,
        }
    }

    /// All vetoes together.
    pub fn total(&self) -> u64 {
        self.non_finite
            + self.out_of_bounds
            + self.stale
            + self.wrong_controller
            + self.cbf_modified
            + self.missing
            + self.bad_estimate
    }
}

/// One command as the gate sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandIn {
    /// Id of the controller process that sent it (never 0).
    pub controller_id: u32,
    /// Cycle the command is meant for.
    pub seq: u64,
    /// Commanded container acceleration (m/s²).
    pub u: Input,
    /// The law's own output (a shadow sends u = u_{k−1} and is judged on
    /// this one being finite; for the active controller it equals `u`).
    pub u_law: Input,
    /// When it was published (monotonic ns).
    pub published_ns: u64,
}

/// What raised an alarm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlarmKind {
    /// The active controller has been silent for the timeout: fallback runs.
    ControllerSilent,
    /// The active controller is back after a silence.
    ControllerRecovered,
    /// No estimate for the timeout: the gate propagates its own.
    ObserverSilent,
    /// Estimates arrive again.
    ObserverRecovered,
    /// A swap took effect.
    SwapDone,
    /// A swap was refused; the old controller stays active.
    SwapRefused,
}

impl AlarmKind {
    /// Human text for reports.
    pub fn text(self) -> &'static str {
        match self {
            AlarmKind::ControllerSilent => "active controller silent: fallback law engaged",
            AlarmKind::ControllerRecovered => "active controller back: fallback released",
            AlarmKind::ObserverSilent => "observer silent: propagating the last estimate",
            AlarmKind::ObserverRecovered => "observer back",
            AlarmKind::SwapDone => "swap took effect",
            AlarmKind::SwapRefused => "swap refused: old controller stays active",
        }
    }
}

/// An alarm at a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Alarm {
    /// Cycle it was raised at.
    pub cycle: u64,
    /// What happened.
    pub kind: AlarmKind,
}

/// How a swap ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SwapOutcome {
    /// The new controller became active.
    Switched,
    /// Its commands were invalid during warm-up.
    RefusedInvalid,
    /// It was silent or stale too long during warm-up.
    RefusedSilent,
}

/// One swap attempt, logged when it ends.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SwapEvent {
    /// Cycle the swap took effect (or was refused) at.
    pub cycle: u64,
    /// Controller id active before.
    pub from: u32,
    /// Controller id asked to take over.
    pub to: u32,
    /// |u_new − u_old| at the switch (m/s²); 0 for a refusal.
    pub du: f64,
    /// How it ended.
    pub outcome: SwapOutcome,
}

/// Gate settings (cycles and ns).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GateConfig {
    /// Control period (s), for the observer-silent propagation.
    pub dt: f64,
    /// Cycles without a command before the ControllerSilent alarm.
    pub controller_timeout: u32,
    /// Cycles without an estimate before the ObserverSilent alarm.
    pub observer_timeout: u32,
    /// Consecutive fresh valid shadow commands before a swap takes effect.
    pub warmup: u32,
    /// Cycles the fallback tracks the plan on a propagated estimate before
    /// it brakes (the observer is being restarted meanwhile).
    pub track_propagated: u32,
    /// Oldest a command may be when the gate decides (ns).
    pub max_age_ns: u64,
}

/// What the gate decided for one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The actuation to publish.
    pub u: Input,
    /// h(x̂) of (3.55).
    pub h: f64,
    /// Why the active command was not applied as sent (None: applied as is).
    pub veto: Option<Veto>,
    /// The fallback law produced `u`.
    pub fallback: bool,
    /// Active controller id after this cycle.
    pub active: u32,
    /// A swap that ended this cycle.
    pub swap: Option<SwapEvent>,
    /// The estimate used was propagated by the gate (observer silent).
    pub propagated: bool,
    /// The shadow whose command this cycle judged (a swap under way).
    pub shadow: Option<u32>,
    /// The CBF refused the command it filtered (its braking law drove).
    pub refused: bool,
}

/// Fixed-capacity log (keeps the first `LOG` entries, counts the rest).
#[derive(Debug, Clone, Copy)]
pub struct Log<T: Copy> {
    items: [Option<T>; LOG],
    len: usize,
    dropped: u64,
}

impl<T: Copy> Default for Log<T> {
    fn default() -> Self {
        Self {
            items: [None; LOG],
            len: 0,
            dropped: 0,
        }
    }
}

impl<T: Copy> Log<T> {
    pub(super) fn push(&mut self, t: T) {
        if self.len < LOG {
            self.items[self.len] = Some(t);
            self.len += 1;
        } else {
            self.dropped += 1;
        }
    }

    /// Logged entries in order.
    pub fn iter(&self) -> impl Iterator<Item = &T> {
        self.items[..self.len].iter().flatten()
    }

    /// Entries beyond the capacity that were counted but not kept.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}
