//! slosh-drive-sim: the virtual rig's drive. Answers EtherCAT frames on a
//! network interface (one end of a veth pair) as an R88D-KN04H-ECT carrying
//! the scenario's container, until SIGINT/SIGTERM; then writes what happened
//! (`--log`).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use clap::Parser;
use serde::Serialize;
use slosh_drive_sim::link::{serve_interface, Clock};
use slosh_drive_sim::{
    parse_planned, DriveSim, Event, Identity, Inject, Mechanics, Planned, Power,
};

/// A simulated Omron R88D-KN04H-ECT on a network interface.
#[derive(Parser)]
#[command(name = "slosh-drive-sim", version, about)]
struct Args {
    /// Interface to answer on (raw Ethernet; needs CAP_NET_RAW).
    #[arg(long)]
    interface: String,
    /// Scenario whose [model] is the liquid in the container.
    #[arg(long)]
    scenario: PathBuf,
    /// Encoder counts per motor revolution.
    #[arg(long, default_value_t = 1_048_576.0)]
    pulses_per_rev: f64,
    /// Travel per motor revolution (m).
    #[arg(long, default_value_t = 0.1)]
    travel_per_rev: f64,
    /// +1: counts grow with x; −1: they fall.
    #[arg(long, default_value_t = 1, allow_hyphen_values = true)]
    direction: i32,
    /// Container position at power-on (m).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    start_x: f64,
    /// Faults, in seconds after the axis first moves:
    /// drive-fault@T[:CODE] (CODE hex, default 0x7305), link-loss@T+D,
    /// bad-wkc@T+D.
    #[arg(long)]
    inject: Vec<String>,
    /// Write the events and the final state here (JSON) at exit.
    #[arg(long)]
    log: Option<PathBuf>,
}

#[derive(Serialize)]
struct Log<'a> {
    events: &'a [Event],
    frames: u64,
    dropped: u64,
    position_counts: i32,
    x0: f64,
    v0: f64,
    eta_peak: f64,
    power: Power,
    al_state: u8,
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::Relaxed);
}

fn main() {
    let args = Args::parse();
    if let Err(e) = run(args) {
        eprintln!("slosh-drive-sim: {e}");
        std::process::exit(2);
    }
}

fn run(args: Args) -> Result<(), String> {
    let planned = args
        .inject
        .iter()
        .map(|s| parse_planned(s).map_err(|e| format!("--inject {e}")))
        .collect::<Result<Vec<_>, _>>()?;
    if args.direction != 1 && args.direction != -1 {
        return Err(format!(
            "--direction must be 1 or -1, got {}",
            args.direction
        ));
    }
    if !(args.pulses_per_rev > 0.0 && args.travel_per_rev > 0.0) {
        return Err("--pulses-per-rev and --travel-per-rev must be > 0".into());
    }
    let scenario = slosh_scenario::Scenario::load(&args.scenario).map_err(|e| e.to_string())?;
    let params = slosh_model::Params::from_config(&scenario.model)
        .map_err(|e| format!("{}: model: {e}", args.scenario.display()))?;
    let mech = Mechanics {
        counts_per_m: args.pulses_per_rev / args.travel_per_rev,
        direction: args.direction as f64,
        x0: args.start_x,
        ..Mechanics::default()
    };
    // SAFETY: the handler only stores to an atomic.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
    let sim = Arc::new(Mutex::new(DriveSim::new(
        Identity::R88D_KN04H_ECT,
        mech,
        params,
    )));
    let clock = Clock::start();
    let injector = {
        let sim = sim.clone();
        std::thread::spawn(move || inject_when_due(&sim, clock, planned))
    };
    let served = serve_interface(&args.interface, sim.clone(), clock, &STOP);
    STOP.store(true, Ordering::Relaxed);
    let _ = injector.join();
    let s = sim.lock().map_err(|_| "drive state poisoned".to_string())?;
    if let Some(path) = &args.log {
        let d = &s.device.drive;
        let x = d.state();
        let log = Log {
            events: &s.device.events,
            frames: s.frames,
            dropped: s.dropped,
            position_counts: d.position_counts(),
            x0: x[2],
            v0: x[6],
            eta_peak: d.eta_peak(),
            power: d.power_state(),
            al_state: s.al_state(),
        };
        let text = serde_json::to_string_pretty(&log).map_err(|e| e.to_string())?;
        std::fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    served
}

/// Apply each planned fault when its time after the axis first moves
/// comes: a drill's "0.5 s" is 0.5 s into the move, however long the stack
/// took to start after the drive reached OP.
fn inject_when_due(sim: &Mutex<DriveSim>, clock: Clock, mut planned: Vec<Planned>) {
    let mut moving_since = None;
    while !STOP.load(Ordering::Relaxed) && !planned.is_empty() {
        std::thread::sleep(Duration::from_micros(500));
        let now = clock.now();
        let Ok(mut s) = sim.lock() else { return };
        if moving_since.is_none() && s.device.drive.velocity_counts() != 0 {
            moving_since = Some(now);
        }
        let Some(t0) = moving_since else { continue };
        planned.retain(|p| {
            let (at, what) = match *p {
                Planned::DriveFault { at, code } => (at, Inject::DriveFault(code)),
                Planned::LinkLoss { at, len } => (at, Inject::DropUntil(now + len)),
                Planned::BadWkc { at, len } => (at, Inject::BadWkcUntil(now + len)),
            };
            if now - t0 >= at {
                s.inject(what, now);
                false
            } else {
                true
            }
        });
    }
}
