//! `slosh run SCENARIO [--mode realtime|lockstep] [--controller LAW] [--cbf FORM]
//! [--duration S] [--json] [--run NAME]`: the multi-process stack.
//!
//! Starts slosh-planner, slosh-plant, slosh-eso, slosh-controller and
//! slosh-safety as children (binaries next to this executable), every one
//! prepared off the chain's core at normal priority and placed (`--affinity`,
//! `--fifo`) once it reported READY; measures the event wake-up cost on the
//! chain's core, starts the canary, sends START, supervises the run (swaps,
//! restarts, faults: the launcher library, slosh-launch) until the plant
//! finished the move plus settle (or
//! `--duration`; with `[[moves]]`, the last phase plus settle), sends STOP,
//! collects every process' statistics and prints the result and the
//! latency table ([`report`]). Ctrl-C stops the children
//! cleanly; afterwards no iceoryx2 file of the run is left in /dev/shm.

mod args;
mod human;
pub use human::HISTOGRAMS;
pub mod profile;
mod report;

use std::path::Path;
use std::time::Instant;

use slosh_control::Law;
use slosh_launch::{parse_affinity, schedule, supervise, virtual_rig, Spec};
use slosh_node::clock::set_affinity;
use slosh_scenario::Scenario;
use slosh_wire::RunName;

use args::bin_dir;
pub use args::{parse_swap, Args, Mode, DEFAULT_FIFO};
pub use slosh_launch::rundir::swap_gains_path;
pub use slosh_launch::{live_status, rundir, Outcome};

/// The process binaries a run starts (next to `slosh`, or in `--bin-dir`).
pub const PROCESS_BINARIES: [&str; 5] = [
    "slosh-plant",
    "slosh-eso",
    "slosh-controller",
    "slosh-safety",
    "slosh-planner",
];
use report::{report, shm_leftovers};
pub use slosh_launch::{RequestTurn, RunLock};

use crate::CliError;

