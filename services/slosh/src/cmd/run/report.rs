//! The result of `slosh run`: every process' statistics read back, the
//! JSON object and the human tables.

use std::path::Path;

use serde_json::{json, Value};
use slosh_wire::stats::{table_header, table_row, Latency, Summary};
use slosh_wire::RunName;

use super::canary;
use super::{Args, Mode, Outcome};
use crate::cmd::verdict::{verdict, violations, RunEnd};
use crate::CliError;
use slosh_scenario::Scenario;

/// iceoryx2 files of this run still present (the test of a clean stop).
pub fn shm_leftovers(run: &RunName) -> Vec<String> {
    let prefix = run.prefix();
    let mut left = Vec::new();
    for dir in [
        "/dev/shm",
        "/tmp/iceoryx2",
        "/tmp/iceoryx2/services",
        "/tmp/iceoryx2/nodes",
    ] {
        if let Ok(rd) = std::fs::read_dir(dir) {
            for e in rd.flatten() {
                let n = e.file_name().to_string_lossy().into_owned();
                if n.starts_with(&prefix) {
                    left.push(format!("{dir}/{n}"));
                }
            }
        }
    }
    left
}

fn read_json(out: &Path, name: &str) -> Result<Value, CliError> {
    let p = out.join(name);
    let text = std::fs::read_to_string(&p).map_err(|e| {
        CliError::Failed(format!(
            "{}: {e} (the process wrote no statistics)",
            p.display()
        ))
    })?;
    serde_json::from_str(&text).map_err(|e| CliError::Failed(format!("{}: {e}", p.display())))
}

fn keys(s: &Value) -> Value {
    json!({
        "p50": s["p50"], "p90": s["p90"], "p99": s["p99"], "p999": s["p999"],
        "p9999": s["p9999"], "max": s["max"], "count": s["count"],
    })
}

