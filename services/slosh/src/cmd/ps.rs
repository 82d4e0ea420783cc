//! `slosh ps` (the runs on this machine, a line each) and `slosh status
//! --run NAME` (one run whole): what their launchers see now, from the
//! status file each rewrites ([`live_status`]); a run is running while its
//! launcher holds the run's lock.

use std::time::Duration;

use slosh_wire::RunName;

use super::run::live_status::{self, RunStatus};
use super::run::RunLock;
use crate::CliError;

/// Arguments of `slosh ps`.
#[derive(clap::Args)]
pub struct PsArgs {
    /// Print one JSON object: `{"runs": [...]}`.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `slosh status`.
#[derive(clap::Args)]
pub struct StatusArgs {
    /// Run name of the running `slosh run` (its --run).
    #[arg(long)]
    pub run: String,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// A running run: its name and what its launcher last wrote (None while
/// it is still starting).
struct Running {
    run: RunName,
    status: Option<RunStatus>,
}

/// Every run whose launcher holds its lock, by name.
fn running() -> Result<Vec<Running>, CliError> {
    Ok(live_status::running()?
        .into_iter()
        .map(|(run, status)| Running { run, status })
        .collect())
}

/// Progress as a human reads it: `4.20 / 12.15 s` at the loop rate.
fn progress(s: &RunStatus) -> String {
    let rate_hz = s.rate_hz;
    let t = s.cycle as f64 / rate_hz;
    if s.hold {
        format!("{t:.2} s (hold)")
    } else {
        format!("{t:.2} / {:.2} s", s.cycles as f64 / rate_hz)
    }
}

fn controller(s: &RunStatus) -> String {
    match s.swapping_to {
        Some(to) => format!("{} (id {}, swapping to id {to})", s.active_law, s.active_id),
        None => format!("{} (id {})", s.active_law, s.active_id),
    }
}

fn alarms(s: &RunStatus) -> String {
    match &s.last_alarm {
        None => "none".into(),
        Some(t) => format!("{} (last: {t})", s.alarms),
    }
}

/// Seconds since the launcher last wrote (a stopped launcher's file ages).
fn age_s(s: &RunStatus) -> f64 {
    live_status::unix_ms().saturating_sub(s.updated_unix_ms) as f64 / 1e3
}

/// Run `slosh ps`.
pub fn ps(a: PsArgs) -> Result<(), CliError> {
    let runs = running()?;
    if a.json {
        let v: Vec<serde_json::Value> = runs
            .iter()
            .map(|r| match &r.status {
                Some(s) => serde_json::to_value(s).unwrap_or_default(),
                None => serde_json::json!({"run": r.run.as_str(), "starting": true}),
            })
            .collect();
        println!("{}", serde_json::json!({ "runs": v }));
        return Ok(());
    }
    if runs.is_empty() {
        println!("no run is running");
        return Ok(());
    }
    println!(
        "{:<20} {:<9} {:<28} {:<20} {:>5} ALARMS",
        "RUN", "MODE", "CONTROLLER", "PLAN TIME", "PROCS"
    );
    for r in &runs {
        let Some(s) = &r.status else {
            println!("{:<20} starting", r.run.as_str());
            continue;
        };
        let up = s.processes.iter().filter(|p| p.running).count();
        let wanted = s.processes.iter().filter(|p| !p.retired).count();
        println!(
            "{:<20} {:<9} {:<28} {:<20} {:>5} {}",
            s.run,
            s.mode,
            controller(s),
            progress(s),
            format!("{up}/{wanted}"),
            alarms(s)
        );
    }
    Ok(())
}

/// Run `slosh status`.
pub fn status(a: StatusArgs) -> Result<(), CliError> {
    let run = RunName::new(&a.run).map_err(|e| CliError::Input(format!("--run: {e}")))?;
    if !RunLock::is_held(&run) {
        return Err(CliError::Input(format!(
            "run '{}' is not running (slosh ps lists the runs that are)",
            run.as_str()
        )));
    }
    // A run that has just started writes its first status within a beat.
    let mut s = live_status::read(&run);
    for _ in 0..20 {
        if s.is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(live_status::EVERY_MS / 2));
        s = live_status::read(&run);
    }
    let Some(s) = s else {
        return Err(CliError::Failed(format!(
            "run '{}' is starting: its launcher has not reported yet",
            run.as_str()
        )));
    };
    if a.json {
        println!(
            "{}",
            serde_json::to_string(&s).map_err(|e| CliError::Failed(e.to_string()))?
        );
        return Ok(());
    }
    println!(
        "run {}  mode {}  launcher pid {}",
        s.run, s.mode, s.launcher_pid
    );
    if s.set.is_empty() {
        println!("scenario {}", s.scenario);
    } else {
        println!(
            "scenario {} with --set {}",
            s.scenario,
            s.set.join(" --set ")
        );
    }
    println!("controller {}", controller(&s));
    println!("plan time {}  cycle {}", progress(&s), s.cycle);
    println!("alarms {}", alarms(&s));
    println!("processes");
    for p in &s.processes {
        let name = if p.name == "controller" {
            format!("controller-{}", p.id)
        } else {
            p.name.clone()
        };
        let state = match (p.running, p.retired) {
            (true, _) => "running",
            (false, true) => "retired (swapped away from)",
            (false, false) => "exited",
        };
        println!("  {name:<14} pid {:<8} {state}", p.pid);
    }
    println!("updated {:.1} s ago", age_s(&s));
    Ok(())
}
