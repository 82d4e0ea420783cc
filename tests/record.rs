//! The flight recorder in the running stack: a lockstep recording equals
//! `slosh sim --record` cycle for cycle (and its MCAP export, read by
//! Python's mcap, the log to the bit), a realtime recording keeps every
//! sample every stage published. Judged on the logs' contents.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use serde_json::Value;
use slosh_integration::*;
use slosh_record::{End, Reader, Record, Sample};

/// The independent MCAP reader's interpreter, shared with slosh-record's
/// own MCAP test.
#[path = "../shared/record/tests/suite/common/python.rs"]
mod python;

fn sec43() -> String {
    scenario("sec43").display().to_string()
}

fn read(path: &Path) -> (Vec<Record>, End, slosh_record::Header) {
    let mut r = Reader::open(path).unwrap();
    let h = r.header().clone();
    let v: Vec<Record> = r.by_ref().collect();
    (v, r.end().cloned().unwrap(), h)
}

fn of<'a, T>(recs: &'a [Record], f: impl Fn(&'a Sample) -> Option<&'a T>) -> Vec<&'a T> {
    recs.iter().filter_map(|r| f(&r.sample)).collect()
}

fn assert_nothing_lost(r: &Value) {
    let rec = &r["recorder"];
    for topic in ["measurement", "estimate", "command", "actuation"] {
        assert_eq!(rec["lost"][topic], 0, "{topic}: {rec}");
    }
    assert_eq!(rec["kept"]["measurement"], r["cycles"], "{rec}");
}

