//! Latency of the multi-process stack: `slosh run` in realtime at the
//! scenario's 1 kHz with TSMC + closed-form CBF, over a matrix of process
//! placements and wait strategies, first idle and then with the other core
//! kept busy by a CPU hog (a spinning thread pinned to CPU 0).
//!
//! ```sh
//! cargo build --workspace --release
//! cargo bench -p slosh-bench --bench stack_latency -- [--secs 60] [--only NAME,...] [--no-hog]
//! ```
//!
//! `SLOSH_BIN_DIR=DIR` runs the binaries from DIR (a private copy of
//! target/release/slosh*), so a rebuild during the runs cannot mix versions.
//!
//! Prints one markdown table (stack end-to-end percentiles, misses split
//! into the stack's and the machine's, the canary's lateness, the probe estimate)
//! and writes every run's `run.json` and `.hgrm` files under
//! `target/stack_latency/<config>-<idle|hog>/`.

use std::path::PathBuf;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use serde_json::Value;

struct Config {
    name: &'static str,
    what: &'static str,
    args: &'static [&'static str],
}

const CONFIGS: &[Config] = &[
    Config {
        name: "one-core",
        what: "chain+canary on CPU 1, planner+launcher on CPU 0, sleep",
        args: &[
            "--affinity",
            "plant=1,eso=1,controller=1,safety=1,canary=1,planner=0,launcher=0",
            "--fifo",
            "0",
        ],
    },
    Config {
        name: "one-core-fifo",
        what: "as one-core, SCHED_FIFO 50 (the default of slosh run)",
        args: &[
            "--affinity",
            "plant=1,eso=1,controller=1,safety=1,canary=1,planner=0,launcher=0",
            "--fifo",
            "50",
        ],
    },
    Config {
        name: "one-core-fifo-spin",
        what: "as one-core-fifo, plant sleeps to 50 µs before the deadline then spins",
        args: &[
            "--affinity",
            "plant=1,eso=1,controller=1,safety=1,canary=1,planner=0,launcher=0",
            "--fifo",
            "50",
            "--spin-us",
            "50",
        ],
    },
    Config {
        name: "spread",
        what: "plant+controller on CPU 1, eso+safety on CPU 0 (every hop crosses cores)",
        args: &[
            "--affinity",
            "plant=1,eso=0,controller=1,safety=0,canary=1,planner=0,launcher=0",
            "--fifo",
            "0",
        ],
    },
    Config {
        name: "unpinned",
        what: "no affinity, no FIFO (the kernel places everything)",
        args: &["--affinity", "none", "--fifo", "0"],
    },
];

fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current_exe");
    exe.parent()
        .and_then(|d| d.parent())
        .expect("target/<profile>")
        .to_path_buf()
}

fn hog(stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        // SAFETY: cpu_set_t is plain data; pin this thread to CPU 0.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(0, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
        }
        let mut x = 0u64;
        while !stop.load(Ordering::Relaxed) {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
            std::hint::black_box(x);
        }
    })
}

fn g(v: &Value, path: &[&str]) -> f64 {
    let mut v = v;
    for p in path {
        v = &v[*p];
    }
    v.as_f64().unwrap_or(f64::NAN)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mut secs = 60.0;
    let mut only: Option<Vec<String>> = None;
    let mut hog_too = true;
    let mut i = 1;
    while i < args.len() {
        match args[i].as_str() {
            "--secs" => {
                secs = args[i + 1].parse().expect("--secs N");
                i += 1;
            }
            "--only" => {
                only = Some(args[i + 1].split(',').map(String::from).collect());
                i += 1;
            }
            "--no-hog" => hog_too = false,
            _ => {}
        }
        i += 1;
    }
    let target = target_dir();
    // SLOSH_BIN_DIR: a private copy of the binaries, so a rebuild of the
    // shared target dir during a long run cannot mix versions.
    let bins = std::env::var_os("SLOSH_BIN_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| target.clone());
    let slosh = bins.join("slosh");
    assert!(
        slosh.is_file(),
        "{} missing: cargo build --workspace --release first",
        slosh.display()
    );
    let scenario = slosh_bench::scenario_path("sec43.toml");
    println!("stack latency: sec43, TSMC + closed-form CBF, realtime 1 kHz, {secs} s per run\n");
    println!("| config | load | cycles | misses stack / machine | e2e p50 | p90 | p99 | p99.9 | p99.99 | max | canary p50 | p99 | p99.99 | max | probe estimate | p99/estimate |");
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    let loads: &[&str] = if hog_too { &["idle", "hog"] } else { &["idle"] };
    for c in CONFIGS {
        if let Some(o) = &only {
            if !o.iter().any(|n| n == c.name) {
                continue;
            }
        }
        for load in loads {
            let stop = Arc::new(AtomicBool::new(false));
            let h = (*load == "hog").then(|| hog(stop.clone()));
            let out = target
                .join("stack_latency")
                .join(format!("{}-{load}", c.name));
            let run = format!("bench-{}-{load}", c.name);
            let o = Command::new(&slosh)
                .arg("run")
                .arg(&scenario)
                .args(["--controller", "tsmc", "--cbf", "closed-form", "--json"])
                .args(["--duration", &secs.to_string(), "--run", &run])
                .arg("--out")
                .arg(&out)
                .args(c.args)
                .output()
                .expect("slosh run");
            stop.store(true, Ordering::Relaxed);
            if let Some(h) = h {
                let _ = h.join();
            }
            if !o.status.success() {
                eprintln!(
                    "{} {load}: failed: {}",
                    c.name,
                    String::from_utf8_lossy(&o.stderr)
                );
                continue;
            }
            let r: Value = serde_json::from_slice(&o.stdout).expect("json");
            println!(
                "| {} | {load} | {} | {} / {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} |",
                c.name,
                r["cycles"],
                r["misses_stack"],
                r["misses_machine"],
                g(&r, &["latency_us", "p50"]),
                g(&r, &["latency_us", "p90"]),
                g(&r, &["latency_us", "p99"]),
                g(&r, &["latency_us", "p999"]),
                g(&r, &["latency_us", "p9999"]),
                g(&r, &["latency_us", "max"]),
                g(&r, &["canary_us", "p50"]),
                g(&r, &["canary_us", "p99"]),
                g(&r, &["canary_us", "p9999"]),
                g(&r, &["canary_us", "max"]),
                g(&r, &["probe_estimate_us"]),
                g(&r, &["latency_us", "p99"]) / g(&r, &["probe_estimate_us"]),
            );
        }
    }
    println!();
    for c in CONFIGS {
        println!("- {}: {}", c.name, c.what);
    }
}
