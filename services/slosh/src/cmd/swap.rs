//! `slosh swap --run NAME --to LAW [--gains FILE]`: live controller swap in
//! a running stack, through the launcher's control plane (iceoryx2).
//!
//! Sends a SWAP_REQUEST Control sample to the launcher of run NAME; the
//! launcher starts a controller of LAW in shadow under a new id and answers
//! with that id (Status SWAP_STARTED); the safety filter switches after the
//! warm-up (Status SWITCHED, with the cycle and |Δu|) or refuses (Status
//! SWAP_REFUSED, the old controller stays). This command waits for the
//! outcome and prints it.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use serde_json::json;
use slosh_control::Law;
use slosh_node::clock::now_ns;
use slosh_wire::{
    control_kind, Control, ProcessKind, Reply, RunName, Said, Stack, StageEvent, Status,
};

use super::run::{check_gains, live_status, rundir, swap_gains_path, RequestTurn, RunLock};
use super::seconds;
use crate::CliError;

/// Arguments of `slosh swap`.
#[derive(clap::Args)]
pub struct Args {
    /// Run name of the running `slosh run` (its --run).
    #[arg(long)]
    pub run: String,
    /// Law to swap to: tsmc, smc, lqr or lmpc.
    #[arg(long, value_parser = crate::cmd::values::law())]
    pub to: Law,
    /// Gains TOML for the new controller ([tsmc], [smc], ... tables).
    #[arg(long)]
    pub gains: Option<PathBuf>,
    /// Give up waiting for the outcome after this many seconds.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Run `slosh swap`.
pub fn run(a: Args) -> Result<(), CliError> {
    let run = RunName::new(&a.run).map_err(|e| CliError::Input(format!("--run: {e}")))?;
    seconds::check("--timeout", a.timeout, seconds::MAX_TIMEOUT_S)?;
    if let Some(g) = &a.gains {
        check_swap_gains(g)?;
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
    let stack = Stack::join(&run, &format!("swap-{}", std::process::id())).map_err(wire)?;
    let status = stack.subscriber::<Status>().map_err(wire)?;
    let control = stack.publisher::<Control>().map_err(wire)?;
    // A request id no other tool uses.
    let seq = ((std::process::id() as u64) << 32) | (now_ns() & 0xffff_ffff);
    let gains_file = match &a.gains {
        Some(g) => {
            use std::io::Write;
            let text = std::fs::read(g)
                .map_err(|e| CliError::Input(format!("--gains {}: {e}", g.display())))?;
            let path = swap_gains_path(&run, seq)?;
            rundir::open_private(&path, true)?
                .write_all(&text)
                .map_err(|e| CliError::Failed(format!("{}: {e}", path.display())))?;
            Some(path)
        }
        None => None,
    };
    control
        .send(Control {
            seq,
            stamp_ns: now_ns(),
            kind: control_kind::SWAP_REQUEST,
            target: ProcessKind::Launcher as u32,
            arg: a.to.code() as u64,
            arg_ns: 0,
            arg_f64: 0.0,
        })
        .map_err(|e| CliError::Failed(format!("swap request: {e}")))?;
    let limit = Duration::from_secs_f64(a.timeout);
    let mut id: Option<u32> = None;
    let result = loop {
        let mut done = None;
        while let Some(s) = status.next() {
            let Some(said) = s.said() else { continue };
            match (id, said) {
                (None, Said::Reply(Reply::SwapStarted { request, id: new })) if request == seq => {
                    if new == 0 {
                        done = Some(Err(CliError::Failed(
                            "the launcher could not start the controller".into(),
                        )));
                        break;
                    }
                    id = Some(new);
                }
                (
                    Some(i),
                    Said::Event(StageEvent::Switched {
                        from,
                        to,
                        du,
                        cycle,
                    }),
                ) if to == i => {
                    done = Some(Ok(json!({
                        "schema": 1, "violations": [],
                        "run": run.as_str(), "to": a.to.name(), "id": i, "outcome": "switched",
                        "cycle": cycle, "from_id": from, "du": du,
                    })));
                    break;
                }
                (
                    Some(i),
                    Said::Reply(Reply::SwapAborted {
                        id: gone,
                        active,
                        cycle,
                    }),
                ) if gone == i => {
                    let text = format!(
                        "swap to {} aborted: {}; controller {active} stays active",
                        a.to.name(),
                        abort_reason(&run, i),
                    );
                    done = Some(Ok(json!({
                        "schema": 1, "violations": [{"kind": "swap_aborted", "text": text}],
                        "run": run.as_str(), "to": a.to.name(), "id": i, "outcome": "aborted",
                        "cycle": cycle, "active_id": active,
                    })));
                    break;
                }
                // The safety filter also refuses a shadow whose process died:
                // the launcher's abort, sent first, says why.
                (Some(i), Said::Event(StageEvent::SwapRefused { to, active, cycle }))
                    if to == i && done.is_none() =>
                {
                    let text = format!(
                        "swap to {} refused by the safety filter: controller {active} stays active",
                        a.to.name(),
                    );
                    done = Some(Ok(json!({
                        "schema": 1, "violations": [{"kind": "swap_refused", "text": text}],
                        "run": run.as_str(), "to": a.to.name(), "id": i, "outcome": "refused",
                        "cycle": cycle, "active_id": active,
                    })));
                }
                _ => {}
            }
        }
        if let Some(d) = done {
            break d;
        }
        // The run ended (its launcher released the lock) while we waited.
        if !RunLock::is_held(&run) {
            break Err(CliError::Failed(format!(
                "run '{}' ended before the swap finished",
                run.as_str()
            )));
        }
        if t0.elapsed() > limit {
            break Err(CliError::Failed(format!(
                "no answer within {} s ({})",
                a.timeout,
                if id.is_some() {
                    "the new controller is still warming up"
                } else {
                    "is the launcher of this run alive?"
                }
            )));
        }
        if stack.node().wait(Duration::from_millis(10)).is_err() {
            break Err(CliError::Interrupted("before an answer came".into()));
        }
    };
    if let Some(p) = gains_file {
        let _ = std::fs::remove_file(p);
    }
    let v = result?;
    if a.json {
        println!("{v}");
    } else if v["outcome"] == "switched" {
        println!(
            "swapped to {} (controller {}) at cycle {}, |du| {:.4} m/s²",
            a.to.name(),
            v["id"],
            v["cycle"],
            v["du"].as_f64().unwrap_or(f64::NAN)
        );
    } else if v["outcome"] == "aborted" {
        println!("{}", v["violations"][0]["text"].as_str().unwrap_or(""));
    } else {
        println!(
            "swap to {} (controller {}) refused at cycle {}: controller {} stays active",
            a.to.name(),
            v["id"],
            v["cycle"],
            v["active_id"]
        );
    }
    // Refused: done, the loop goes on with the old controller, but what
    // was asked did not happen (exit 3, like a broken limit).
    match v["violations"][0]["text"].as_str() {
        None => Ok(()),
        Some(why) => Err(CliError::Violated(why.into())),
    }
}

/// Why the launcher aborted swap `id`: its alarm, as the run's status file
/// shows it (rewritten every 250 ms, so waited for briefly).
fn abort_reason(run: &RunName, id: u32) -> String {
    let mention = format!("controller {id} (");
    let until = Instant::now() + Duration::from_millis(600);
    while Instant::now() < until {
        if let Some(text) = live_status::read(run)
            .and_then(|s| s.last_alarm)
            .filter(|t| t.contains(&mention))
        {
            return text.trim_end_matches(": swap aborted").to_string();
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    format!("controller {id} exited before it switched")
}

/// The file's gains checked as `slosh run --gains` checks them
/// ([`check_gains`]), so a value the shadow would refuse (negative, NaN) is
/// refused here with the field. The running scenario is not known to this
/// tool: the laws are built on Table 4.1's model, which only LQR/LMPC's
/// Riccati step reads.
fn check_swap_gains(path: &std::path::Path) -> Result<(), CliError> {
    let table41 = slosh_scenario::Scenario::from_toml(
        "start = { x = 0.0, y = 0.0 }\ngoal = { x = 1.0, y = 0.0 }\n",
        "(Table 4.1 defaults)",
    )
    .map_err(|e| CliError::Failed(e.to_string()))?;
    check_gains(path, &table41).map_err(|e| match e {
        CliError::Input(m) => CliError::Input(format!("--gains {m}")),
        other => other,
    })
}