#[test]
fn a_lockstep_recording_equals_the_in_process_loop_cycle_for_cycle() {
    let _serial = serial();
    let run = run_name("reclock");
    let out = scratch("reclock");
    let log = out.join("lockstep.slog");
    let unix_ns = || {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64
    };
    let started = unix_ns();
    let r = slosh_run_json(
        &[
            &sec43(),
            "--mode",
            "lockstep",
            "--run",
            &run,
            "--out",
            &out.display().to_string(),
            "--record",
            &log.display().to_string(),
            "--json",
        ],
        Duration::from_secs(120),
    );
    assert_nothing_lost(&r);
    let ended = unix_ns();
    let sim_log = out.join("sim.slog");
    let o = Command::new(bin("slosh"))
        .args(["sim", &sec43(), "--controller", "tsmc", "--record"])
        .arg(&sim_log)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let (a, end_a, head_a) = read(&log);
    let (b, end_b, head_b) = read(&sim_log);
    assert_eq!((end_a, end_b), (End::Complete, End::Complete));
    assert_eq!(
        (head_a.mode.as_str(), head_b.mode.as_str()),
        ("lockstep", "sim")
    );
    assert_eq!(
        head_a.scenario_text,
        std::fs::read_to_string(sec43()).unwrap()
    );
    assert_eq!(head_a.git_rev, head_b.git_rev);
    let ma = of(&a, |s| match s {
        Sample::Measurement(m) => Some(m),
        _ => None,
    });
    let mb = of(&b, |s| match s {
        Sample::Measurement(m) => Some(m),
        _ => None,
    });
    let aa = of(&a, |s| match s {
        Sample::Actuation(x) => Some(x),
        _ => None,
    });
    let ab = of(&b, |s| match s {
        Sample::Actuation(x) => Some(x),
        _ => None,
    });
    let ea = of(&a, |s| match s {
        Sample::Estimate(x) => Some(x),
        _ => None,
    });
    let eb = of(&b, |s| match s {
        Sample::Estimate(x) => Some(x),
        _ => None,
    });
    assert_eq!(ma.len() as u64, r["cycles"].as_u64().unwrap());
    assert_eq!(
        (ma.len(), aa.len(), ea.len()),
        (mb.len(), ab.len(), eb.len())
    );
    for k in 0..ma.len() {
        assert_eq!(ma[k].seq, k as u64);
        // The process chain measured, estimated and applied exactly what
        // the in-process loop did.
        assert_eq!(ma[k].q, mb[k].q, "q at cycle {k}");
        assert_eq!(ma[k].u_applied, mb[k].u_applied, "u_applied at cycle {k}");
        assert_eq!(ea[k].q1, eb[k].q1, "estimate at cycle {k}");
        assert_eq!(aa[k].u, ab[k].u, "actuation at cycle {k}");
    }
    // The plan is in both logs and is the same trajectory.
    let pa = of(&a, |s| match s {
        Sample::Plan(p) => Some(p),
        _ => None,
    });
    let pb = of(&b, |s| match s {
        Sample::Plan(p) => Some(p),
        _ => None,
    });
    assert_eq!((pa.len(), pb.len()), (1, 1));
    let ta = pa[0].trajectory().expect("this build's layout");
    ta.validate().unwrap();
    assert_eq!(*ta, *pb[0].trajectory().unwrap());

    // The CSV export of the lockstep log has a row per cycle.
    let csv = out.join("csv");
    let o = Command::new(bin("slosh"))
        .args(["export"])
        .arg(&log)
        .arg("--csv")
        .arg(&csv)
        .arg("--json")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["exports"][0]["complete"], true);
    let text = std::fs::read_to_string(csv.join("actuation.csv")).unwrap();
    assert_eq!(text.lines().count(), aa.len() + 1);

    // Its MCAP export, read by an independent reader (Python's mcap):
    // every record of every topic is one message, in order, at its
    // receive time in Unix time, with the log's values to the bit; the
    // live view's topics have a message per cycle.
    let mcap = out.join("run.mcap");
    let o = Command::new(bin("slosh"))
        .arg("export")
        .arg(&log)
        .arg("--mcap")
        .arg(&mcap)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = Command::new(python::python_with_mcap())
        .arg(repo_root().join("shared/record/tests/read_mcap.py"))
        .arg(&mcap)
        .arg("--dump")
        .output()
        .expect("python3");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut by_topic: std::collections::BTreeMap<String, Vec<Value>> = Default::default();
    for line in String::from_utf8(o.stdout).unwrap().lines() {
        let v: Value = serde_json::from_str(line).unwrap();
        by_topic
            .entry(v["topic"].as_str().unwrap().to_string())
            .or_default()
            .push(v);
    }
    let mut next: std::collections::BTreeMap<String, usize> = Default::default();
    for rec in &a {
        let topic = format!("/{}", rec.sample.topic());
        let i = next.entry(topic.clone()).or_default();
        let m = by_topic
            .get(&topic)
            .and_then(|v| v.get(*i))
            .unwrap_or_else(|| panic!("{topic}: message {i} missing"));
        *i += 1;
        let log_time = m["log_time"].as_u64().unwrap();
        assert_eq!(log_time, head_a.unix_ns(rec.recv_ns), "{topic} {i}");
        // The wall clock of the recording, within a second.
        assert!(
            log_time + 1_000_000_000 > started && log_time < ended + 1_000_000_000,
            "{topic} {i}: log time {log_time} ns outside the run {started}..{ended}"
        );
        assert_eq!(
            m["msg"]["recv_ns"].as_u64(),
            Some(rec.recv_ns),
            "{topic} {i}"
        );
        let bits = |k: &str| m["msg"][k].as_f64().map(f64::to_bits);
        match &rec.sample {
            Sample::Measurement(x) => {
                assert_eq!(m["msg"]["seq"].as_u64(), Some(x.seq));
                for (k, v) in ["x1_m", "y1_m", "x0_m", "y0_m"].iter().zip(x.q) {
                    assert_eq!(bits(k), Some(v.to_bits()), "{topic} {i} {k}");
                }
            }
            Sample::Estimate(x) => {
                assert_eq!(m["msg"]["seq"].as_u64(), Some(x.seq));
                for (k, v) in ["dx1_mps", "dy1_mps", "dx0_mps", "dy0_mps"]
                    .iter()
                    .zip(x.q2)
                {
                    assert_eq!(bits(k), Some(v.to_bits()), "{topic} {i} {k}");
                }
            }
            Sample::Command(x) => {
                assert_eq!(m["msg"]["seq"].as_u64(), Some(x.seq));
                assert_eq!(
                    m["msg"]["controller_id"].as_u64(),
                    Some(x.controller_id as u64)
                );
                assert_eq!(bits("u_x_mps2"), Some(x.u[0].to_bits()), "{topic} {i}");
            }
            Sample::Actuation(x) => {
                assert_eq!(m["msg"]["seq"].as_u64(), Some(x.seq));
                assert_eq!(bits("u_x_mps2"), Some(x.u[0].to_bits()), "{topic} {i}");
                assert_eq!(bits("u_y_mps2"), Some(x.u[1].to_bits()), "{topic} {i}");
                assert_eq!(bits("h_m2"), Some(x.h.to_bits()), "{topic} {i}");
            }
            _ => {}
        }
    }
    // The view: cycle k's measurement and actuation, at the actuation's
    // log time, against the plan.
    let acts: Vec<&Record> = a
        .iter()
        .filter(|r| matches!(r.sample, Sample::Actuation(_)))
        .collect();
    let view = |t: &str| by_topic.get(t).map(Vec::as_slice).unwrap_or_default();
    for t in ["/container", "/sloshing", "/input", "/safety", "/latency"] {
        assert_eq!(view(t).len(), ma.len(), "{t}: one message per cycle");
        next.insert(t.to_string(), ma.len());
    }
    for (k, m) in view("/container").iter().enumerate() {
        let x0 = m["msg"]["x0"].as_f64().map(f64::to_bits);
        assert_eq!(x0, Some(ma[k].q[2].to_bits()), "/container {k}");
        assert!(m["msg"]["x_ref"].is_f64(), "/container {k}: a reference");
        let at = head_a.unix_ns(acts[k].recv_ns);
        assert_eq!(m["log_time"].as_u64(), Some(at), "/container {k}");
    }
    for (k, m) in view("/input").iter().enumerate() {
        let ux = m["msg"]["ux"].as_f64().map(f64::to_bits);
        assert_eq!(ux, Some(aa[k].u[0].to_bits()), "/input {k}");
    }
    for (topic, msgs) in &by_topic {
        assert_eq!(
            next.get(topic),
            Some(&msgs.len()),
            "{topic}: messages beyond the log"
        );
    }
    for t in [
        "/measurement",
        "/estimate",
        "/command",
        "/actuation",
        "/plan",
    ] {
        assert!(by_topic.contains_key(t), "no {t} in {:?}", by_topic.keys());
    }
}

