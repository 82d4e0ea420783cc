//! `slosh drive status|reset --profile FILE`: the drive of a launch
//! profile's `[bridge.ethercat]`, on its own (no run). `status` says who
//! answered, its power state and its fault code; `reset` is the operator's
//! fault reset, which the bridge never does by itself. Both leave the drive
//! powered down in INIT, and refuse while a run (or another `slosh drive`)
//! holds the interface. Exit 3 when the drive is in fault afterwards.

use std::path::PathBuf;
use std::sync::Arc;

use serde::Serialize;
use slosh_bridge::ethercat::cia402::State;
use slosh_bridge::ethercat::{Drive, Identity, Link};

use super::run::profile::Profile;
use crate::CliError;

/// Arguments of `slosh drive`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    action: Action,
}

#[derive(clap::Subcommand)]
enum Action {
    /// Who answers on the profile's interface, its power state and fault
    /// code (exit 3 when it is in fault).
    Status(Common),
    /// Clear a latched drive fault (controlword bit 7 after 0x00); the drive
    /// is left switch on disabled. Exit 3 when the fault stays (its cause is
    /// still present).
    Reset(Common),
}

#[derive(clap::Args)]
struct Common {
    /// Launch profile with `[bridge] kind = "ethercat"` and its
    /// `[bridge.ethercat]` (deploy/profiles/thesis-rig.toml).
    #[arg(long)]
    profile: PathBuf,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// What `slosh drive` prints.
#[derive(Serialize)]
struct Report<'a> {
    interface: &'a str,
    identity: Option<&'a Identity>,
    /// Its power state as the statusword shows it.
    state: &'static str,
    statusword: u16,
    /// 0x603F now.
    error_code: u16,
    /// `reset`: the code it cleared (absent: there was nothing to clear).
    #[serde(skip_serializing_if = "Option::is_none")]
    cleared: Option<u16>,
}

/// Run `slosh drive`.
pub fn run(a: Args) -> Result<(), CliError> {
    let (common, reset) = match &a.action {
        Action::Status(c) => (c, false),
        Action::Reset(c) => (c, true),
    };
    let profile = Profile::load(&common.profile)?;
    let path = common.profile.display();
    let Some(cfg) = profile.ethercat.clone() else {
        return Err(CliError::Input(format!(
            "{path}: bridge: slosh drive needs [bridge] kind = \"ethercat\" and its [bridge.ethercat]"
        )));
    };
    if profile.virtual_rig.is_some() {
        return Err(CliError::Input(format!(
            "{path}: virtual_rig: a virtual rig's drive exists only during its run (`slosh run --profile {path}`); slosh drive is for a drive that stays on"
        )));
    }
    let interface = cfg.interface.clone();
    // The exchange threads placed as in a run.
    let (cpu, fifo) = (cfg.exchange_cpu, cfg.exchange_fifo);
    let mut drive = Drive::new(
        cfg,
        Link::Interface {
            on_thread: Arc::new(move || slosh_node::clock::place_thread(cpu, fifo)),
        },
    );
    let failed = |e: slosh_bridge::BridgeError| CliError::Failed(e.to_string());
    drive.open().map_err(failed)?;
    drive.into_op().map_err(failed)?;
    let cleared = if reset {
        let r = drive.reset_fault();
        if let Err(e) = r {
            drive.close();
            return Err(CliError::Violated(e.to_string()));
        }
        r.ok().flatten()
    } else {
        None
    };
    let now = drive.read().map_err(failed)?;
    drive.close();
    let state = State::of(now.status);
    let report = Report {
        interface: &interface,
        identity: drive.identity(),
        state: state.name(),
        statusword: now.status,
        error_code: now.error_code,
        cleared,
    };
    if common.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).map_err(|e| CliError::Failed(e.to_string()))?
        );
    } else {
        if let Some(id) = report.identity {
            println!(
                "drive on {interface}: {} (vendor {:#x}, product {:#x}, revision {:#x}, serial {:#x})",
                id.name, id.vendor, id.product, id.revision, id.serial
            );
        }
        match cleared {
            Some(code) => println!("fault 0x603F = {code:#06x} cleared"),
            None if reset => println!("no fault to reset"),
            None => {}
        }
        println!(
            "power state: {} (statusword {:#06x}, 0x603F = {:#06x})",
            state.name(),
            now.status,
            now.error_code
        );
    }
    if State::is_fault(now.status) {
        return Err(CliError::Violated(format!(
            "the drive on {interface} is in fault (0x603F = {:#06x}); see to its cause, then `slosh drive reset --profile {path}`",
            now.error_code
        )));
    }
    Ok(())
}
