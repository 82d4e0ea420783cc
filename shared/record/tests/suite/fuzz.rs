//! A seeded fuzzer for the log reader: a real log mutated (bytes flipped,
//! cut, inserted or removed, and frames rewritten with a correct checksum
//! so the decoder itself sees the damage) and each mutant read to its end.
//! No mutant may panic, reading always ends, it stops inside the file, and
//! a refusal is one line. `SLOSH_FUZZ_CASES` sets the number of cases
//! (default 1500, a few seconds); a failure prints the case's seed.

use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use slosh_record::{End, Reader};

use crate::log::{records, write};

/// Byte offsets of every frame (the header's first) after the magic.
fn frames(bytes: &[u8]) -> Vec<usize> {
    let mut at = 8;
    let mut v = Vec::new();
    while at + 8 <= bytes.len() {
        v.push(at);
        let len = u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
        at += 8 + len;
    }
    v
}

/// Rewrite frame `at`'s checksum over its (mutated) payload.
fn reseal(bytes: &mut [u8], at: usize) {
    let len = u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
    let end = (at + 8 + len).min(bytes.len());
    let crc = crc32fast::hash(&bytes[at + 8..end]);
    bytes[at + 4..at + 8].copy_from_slice(&crc.to_le_bytes());
}

fn mutate(log: &[u8], frames: &[usize], rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut b = log.to_vec();
    let frame = frames[rng.random_range(0..frames.len())];
    // What the frame holds of this (maybe already damaged) file.
    let len = (u32::from_le_bytes(b[frame..frame + 4].try_into().unwrap()) as usize)
        .min(b.len() - frame - 8);
    match rng.random_range(0..7) {
        0 => {
            let i = rng.random_range(0..b.len());
            b[i] = rng.random();
        }
        1 => b.truncate(rng.random_range(0..b.len())),
        2 => {
            let i = rng.random_range(0..b.len());
            let n = rng.random_range(1..64);
            b.splice(i..i, (0..n).map(|_| rng.random::<u8>()));
        }
        3 => {
            let i = rng.random_range(0..b.len());
            let n = rng.random_range(1..64).min(b.len() - i);
            b.drain(i..i + n);
        }
        // The payload damaged, the checksum made to match: the decoder
        // reads garbage (lengths, enum tags, strings).
        4 if len > 0 => {
            for _ in 0..rng.random_range(1..8) {
                let i = frame + 8 + rng.random_range(0..len);
                b[i] = rng.random();
            }
            reseal(&mut b, frame);
        }
        // A length prefix inside the payload set huge (a Vec or String
        // claiming more than the frame holds), resealed.
        5 if len > 4 => {
            let i = frame + 8 + rng.random_range(0..len - 4);
            b[i] = 0xfc;
            b[i + 1..i + 5].copy_from_slice(&u32::MAX.to_le_bytes());
            reseal(&mut b, frame);
        }
        // The frame's own length changed, resealed over what it now covers.
        _ => {
            let new = match rng.random_range(0..3) {
                0 => 0,
                1 => len.saturating_sub(rng.random_range(1..8)),
                _ => rng.random::<u32>() as usize,
            } as u32;
            b[frame..frame + 4].copy_from_slice(&new.to_le_bytes());
            reseal(&mut b, frame);
        }
    }
    b
}

fn read_to_end(path: &Path, size: u64, seed: u64) {
    let mut r = match Reader::open(path) {
        Ok(r) => r,
        Err(e) => {
            let line = e.to_string();
            assert!(!line.contains('\n'), "case {seed}: {line:?}");
            return;
        }
    };
    let mut n = 0u64;
    for _ in r.by_ref() {
        n += 1;
        assert!(n < 100_000, "case {seed}: reading does not end");
    }
    let end = r.end().cloned().expect("an end once the records ran out");
    let at = match &end {
        End::Complete => size,
        End::Cut { offset } | End::Truncated { offset } => *offset,
        End::Corrupt { offset, reason } => {
            assert!(!reason.contains('\n'), "case {seed}: {reason:?}");
            *offset
        }
    };
    assert!(at <= size, "case {seed}: stopped at byte {at} of {size}");
    assert!(!end.describe(n).contains('\n'));
}

#[test]
fn no_mutant_of_a_log_panics_and_reading_always_ends_inside_the_file() {
    let cases: u64 = std::env::var("SLOSH_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1500);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.slog");
    write(&p, &records(60));
    let log = std::fs::read(&p).unwrap();
    for seed in 0..cases {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut m = log.clone();
        for _ in 0..rng.random_range(1..=2) {
            let at = frames(&m);
            if at.is_empty() {
                break;
            }
            m = mutate(&m, &at, &mut rng);
        }
        let q = dir.path().join("m.slog");
        std::fs::write(&q, &m).unwrap();
        let size = m.len() as u64;
        if std::panic::catch_unwind(|| read_to_end(&q, size, seed)).is_err() {
            panic!("case {seed}: the reader panicked");
        }
    }
}
