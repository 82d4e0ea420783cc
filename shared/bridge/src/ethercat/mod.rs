//! The EtherCAT CiA 402 bridge: one servo drive in cyclic synchronous
//! velocity mode (the thesis rig's Omron R88D-KN04H-ECT), driven through
//! ethercrab (pinned 0.7.1).
//!
//! * prepare (PRE-OP, off the chain): the device must be the expected one;
//!   the PDOs are assigned by revision ([`pdo::Assignment`]), mode 9 set,
//!   CSV checked in 0x6502, the mapping read back for the offsets, then
//!   SAFE-OP;
//! * enable: OP, then the power state machine one transition per cycle
//!   (0x06 → 0x07 → 0x0F) with 0x60FF = 0, each step within its timeout;
//! * each cycle one process-data exchange in [`Bridge::measure`]: the
//!   working counter, the AL state and the statusword are checked, x0 and
//!   v0 come from 0x6064/0x606C; [`Bridge::apply`] writes the integrated
//!   set-point v_set(t_{k+1}) = v_set(t_k) + u_k·dt that the next exchange
//!   sends;
//! * faults are latched, never reset here (`slosh drive reset` is the
//!   operator's, [`Drive::reset_fault`]): a drive fault (with 0x603F),
//!   lost process data (`lost_cycles` bad exchanges in a row; the drive's
//!   own sync-manager watchdog stops the axis), the soft travel limits and
//!   the following error (the plant's safe stop then brakes through CSV);
//! * disable: 0x07 → 0x06 → 0x00, then back to INIT.
//!
//! The device half (EtherCAT, CiA 402) is [`Drive`]; this file adds the
//! set-point, the liquid model and the fault latching.
//!
//! [`Bridge::measure`]: crate::Bridge::measure
//! [`Bridge::apply`]: crate::Bridge::apply

pub mod cia402;
pub mod config;
pub mod device;
pub mod link;
pub mod pdo;

use std::any::Any;
use std::sync::Arc;
use std::time::{Duration, Instant};

use ethercrab::{PduRx, PduTx};
use serde::Serialize;
use slosh_control::plant::actuator;
use slosh_model::{Input, Params, State, Q4};

use crate::liquid::VirtualLiquid;
use crate::{BridgeError, BridgeKind, Fault, FaultKind, LiquidSource, ServoBridge};
pub use config::{EthercatConfig, Transport};
pub use device::{Drive, Identity};

/// What the plant knows that the bridge needs: the model for the virtual
/// liquid sensor and the loop's period.
#[derive(Debug, Clone, Copy)]
pub struct Setup {
    /// The first mode's parameters.
    pub params: Params,
    /// The scenario's start [x, y] (m).
    pub start: [f64; 2],
    /// Loop period (s).
    pub dt: f64,
    /// RK4 sub-steps of the liquid model per period.
    pub substeps: usize,
    /// The actuator's bound on |u| (m/s²).
    pub u_bound: f64,
    /// The plan moves the container in y, which this one-axis rig cannot.
    pub moves_y: bool,
}

/// Starts a transport for ethercrab's PDU loop and returns what keeps it
/// running (dropped at the end).
pub type LinkStart = Box<dyn FnOnce(PduTx<'static>, PduRx<'static>) -> Box<dyn Any + Send> + Send>;

/// How frames reach the drive.
pub enum Link {
    /// The profile's interface and transport; `on_thread` runs first on
    /// each exchange thread (its placement: CPU, SCHED_FIFO).
    Interface {
        /// Placement of the exchange threads.
        on_thread: Arc<dyn Fn() -> Result<(), String> + Send + Sync>,
    },
    /// A transport in this process (the simulated drive in tests).
    InProcess(LinkStart),
}

/// The drive's state for the report.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, serde::Deserialize)]
pub struct DriveReport {
    /// Exchanges done in the loop.
    pub exchanges: u64,
    /// Exchanges that failed (timeout, working counter, AL state).
    pub bad_exchanges: u64,
    /// Longest run of bad exchanges.
    pub worst_bad_run: u32,
    /// The statusword last read.
    pub statusword: u16,
    /// The counts last read.
    pub position_counts: i32,
    /// Answers that came after their exchange gave up (raw transport).
    pub late_answers: u64,
    /// The largest following error seen, |x_sent - x_encoder| (m).
    #[serde(default)]
    pub following_peak_m: f64,
}

