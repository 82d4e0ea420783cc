//! The EtherCAT SubDevice controller (ESC) of one drive: its register and
//! process memory, the datagrams that read and write it (ETG1000.4), the AL
//! state machine, the SII interface, sync managers, FMMUs and the
//! sync-manager watchdog. What lies behind the PDI (the drive's own
//! microcontroller) is an [`Application`].

use crate::sii;

/// ESC register addresses used here (ETG1000.4 Table 31 ff.).
mod reg {
    pub const STATION_ADDRESS: usize = 0x0010;
    pub const DL_STATUS: usize = 0x0110;
    pub const AL_CONTROL: usize = 0x0120;
    pub const AL_STATUS: usize = 0x0130;
    pub const AL_STATUS_CODE: usize = 0x0134;
    pub const WATCHDOG_DIVIDER: usize = 0x0400;
    pub const SM_WATCHDOG: usize = 0x0420;
    pub const SII_CONTROL: usize = 0x0502;
    pub const SII_ADDRESS: usize = 0x0504;
    pub const SII_DATA: usize = 0x0508;
    pub const FMMU: usize = 0x0600;
    pub const SM: usize = 0x0800;
}

/// AL states (ETG1000.6 Table 9).
pub mod al {
    /// INIT.
    pub const INIT: u8 = 1;
    /// PRE-OP.
    pub const PRE_OP: u8 = 2;
    /// BOOT.
    pub const BOOT: u8 = 3;
    /// SAFE-OP.
    pub const SAFE_OP: u8 = 4;
    /// OP.
    pub const OP: u8 = 8;
    /// Error indication bit of AL status.
    pub const ERROR: u8 = 0x10;
    /// AL status code: sync manager watchdog.
    pub const CODE_SM_WATCHDOG: u16 = 0x001B;
    /// AL status code: invalid requested state change.
    pub const CODE_INVALID_CHANGE: u16 = 0x0011;
    /// AL status code: bootstrap not supported.
    pub const CODE_NO_BOOT: u16 = 0x0013;
}

/// The drive behind the PDI.
pub trait Application {
    /// A mailbox request arrived in the out-mailbox; write the answer into
    /// `reply` (the in-mailbox) and return its length (0: none).
    fn mailbox(&mut self, request: &[u8], reply: &mut [u8], al_state: u8) -> usize;
    /// The main device asks for AL state `to` from `from`; an error is the
    /// AL status code. `out_len`/`in_len` are the process-data sync
    /// managers' configured lengths.
    fn al_change(&mut self, from: u8, to: u8, out_len: usize, in_len: usize) -> Result<(), u16>;
    /// Fresh outputs (the RxPDO bytes) at time `now` (s).
    fn outputs(&mut self, data: &[u8], now: f64);
    /// The inputs (TxPDO bytes) at time `now`, sampled as the frame passes.
    fn inputs(&mut self, data: &mut [u8], now: f64);
    /// The sync-manager watchdog expired: the outputs are no longer valid.
    fn watchdog(&mut self, now: f64);
}

/// What one datagram did, for the working counter.
#[derive(Debug, Default, Clone, Copy)]
struct Touch {
    read: bool,
    write: bool,
}

impl Touch {
    /// ETG1000.4 working counter: a read or a write counts 1; in a
    /// read-write command the write counts 2.
    fn wkc(self, read_write: bool) -> u16 {
        let w = if read_write { 2 } else { 1 };
        self.read as u16 + w * self.write as u16
    }
}

/// The controller's state: 64 KiB of register and process memory.
pub struct Esc {
    mem: Vec<u8>,
    eeprom: Vec<u16>,
    /// Last SM2 (outputs) write, for the watchdog.
    last_outputs: Option<f64>,
}

const SM_COUNT: usize = 8;
const FMMU_COUNT: usize = 8;

