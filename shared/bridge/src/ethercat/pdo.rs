//! Which PDOs the bridge assigns, and where the objects it needs sit in
//! the process data, computed from the mapping the drive reports back.

/// A mapping entry: object index, subindex, bit length.
pub type Entry = (u16, u8, u8);

/// Encode an entry as a mapping object's u32 (index:sub:bits).
pub fn encode(e: Entry) -> u32 {
    (e.0 as u32) << 16 | (e.1 as u32) << 8 | e.2 as u32
}

/// Decode a mapping object's u32.
pub fn decode(v: u32) -> Entry {
    ((v >> 16) as u16, (v >> 8) as u8, v as u8)
}

/// The objects of cyclic synchronous velocity.
pub mod object {
    /// Controlword (out).
    pub const CONTROLWORD: u16 = 0x6040;
    /// Modes of operation (out).
    pub const MODE: u16 = 0x6060;
    /// Target velocity (out, counts/s).
    pub const TARGET_VELOCITY: u16 = 0x60FF;
    /// Error code (in).
    pub const ERROR_CODE: u16 = 0x603F;
    /// Statusword (in).
    pub const STATUSWORD: u16 = 0x6041;
    /// Position actual value (in, counts).
    pub const POSITION: u16 = 0x6064;
    /// Velocity actual value (in, counts/s).
    pub const VELOCITY: u16 = 0x606C;
    /// Supported drive modes.
    pub const SUPPORTED_MODES: u16 = 0x6502;
}

/// The PDO assignment for a drive revision: the fixed 0x1702 + 0x1B04 from
/// major revision 2 (they carry mode, target velocity and velocity actual),
/// else the variable 0x1600/0x1A00 with the bridge's own mapping.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Assignment {
    /// RxPDO (outputs) index.
    pub rx: u16,
    /// TxPDO (inputs) index.
    pub tx: u16,
    /// For a variable PDO, the entries to write into it first.
    pub rx_map: Vec<Entry>,
    /// Same for the TxPDO.
    pub tx_map: Vec<Entry>,
}

impl Assignment {
    /// By the revision number of 0x1018:3 (major in the upper 16 bits).
    pub fn for_revision(revision: u32) -> Self {
        use object::*;
        if revision >> 16 >= 2 {
            Self {
                rx: 0x1702,
                tx: 0x1B04,
                rx_map: Vec::new(),
                tx_map: Vec::new(),
            }
        } else {
            Self {
                rx: 0x1600,
                tx: 0x1A00,
                rx_map: vec![(CONTROLWORD, 0, 16), (MODE, 0, 8), (TARGET_VELOCITY, 0, 32)],
                tx_map: vec![
                    (ERROR_CODE, 0, 16),
                    (STATUSWORD, 0, 16),
                    (POSITION, 0, 32),
                    (VELOCITY, 0, 32),
                ],
            }
        }
    }
}

/// Byte offsets in the outputs and inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Offsets {
    /// 0x6040 in the outputs.
    pub control: usize,
    /// 0x6060 in the outputs, if mapped.
    pub mode: Option<usize>,
    /// 0x60FF in the outputs.
    pub target_velocity: usize,
    /// 0x6041 in the inputs.
    pub status: usize,
    /// 0x603F in the inputs, if mapped.
    pub error_code: Option<usize>,
    /// 0x6064 in the inputs.
    pub position: usize,
    /// 0x606C in the inputs.
    pub velocity: usize,
    /// Output and input lengths (bytes).
    pub out_len: usize,
    /// Input length.
    pub in_len: usize,
}

fn place(entries: &[Entry]) -> Vec<(u16, u8, usize, usize)> {
    let mut at = 0;
    entries
        .iter()
        .map(|&(i, s, bits)| {
            let p = (i, s, at, bits as usize);
            at += bits as usize / 8;
            p
        })
        .collect()
}