/// Time constant of the encoder's share of the reported x0 and ẋ0 (s).
///
/// A velocity-mode drive performs a set-point a period after it is
/// computed, through its own velocity loop: the encoder lags the commands
/// by a period plus that loop's lag. Fed back as the measurement, that lag
/// made every law chatter at ±u_hard on the virtual rig (mean |Δu| 5.8
/// m/s² per cycle under LQR against 0.008 with the simulated plant). So x0
/// and ẋ0 are the model's prediction (driven by the applied inputs, as the
/// liquid is) steered towards the encoder by a critically damped
/// second-order correction with both poles at −1/τ: the encoder's slow part
/// (drift, a disturbance, a slipping belt) comes back within a few τ, its
/// fast part (the drive's lag) does not enter the loop, and the
/// following-error check watches the encoder against the set-point's
/// integral.
///
/// The correction is an acceleration, ω²·(x_enc − x̂0) + 2ω·(v_enc − ẋ̂0)
/// with ω = 1/τ, added to the model's ẋ0: a sudden encoder-minus-model
/// difference D moves x0's acceleration by ω²·D, never x0 itself. The
/// first-order pull it replaces moved x0 by D·dt/τ in one cycle, which the
/// ESO reads as an acceleration of D/(τ·dt): a period the plant skipped
/// after a stall (the drive held its set-point 1 ms longer than the model,
/// 0.4 mm at 0.4 m/s) made the LQR swing to u_hard, 32.4 m/s²; the same
/// difference now moves x0's acceleration by 0.15 m/s².
///
/// The encoder is read when the frame reaches the drive, later than t_k by
/// the plant's wake-up and half the round trip: it is moved back to t_k at
/// its own velocity, and the set-point's integral is taken over the wall
/// time each set-point was in the drive. A read whose trip took over
/// [`TRIP_TRUSTED`] times the usual one is not dated well enough: it, and
/// an exchange without an answer, keep the last correction.
pub const ENCODER_TAU: f64 = 0.05;

/// A round trip up to this many times the usual one (a slow average of
/// the trips) dates its read well enough for x0.
pub const TRIP_TRUSTED: f64 = 2.0;

/// The weight of one trip in the usual one: about the last 100.
const TRIP_WEIGHT: f64 = 0.01;

/// The bridge.
pub struct EthercatBridge {
    drive: Drive,
    setup: Setup,
    /// Counts at x = 0.
    home: f64,
    liquid: VirtualLiquid,
    v_set: f64,
    /// The set-point in the drive since `sent_at`, and where the drive
    /// should be by the set-points' integral over wall time.
    v_sent: f64,
    sent_at: Option<Instant>,
    x_sent: f64,
    following_peak: f64,
    /// The usual round trip (s), once one was timed.
    trip_usual: Option<f64>,
    /// The correction added to the model's ẋ0 each cycle (m/s²), from the
    /// last dated read ([`ENCODER_TAU`]).
    correction: f64,
    cycle: u64,
    /// Exchanges done in the loop (one per measure).
    exchanges: u64,
    fault: Option<Fault>,
}

impl EthercatBridge {
    /// A bridge on `link`, not yet opened.
    pub fn new(cfg: EthercatConfig, setup: Setup, link: Link) -> Self {
        let liquid = VirtualLiquid::new(
            setup.params,
            setup.start,
            setup.dt,
            setup.substeps,
            setup.u_bound,
        );
        Self {
            drive: Drive::new(cfg, link),
            setup,
            home: 0.0,
            liquid,
            v_set: 0.0,
            v_sent: 0.0,
            sent_at: None,
            x_sent: setup.start[0],
            following_peak: 0.0,
            trip_usual: None,
            correction: 0.0,
            cycle: 0,
            exchanges: 0,
            fault: None,
        }
    }

    /// Exchange counts and the last statusword.
    pub fn report(&self) -> DriveReport {
        DriveReport {
            exchanges: self.exchanges,
            following_peak_m: self.following_peak,
            ..self.drive.report()
        }
    }

    fn latch(&mut self, kind: FaultKind, code: u32) {
        if self.fault.is_none() {
            self.fault = Some(Fault {
                kind,
                code,
                cycle: self.cycle,
            });
        }
    }

    fn metres(&self, counts: i32) -> f64 {
        (counts as f64 - self.home) / self.drive.config().counts_per_m()
    }
}

impl ServoBridge for EthercatBridge {
    fn kind(&self) -> BridgeKind {
        BridgeKind::Ethercat
    }

    fn liquid(&self) -> LiquidSource {
        LiquidSource::Model
    }

