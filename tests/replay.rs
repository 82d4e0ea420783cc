//! `slosh replay`: the chain run offline on a log's measurements reproduces
//! a realtime recording (with a swap) and a lockstep recording bit for bit;
//! with another law it writes a log that is itself a faithful recording of
//! that law on the same data; a log whose settings were changed is refused,
//! naming the first cycle that differs.

use std::path::Path;
use std::process::{Command, Output};
use std::time::Duration;

use serde_json::Value;
use slosh_integration::*;
use slosh_record::{write_log, Reader};

fn sec43() -> String {
    scenario("sec43").display().to_string()
}

fn record(mode: &str, tag: &str, extra: &[&str]) -> (std::path::PathBuf, Value) {
    let run = run_name(tag);
    let out = scratch(tag);
    let log = out.join(format!("{mode}.slog"));
    let (o, l) = (out.display().to_string(), log.display().to_string());
    let mut args = vec![
        sec43(),
        "--mode".into(),
        mode.into(),
        "--run".into(),
        run,
        "--out".into(),
        o,
        "--record".into(),
        l,
        "--json".into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let r = slosh_run_json(&args, Duration::from_secs(120));
    (log, r)
}

fn replay(log: &Path, extra: &[&str]) -> (Output, Value) {
    let o = Command::new(bin("slosh"))
        .arg("replay")
        .arg(log)
        .args(extra)
        .arg("--json")
        .output()
        .unwrap();
    let v = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!(
            "replay printed no JSON ({e}): {}",
            String::from_utf8_lossy(&o.stderr)
        )
    });
    (o, v)
}

/// Every recorded estimate, command and actuation reproduced bit for bit.
fn assert_bit_for_bit(v: &Value, cycles: u64) {
    assert_eq!(v["bit_for_bit"], true, "{v:#}");
    assert_eq!(v["violations"], serde_json::json!([]), "{v:#}");
    for topic in ["estimates", "commands", "actuations"] {
        let t = &v[topic];
        assert_eq!(t["equal"], t["compared"], "{topic}: {t}");
        assert_eq!(t["not_replayed"], 0, "{topic}: {t}");
        assert_eq!(t["max_abs_diff"], 0.0, "{topic}: {t}");
    }
    assert_eq!(v["actuations"]["compared"].as_u64(), Some(cycles), "{v:#}");
}