impl Esc {
    /// An ESC in INIT with this SII image.
    pub fn new(eeprom: Vec<u16>) -> Self {
        let mut mem = vec![0u8; 0x1_0000];
        mem[0x0000] = 0x11; // type
        mem[0x0001] = 0x02; // revision
        mem[0x0004] = FMMU_COUNT as u8;
        mem[0x0005] = SM_COUNT as u8;
        mem[0x0006] = 8; // process RAM (KiB)
        mem[0x0007] = 0x0F; // port 0 MII, others unused
                            // Support flags: no distributed clocks (the bridge runs free-run).
        mem[0x0008] = 0x00;
        // DL status: PDI operational, link and communication on port 0,
        // ports 1..3 closed.
        mem[reg::DL_STATUS..reg::DL_STATUS + 2].copy_from_slice(&0x5611u16.to_le_bytes());
        mem[reg::AL_STATUS] = al::INIT;
        // SII: 8-byte reads, 2-byte addresses.
        mem[reg::SII_CONTROL] = 0x40 | 0x80;
        mem[reg::WATCHDOG_DIVIDER..reg::WATCHDOG_DIVIDER + 2]
            .copy_from_slice(&2498u16.to_le_bytes());
        mem[reg::SM_WATCHDOG..reg::SM_WATCHDOG + 2].copy_from_slice(&1000u16.to_le_bytes());
        Self {
            mem,
            eeprom,
            last_outputs: None,
        }
    }

    /// Configured station address.
    pub fn station_address(&self) -> u16 {
        self.u16(reg::STATION_ADDRESS)
    }

    /// The AL state (without the error bit).
    pub fn al_state(&self) -> u8 {
        self.mem[reg::AL_STATUS] & 0x0F
    }

    /// The AL status code.
    pub fn al_status_code(&self) -> u16 {
        self.u16(reg::AL_STATUS_CODE)
    }

    fn u16(&self, at: usize) -> u16 {
        u16::from_le_bytes([self.mem[at], self.mem[at + 1]])
    }

    fn sm(&self, i: usize) -> Sm {
        let b = &self.mem[reg::SM + 8 * i..reg::SM + 8 * i + 8];
        Sm {
            start: u16::from_le_bytes([b[0], b[1]]) as usize,
            len: u16::from_le_bytes([b[2], b[3]]) as usize,
            control: b[4],
            enabled: b[6] & 1 == 1,
        }
    }

    fn set_sm_full(&mut self, i: usize, full: bool) {
        let at = reg::SM + 8 * i + 5;
        if full {
            self.mem[at] |= 0x08;
        } else {
            self.mem[at] &= !0x08;
        }
    }

    /// Bytes the main device may not write (identity, status registers).
    fn read_only(at: usize) -> bool {
        at < 0x0010
            || (0x0110..0x0120).contains(&at)
            || (0x0130..0x0140).contains(&at)
            || (SII_DATA_RANGE).contains(&at)
            || (reg::SM..reg::SM + 8 * SM_COUNT).contains(&at) && (at - reg::SM) % 8 == 5
    }

    /// Execute one datagram on `data` (in place); returns the working
    /// counter increment.
    pub fn datagram(
        &mut self,
        cmd: u8,
        adp: &mut u16,
        ado: u16,
        data: &mut [u8],
        app: &mut dyn Application,
        now: f64,
    ) -> u16 {
        let logical = ((ado as u32) << 16) | *adp as u32;
        let (addressed, read, write) = match cmd {
            0 => (false, false, false),
            // Auto-increment: addressed when ADP is 0, incremented on passing.
            1..=3 | 13 => {
                let hit = *adp == 0;
                *adp = adp.wrapping_add(1);
                (hit, cmd != 2, cmd == 2 || cmd == 3)
            }
            4..=6 | 14 => (
                *adp == self.station_address(),
                cmd != 5,
                cmd == 5 || cmd == 6,
            ),
            7..=9 => {
                *adp = adp.wrapping_add(1);
                (true, cmd != 8, cmd == 8 || cmd == 9)
            }
            10..=12 => return self.logical(cmd, logical, data, app, now),
            _ => (false, false, false),
        };
        if !addressed {
            return 0;
        }
        let at = ado as usize;
        let end = (at + data.len()).min(self.mem.len());
        let mut touch = Touch::default();
        if read {
            self.before_read(at, end, app, now);
            if cmd == 7 || cmd == 9 {
                // Broadcast reads OR every device's data into the frame.
                for (d, m) in data.iter_mut().zip(&self.mem[at..end]) {
                    *d |= *m;
                }
            } else {
                data[..end - at].copy_from_slice(&self.mem[at..end]);
            }
            touch.read = true;
            self.after_read(at, end);
        }
        // Read-multiple-write: the addressed device reads; nothing to write.
        if write && cmd != 13 && cmd != 14 {
            for (i, &d) in data[..end - at].iter().enumerate() {
                if !Self::read_only(at + i) {
                    self.mem[at + i] = d;
                }
            }
            touch.write = true;
            self.after_write(at, end, app, now);
        }
        touch.wkc(read && write)
    }

