//! `slosh doctor [--json]`: can this machine run the 1 kHz loop? Checks the
//! requirements (CPUs, real-time priority, memory locking, /dev/shm, clock
//! resolution, the installed binaries' layout tag, the runs' canary on the
//! chain's core) and reports what matters for latency without being
//! required (kernel and preemption model, governor, isolated cores, SMT).
//! Exit 0 when every requirement holds, 3 with each failed one on its own
//! stderr line.

use std::path::PathBuf;

use serde_json::{json, Value};

use super::run::{DEFAULT_FIFO, PROCESS_BINARIES};
use crate::CliError;
use slosh_launch::doctor::{machine_checks, profile_checks, try_fifo, Check};
use slosh_launch::placement::{parse_affinity, DEFAULT_AFFINITY};

/// Arguments of `slosh doctor`.
#[derive(clap::Args)]
pub struct Args {
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Length of the canary measurement (s). The default is about a sec43
    /// run: the runs' canary lasts the run, and a shorter one sees too few
    /// of the machine's rare late wake-ups to agree with it.
    #[arg(long, default_value_t = 12.0)]
    pub canary_s: f64,
    /// Where the process binaries are (default: next to this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Also check what this launch profile needs: for an EtherCAT drive,
    /// its interface (there and up), raw sockets, io_uring where chosen,
    /// interrupt coalescing; for a virtual rig, iproute2 and root. The
    /// canary then runs where the profile puts a run's, at its priority.
    #[arg(long)]
    pub profile: Option<PathBuf>,
}

/// Run `slosh doctor`.
pub fn run(a: Args) -> Result<(), CliError> {
    if !(a.canary_s.is_finite() && a.canary_s > 0.0 && a.canary_s <= 600.0) {
        return Err(CliError::Input(format!(
            "--canary-s: must be in (0, 600] s, got {}",
            a.canary_s
        )));
    }
    let bins = match &a.bin_dir {
        Some(d) => d.clone(),
        None => std::env::current_exe()
            .ok()
            .and_then(|e| e.parent().map(PathBuf::from))
            .unwrap_or_else(|| PathBuf::from(".")),
    };
    let profile = a
        .profile
        .as_ref()
        .map(|p| super::run::profile::Profile::load(p))
        .transpose()?;
    // The canary where a run (with this profile) puts it, at its priority
    // where that is permitted.
    let affinity = profile.as_ref().and_then(|p| p.placement.as_ref()).map_or(
        DEFAULT_AFFINITY.to_string(),
        super::run::profile::affinity_of,
    );
    let placement = parse_affinity(&affinity)?;
    let want_fifo = profile
        .as_ref()
        .and_then(|p| p.fifo)
        .unwrap_or(DEFAULT_FIFO);
    let canary_fifo = (want_fifo > 0 && try_fifo(want_fifo).is_ok()).then_some(want_fifo);
    let mut checks = machine_checks(
        &bins,
        &PROCESS_BINARIES,
        DEFAULT_FIFO,
        a.canary_s,
        &placement,
        canary_fifo,
    );
    if let Some(p) = &profile {
        checks.extend(profile_checks(p.ethercat.as_ref(), p.virtual_rig.is_some()));
    }
    report(a.json, &checks)
}

/// What to do about a failed check.
fn hint(name: &str) -> &'static str {
    match name {
        "cpus" => "run on a machine with two cores or more (the chain needs one to itself)",
        "rt_priority" => "run as root, or give the user CAP_SYS_NICE or an rtprio limit of 50 (deploy/README.md)",
        "memlock" => "raise the memlock limit (ulimit -l, or memlock in /etc/security/limits.conf) or run as root",
        "shm" => "give /dev/shm more room: mount -o remount,size=256M /dev/shm",
        "clock_resolution" => "boot a kernel with high-resolution timers (CONFIG_HIGH_RES_TIMERS)",
        "layout_tag" => "build the workspace again: cargo build --workspace --release",
        "canary" => "the machine wakes this core late: stop what else runs on it, isolate a core and use the performance governor (deploy/README.md), then check again",
        _ => "see deploy/README.md for what the rig's profile needs",
    }
}

/// A finding for people: numbers rounded, objects as `key value` pairs.
fn shown(v: &Value) -> String {
    match v {
        Value::Null => "none".into(),
        Value::Number(n) if n.is_f64() => {
            let x = n.as_f64().unwrap_or(f64::NAN);
            if x.abs() >= 100.0 {
                format!("{x:.0}")
            } else {
                format!("{x:.1}")
            }
        }
        Value::String(t) => t.clone(),
        Value::Array(a) if a.is_empty() => "none".into(),
        Value::Array(a) => a.iter().map(shown).collect::<Vec<_>>().join(", "),
        Value::Object(m) => m
            .iter()
            .map(|(k, v)| match v {
                Value::Object(_) => format!("{k} [{}]", shown(v)),
                _ => format!("{k} {}", shown(v)),
            })
            .collect::<Vec<_>>()
            .join(", "),
        other => other.to_string(),
    }
}

fn report(as_json: bool, checks: &[(&str, Check)]) -> Result<(), CliError> {
    let failed: Vec<String> = checks
        .iter()
        .filter(|(_, c)| c.required && !c.ok)
        .map(|(name, c)| format!("{name}: found {}, need {}", shown(&c.found), c.need))
        .collect();
    if as_json {
        let map: serde_json::Map<String, Value> = checks
            .iter()
            .map(|(k, c)| (k.to_string(), json!(c)))
            .collect();
        let violations: Vec<Value> = checks
            .iter()
            .filter(|(_, c)| c.required && !c.ok)
            .map(|(name, c)| json!({"kind": name, "text": c.need}))
            .collect();
        println!(
            "{}",
            json!({"schema": 1, "ok": failed.is_empty(), "checks": map, "violations": violations})
        );
    } else {
        for (name, c) in checks {
            let mark = match (c.required, c.ok) {
                (false, _) => "info",
                (true, true) => "ok",
                (true, false) => "FAIL",
            };
            println!("{mark:<4}  {name:<18} {}  ({})", shown(&c.found), c.need);
            if c.required && !c.ok {
                println!("      {:<18} what to do: {}", "", hint(name));
            }
        }
    }
    for f in &failed {
        eprintln!("slosh doctor: {f}");
    }
    if failed.is_empty() {
        Ok(())
    } else {
        Err(CliError::Violated(format!(
            "{} requirement(s) of the loop not met",
            failed.len()
        )))
    }
}
