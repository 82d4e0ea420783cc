//! The servo drive behind the ESC: the CiA 402 power state machine, a
//! first-order velocity loop in cyclic synchronous velocity mode, the
//! encoder in counts, and the liquid carried by the container with the
//! nonlinear model (2.19), so a closed loop through the drive moves real
//! (simulated) liquid.

use serde::Serialize;
use slosh_model::{integrate::rk4_step, Input, Params, Plant, State, Q4};

/// CiA 402 power states (IEC 61800-7-201 Figure 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Power {
    /// Switch on disabled.
    SwitchOnDisabled,
    /// Ready to switch on.
    ReadyToSwitchOn,
    /// Switched on.
    SwitchedOn,
    /// Operation enabled: the velocity loop follows 0x60FF.
    OperationEnabled,
    /// Quick stop active: decelerating, then switch on disabled.
    QuickStopActive,
    /// Fault reaction active: decelerating, then fault.
    FaultReactionActive,
    /// Fault: until a fault reset (controlword bit 7 rising).
    Fault,
}

impl Power {
    /// Its statusword (remote, voltage enabled where powered).
    pub fn statusword(self) -> u16 {
        let s = match self {
            Power::SwitchOnDisabled => 0x0040,
            Power::ReadyToSwitchOn => 0x0031,
            Power::SwitchedOn => 0x0033,
            Power::OperationEnabled => 0x0037,
            Power::QuickStopActive => 0x0017,
            Power::FaultReactionActive => 0x001F,
            Power::Fault => 0x0008,
        };
        s | 0x0200
    }
}

/// The mechanics and the encoder.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mechanics {
    /// Encoder counts per metre of travel (pulses per revolution over
    /// travel per revolution).
    pub counts_per_m: f64,
    /// +1 or −1: the sign of counts for positive travel.
    pub direction: f64,
    /// The encoder's count at x0 = 0 (an incremental encoder starts anywhere).
    pub offset_counts: i64,
    /// Velocity-loop time constant (s).
    pub tau_v: f64,
    /// Largest acceleration the motor gives (m/s²).
    pub a_limit: f64,
    /// Deceleration of a quick stop and of the fault reaction (m/s²).
    pub a_quick_stop: f64,
    /// An unpowered axis coasts to rest with this time constant (s).
    pub tau_coast: f64,
    /// Container position at power-on (m).
    pub x0: f64,
}

impl Default for Mechanics {
    fn default() -> Self {
        Self {
            // A 20-bit encoder (G5 400 W motor) on a 100 mm/rev belt pulley.
            counts_per_m: 1_048_576.0 / 0.1,
            direction: 1.0,
            offset_counts: 123_456,
            tau_v: 0.002,
            a_limit: 30.0,
            a_quick_stop: 5.0,
            tau_coast: 0.2,
            x0: 0.0,
        }
    }
}

/// The drive.
pub struct Drive {
    pub(crate) power: Power,
    mech: Mechanics,
    plant: Plant,
    /// [x1, y1, x0, y0, ẋ1, ẏ1, ẋ0, ẏ0] (y unused: one axis).
    x: State,
    /// Last integrated instant (s).
    t: Option<f64>,
    /// Velocity set-point in m/s (from 0x60FF).
    v_set: f64,
    /// Operation mode in use (0x6060).
    pub(crate) mode: i8,
    last_control: u16,
    /// 0x603F.
    pub(crate) error_code: u16,
    /// A fault whose cause stays (a wiring fault, an overheated motor): a
    /// reset does not clear it.
    persistent_fault: Option<u16>,
    /// Largest η̄ of the liquid seen (m).
    pub(crate) eta_peak: f64,
}

/// The largest integration step (s).
const H_MAX: f64 = 2.5e-4;
/// Between two calls longer than this (a paused process) the drive is
/// integrated only this far.
const GAP_MAX: f64 = 0.05;

impl Drive {
    /// At rest at `mech.x0`, switch on disabled.
    pub fn new(mech: Mechanics, params: Params) -> Self {
        let mut x = State::zeros();
        x[2] = mech.x0;
        Self {
            power: Power::SwitchOnDisabled,
            mech,
            plant: Plant::new(params),
            x,
            t: None,
            v_set: 0.0,
            mode: 0,
            last_control: 0,
            error_code: 0,
            persistent_fault: None,
            eta_peak: 0.0,
        }
    }

    /// The CiA 402 power state.
    pub fn power_state(&self) -> Power {
        self.power
    }

    /// The largest sloshing height η̄ of the liquid so far (m).
    pub fn eta_peak(&self) -> f64 {
        self.eta_peak
    }

    /// The model's state (the liquid and the container).
    pub fn state(&self) -> State {
        self.x
    }

    /// The encoder.
    pub fn position_counts(&self) -> i32 {
        (self.mech.offset_counts as f64 + self.mech.direction * self.mech.counts_per_m * self.x[2])
            .round() as i64 as i32
    }

