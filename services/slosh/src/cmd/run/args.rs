//! `slosh run`'s arguments and where each process is placed.

use std::path::{Path, PathBuf};

use slosh_control::{CbfForm, Law};

use crate::CliError;

pub use slosh_launch::placement::DEFAULT_AFFINITY;
/// Default SCHED_FIFO priority of the chain and the canary (0 = off): it
/// removed every stack-attributed miss in the measurements; where it is not
/// permitted the run goes on and says so.
pub const DEFAULT_FIFO: i32 = 50;

pub use slosh_wire::Mode;

/// Arguments of `slosh run`.
#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
    #[arg(long = "set", value_name = "FIELD=VALUE", help = crate::cmd::scenario_set::HELP, value_parser = slosh_scenario::Override::parse)]
    pub set: Vec<slosh_scenario::Override>,
    /// The scenario file the processes read: `scenario`, or with `--set`
    /// the effective scenario written to `<out>/scenario.toml`.
    #[arg(skip)]
    pub scenario_run: PathBuf,
    /// realtime (paced by the plant's clock) or lockstep (as fast as possible).
    #[arg(long, default_value = "realtime", value_parser = crate::cmd::values::mode())]
    pub mode: Mode,
    /// Tracking law: tsmc, smc, lqr or lmpc (default: the scenario's
    /// controller.law, tsmc unless it says).
    #[arg(long = "controller", value_parser = crate::cmd::values::law())]
    pub controller_arg: Option<Law>,
    /// The law in use: `--controller`, else the scenario's.
    #[arg(skip)]
    pub controller: Law,
    /// CBF safety filter: closed-form (3.68)-(3.70), qp (3.67) or none.
    // `std::option::Option`: clap's value is the Option (none = no filter).
    #[arg(long, default_value = "closed-form", value_parser = crate::cmd::values::filter())]
    pub cbf: std::option::Option<CbfForm>,
    /// Run a plan that breaks a limit (default: the planner refuses it and
    /// the run exits 3 before the loop starts).
    #[arg(long)]
    pub allow_infeasible: bool,
    /// Run for this many seconds of plan time instead of the move plus loop.settle_s.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Keep the stack running after the move, holding the last goal, until
    /// stopped (SIGINT/SIGTERM): the rig's service; each `slosh retarget`
    /// starts a new move from wherever the container is.
    #[arg(long)]
    pub hold: bool,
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
    /// Launch profile TOML (placement, fifo, mlockall, spin_us, bridge; see
    /// deploy/profiles/): instead of --affinity, --fifo, --no-mlock, --spin-us.
    #[arg(long, conflicts_with_all = ["affinity", "fifo", "no_mlock", "spin_us"])]
    pub profile: Option<PathBuf>,
    /// CPU per process, e.g. "plant=1,eso=1,controller=1,safety=1,canary=1,planner=0,launcher=0";
    /// "none" leaves placement to the kernel.
    #[arg(long, default_value = DEFAULT_AFFINITY)]
    pub affinity: String,
    /// SCHED_FIFO priority (1-99) for plant, eso, controller, safety and the canary; 0 = off.
    #[arg(long, default_value_t = DEFAULT_FIFO)]
    pub fifo: i32,
    /// Do not lock the real-time processes' memory (mlockall); each reports why.
    #[arg(long)]
    pub no_mlock: bool,
    /// Plant: sleep to this many µs before each deadline, then spin (0 = sleep only).
    #[arg(long, default_value_t = 0)]
    pub spin_us: u64,
    /// Write every cycle's true plant state and input to <out>/plant_rows.json.
    #[arg(long)]
    pub plant_rows: bool,
    /// Flight recorder: write every sample of every topic to this log
    /// (`slosh export LOG --csv DIR` reads it).
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// A profile's `recorder = true`: record to <out>/flight.slog.
    #[arg(skip)]
    pub record_in_out: bool,
    /// A profile's `[bridge] kind`: what drives the axes (the simulation
    /// unless a profile says otherwise).
    #[arg(skip)]
    pub bridge: slosh_bridge::BridgeKind,
    /// The profile the plant reads `[bridge.ethercat]` from.
    #[arg(skip)]
    pub bridge_profile: Option<PathBuf>,
    /// A profile's `[virtual_rig]`, with the bridge's settings.
    #[arg(skip)]
    pub virtual_rig: Option<(
        super::virtual_rig::VirtualRigSection,
        slosh_bridge::ethercat::EthercatConfig,
    )>,
    /// Faults of the simulated drive on a virtual rig, in s after the axis
    /// first moves: drive-fault@T[:CODE] (hex error code, default 7305),
    /// link-loss@T+D, bad-wkc@T+D.
    #[arg(long = "inject-drive", value_name = "FAULT")]
    pub inject_drive: Vec<String>,
    /// Serve the live view from the recorder process: Foxglove WebSocket on
    /// ADDR (default 127.0.0.1:8765; 0.0.0.0:8765 for the rig's network),
    /// 50 Hz: container path and errors, η̄ and its limit, u, vetoes, latency.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765", value_parser = clap::builder::ValueParser::new(parse_live))]
    pub live: Option<String>,
    /// Keep the live view open this long after the run ends (s, at most
    /// 3600), showing its last state; Ctrl-C closes it sooner. The result
    /// is printed once it closed.
    #[arg(long, value_name = "SECONDS", default_value_t = 0.0, requires = "live")]
    pub live_grace: f64,
    /// Draw the run's figures (PNG and SVG) into DIR when it ends; records
    /// to <out>/flight.slog unless --record names a log.
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
    #[command(flatten)]
    pub canvas: crate::cmd::plot::CanvasArgs,
    /// Skip the wake-up probe (the probe estimate is then not reported).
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
    /// Fault injection into every controller started by a swap or a
    /// restart (same syntax; cycles are the loop's).
    #[arg(long = "inject-swap")]
    pub inject_swap: Vec<String>,
    /// Replan at plan time T to goal X,Y, adding obstacles
    /// (`X,Y@T[;rect:x_min,x_max,y_min,y_max][;circle:cx,cy,r]`, repeatable),
    /// planned before the loop starts, as `slosh sim --retarget`; live:
    /// `slosh retarget`.
    #[arg(long = "retarget", value_parser = clap::builder::ValueParser::new(|s: &str| s.parse::<slosh_plan::replan::Retarget>()))]
    pub retarget: Vec<slosh_plan::replan::Retarget>,
}

/// `--live`'s HOST:PORT, checked before anything starts (a bare `--live`
/// before the scenario would take the scenario's path as its address).
pub fn parse_live(s: &str) -> Result<String, String> {
    let port = s
        .rsplit_once(':')
        .filter(|(host, _)| !host.is_empty())
        .map(|(_, p)| p);
    match port.map(str::parse::<u16>) {
        Some(Ok(_)) => Ok(s.to_string()),
        Some(Err(_)) => Err(format!("'{s}': the port must be 0-65535")),
        None => Err(format!(
            "'{s}' is not HOST:PORT (a bare --live goes after the scenario: slosh run SCENARIO --live)"
        )),
    }
}

pub fn parse_swap(s: &str) -> Result<(Law, f64), String> {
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

pub fn bin_dir(a: &Args) -> Result<PathBuf, CliError> {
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
