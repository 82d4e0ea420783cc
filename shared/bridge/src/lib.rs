//! The servo bridge: the plant side of the loop, as a library seam (the
//! model is ros2_control's hardware interface). The plant process drives
//! one [`Bridge`] through its lifecycle:
//!
//! 1. [`Bridge::prepare`], off the real-time path: open and check the
//!    device, configure it (a drive: identity, PDO mapping, operation mode);
//! 2. [`Bridge::enable`]: power the axis, holding zero velocity;
//! 3. each cycle [`Bridge::measure`] q_k at the start of the period, then
//!    [`Bridge::apply`] u_k over [t_k, t_{k+1}];
//! 4. [`Bridge::disable`] at the end, on every exit path (also when the
//!    bridge is dropped after an error).
//!
//! A fault (a drive fault with its code, lost process data, a soft limit) is
//! latched by the implementation and never reset by it; the plant reads it
//! each cycle and brakes with its own [`safe_stop`].
//!
//! A drive in velocity mode gets the integrated set-point
//! v_set(t_{k+1}) = v_set(t_k) + u_k·dt per axis, sent at the start of the
//! period, so its own velocity loop reproduces the commanded acceleration
//! over [t_k, t_{k+1}].

pub mod ethercat;
pub mod liquid;
pub mod safe_stop;
mod sim;

use std::time::Duration;

use serde::{Deserialize, Serialize};
use slosh_model::{Input, State, Q4};

pub use safe_stop::{Latched, Liquid, SafeStop, HOLD_TAU};
pub use sim::SimBridge;

/// Which implementation drives the axis (`[bridge] kind` of a launch
/// profile).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BridgeKind {
    /// The nonlinear model (2.19), simulated in the plant process.
    #[default]
    Sim,
    /// One CiA 402 drive over EtherCAT in cyclic synchronous velocity.
    Ethercat,
}

impl BridgeKind {
    /// Its name in profiles, flags and reports.
    pub fn name(self) -> &'static str {
        match self {
            BridgeKind::Sim => "sim",
            BridgeKind::Ethercat => "ethercat",
        }
    }
}

impl std::str::FromStr for BridgeKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "sim" => Ok(BridgeKind::Sim),
            "ethercat" => Ok(BridgeKind::Ethercat),
            other => Err(format!("\"{other}\": not a bridge (sim, ethercat)")),
        }
    }
}

/// Where the liquid's coordinates [x1, y1] of q come from: a drive's
/// encoders measure the container only.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LiquidSource {
    /// The simulated plant's own state.
    Simulated,
    /// Predicted by the nonlinear model (2.19) from the applied input, the
    /// container's states from the encoders ([`liquid::VirtualLiquid`]).
    Model,
}

/// Where a bridge is in its lifecycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Made, nothing opened.
    Created,
    /// Opened and configured, the axis not powered.
    Prepared,
    /// Powered, following the inputs.
    Enabled,
    /// Powered down after running.
    Disabled,
}

/// What a latched fault is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// The drive reported a fault (its error code in [`Fault::code`]).
    Drive,
    /// Process data lost for too many cycles in a row.
    ProcessData,
    /// The container left its soft travel limits.
    TravelLimit,
    /// The encoder fell behind the integrated set-point by more than the
    /// following-error limit.
    Following,
}

/// A fault the bridge latched: it stays until the operator resets the
/// device, never reset by the bridge.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Fault {
    /// What.
    pub kind: FaultKind,
    /// The device's code (0 where it has none).
    pub code: u32,
    /// Cycle it was latched at.
    pub cycle: u64,
}

/// A bridge that cannot be prepared or enabled.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The configuration cannot work (exit 2).
    #[error("{0}")]
    Config(String),
    /// The device refused or is not the expected one (exit 1).
    #[error("{0}")]
    Device(String),
}

/// One implementation: a simulation or a drive. Called only through
/// [`Bridge`], which keeps the lifecycle's order.
pub trait ServoBridge: Send {
    /// Which implementation this is.
    fn kind(&self) -> BridgeKind;
    /// Where q's liquid coordinates come from.
    fn liquid(&self) -> LiquidSource;
    /// Open and configure, off the real-time path.
    fn prepare(&mut self) -> Result<(), BridgeError>;
    /// Power the axis, holding zero velocity.
    fn enable(&mut self) -> Result<(), BridgeError>;
    /// Sample q = [x1, y1, x0, y0] at the start of the current period t_k.
    /// `late` is how long after t_k this call began (None when periods
    /// have no wall time, in lockstep): a drive read later than t_k moves
    /// its encoder back to t_k with it.
    fn measure(&mut self, late: Option<Duration>) -> Q4;
    /// Apply u_k over [t_k, t_{k+1}] (k = the period just measured).
    fn apply(&mut self, k: u64, u: Input);
    /// The full state x_k as far as the bridge knows it (the simulation
    /// knows it; a drive reports its encoders and the liquid's source).
    fn state(&self) -> State;
    /// Container velocity [ẋ0, ẏ0] (m/s), for the safe stop.
    fn container_velocity(&self) -> [f64; 2];
    /// The latched fault, if any.
    fn fault(&self) -> Option<Fault>;
    /// Power the axis down.
    fn disable(&mut self);
    /// A drive's exchange counters (None for the simulation).
    fn drive_report(&self) -> Option<ethercat::DriveReport> {
        None
    }
}

