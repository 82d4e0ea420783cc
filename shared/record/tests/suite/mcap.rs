//! `export_mcap`: one message per recorded sample on one channel per topic,
//! JSON messages that match their JSON schemas, read back by the mcap
//! crate's reader and by Python's `mcap` package (found or installed by
//! common/python.rs).

use crate::common;

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::Value;
use slosh_record::*;
use slosh_wire::{Actuation, Chain, Measurement};

/// A scenario the view can judge against (its limits, its container).
const SEC43: &str = include_str!("../../../../deploy/scenarios/sec43.toml");
/// 2023-11-14T22:13:20Z.
const START_UNIX_MS: u64 = 1_700_000_000_000;

fn log(path: &Path, n: u64) -> Vec<Record> {
    let header = Header {
        format: FORMAT_VERSION,
        slosh_version: "0.1.0".into(),
        git_rev: "abc".into(),
        layout_tag: "tag".into(),
        run: "m".into(),
        mode: "sim".into(),
        scenario_path: "s.toml".into(),
        scenario_text: SEC43.into(),
        controller: "tsmc".into(),
        cbf: "none".into(),
        created_unix_ms: START_UNIX_MS,
        created_monotonic_ns: 0,
    };
    let mut recs = Vec::new();
    for k in 0..n {
        let x = (k as f64).cos() / 7.0;
        recs.push(Record {
            recv_ns: k * 1_000_000,
            sample: Sample::Measurement(Measurement {
                seq: k,
                t: k as f64 * 1e-3,
                q: [x, -x, 2.0 * x, 0.5],
                u_applied: [0.1, f64::NAN],
                deadline_ns: 0,
                chain: Chain::default(),
            }),
        });
        recs.push(Record {
            recv_ns: k * 1_000_000 + 1,
            sample: Sample::Actuation(Actuation {
                seq: k,
                t: k as f64 * 1e-3,
                u: [x, x],
                h: 1e-4,
                ..Default::default()
            }),
        });
    }
    let mut w = Writer::create(path, &header).unwrap();
    for r in &recs {
        w.push(r).unwrap();
    }
    w.finish().unwrap();
    recs
}

#[test]
fn every_sample_is_one_message_that_matches_its_schema() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("a.slog");
    let recs = log(&src, 300);
    let out = dir.path().join("a.mcap");
    let done = export_mcap(Reader::open(&src).unwrap(), &out).unwrap();
    assert_eq!(done.end, End::Complete);
    assert_eq!(done.records, 600);

    let bytes = std::fs::read(&out).unwrap();
    let mut count: BTreeMap<String, usize> = BTreeMap::new();
    let mut measurements = Vec::new();
    let mut containers = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().expect("a schema per channel");
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(m.channel.message_encoding, "json");
        let s: Value = serde_json::from_slice(&schema.data).unwrap();
        assert_eq!(s["type"], "object");
        let props: Vec<&String> = s["properties"].as_object().unwrap().keys().collect();
        let v: Value = serde_json::from_slice(&m.data).unwrap();
        let keys: Vec<&String> = v.as_object().unwrap().keys().collect();
        assert_eq!(keys, props, "{}", m.channel.topic);
        // A log without a clock: its start plus the plan time, Unix time.
        let k = *count.get(&m.channel.topic).unwrap_or(&0) as u64;
        let recv_ns = match m.channel.topic.as_str() {
            "/measurement" => k * 1_000_000,
            _ => k * 1_000_000 + 1,
        };
        assert_eq!(m.log_time, START_UNIX_MS * 1_000_000 + recv_ns);
        if let Some(r) = v.get("recv_ns") {
            assert_eq!(r.as_u64(), Some(recv_ns));
        }
        *count.entry(m.channel.topic.clone()).or_default() += 1;
        match m.channel.topic.as_str() {
            "/measurement" => measurements.push(v),
            "/container" => containers.push(v),
            _ => {}
        }
    }
    assert_eq!(count["/measurement"], 300);
    assert_eq!(count["/actuation"], 300);
    // The live view's topics: one message per cycle.
    for t in ["/container", "/sloshing", "/input", "/safety", "/latency"] {
        assert_eq!(count[t], 300, "{t}");
    }
    for (k, v) in containers.iter().enumerate() {
        let Sample::Measurement(m) = &recs[2 * k].sample else {
            unreachable!()
        };
        assert_eq!(v["x0"].as_f64().unwrap().to_bits(), m.q[2].to_bits());
        // No plan in this log: no reference to be off.
        assert!(v["x_ref"].is_null() && v["error_x"].is_null(), "{v}");
    }
    // Values survive: q exactly, NaN as null.
    for (k, v) in measurements.iter().enumerate() {
        let Sample::Measurement(m) = &recs[2 * k].sample else {
            unreachable!()
        };
        assert_eq!(v["x1_m"].as_f64().unwrap().to_bits(), m.q[0].to_bits());
        assert_eq!(v["seq"].as_u64().unwrap(), m.seq);
        assert!(v["u_applied_y_mps2"].is_null());
    }

    // The independent reader: Python's mcap package.
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/read_mcap.py");
    let o = std::process::Command::new(common::python::python_with_mcap())
        .arg(script)
        .arg(&out)
        .output()
        .expect("python3");
    assert!(
        o.status.success(),
        "python mcap reader: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let py: BTreeMap<String, usize> = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(py, count);
}

