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

fn log(path: &Path, n: u64) -> Vec<Record> {
    let header = Header {
        format: FORMAT_VERSION,
        slosh_version: "0.1.0".into(),
        git_rev: "abc".into(),
        layout_tag: "tag".into(),
        run: "m".into(),
        mode: "sim".into(),
        scenario_path: "s.toml".into(),
        scenario_text: "name = \"s\"\n".into(),
        controller: "tsmc".into(),
        cbf: "none".into(),
        created_unix_ms: 1,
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
        assert_eq!(m.log_time, v["recv_ns"].as_u64().unwrap());
        *count.entry(m.channel.topic.clone()).or_default() += 1;
        if m.channel.topic == "/measurement" {
            measurements.push(v);
        }
    }
    assert_eq!(count["/measurement"], 300);
    assert_eq!(count["/actuation"], 300);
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