/// A bridge's state for the run's report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BridgeStatus {
    /// Which implementation ran.
    pub kind: BridgeKind,
    /// Where it ended in its lifecycle.
    pub phase: Phase,
    /// Its latched fault.
    pub fault: Option<Fault>,
    /// Where the liquid's coordinates came from.
    pub liquid: LiquidSource,
    /// A drive's exchanges: counts, bad ones, late answers, last statusword
    /// (absent for the simulation).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drive: Option<ethercat::DriveReport>,
}

/// An implementation behind its lifecycle: prepare, enable, cycle,
/// disable, each in order; disabled when dropped.
pub struct Bridge {
    inner: Box<dyn ServoBridge>,
    phase: Phase,
}

impl Bridge {
    /// Wrap an implementation, not yet prepared.
    pub fn new(inner: Box<dyn ServoBridge>) -> Self {
        Self {
            inner,
            phase: Phase::Created,
        }
    }

    fn step(&mut self, from: Phase, to: Phase, what: &str) -> Result<(), BridgeError> {
        if self.phase != from {
            return Err(BridgeError::Config(format!(
                "{} bridge: {what} when {:?}, not {from:?}",
                self.inner.kind().name(),
                self.phase
            )));
        }
        self.phase = to;
        Ok(())
    }

    /// Open and configure (from Created).
    pub fn prepare(&mut self) -> Result<(), BridgeError> {
        self.inner.prepare()?;
        self.step(Phase::Created, Phase::Prepared, "prepare")
    }

    /// Power the axis (from Prepared).
    pub fn enable(&mut self) -> Result<(), BridgeError> {
        if self.phase == Phase::Prepared {
            self.inner.enable()?;
        }
        self.step(Phase::Prepared, Phase::Enabled, "enable")
    }

    /// q_k, begun `late` after t_k.
    #[inline]
    pub fn measure(&mut self, late: Option<Duration>) -> Q4 {
        self.inner.measure(late)
    }

    /// Apply u_k; ignored unless enabled (a disabled axis holds still).
    #[inline]
    pub fn apply(&mut self, k: u64, u: Input) {
        if self.phase == Phase::Enabled {
            self.inner.apply(k, u);
        }
    }

    /// x_k as far as known.
    #[inline]
    pub fn state(&self) -> State {
        self.inner.state()
    }

    /// [ẋ0, ẏ0].
    #[inline]
    pub fn container_velocity(&self) -> [f64; 2] {
        self.inner.container_velocity()
    }

    /// The latched fault.
    #[inline]
    pub fn fault(&self) -> Option<Fault> {
        self.inner.fault()
    }

    /// Power down (once, from Enabled; otherwise nothing to do).
    pub fn disable(&mut self) {
        if self.phase == Phase::Enabled {
            self.inner.disable();
            self.phase = Phase::Disabled;
        }
    }

    /// For the report.
    pub fn status(&self) -> BridgeStatus {
        BridgeStatus {
            kind: self.inner.kind(),
            phase: self.phase,
            fault: self.inner.fault(),
            liquid: self.inner.liquid(),
            drive: self.inner.drive_report(),
        }
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        self.disable();
    }
}

/// `[bridge]` of a launch profile: what drives the axes and, for a drive,
/// its settings. Read by the launcher (checked before anything starts) and
/// by the plant process (from the same file).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeSection {
    /// `sim` (the nonlinear model) or `ethercat` (one CiA 402 drive).
    pub kind: Option<String>,
    /// `[bridge.ethercat]`: needed when kind = "ethercat".
    pub ethercat: Option<ethercat::EthercatConfig>,
}

/// A checked `[bridge]`: the kind, and the drive's settings where it has one.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeChoice {
    /// Which implementation.
    pub kind: BridgeKind,
    /// Its settings (Some exactly when kind is `Ethercat`).
    pub ethercat: Option<ethercat::EthercatConfig>,
}

impl BridgeSection {
    /// Check it; the error is `(field, reason)`.
    pub fn check(&self) -> Result<BridgeChoice, (String, String)> {
        let kind = match self.kind.as_deref() {
            None => BridgeKind::Sim,
            Some(k) => k.parse().map_err(|why| ("bridge.kind".to_string(), why))?,
        };
        match (kind, &self.ethercat) {
            (BridgeKind::Ethercat, None) => Err((
                "bridge.ethercat".into(),
                "kind = \"ethercat\" needs a [bridge.ethercat] table (interface, pulses_per_rev, travel_per_rev, soft_limits)".into(),
            )),
            (BridgeKind::Ethercat, Some(c)) => {
                c.check()?;
                Ok(BridgeChoice {
                    kind,
                    ethercat: Some(c.clone()),
                })
            }
            (BridgeKind::Sim, Some(_)) => Err((
                "bridge.ethercat".into(),
                "given, but kind is \"sim\"; set kind = \"ethercat\" or remove the table".into(),
            )),
            (BridgeKind::Sim, None) => Ok(BridgeChoice {
                kind,
                ethercat: None,
            }),
        }
    }

    /// The `[bridge]` table of a profile file (its other tables are the
    /// launcher's), checked; errors as `path: field: reason`.
    pub fn from_profile(path: &std::path::Path) -> Result<BridgeChoice, String> {
        #[derive(Deserialize)]
        struct OnlyBridge {
            bridge: Option<BridgeSection>,
        }
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let p: OnlyBridge =
            toml::from_str(&text).map_err(|e| format!("{}: {}", path.display(), e.message()))?;
        p.bridge
            .unwrap_or_default()
            .check()
            .map_err(|(f, why)| format!("{}: {f}: {why}", path.display()))
    }
}
