//! `slosh run SCENARIO [--mode realtime|lockstep] [--controller LAW] [--cbf FORM]
//! [--duration S] [--json] [--run NAME]`: the multi-process stack.
//!
//! Starts slosh-planner, slosh-plant, slosh-eso, slosh-controller and
//! slosh-safety as children (binaries next to this executable), places them
//! (`--affinity`, `--fifo`), waits until each reported READY, measures the
//! event wake-up floor on the chain's core, starts the canary, sends START,
//! waits for the plant to finish the move plus settle (or `--duration`),
//! sends STOP, collects every process' statistics from the run directory and
//! prints the result and the latency table. Ctrl-C stops the children
//! cleanly; afterwards no iceoryx2 file of the run is left in /dev/shm.

mod canary;
mod probe;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Proc, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use serde_json::{json, Value};
use slosh_control::sim::run_steps;
use slosh_control::{CbfForm, Law};
use slosh_model::Reference;
use slosh_scenario::Scenario;
use slosh_wire::clock::{cpus, now_ns, set_affinity, set_fifo};
use slosh_wire::stats::{table_header, table_row, Latency, Summary};
use slosh_wire::{
    control_kind, status_state, Control, Member, ProcessKind, RunName, Status, Sub,
    TrajectorySample,
};

use crate::CliError;

/// The placement measured best on the 2-core machine (README, "Latency"):
/// the whole chain and the canary on CPU 1 (a wake-up on the same core
/// costs a few µs, across cores tens), planner and launcher on CPU 0.
pub const DEFAULT_AFFINITY: &str =
    "plant=1,eso=1,controller=1,safety=1,canary=1,planner=0,launcher=0";
/// Default SCHED_FIFO priority of the chain and the canary (0 = off): it
/// removed every stack-attributed miss in the measurements; where it is not
/// permitted the run goes on and says so.
pub const DEFAULT_FIFO: i32 = 50;

/// Loop mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// The plant paces the loop with absolute-deadline sleeps.
    Realtime,
    /// The plant advances when Actuation{k} arrived (deterministic).
    Lockstep,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        }
    }
}

/// Arguments of `slosh run`.
#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
    /// realtime (paced by the plant's clock) or lockstep (as fast as possible).
    #[arg(long, value_enum, default_value_t = Mode::Realtime)]
    pub mode: Mode,
    /// Tracking law: tsmc, smc, lqr or lmpc.
    #[arg(long, default_value = "tsmc", value_parser = clap::builder::ValueParser::new(parse_law))]
    pub controller: Law,
    /// CBF safety filter: closed-form (3.68)-(3.70) or qp (3.67); none if absent.
    #[arg(long, value_parser = clap::builder::ValueParser::new(parse_cbf))]
    pub cbf: Option<CbfForm>,
    /// Run for this many seconds of plan time instead of the move plus loop.settle_s.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Print exactly one JSON object instead of the summary and tables.
    #[arg(long)]
    pub json: bool,
    /// Run name: services slosh/<run>/..., files runs/<run>/ (default: scenario name and pid).
    #[arg(long)]
    pub run: Option<String>,
    /// Disturbance seed (default: the scenario's disturbance.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Directory for the statistics (default runs/<run>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// CPU per process, e.g. "plant=1,eso=1,controller=1,safety=1,canary=1,planner=0,launcher=0";
    /// "none" leaves placement to the kernel.
    #[arg(long, default_value = DEFAULT_AFFINITY)]
    pub affinity: String,
    /// SCHED_FIFO priority (1-99) for plant, eso, controller, safety and the canary; 0 = off.
    #[arg(long, default_value_t = DEFAULT_FIFO)]
    pub fifo: i32,
    /// Plant: sleep to this many µs before each deadline, then spin (0 = sleep only).
    #[arg(long, default_value_t = 0)]
    pub spin_us: u64,
    /// Write every cycle of the plant to <out>/plant_rows.json.
    #[arg(long)]
    pub record: bool,
    /// Skip the wake-up probe (the floor is then not reported).
    #[arg(long)]
    pub no_probe: bool,
    /// Directory holding the slosh-* process binaries (default: next to slosh).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Live swap at a plan time: LAW@SECONDS (repeatable, in order), e.g.
    /// `--swap lmpc@3 --swap smc@6`; the same as `slosh swap` from outside.
    #[arg(long = "swap", value_parser = clap::builder::ValueParser::new(parse_swap))]
    pub swap: Vec<(Law, f64)>,
    /// Gains TOML for the controllers started by swaps ([tsmc], [smc], ... tables).
    #[arg(long)]
    pub gains: Option<PathBuf>,
    /// Fault injection into the first controller: KIND@CYCLE[+N] (KIND: nan,
    /// huge, stale, silent); repeatable.
    #[arg(long = "inject")]
    pub inject: Vec<String>,
}

fn parse_swap(s: &str) -> Result<(Law, f64), String> {
    let (law, at) = s
        .split_once('@')
        .ok_or_else(|| format!("'{s}' is not LAW@SECONDS"))?;
    let law: Law = law.parse()?;
    let t: f64 = at
        .parse()
        .map_err(|_| format!("time '{at}' of '{s}' is not a number"))?;
    if !(t.is_finite() && t >= 0.0) {
        return Err(format!("time '{at}' of '{s}' must be >= 0"));
    }
    Ok((law, t))
}

/// The launcher's lock on a run name: a second launcher of the same run is
/// refused. flock(2) is released by the kernel when the holder dies, even
/// by SIGKILL, so a crash never blocks the next run. The holder removes the
/// file when it is done; a taker checks that the file it locked is still the
/// one at the path (else a finishing holder unlinked it, and it retries).
pub struct RunLock {
    file: std::fs::File,
    path: PathBuf,
}

impl RunLock {
    /// Take the lock of `run` or fail with a one-line reason.
    pub fn take(run: &RunName) -> Result<Self, CliError> {
        use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
        use std::os::unix::io::AsRawFd;
        let path = std::env::temp_dir().join(format!("slosh-run-{}.lock", run.as_str()));
        loop {
            let file = std::fs::OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .mode(0o600)
                .open(&path)
                .map_err(|e| CliError::Failed(format!("{}: {e}", path.display())))?;
            // SAFETY: plain syscall on an fd we own.
            if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
                return Err(CliError::Input(format!(
                    "run '{}' is already running (another launcher holds {}); pick another --run name",
                    run.as_str(),
                    path.display()
                )));
            }
            let same = match (file.metadata(), std::fs::metadata(&path)) {
                (Ok(a), Ok(b)) => a.ino() == b.ino() && a.dev() == b.dev(),
                _ => false,
            };
            if same {
                return Ok(Self { file, path });
            }
        }
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // Unlink while still holding the lock, then the fd closes and unlocks.
        let _ = std::fs::remove_file(&self.path);
        let _ = &self.file;
    }
}

