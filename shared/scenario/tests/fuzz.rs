//! A seeded fuzzer for the scenario parser and its validation: the shipped
//! scenarios mutated (extreme numbers, lines dropped or repeated, bytes
//! flipped, cuts, arrays emptied or grown, unknown keys) and each mutant
//! parsed. No mutant may panic, and every refusal is one line that names a
//! field. `SLOSH_FUZZ_CASES` sets the number of cases (default 4000, about
//! a second); a failure prints the case's seed.

use std::path::PathBuf;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use slosh_scenario::Scenario;

const EXTREMES: &[&str] = &[
    "0",
    "-0.0",
    "-1",
    "1e300",
    "-1e300",
    "1e-300",
    "nan",
    "inf",
    "-inf",
    "1e9",
    "9223372036854775807",
    "18446744073709551616",
    "0.5",
    "\"x\"",
    "true",
    "[]",
    "{}",
];

fn shipped() -> Vec<(String, String)> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios");
    let mut v: Vec<(String, String)> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| {
            (
                p.display().to_string(),
                std::fs::read_to_string(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    assert!(v.len() >= 7, "shipped scenarios: {}", v.len());
    v
}

/// Byte ranges of the numeric literals in `text`.
fn numbers(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut v = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = (b[i].is_ascii_digit() || b[i] == b'-')
            && (i == 0 || matches!(b[i - 1], b' ' | b'=' | b'[' | b','));
        if starts {
            let j = (i + 1..b.len())
                .find(|&j| !(b[j].is_ascii_alphanumeric() || matches!(b[j], b'.' | b'-' | b'+')))
                .unwrap_or(b.len());
            v.push((i, j));
            i = j;
        } else {
            i += 1;
        }
    }
    v
}

/// One mutation of `text`.
fn mutate(text: &str, rng: &mut ChaCha8Rng) -> String {
    let lines: Vec<&str> = text.lines().collect();
    let nums = numbers(text);
    if lines.is_empty() || nums.is_empty() {
        return format!("{text}\nzz_unknown = 1\n");
    }
    let line = rng.random_range(0..lines.len());
    match rng.random_range(0..9) {
        // A number replaced by an extreme value (the most common case).
        0..=2 => {
            let (a, b) = nums[rng.random_range(0..nums.len())];
            let with = EXTREMES[rng.random_range(0..EXTREMES.len())];
            format!("{}{with}{}", &text[..a], &text[b..])
        }
        3 => {
            let mut l = lines.clone();
            l.remove(line);
            l.join("\n")
        }
        4 => {
            let mut l = lines.clone();
            l.insert(line, lines[line]);
            l.join("\n")
        }
        5 => {
            let mut bytes = text.as_bytes().to_vec();
            let i = rng.random_range(0..bytes.len());
            bytes[i] = rng.random();
            String::from_utf8_lossy(&bytes).into_owned()
        }
        6 => {
            let mut cut = rng.random_range(0..text.len());
            while !text.is_char_boundary(cut) {
                cut -= 1;
            }
            text[..cut].to_string()
        }
        // An array emptied, lengthened by one, or grown to 100 000.
        7 => {
            let Some(a) = text
                .find('[')
                .filter(|&a| text[a..].starts_with("[0") || text[a..].starts_with("[1"))
            else {
                return format!("{text}\nbogus_key = 1\n");
            };
            let b = a + text[a..].find(']').unwrap() + 1;
            let with = match rng.random_range(0..3) {
                0 => "[]".to_string(),
                1 => format!("{}, 1.0]", &text[a..b - 1]),
                _ => format!("[{}]", vec!["1.0"; 100_000].join(", ")),
            };
            format!("{}{with}{}", &text[..a], &text[b..])
        }
        // An unknown key in some table.
        _ => {
            let mut l = lines.clone();
            l.insert(line, "zz_unknown = 1");
            l.join("\n")
        }
    }
}

#[test]
fn no_mutant_of_a_shipped_scenario_panics_and_every_refusal_is_one_line() {
    let cases: u64 = std::env::var("SLOSH_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(4000);
    let scenarios = shipped();
    let (mut accepted, mut refused) = (0u64, 0u64);
    for seed in 0..cases {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (name, base) = &scenarios[rng.random_range(0..scenarios.len())];
        let mut text = base.clone();
        for _ in 0..rng.random_range(1..=3) {
            text = mutate(&text, &mut rng);
        }
        let parsed = std::panic::catch_unwind(|| Scenario::from_toml(&text, "fuzz.toml"));
        match parsed {
            Err(_) => panic!("case {seed} ({name}) panicked on:\n{text}"),
            Ok(Ok(_)) => accepted += 1,
            Ok(Err(e)) => {
                refused += 1;
                let line = e.to_string();
                assert!(
                    !line.contains('\n') && !e.field.is_empty() && !e.reason.is_empty(),
                    "case {seed} ({name}): {line:?}"
                );
                assert!(
                    line.len() < 400,
                    "case {seed} ({name}): {} bytes: {line}",
                    line.len()
                );
            }
        }
    }
    // The mutations reach both sides of validation.
    assert!(
        accepted > cases / 20 && refused > cases / 4,
        "{accepted} accepted, {refused} refused"
    );
}
