//! The drive's CoE object dictionary: the objects of a G5-series EtherCAT
//! servo drive the bridge touches, with CiA 301 access rules and the SDO
//! abort codes a refused access gets.

use std::collections::BTreeMap;

/// CiA 301 SDO abort codes (ETG1000.6 Table 41).
pub mod abort {
    /// Object does not exist in the object dictionary.
    pub const NO_OBJECT: u32 = 0x0602_0000;
    /// Subindex does not exist.
    pub const NO_SUBINDEX: u32 = 0x0609_0011;
    /// Attempt to write a read-only object.
    pub const READ_ONLY: u32 = 0x0601_0002;
    /// Subindex cannot be written, SI0 must be 0 for write access.
    pub const SI0_NOT_ZERO: u32 = 0x0601_0003;
    /// Data type does not match, length of service parameter does not match.
    pub const LENGTH: u32 = 0x0607_0010;
    /// Value range of parameter exceeded.
    pub const RANGE: u32 = 0x0609_0030;
    /// Value of parameter written too high.
    pub const TOO_HIGH: u32 = 0x0609_0031;
    /// Object cannot be mapped to the PDO.
    pub const NOT_MAPPABLE: u32 = 0x0604_0041;
    /// Data cannot be transferred because of the present device state.
    pub const DEVICE_STATE: u32 = 0x0800_0022;
    /// Command specifier not valid or unknown.
    pub const COMMAND: u32 = 0x0504_0001;
}

/// Who may write an entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Read only.
    Ro,
    /// Read and write in PRE-OP only (PDO assignment and mapping).
    RwPreOp,
    /// Read and write.
    Rw,
}

/// One subindex.
#[derive(Debug, Clone)]
pub struct Entry {
    /// Little-endian value, fixed length.
    pub value: Vec<u8>,
    /// Write rule.
    pub access: Access,
    /// May be mapped into a PDO.
    pub mappable: bool,
}

/// The dictionary.
#[derive(Debug, Clone, Default)]
pub struct Dictionary {
    entries: BTreeMap<(u16, u8), Entry>,
}

/// The drive's identity (0x1018).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Identity {
    /// 0x1018:1 (Omron: 0x83).
    pub vendor: u32,
    /// 0x1018:2.
    pub product: u32,
    /// 0x1018:3, major revision in the upper 16 bits.
    pub revision: u32,
    /// 0x1018:4.
    pub serial: u32,
}

impl Identity {
    /// An R88D-KN04H-ECT at revision 2.1 (the PDO listing of revision 2.x).
    pub const R88D_KN04H_ECT: Identity = Identity {
        vendor: 0x0000_0083,
        product: 0x0000_0007,
        revision: 0x0002_0001,
        serial: 0x0004_2042,
    };
}

/// A PDO mapping entry: index, subindex, bit length.
pub const fn map(index: u16, sub: u8, bits: u8) -> u32 {
    (index as u32) << 16 | (sub as u32) << 8 | bits as u32
}

/// The fixed receive PDO 0x1702 of revision 2.x (controlword, mode, targets).
pub const RX_1702: [u32; 7] = [
    map(0x6040, 0, 16),
    map(0x6060, 0, 8),
    map(0x607A, 0, 32),
    map(0x60FF, 0, 32),
    map(0x6071, 0, 16),
    map(0x60B8, 0, 16),
    map(0x607F, 0, 32),
];

/// The fixed receive PDO 0x1701 (controlword, target position, probe, outputs).
pub const RX_1701: [u32; 4] = [
    map(0x6040, 0, 16),
    map(0x607A, 0, 32),
    map(0x60B8, 0, 16),
    map(0x60FE, 1, 32),
];

/// The fixed transmit PDO 0x1B04 of revision 2.x.
pub const TX_1B04: [u32; 11] = [
    map(0x603F, 0, 16),
    map(0x6041, 0, 16),
    map(0x6064, 0, 32),
    map(0x6077, 0, 16),
    map(0x60F4, 0, 32),
    map(0x60B9, 0, 16),
    map(0x60BA, 0, 32),
    map(0x60BC, 0, 32),
    map(0x6061, 0, 8),
    map(0x606C, 0, 32),
    map(0x60FD, 0, 32),
];