/// Run `slosh run`.
pub fn run(mut a: Args) -> Result<(), CliError> {
    // iceoryx2 installs its SIGINT/SIGTERM handler on first use; until then
    // a Ctrl-C during start-up killed the launcher before it could stop its
    // children. From here on it becomes exit 130 (supervise's start-up).
    let _ = slosh_node::process::interrupted_by_termination();
    if let Some(p) = &a.profile {
        profile::Profile::load(p)?.apply(&mut a);
    }
    a.canvas.canvas()?;
    if a.no_mlock {
        // Inherited by every process the launcher starts (before any
        // thread of the launcher exists).
        std::env::set_var(slosh_node::clock::NO_LOCK_ENV, "1");
    }
    if let Some(d) = a.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(CliError::Input(format!(
                "--duration: must be a positive number of seconds, got {d}"
            )));
        }
    }
    if !(a.live_grace.is_finite() && (0.0..=3600.0).contains(&a.live_grace)) {
        return Err(CliError::Input(format!(
            "--live-grace: must be 0 to 3600 seconds, got {}",
            a.live_grace
        )));
    }
    if a.hold && a.duration.is_some() {
        return Err(CliError::Input(
            "--hold: runs until stopped, not for a --duration".into(),
        ));
    }
    if a.hold && a.mode != Mode::Realtime {
        return Err(CliError::Input(
            "--hold: only in realtime mode (a lockstep run would never end)".into(),
        ));
    }
    if !(0..=99).contains(&a.fifo) {
        return Err(CliError::Input(format!(
            "--fifo: priority must be 0 (off) or 1..=99, got {}",
            a.fifo
        )));
    }
    let mut placement = parse_affinity(&a.affinity)?;
    let loaded = crate::cmd::scenario_set::load(&a.scenario, &a.set)?;
    let scenario = loaded.scenario;
    a.scenario_run = a.scenario.clone();
    a.controller = a.controller_arg.unwrap_or(scenario.controller.law);
    // With moves the planner publishes one plan per phase, each taking
    // over at its t0; a replan would replace every plan after its switch,
    // dropping the moves still to come (live requests are refused too).
    if !scenario.moves.is_empty() && !a.retarget.is_empty() {
        return Err(CliError::Input(format!(
            "--retarget: not with {}'s moves (a replan would drop the moves after it)",
            a.scenario.display()
        )));
    }
    let scheduled = schedule(&a.swap, &scenario)?;
    stages_would_start(&a, &scenario)?;
    for i in a.inject.iter().chain(&a.inject_swap) {
        slosh_scenario::Inject::parse(i).map_err(|e| CliError::Input(format!("--inject: {e}")))?;
    }
    if let Some(g) = &a.gains {
        check_gains(g, &scenario)?;
    }
    let run = match &a.run {
        Some(r) => RunName::new(r).map_err(|e| CliError::Input(format!("--run: {e}")))?,
        None => RunName::sanitize(&scenario.name, &std::process::id().to_string()),
    };
    let bins = bin_dir(&a)?;
    for name in PROCESS_BINARIES {
        // Checked before anything starts; a wrong --bin-dir or an unbuilt
        // workspace is the caller's input (exit 2).
        if !bins.join(name).is_file() {
            return Err(CliError::Input(format!(
                "{}: missing; build the workspace first (cargo build --workspace --release)",
                bins.join(name).display()
            )));
        }
    }
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| Path::new("runs").join(run.as_str()));
    // Owner-only from here on: runs/<run> and everything in it.
    slosh_node::process::owner_only();
    // The name first: a run refused as a duplicate creates nothing.
    let _lock = RunLock::take(&run)?;
    // What a killed launcher left, or someone planted, under the run's name.
    match slosh_wire::clear_run(&run) {
        Ok(0) => {}
        Ok(n) => tracing::info!("removed {n} stale iceoryx2 files of run {run}"),
        Err(e) => tracing::warn!("{e}"),
    }
    if let Some(f) = &a.record {
        // Its directory is made like --out's; a path that cannot hold a
        // file is refused before anything starts.
        let dir = f.parent().filter(|d| !d.as_os_str().is_empty());
        if let Some(d) = dir {
            slosh_outfile::prepare_dir(d).map_err(|e| CliError::Input(format!("--record {e}")))?;
        }
        if f.is_dir() {
            return Err(CliError::Input(format!(
                "--record {}: a directory, not a file",
                f.display()
            )));
        }
    }
    let flag = if a.out.is_some() { "--out " } else { "" };
    slosh_outfile::output_dir(&out).map_err(|e| CliError::Input(format!("{flag}{e}")))?;
    if !a.set.is_empty() {
        // Every process reads the scenario the overrides made, and the
        // run directory keeps it beside the figures it explains.
        let file = out.join("scenario.toml");
        slosh_outfile::not_the_input(&file, &a.scenario)
            .map_err(|e| CliError::Input(format!("--set: {e}")))?;
        slosh_outfile::write(&file, loaded.text.as_bytes())
            .map_err(|e| CliError::Failed(format!("{}: {e}", file.display())))?;
        a.scenario_run = file;
    } else if slosh_outfile::not_the_input(&out.join("scenario.toml"), &a.scenario).is_ok() {
        // An earlier --set run's scenario would be taken for this one's.
        let _ = std::fs::remove_file(out.join("scenario.toml"));
    }
    if a.record.is_none() && (a.record_in_out || a.plot.is_some()) {
        a.record = Some(out.join("flight.slog"));
    }
    // Files of an earlier run with this name (a crash) would be stale.
    for f in [
        "plant.json",
        "eso.json",
        "safety.json",
        "planner.json",
        "controller-1.json",
        "plant_rows.json",
        "recorder.json",
    ] {
        let _ = std::fs::remove_file(out.join(f));
    }
    if let Ok(rd) = std::fs::read_dir(&out) {
        for e in rd.flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            if n.starts_with("controller-") && n.ends_with(".json") {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    for i in &a.inject_drive {
        slosh_drive_sim::parse_planned(i)
            .map_err(|e| CliError::Input(format!("--inject-drive {e}")))?;
    }
    if !a.inject_drive.is_empty() && a.virtual_rig.is_none() {
        return Err(CliError::Input(
            "--inject-drive: only on a virtual rig (a profile with [virtual_rig])".into(),
        ));
    }
    // Dropped after the run (also on an error or Ctrl-C): the drive stops,
    // the link and the namespace go.
    let _rig = match &a.virtual_rig {
        Some((rig, ec)) => Some(virtual_rig::VirtualRig::up(
            rig,
            ec,
            &a.scenario_run,
            &bins,
            &out,
            &a.inject_drive,
        )?),
        None => None,
    };
    let fifo = (a.fifo > 0).then_some(a.fifo);
    // Another stack already running on this machine.
    let others: Vec<(String, Option<usize>, Option<i32>)> = live_status::running()?
        .into_iter()
        .filter(|(r, _)| *r != run)
        .filter_map(|(r, s)| s.map(|s| (r.as_str().to_string(), s.chain_cpu, s.fifo)))
        .collect();
    let movable = a.affinity == args::DEFAULT_AFFINITY;
    if let Some(note) = placement.beside_other_runs(fifo, movable, &others) {
        tracing::warn!("{note}");
    }
    if let Some(&c) = placement.cpu.get("launcher") {
        if let Err(e) = set_affinity(0, c) {
            tracing::warn!("launcher: {e}");
        }
    }

    let started = Instant::now();
    let spec = Spec {
        scenario: scenario.clone(),
        scenario_file: a.scenario_run.clone(),
        scenario_shown: a.scenario.display().to_string(),
        set_shown: crate::cmd::scenario_set::echo(&a.set),
        run: run.clone(),
        out: out.clone(),
        bins: bins.clone(),
        placement,
        fifo,
        mode: a.mode,
        controller: a.controller,
        cbf: a.cbf,
        seed: a.seed.unwrap_or(scenario.disturbance.seed),
        spin_us: a.spin_us,
        bridge: a.bridge,
        bridge_profile: a.bridge_profile.clone(),
        plant_rows: a.plant_rows,
        record: a.record.clone(),
        live: a.live.clone(),
        live_grace_s: a.live_grace,
        gains: a.gains.clone(),
        inject: a.inject.clone(),
        inject_swap: a.inject_swap.clone(),
        allow_infeasible: a.allow_infeasible,
        retarget: a.retarget.clone(),
        duration: a.duration,
        hold: a.hold,
        probe: !a.no_probe,
        scheduled,
        git_rev: env!("SLOSH_GIT_REV").into(),
    };
    // The move's progress (cycles the plant has run) on a terminal.
    let bar = slosh_progress::bar(0, "cycles", a.json || a.hold);
    let outcome = supervise(&spec, &mut |done, of| {
        bar.set_length(of);
        bar.set_position(done);
    });
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();
    // Also after a failure: a SIGKILLed child's node and segments go too.
    if let Err(e) = slosh_wire::release_run(&run) {
        tracing::warn!("{e}");
    }
    let outcome = outcome?;
    if let (Some(dir), Some(log)) = (&a.plot, &a.record) {
        plot_note(log, dir, &a.canvas);
    }
    // A `slosh swap` client still waiting when the run ended lets go of
    // the run's files within its next poll: give it that long.
    let mut leftovers = shm_leftovers(&run);
    let t_left = Instant::now();
    while !leftovers.is_empty() && t_left.elapsed() < std::time::Duration::from_secs(1) {
        std::thread::sleep(std::time::Duration::from_millis(50));
        let _ = slosh_wire::release_run(&run);
        leftovers = shm_leftovers(&run);
    }
    report(&a, &scenario, &run, &out, outcome, leftovers, wall_s)
}

/// Draw the figures of `log` into `dir`; the outcome on one stderr line
/// (the run's own result and exit code stay what the run decided).
pub fn plot_note(log: &Path, dir: &Path, canvas: &crate::cmd::plot::CanvasArgs) {
    let figures = canvas
        .canvas()
        .and_then(|c| crate::cmd::plot::figures_of_logs(&[(log, None)], dir, &c));
    match figures {
        Ok(files) => tracing::info!("{} figures in {}", files.len(), dir.display()),
        Err(e) => tracing::warn!("--plot: {e}"),
    }
}

/// Read a gains file and build every law with it, so bad values are
/// refused before anything starts (`path: controller.law.field: reason`).
pub fn check_gains(path: &Path, scenario: &Scenario) -> Result<(), CliError> {
    let c = slosh_scenario::Controllers::load(path).map_err(|e| CliError::Input(e.to_string()))?;
    let mut s = scenario.clone();
    s.controller = c;
    let params =
        slosh_model::Params::from_config(&s.model).map_err(|e| CliError::Input(e.to_string()))?;
    for law in Law::ALL {
        slosh_control::make_controller(law, &s, &params)
            .map_err(|e| CliError::Input(format!("{}: {e}", path.display())))?;
    }
    Ok(())
}

/// Build every stage the processes will build (observer, safety filter,
/// each law of the run and its scheduled swaps) and refuse the run if one
/// refuses its settings. Before, the launcher started every process and
/// one of them then exited 2 (`cbf.c_eps = 0`, an LMPC horizon over 100,
/// a negative LQR weight); the checks stay defined once, in the stages.
fn stages_would_start(a: &Args, scenario: &Scenario) -> Result<(), CliError> {
    use slosh_control::stage::Phase;
    use slosh_control::stages::{make_eso, make_gate, make_stage};
    let bad =
        |e: slosh_control::ControlError| CliError::Input(format!("{}: {e}", a.scenario.display()));
    make_eso(scenario).map_err(bad)?;
    make_gate(scenario, a.cbf, a.mode == Mode::Realtime).map_err(bad)?;
    let laws = std::iter::once(a.controller).chain(a.swap.iter().map(|(law, _)| *law));
    for law in laws {
        make_stage(scenario, law, 1, Phase::Active).map_err(bad)?;
    }
    Ok(())
}