#[test]
fn a_realtime_recording_with_a_swap_replays_bit_for_bit() {
    let _serial = serial();
    let (log, r) = record("realtime", "replay-rt", &["--swap", "smc@4"]);
    let cycles = r["recorder"]["kept"]["actuation"].as_u64().unwrap();
    assert!(cycles > 10_000, "{}", r["recorder"]);
    let (o, v) = replay(&log, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_bit_for_bit(&v, cycles);
    // Both controllers' commands: the shadow's warm-up and the swapped-in law.
    let commands = v["commands"]["compared"].as_u64().unwrap();
    assert_eq!(Some(commands), r["recorder"]["kept"]["command"].as_u64());
    assert!(commands > cycles, "{commands} commands in {cycles} cycles");
    assert_eq!(v["mode"], "realtime");
}

#[test]
fn a_lockstep_recording_replays_bit_for_bit_and_another_law_records_itself() {
    let _serial = serial();
    let (log, r) = record("lockstep", "replay-lock", &[]);
    let cycles = r["cycles"].as_u64().unwrap();
    let (o, v) = replay(&log, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_bit_for_bit(&v, cycles);

    // LQR with the QP filter on the same measurements: other commands...
    let other = log.with_file_name("lqr-qp.slog");
    let (o, v) = replay(
        &log,
        &[
            "--controller",
            "lqr",
            "--cbf",
            "qp",
            "--out",
            other.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        (v["controller"].as_str(), v["cbf"].as_str()),
        (Some("lqr"), Some("qp"))
    );
    assert_eq!(v["as_recorded"], false);
    let c = &v["commands"];
    assert!(
        c["equal"].as_u64().unwrap() < c["compared"].as_u64().unwrap() / 2,
        "LQR commanded what TSMC did: {c}"
    );
    assert!(v["commanded"]["diff_rms"].as_f64().unwrap() > 1e-3, "{v:#}");
    // ... and the log it wrote is a recording of LQR + QP on that data:
    // replayed with its own settings it is reproduced bit for bit.
    let (o, w) = replay(&other, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        (w["controller"].as_str(), w["cbf"].as_str()),
        (Some("lqr"), Some("qp"))
    );
    assert_bit_for_bit(&w, cycles);
}

#[test]
fn a_log_whose_settings_changed_is_refused_at_the_first_cycle_that_differs() {
    let out = scratch("replay-tamper");
    let log = out.join("sim.slog");
    let o = Command::new(bin("slosh"))
        .args(["sim", &sec43(), "--controller", "tsmc", "--record"])
        .arg(&log)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (o, v) = replay(&log, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(v["bit_for_bit"], true, "{v:#}");

    // The same records under a header whose fill height (ω1) differs.
    let mut r = Reader::open(&log).unwrap();
    let mut header = r.header().clone();
    assert!(header.scenario_text.contains("fill_height = 0.07 "));
    header.scenario_text = header
        .scenario_text
        .replace("fill_height = 0.07 ", "fill_height = 0.08 ");
    let records: Vec<_> = r.by_ref().collect();
    let tampered = out.join("tampered.slog");
    write_log(&tampered, &header, |w| {
        records.iter().try_for_each(|rec| w.push(rec))
    })
    .unwrap();
    let (o, v) = replay(&tampered, &[]);
    assert_eq!(o.status.code(), Some(3), "{v:#}");
    assert_eq!(v["bit_for_bit"], false);
    let kinds: Vec<&str> = v["violations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["kind"].as_str().unwrap())
        .collect();
    assert!(
        !kinds.is_empty() && kinds.iter().all(|k| *k == "replay_differs"),
        "{kinds:?}"
    );
    // The observer's model is the first thing to differ: from its first steps.
    let first = v["estimates"]["first_difference"].as_u64().unwrap();
    assert!(first < 5, "first difference at cycle {first}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("estimates") && err.contains(&format!("first at cycle {first}")),
        "{err}"
    );

    // Bad input: one line, exit 2.
    let o = Command::new(bin("slosh"))
        .args(["replay", "/nonexistent/x.slog"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("/nonexistent/x.slog") && err.lines().count() == 1,
        "{err}"
    );
}

/// Byte offsets where the log's records end (after magic and header).
fn record_ends(bytes: &[u8]) -> Vec<usize> {
    let frame = |at: usize| 8 + u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
    let mut at = 8 + frame(8);
    let mut ends = Vec::new();
    while at + 8 <= bytes.len() && frame(at) > 8 {
        at += frame(at);
        ends.push(at);
    }
    ends
}

#[test]
fn a_cut_log_replays_up_to_the_cut_and_says_where_it_ends() {
    // Before: the actuations recorded after their commands were lost made
    // the tail "differ" (exit 3), and a log cut between records (the
    // recorder killed between chunks) read as complete.
    let _serial = serial();
    let (log, r) = record("lockstep", "repcut", &[]);
    let cycles = r["cycles"].as_u64().unwrap();
    let full = std::fs::read(&log).unwrap();
    let ends = record_ends(&full);
    let n = ends.len();
    for (what, at, says) in [
        ("inside a record", ends[n / 3] + 5, "truncated"),
        ("between records", ends[2 * n / 3], "without its end marker"),
    ] {
        let cut = log.with_file_name(format!("cut-{}.slog", at));
        std::fs::write(&cut, &full[..at]).unwrap();
        let (o, v) = replay(&cut, &[]);
        assert_eq!(o.status.code(), Some(0), "{what}: {v}");
        assert_eq!(v["violations"], serde_json::json!([]), "{what}");
        assert_eq!(v["bit_for_bit"], true, "{what}: {v}");
        let stopped = v["stopped"].as_str().unwrap();
        assert!(stopped.contains(says), "{what}: {stopped}");
        let k = v["compared_through"].as_u64().expect("compared_through");
        assert!(k > 0 && k + 1 < cycles, "{what}: through {k} of {cycles}");
        assert!(stopped.contains(&format!("through cycle {k}")), "{stopped}");
        // Every cycle up to there compared.
        assert_eq!(v["actuations"]["compared"], k + 1, "{what}: {v}");
    }
    // The whole log: complete, nothing cut.
    let (o, v) = replay(&log, &[]);
    assert_eq!(o.status.code(), Some(0));
    assert!(
        v["stopped"].as_str().unwrap().ends_with("complete"),
        "{}",
        v["stopped"]
    );
    assert!(v["compared_through"].is_null());
}