#[test]
fn a_clocked_log_maps_its_monotonic_stamps_to_unix_time() {
    let h = Header {
        format: FORMAT_VERSION,
        slosh_version: "0.1.0".into(),
        git_rev: "abc".into(),
        layout_tag: "tag".into(),
        run: "m".into(),
        mode: "realtime".into(),
        scenario_path: "s.toml".into(),
        scenario_text: SEC43.into(),
        controller: "tsmc".into(),
        cbf: "none".into(),
        created_unix_ms: START_UNIX_MS,
        created_monotonic_ns: 5_000_000_000,
    };
    let start = START_UNIX_MS * 1_000_000;
    assert_eq!(h.unix_ns(5_000_000_000), start);
    assert_eq!(h.unix_ns(6_500_000_000), start + 1_500_000_000);
    // A sample taken before the header (the recorder joined first).
    assert_eq!(h.unix_ns(4_999_000_000), start - 1_000_000);
}

#[test]
fn a_log_whose_scenario_does_not_parse_is_not_exported() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("a.slog");
    log(&src, 3);
    // Rewrite the log with a broken scenario text.
    let mut r = Reader::open(&src).unwrap();
    let mut h = r.header().clone();
    let recs: Vec<Record> = r.by_ref().collect();
    h.scenario_text = "name = 3\n".into();
    let mut w = Writer::create(&src, &h).unwrap();
    for rec in &recs {
        w.push(rec).unwrap();
    }
    w.finish().unwrap();
    let out = dir.path().join("a.mcap");
    let e = export_mcap(Reader::open(&src).unwrap(), &out).unwrap_err();
    assert!(e.to_string().contains("scenario_text"), "{e}");
    assert!(!out.exists(), "nothing half-written");
}

/// The shipped Foxglove layout plots only what the view publishes, live
/// and in the MCAP export, and every topic of it.
#[test]
fn the_shipped_foxglove_layout_plots_the_view_topics() {
    let text = include_str!("../../../../deploy/foxglove/slosh-layout.json");
    let layout: Value = serde_json::from_str(text).unwrap();
    let panels = layout["configById"].as_object().unwrap();
    let mut topics = std::collections::BTreeSet::new();
    for (id, panel) in panels {
        for p in panel["paths"].as_array().unwrap() {
            let path = p["value"].as_str().unwrap();
            let (topic, field) = path.split_once('.').unwrap();
            let (_, _, fields) = view::TOPICS
                .iter()
                .find(|(t, _, _)| *t == topic)
                .unwrap_or_else(|| panic!("{id}: {topic} is not a view topic"));
            assert!(fields.contains(&field), "{id}: {topic} has no {field}");
            topics.insert(topic);
        }
    }
    assert_eq!(topics.len(), view::TOPICS.len(), "every view topic plotted");
    // Every panel of the mosaic is configured, and only those.
    fn leaves<'a>(v: &'a Value, out: &mut Vec<&'a str>) {
        match v {
            Value::String(s) => out.push(s),
            _ => {
                leaves(&v["first"], out);
                leaves(&v["second"], out);
            }
        }
    }
    let mut ids = Vec::new();
    leaves(&layout["layout"], &mut ids);
    ids.sort_unstable();
    let mut configured: Vec<&str> = panels.keys().map(String::as_str).collect();
    configured.sort_unstable();
    assert_eq!(ids, configured);
}
