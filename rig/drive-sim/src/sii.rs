//! The drive's SII EEPROM image (ETG1000.6 5.4, ETG2010): identity,
//! mailbox, and the string, general, FMMU and sync-manager categories.

use crate::od::Identity;

/// Physical addresses of the four sync managers' buffers.
pub const MBX_OUT: u16 = 0x1000;
/// Mailbox in (drive → main device).
pub const MBX_IN: u16 = 0x1080;
/// Mailbox size (bytes).
pub const MBX_LEN: u16 = 128;
/// Outputs (RxPDO) buffer.
pub const PD_OUT: u16 = 0x1100;
/// Inputs (TxPDO) buffer.
pub const PD_IN: u16 = 0x1180;

/// The image as 16-bit words.
pub fn image(id: &Identity, name: &str) -> Vec<u16> {
    let mut b = vec![0u8; 0x80];
    // ESC configuration area: PDI control, config; checksum in word 7.
    b[0] = 0x05; // PDI: 16-bit µC interface (what a drive uses)
    b[14] = crc8(&b[..14]);
    put32(&mut b, 0x08 * 2, id.vendor);
    put32(&mut b, 0x0A * 2, id.product);
    put32(&mut b, 0x0C * 2, id.revision);
    put32(&mut b, 0x0E * 2, id.serial);
    // Standard mailbox: receive (out) and send (in) offset and size.
    for (word, v) in [
        (0x18, MBX_OUT),
        (0x19, MBX_LEN),
        (0x1A, MBX_IN),
        (0x1B, MBX_LEN),
        (0x1C, 0x0004), // protocols: CoE
        (0x3E, 0x0003), // size: 4 KiB - 1 (in KiB)
        (0x3F, 0x0001), // version
    ] {
        put16(&mut b, word * 2, v);
    }
    // Strings (10): 1 = the name.
    let mut strings = vec![1u8, name.len() as u8];
    strings.extend_from_slice(name.as_bytes());
    category(&mut b, 10, &strings);
    // General (30): group, image, order, name; CoE: SDO, PDO assign, PDO
    // configuration (no complete access); one physical port.
    let mut general = vec![0u8; 32];
    general[0] = 1; // group string
    general[2] = 1; // order string
    general[3] = 1; // name string
    general[5] = 0x01 | 0x04 | 0x08;
    general[16] = 0x01; // ports: port 0 MII
    category(&mut b, 30, &general);
    // FMMU (40): outputs, inputs, mailbox status.
    category(&mut b, 40, &[1, 2, 3, 0]);
    // Sync managers (41): start, length, control, -, enable, type.
    let mut sms = Vec::new();
    for (start, len, control, kind) in [
        (MBX_OUT, MBX_LEN, 0x26u8, 1u8),
        (MBX_IN, MBX_LEN, 0x22, 2),
        (PD_OUT, 0, 0x64, 3),
        (PD_IN, 0, 0x20, 4),
    ] {
        sms.extend_from_slice(&start.to_le_bytes());
        sms.extend_from_slice(&len.to_le_bytes());
        sms.extend_from_slice(&[control, 0, 1, kind]);
    }
    category(&mut b, 41, &sms);
    b.extend_from_slice(&[0xFF, 0xFF]);
    b.resize(4096, 0xFF);
    b.chunks(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]))
        .collect()
}

fn category(b: &mut Vec<u8>, kind: u16, data: &[u8]) {
    let mut data = data.to_vec();
    if data.len() % 2 == 1 {
        data.push(0);
    }
    b.extend_from_slice(&kind.to_le_bytes());
    b.extend_from_slice(&((data.len() / 2) as u16).to_le_bytes());
    b.extend_from_slice(&data);
}

fn put16(b: &mut [u8], at: usize, v: u16) {
    b[at..at + 2].copy_from_slice(&v.to_le_bytes());
}

fn put32(b: &mut [u8], at: usize, v: u32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

/// The SII checksum: CRC-8, polynomial 0x07, initial value 0xFF (ETG2010).
fn crc8(data: &[u8]) -> u8 {
    let mut crc = 0xFFu8;
    for &byte in data {
        crc ^= byte;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0x07
            } else {
                crc << 1
            };
        }
    }
    crc
}
