//! The flight recorder in the running stack: a lockstep recording equals
//! `slosh sim --record` cycle for cycle, a realtime recording keeps every
//! sample every stage published. Judged on the logs' contents.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use serde_json::Value;
use slosh_integration::*;
use slosh_record::{End, Reader, Record, Sample};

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
