//! Launch profiles (`slosh run --profile FILE`): how the stack is laid out
//! on a machine, kept apart from the scenario (what is moved): which CPU
//! each process runs on, the chain's SCHED_FIFO priority, whether the
//! real-time processes lock their memory, the plant's final spin, whether
//! the flight recorder runs, and what drives the axes (`[bridge]`).
//! `deploy/profiles/` holds one for a 2-core rig computer and one for 4
//! cores with an isolated core. The loop rate is the scenario's.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;
use slosh_bridge::{BridgeKind, BridgeSection};

use slosh_launch::virtual_rig::VirtualRigSection;

use super::args::Args;
use crate::CliError;
use slosh_launch::parse_affinity;

/// A launch profile.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// CPU per process (plant, eso, controller, safety, planner, canary,
    /// launcher); an empty table leaves placement to the kernel.
    pub placement: Option<BTreeMap<String, usize>>,
    /// SCHED_FIFO priority of the chain and the canary (0 = off, 1..=99).
    pub fifo: Option<i32>,
    /// Lock every real-time process' memory (mlockall + pre-fault).
    pub mlockall: Option<bool>,
    /// The plant sleeps to this many µs before each deadline, then spins.
    pub spin_us: Option<u64>,
    /// Start the flight recorder: the log goes to `<out>/flight.slog`
    /// unless `--record FILE` names another.
    pub recorder: Option<bool>,
    /// What drives the axes.
    pub bridge: Option<BridgeSection>,
    /// A virtual rig: the simulated drive on a veth pair in a namespace.
    pub virtual_rig: Option<VirtualRigSection>,
    /// `bridge.kind`, checked by `load`.
    #[serde(skip)]
    pub bridge_kind: BridgeKind,
    /// The file, for the plant (it reads `[bridge]` from it).
    #[serde(skip)]
    pub path: std::path::PathBuf,
    /// `[bridge.ethercat]`, checked by `load`.
    #[serde(skip)]
    pub ethercat: Option<slosh_bridge::ethercat::EthercatConfig>,
}

impl Profile {
    /// Read and check a profile; errors as `path: field: reason`.
    pub fn load(path: &Path) -> Result<Self, CliError> {
        let mut p: Profile =
            slosh_scenario::load_toml(path).map_err(|e| CliError::Input(e.to_string()))?;
        let bad = |field: &str, reason: String| {
            CliError::Input(format!("{}: {field}: {reason}", path.display()))
        };
        if let Some(f) = p.fifo {
            if !(0..=99).contains(&f) {
                return Err(bad("fifo", format!("must be 0 (off) or 1..=99, got {f}")));
            }
        }
        if let Some(s) = p.spin_us {
            if s >= 1000 {
                return Err(bad(
                    "spin_us",
                    format!("must be below the 1000 µs period, got {s}"),
                ));
            }
        }
        if let Some(b) = &p.bridge {
            let choice = b.check().map_err(|(field, why)| bad(&field, why))?;
            p.bridge_kind = choice.kind;
            p.ethercat = choice.ethercat;
        }
        if let Some(v) = &p.virtual_rig {
            v.check().map_err(|(field, why)| bad(&field, why))?;
            if p.ethercat.is_none() {
                return Err(bad(
                    "virtual_rig",
                    "needs [bridge] kind = \"ethercat\" and its [bridge.ethercat] (the bridge's end of the link)".into(),
                ));
            }
        }
        p.path = path.to_path_buf();
        if let Some(pl) = &p.placement {
            parse_affinity(&affinity_of(pl)).map_err(|e| {
                let why = e.to_string();
                bad(
                    "placement",
                    why.trim_start_matches("--affinity: ").to_string(),
                )
            })?;
        }
        Ok(p)
    }

    /// Put the profile's settings into the run's arguments (the flags it
    /// sets conflict with `--profile`, so nothing given is overridden).
    pub fn apply(&self, a: &mut Args) {
        if let Some(pl) = &self.placement {
            a.affinity = affinity_of(pl);
        }
        if let Some(f) = self.fifo {
            a.fifo = f;
        }
        if let Some(l) = self.mlockall {
            a.no_mlock = !l;
        }
        if let Some(s) = self.spin_us {
            a.spin_us = s;
        }
        if let Some(r) = self.recorder {
            a.record_in_out = r;
        }
        a.bridge = self.bridge_kind;
        if self.bridge_kind == BridgeKind::Ethercat {
            a.bridge_profile = Some(self.path.clone());
        }
        a.virtual_rig = self.virtual_rig.clone().zip(self.ethercat.clone());
    }
}

/// A placement table as `--affinity` text (empty: leave it to the kernel).
pub fn affinity_of(placement: &BTreeMap<String, usize>) -> String {
    if placement.is_empty() {
        return "none".into();
    }
    placement
        .iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect::<Vec<_>>()
        .join(",")
}
