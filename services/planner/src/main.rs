//! slosh-planner: plans the scenario and publishes the Trajectory once.
//!
//! The Trajectory service keeps a history of one sample, so a process that
//! subscribes later (a swapped-in controller) gets the plan at once. iceoryx2
//! hands the history to a new subscriber from the publisher's side, when the
//! publisher next updates its connections; the planner therefore stays alive
//! and does that every 20 ms (WaitSet interval) until STOP.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use clap::Parser;
use iceoryx2::prelude::*;
use serde_json::json;
use slosh_scenario::Scenario;
use slosh_wire::process::{main_with, out_dir, write_json};
use slosh_wire::*;

/// The planner process of the slosh stack.
#[derive(Parser)]
#[command(name = "slosh-planner", version, about)]
struct Args {
    /// Run name (services slosh/<run>/...).
    #[arg(long)]
    run: String,
    /// Scenario TOML.
    #[arg(long)]
    scenario: PathBuf,
    /// Directory for statistics (default runs/<run>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Publish a plan that breaks a limit (default: refuse it, exit 3).
    #[arg(long)]
    allow_infeasible: bool,
}

fn main() {
    main_with("slosh-planner", || run(Args::parse()))
}

/// Plan the scenario: the boxed trajectory, a JSON description and the
/// limits it breaks.
#[allow(clippy::type_complexity)]
fn plan(s: &Scenario) -> Result<(Box<Trajectory>, serde_json::Value, Vec<String>), ProcError> {
    let t0 = Instant::now();
    let p = slosh_plan::plan_scenario(s).map_err(|e| ProcError::Input(format!("plan: {e}")))?;
    let info = json!({
        "method": p.method,
        "t_f": p.t_f,
        "segments": p.segments,
        "solve_ms": t0.elapsed().as_secs_f64() * 1e3,
        "max_eta_planned": p.max_eta_planned,
        "feasible": p.feasible,
        "infeasible_because": p.infeasible_because,
    });
    Ok((p.trajectory, info, p.infeasible_because))
}

fn run(args: Args) -> Result<(), ProcError> {
    let scenario = Scenario::load(&args.scenario).map_err(|e| ProcError::Input(e.to_string()))?;
    let run = RunName::new(&args.run)?;
    let out = out_dir(&args.out, run.as_str())?;
    let member = Member::join(&run, ProcessKind::Planner, 0)?;
    let traj_pub = member.stack().publisher::<TrajectorySample>()?;

    let (trajectory, info, broken) = plan(&scenario)?;
    let allowed = args.allow_infeasible || scenario.planner.allow_infeasible;
    if !broken.is_empty() && !allowed {
        return Err(ProcError::Violated(format!(
            "plan infeasible: {}",
            broken.join("; ")
        )));
    }
    traj_pub
        .send_trajectory(1, &trajectory)
        .map_err(|e| ProcError::Failed(format!("trajectory: {e}")))?;
    member.status(status_state::READY, 0, 0);

    let ws = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| ProcError::Failed(format!("waitset: {e}")))?;
    let g_tick = ws
        .attach_interval(Duration::from_millis(20))
        .map_err(|e| ProcError::Failed(format!("waitset: {e}")))?;
    let g_ctl = ws
        .attach_notification(member.control().listener().expect("listener"))
        .map_err(|e| ProcError::Failed(format!("waitset: {e}")))?;
    let mut stop = false;
    let mut ticks = 0u64;
    while !stop {
        let r = ws.wait_and_process_once(|id| {
            if id.has_event_from(&g_tick) {
                traj_pub.update_connections();
                // Heartbeat at 10 Hz (every fifth tick).
                ticks += 1;
                if ticks.is_multiple_of(5) {
                    member.status(status_state::RUNNING, ticks, 0);
                }
            }
            if id.has_event_from(&g_ctl) && member.stop_requested() {
                stop = true;
            }
            CallbackProgression::Continue
        });
        stop |= slosh_wire::process::wake_outcome(r)?;
    }
    drop(g_tick);
    drop(g_ctl);
    write_json(
        &out,
        "planner.json",
        &json!({"process": "planner", "pid": std::process::id(), "plan": info}),
    )?;
    member.status(status_state::EXITED, 0, 0);
    Ok(())
}