#[test]
fn a_realtime_recording_keeps_every_sample_the_stages_published() {
    let _serial = serial();
    let run = run_name("recrt");
    let out = scratch("recrt");
    let log = out.join("rt.slog");
    let r = slosh_run_json(
        &[
            &sec43(),
            "--run",
            &run,
            "--out",
            &out.display().to_string(),
            "--record",
            &log.display().to_string(),
            "--json",
        ],
        Duration::from_secs(120),
    );
    assert_nothing_lost(&r);
    let (recs, end, head) = read(&log);
    assert_eq!(end, End::Complete);
    assert_eq!(head.mode, "realtime");
    let acts = of(&recs, |s| match s {
        Sample::Actuation(x) => Some(x),
        _ => None,
    });
    assert_eq!(
        acts.len() as u64,
        r["recorder"]["kept"]["actuation"].as_u64().unwrap()
    );
    // The move is in the log: the last actuation is the run's last cycles,
    // and the stamps along the chain are ordered.
    let last = acts.last().unwrap();
    assert!(
        last.seq + 5 >= r["cycles"].as_u64().unwrap(),
        "{}",
        last.seq
    );
    // (A cycle the gate decided without a command, on its timer, carries
    // only the plant's and its own stamps.)
    let full: Vec<_> = acts.iter().filter(|a| a.chain.c_pub != 0).collect();
    assert!(
        full.len() * 100 >= acts.len() * 99,
        "{} of {}",
        full.len(),
        acts.len()
    );
    for a in full {
        let c = &a.chain;
        assert!(
            c.m_pub <= c.e_recv
                && c.e_pub <= c.c_recv
                && c.c_pub <= c.a_recv
                && c.a_recv <= c.a_pub,
            "{c:?}"
        );
    }
    // Status and control samples of the run are there too.
    assert!(recs.iter().any(|r| matches!(r.sample, Sample::Control(_))));
    assert!(recs.iter().any(|r| matches!(r.sample, Sample::Status(_))));
}

/// A 1 MiB tmpfs the test mounts, unmounted when dropped (also when the
/// test fails).
struct SmallFs(std::path::PathBuf);

impl SmallFs {
    fn mount(tag: &str) -> Self {
        let dir = scratch(tag).join("fs");
        std::fs::create_dir_all(&dir).unwrap();
        let o = Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=1m", "tmpfs"])
            .arg(&dir)
            .output()
            .expect("mount(8)");
        assert!(
            o.status.success(),
            "mounting a 1 MiB tmpfs needs root (CI runs as root): {}",
            String::from_utf8_lossy(&o.stderr)
        );
        Self(dir)
    }
}

impl Drop for SmallFs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_recording_into_a_full_filesystem_fails_the_run_and_not_the_loop() {
    // Before: exit 0 and no violation, with only an alarm saying the log
    // had stopped.
    let _serial = serial();
    let fs = SmallFs::mount("recfull");
    let run = run_name("recfull");
    let out = scratch("recfull").join("out");
    let log = fs.0.join("full.slog");
    let o = wait_output(
        spawn_slosh_run(&[
            &sec43(),
            "--run",
            &run,
            "--out",
            &out.display().to_string(),
            "--record",
            &log.display().to_string(),
            "--no-probe",
            "--json",
        ]),
        Duration::from_secs(120),
        "slosh run",
    );
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let r = finished(&o, &["recording_incomplete"]).expect("json");
    let v = &r["violations"].as_array().unwrap();
    let rec = v.iter().find(|x| x["kind"] == "recording_incomplete");
    let text = rec.expect("recording_incomplete")["text"].as_str().unwrap();
    // The cycle it stopped at is named, and it is inside the run.
    let k: u64 = text
        .strip_prefix("the flight recorder stopped at cycle ")
        .and_then(|t| t.split(':').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{text}"));
    let cycles = r["cycles"].as_u64().unwrap();
    assert!(k > 0 && k < cycles, "stopped at {k} of {cycles}");
    // The loop did not notice: the whole move, on target, on time.
    let s = slosh_scenario::Scenario::load(scenario("sec43")).unwrap();
    assert!(
        r["final_error"].as_f64().unwrap() <= s.loop_.goal_tolerance_m,
        "{}",
        r["final_error"]
    );
    assert!(r["max_eta"].as_f64().unwrap() <= s.limits.eta_max);
    assert!(
        r["misses_stack"].as_u64().unwrap() <= 5,
        "{}",
        r["misses_stack"]
    );
    // The log holds what fitted, cut at its last whole chunk.
    let (recs, end, _) = read(&log);
    assert!(!recs.is_empty() && end != End::Complete, "{end:?}");
}