impl Offsets {
    /// From the mapped entries of the outputs and inputs, in order; the
    /// error names the object that is missing or not whole bytes.
    pub fn from_mapping(outputs: &[Entry], inputs: &[Entry]) -> Result<Self, String> {
        if let Some(e) = outputs.iter().chain(inputs).find(|e| e.2 % 8 != 0) {
            return Err(format!(
                "mapped object {:#06x}:{:02x} is {} bits, not whole bytes",
                e.0, e.1, e.2
            ));
        }
        let (o, i) = (place(outputs), place(inputs));
        let find = |l: &[(u16, u8, usize, usize)], index: u16, bits: usize| {
            l.iter()
                .find(|e| e.0 == index && e.1 == 0 && e.3 == bits)
                .map(|e| e.2)
        };
        let need = |l: &[(u16, u8, usize, usize)], index: u16, bits: usize, dir: &str| {
            find(l, index, bits).ok_or_else(|| {
                format!("the {dir} PDOs do not map {index:#06x}:00 ({bits} bits), which velocity mode needs")
            })
        };
        use object::*;
        Ok(Self {
            control: need(&o, CONTROLWORD, 16, "receive")?,
            mode: find(&o, MODE, 8),
            target_velocity: need(&o, TARGET_VELOCITY, 32, "receive")?,
            status: need(&i, STATUSWORD, 16, "transmit")?,
            error_code: find(&i, ERROR_CODE, 16),
            position: need(&i, POSITION, 32, "transmit")?,
            velocity: need(&i, VELOCITY, 32, "transmit")?,
            out_len: outputs.iter().map(|e| e.2 as usize / 8).sum(),
            in_len: inputs.iter().map(|e| e.2 as usize / 8).sum(),
        })
    }
}

/// One cycle's inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Inputs {
    /// 0x6041.
    pub status: u16,
    /// 0x603F (0 when not mapped).
    pub error_code: u16,
    /// 0x6064.
    pub position: i32,
    /// 0x606C.
    pub velocity: i32,
}

impl Offsets {
    /// Read the inputs (`None` if the buffer is shorter than the mapping).
    pub fn read(&self, b: &[u8]) -> Option<Inputs> {
        let u16_at = |at: usize| Some(u16::from_le_bytes(b.get(at..at + 2)?.try_into().ok()?));
        let i32_at = |at: usize| Some(i32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?));
        Some(Inputs {
            status: u16_at(self.status)?,
            error_code: match self.error_code {
                Some(at) => u16_at(at)?,
                None => 0,
            },
            position: i32_at(self.position)?,
            velocity: i32_at(self.velocity)?,
        })
    }

    /// Write controlword, mode 9 and target velocity into the outputs.
    pub fn write(&self, b: &mut [u8], control: u16, target_velocity: i32) {
        if let Some(s) = b.get_mut(self.control..self.control + 2) {
            s.copy_from_slice(&control.to_le_bytes());
        }
        if let Some(at) = self.mode {
            if let Some(s) = b.get_mut(at) {
                *s = CSV as u8;
            }
        }
        if let Some(s) = b.get_mut(self.target_velocity..self.target_velocity + 4) {
            s.copy_from_slice(&target_velocity.to_le_bytes());
        }
    }
}

/// Modes of operation: cyclic synchronous velocity.
pub const CSV: i8 = 9;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_of_the_revision_2_pdos_and_of_the_own_mapping() {
        // 0x1702 and 0x1B04 as the drive reports them.
        let rx = [
            (0x6040, 0, 16),
            (0x6060, 0, 8),
            (0x607A, 0, 32),
            (0x60FF, 0, 32),
            (0x6071, 0, 16),
            (0x60B8, 0, 16),
            (0x607F, 0, 32),
        ];
        let tx = [
            (0x603F, 0, 16),
            (0x6041, 0, 16),
            (0x6064, 0, 32),
            (0x6077, 0, 16),
            (0x60F4, 0, 32),
            (0x60B9, 0, 16),
            (0x60BA, 0, 32),
            (0x60BC, 0, 32),
            (0x6061, 0, 8),
            (0x606C, 0, 32),
            (0x60FD, 0, 32),
        ];
        let o = Offsets::from_mapping(&rx, &tx).unwrap();
        assert_eq!((o.control, o.mode, o.target_velocity), (0, Some(2), 7));
        assert_eq!((o.status, o.position, o.velocity), (2, 4, 25));
        assert_eq!((o.out_len, o.in_len), (19, 33));
        let own = Assignment::for_revision(0x0001_0003);
        let o = Offsets::from_mapping(&own.rx_map, &own.tx_map).unwrap();
        assert_eq!((o.target_velocity, o.velocity, o.in_len), (3, 8, 12));
        let mut out = vec![0u8; o.out_len];
        o.write(&mut out, 0x0F, -5);
        assert_eq!(out, [0x0F, 0, 9, 0xFB, 0xFF, 0xFF, 0xFF]);
    }

    #[test]
    fn a_mapping_without_target_velocity_is_refused_naming_it() {
        let e = Offsets::from_mapping(&[(0x6040, 0, 16)], &[(0x6041, 0, 16)]).unwrap_err();
        assert!(e.contains("0x60ff:00"), "{e}");
    }
}
