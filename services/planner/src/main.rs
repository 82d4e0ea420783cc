//! slosh-planner: plans the scenario, publishes the Trajectory, then the
//! replans: scheduled ones (`--retarget`) before READY, live ones on
//! request (`slosh retarget`) while the loop runs (see replans.rs).
//!
//! A scenario with `[[moves]]` is planned one plan per phase
//! (`slosh_plan::moves`): the first is published as the first plan, every
//! later one before READY as a scheduled plan with its t0 (the stages'
//! schedules hand over at it, as at a replan's switch), so the loop
//! follows the moves as `slosh sim` does. Such a run takes no replan: a
//! new goal would drop the moves after it.
//!
//! The Trajectory service keeps every plan still held in its history, so a
//! process that subscribes later (a swapped-in controller) gets them at
//! once. iceoryx2 hands the history to a new subscriber from the
//! publisher's side, when the publisher next updates its connections; the
//! planner therefore stays alive and does that every 20 ms until
//! STOP. A live replan blocks this thread while it plans
//! (it runs on the planner's core, below the chain's priority).

mod replans;

use std::time::{Duration, Instant};

use clap::Parser;
use slosh_node::args::{Common, Start};
use slosh_node::process::main_with;
use slosh_node::report;
use slosh_node::wait::{Ticks, Wait};
use slosh_node::ProcError;
use slosh_plan::replan::Retarget;
use slosh_scenario::Scenario;
use slosh_wire::*;

use replans::Replans;

/// The planner process of the slosh stack.
#[derive(Parser)]
#[command(name = "slosh-planner", version, about)]
struct Args {
    #[command(flatten)]
    common: Common,
    /// Publish a plan that breaks a limit (default: refuse it, exit 3).
    #[arg(long)]
    allow_infeasible: bool,
    /// Scheduled replan `X,Y@T[;rect:…|;circle:…]` (repeatable).
    #[arg(long = "retarget", value_parser = clap::builder::ValueParser::new(|s: &str| s.parse::<Retarget>()))]
    retarget: Vec<Retarget>,
}

fn main() {
    main_with("slosh-planner", || run(Args::parse()))
}

fn info_of(p: slosh_plan::Plan, solve_ms: f64) -> (Box<Trajectory>, report::PlanInfo) {
    let info = report::PlanInfo {
        method: p.method.into(),
        t_f: p.t_f,
        segments: p.segments,
        solve_ms,
        max_eta_planned: p.max_eta_planned,
        feasible: p.feasible,
        infeasible_because: p.infeasible_because,
    };
    (p.trajectory, info)
}

/// Plan the scenario: the boxed trajectory and a JSON description (with
/// the limits it breaks) of every phase, by t0; one without moves.
fn plan(s: &Scenario) -> Result<Vec<(Box<Trajectory>, report::PlanInfo)>, ProcError> {
    let t0 = Instant::now();
    let bad = |e: slosh_plan::PlanError| {
        let msg = format!("plan: {e}");
        if e.is_input() {
            ProcError::Input(msg)
        } else {
            ProcError::Failed(msg)
        }
    };
    if s.moves.is_empty() {
        let p = slosh_plan::plan_scenario(s).map_err(bad)?;
        return Ok(vec![info_of(p, t0.elapsed().as_secs_f64() * 1e3)]);
    }
    let phases = slosh_plan::moves::plan_phases(s).map_err(bad)?;
    // The phases are planned together: each reports the time of all.
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    let n = phases.len();
    Ok(phases
        .into_iter()
        .enumerate()
        .map(|(i, ph)| {
            let (tr, mut info) = info_of(ph.plan, ms);
            for r in info.infeasible_because.iter_mut() {
                *r = format!("phase {} of {n}: {r}", i + 1);
            }
            (tr, info)
        })
        .collect())
}

fn run(args: Args) -> Result<(), ProcError> {
    let Start { scenario, run, out } = args.common.start()?;
    let member = Member::join(&run, ProcessKind::Planner, 0)?;
    let traj_pub = member.stack().publisher::<TrajectorySample>()?;
    let requests = member.stack().subscriber::<ReplanMsg>()?;
    let answers = member.stack().publisher::<ReplanMsg>()?;
    // The loop's time: the newest measurement's.
    let meas = member.stack().subscriber_quiet::<Measurement>()?;

    let mut plans = plan(&scenario)?.into_iter();
    let (trajectory, info) = plans.next().expect("at least one plan");
    let later: Vec<_> = plans.collect();
    let allowed = args.allow_infeasible || scenario.planner.allow_infeasible;
    let broken: Vec<&String> = std::iter::once(&info)
        .chain(later.iter().map(|(_, i)| i))
        .flat_map(|i| &i.infeasible_because)
        .collect();
    if !broken.is_empty() && !allowed {
        let broken: Vec<&str> = broken.iter().map(|s| s.as_str()).collect();
        return Err(ProcError::Violated(format!(
            "plan infeasible: {}",
            broken.join("; ")
        )));
    }
    if !later.is_empty() && !args.retarget.is_empty() {
        return Err(ProcError::Input(
            "--retarget: not with a scenario's moves (a replan would drop the moves after it)"
                .into(),
        ));
    }
    traj_pub
        .send_trajectory(1, 0, 0, &trajectory)
        .map_err(|e| ProcError::Failed(format!("trajectory: {e}")))?;
    let mut book = Replans::new(&scenario, trajectory);
    // The later phases, each from its t0 (before READY, so lockstep equals
    // `slosh sim`).
    let mut phases = Vec::new();
    if !later.is_empty() {
        phases.push(info.clone());
    }
    for (tr, i) in later {
        phases.push(i);
        book.phase(tr, &traj_pub)?;
    }
    book.scheduled(&args.retarget, &traj_pub)?;
    member.status(Life::Ready, 0, 0);

    let mut wait = Wait::new()?;
    let on_ctl = wait.on(member.control())?;
    let on_req = wait.on(&requests)?;
    let mut ticks = Ticks::new(Duration::from_millis(20));
    let mut loop_t = 0.0f64;
    let mut now = || {
        if let Some(m) = meas.latest() {
            loop_t = loop_t.max(m.t);
        }
        loop_t
    };
    let mut ticked = 0u64;
    loop {
        let woke = wait.until(Some(ticks.next()))?;
        if woke.stop || (woke.has(on_ctl) && member.stop_requested()) {
            break;
        }
        if ticks.due() {
            traj_pub.update_connections();
            // Heartbeat at 10 Hz (every fifth tick).
            ticked += 1;
            if ticked.is_multiple_of(5) {
                member.status(Life::Running, ticked, 0);
            }
        }
        if !woke.has(on_req) {
            continue;
        }
        requests.clear_events();
        while let Some(req) = requests.next() {
            // A tool repeats its request until answered: once each.
            if book.answered(req.request) {
                continue;
            }
            let answer = match req.kind {
                replan_kind::REQUEST => book.request(&req, &mut now, &traj_pub)?,
                replan_kind::CANCEL => book.cancel(&req, &mut now, &traj_pub)?,
                _ => continue,
            };
            if let Err(e) = answers.send(ReplanMsg {
                stamp_ns: stamp::now_ns(),
                ..answer
            }) {
                tracing::warn!("slosh-planner: answer to request {}: {e}", req.request);
            }
        }
    }
    report::write(
        &out,
        report::file::PLANNER,
        &report::PlannerReport {
            header: report::Header::this("planner"),
            plan: info,
            phases,
            replans: book.records,
        },
    )?;
    member.status(Life::Exited, 0, 0);
    Ok(())
}