fn parse_law(s: &str) -> Result<Law, String> {
    s.parse()
}

fn parse_cbf(s: &str) -> Result<CbfForm, String> {
    s.parse()
}

/// Where each process goes.
#[derive(Debug, Clone, Default)]
struct Placement {
    cpu: BTreeMap<String, usize>,
}

const PLACEABLE: [&str; 7] = [
    "plant",
    "eso",
    "controller",
    "safety",
    "planner",
    "canary",
    "launcher",
];
const CHAIN: [&str; 4] = ["plant", "eso", "controller", "safety"];

fn parse_affinity(s: &str) -> Result<Placement, CliError> {
    let mut p = Placement::default();
    let n = cpus();
    // The default needs two CPUs; on one, leave placement to the kernel.
    if s.trim().is_empty() || s == "none" || (s == DEFAULT_AFFINITY && n < 2) {
        return Ok(p);
    }
    for item in s.split(',') {
        let (k, v) = item
            .split_once('=')
            .ok_or_else(|| CliError::Input(format!("--affinity: '{item}' is not NAME=CPU")))?;
        let k = k.trim();
        if !PLACEABLE.contains(&k) {
            return Err(CliError::Input(format!(
                "--affinity: unknown process '{k}', expected one of {}",
                PLACEABLE.join(", ")
            )));
        }
        let cpu: usize = v.trim().parse().map_err(|_| {
            CliError::Input(format!("--affinity: CPU '{v}' of {k} is not a number"))
        })?;
        if cpu >= n {
            return Err(CliError::Input(format!(
                "--affinity: CPU {cpu} of {k} does not exist (this machine has {n})"
            )));
        }
        p.cpu.insert(k.to_string(), cpu);
    }
    Ok(p)
}

struct Spawned {
    name: &'static str,
    child: Child,
    placement_errors: Vec<String>,
    /// Controller id (controllers), else 0.
    id: u32,
    /// Exited during the run (a fault): excluded from the final exit check.
    faulted: bool,
    /// Exit code once reaped mid-run.
    exited: Option<Option<i32>>,
}

fn bin_dir(a: &Args) -> Result<PathBuf, CliError> {
    if let Some(d) = &a.bin_dir {
        return Ok(d.clone());
    }
    let exe = std::env::current_exe()
        .map_err(|e| CliError::Failed(format!("cannot locate the slosh executable: {e}")))?;
    Ok(exe
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(".")))
}

/// Run `slosh run`.
pub fn run(a: Args) -> Result<(), CliError> {
    if let Some(d) = a.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(CliError::Input(format!(
                "--duration: must be a positive number of seconds, got {d}"
            )));
        }
    }
    if !(0..=99).contains(&a.fifo) {
        return Err(CliError::Input(format!(
            "--fifo: priority must be 0 (off) or 1..=99, got {}",
            a.fifo
        )));
    }
    let placement = parse_affinity(&a.affinity)?;
    let scenario = Scenario::load(&a.scenario).map_err(|e| CliError::Input(e.to_string()))?;
    let run = match &a.run {
        Some(r) => RunName::new(r).map_err(|e| CliError::Input(format!("--run: {e}")))?,
        None => RunName::sanitize(&scenario.name, &std::process::id().to_string()),
    };
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| Path::new("runs").join(run.as_str()));
    std::fs::create_dir_all(&out)
        .map_err(|e| CliError::Input(format!("{}: {e}", out.display())))?;
    let _lock = RunLock::take(&run)?;
    slosh_wire::process::owner_only();
    let bins = bin_dir(&a)?;
    for name in [
        "slosh-plant",
        "slosh-eso",
        "slosh-controller",
        "slosh-safety",
        "slosh-planner",
    ] {
        if !bins.join(name).is_file() {
            return Err(CliError::Failed(format!(
                "{}: missing; build the workspace first (cargo build --workspace --release)",
                bins.join(name).display()
            )));
        }
    }
    // Files of an earlier run with this name (a crash) would be stale.
    for f in [
        "plant.json",
        "eso.json",
        "safety.json",
        "planner.json",
        "controller-1.json",
        "plant_rows.json",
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
    let fifo = (a.fifo > 0).then_some(a.fifo);
    if let Some(&c) = placement.cpu.get("launcher") {
        if let Err(e) = set_affinity(0, c) {
            eprintln!("slosh run: launcher: {e}");
        }
    }

    let started = Instant::now();
    let outcome = supervise(&a, &scenario, &run, &out, &bins, &placement, fifo);
    let wall_s = started.elapsed().as_secs_f64();
    // Also after a failure: a SIGKILLed child's node and segments go too.
    if let Err(e) = slosh_wire::release_run(&run) {
        eprintln!("slosh run: {e}");
    }
    let outcome = outcome?;
    let leftovers = shm_leftovers(&run);
    report(&a, &run, &out, outcome, leftovers, wall_s)
}

/// What the supervised run produced, before reading the files.
struct Outcome {
    processes: Vec<(String, u32, Option<i32>)>,
    /// Law of every controller id started.
    laws: BTreeMap<u32, Law>,
    /// The launcher's own alarms (process exits, policy actions).
    alarms: Vec<Value>,
    /// Health of every process (heartbeats, last state, exit).
    health: Value,
    placement: Value,
    canary: Option<canary::CanaryLog>,
    probe: Option<Summary>,
    probe_error: Option<String>,
    period_ns: u64,
    interrupted: bool,
}