    fn prepare(&mut self) -> Result<(), BridgeError> {
        if self.setup.moves_y {
            return Err(BridgeError::Config(
                "bridge.kind = \"ethercat\": the rig drives one axis (x), but the plan moves the container in y".into(),
            ));
        }
        self.drive.open()
    }

    fn enable(&mut self) -> Result<(), BridgeError> {
        self.drive.set_outputs(cia402::command::DISABLE_VOLTAGE, 0);
        self.drive.into_op()?;
        self.drive.power_up()?;
        let first = self.drive.read()?;
        let cpm = self.drive.config().counts_per_m();
        self.home = match self.drive.config().home_counts {
            Some(h) => h as f64,
            None => first.position as f64 - self.setup.start[0] * cpm,
        };
        let x0 = self.metres(first.position);
        self.x_sent = x0;
        (self.v_set, self.v_sent, self.sent_at) = (0.0, 0.0, None);
        self.correction = 0.0;
        self.liquid.correct_x(x0, first.velocity as f64 / cpm);
        Ok(())
    }

    fn measure(&mut self, late: Option<Duration>) -> Q4 {
        self.exchanges += 1;
        let cfg = self.drive.config();
        let (cpm, [lo, hi], follow, lost) = (
            cfg.counts_per_m(),
            cfg.soft_limits,
            cfg.following_error_max,
            cfg.lost_cycles,
        );
        let send = Instant::now();
        let got = self.drive.exchange();
        // The drive read its encoder and took the new set-point about
        // halfway through the round trip.
        let trip = send.elapsed();
        let half_trip = trip / 2;
        let read_at = send + half_trip;
        if let Some(prev) = self.sent_at {
            self.x_sent += self.v_sent * (read_at - prev).as_secs_f64();
        }
        (self.v_sent, self.sent_at) = (self.v_set, Some(read_at));
        match got {
            Some(i) => {
                let t = trip.as_secs_f64();
                let usual = *self.trip_usual.get_or_insert(t);
                let dated = t <= TRIP_TRUSTED * usual;
                self.trip_usual = Some(usual + TRIP_WEIGHT * (t - usual));
                let (x_read, v_enc) = (self.metres(i.position), i.velocity as f64 / cpm);
                let behind = late.map_or(0.0, |l| (l + half_trip).as_secs_f64());
                let x_enc = x_read - v_enc * behind;
                let model = self.liquid.state();
                if dated {
                    let w = 1.0 / ENCODER_TAU;
                    self.correction = w * w * (x_enc - model[2]) + 2.0 * w * (v_enc - model[6]);
                }
                // A fault, or power lost without one (a quick stop at the
                // drive, safe torque off): the axis no longer follows.
                if cia402::State::is_fault(i.status)
                    || cia402::State::of(i.status) != cia402::State::OperationEnabled
                {
                    self.latch(FaultKind::Drive, i.error_code as u32);
                }
                if !(lo..=hi).contains(&x_read) {
                    self.latch(FaultKind::TravelLimit, 0);
                }
                let following = (self.x_sent - x_read).abs();
                self.following_peak = self.following_peak.max(following);
                if following > follow {
                    self.latch(FaultKind::Following, 0);
                }
            }
            None if self.drive.bad_run() >= lost => self.latch(FaultKind::ProcessData, 0),
            None => {}
        }
        let model = self.liquid.state();
        self.liquid
            .correct_x(model[2], model[6] + self.correction * self.setup.dt);
        self.liquid.q()
    }

    fn apply(&mut self, k: u64, u: Input) {
        self.cycle = k;
        let a = actuator(u, self.setup.u_bound).x;
        // The set-point the next exchange sends.
        self.v_set += a * self.setup.dt;
        let v_counts = (self.v_set * self.drive.config().counts_per_m())
            .round()
            .clamp(i32::MIN as f64, i32::MAX as f64) as i32;
        self.drive
            .set_outputs(cia402::command::ENABLE_OPERATION, v_counts);
        self.liquid.predict(Input::new(a, 0.0));
    }

    fn state(&self) -> State {
        self.liquid.state()
    }

    fn container_velocity(&self) -> [f64; 2] {
        let x = self.liquid.state();
        [x[6], 0.0]
    }

    fn fault(&self) -> Option<Fault> {
        self.fault
    }

    fn drive_report(&self) -> Option<DriveReport> {
        Some(self.report())
    }

    fn disable(&mut self) {
        self.v_set = 0.0;
        self.drive.close();
    }
}
