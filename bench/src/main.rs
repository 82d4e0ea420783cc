//! slosh-bench: the loop over its transports (`loop`), the cost of one
//! hop and of waking up (`hops`), the machine's floor for four hops
//! (`floor`); `stage`, `hop-rx` and `floor-member` are the child processes
//! they start.

use clap::{Parser, Subcommand};
use serde_json::Value;

use slosh_bench::{floor, hop, loopbench};

#[derive(Parser)]
#[command(
    name = "slosh-bench",
    version,
    about = "Latency benchmarks of the slosh stack"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
    /// More detail on stderr (-v debug, -vv trace; iceoryx2's own log from -v on).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    /// Errors only on stderr.
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
}

#[derive(Subcommand)]
enum Cmd {
    /// The four-stage loop in-process, over iceoryx2 (two waits) and over UDS, interleaved.
    Loop(loopbench::LoopArgs),
    /// Per-hop latency: event wake-up against busy polling, same and cross core.
    Hops(hop::HopsArgs),
    /// A ring of four processes on one core: futex words against pipes.
    Floor(floor::FloorArgs),
    /// (child) one stage of the loop in its own process.
    #[command(hide = true)]
    Stage(loopbench::child::StageArgs),
    /// (child) the receiving end of one hop.
    #[command(hide = true)]
    HopRx(hop::RxArgs),
    /// (child) one member of the floor's ring.
    #[command(hide = true)]
    FloorMember(floor::MemberArgs),
}

fn main() {
    let cli = Cli::parse();
    match cli.cmd {
        // The children log at their parent's level (it set the variable).
        Cmd::Stage(_) | Cmd::HopRx(_) | Cmd::FloorMember(_) => slosh_node::log::init_from_env(),
        _ => slosh_node::log::init(slosh_node::log::level_of(cli.verbose, cli.quiet)),
    }
    let r = match cli.cmd {
        Cmd::Loop(a) => {
            let json = a.json;
            loopbench::run(a).map(|v| print(&v, json, slosh_bench::table::loop_table))
        }
        Cmd::Hops(a) => hop::hops(&a).map(|v| print(&v, a.json, slosh_bench::table::hops_table)),
        Cmd::Stage(a) => loopbench::child::run(a),
        Cmd::HopRx(a) => hop::run_rx(a),
        Cmd::Floor(a) => {
            floor::floor(&a).map(|v| print(&v, a.json, slosh_bench::table::floor_table))
        }
        Cmd::FloorMember(a) => floor::run_member(a),
    };
    loopbench::transport::release_domains();
    if let Err(e) = r {
        eprintln!("slosh-bench: {e}");
        std::process::exit(1);
    }
}

fn print(v: &Value, json: bool, table: fn(&Value) -> String) {
    if json {
        println!("{}", serde_json::to_string_pretty(v).unwrap_or_default());
    } else {
        print!("{}", table(v));
    }
}
