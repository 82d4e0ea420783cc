//! `slosh`: the command line of the anti-sloshing control stack.
//!
//! Each subcommand lives in its own module under `cmd/`; this file only
//! parses arguments and turns errors into one line on stderr and an exit code.

mod cmd;
mod error;

use clap::{Parser, Subcommand};

pub use error::CliError;

/// Move open liquid containers fast without spilling.
#[derive(Parser)]
#[command(name = "slosh", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the derived model parameters of a scenario (ω1, ζ1, β, ...).
    Model(cmd::model::Args),
    /// Integrate the nonlinear plant from rest under a given acceleration profile.
    SimulateInput(cmd::simulate_input::Args),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Model(a) => cmd::model::run(a),
        Command::SimulateInput(a) => cmd::simulate_input::run(a),
    };
    if let Err(e) = result {
        eprintln!("slosh: {e}");
        std::process::exit(e.exit_code());
    }
}
