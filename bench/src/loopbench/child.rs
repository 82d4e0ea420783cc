//! A stage of the loop in its own process (`slosh-bench stage`): receive a
//! frame from the previous stage, step, send it to the next, until STOP.

use std::io::Write;
use std::path::PathBuf;

use slosh_control::cbf::CbfForm;
use slosh_control::Law;

use super::frame::{RESET, STOP};
use super::stages::{Role, Setup, Stage};
use super::transport::{iox_node, Hop, IoxHop, IoxRx, IoxTx, Transport, UdsHop};
use crate::place::Pinning;

/// Arguments of one stage process.
#[derive(Debug, clap::Args)]
pub struct StageArgs {
    /// Which stage.
    #[arg(long, value_enum)]
    pub role: Role,
    /// iceoryx2, iceoryx2-listener or uds.
    #[arg(long, value_enum)]
    pub transport: Transport,
    /// Benchmark run name (iceoryx2 services).
    #[arg(long)]
    pub name: String,
    /// Socket directory (uds).
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// Scenario file.
    #[arg(long)]
    pub scenario: PathBuf,
    /// Controller law.
    #[arg(long)]
    pub law: Law,
    /// CBF form.
    #[arg(long)]
    pub cbf: CbfForm,
    /// Where this process runs.
    #[command(flatten)]
    pub place: Pinning,
}

/// Index of the hop into `role` (0 = plant → eso).
fn hop_in(role: Role) -> usize {
    Role::CHAIN.iter().position(|&r| r == role).unwrap_or(0)
}

/// Run the stage until a STOP frame has passed through it.
pub fn run(a: StageArgs) -> Result<(), String> {
    let setup = Setup::plan(&a.scenario, a.law, a.cbf)?;
    let mut stage = Stage::new(a.role, &setup)?;
    let i = hop_in(a.role);
    let mut hop: Box<dyn Hop> = match a.transport {
        t @ (Transport::Iceoryx2 | Transport::Iceoryx2Listener) => {
            let node = iox_node(&a.name, a.role.name())?;
            let lane = format!("{}/{}", a.name, t.key());
            Box::new(IoxHop::new(
                IoxTx::new(&node, &lane, i + 1)?,
                IoxRx::new(&node, &lane, i)?,
                t,
                None,
            )?)
        }
        Transport::Uds => {
            let dir = a.dir.as_ref().ok_or("--dir is required with uds")?;
            let next = Role::CHAIN.get(i + 1).map_or("plant", |r| r.name());
            Box::new(UdsHop::ring(dir, a.role.name(), next)?)
        }
        Transport::InProcess => return Err("in-process stages run inside the plant".into()),
    };
    a.place.apply();
    println!("ready");
    let _ = std::io::stdout().flush();
    loop {
        let Some(mut f) = hop.recv()? else { continue };
        let recv = slosh_node::clock::now_ns();
        if f.flags & STOP != 0 {
            hop.send(&f)?;
            return Ok(());
        }
        if f.flags & RESET != 0 {
            stage = Stage::new(a.role, &setup)?;
        } else {
            stage.step(&mut f, &setup, recv);
        }
        hop.send(&f)?;
    }
}
