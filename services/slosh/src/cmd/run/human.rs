//! The human summary of `slosh run`: the tables printed from the run's
//! JSON object (the same object `--json` prints).

use serde_json::Value;
use slosh_node::stats::{table_header, table_row, Summary};

use super::report::summary_of;

/// The run's latency histograms (`runs/<run>/<key>.hgrm`): the summary's
/// label, the file's stem, and what it measures (a plot's title).
pub const HISTOGRAMS: [(&str, &str, &str); 12] = [
    (
        "end-to-end",
        "e2e",
        "End-to-end: measurement sent to actuation received",
    ),
    ("hop plant->eso", "hop_plant_to_eso", "Hop plant → observer"),
    (
        "hop eso->controller",
        "hop_eso_to_controller",
        "Hop observer → controller",
    ),
    (
        "hop controller->safety",
        "hop_controller_to_safety",
        "Hop controller → safety filter",
    ),
    (
        "hop safety->plant",
        "hop_safety_to_plant",
        "Hop safety filter → plant",
    ),
    ("compute plant", "compute_plant", "The plant's compute time"),
    ("compute eso", "compute_eso", "The observer's compute time"),
    (
        "compute controller",
        "compute_controller",
        "The controller's compute time",
    ),
    (
        "compute safety",
        "compute_safety",
        "The safety filter's compute time",
    ),
    (
        "plant wake lateness",
        "plant_wake_late",
        "The plant's timer lateness",
    ),
    (
        "bridge exchange",
        "bridge_exchange",
        "The servo bridge's exchange time",
    ),
    (
        "canary lateness",
        "canary",
        "The canary's lateness (the machine's own)",
    ),
];