    fn logical(
        &mut self,
        cmd: u8,
        addr: u32,
        data: &mut [u8],
        app: &mut dyn Application,
        now: f64,
    ) -> u16 {
        let mut touch = Touch::default();
        let (dl_start, dl_end) = (addr as u64, addr as u64 + data.len() as u64);
        for i in 0..FMMU_COUNT {
            let f = &self.mem[reg::FMMU + 16 * i..reg::FMMU + 16 * i + 16];
            let log = u32::from_le_bytes([f[0], f[1], f[2], f[3]]) as u64;
            let len = u16::from_le_bytes([f[4], f[5]]) as u64;
            let phys = u16::from_le_bytes([f[8], f[9]]) as usize;
            let (kind, active) = (f[11], f[12] & 1 == 1);
            if !active || len == 0 {
                continue;
            }
            let (lo, hi) = (log.max(dl_start), (log + len).min(dl_end));
            if lo >= hi {
                continue;
            }
            let (d0, p0, n) = (
                (lo - dl_start) as usize,
                phys + (lo - log) as usize,
                (hi - lo) as usize,
            );
            if kind == 1 && cmd != 11 {
                self.before_read(p0, p0 + n, app, now);
                data[d0..d0 + n].copy_from_slice(&self.mem[p0..p0 + n]);
                touch.read = true;
            } else if kind == 2 && cmd != 10 {
                self.mem[p0..p0 + n].copy_from_slice(&data[d0..d0 + n]);
                touch.write = true;
                self.after_write(p0, p0 + n, app, now);
            }
        }
        touch.wkc(cmd == 12)
    }

    /// Inputs are sampled as the frame reads them.
    fn before_read(&mut self, at: usize, end: usize, app: &mut dyn Application, now: f64) {
        let sm = self.sm(3);
        if sm.enabled && sm.len > 0 && overlaps(at, end, sm.start, sm.len) {
            let (s, l) = (sm.start, sm.len);
            app.inputs(&mut self.mem[s..s + l], now);
        }
    }

    fn after_read(&mut self, at: usize, end: usize) {
        // The in-mailbox is emptied by reading its last byte.
        let sm = self.sm(1);
        if sm.enabled && sm.len > 0 && (at..end).contains(&(sm.start + sm.len - 1)) {
            self.set_sm_full(1, false);
        }
    }

    fn after_write(&mut self, at: usize, end: usize, app: &mut dyn Application, now: f64) {
        if overlaps(at, end, reg::AL_CONTROL, 2) {
            self.al_control(app);
        }
        if overlaps(at, end, reg::SII_CONTROL, 2) {
            self.sii_command();
        }
        let out_mbx = self.sm(0);
        if out_mbx.enabled
            && out_mbx.len > 0
            && (at..end).contains(&(out_mbx.start + out_mbx.len - 1))
        {
            self.mailbox(app);
        }
        let out = self.sm(2);
        if out.enabled
            && out.len > 0
            && (at..end).contains(&(out.start + out.len - 1))
            && self.al_state() >= al::SAFE_OP
        {
            self.last_outputs = Some(now);
            let (s, l) = (out.start, out.len);
            app.outputs(&self.mem[s..s + l], now);
        }
    }

    fn mailbox(&mut self, app: &mut dyn Application) {
        let (req, reply) = (self.sm(0), self.sm(1));
        if !reply.enabled || reply.len == 0 {
            return;
        }
        let request = self.mem[req.start..req.start + req.len].to_vec();
        let mut out = vec![0u8; reply.len];
        let n = app.mailbox(&request, &mut out, self.al_state());
        if n > 0 {
            self.mem[reply.start..reply.start + reply.len].copy_from_slice(&out);
            self.set_sm_full(1, true);
        }
    }

