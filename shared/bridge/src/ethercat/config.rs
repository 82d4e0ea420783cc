//! `[bridge.ethercat]` of a launch profile: the interface, the encoder and
//! belt, the limits and the exchange thread. Checked before anything starts.

use serde::{Deserialize, Serialize};

/// How frames reach the interface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Transport {
    /// The bridge's own raw-socket threads ([`super::link::RawLink`]):
    /// answers that come after their exchange gave up are dropped.
    #[default]
    Raw,
    /// ethercrab's io_uring loop: fewer wake-ups, but a late answer ends
    /// it (ethercrab 0.7.1), and with it the run's process data. Only where
    /// no answer ever comes after `exchange_timeout_us`.
    IoUring,
}

/// The expected device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Expected {
    /// Vendor ID (Omron: 0x83).
    pub vendor: u32,
    /// Product code (R88D-KN04H-ECT: 0x07).
    pub product: u32,
}

impl Default for Expected {
    fn default() -> Self {
        Self {
            vendor: 0x83,
            product: 0x07,
        }
    }
}

/// The EtherCAT CiA 402 bridge's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EthercatConfig {
    /// Network interface the drive is on (raw Ethernet).
    pub interface: String,
    /// Encoder counts per motor revolution (a 20-bit encoder: 1048576).
    pub pulses_per_rev: f64,
    /// Container travel per motor revolution (m): belt pulley circumference
    /// over the gear ratio.
    pub travel_per_rev: f64,
    /// +1 when counts grow with the scenario's x, −1 otherwise.
    #[serde(default = "one")]
    pub direction: i32,
    /// Counts at x = 0 of the scenario. Absent: the axis is homed at the
    /// scenario's start, i.e. the counts read at enable are its start.x.
    #[serde(default)]
    pub home_counts: Option<i64>,
    /// Soft travel limits of the container's x (m): beyond them the bridge
    /// latches a fault and the plant's safe stop brakes.
    pub soft_limits: [f64; 2],
    /// Largest difference between the integrated set-point and the
    /// encoder (m).
    #[serde(default = "following_default")]
    pub following_error_max: f64,
    /// Bad exchanges (timeout, working counter, AL state) in a row that
    /// latch a process-data fault.
    #[serde(default = "lost_default")]
    pub lost_cycles: u32,
    /// How long one exchange may take (µs).
    #[serde(default = "timeout_default")]
    pub exchange_timeout_us: u64,
    /// Frames through the bridge's raw socket threads or ethercrab's io_uring.
    #[serde(default)]
    pub transport: Transport,
    /// CPU of the exchange thread (absent: the plant's).
    #[serde(default)]
    pub exchange_cpu: Option<usize>,
    /// SCHED_FIFO priority of the exchange thread (0: normal scheduling).
    #[serde(default)]
    pub exchange_fifo: i32,
    /// The device that must answer.
    #[serde(default)]
    pub expect: Expected,
    /// Power-state steps (0x06 → 0x07 → 0x0F) and AL changes must finish
    /// within this many ms each.
    #[serde(default = "step_default")]
    pub step_timeout_ms: u64,
}

fn one() -> i32 {
    1
}
fn following_default() -> f64 {
    0.01
}
fn lost_default() -> u32 {
    5
}
fn timeout_default() -> u64 {
    500
}
fn step_default() -> u64 {
    500
}

impl EthercatConfig {
    /// Counts per metre of travel, signed by the direction.
    pub fn counts_per_m(&self) -> f64 {
        self.direction as f64 * self.pulses_per_rev / self.travel_per_rev
    }

    /// Every field's bounds; the error names the field (under
    /// `bridge.ethercat.`) and the reason.
    pub fn check(&self) -> Result<(), (String, String)> {
        let bad = |f: &str, why: String| Err((format!("bridge.ethercat.{f}"), why));
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if self.interface.is_empty() || self.interface.len() > 15 || self.interface.contains('/') {
            return bad(
                "interface",
                format!(
                    "must be a network interface name (1-15 characters), got {:?}",
                    self.interface
                ),
            );
        }
        if !pos(self.pulses_per_rev) || self.pulses_per_rev > 1e9 {
            return bad(
                "pulses_per_rev",
                format!("must be in (0, 1e9], got {}", self.pulses_per_rev),
            );
        }
        if !pos(self.travel_per_rev) || self.travel_per_rev > 10.0 {
            return bad(
                "travel_per_rev",
                format!("must be in (0, 10] m, got {}", self.travel_per_rev),
            );
        }
        if self.direction != 1 && self.direction != -1 {
            return bad(
                "direction",
                format!("must be 1 or -1, got {}", self.direction),
            );
        }
        let [lo, hi] = self.soft_limits;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return bad(
                "soft_limits",
                format!("must be [min, max] with min < max, got [{lo}, {hi}]"),
            );
        }
        // The encoder's i32 must hold the whole travel.
        let span = (hi - lo) * self.counts_per_m().abs();
        if span > i32::MAX as f64 / 2.0 {
            return bad(
                "soft_limits",
                format!(
                    "{:.3} m is {span:.0} counts, more than the drive's 32-bit position holds",
                    hi - lo
                ),
            );
        }
        if !pos(self.following_error_max) || self.following_error_max > 1.0 {
            return bad(
                "following_error_max",
                format!("must be in (0, 1] m, got {}", self.following_error_max),
            );
        }
        if !(1..=1000).contains(&self.lost_cycles) {
            return bad(
                "lost_cycles",
                format!("must be 1..=1000, got {}", self.lost_cycles),
            );
        }
        if !(50..=100_000).contains(&self.exchange_timeout_us) {
            return bad(
                "exchange_timeout_us",
                format!("must be 50..=100000 µs, got {}", self.exchange_timeout_us),
            );
        }
        if !(0..=99).contains(&self.exchange_fifo) {
            return bad(
                "exchange_fifo",
                format!("must be 0 (off) or 1..=99, got {}", self.exchange_fifo),
            );
        }
        if !(10..=60_000).contains(&self.step_timeout_ms) {
            return bad(
                "step_timeout_ms",
                format!("must be 10..=60000 ms, got {}", self.step_timeout_ms),
            );
        }
        Ok(())
    }
}
