//! `slosh export LOG --mcap FILE`: the log as MCAP, one channel per topic,
//! JSON-encoded messages with a JSON Schema each (Foxglove and PlotJuggler
//! open it). A message carries the same named columns, in the same units,
//! as the topic's CSV ([`crate::CSV_FILES`]): one definition for both.
//! Beside the recorded topics are the live view's ([`crate::view`]), one
//! message each per cycle, so one Foxglove layout opens a recording and a
//! live run. Log times are Unix time, as the live view's: the monotonic
//! stamps stay in the messages (`recv_ns`).

use std::collections::BTreeMap;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde_json::{json, Map, Value};

use crate::csv_export::{cells, columns, Exported};
use crate::frame::{End, Reader, RecordError};
use crate::sample::Sample;
use crate::view::{self, View};

/// Columns holding text, not numbers.
const TEXT: &[&str] = &["reason", "obstacles"];

/// The JSON Schema of a topic's messages.
pub fn schema(topic: &str) -> Value {
    let props: Map<String, Value> = columns(topic)
        .iter()
        .map(|c| {
            let t = if TEXT.contains(c) {
                json!({"type": "string"})
            } else {
                // NaN and infinities have no JSON number: null.
                json!({"type": ["number", "null"]})
            };
            (c.to_string(), t)
        })
        .collect();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": format!("slosh.{topic}"),
        "type": "object",
        "properties": props,
        "required": columns(topic),
    })
}

/// One message: the CSV cells as a JSON object.
fn message(topic: &str, cells: &[String]) -> Value {
    let mut m = Map::new();
    for (c, v) in columns(topic).iter().zip(cells) {
        let value = if TEXT.contains(c) {
            Value::String(v.clone())
        } else if let Ok(u) = v.parse::<u64>() {
            json!(u)
        } else {
            v.parse::<f64>()
                .ok()
                .and_then(serde_json::Number::from_f64)
                .map_or(Value::Null, Value::Number)
        };
        m.insert(c.to_string(), value);
    }
    Value::Object(m)
}

/// Write every record of `reader` to the MCAP file `path` (into a new
/// file beside it, renamed over `path` when complete).
pub fn export_mcap(reader: Reader, path: &Path) -> Result<Exported, RecordError> {
    let partial = slosh_outfile::Partial::create(path)?;
    let fail = |reason: String| RecordError::Format {
        path: path.to_path_buf(),
        reason,
    };
    let io = |e: std::io::Error| RecordError::Io {
        path: path.to_path_buf(),
        source: e,
    };
    let mut reader = reader;
    let header = reader.header().clone();
    let result: Result<Vec<(PathBuf, u64)>, RecordError> = (|| {
        let mut w =
            mcap::Writer::new(BufWriter::new(partial.file())).map_err(|e| fail(e.to_string()))?;
        let mut meta = BTreeMap::new();
        meta.insert("run".to_string(), header.run.clone());
        meta.insert("mode".to_string(), header.mode.clone());
        meta.insert("git_rev".to_string(), header.git_rev.clone());
        meta.insert("slosh_version".to_string(), header.slosh_version.clone());
        meta.insert("controller".to_string(), header.controller.clone());
        meta.insert("cbf".to_string(), header.cbf.clone());
        meta.insert("scenario_path".to_string(), header.scenario_path.clone());
        meta.insert("scenario".to_string(), header.scenario_text.clone());
        w.write_metadata(&mcap::records::Metadata {
            name: "slosh".into(),
            metadata: meta,
        })
        .map_err(|e| fail(e.to_string()))?;
        let scenario =
            slosh_scenario::Scenario::from_toml(&header.scenario_text, &header.scenario_path)
                .map_err(|e| {
                    fail(format!(
                        "header scenario_text: {e} (the view topics need it)"
                    ))
                })?;
        let mut view = View::new(&scenario).map_err(&fail)?;
        let mut views = Vec::new();
        for (topic, name, fields) in view::TOPICS {
            let sid = w
                .add_schema(name, "jsonschema", view::schema(fields).as_bytes())
                .map_err(|e| fail(e.to_string()))?;
            let cid = w
                .add_channel(sid, topic, "json", &BTreeMap::new())
                .map_err(|e| fail(e.to_string()))?;
            views.push((topic, cid, 0u32, 0u64));
        }
        let mut channels: BTreeMap<&'static str, (u16, u32, u64)> = BTreeMap::new();
        for r in reader.by_ref() {
            let log_time = header.unix_ns(r.recv_ns);
            let derived = match &r.sample {
                Sample::Plan(p) => {
                    view.on_plan(p);
                    None
                }
                Sample::Measurement(m) => {
                    view.on_measurement(m);
                    None
                }
                Sample::Actuation(a) => view.on_actuation(a),
                _ => None,
            };
            for (msg, (_, cid, seq, n)) in derived.into_iter().flatten().zip(views.iter_mut()) {
                let data = serde_json::to_vec(&msg).map_err(|e| fail(e.to_string()))?;
                let head = mcap::records::MessageHeader {
                    channel_id: *cid,
                    sequence: *seq,
                    log_time,
                    publish_time: log_time,
                };
                w.write_to_known_channel(&head, &data)
                    .map_err(|e| fail(e.to_string()))?;
                *seq = seq.wrapping_add(1);
                *n += 1;
            }
            let topic = r.sample.topic();
            if !channels.contains_key(topic) {
                let s = serde_json::to_vec(&schema(topic)).map_err(|e| fail(e.to_string()))?;
                let sid = w
                    .add_schema(&format!("slosh.{topic}"), "jsonschema", &s)
                    .map_err(|e| fail(e.to_string()))?;
                let cid = w
                    .add_channel(sid, &format!("/{topic}"), "json", &BTreeMap::new())
                    .map_err(|e| fail(e.to_string()))?;
                channels.insert(topic, (cid, 0, 0));
            }
            let Some((cid, seq, n)) = channels.get_mut(topic) else {
                continue;
            };
            let data = serde_json::to_vec(&message(topic, &cells(r.recv_ns, &r.sample)))
                .map_err(|e| fail(e.to_string()))?;
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: *cid,
                    sequence: *seq,
                    log_time,
                    publish_time: log_time,
                },
                &data,
            )
            .map_err(|e| fail(e.to_string()))?;
            *seq = seq.wrapping_add(1);
            *n += 1;
        }
        w.finish().map_err(|e| fail(e.to_string()))?;
        w.into_inner().flush().map_err(io)?;
        Ok(channels
            .iter()
            .map(|(t, (_, _, n))| (PathBuf::from(format!("/{t}")), *n))
            .chain(views.iter().map(|(t, _, _, n)| (PathBuf::from(t), *n)))
            .collect())
    })();
    // On an error the partial file is dropped, and so removed.
    let files = result?;
    partial.commit()?;
    Ok(Exported {
        files,
        end: reader.end().cloned().unwrap_or(End::Complete),
        records: reader.records(),
    })
}
