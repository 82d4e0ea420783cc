//! Markdown tables of the benchmark's JSON (what the docs quote).

use std::fmt::Write as _;

use serde_json::Value;

/// The loop's lanes, in table order.
const LANES: [&str; 4] = ["in_process", "iceoryx2", "iceoryx2_listener", "uds"];

fn f(v: &Value) -> String {
    v.as_f64().map_or("–".into(), |x| {
        if x >= 100.0 {
            format!("{x:.0}")
        } else {
            format!("{x:.1}")
        }
    })
}

fn ratio(v: &Value) -> String {
    match (v["median"].as_f64(), v["min"].as_f64(), v["max"].as_f64()) {
        (Some(m), Some(a), Some(b)) => format!("{m:.2} ({a:.2}-{b:.2})"),
        _ => "–".into(),
    }
}

/// The loop benchmark's tables.
pub fn loop_table(v: &Value) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "loop: {} {} + {}, {} s in {} s blocks, {}, chain on CPU {} (SCHED_FIFO {}{})\n",
        v["scenario"].as_str().unwrap_or(""),
        v["law"].as_str().unwrap_or(""),
        v["cbf"].as_str().unwrap_or(""),
        v["secs"],
        v["block_s"],
        if v["hog"].as_bool() == Some(true) {
            "CPU hog on the other core"
        } else {
            "idle"
        },
        v["placement"]["cpu"],
        v["placement"]["fifo"],
        if v["placement"]["ladder"].as_bool() == Some(true) {
            ", ladder: +1 a stage, plant +3"
        } else {
            ""
        },
    );
    let _ = writeln!(
        s,
        "| transport | cycles | p50 | p90 | p99 | p99.9 | p99.99 | max (µs) | misses | lost | syscalls / cycle | switches / cycle |"
    );
    let _ = writeln!(
        s,
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for key in LANES {
        let t = &v["transports"][key];
        let l = &t["latency_us"];
        let n = &t["per_cycle"];
        let _ = writeln!(
            s,
            "| {key} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            t["cycles"],
            f(&l["p50"]),
            f(&l["p90"]),
            f(&l["p99"]),
            f(&l["p999"]),
            f(&l["p9999"]),
            f(&l["max"]),
            t["deadline_misses"],
            t["lost"],
            f(&n["syscalls"]),
            f(&n["context_switches"]),
        );
    }
    let _ = writeln!(s, "\nwhere the time goes, p50 / p99 (µs):\n");
    let _ = writeln!(s, "| transport | plant→eso | eso | eso→controller | controller | controller→safety | safety | safety→plant |");
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|---:|");
    for key in LANES {
        let sp = &v["transports"][key]["spans_us"];
        let cells: Vec<String> = [
            "plant_to_eso",
            "eso",
            "eso_to_controller",
            "controller",
            "controller_to_safety",
            "safety",
            "safety_to_plant",
        ]
        .iter()
        .map(|n| format!("{} / {}", f(&sp[n]["p50"]), f(&sp[n]["p99"])))
        .collect();
        let _ = writeln!(s, "| {key} | {} |", cells.join(" | "));
    }
    let r = &v["ratios"];
    let _ = writeln!(s, "\nper-round ratios, median (min-max):");
    for (what, key) in [
        ("iceoryx2 / uds", "iceoryx2_over_uds"),
        ("iceoryx2-listener / uds", "iceoryx2_listener_over_uds"),
        (
            "iceoryx2 / iceoryx2-listener",
            "iceoryx2_over_iceoryx2_listener",
        ),
        ("iceoryx2 / in-process", "iceoryx2_over_in_process"),
    ] {
        let q = &r[key];
        let _ = writeln!(
            s,
            "- {what}: p50 {}, p90 {}, p99 {}, p99.9 {}",
            ratio(&q["p50"]),
            ratio(&q["p90"]),
            ratio(&q["p99"]),
            ratio(&q["p999"])
        );
    }
    if let Some(rows) = v["payload_sweep"].as_array() {
        let _ = writeln!(s, "\n| payload | bytes | iceoryx2 p50 | p99 | uds p50 | p99 (µs) | uds / iceoryx2 p50 | lost (iceoryx2 / uds) |");
        let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|---:|");
        for r in rows {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {:.1} | {} / {} |",
                r["payload"].as_str().unwrap_or(""),
                r["bytes"],
                f(&r["iceoryx2_us"]["p50"]),
                f(&r["iceoryx2_us"]["p99"]),
                f(&r["uds_us"]["p50"]),
                f(&r["uds_us"]["p99"]),
                r["uds_over_iceoryx2_p50"].as_f64().unwrap_or(f64::NAN),
                r["iceoryx2_us"]["lost"],
                r["uds_us"]["lost"],
            );
        }
    }
    s
}

/// The hop table.
pub fn hops_table(v: &Value) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "one hop of {} B, 1 per ms, chain CPU {}, SCHED_FIFO {}\n",
        v["payload_bytes"], v["chain_cpu"], v["fifo"]
    );
    let _ = writeln!(
        s,
        "| hop | p50 | p90 | p99 | max (µs) | sender p50 | sender p99 (µs) |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|");
    for r in v["rows"].as_array().into_iter().flatten() {
        let l = &r["latency_us"];
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} |",
            r["hop"].as_str().unwrap_or(""),
            f(&l["p50"]),
            f(&l["p90"]),
            f(&l["p99"]),
            f(&l["max"]),
            f(&r["sender_us"]["p50"]),
            f(&r["sender_us"]["p99"]),
        );
    }
    s
}

/// The floor's table.
pub fn floor_table(v: &Value) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "a ring of {} processes on CPU {} (SCHED_FIFO {}), one token round per ms\n",
        v["processes"], v["cpu"], v["fifo"]
    );
    let _ = writeln!(
        s,
        "| mechanism | p50 | p90 | p99 | p99.9 | max (µs) | per hop p50 |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|");
    for r in v["rows"].as_array().into_iter().flatten() {
        let l = &r["round_trip_us"];
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} |",
            r["mechanism"].as_str().unwrap_or("?"),
            f(&l["p50"]),
            f(&l["p90"]),
            f(&l["p99"]),
            f(&l["p999"]),
            f(&l["max"]),
            f(&r["per_hop_p50_us"]),
        );
    }
    s
}
