//! Between the wire samples and the stages: one definition each, shared by
//! the processes and by `slosh replay`, which runs the same stages offline.

use slosh_control::gate::{CommandIn, Decision, Veto};
use slosh_model::Q4;
use slosh_wire::actuation_flags::{MODIFIED, REFUSED, SILENT, VETO};
use slosh_wire::{Actuation, Basis, Chain, Command, Estimate, NO_ESTIMATE};

/// The stages' estimate of a wire estimate.
pub fn estimate_of(e: &Estimate) -> slosh_control::Estimate {
    slosh_control::Estimate {
        q1: Q4::from(e.q1),
        q2: Q4::from(e.q2),
        q3: Q4::from(e.q3),
    }
}

/// The gate's view of a received command.
pub fn command_in(c: &Command) -> CommandIn {
    CommandIn {
        controller_id: c.controller_id,
        seq: c.seq,
        u: slosh_model::Input::new(c.u[0], c.u[1]),
        u_law: slosh_model::Input::new(c.u_law[0], c.u_law[1]),
        published_ns: c.chain.c_pub,
    }
}

/// [`slosh_wire::actuation_flags`] of a decision.
pub fn flags_of(d: &Decision) -> u32 {
    let mut flags = match d.veto {
        Some(Veto::CbfModified) => MODIFIED,
        Some(Veto::Missing) => VETO | SILENT,
        Some(_) => VETO | REFUSED,
        None => 0,
    };
    if d.fallback {
        flags |= VETO;
    }
    flags
}

/// Actuation{k} of the gate's decision on `cmds` (stamps in `chain`).
pub fn actuation_of(
    k: u64,
    dt: f64,
    d: &Decision,
    cmds: &[CommandIn],
    fed: Option<u64>,
    chain: Chain,
) -> Actuation {
    let u_nominal = cmds
        .iter()
        .find(|c| c.controller_id == d.active)
        .map_or([f64::NAN; 2], |c| [c.u.x, c.u.y]);
    Actuation {
        seq: k,
        t: k as f64 * dt,
        u: [d.u.x, d.u.y],
        u_nominal,
        h: d.h,
        flags: flags_of(d),
        active_controller: if d.fallback { 0 } else { d.active },
        chain,
        basis: basis_of(d, cmds, fed),
    }
}

/// The inputs of a decision: `cmds` collected, the newest estimate `fed`.
pub fn basis_of(d: &Decision, cmds: &[CommandIn], fed: Option<u64>) -> Basis {
    let mut b = Basis {
        estimate: fed.unwrap_or(NO_ESTIMATE),
        shadow: d.shadow.unwrap_or(0),
        ..Basis::default()
    };
    for c in cmds {
        b.push(c.controller_id, c.seq);
    }
    b
}
