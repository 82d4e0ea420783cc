//! slosh-drive-sim: a simulated Omron R88D-KN04H-ECT (G5 series, EtherCAT,
//! CiA 402) carrying the container, which an EtherCAT main device really
//! talks to. It is the virtual rig (`slosh-drive-sim` on one end of a veth
//! pair) and the fixture of the EtherCAT bridge's tests (in-process, on
//! ethercrab's PDU loop).
//!
//! * [`esc`]: the SubDevice controller, datagrams, AL states, SII, sync
//!   managers, FMMUs, the sync-manager watchdog;
//! * [`od`], [`coe`]: the object dictionary and its SDO server;
//! * [`drive`]: CiA 402, the velocity loop, the encoder and the liquid;
//! * [`link`]: the two transports.
//!
//! The PDO layout follows the drive's public listing as far as this
//! project knows it (docs/rig.md): the fixed PDOs 0x1701/0x1B01 on every
//! revision, 0x1702/0x1B04 from revision 2, and the variable 0x1600/0x1A00.

pub mod coe;
pub mod drive;
pub mod esc;
pub mod link;
pub mod od;
pub mod sii;

use serde::Serialize;
use slosh_model::Params;

pub use drive::{Mechanics, Power};
pub use od::Identity;

/// The EtherType of EtherCAT.
pub const ETHERTYPE: u16 = 0x88A4;

/// What happened on the drive, in order, for tests and the virtual rig's log.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event {
    /// An SDO download (write) and its outcome (0 = accepted, else the
    /// abort code).
    SdoWrite {
        index: u16,
        sub: u8,
        value: u32,
        abort: u32,
    },
    /// The AL state changed (or a change was refused with `code`).
    Al { from: u8, to: u8, code: u16 },
    /// A new controlword in the outputs.
    Controlword { value: u16 },
    /// The power state changed.
    Power { state: Power },
    /// A drive fault with its 0x603F code.
    Fault { code: u16 },
    /// The sync-manager watchdog expired.
    Watchdog,
}

/// A fault the simulated link or drive is told to produce.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Inject {
    /// A drive fault with this error code, now.
    DriveFault(u16),
    /// Drop every frame until this instant (s, on the drive's clock).
    DropUntil(f64),
    /// Answer with an unchanged working counter until this instant.
    BadWkcUntil(f64),
    /// Hold each answer back this long (s) until this instant: a slow
    /// return path, the read already taken.
    SlowAnswersUntil { until: f64, by: f64 },
}

/// One planned fault.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Planned {
    /// A drive fault with this code at T.
    DriveFault { at: f64, code: u16 },
    /// Frames dropped over [T, T + D).
    LinkLoss { at: f64, len: f64 },
    /// Working counters unchanged over [T, T + D).
    BadWkc { at: f64, len: f64 },
}

/// Parse drive-fault@T[:CODE], link-loss@T+D or bad-wkc@T+D (T in seconds
/// after the axis first moves; CODE in hex).
pub fn parse_planned(s: &str) -> Result<Planned, String> {
    let bad = |why: &str| format!("{s:?}: {why}");
    let (what, when) = s.split_once('@').ok_or_else(|| bad("expected WHAT@T"))?;
    let num = |v: &str, field: &str| -> Result<f64, String> {
        v.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite() && *x >= 0.0 && *x <= 3600.0)
            .ok_or_else(|| bad(&format!("{field} must be seconds in [0, 3600], got {v:?}")))
    };
    match what {
        "drive-fault" => {
            let (t, code) = match when.split_once(':') {
                Some((t, c)) => {
                    let c = c.trim_start_matches("0x");
                    let code = u16::from_str_radix(c, 16)
                        .map_err(|_| bad(&format!("CODE must be hex (u16), got {c:?}")))?;
                    (t, code)
                }
                None => (when, 0x7305),
            };
            Ok(Planned::DriveFault {
                at: num(t, "T")?,
                code,
            })
        }
        "link-loss" | "bad-wkc" => {
            let (t, d) = when
                .split_once('+')
                .ok_or_else(|| bad("expected WHAT@T+D"))?;
            let (at, len) = (num(t, "T")?, num(d, "D")?);
            Ok(if what == "link-loss" {
                Planned::LinkLoss { at, len }
            } else {
                Planned::BadWkc { at, len }
            })
        }
        other => Err(bad(&format!(
            "{other:?} is not a fault (drive-fault, link-loss, bad-wkc)"
        ))),
    }
}

/// The drive's error code after a lost EtherCAT link while powered (the
/// CiA 301 emergency code "life guard or heartbeat error").
pub const CODE_COMM_LOST: u16 = 0x8130;