pub(super) fn print_human(
    r: &Value,
    hist: &Value,
    canary: Option<&Summary>,
    probe: Option<&Summary>,
) {
    let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    println!(
        "run {}  mode {}  controller {}  cbf {}",
        r["run"].as_str().unwrap_or(""),
        r["mode"].as_str().unwrap_or(""),
        r["controller"].as_str().unwrap_or(""),
        r["cbf"].as_str().unwrap_or("none")
    );
    let procs: Vec<String> = r["processes"]
        .as_array()
        .map(|v| {
            v.iter()
                .map(|p| format!("{}={}", p["name"].as_str().unwrap_or(""), p["pid"]))
                .collect()
        })
        .unwrap_or_default();
    println!("processes {}", procs.join(" "));
    if let Some(set) = r["set"].as_array().filter(|v| !v.is_empty()) {
        let set: Vec<&str> = set.iter().filter_map(Value::as_str).collect();
        println!(
            "scenario {} with --set {}",
            r["scenario"].as_str().unwrap_or(""),
            set.join(" --set ")
        );
    }
    println!(
        "cycles {}  deadline misses {} (stack {}, machine {})  vetoes {}",
        r["cycles"], r["deadline_misses"], r["misses_stack"], r["misses_machine"], r["vetoes"]
    );
    println!(
        "max eta {:.2} mm (limit {:.2} mm)  final error {:.2} mm",
        f(&r["max_eta"]) * 1e3,
        f(&r["eta_max"]) * 1e3,
        f(&r["final_error"]) * 1e3
    );
    for (n, p) in r["phase_errors"]
        .as_array()
        .into_iter()
        .flatten()
        .enumerate()
    {
        println!(
            "phase {}: goal ({}, {}) arrival {:.3} s, judged {:.3} s: error {:.4} mm, max eta {:.2} mm, residual eta {:.2} mm",
            n + 1,
            f(&p["goal"][0]),
            f(&p["goal"][1]),
            f(&p["t_end"]),
            f(&p["t_eval"]),
            f(&p["error"]) * 1e3,
            f(&p["max_eta"]) * 1e3,
            f(&p["residual_eta"]) * 1e3
        );
    }
    for p in r["replans"].as_array().into_iter().flatten() {
        let goal = format!("({}, {})", f(&p["goal"][0]), f(&p["goal"][1]));
        if p["cancel"] == true && p["accepted"] == true {
            println!(
                "cancel: the replan switching at {:.3} s dropped, the plan to {goal} goes on",
                f(&p["t_s"])
            );
        } else if p["cancel"] == true {
            println!("cancel refused: {}", p["reason"].as_str().unwrap_or(""));
        } else if p["accepted"] == true {
            println!(
                "replan to {goal}: switch at {:.3} s (cycle {}), arrival {:.3} s, planned in {:.0} ms",
                f(&p["t_s"]),
                p["switch_cycle"],
                f(&p["t_end"]),
                f(&p["solve_ms"])
            );
        } else {
            println!(
                "replan to {goal} refused: {}",
                p["reason"].as_str().unwrap_or("")
            );
        }
    }
    if let Some(rec) = r["recorder"].as_object() {
        let lost = rec["lost"].as_object();
        let per_topic: Vec<String> = lost
            .into_iter()
            .flatten()
            .map(|(topic, n)| format!("{topic} {n}"))
            .collect();
        let total: u64 = lost
            .into_iter()
            .flatten()
            .filter_map(|(_, n)| n.as_u64())
            .sum();
        println!(
            "recorded {}: {} records, {:.1} MB; lost {total} ({})",
            rec["file"].as_str().unwrap_or(""),
            rec["records"],
            f(&rec["bytes"]) / 1e6,
            per_topic.join(", ")
        );
    }
    println!();
    println!("{}", table_header());
    // The canary's row comes from its own summary, below.
    for (label, key, _) in HISTOGRAMS.iter().filter(|h| h.1 != "canary") {
        let Some(h) = hist.get(key) else { continue };
        let s = summary_of(h);
        if s.count > 0 {
            println!("{}", table_row(label, &s));
        }
    }
    if let Some(c) = canary {
        println!("{}", table_row("canary lateness", c));
    }
    if let Some(p) = probe {
        println!("{}", table_row("wake-up probe", p));
    }
    if let Some(est) = r["probe_estimate_us"].as_f64() {
        let p99 = f(&r["latency_us"]["p99"]);
        println!(
            "\nprobe estimate (4 probe wake-ups + compute, p50s; not a bound) {:.1} µs; end-to-end p99 {:.1} µs = {:.2} x estimate",
            est,
            p99,
            p99 / est
        );
    }
    if let Some(sw) = r["swaps"].as_array().filter(|v| !v.is_empty()) {
        println!("\nswaps (cycle, from -> to, |du| m/s², outcome):");
        for w in sw {
            println!(
                "  {:>6}  {} -> {}  {:.4}  {}",
                w["cycle"],
                w["from"].as_str().unwrap_or("?"),
                w["to"].as_str().unwrap_or("?"),
                f(&w["du"]),
                w["outcome"].as_str().unwrap_or("")
            );
        }
    }
    let vetoes: Vec<String> = slosh_control::gate::Veto::ALL
        .iter()
        .filter_map(|v| {
            let n = r["vetoes_by_reason"][v.key()].as_u64().filter(|&n| n > 0)?;
            Some(format!("  {} {n}: {}", v.key(), v.meaning()))
        })
        .collect();
    if vetoes.is_empty() {
        println!("vetoes none");
    } else {
        println!("vetoes by reason:\n{}", vetoes.join("\n"));
    }
    println!(
        "fallback cycles {}  max |u| applied {:.3} m/s²",
        r["fallback_cycles"],
        f(&r["max_abs_u_applied"])
    );
    if let Some(al) = r["alarms"].as_array().filter(|v| !v.is_empty()) {
        println!("alarms:");
        for x in al {
            println!(
                "  {:>6}  {}  {}",
                x["cycle"],
                x["source"].as_str().unwrap_or(""),
                x["text"].as_str().unwrap_or("")
            );
        }
    }
    if let Some(h) = r["health"].as_array() {
        let line: Vec<String> = h
            .iter()
            .map(|p| {
                let name = match p["id"].as_u64() {
                    Some(id) if id > 0 => format!("{}-{id}", p["name"].as_str().unwrap_or("")),
                    _ => p["name"].as_str().unwrap_or("").to_string(),
                };
                let state = if p["faulted"] == true {
                    "FAULTED"
                } else {
                    "ok"
                };
                format!(
                    "{name} {state} ({} heartbeats, exit {})",
                    p["heartbeats"], p["exit_code"]
                )
            })
            .collect();
        println!("health: {}", line.join(", "));
    }
    if let Some(m) = r["memory"].as_object() {
        let line: Vec<String> = m
            .iter()
            .map(|(p, l)| match l["memory_lock_error"].as_str() {
                Some(why) if l["memory_locked"] != true => format!("{p} not locked ({why})"),
                _ => format!("{p} locked"),
            })
            .collect();
        println!("memory: {}", line.join(", "));
    }
    println!("statistics in {}", r["out"].as_str().unwrap_or(""));
}