    /// Velocity in counts/s.
    pub fn velocity_counts(&self) -> i32 {
        (self.mech.direction * self.mech.counts_per_m * self.x[6]).round() as i32
    }

    /// The following error in counts (set-point velocity minus actual, as
    /// the velocity loop sees it, integrated over one τ_v).
    pub fn following_counts(&self) -> i32 {
        (self.mech.direction * self.mech.counts_per_m * (self.v_set - self.x[6]) * self.mech.tau_v)
            .round() as i32
    }

    /// A new controlword, mode and target velocity (counts/s); at most one
    /// power transition per call, as the drive's cycle takes them.
    pub fn command(&mut self, control: u16, mode: i8, target_counts: i32) -> Option<Power> {
        self.mode = mode;
        self.v_set = target_counts as f64 / (self.mech.direction * self.mech.counts_per_m);
        let rising_reset = control & 0x80 != 0 && self.last_control & 0x80 == 0;
        self.last_control = control;
        use Power::*;
        let next = match self.power {
            Fault if rising_reset && self.persistent_fault.is_none() => Some(SwitchOnDisabled),
            Fault | FaultReactionActive => None,
            // Disable voltage.
            _ if control & 0x02 == 0 => Some(SwitchOnDisabled),
            // Quick stop.
            OperationEnabled if control & 0x04 == 0 => Some(QuickStopActive),
            ReadyToSwitchOn | SwitchedOn if control & 0x04 == 0 => Some(SwitchOnDisabled),
            QuickStopActive => None,
            // Shutdown.
            SwitchOnDisabled | SwitchedOn | OperationEnabled if control & 0x87 == 0x06 => {
                Some(ReadyToSwitchOn)
            }
            // Switch on (also disable operation).
            ReadyToSwitchOn | OperationEnabled if control & 0x8F == 0x07 => Some(SwitchedOn),
            ReadyToSwitchOn if control & 0x8F == 0x0F => Some(SwitchedOn),
            // Enable operation.
            SwitchedOn if control & 0x8F == 0x0F => Some(OperationEnabled),
            _ => None,
        }
        .filter(|&p| p != self.power);
        if next == Some(SwitchOnDisabled) && self.power == Fault {
            self.error_code = 0;
        }
        if let Some(p) = next {
            self.power = p;
        }
        next
    }

    /// A drive fault: the fault reaction brakes the axis, then holds it in
    /// Fault with the code in 0x603F.
    pub fn fault(&mut self, code: u16) {
        self.error_code = code;
        self.power = match self.power {
            Power::Fault => Power::Fault,
            Power::SwitchOnDisabled => Power::Fault,
            _ => Power::FaultReactionActive,
        };
    }

    /// A fault whose cause stays until `None` is set: the drive faults
    /// with `code` now and a reset leaves it in fault.
    pub fn set_persistent_fault(&mut self, code: Option<u16>) {
        self.persistent_fault = code;
        if let Some(c) = code {
            self.fault(c);
        }
    }

    /// Lost communication while powered: a fault (the outputs are stale).
    pub fn comm_lost(&mut self, code: u16) {
        if self.power != Power::Fault && self.power != Power::SwitchOnDisabled {
            self.fault(code);
        }
    }

    /// Integrate up to `now` (s).
    pub fn advance(&mut self, now: f64) {
        let t0 = *self.t.get_or_insert(now);
        let span = (now - t0).clamp(0.0, GAP_MAX);
        self.t = Some(now);
        let n = (span / H_MAX).ceil() as usize;
        for _ in 0..n {
            self.step(span / n as f64);
        }
    }

    fn step(&mut self, h: f64) {
        let v = self.x[6];
        let m = &self.mech;
        let stop_to_rest = |a: f64| (-v / h).clamp(-a, a);
        let a = match self.power {
            Power::OperationEnabled if self.mode == 9 => {
                ((self.v_set - v) / m.tau_v).clamp(-m.a_limit, m.a_limit)
            }
            // Any other mode holds still under power.
            Power::OperationEnabled => stop_to_rest(m.a_limit),
            Power::QuickStopActive | Power::FaultReactionActive => stop_to_rest(m.a_quick_stop),
            _ => -v / m.tau_coast,
        };
        let plant = self.plant;
        let u = Input::new(a, 0.0);
        let d = Q4::zeros();
        let mut f = |t: f64, x: &State| plant.deriv(t, x, &u, &d);
        self.x = rk4_step(&mut f, 0.0, &self.x, h);
        self.x[1] = 0.0;
        self.x[5] = 0.0;
        let eta = slosh_model::height::eta_bar(&self.plant.params, self.x[0], self.x[1]);
        self.eta_peak = self.eta_peak.max(eta);
        let at_rest = self.x[6].abs() < 1e-6;
        if at_rest {
            self.power = match self.power {
                Power::QuickStopActive => Power::SwitchOnDisabled,
                Power::FaultReactionActive => Power::Fault,
                p => p,
            };
        }
    }
}