/// The drive behind the ESC: dictionary, CiA 402 state, PDO layout, log.
pub struct Device {
    /// The object dictionary.
    pub od: od::Dictionary,
    /// The CiA 402 drive and its mechanics.
    pub drive: drive::Drive,
    /// Everything that happened.
    pub events: Vec<Event>,
    outputs: Vec<(u16, u8, usize)>,
    inputs: Vec<(u16, u8, usize)>,
    last_control: Option<u16>,
}

impl Device {
    fn log(&mut self, e: Event) {
        if self.events.len() < 100_000 {
            self.events.push(e);
        }
    }

    fn publish(&mut self) {
        let d = &self.drive;
        let (status, pos, vel, fol, mode, err) = (
            d.power.statusword()
                | if d.power == Power::OperationEnabled && d.mode == 9 {
                    0x1000
                } else {
                    0
                },
            d.position_counts(),
            d.velocity_counts(),
            d.following_counts(),
            d.mode,
            d.error_code,
        );
        self.od.set(0x6041, 0, status as i64);
        self.od.set(0x6064, 0, pos as i64);
        self.od.set(0x606C, 0, vel as i64);
        self.od.set(0x60F4, 0, fol as i64);
        self.od.set(0x6061, 0, mode as i64);
        self.od.set(0x603F, 0, err as i64);
    }

    fn power_changed(&mut self, before: Power) {
        if self.drive.power != before {
            let state = self.drive.power;
            self.log(Event::Power { state });
        }
    }
}

impl esc::Application for Device {
    fn mailbox(&mut self, request: &[u8], reply: &mut [u8], al_state: u8) -> usize {
        let pre_op = al_state == esc::al::PRE_OP;
        match coe::serve(request, reply, &mut self.od, pre_op) {
            Some((n, coe::Sdo::Download { index, sub, value }, outcome)) => {
                let abort = outcome.err().unwrap_or(0);
                self.log(Event::SdoWrite {
                    index,
                    sub,
                    value,
                    abort,
                });
                n
            }
            Some((n, coe::Sdo::Upload { .. }, _)) => n,
            None => 0,
        }
    }

    fn al_change(&mut self, from: u8, to: u8, out_len: usize, in_len: usize) -> Result<(), u16> {
        let result = if to == esc::al::SAFE_OP && from == esc::al::PRE_OP {
            // The process data must match the assigned PDOs (AL status
            // codes 0x001D/0x001E: invalid output/input configuration).
            let outputs = self.od.layout(0x1C12);
            let inputs = self.od.layout(0x1C13);
            let bytes = |l: &[(u16, u8, usize)]| l.iter().map(|e| e.2).sum::<usize>();
            if bytes(&outputs) != out_len {
                Err(0x001D)
            } else if bytes(&inputs) != in_len {
                Err(0x001E)
            } else {
                self.outputs = outputs;
                self.inputs = inputs;
                Ok(())
            }
        } else {
            Ok(())
        };
        let code = result.err().unwrap_or(0);
        self.log(Event::Al { from, to, code });
        if result.is_ok() && to < esc::al::OP && from == esc::al::OP {
            // Outputs no longer valid: a powered drive treats it as lost
            // communication.
            let before = self.drive.power;
            self.drive.comm_lost(CODE_COMM_LOST);
            self.power_changed(before);
        }
        result
    }

    fn outputs(&mut self, data: &[u8], now: f64) {
        let mut at = 0;
        for &(index, sub, n) in &self.outputs {
            if at + n <= data.len() {
                let _ = self.od.write(index, sub, &data[at..at + n], false);
            }
            at += n;
        }
        self.drive.advance(now);
        let control = self.od.u32(0x6040, 0) as u16;
        let mode = self.od.u32(0x6060, 0) as u8 as i8;
        let target = self.od.u32(0x60FF, 0) as i32;
        if self.last_control != Some(control) {
            self.last_control = Some(control);
            self.log(Event::Controlword { value: control });
        }
        let before = self.drive.power;
        self.drive.command(control, mode, target);
        self.power_changed(before);
        self.publish();
    }

    fn inputs(&mut self, data: &mut [u8], now: f64) {
        let before = self.drive.power;
        self.drive.advance(now);
        self.power_changed(before);
        self.publish();
        let mut at = 0;
        for &(index, sub, n) in &self.inputs {
            if at + n <= data.len() {
                if let Ok(v) = self.od.read(index, sub) {
                    data[at..at + n].copy_from_slice(&v[..n]);
                }
            }
            at += n;
        }
    }

