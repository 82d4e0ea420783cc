//! slosh-planner: plans the scenario and publishes the Trajectory once.
//!
//! The Trajectory service keeps a history of one sample, so a process that
//! subscribes later (a swapped-in controller) gets the plan at once. iceoryx2
//! hands the history to a new subscriber from the publisher's side, when the
//! publisher next updates its connections; the planner therefore stays alive
//! and does that every 20 ms (WaitSet interval) until STOP.

use std::time::{Duration, Instant};

use clap::Parser;
use iceoryx2::prelude::*;
use slosh_node::args::{Common, Start};
use slosh_node::process::main_with;
use slosh_node::report;
use slosh_node::waitset;
use slosh_node::ProcError;
use slosh_scenario::Scenario;
use slosh_wire::*;

/// The planner process of the slosh stack.
#[derive(Parser)]
#[command(name = "slosh-planner", version, about)]
struct Args {
    #[command(flatten)]
    common: Common,
    /// Publish a plan that breaks a limit (default: refuse it, exit 3).
    #[arg(long)]
    allow_infeasible: bool,
}

fn main() {
    main_with("slosh-planner", || run(Args::parse()))
}

/// Plan the scenario: the boxed trajectory, a JSON description and the
/// limits it breaks.
fn plan(s: &Scenario) -> Result<(Box<Trajectory>, report::PlanInfo), ProcError> {
    let t0 = Instant::now();
    let p = slosh_plan::plan_scenario(s).map_err(|e| ProcError::Input(format!("plan: {e}")))?;
    let info = report::PlanInfo {
        method: p.method.into(),
        t_f: p.t_f,
        segments: p.segments,
        solve_ms: t0.elapsed().as_secs_f64() * 1e3,
        max_eta_planned: p.max_eta_planned,
        feasible: p.feasible,
        infeasible_because: p.infeasible_because,
    };
    Ok((p.trajectory, info))
}

fn run(args: Args) -> Result<(), ProcError> {
    let Start { scenario, run, out } = args.common.start()?;
    let member = Member::join(&run, ProcessKind::Planner, 0)?;
    let traj_pub = member.stack().publisher::<TrajectorySample>()?;

    let (trajectory, info) = plan(&scenario)?;
    let allowed = args.allow_infeasible || scenario.planner.allow_infeasible;
    if !info.infeasible_because.is_empty() && !allowed {
        return Err(ProcError::Violated(format!(
            "plan infeasible: {}",
            info.infeasible_because.join("; ")
        )));
    }
    traj_pub
        .send_trajectory(1, &trajectory)
        .map_err(|e| ProcError::Failed(format!("trajectory: {e}")))?;
    member.status(status_state::READY, 0, 0);

    let ws = waitset::new()?;
    let g_tick = waitset::every(&ws, Duration::from_millis(20))?;
    let g_ctl = waitset::on(&ws, waitset::listener(member.control())?)?;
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
        stop |= slosh_node::process::wake_outcome(r)?;
    }
    drop(g_tick);
    drop(g_ctl);
    report::write(
        &out,
        report::file::PLANNER,
        &report::PlannerReport {
            header: report::Header::this("planner"),
            plan: info,
        },
    )?;
    member.status(status_state::EXITED, 0, 0);
    Ok(())
}