/// The fixed transmit PDO 0x1B01.
pub const TX_1B01: [u32; 7] = [
    map(0x603F, 0, 16),
    map(0x6041, 0, 16),
    map(0x6064, 0, 32),
    map(0x6077, 0, 16),
    map(0x60F4, 0, 32),
    map(0x60B9, 0, 16),
    map(0x60FD, 0, 32),
];

/// Drive modes of 0x6502 (CiA 402 bit numbers): pp, hm, csp, csv, cst.
pub const SUPPORTED_MODES: u32 = 1 << 0 | 1 << 5 | 1 << 7 | 1 << 8 | 1 << 9;

impl Dictionary {
    /// The drive's dictionary at power-on; `revision` decides which fixed
    /// PDOs exist (0x1702/0x1B04 from major revision 2).
    pub fn drive(id: Identity) -> Self {
        let mut d = Dictionary::default();
        let ro = |v: &[u8]| (v.to_vec(), Access::Ro, false);
        d.put(0x1000, 0, ro(&0x0002_0192u32.to_le_bytes()));
        d.put(0x1018, 0, ro(&[4]));
        for (sub, v) in [id.vendor, id.product, id.revision, id.serial]
            .into_iter()
            .enumerate()
        {
            d.put(0x1018, sub as u8 + 1, ro(&v.to_le_bytes()));
        }
        let rev2 = id.revision >> 16 >= 2;
        let mut fixed: Vec<(u16, &[u32])> = vec![(0x1701, &RX_1701), (0x1B01, &TX_1B01)];
        if rev2 {
            fixed.push((0x1702, &RX_1702));
            fixed.push((0x1B04, &TX_1B04));
        }
        for (index, entries) in fixed {
            d.put(index, 0, ro(&[entries.len() as u8]));
            for (i, e) in entries.iter().enumerate() {
                d.put(index, i as u8 + 1, ro(&e.to_le_bytes()));
            }
        }
        // Variable mappings, empty at power-on.
        for index in [0x1600u16, 0x1A00] {
            d.put(index, 0, (vec![0], Access::RwPreOp, false));
            for sub in 1..=10 {
                d.put(index, sub, (vec![0; 4], Access::RwPreOp, false));
            }
        }
        // Assignment: the drive's default fixed PDOs.
        for (index, pdo) in [(0x1C12u16, 0x1701u16), (0x1C13, 0x1B01)] {
            d.put(index, 0, (vec![1], Access::RwPreOp, false));
            d.put(
                index,
                1,
                (pdo.to_le_bytes().to_vec(), Access::RwPreOp, false),
            );
        }
        let rw = |len: usize| (vec![0; len], Access::Rw, true);
        let ro_pdo = |len: usize| (vec![0; len], Access::Ro, true);
        for (index, len) in [
            (0x6040u16, 2),
            (0x6060, 1),
            (0x607A, 4),
            (0x60FF, 4),
            (0x6071, 2),
            (0x60B8, 2),
            (0x607F, 4),
        ] {
            d.put(index, 0, rw(len));
        }
        d.put(0x60FE, 0, ro(&[1]));
        d.put(0x60FE, 1, rw(4));
        for (index, len) in [
            (0x603Fu16, 2),
            (0x6041, 2),
            (0x6064, 4),
            (0x6077, 2),
            (0x60F4, 4),
            (0x60B9, 2),
            (0x60BA, 4),
            (0x60BC, 4),
            (0x6061, 1),
            (0x606C, 4),
            (0x60FD, 4),
        ] {
            d.put(index, 0, ro_pdo(len));
        }
        d.put(0x6502, 0, ro(&SUPPORTED_MODES.to_le_bytes()));
        // Quick stop deceleration (counts/s²), settable.
        d.put(
            0x6085,
            0,
            (100_000_000u32.to_le_bytes().to_vec(), Access::Rw, false),
        );
        d
    }

    fn put(&mut self, index: u16, sub: u8, (value, access, mappable): (Vec<u8>, Access, bool)) {
        self.entries.insert(
            (index, sub),
            Entry {
                value,
                access,
                mappable,
            },
        );
    }

    /// An entry.
    pub fn get(&self, index: u16, sub: u8) -> Option<&Entry> {
        self.entries.get(&(index, sub))
    }

    fn exists(&self, index: u16) -> bool {
        self.entries
            .range((index, 0)..=(index, u8::MAX))
            .next()
            .is_some()
    }