    fn watchdog(&mut self, now: f64) {
        self.drive.advance(now);
        self.log(Event::Watchdog);
        let before = self.drive.power;
        self.drive.comm_lost(CODE_COMM_LOST);
        if self.drive.power != before {
            self.log(Event::Fault {
                code: CODE_COMM_LOST,
            });
        }
        self.power_changed(before);
    }
}

/// One simulated drive on the wire.
pub struct DriveSim {
    esc: esc::Esc,
    /// The drive behind the ESC.
    pub device: Device,
    drop_until: f64,
    bad_wkc_until: f64,
    slow_until: f64,
    slow_by: f64,
    /// Frames answered / dropped.
    pub frames: u64,
    /// Frames dropped by an injected link loss.
    pub dropped: u64,
}

impl DriveSim {
    /// A drive of this identity carrying a container with these liquid
    /// parameters.
    pub fn new(id: Identity, mech: Mechanics, params: Params) -> Self {
        let eeprom = sii::image(&id, "R88D-KN04H-ECT");
        let mut device = Device {
            od: od::Dictionary::drive(id),
            drive: drive::Drive::new(mech, params),
            events: Vec::new(),
            outputs: Vec::new(),
            inputs: Vec::new(),
            last_control: None,
        };
        device.publish();
        Self {
            esc: esc::Esc::new(eeprom),
            device,
            drop_until: f64::NEG_INFINITY,
            bad_wkc_until: f64::NEG_INFINITY,
            slow_until: f64::NEG_INFINITY,
            slow_by: 0.0,
            frames: 0,
            dropped: 0,
        }
    }

    /// The AL state.
    pub fn al_state(&self) -> u8 {
        self.esc.al_state()
    }

    /// Apply an injected fault at `now`.
    pub fn inject(&mut self, what: Inject, now: f64) {
        match what {
            Inject::DriveFault(code) => {
                self.device.drive.advance(now);
                let before = self.device.drive.power;
                self.device.drive.fault(code);
                self.device.log(Event::Fault { code });
                self.device.power_changed(before);
                self.device.publish();
            }
            Inject::DropUntil(t) => self.drop_until = t,
            Inject::BadWkcUntil(t) => self.bad_wkc_until = t,
            Inject::SlowAnswersUntil { until, by } => (self.slow_until, self.slow_by) = (until, by),
        }
    }

    /// How long to hold back an answer processed at `now`.
    pub fn answer_delay(&self, now: f64) -> Option<std::time::Duration> {
        (now < self.slow_until).then(|| std::time::Duration::from_secs_f64(self.slow_by))
    }

    /// Time passing without frames: the drive integrates and the
    /// watchdog runs.
    pub fn tick(&mut self, now: f64) {
        let before = self.device.drive.power;
        self.device.drive.advance(now);
        self.device.power_changed(before);
        self.esc.tick(&mut self.device, now);
    }

    /// Process one Ethernet frame in place at time `now` (s); false: no
    /// answer (not EtherCAT, malformed, or dropped by an injected loss).
    pub fn process(&mut self, frame: &mut [u8], now: f64) -> bool {
        self.tick(now);
        if frame.len() < 16 || u16::from_be_bytes([frame[12], frame[13]]) != ETHERTYPE {
            return false;
        }
        if now < self.drop_until {
            self.dropped += 1;
            return false;
        }
        let bad_wkc = now < self.bad_wkc_until;
        let header = u16::from_le_bytes([frame[14], frame[15]]);
        let payload_len = (header & 0x07FF) as usize;
        let body = &mut frame[16..];
        if body.len() < payload_len {
            return false;
        }
        let mut at = 0;
        loop {
            if at + 12 > payload_len {
                return false;
            }
            let d = &mut body[at..payload_len];
            let cmd = d[0];
            let mut adp = u16::from_le_bytes([d[2], d[3]]);
            let ado = u16::from_le_bytes([d[4], d[5]]);
            let flags = u16::from_le_bytes([d[6], d[7]]);
            let len = (flags & 0x07FF) as usize;
            if 10 + len + 2 > d.len() {
                return false;
            }
            let (data, rest) = d[10..].split_at_mut(len);
            let wkc = self
                .esc
                .datagram(cmd, &mut adp, ado, data, &mut self.device, now);
            if !bad_wkc {
                let old = u16::from_le_bytes([rest[0], rest[1]]);
                rest[0..2].copy_from_slice(&old.wrapping_add(wkc).to_le_bytes());
            }
            d[2..4].copy_from_slice(&adp.to_le_bytes());
            at += 10 + len + 2;
            if flags & 0x8000 == 0 {
                break;
            }
        }
        // The frame comes back with the locally administered bit of the
        // source address set, as an ESC's port 0 sends it.
        frame[6] |= 0x02;
        self.frames += 1;
        true
    }
}
