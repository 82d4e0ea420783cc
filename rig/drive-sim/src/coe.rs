//! CoE over the mailbox (ETG1000.6 5.6): expedited SDO upload and
//! download, and aborts with the CiA 301 code, on the drive's dictionary.

use crate::od::{abort, Dictionary};

/// Mailbox type of CoE.
const MAILBOX_COE: u8 = 0x03;
/// CoE service: SDO request / response.
const SDO_REQUEST: u16 = 2;
const SDO_RESPONSE: u16 = 3;

/// What one SDO request did, for the drive's event log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sdo {
    /// Upload (read) of index:sub.
    Upload { index: u16, sub: u8 },
    /// Download (write) of `value` (little-endian, up to 4 bytes).
    Download { index: u16, sub: u8, value: u32 },
}

/// Serve one mailbox request; returns the reply's length and what was
/// asked with its outcome (`Err(abort code)`).
pub fn serve(
    request: &[u8],
    reply: &mut [u8],
    od: &mut Dictionary,
    pre_op: bool,
) -> Option<(usize, Sdo, Result<(), u32>)> {
    if request.len() < 16 || request[5] & 0x0F != MAILBOX_COE {
        return None;
    }
    let coe = u16::from_le_bytes([request[6], request[7]]);
    if coe >> 12 != SDO_REQUEST {
        return None;
    }
    let cmd = request[8];
    let index = u16::from_le_bytes([request[9], request[10]]);
    let sub = request[11];
    let data = &request[12..16];
    let counter = request[5] & 0x70;
    // (what, outcome, the reply's command byte and data)
    type Answer = (Sdo, Result<(), u32>, Option<(u8, [u8; 4])>);
    let (sdo, outcome, payload): Answer = match cmd >> 5 {
        // Initiate download.
        1 => {
            let expedited = cmd & 0x02 != 0;
            let n = if cmd & 0x01 != 0 {
                4 - ((cmd >> 2) & 0x03) as usize
            } else {
                4
            };
            let value = crate::od::le(&data[..n]);
            let sdo = Sdo::Download { index, sub, value };
            // Only expedited transfers of one subindex (no complete access).
            let result = if !expedited || cmd & 0x10 != 0 {
                Err(abort::COMMAND)
            } else {
                od.write(index, sub, &data[..n], pre_op)
            };
            // Response: initiate download response (scs = 3).
            (sdo, result, result.ok().map(|()| (0x60, [0; 4])))
        }
        // Initiate upload.
        2 => {
            let sdo = Sdo::Upload { index, sub };
            match od.read(index, sub) {
                Ok(v) if v.len() <= 4 => {
                    let mut d = [0u8; 4];
                    d[..v.len()].copy_from_slice(v);
                    let size = (4 - v.len() as u8) << 2;
                    (sdo, Ok(()), Some((0x40 | 0x02 | 0x01 | size, d)))
                }
                Ok(_) => (sdo, Err(abort::LENGTH), None),
                Err(code) => (sdo, Err(code), None),
            }
        }
        _ => (Sdo::Upload { index, sub }, Err(abort::COMMAND), None),
    };
    let (command, d) = match (outcome, payload) {
        (Ok(()), Some(p)) => p,
        _ => (0x80, outcome.err().unwrap_or(abort::COMMAND).to_le_bytes()),
    };
    reply.fill(0);
    reply[0..2].copy_from_slice(&10u16.to_le_bytes());
    reply[5] = MAILBOX_COE | counter;
    reply[6..8].copy_from_slice(&(SDO_RESPONSE << 12).to_le_bytes());
    reply[8] = command;
    reply[9..11].copy_from_slice(&index.to_le_bytes());
    reply[11] = sub;
    reply[12..16].copy_from_slice(&d);
    Some((16, sdo, outcome))
}