    /// Read for an SDO upload.
    pub fn read(&self, index: u16, sub: u8) -> Result<&[u8], u32> {
        match self.get(index, sub) {
            Some(e) => Ok(&e.value),
            None if self.exists(index) => Err(abort::NO_SUBINDEX),
            None => Err(abort::NO_OBJECT),
        }
    }

    /// An unsigned little-endian value (up to 4 bytes).
    pub fn u32(&self, index: u16, sub: u8) -> u32 {
        self.get(index, sub).map_or(0, |e| le(&e.value))
    }

    /// Set a value the drive itself produces (statusword, actual values).
    pub fn set(&mut self, index: u16, sub: u8, v: i64) {
        if let Some(e) = self.entries.get_mut(&(index, sub)) {
            let n = e.value.len();
            e.value.copy_from_slice(&v.to_le_bytes()[..n]);
        }
    }

    /// An SDO download in AL state `pre_op` (true: PRE-OP), with the CiA 301
    /// rules: SI0 of a mapping or assignment must be 0 while its entries are
    /// written, entries must be mappable or existing PDOs, modes must be
    /// supported.
    pub fn write(&mut self, index: u16, sub: u8, data: &[u8], pre_op: bool) -> Result<(), u32> {
        let e = match self.get(index, sub) {
            Some(e) => e,
            None if self.exists(index) => return Err(abort::NO_SUBINDEX),
            None => return Err(abort::NO_OBJECT),
        };
        match e.access {
            Access::Ro => return Err(abort::READ_ONLY),
            Access::RwPreOp if !pre_op => return Err(abort::DEVICE_STATE),
            _ => {}
        }
        if data.len() != e.value.len() {
            return Err(abort::LENGTH);
        }
        let v = le(data);
        let is_mapping = matches!(index, 0x1600 | 0x1A00);
        let is_assign = matches!(index, 0x1C12 | 0x1C13);
        if (is_mapping || is_assign) && sub > 0 {
            if self.u32(index, 0) != 0 {
                return Err(abort::SI0_NOT_ZERO);
            }
            if is_mapping {
                let (obj, osub) = ((v >> 16) as u16, (v >> 8) as u8);
                let ok = self.get(obj, osub).is_some_and(|m| m.mappable)
                    && (v & 0xFF) as usize == 8 * self.get(obj, osub).map_or(0, |m| m.value.len());
                if !ok {
                    return Err(abort::NOT_MAPPABLE);
                }
            } else {
                let wanted_base = if index == 0x1C12 { 0x1600 } else { 0x1A00 };
                let pdo = v as u16;
                if !(self.exists(pdo) && (pdo & 0xFE00) == wanted_base) {
                    return Err(abort::RANGE);
                }
            }
        }
        if (is_mapping || is_assign) && sub == 0 {
            let last = (1..=u8::MAX)
                .take_while(|&s| self.get(index, s).is_some())
                .count() as u32;
            if v > last {
                return Err(abort::TOO_HIGH);
            }
        }
        if index == 0x6060 {
            let mode = data[0] as i8;
            if !(1..=10).contains(&mode) || SUPPORTED_MODES & (1 << (mode - 1)) == 0 {
                return Err(abort::RANGE);
            }
        }
        if let Some(e) = self.entries.get_mut(&(index, sub)) {
            e.value.copy_from_slice(data);
        }
        Ok(())
    }

    /// The assigned PDOs' entries (index, subindex, bytes) for 0x1C12 or
    /// 0x1C13, in order.
    pub fn layout(&self, assign: u16) -> Vec<(u16, u8, usize)> {
        let mut out = Vec::new();
        for a in 1..=self.u32(assign, 0) as u8 {
            let pdo = self.u32(assign, a) as u16;
            for s in 1..=self.u32(pdo, 0) as u8 {
                let m = self.u32(pdo, s);
                out.push(((m >> 16) as u16, (m >> 8) as u8, (m & 0xFF) as usize / 8));
            }
        }
        out
    }
}

/// Little-endian unsigned value of up to 8 bytes.
pub fn le(b: &[u8]) -> u32 {
    let mut v = [0u8; 8];
    let n = b.len().min(8);
    v[..n].copy_from_slice(&b[..n]);
    u64::from_le_bytes(v) as u32
}