pub fn report(
    a: &Args,
    scenario: &Scenario,
    run: &RunName,
    out: &Path,
    o: Outcome,
    leftovers: Vec<String>,
    wall_s: f64,
) -> Result<(), CliError> {
    let plant = read_json(out, "plant.json")?;
    let safety = read_json(out, "safety.json").unwrap_or(Value::Null);
    let hist = &plant["hist"];
    let misses: Vec<u64> = plant["miss_deadlines_ns"]
        .as_array()
        .map(|v| v.iter().filter_map(Value::as_u64).collect())
        .unwrap_or_default();
    let deadline_misses = plant["deadline_misses"].as_u64().unwrap_or(0);
    let (machine, stack) = match &o.canary {
        Some(c) => canary::attribute(&misses, &c.late_spans, o.period_ns),
        None => (0, deadline_misses),
    };
    // Misses beyond the recorded list (capacity) count as the stack's.
    let stack = stack + deadline_misses.saturating_sub(misses.len() as u64);
    let canary_summary = o.canary.as_ref().map(|c| c.lateness.summary());
    if let Some(c) = &o.canary {
        c.lateness.write_hgrm(&out.join("canary.hgrm")).ok();
        for e in &c.errors {
            eprintln!("slosh run: placement of the canary not applied: {e}");
        }
    }
    let hops_us: serde_json::Map<String, Value> = [
        "hop_plant_to_eso",
        "hop_eso_to_controller",
        "hop_controller_to_safety",
        "hop_safety_to_plant",
    ]
    .iter()
    .map(|k| (k.trim_start_matches("hop_").to_string(), keys(&hist[*k])))
    .collect();
    let compute_us: serde_json::Map<String, Value> = [
        "compute_plant",
        "compute_eso",
        "compute_controller",
        "compute_safety",
    ]
    .iter()
    .map(|k| {
        (
            k.trim_start_matches("compute_").to_string(),
            keys(&hist[*k]),
        )
    })
    .collect();
    // Floor: four wake-ups on the chain's core plus the stages' compute
    // time, medians, both from this run.
    let floor = o.probe.map(|p| {
        let c: f64 = compute_us
            .values()
            .map(|v| v["p50"].as_f64().unwrap_or(0.0))
            .sum();
        4.0 * p.p50 + c
    });
    let e2e = keys(&hist["e2e"]);
    let ind = &plant["indices"];
    let law_of = |id: &Value| -> Value {
        id.as_u64()
            .and_then(|i| o.laws.get(&(i as u32)))
            .map_or(Value::Null, |l| json!(l.name()))
    };
    let swaps: Vec<Value> = safety["swaps"]
        .as_array()
        .map(|v| {
            v.iter()
                .map(|w| {
                    json!({"cycle": w["cycle"], "from": law_of(&w["from"]), "to": law_of(&w["to"]),
                           "from_id": w["from"], "to_id": w["to"], "du": w["du"], "outcome": w["outcome"]})
                })
                .collect()
        })
        .unwrap_or_default();
    let mut alarms: Vec<Value> = safety["alarms"].as_array().cloned().unwrap_or_default();
    alarms.extend(o.alarms.iter().cloned());
    alarms.sort_by_key(|a| a["cycle"].as_u64().unwrap_or(0));
    let zero_vetoes = json!({"non_finite": 0, "out_of_bounds": 0, "stale": 0,
        "wrong_controller": 0, "cbf_modified": 0, "missing": 0});
    // The goal is judged only if the run lasted the whole move.
    let ran_s = plant["cycles"].as_f64().unwrap_or(0.0) * o.period_ns as f64 * 1e-9;
    let whole_move = ran_s + 1e-9 >= plant["t_f"].as_f64().unwrap_or(f64::INFINITY);
    let verdict_on = RunEnd {
        max_eta: ind["max_eta"].as_f64().unwrap_or(f64::NAN),
        final_error: whole_move.then(|| ind["final_error"].as_f64().unwrap_or(f64::NAN)),
        safe_stop_from: plant["safe_stop_from"].as_u64(),
        misses_stack: (a.mode == Mode::Realtime).then_some(stack),
    };
    let broken = violations(scenario, &verdict_on);
    let result = json!({
        "schema": 1,
        "violations": broken,
        "run": run.as_str(),
        "mode": a.mode.name(),
        "scenario": a.scenario.display().to_string(),
        "controller": a.controller.name(),
        "cbf": a.cbf.map(|c| c.name()),
        "processes": o.processes.iter().map(|(n, pid, code)| json!({"name": n, "pid": pid, "exit_code": code})).collect::<Vec<_>>(),
        "cycles": plant["cycles"],
        "deadline_misses": deadline_misses,
        "misses_stack": stack,
        "misses_machine": machine,
        "latency_us": e2e,
        "hops_us": hops_us,
        "compute_us": compute_us,
        "plant_wake_late_us": keys(&hist["plant_wake_late"]),
        "canary_us": canary_summary.map(|s| keys(&json!(s))),
        "canary_rephased_periods": o.canary.as_ref().map(|c| c.rephased),
        "plant_rephased_periods": plant["rephased_periods"],
        "wake_probe_us": o.probe.map(|s| keys(&json!(s))),
        "wake_probe_error": o.probe_error,
        "floor_us": floor,
        "vetoes": safety["vetoes"],
        "modified_cycles": safety["modified"],
        "max_eta": ind["max_eta"],
        "eta_max": ind["eta_max"],
        "final_error": ind["final_error"],
        "indices": {"x1": ind["x1"], "y1": ind["y1"], "x0": ind["x0"], "y0": ind["y0"]},
        "t_f": plant["t_f"],
        "placement": o.placement,
        "interrupted": o.interrupted,
        "shm_leftovers": leftovers,
        "out": out.display().to_string(),
        "wall_s": wall_s,
    });
    let mut result = result;
    let faults = json!({
        "vetoes_by_reason": if safety["vetoes_by_reason"].is_object() { safety["vetoes_by_reason"].clone() } else { zero_vetoes },
        "fallback_cycles": safety["fallback_cycles"],
        "active_last": safety["active_last"],
        "swaps": swaps,
        "alarms": alarms,
        "max_abs_u_applied": plant["max_abs_u_applied"],
        "max_abs_u_gate": safety["max_abs_u_applied"],
        "plant_non_finite_received": plant["non_finite_received"],
        "plant_beyond_bound_received": plant["beyond_bound_received"],
        "safe_stop_from": plant["safe_stop_from"],
        "v_final": plant["v_final"],
        "x_final": plant["x_final"],
        "health": o.health,
    });
    if let (Some(r), Some(f)) = (result.as_object_mut(), faults.as_object()) {
        for (k, v) in f {
            r.insert(k.clone(), v.clone());
        }
    }
    slosh_wire::process::write_json(out, "run.json", &result)
        .map_err(|e| CliError::Failed(e.to_string()))?;
    if a.json {
        println!("{result}");
    } else {
        print_human(&result, hist, canary_summary.as_ref(), o.probe.as_ref());
    }
    if !leftovers.is_empty() {
        return Err(CliError::Failed(format!(
            "{} iceoryx2 file(s) of run {} left behind: {}",
            leftovers.len(),
            run.as_str(),
            leftovers.join(" ")
        )));
    }
    verdict(&broken)
}

fn summary_of(v: &Value) -> Summary {
    serde_json::from_value(v.clone()).unwrap_or_default()
}

fn print_human(r: &Value, hist: &Value, canary: Option<&Summary>, probe: Option<&Summary>) {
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
    println!();
    println!("{}", table_header());
    for (label, key) in [
        ("end-to-end", "e2e"),
        ("hop plant->eso", "hop_plant_to_eso"),
        ("hop eso->controller", "hop_eso_to_controller"),
        ("hop controller->safety", "hop_controller_to_safety"),
        ("hop safety->plant", "hop_safety_to_plant"),
        ("compute plant", "compute_plant"),
        ("compute eso", "compute_eso"),
        ("compute controller", "compute_controller"),
        ("compute safety", "compute_safety"),
        ("plant wake lateness", "plant_wake_late"),
    ] {
        let s = summary_of(&hist[key]);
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
    if let Some(fl) = r["floor_us"].as_f64() {
        let p99 = f(&r["latency_us"]["p99"]);
        println!(
            "\nfloor (4 wake-ups + compute, p50) {:.1} µs; end-to-end p99 {:.1} µs = {:.2} x floor",
            fl,
            p99,
            p99 / fl
        );
    }
    if let Some(sw) = r["swaps"].as_array().filter(|v| !v.is_empty()) {
        println!("\nswaps (cycle, from -> to, |du| m/s^2, outcome):");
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
    println!(
        "vetoes by reason {}  fallback cycles {}  max |u| applied {:.3} m/s^2",
        r["vetoes_by_reason"],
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
    println!("statistics in {}", r["out"].as_str().unwrap_or(""));
    let _ = Latency::new;
}
