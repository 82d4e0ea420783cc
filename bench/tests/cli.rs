//! slosh-bench's commands end to end, briefly (the figures themselves are
//! measured by hand, docs/results.md; nothing here is timed).

use std::process::{Command, Stdio};

use serde_json::Value;

fn bench(args: &[&str]) -> Value {
    bench_pid(args).0
}

/// The JSON and the process id (its iceoryx2 services are named by it).
fn bench_pid(args: &[&str]) -> (Value, u32) {
    let child = Command::new(env!("CARGO_BIN_EXE_slosh-bench"))
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("slosh-bench runs");
    let pid = child.id();
    let out = child.wait_with_output().expect("slosh-bench ends");
    assert!(
        out.status.success(),
        "slosh-bench {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    (
        serde_json::from_slice(&out.stdout).expect("one JSON object"),
        pid,
    )
}

#[test]
fn the_loop_carries_the_same_move_over_every_transport() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (v, pid) = bench_pid(&[
        "loop", "--secs", "1.5", "--block", "0.5", "--fifo", "0", "--json", "--out", out,
    ]);
    // Every stage exited and released its iceoryx2 services (a stage killed
    // while releasing them left its hop's service files behind).
    let prefix = format!("slosh_bench{pid}_");
    let left: Vec<String> = std::fs::read_dir("/tmp/iceoryx2/services")
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&prefix))
        .collect();
    assert!(left.is_empty(), "services left behind: {left:?}");
    let t = &v["transports"];
    let reference = t["in_process"]["x_final"].as_array().unwrap().clone();
    assert_eq!(reference.len(), 8);
    for key in ["in_process", "iceoryx2", "iceoryx2_listener", "uds"] {
        let lane = &t[key];
        // perf counted the lane's own untimed block: the plant sleeps once
        // a cycle at least, whatever the transport.
        let sys = lane["per_cycle"]["syscalls"].as_f64();
        assert!(
            sys.is_some_and(|n| n >= 1.0),
            "{key}: {}",
            lane["per_cycle"]
        );
        // 0.25 s warm-up and one 0.5 s block timed: 500 cycles each.
        assert_eq!(lane["cycles"], 500, "{key}: {lane}");
        assert_eq!(lane["lost"], 0, "{key}");
        for p in ["p50", "p90", "p99", "p999", "p9999", "max"] {
            assert!(lane["latency_us"][p].as_f64().unwrap() > 0.0, "{key} {p}");
        }
        // Same algorithms, same start, same number of cycles: the plant ends
        // in the same state bit for bit only if every hop delivered every
        // frame intact to the right stage.
        assert_eq!(lane["x_final"].as_array().unwrap(), &reference, "{key}");
        assert!(
            std::path::Path::new(out)
                .join(format!("{key}.hgrm"))
                .is_file(),
            "{key}.hgrm"
        );
    }
    // The container has moved off its start (x0 of sec43 starts at 0).
    assert!(reference[2].as_f64().unwrap().abs() > 1e-3, "{reference:?}");
    let r = &v["ratios"]["iceoryx2_over_uds"]["p50"];
    assert_eq!(r["rounds"], 1);
    assert!(r["median"].as_f64().unwrap() > 0.0);
    let sweep = v["payload_sweep"].as_array().expect("payload sweep");
    assert_eq!(sweep.len(), 4);
    for row in sweep {
        let n = if row["bytes"].as_u64().unwrap() > 1 << 20 {
            100
        } else {
            500
        };
        assert_eq!(row["sent"], n, "{row}");
        for t in ["iceoryx2_us", "uds_us"] {
            let (got, lost) = (
                row[t]["count"].as_u64().unwrap(),
                row[t]["lost"].as_u64().unwrap(),
            );
            assert_eq!(got + lost, n, "{t}: {row}");
            assert!(got > n / 2, "{t}: {row}");
        }
        // A stream loses nothing.
        assert_eq!(row["uds_us"]["lost"], 0, "{row}");
    }
    let png = std::fs::read(dir.path().join("loop_percentiles.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn hops_measure_every_row() {
    let v = bench(&["hops", "--count", "50", "--fifo", "0", "--json"]);
    let rows = v["rows"].as_array().unwrap();
    // Six iceoryx2 rows (two waits on the doorbell, polls), two UDS, two timer.
    assert_eq!(rows.len(), 10);
    for what in [
        "doorbell in the stages' wait",
        "doorbell through iceoryx2's Listener wait",
    ] {
        let n = rows
            .iter()
            .filter(|r| r["hop"].as_str().unwrap().contains(what))
            .count();
        assert_eq!(n, 2, "{what}: a same-core and a cross-core row");
    }
    for r in rows {
        // Every message is either timed or counted as lost.
        assert_eq!(
            r["count"].as_u64().unwrap() + r["lost"].as_u64().unwrap_or(0),
            50,
            "{r}"
        );
        assert!(r["count"].as_u64().unwrap() > 25, "{r}");
        assert!(r["latency_us"]["p50"].as_f64().unwrap() > 0.0, "{r}");
    }
}

#[test]
fn a_missing_scenario_is_one_line_and_exit_1() {
    let out = Command::new(env!("CARGO_BIN_EXE_slosh-bench"))
        .args(["loop", "--secs", "1", "--scenario", "/nonexistent.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("nonexistent.toml"), "{err}");
}
