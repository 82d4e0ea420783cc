//! `slosh`: the command line of the anti-sloshing control stack.
//!
//! Each subcommand lives in its own module under `cmd/`; this file only
//! parses arguments and turns errors into one line on stderr and an exit code.

mod cmd;
mod csv_out;
mod error;

use clap::{Parser, Subcommand};

pub use error::CliError;

/// Move open liquid containers fast without spilling.
#[derive(Parser)]
#[command(
    name = "slosh",
    version = concat!(env!("CARGO_PKG_VERSION"), " (git ", env!("SLOSH_GIT_REV"), ")"),
    about,
    after_help = "Exit codes: 0 done and within every limit; 1 the program failed; \
2 bad input (one line: file, field, reason); 3 (plan, sim, run, swap, retarget, replay, drive) done but a \
limit was broken: an infeasible plan (run refuses it unless \
--allow-infeasible), peak sloshing above limits.eta_max, final error above \
loop.goal_tolerance_m, the plant's safe stop, or (realtime) more \
stack-attributed deadline misses than loop.max_stack_misses, or a swap the \
safety filter refused, or a replan the planner refused (the old plan goes \
on), or a replay with the recorded settings that does not reproduce the \
recording bit for bit, or (drive) the drive is in fault; the reasons are on one stderr line and in the JSON's \
\"violations\". compare judges nothing (0, 1 or 2)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// More detail on stderr (-v debug, -vv trace; iceoryx2's own log from -v on).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    /// Errors only on stderr (no notes, no progress bars).
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
}

#[derive(Subcommand)]
enum Command {
    /// Print the derived model parameters of a scenario (ω1, ζ1, β, ...).
    Model(cmd::model::Args),
    /// Integrate the nonlinear plant from rest under a given acceleration profile.
    SimulateInput(cmd::simulate_input::Args),
    /// Plan a motion with the scenario's planner (time-optimal, rest-to-rest).
    Plan(cmd::plan::Args),
    /// Section 4.1 open-loop comparison: 2-1-2, ZV, ZVD, R2R, TO through the nonlinear plant.
    Compare(cmd::compare::Args),
    /// Closed loop in-process: plan, then plant + ESO + controller (+ CBF) at the loop rate.
    Sim(cmd::sim::Args),
    /// Print the controller and observer gains a scenario uses (LQR K, ESO poles, ...).
    Gains(cmd::gains::Args),
    /// The multi-process stack over iceoryx2: plant, ESO, controller, safety filter, planner.
    Run(Box<cmd::run::Args>),
    /// The runs on this machine: mode, active controller, plan time, processes, alarms.
    Ps(cmd::ps::PsArgs),
    /// One running run: its scenario, controller, progress, every process.
    Status(cmd::ps::StatusArgs),
    /// Live controller swap in a running `slosh run` (shadow warm-up, bumpless switch).
    Swap(cmd::swap::Args),
    /// Replan a running `slosh run` to a new goal (and obstacles) while the container moves.
    Retarget(cmd::retarget::Args),
    /// Can this machine run the 1 kHz loop? Requirements, latency settings, a 2 s canary.
    Doctor(cmd::doctor::Args),
    /// The EtherCAT drive of a launch profile on its own: `status`, and `reset` (the operator's fault reset).
    Drive(cmd::drive::Args),
    /// A flight-recorder log (`run --record`, `sim --record`) as CSV per topic or as MCAP.
    Export(cmd::export::Args),
    /// The thesis' figures (PNG, SVG) of logs, CSV exports and .hgrm latency files, overlaid.
    Plot(cmd::plot::Args),
    /// The thesis' Chapter 4 regenerated: Section 4.1, Tables 4.2 and 4.3 with their figures.
    Report(cmd::report::Args),
    /// A log's measurements through the observer, controllers and safety filter offline (bit for bit, or another law).
    Replay(cmd::replay::Args),
    /// Print the shell completion script: `slosh completions bash > /etc/bash_completion.d/slosh`.
    Completions {
        /// bash, zsh, fish, elvish or powershell.
        shell: clap_complete::Shell,
    },
}

fn main() {
    let cli = Cli::parse();
    // Before any thread: the processes started from here inherit the level.
    slosh_node::log::init(slosh_node::log::level_of(cli.verbose, cli.quiet));
    let result = match cli.command {
        Command::Model(a) => cmd::model::run(a),
        Command::SimulateInput(a) => cmd::simulate_input::run(a),
        Command::Plan(a) => cmd::plan::run(a),
        Command::Compare(a) => cmd::compare::run(a),
        Command::Sim(a) => cmd::sim::run(a),
        Command::Gains(a) => cmd::gains::run(a),
        Command::Run(a) => cmd::run::run(*a),
        Command::Ps(a) => cmd::ps::ps(a),
        Command::Status(a) => cmd::ps::status(a),
        Command::Swap(a) => cmd::swap::run(a),
        Command::Retarget(a) => cmd::retarget::run(a),
        Command::Doctor(a) => cmd::doctor::run(a),
        Command::Drive(a) => cmd::drive::run(a),
        Command::Export(a) => cmd::export::run(a),
        Command::Replay(a) => cmd::replay::run(a),
        Command::Plot(a) => cmd::plot::run(a),
        Command::Report(a) => cmd::report::run(a),
        Command::Completions { shell } => {
            use clap::CommandFactory;
            clap_complete::generate(shell, &mut Cli::command(), "slosh", &mut std::io::stdout());
            Ok(())
        }
    };
    if let Err(e) = result {
        eprintln!("slosh: {e}");
        std::process::exit(e.exit_code());
    }
}