    fn al_control(&mut self, app: &mut dyn Application) {
        let ctl = self.mem[reg::AL_CONTROL];
        let to = ctl & 0x0F;
        let ack = ctl & 0x10 != 0;
        let status = self.mem[reg::AL_STATUS];
        let from = status & 0x0F;
        if status & al::ERROR != 0 {
            if !ack && to > from {
                return;
            }
            if ack {
                self.mem[reg::AL_STATUS] = from;
                self.set_code(0);
            }
        }
        if to == from {
            return;
        }
        let allowed = match to {
            al::INIT => Ok(()),
            al::PRE_OP if from != al::BOOT => Ok(()),
            al::SAFE_OP if from >= al::PRE_OP && from != al::BOOT => Ok(()),
            al::OP if from >= al::SAFE_OP => Ok(()),
            al::BOOT => Err(al::CODE_NO_BOOT),
            _ => Err(al::CODE_INVALID_CHANGE),
        };
        let result = allowed.and_then(|()| app.al_change(from, to, self.sm_len(2), self.sm_len(3)));
        match result {
            Ok(()) => {
                self.mem[reg::AL_STATUS] = to;
                if to < al::SAFE_OP {
                    self.last_outputs = None;
                }
            }
            Err(code) => {
                self.mem[reg::AL_STATUS] = from | al::ERROR;
                self.set_code(code);
            }
        }
    }

    fn sm_len(&self, i: usize) -> usize {
        let sm = self.sm(i);
        if sm.enabled {
            sm.len
        } else {
            0
        }
    }

    fn set_code(&mut self, code: u16) {
        self.mem[reg::AL_STATUS_CODE..reg::AL_STATUS_CODE + 2].copy_from_slice(&code.to_le_bytes());
    }

    fn sii_command(&mut self) {
        let cmd = self.mem[reg::SII_CONTROL + 1];
        // Read (bit 8 of the control word); writes and reloads are not
        // supported by this image.
        if cmd & 0x01 != 0 {
            let word = u32::from_le_bytes([
                self.mem[reg::SII_ADDRESS],
                self.mem[reg::SII_ADDRESS + 1],
                self.mem[reg::SII_ADDRESS + 2],
                self.mem[reg::SII_ADDRESS + 3],
            ]) as usize;
            for i in 0..4 {
                let w = self.eeprom.get(word + i).copied().unwrap_or(0xFFFF);
                let at = reg::SII_DATA + 2 * i;
                self.mem[at..at + 2].copy_from_slice(&w.to_le_bytes());
            }
        }
        // Done at once: clear the command and busy bits; the capability
        // bits (8-byte reads, 2-byte addresses) are the ESC's own.
        self.mem[reg::SII_CONTROL] = 0x40 | 0x80;
        self.mem[reg::SII_CONTROL + 1] = 0;
    }

    /// The watchdog between frames: outputs that stop coming while in OP
    /// are invalid after the configured time (drop to SAFE-OP with the error).
    pub fn tick(&mut self, app: &mut dyn Application, now: f64) {
        let out = self.sm(2);
        let Some(last) = self.last_outputs else {
            return;
        };
        if !(out.enabled && out.control & 0x40 != 0 && self.al_state() == al::OP) {
            return;
        }
        let divider = self.u16(reg::WATCHDOG_DIVIDER) as f64;
        let unit = (divider + 2.0) * 40e-9;
        let limit = self.u16(reg::SM_WATCHDOG) as f64 * unit;
        if limit > 0.0 && now - last > limit {
            self.mem[reg::AL_STATUS] = al::SAFE_OP | al::ERROR;
            self.set_code(al::CODE_SM_WATCHDOG);
            self.last_outputs = None;
            app.watchdog(now);
        }
    }
}

const SII_DATA_RANGE: std::ops::Range<usize> = reg::SII_DATA..reg::SII_DATA + 8;

struct Sm {
    start: usize,
    len: usize,
    control: u8,
    enabled: bool,
}

fn overlaps(at: usize, end: usize, start: usize, len: usize) -> bool {
    at < start + len && start < end
}

/// The SII image's physical buffer addresses, re-exported for tests.
pub use sii::{MBX_IN, MBX_OUT, PD_IN, PD_OUT};