fn spawn(
    bins: &Path,
    name: &'static str,
    kind: ProcessKind,
    args: &[String],
    placement: &Placement,
    fifo: Option<i32>,
) -> Result<Spawned, CliError> {
    use std::os::unix::process::CommandExt;
    let exe = bins.join(format!("slosh-{name}"));
    let mut cmd = Proc::new(&exe);
    // SAFETY: prctl is async-signal-safe; it only sets a flag of the child.
    // The child gets SIGTERM (a clean stop) if the launcher dies, even by
    // SIGKILL, so no orphan keeps the run's services (or the one Actuation
    // publisher slot) busy.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    let child = cmd
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|e| CliError::Failed(format!("cannot start {}: {e}", exe.display())))?;
    let pid = child.id() as i32;
    let mut errors = Vec::new();
    if let Some(&c) = placement.cpu.get(name) {
        if let Err(e) = set_affinity(pid, c) {
            errors.push(e);
        }
    }
    if CHAIN.contains(&name) {
        if let Some(p) = fifo {
            if let Err(e) = set_fifo(pid, p) {
                errors.push(e);
            }
        }
    }
    let _ = kind;
    Ok(Spawned {
        name,
        child,
        placement_errors: errors,
        id: 0,
        faulted: false,
        exited: None,
    })
}

fn stop_all(member: &Member, control: &slosh_wire::Pub<Control>, seq: &mut u64) {
    *seq += 1;
    let _ = control.send(Control {
        seq: *seq,
        stamp_ns: now_ns(),
        kind: control_kind::STOP,
        ..Default::default()
    });
    let _ = member;
}

