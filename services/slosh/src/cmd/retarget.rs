//! `slosh retarget --run NAME --goal X,Y [--obstacle …] [--lead S]`: replan a
//! running stack to a new goal while the container moves;
//! `slosh retarget --run NAME --cancel`: drop the replans still pending.
//!
//! Sends a REQUEST on the run's Replan service; the planner plans from the
//! reference state at t_s = the loop's time + lead (moved to the old plan's
//! next break), publishes the new plan if it is ready 20 ms before t_s, and
//! answers ACCEPTED (t_s, the new arrival) or REFUSED (why; the old plan
//! goes on, exit 3). A request while another replan is pending is planned
//! from the plan in force at its own switch: one switching first replaces
//! the pending one. This command waits for the answer and prints it.

use std::time::{Duration, Instant};

use serde_json::json;
use slosh_node::clock::now_ns;
use slosh_plan::replan::{parse_obstacle, parse_point};
use slosh_scenario::Obstacle;
use slosh_wire::{replan_kind, ReplanMsg, RunName, Stack, MAX_REPLAN_OBSTACLES};

use super::run::{live_status, RequestTurn, RunLock};
use super::seconds;
use crate::CliError;

/// Arguments of `slosh retarget`.
#[derive(clap::Args)]
pub struct Args {
    /// Run name of the running `slosh run` (its --run).
    #[arg(long)]
    pub run: String,
    /// New goal of the container, X,Y (m).
    #[arg(long, value_parser = clap::builder::ValueParser::new(parse_point),
          required_unless_present = "cancel")]
    pub goal: Option<[f64; 2]>,
    /// Drop the replans whose switch is still ahead (the plan in force goes
    /// on); refused if none is pending.
    #[arg(long, conflicts_with_all = ["goal", "obstacles", "lead"])]
    pub cancel: bool,
    /// Obstacle to add (m): rect:x_min,x_max,y_min,y_max or circle:cx,cy,r,
    /// values in that order or named as in the scenario
    /// (circle:cx=0.4,cy=0.1,r=0.05); repeatable (at most 8).
    #[arg(long = "obstacle", value_parser = clap::builder::ValueParser::new(parse_obstacle))]
    pub obstacles: Vec<Obstacle>,
    /// Switch this many seconds after the loop's time at the request
    /// (default: the scenario's planner.replan_lead_s).
    #[arg(long)]
    pub lead: Option<f64>,
    /// Give up waiting for the answer after this many seconds.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Run `slosh retarget`.
pub fn run(a: Args) -> Result<(), CliError> {
    let run = RunName::new(&a.run).map_err(|e| CliError::Input(format!("--run: {e}")))?;
    seconds::check("--timeout", a.timeout, seconds::MAX_TIMEOUT_S)?;
    if let Some(lead) = a.lead {
        seconds::check("--lead", lead, seconds::MAX_LEAD_S)?;
    }
    if a.obstacles.len() > MAX_REPLAN_OBSTACLES {
        return Err(CliError::Input(format!(
            "--obstacle: at most {MAX_REPLAN_OBSTACLES} per request, got {}",
            a.obstacles.len()
        )));
    }
    // Waiting for the run to start, and for our turn (one request at a
    // time per run), counts against --timeout.
    let t0 = Instant::now();
    live_status::wait_running(&run, Duration::from_secs_f64(a.timeout))?;
    let _turn = RequestTurn::wait(
        &run,
        Duration::from_secs_f64(a.timeout).saturating_sub(t0.elapsed()),
    )?;
    let wire = |e: slosh_wire::WireError| CliError::Failed(e.to_string());
    let stack = Stack::join(&run, &format!("retarget-{}", std::process::id())).map_err(wire)?;
    let answers = stack.subscriber::<ReplanMsg>().map_err(wire)?;
    let requests = stack.publisher::<ReplanMsg>().map_err(wire)?;
    // A request id no other tool uses.
    let id = ((std::process::id() as u64) << 32) | (now_ns() & 0xffff_ffff);
    let req = match a.goal {
        Some(goal) => ReplanMsg::request(id, goal, &a.obstacles, a.lead.unwrap_or(0.0))
            .map_err(|e| CliError::Input(format!("--obstacle: {e}")))?,
        None => ReplanMsg::cancel(id),
    };
    let sent = now_ns();
    let req = ReplanMsg {
        stamp_ns: sent,
        ..req
    };
    let send = |m: &ReplanMsg| {
        requests
            .send(*m)
            .map_err(|e| CliError::Failed(format!("replan request: {e}")))
    };
    send(&req)?;
    let limit = Duration::from_secs_f64(a.timeout);
    let mut last_send = Instant::now();
    let answer = loop {
        // A planner still starting has no subscriber yet (the sample is
        // lost): send again until answered; it answers an id once.
        if last_send.elapsed() > Duration::from_millis(250) {
            send(&req)?;
            last_send = Instant::now();
        }
        if let Some(m) = std::iter::from_fn(|| answers.next()).find(|m| {
            m.request == id && matches!(m.kind, replan_kind::ACCEPTED | replan_kind::REFUSED)
        }) {
            break m;
        }
        if !RunLock::is_held(&run) {
            return Err(CliError::Failed(format!(
                "run '{}' ended before the planner answered",
                run.as_str()
            )));
        }
        if t0.elapsed() > limit {
            return Err(CliError::Failed(format!(
                "no answer within {} s (is the planner of this run alive?)",
                a.timeout
            )));
        }
        if stack.node().wait(Duration::from_millis(5)).is_err() {
            return Err(CliError::Interrupted("before an answer came".into()));
        }
    };
    let latency_ms = now_ns().saturating_sub(sent) as f64 * 1e-6;
    let accepted = answer.kind == replan_kind::ACCEPTED;
    let asked = match a.goal {
        Some(g) => format!("replan to ({}, {})", g[0], g[1]),
        None => "cancel".to_string(),
    };
    let text = format!("{asked} refused: {}", answer.reason());
    let v = json!({
        "schema": 1,
        "violations": if accepted { json!([]) } else { json!([{"kind": "replan", "text": text}]) },
        "run": run.as_str(),
        "cancel": a.cancel,
        "goal": a.goal.unwrap_or(answer.goal),
        "obstacles_added": a.obstacles.len(),
        "accepted": accepted,
        "reason": answer.reason(),
        "t_s": accepted.then_some(answer.t_s),
        "switch_cycle": accepted.then_some(answer.switch_cycle),
        "t_end": accepted.then_some(answer.t_end),
        "solve_ms": answer.solve_ms,
        "latency_ms": latency_ms,
    });
    if a.json {
        println!("{v}");
    } else if accepted && a.cancel {
        println!(
            "cancelled the replan switching at {:.3} s: the plan to ({}, {}) goes on, arrival {:.3} s; answered in {:.0} ms",
            answer.t_s, answer.goal[0], answer.goal[1], answer.t_end, latency_ms
        );
    } else if accepted {
        println!(
            "replanned to ({}, {}): switch at {:.3} s (cycle {}), arrival {:.3} s; planned in {:.0} ms, answered in {:.0} ms",
            answer.goal[0], answer.goal[1], answer.t_s, answer.switch_cycle, answer.t_end, answer.solve_ms, latency_ms
        );
    } else {
        println!("{text}");
    }
    if accepted {
        Ok(())
    } else {
        Err(CliError::Violated(text))
    }
}