fn reap(children: &mut [Spawned], timeout: Duration) -> Vec<(String, u32, Option<i32>)> {
    let t0 = Instant::now();
    let mut codes: Vec<Option<Option<i32>>> = vec![None; children.len()];
    let mut termed = false;
    loop {
        for (i, c) in children.iter_mut().enumerate() {
            if codes[i].is_none() {
                if let Some(code) = c.exited {
                    codes[i] = Some(code);
                } else if let Ok(Some(st)) = c.child.try_wait() {
                    codes[i] = Some(st.code());
                }
            }
        }
        if codes.iter().all(Option::is_some) || t0.elapsed() > timeout {
            break;
        }
        // A process started just before STOP (a late swap) may have missed
        // it: SIGTERM is a termination request iceoryx2 turns into a clean
        // stop.
        if !termed && t0.elapsed() > timeout / 2 {
            termed = true;
            for (i, c) in children.iter().enumerate() {
                if codes[i].is_none() {
                    // SAFETY: kill(2) of our own child.
                    unsafe { libc::kill(c.child.id() as i32, libc::SIGTERM) };
                }
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    for (i, c) in children.iter_mut().enumerate() {
        if codes[i].is_none() {
            eprintln!("slosh run: {} did not stop, killing it", c.name);
            let _ = c.child.kill();
            codes[i] = Some(c.child.wait().ok().and_then(|s| s.code()));
        }
    }
    children
        .iter()
        .zip(codes)
        .map(|(c, code)| (c.name.to_string(), c.child.id(), code.flatten()))
        .collect()
}

fn supervise(
    a: &Args,
    scenario: &Scenario,
    run: &RunName,
    out: &Path,
    bins: &Path,
    placement: &Placement,
    fifo: Option<i32>,
) -> Result<Outcome, CliError> {
    let wire = |e: slosh_wire::WireError| CliError::Failed(e.to_string());
    // The launcher holds every service for the whole run, so the processes
    // can come and go (a swap) without the services disappearing.
    let member = Member::join(run, ProcessKind::Launcher, 0).map_err(wire)?;
    let _services = member.stack().open_all().map_err(wire)?;
    let status: Sub<Status> = member.stack().subscriber::<Status>().map_err(wire)?;
    let control = member.stack().publisher::<Control>().map_err(wire)?;
    let traj_sub = member
        .stack()
        .subscriber_quiet::<TrajectorySample>()
        .map_err(wire)?;
    let mut control_seq = 0u64;

    let common = |extra: &[&str]| -> Vec<String> {
        let mut v = vec![
            "--run".to_string(),
            run.as_str().to_string(),
            "--scenario".to_string(),
            a.scenario.display().to_string(),
            "--out".to_string(),
            out.display().to_string(),
        ];
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let mode = a.mode.name();
    let seed = a.seed.unwrap_or(scenario.disturbance.seed).to_string();
    let spin = a.spin_us.to_string();
    let cbf = a.cbf.map(|c| c.name()).unwrap_or("none");
    let law = a.controller.name();
    let mut plant_args = vec!["--mode", mode, "--seed", &seed, "--spin-us", &spin];
    let mut ctrl_args = vec!["--law", law, "--id", "1"];
    for i in &a.inject {
        ctrl_args.push("--inject");
        ctrl_args.push(i);
    }
    if a.record {
        plant_args.push("--record");
    }
    let plan: [(&'static str, ProcessKind, Vec<String>); 5] = [
        ("planner", ProcessKind::Planner, common(&[])),
        ("plant", ProcessKind::Plant, common(&plant_args)),
        ("eso", ProcessKind::Eso, common(&[])),
        ("controller", ProcessKind::Controller, common(&ctrl_args)),
        (
            "safety",
            ProcessKind::Safety,
            common(&["--cbf", cbf, "--active", "1", "--mode", mode]),
        ),
    ];
    let mut children: Vec<Spawned> = Vec::new();
    for (name, kind, args) in plan.iter() {
        match spawn(bins, name, *kind, args, placement, fifo) {
            Ok(mut s) => {
                if *kind == ProcessKind::Controller {
                    s.id = 1;
                }
                children.push(s)
            }
            Err(e) => {
                stop_all(&member, &control, &mut control_seq);
                reap(&mut children, Duration::from_secs(3));
                return Err(e);
            }
        }
    }
    let placement_json: Value = children
        .iter()
        .map(|c| {
            (
                c.name.to_string(),
                json!({
                    "pid": c.child.id(),
                    "cpu": placement.cpu.get(c.name),
                    "fifo": if CHAIN.contains(&c.name) { fifo } else { None },
                    "errors": c.placement_errors,
                }),
            )
        })
        .collect::<serde_json::Map<_, _>>()
        .into();
    for c in &children {
        for e in &c.placement_errors {
            eprintln!("slosh run: placement of {} not applied: {e}", c.name);
        }
    }

    // Wait until every process reported READY (the planner after planning).
    // A child that refused its input (exit 2) makes the whole run an input error.
    let fail_early = |children: &mut Vec<Spawned>, control_seq: &mut u64, msg: String| {
        stop_all(&member, &control, control_seq);
        reap(children, Duration::from_secs(3));
        if msg.contains("(exit code 2)") {
            Err(CliError::Input(msg))
        } else {
            Err(CliError::Failed(msg))
        }
    };
    let mut ready: Vec<bool> = vec![false; children.len()];
    let t_ready = Instant::now();
    while !ready.iter().all(|r| *r) {
        while let Some(s) = status.next() {
            if s.state == status_state::READY {
                if let Some(i) = children.iter().position(|c| c.child.id() == s.pid) {
                    ready[i] = true;
                }
            }
        }
        for c in children.iter_mut() {
            if let Ok(Some(st)) = c.child.try_wait() {
                let msg = format!(
                    "{} exited during startup ({}); see its message above",
                    c.name,
                    st.code()
                        .map(|c| format!("exit code {c}"))
                        .unwrap_or_else(|| "killed".into())
                );
                return fail_early(&mut children, &mut control_seq, msg);
            }
        }
        if member
            .stack()
            .node()
            .wait(Duration::from_millis(5))
            .is_err()
        {
            return fail_early(
                &mut children,
                &mut control_seq,
                "interrupted during startup".into(),
            );
        }
        if t_ready.elapsed() > Duration::from_secs(300) {
            let missing: Vec<_> = children
                .iter()
                .zip(&ready)
                .filter(|(_, r)| !**r)
                .map(|(c, _)| c.name)
                .collect();
            return fail_early(
                &mut children,
                &mut control_seq,
                format!("not ready after 300 s: {}", missing.join(", ")),
            );
        }
    }
    status.clear_events();
    let traj = loop {
        if let Some(t) = traj_sub.next_in_place() {
            break t;
        }
        if t_ready.elapsed() > Duration::from_secs(310) {
            return fail_early(&mut children, &mut control_seq, "no trajectory".into());
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    let t_f = traj.payload().trajectory.duration();
    drop(traj);
    let rate = scenario.loop_.rate_hz;
    let cycles = match a.duration {
        Some(d) => (d * rate).ceil().max(1.0) as u64,
        None => run_steps(scenario, t_f) as u64,
    };
    let period_ns = (1e9 / rate).round() as u64;
    let chain_cpu = placement.cpu.get("plant").copied();

    let realtime = a.mode == Mode::Realtime;
    let (probe, probe_error) = if realtime && !a.no_probe {
        match probe::wake_probe(run, chain_cpu, fifo, 1000, Duration::from_micros(500)) {
            Ok(l) => (Some(l.summary()), None),
            Err(e) => (None, Some(e)),
        }
    } else {
        (None, None)
    };

    // START: period 0 begins 20 ms from now (every process is idle by then).
    let t0 = now_ns() + 20_000_000;
    let canary = realtime.then(|| {
        canary::Canary::start(
            t0,
            period_ns,
            placement.cpu.get("canary").copied().or(chain_cpu),
            fifo,
            period_ns / 4,
            (cycles as usize).min(10_000_000) + 1000,
        )
    });
    control_seq += 1;
    control
        .send(Control {
            seq: control_seq,
            stamp_ns: now_ns(),
            kind: control_kind::START,
            target: 0,
            arg: cycles,
            arg_ns: t0,
            arg_f64: 0.0,
        })
        .map_err(|e| CliError::Failed(format!("START: {e}")))?;

    // Supervise: sleep on the Status listener until the plant is done, a
    // child dies, Ctrl-C, or the wall-clock limit.
    let limit = if realtime {
        Duration::from_secs_f64(cycles as f64 / rate + 30.0)
    } else {
        Duration::from_secs(1800)
    };
    let t_run = Instant::now();
    let mut sup = Supervisor {
        a,
        bins,
        placement,
        fifo,
        common_args: common(&[]),
        children,
        control: &control,
        control_seq,
        laws: BTreeMap::from([(1u32, a.controller)]),
        active: 1,
        next_id: 2,
        swapping: None,
        policy_done: Vec::new(),
        alarms: Vec::new(),
        health: BTreeMap::new(),
        swap_requests: 0,
        silent: None,
        status_pub: None,
        member: &member,
    };
    sup.status_pub = member.stack().publisher::<Status>().ok();
    let requests: Option<Sub<Control>> = member.stack().subscriber::<Control>().ok();
    let ws = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| CliError::Failed(format!("waitset: {e}")))?;
    let g = ws
        .attach_notification(status.listener().expect("listener"))
        .map_err(|e| CliError::Failed(format!("waitset: {e}")))?;
    let g_req = match &requests {
        Some(r) => Some(
            ws.attach_notification(r.listener().expect("listener"))
                .map_err(|e| CliError::Failed(format!("waitset: {e}")))?,
        ),
        None => None,
    };
    let plant_pid = sup.children[1].child.id();
    let mut interrupted = false;
    let mut failure: Option<String> = None;
    let mut scheduled: Vec<(Law, f64)> = a.swap.clone();
    scheduled.sort_by(|x, y| x.1.total_cmp(&y.1));
    scheduled.reverse();
    let mut plant_cycles = 0u64;
    let mut last_cycle = 0u64;
    'watch: loop {
        let mut plant_done = false;
        let mut got: Vec<Status> = Vec::new();
        let mut reqs: Vec<Control> = Vec::new();
        let r = ws.wait_and_process_once_with_timeout(
            |id| {
                if id.has_event_from(&g) {
                    status.clear_events();
                    while let Some(s) = status.next() {
                        got.push(s);
                    }
                }
                if let (Some(gr), Some(rq)) = (&g_req, &requests) {
                    if id.has_event_from(gr) {
                        rq.clear_events();
                        while let Some(c) = rq.next() {
                            if c.kind == control_kind::SWAP_REQUEST
                                && c.target == ProcessKind::Launcher as u32
                            {
                                reqs.push(c);
                            }
                        }
                    }
                }
                CallbackProgression::Continue
            },
            Duration::from_millis(50),
        );
        match r {
            Ok(WaitSetRunResult::Interrupt) | Ok(WaitSetRunResult::TerminationRequest) => {
                interrupted = true;
                break 'watch;
            }
            Err(e) => {
                failure = Some(format!("waitset: {e}"));
                break 'watch;
            }
            _ => {}
        }
        for s in &got {
            if s.pid == plant_pid {
                plant_cycles = plant_cycles.max(s.cycles);
                if s.state == status_state::EXITED || s.state == status_state::DONE {
                    plant_done = true;
                }
            }
            last_cycle = last_cycle.max(s.last_seq);
            sup.on_status(s);
        }
        for c in &reqs {
            match samples_law(c.arg as u32) {
                Some(law) => {
                    // `slosh swap --gains` leaves its file under this name.
                    let g = swap_gains_path(run, c.seq);
                    let gains = g.is_file().then_some(g);
                    let id = sup.start_swap(law, "slosh swap", gains);
                    sup.reply(c.seq, id);
                }
                None => sup.reply(c.seq, 0),
            }
        }
        // Scheduled swaps (--swap LAW@S): wall time since period 0 in
        // realtime, the plant's heartbeat cycles in lockstep.
        let plan_t = if realtime {
            now_ns().saturating_sub(t0) as f64 * 1e-9
        } else {
            plant_cycles as f64 / rate
        };
        if sup.swapping.is_none() {
            if let Some(&(law, at)) = scheduled.last() {
                if plan_t >= at {
                    scheduled.pop();
                    sup.start_swap(law, "--swap", a.gains.clone());
                }
            }
        }
        if plant_done {
            break;
        }
        match sup.check_children(last_cycle) {
            Ok(true) => break 'watch,
            Ok(false) => {}
            Err(f) => {
                failure = Some(f);
                break 'watch;
            }
        }
        if t_run.elapsed() > limit {
            failure = Some(format!(
                "the run did not finish within {} s",
                limit.as_secs()
            ));
            break;
        }
    }
    drop(g);
    drop(g_req);
    let Supervisor {
        mut children,
        mut control_seq,
        laws,
        alarms,
        health,
        ..
    } = sup;
    stop_all(&member, &control, &mut control_seq);
    let processes = reap(&mut children, Duration::from_secs(5));
    let canary = canary.map(|c| c.finish());
    if let Some(f) = failure {
        return Err(CliError::Failed(f));
    }
    for (c, (name, _, code)) in children.iter().zip(&processes) {
        if *code != Some(0) && !interrupted && !c.faulted {
            return Err(CliError::Failed(format!(
                "{name} exited with {}; see its message above",
                code.map(|c| c.to_string())
                    .unwrap_or_else(|| "a signal".into())
            )));
        }
    }
    let health: Value = children
        .iter()
        .zip(&processes)
        .map(|(c, (name, pid, code))| {
            let h = health.get(pid);
            json!({
                "name": name, "pid": pid, "id": c.id, "exit_code": code, "faulted": c.faulted,
                "heartbeats": h.map_or(0, |h| h.0), "last_state": h.map(|h| h.1),
                "last_heartbeat_age_ms": h.map(|h| (now_ns().saturating_sub(h.2)) as f64 * 1e-6),
            })
        })
        .collect::<Vec<_>>()
        .into();
    Ok(Outcome {
        processes,
        laws,
        alarms,
        health,
        placement: placement_json,
        canary,
        probe,
        probe_error,
        period_ns,
        interrupted,
    })
}

/// iceoryx2 files of this run still present (the test of a clean stop).
fn shm_leftovers(run: &RunName) -> Vec<String> {
    let prefix = run.prefix();
    let mut left = Vec::new();
    for dir in [
        "/dev/shm",
        "/tmp/iceoryx2",
        "/tmp/iceoryx2/services",
        "/tmp/iceoryx2/nodes",
    ] {
        if let Ok(rd) = std::fs::read_dir(dir) {
            for e in rd.flatten() {
                let n = e.file_name().to_string_lossy().into_owned();
                if n.starts_with(&prefix) {
                    left.push(format!("{dir}/{n}"));
                }
            }
        }
    }
    left
}

fn read_json(out: &Path, name: &str) -> Result<Value, CliError> {
    let p = out.join(name);
    let text = std::fs::read_to_string(&p).map_err(|e| {
        CliError::Failed(format!(
            "{}: {e} (the process wrote no statistics)",
            p.display()
        ))
    })?;
    serde_json::from_str(&text).map_err(|e| CliError::Failed(format!("{}: {e}", p.display())))
}

fn keys(s: &Value) -> Value {
    json!({
        "p50": s["p50"], "p90": s["p90"], "p99": s["p99"], "p999": s["p999"],
        "p9999": s["p9999"], "max": s["max"], "count": s["count"],
    })
}

fn report(
    a: &Args,
    run: &RunName,
    out: &Path,
    o: Outcome,
    leftovers: Vec<String>,
    wall_s: f64,
) -> Result<(), CliError> {
    let plant = read_json(out, "plant.json")?;
    let safety = read_json(out, "safety.json").unwrap_or(Value::Null);
    let hist = &plant["hist"];
    let misses: Vec<u64> = plant["miss_deadlines_ns"]
        .as_array()
        .map(|v| v.iter().filter_map(Value::as_u64).collect())
        .unwrap_or_default();
    let deadline_misses = plant["deadline_misses"].as_u64().unwrap_or(0);
    let (machine, stack) = match &o.canary {
        Some(c) => canary::attribute(&misses, &c.late_spans, o.period_ns),
        None => (0, deadline_misses),
    };
    // Misses beyond the recorded list (capacity) count as the stack's.
    let stack = stack + deadline_misses.saturating_sub(misses.len() as u64);
    let canary_summary = o.canary.as_ref().map(|c| c.lateness.summary());
    if let Some(c) = &o.canary {
        c.lateness.write_hgrm(&out.join("canary.hgrm")).ok();
        for e in &c.errors {
            eprintln!("slosh run: placement of the canary not applied: {e}");
        }
    }
    let hops_us: serde_json::Map<String, Value> = [
        "hop_plant_to_eso",
        "hop_eso_to_controller",
        "hop_controller_to_safety",
        "hop_safety_to_plant",
    ]
    .iter()
    .map(|k| (k.trim_start_matches("hop_").to_string(), keys(&hist[*k])))
    .collect();
    let compute_us: serde_json::Map<String, Value> = [
        "compute_plant",
        "compute_eso",
        "compute_controller",
        "compute_safety",
    ]
    .iter()
    .map(|k| {
        (
            k.trim_start_matches("compute_").to_string(),
            keys(&hist[*k]),
        )
    })
    .collect();
    // Floor: four wake-ups on the chain's core plus the stages' compute
    // time, medians, both from this run.
    let floor = o.probe.map(|p| {
        let c: f64 = compute_us
            .values()
            .map(|v| v["p50"].as_f64().unwrap_or(0.0))
            .sum();
        4.0 * p.p50 + c
    });
    let e2e = keys(&hist["e2e"]);
    let ind = &plant["indices"];
    let law_of = |id: &Value| -> Value {
        id.as_u64()
            .and_then(|i| o.laws.get(&(i as u32)))
            .map_or(Value::Null, |l| json!(l.name()))
    };
    let swaps: Vec<Value> = safety["swaps"]
        .as_array()
        .map(|v| {
            v.iter()
                .map(|w| {
                    json!({"cycle": w["cycle"], "from": law_of(&w["from"]), "to": law_of(&w["to"]),
                           "from_id": w["from"], "to_id": w["to"], "du": w["du"], "outcome": w["outcome"]})
                })
                .collect()
        })
        .unwrap_or_default();
    let mut alarms: Vec<Value> = safety["alarms"].as_array().cloned().unwrap_or_default();
    alarms.extend(o.alarms.iter().cloned());
    alarms.sort_by_key(|a| a["cycle"].as_u64().unwrap_or(0));
    let zero_vetoes = json!({"non_finite": 0, "out_of_bounds": 0, "stale": 0,
        "wrong_controller": 0, "cbf_modified": 0, "missing": 0});
    let result = json!({
        "run": run.as_str(),
        "mode": a.mode.name(),
        "scenario": a.scenario.display().to_string(),
        "controller": a.controller.name(),
        "cbf": a.cbf.map(|c| c.name()),
        "processes": o.processes.iter().map(|(n, pid, code)| json!({"name": n, "pid": pid, "exit_code": code})).collect::<Vec<_>>(),
        "cycles": plant["cycles"],
        "deadline_misses": deadline_misses,
        "misses_stack": stack,
        "misses_machine": machine,
        "latency_us": e2e,
        "hops_us": hops_us,
        "compute_us": compute_us,
        "plant_wake_late_us": keys(&hist["plant_wake_late"]),
        "canary_us": canary_summary.map(|s| keys(&json!(s))),
        "canary_rephased_periods": o.canary.as_ref().map(|c| c.rephased),
        "plant_rephased_periods": plant["rephased_periods"],
        "wake_probe_us": o.probe.map(|s| keys(&json!(s))),
        "wake_probe_error": o.probe_error,
        "floor_us": floor,
        "vetoes": safety["vetoes"],
        "modified_cycles": safety["modified"],
        "max_eta": ind["max_eta"],
        "eta_max": ind["eta_max"],
        "final_error": ind["final_error"],
        "indices": {"x1": ind["x1"], "y1": ind["y1"], "x0": ind["x0"], "y0": ind["y0"]},
        "t_f": plant["t_f"],
        "placement": o.placement,
        "interrupted": o.interrupted,
        "shm_leftovers": leftovers,
        "out": out.display().to_string(),
        "wall_s": wall_s,
    });
    let mut result = result;
    let faults = json!({
        "vetoes_by_reason": if safety["vetoes_by_reason"].is_object() { safety["vetoes_by_reason"].clone() } else { zero_vetoes },
        "fallback_cycles": safety["fallback_cycles"],
        "active_last": safety["active_last"],
        "swaps": swaps,
        "alarms": alarms,
        "max_abs_u_applied": plant["max_abs_u_applied"],
        "max_abs_u_gate": safety["max_abs_u_applied"],
        "plant_non_finite_received": plant["non_finite_received"],
        "plant_beyond_bound_received": plant["beyond_bound_received"],
        "safe_stop_from": plant["safe_stop_from"],
        "v_final": plant["v_final"],
        "x_final": plant["x_final"],
        "health": o.health,
    });
    if let (Some(r), Some(f)) = (result.as_object_mut(), faults.as_object()) {
        for (k, v) in f {
            r.insert(k.clone(), v.clone());
        }
    }
    std::fs::write(
        out.join("run.json"),
        serde_json::to_string_pretty(&result).unwrap_or_default(),
    )
    .map_err(|e| CliError::Failed(format!("{}: {e}", out.display())))?;
    if a.json {
        println!("{result}");
    } else {
        print_human(&result, hist, canary_summary.as_ref(), o.probe.as_ref());
    }
    if !leftovers.is_empty() {
        return Err(CliError::Failed(format!(
            "{} iceoryx2 file(s) of run {} left behind: {}",
            leftovers.len(),
            run.as_str(),
            leftovers.join(" ")
        )));
    }
    Ok(())
}

fn summary_of(v: &Value) -> Summary {
    serde_json::from_value(v.clone()).unwrap_or_default()
}

fn print_human(r: &Value, hist: &Value, canary: Option<&Summary>, probe: Option<&Summary>) {
    let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    println!(
        "run {}  mode {}  controller {}  cbf {}",
        r["run"].as_str().unwrap_or(""),
        r["mode"].as_str().unwrap_or(""),
        r["controller"].as_str().unwrap_or(""),
        r["cbf"].as_str().unwrap_or("none")
    );
    let procs: Vec<String> = r["processes"]
        .as_array()
        .map(|v| {
            v.iter()
                .map(|p| format!("{}={}", p["name"].as_str().unwrap_or(""), p["pid"]))
                .collect()
        })
        .unwrap_or_default();
    println!("processes {}", procs.join(" "));
    println!(
        "cycles {}  deadline misses {} (stack {}, machine {})  vetoes {}",
        r["cycles"], r["deadline_misses"], r["misses_stack"], r["misses_machine"], r["vetoes"]
    );
    println!(
        "max eta {:.2} mm (limit {:.2} mm)  final error {:.2} mm",
        f(&r["max_eta"]) * 1e3,
        f(&r["eta_max"]) * 1e3,
        f(&r["final_error"]) * 1e3
    );
    println!();
    println!("{}", table_header());
    for (label, key) in [
        ("end-to-end", "e2e"),
        ("hop plant->eso", "hop_plant_to_eso"),
        ("hop eso->controller", "hop_eso_to_controller"),
        ("hop controller->safety", "hop_controller_to_safety"),
        ("hop safety->plant", "hop_safety_to_plant"),
        ("compute plant", "compute_plant"),
        ("compute eso", "compute_eso"),
        ("compute controller", "compute_controller"),
        ("compute safety", "compute_safety"),
        ("plant wake lateness", "plant_wake_late"),
    ] {
        let s = summary_of(&hist[key]);
        if s.count > 0 {
            println!("{}", table_row(label, &s));
        }
    }
    if let Some(c) = canary {
        println!("{}", table_row("canary lateness", c));
    }
    if let Some(p) = probe {
        println!("{}", table_row("wake-up probe", p));
    }
    if let Some(fl) = r["floor_us"].as_f64() {
        let p99 = f(&r["latency_us"]["p99"]);
        println!(
            "\nfloor (4 wake-ups + compute, p50) {:.1} µs; end-to-end p99 {:.1} µs = {:.2} x floor",
            fl,
            p99,
            p99 / fl
        );
    }
    if let Some(sw) = r["swaps"].as_array().filter(|v| !v.is_empty()) {
        println!("\nswaps (cycle, from -> to, |du| m/s^2, outcome):");
        for w in sw {
            println!(
                "  {:>6}  {} -> {}  {:.4}  {}",
                w["cycle"],
                w["from"].as_str().unwrap_or("?"),
                w["to"].as_str().unwrap_or("?"),
                f(&w["du"]),
                w["outcome"].as_str().unwrap_or("")
            );
        }
    }
    println!(
        "vetoes by reason {}  fallback cycles {}  max |u| applied {:.3} m/s^2",
        r["vetoes_by_reason"],
        r["fallback_cycles"],
        f(&r["max_abs_u_applied"])
    );
    if let Some(al) = r["alarms"].as_array().filter(|v| !v.is_empty()) {
        println!("alarms:");
        for x in al {
            println!(
                "  {:>6}  {}  {}",
                x["cycle"],
                x["source"].as_str().unwrap_or(""),
                x["text"].as_str().unwrap_or("")
            );
        }
    }
    if let Some(h) = r["health"].as_array() {
        let line: Vec<String> = h
            .iter()
            .map(|p| {
                let name = match p["id"].as_u64() {
                    Some(id) if id > 0 => format!("{}-{id}", p["name"].as_str().unwrap_or("")),
                    _ => p["name"].as_str().unwrap_or("").to_string(),
                };
                let state = if p["faulted"] == true {
                    "FAULTED"
                } else {
                    "ok"
                };
                format!(
                    "{name} {state} ({} heartbeats, exit {})",
                    p["heartbeats"], p["exit_code"]
                )
            })
            .collect();
        println!("health: {}", line.join(", "));
    }
    println!("statistics in {}", r["out"].as_str().unwrap_or(""));
    let _ = Latency::new;
}

/// How long the active controller may stay silent (the fallback law
/// drives meanwhile) before the scenario's policy acts.
const SILENCE_GRACE: Duration = Duration::from_millis(200);

/// Where `slosh swap --gains` puts the gains of request `seq` of `run`.
pub fn swap_gains_path(run: &RunName, seq: u64) -> PathBuf {
    std::env::temp_dir().join(format!("slosh-run-{}.swap-{seq}.toml", run.as_str()))
}

fn samples_law(code: u32) -> Option<Law> {
    slosh_wire::Law::from_u32(code).and_then(|l| l.name().parse().ok())
}

/// The launcher's supervision state during the run: children, controller
/// ids and laws, the swap under way, the fault policy, alarms, health.
struct Supervisor<'a> {
    a: &'a Args,
    bins: &'a Path,
    placement: &'a Placement,
    fifo: Option<i32>,
    common_args: Vec<String>,
    children: Vec<Spawned>,
    control: &'a slosh_wire::Pub<Control>,
    control_seq: u64,
    laws: BTreeMap<u32, Law>,
    active: u32,
    next_id: u32,
    /// (new id, its pid, SWAP sent to the safety filter yet).
    swapping: Option<(u32, u32, bool)>,
    /// Controller ids whose silence the policy already handled.
    policy_done: Vec<u32>,
    alarms: Vec<Value>,
    /// pid → (status samples, last state, last stamp ns).
    health: BTreeMap<u32, (u64, u32, u64)>,
    swap_requests: u64,
    /// Active controller reported silent: (id, cycle, when).
    silent: Option<(u32, u64, Instant)>,
    status_pub: Option<slosh_wire::Pub<Status>>,
    member: &'a Member,
}

impl Supervisor<'_> {
    fn send(&mut self, kind: u32, target: ProcessKind, arg: u64) {
        self.control_seq += 1;
        let _ = self.control.send(Control {
            seq: self.control_seq,
            stamp_ns: now_ns(),
            kind,
            target: target as u32,
            arg,
            arg_ns: 0,
            arg_f64: 0.0,
        });
    }

    fn alarm(&mut self, cycle: u64, source: &str, text: String) {
        eprintln!("slosh run: alarm at cycle {cycle} ({source}): {text}");
        self.alarms
            .push(json!({"cycle": cycle, "source": source, "text": text}));
    }

    /// Answer a `slosh swap` request (matched by its Control seq).
    fn reply(&mut self, req_seq: u64, id: u32) {
        self.swap_requests += 1;
        if let Some(p) = &self.status_pub {
            let _ = p.send(Status {
                seq: self.swap_requests,
                stamp_ns: now_ns(),
                process: ProcessKind::Launcher as u32,
                pid: std::process::id(),
                state: status_state::SWAP_STARTED,
                id,
                cycles: req_seq,
                last_seq: 0,
            });
        }
        let _ = self.member;
    }

    /// Start a controller of `law` in shadow under a new id; the SWAP goes
    /// to the safety filter once it reported READY. Returns its id (0: a
    /// swap is already under way or it could not be started).
    fn start_swap(&mut self, law: Law, why: &str, gains: Option<PathBuf>) -> u32 {
        if self.swapping.is_some() {
            eprintln!("slosh run: swap to {law} ({why}) ignored: a swap is under way");
            return 0;
        }
        let id = self.next_id;
        self.next_id += 1;
        let mut args = self.common_args.clone();
        args.extend(
            ["--law", law.name(), "--id", &id.to_string(), "--shadow"]
                .iter()
                .map(|s| s.to_string()),
        );
        if let Some(g) = &gains {
            args.push("--gains".into());
            args.push(g.display().to_string());
        }
        match spawn(
            self.bins,
            "controller",
            ProcessKind::Controller,
            &args,
            self.placement,
            self.fifo,
        ) {
            Ok(mut s) => {
                s.id = id;
                let pid = s.child.id();
                self.children.push(s);
                self.laws.insert(id, law);
                self.swapping = Some((id, pid, false));
                id
            }
            Err(e) => {
                eprintln!("slosh run: swap to {law}: {e}");
                0
            }
        }
    }

    /// The fault policy for a silent or dead active controller.
    fn on_controller_lost(&mut self, id: u32, cycle: u64, what: &str) {
        if id != self.active || self.policy_done.contains(&id) {
            return;
        }
        self.policy_done.push(id);
        let law = self.laws.get(&id).copied().unwrap_or(self.a.controller);
        let policy = self.a_policy();
        self.alarm(
            cycle,
            "launcher",
            format!("controller {id} ({law}) {what}: policy {policy:?}"),
        );
        match policy {
            slosh_scenario::SilencePolicy::Restart => {
                self.start_swap(law, "restart", self.a.gains.clone());
            }
            slosh_scenario::SilencePolicy::SwapTo(l) => match l.parse::<Law>() {
                Ok(l) => {
                    self.start_swap(l, "swap-to", self.a.gains.clone());
                }
                Err(e) => self.alarm(cycle, "launcher", format!("policy swap-to: {e}")),
            },
            // The CBF-filtered fallback brakes the container to rest and
            // keeps doing so: the silent controller is stopped so it cannot
            // come back. (The plant's own open-loop safe stop is the last
            // resort for a silent safety filter; Control SAFE_STOP forces it.)
            slosh_scenario::SilencePolicy::Stop => {
                self.send(control_kind::STOP, ProcessKind::Controller, id as u64)
            }
        }
    }

    fn a_policy(&self) -> slosh_scenario::SilencePolicy {
        Scenario::load(&self.a.scenario)
            .map(|s| s.faults.on_controller_silent)
            .unwrap_or(slosh_scenario::SilencePolicy::Restart)
    }

    fn on_status(&mut self, s: &Status) {
        let h = self.health.entry(s.pid).or_insert((0, 0, 0));
        h.0 += 1;
        h.1 = s.state;
        h.2 = s.stamp_ns;
        let from_safety = s.process == ProcessKind::Safety as u32;
        match s.state {
            status_state::READY => {
                if let Some((id, pid, false)) = self.swapping {
                    if pid == s.pid {
                        self.send(control_kind::SWAP, ProcessKind::Safety, id as u64);
                        self.swapping = Some((id, pid, true));
                    }
                }
            }
            status_state::SWITCHED if from_safety => {
                let old = (s.cycles & 0xffff_ffff) as u32;
                self.send(control_kind::STOP, ProcessKind::Controller, old as u64);
                self.active = s.id;
                self.swapping = None;
            }
            status_state::SWAP_REFUSED if from_safety => {
                self.send(control_kind::STOP, ProcessKind::Controller, s.id as u64);
                self.swapping = None;
                self.alarm(
                    s.last_seq,
                    "launcher",
                    format!(
                        "swap to controller {} refused; {} stays active",
                        s.id, s.cycles
                    ),
                );
            }
            // The fallback drives at once; the policy waits SILENCE_GRACE
            // for the controller to come back (a hiccup is not a failure).
            status_state::CONTROLLER_SILENT if from_safety => {
                self.silent = Some((s.id, s.last_seq, Instant::now()));
            }
            status_state::CONTROLLER_RECOVERED
                if from_safety && self.silent.is_some_and(|x| x.0 == s.id) =>
            {
                self.silent = None;
            }
            status_state::SAFE_STOP if s.process == ProcessKind::Plant as u32 => {
                self.alarm(
                    s.last_seq,
                    "plant",
                    "safety filter silent: plant safe stop".into(),
                );
            }
            _ => {}
        }
    }

    /// Handle children that exited during the run. Ok(true): the plant
    /// finished.
    fn check_children(&mut self, cycle: u64) -> Result<bool, String> {
        if let Some((id, k, at)) = self.silent {
            if at.elapsed() >= SILENCE_GRACE {
                self.silent = None;
                self.on_controller_lost(id, k, "silent");
            }
        }
        let mut lost: Vec<(usize, Option<i32>)> = Vec::new();
        for (i, c) in self.children.iter_mut().enumerate() {
            if c.exited.is_some() {
                continue;
            }
            if let Ok(Some(st)) = c.child.try_wait() {
                c.exited = Some(st.code());
                if c.name == "plant" {
                    if st.success() {
                        return Ok(true);
                    }
                    return Err(format!(
                        "plant stopped during the run ({}); see its message above",
                        st.code()
                            .map(|c| format!("exit code {c}"))
                            .unwrap_or_else(|| "killed".into())
                    ));
                }
                lost.push((i, st.code()));
            }
        }
        for (i, code) in lost {
            let (name, id) = (self.children[i].name, self.children[i].id);
            let how = code
                .map(|c| format!("exit code {c}"))
                .unwrap_or_else(|| "killed".into());
            match name {
                "controller" => {
                    let stopped_by_us =
                        id != self.active && self.swapping.is_none_or(|s| s.0 != id);
                    if stopped_by_us && code == Some(0) {
                        continue;
                    }
                    self.children[i].faulted = true;
                    if self.swapping.is_some_and(|s| s.0 == id) {
                        self.swapping = None;
                        self.send(control_kind::SWAP, ProcessKind::Safety, 0);
                        self.alarm(
                            cycle,
                            "launcher",
                            format!("shadow controller {id} exited ({how}): swap aborted"),
                        );
                    } else if id == self.active {
                        self.on_controller_lost(id, cycle, &format!("exited ({how})"));
                    }
                }
                "eso" => {
                    self.children[i].faulted = true;
                    self.alarm(
                        cycle,
                        "launcher",
                        format!(
                            "observer exited ({how}): the safety filter propagates its estimate"
                        ),
                    );
                }
                "safety" => {
                    self.children[i].faulted = true;
                    self.alarm(
                        cycle,
                        "launcher",
                        format!("safety filter exited ({how}): the plant runs its safe stop"),
                    );
                }
                "planner" => {
                    self.children[i].faulted = true;
                    self.alarm(
                        cycle,
                        "launcher",
                        format!(
                            "planner exited ({how}) after publishing: restarted for late joiners"
                        ),
                    );
                    let args = self.common_args.clone();
                    match spawn(
                        self.bins,
                        "planner",
                        ProcessKind::Planner,
                        &args,
                        self.placement,
                        self.fifo,
                    ) {
                        Ok(s) => self.children.push(s),
                        Err(e) => self.alarm(cycle, "launcher", format!("planner restart: {e}")),
                    }
                }
                _ => {}
            }
        }
        Ok(false)
    }
}
