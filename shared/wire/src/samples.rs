//! The samples of one cycle. All are `#[repr(C)]`, `Copy`, fixed-size and
//! free of implicit padding (every field is 8 bytes, or 4-byte pairs), so the
//! same bytes mean the same thing in every process built from these sources.
//!
//! Units: positions m, velocities m/s, accelerations m/s², time on the plan
//! `t` in s, every `*_ns` stamp in CLOCK_MONOTONIC nanoseconds (the same clock
//! in every process of the machine, so stamps from different processes can be
//! subtracted).

use iceoryx2::prelude::ZeroCopySend;

/// Stamps of one cycle, filled stage by stage along the chain
/// plant → eso → controller → safety → plant. Each sample carries the stamps
/// of its predecessors, so the plant gets every hop of cycle k in
/// Actuation{k}. 0 = not stamped.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[repr(C)]
#[type_name("slosh::Chain")]
pub struct Chain {
    /// Plant published Measurement{k} (ns).
    pub m_pub: u64,
    /// ESO received Measurement{k} (ns).
    pub e_recv: u64,
    /// ESO published Estimate{k} (ns).
    pub e_pub: u64,
    /// Controller received Estimate{k} (ns).
    pub c_recv: u64,
    /// Controller published Command{k} (ns).
    pub c_pub: u64,
    /// Safety filter received Command{k} (ns).
    pub a_recv: u64,
    /// Safety filter published Actuation{k} (ns).
    pub a_pub: u64,
}

/// Measurement{k}: what the plant/servo bridge sampled at the start of period k.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[repr(C)]
#[type_name("slosh::Measurement")]
pub struct Measurement {
    /// Cycle index k (0 = first period).
    pub seq: u64,
    /// Time on the plan t_k = k / rate (s).
    pub t: f64,
    /// Measured q = [x1, y1, x0, y0] (m).
    pub q: [f64; 4],
    /// Input the plant applied over the previous period, u_{k−1} (m/s²).
    pub u_applied: [f64; 2],
    /// Scheduled start of period k (ns); 0 in lockstep.
    pub deadline_ns: u64,
    /// Stamps of this cycle (only `m_pub` set).
    pub chain: Chain,
}

/// Estimate{k}: the ESO's state after processing Measurement{k}.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[repr(C)]
#[type_name("slosh::Estimate")]
pub struct Estimate {
    /// Cycle index k.
    pub seq: u64,
    /// Time on the plan t_k (s).
    pub t: f64,
    /// Estimated q = [x1, y1, x0, y0] (m).
    pub q1: [f64; 4],
    /// Estimated q̇ (m/s).
    pub q2: [f64; 4],
    /// Estimated lumped disturbance (extended state, m/s²).
    pub q3: [f64; 4],
    /// Stamps up to `e_pub`.
    pub chain: Chain,
}

/// Command{k}: a controller's nominal input for cycle k.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[repr(C)]
#[type_name("slosh::Command")]
pub struct Command {
    /// Cycle index k (must equal the Estimate's).
    pub seq: u64,
    /// Time on the plan t_k (s).
    pub t: f64,
    /// Id of the controller that computed it (`--id`); the safety filter
    /// applies only the active id, others run in shadow.
    pub controller_id: u32,
    /// Law of the controller ([`Law`] as u32).
    pub law: u32,
    /// Nominal input u = [ux, uy] (m/s²). A shadow (warming up for a swap)
    /// sends u_{k−1}, the input the plant applies now, so the switch is
    /// bumpless; it arms its own bumpless start when it sees it is active.
    pub u: [f64; 2],
    /// The law's own output for this cycle, saturated at the actuator
    /// bound (= `u` once active, apart from the fading bumpless offset): the
    /// safety filter refuses a shadow whose law output is not finite.
    pub u_law: [f64; 2],
    /// Seq of the Actuation a shadow took as u_{k−1} for this command
    /// ([`NO_ACTUATION`]: none, or an active controller, which does not use
    /// it); what `slosh replay` feeds the shadow again.
    pub applied_seq: u64,
    /// Stamps up to `c_pub`.
    pub chain: Chain,
}

/// [`Command::applied_seq`] of a command that used no Actuation.
pub const NO_ACTUATION: u64 = u64::MAX;

/// Controller law codes carried in [`Command::law`]: [`Law::code`].
pub use slosh_scenario::Law;

/// Actuation{k}: the filtered input the plant applies over period k. Exactly
/// one publisher (the safety filter).
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[repr(C)]
#[type_name("slosh::Actuation")]
pub struct Actuation {
    /// Cycle index k.
    pub seq: u64,
    /// Time on the plan t_k (s).
    pub t: f64,
    /// Applied input u = [ux, uy] (m/s²).
    pub u: [f64; 2],
    /// The active controller's nominal input before filtering (m/s²).
    pub u_nominal: [f64; 2],
    /// CBF value h(x̂) at the estimate (m²; ≥ 0 is safe).
    pub h: f64,
    /// [`actuation_flags`] bits.
    pub flags: u32,
    /// Id of the controller whose command was used (0: fallback only).
    pub active_controller: u32,
    /// Stamps up to `a_pub`.
    pub chain: Chain,
    /// The inputs the decision was made on.
    pub basis: Basis,
}

/// Commands at most in one decision's [`Basis`] (active, shadow, strangers).
pub const BASIS_COMMANDS: usize = 8;

/// [`Basis::estimate`] before any estimate was fed.
pub const NO_ESTIMATE: u64 = u64::MAX;

/// What the safety filter decided cycle k on, so that `slosh replay` feeds
/// its gate exactly that: a publish stamp before the decision does not
/// prove a sample had arrived (a process preempted between stamping and
/// sending publishes an older stamp later).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, serde::Serialize, serde::Deserialize)]
#[repr(C)]
#[type_name("slosh::Basis")]
pub struct Basis {
    /// Seq of the newest estimate fed to the gate by then ([`NO_ESTIMATE`]).
    pub estimate: u64,
    /// The shadow whose command this cycle judged (0: no swap under way).
    pub shadow: u32,
    /// How many of `ids` and `seqs` are used.
    pub n: u32,
    /// Controller id of each command collected for the cycle.
    pub ids: [u32; BASIS_COMMANDS],
    /// The seq each of those commands carried.
    pub seqs: [u64; BASIS_COMMANDS],
}

impl Default for Basis {
    fn default() -> Self {
        Self {
            estimate: NO_ESTIMATE,
            shadow: 0,
            n: 0,
            ids: [0; BASIS_COMMANDS],
            seqs: [0; BASIS_COMMANDS],
        }
    }
}

impl Basis {
    /// A decision on estimate `estimate` and one command, (`id`, `seq`).
    pub fn single(estimate: u64, id: u32, seq: u64) -> Self {
        let mut b = Self {
            estimate,
            ..Self::default()
        };
        b.push(id, seq);
        b
    }

    /// One more command collected (beyond [`BASIS_COMMANDS`]: not kept).
    pub fn push(&mut self, id: u32, seq: u64) {
        let n = self.n as usize;
        if n < BASIS_COMMANDS {
            self.ids[n] = id;
            self.seqs[n] = seq;
            self.n += 1;
        }
    }

    /// The commands: (controller id, seq).
    pub fn commands(&self) -> impl Iterator<Item = (u32, u64)> + '_ {
        let n = (self.n as usize).min(BASIS_COMMANDS);
        self.ids[..n]
            .iter()
            .copied()
            .zip(self.seqs[..n].iter().copied())
    }
}

/// Bits of [`Actuation::flags`].
pub mod actuation_flags {
    /// The CBF changed the nominal input.
    pub const MODIFIED: u32 = 1;
    /// The active controller's command was not used: u comes from the
    /// fallback law (the reason is one of the bits below).
    pub const VETO: u32 = 2;
    /// The command failed the checks (non-finite, beyond the actuator bound).
    pub const REFUSED: u32 = 4;
    /// No command from the active controller within its timeout.
    pub const SILENT: u32 = 8;
}

/// Which process a [`Status`](crate::Status) or a [`Control`] target refers to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u32)]
pub enum ProcessKind {
    /// The plant / servo bridge.
    Plant = 1,
    /// The extended state observer.
    Eso = 2,
    /// A controller.
    Controller = 3,
    /// The safety filter.
    Safety = 4,
    /// The planner.
    Planner = 5,
    /// The launcher.
    Launcher = 6,
    /// The flight recorder.
    Recorder = 7,
}

impl ProcessKind {
    /// All kinds in chain order.
    pub const ALL: [ProcessKind; 7] = [
        ProcessKind::Plant,
        ProcessKind::Eso,
        ProcessKind::Controller,
        ProcessKind::Safety,
        ProcessKind::Planner,
        ProcessKind::Launcher,
        ProcessKind::Recorder,
    ];
    /// From the wire code.
    pub fn from_u32(v: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u32 == v)
    }
    /// Short name, also the binary's suffix (`slosh-<name>`).
    pub fn name(self) -> &'static str {
        match self {
            ProcessKind::Plant => "plant",
            ProcessKind::Eso => "eso",
            ProcessKind::Controller => "controller",
            ProcessKind::Safety => "safety",
            ProcessKind::Planner => "planner",
            ProcessKind::Launcher => "launcher",
            ProcessKind::Recorder => "recorder",
        }
    }
}

/// Codes carried in [`ReplanMsg::kind`].
pub mod replan_kind {
    /// From a tool to the planner: replan to `goal`, adding `obstacles`.
    pub const REQUEST: u32 = 1;
    /// From the planner: the new plan is published (`t_s`, `t_end`).
    pub const ACCEPTED: u32 = 2;
    /// From the planner: no new plan; the old one goes on (`reason`).
    pub const REFUSED: u32 = 3;
    /// From a tool to the planner: drop the replans whose switch is still
    /// ahead; the plan in force goes on (answered ACCEPTED with the dropped
    /// switch time in `t_s`, or REFUSED).
    pub const CANCEL: u32 = 4;

    /// A kind's name (exports, logs), None for a code not listed here.
    pub fn name(code: u32) -> Option<&'static str> {
        Some(match code {
            REQUEST => "request",
            ACCEPTED => "accepted",
            REFUSED => "refused",
            CANCEL => "cancel",
            _ => return None,
        })
    }
}

/// Obstacles one replan request can add.
pub const MAX_REPLAN_OBSTACLES: usize = 8;
/// `obstacles[i][0]`: a rectangle [x_min, x_max, y_min, y_max].
pub const OBSTACLE_RECT: f64 = 1.0;
/// `obstacles[i][0]`: a circle [cx, cy, r, 0].
pub const OBSTACLE_CIRCLE: f64 = 2.0;
/// Bytes of [`ReplanMsg::reason`].
pub const REPLAN_REASON_LEN: usize = 192;

/// A replan request and its answer (the same sample type both ways).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("slosh::ReplanMsg")]
pub struct ReplanMsg {
    /// The sender's counter.
    pub seq: u64,
    /// When it was sent (ns).
    pub stamp_ns: u64,
    /// Request id, chosen by the requester; the answer repeats it.
    pub request: u64,
    /// [`replan_kind`] value.
    pub kind: u32,
    /// Obstacles in use in `obstacles`.
    pub n_obstacles: u32,
    /// New goal of the container (m).
    pub goal: [f64; 2],
    /// [kind, a, b, c, d]: [`OBSTACLE_RECT`] or [`OBSTACLE_CIRCLE`] (m).
    pub obstacles: [[f64; 5]; MAX_REPLAN_OBSTACLES],
    /// Request: seconds ahead of the loop's time to switch (≤ 0: the
    /// scenario's planner.replan_lead_s).
    pub lead_s: f64,
    /// Answer: switch time t_s on the run's clock (s).
    pub t_s: f64,
    /// Answer: the new plan's end (s).
    pub t_end: f64,
    /// Answer: planning time (ms).
    pub solve_ms: f64,
    /// Answer: first cycle on the new plan.
    pub switch_cycle: u64,
    /// Answer: why it was refused, UTF-8, zero-padded.
    pub reason: [u8; REPLAN_REASON_LEN],
}

impl Default for ReplanMsg {
    fn default() -> Self {
        Self {
            seq: 0,
            stamp_ns: 0,
            request: 0,
            kind: 0,
            n_obstacles: 0,
            goal: [0.0; 2],
            obstacles: [[0.0; 5]; MAX_REPLAN_OBSTACLES],
            lead_s: 0.0,
            t_s: 0.0,
            t_end: 0.0,
            solve_ms: 0.0,
            switch_cycle: 0,
            reason: [0; REPLAN_REASON_LEN],
        }
    }
}

impl ReplanMsg {
    /// A request: `id` chosen by the requester, the new goal, obstacles to
    /// add (at most [`MAX_REPLAN_OBSTACLES`]), the lead (≤ 0: default).
    pub fn request(
        id: u64,
        goal: [f64; 2],
        obstacles: &[slosh_scenario::Obstacle],
        lead_s: f64,
    ) -> Result<Self, String> {
        if obstacles.len() > MAX_REPLAN_OBSTACLES {
            return Err(format!(
                "{} obstacles, at most {MAX_REPLAN_OBSTACLES} per request",
                obstacles.len()
            ));
        }
        let mut m = Self {
            request: id,
            kind: replan_kind::REQUEST,
            n_obstacles: obstacles.len() as u32,
            goal,
            lead_s,
            ..Default::default()
        };
        for (slot, o) in m.obstacles.iter_mut().zip(obstacles) {
            *slot = match *o {
                slosh_scenario::Obstacle::Rect {
                    x_min,
                    x_max,
                    y_min,
                    y_max,
                } => [OBSTACLE_RECT, x_min, x_max, y_min, y_max],
                slosh_scenario::Obstacle::Circle { cx, cy, r } => [OBSTACLE_CIRCLE, cx, cy, r, 0.0],
            };
        }
        Ok(m)
    }

    /// A cancel request: `id` chosen by the requester.
    pub fn cancel(id: u64) -> Self {
        Self {
            request: id,
            kind: replan_kind::CANCEL,
            ..Default::default()
        }
    }

    /// The obstacles of a request; an unknown kind is an error.
    pub fn obstacles(&self) -> Result<Vec<slosh_scenario::Obstacle>, String> {
        let n = (self.n_obstacles as usize).min(MAX_REPLAN_OBSTACLES);
        self.obstacles[..n]
            .iter()
            .map(|o| match o[0] {
                k if k == OBSTACLE_RECT => Ok(slosh_scenario::Obstacle::Rect {
                    x_min: o[1],
                    x_max: o[2],
                    y_min: o[3],
                    y_max: o[4],
                }),
                k if k == OBSTACLE_CIRCLE => Ok(slosh_scenario::Obstacle::Circle {
                    cx: o[1],
                    cy: o[2],
                    r: o[3],
                }),
                k => Err(format!("obstacle kind {k} unknown")),
            })
            .collect()
    }

    /// Store `text` as the reason (cut at a character boundary to fit).
    pub fn set_reason(&mut self, text: &str) {
        let mut end = text.len().min(REPLAN_REASON_LEN);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        self.reason = [0; REPLAN_REASON_LEN];
        self.reason[..end].copy_from_slice(&text.as_bytes()[..end]);
    }

    /// The reason as text.
    pub fn reason(&self) -> &str {
        let n = self
            .reason
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(REPLAN_REASON_LEN);
        std::str::from_utf8(&self.reason[..n]).unwrap_or("(reason not UTF-8)")
    }
}

/// Control codes carried in [`Control::kind`].
pub mod control_kind {
    /// Start cycling: `arg` = number of cycles (0 = until STOP), `stamp_ns`
    /// = when the launcher sent it; the plant starts period 0 at `arg_ns`;
    /// `arg_f64` = [`START_FOLLOW_PLAN`]: the run ends loop.settle_s after
    /// the last plan's end instead (a replan moves it).
    pub const START: u32 = 1;
    /// `arg_f64` of START: follow the plan's end.
    pub const START_FOLLOW_PLAN: f64 = 1.0;
    /// Stop and write statistics (target 0 = everyone; target Controller
    /// with `arg` = id: that controller only, `arg` = 0: every controller).
    pub const STOP: u32 = 2;
    /// To the safety filter: start a swap to controller `arg` (shadow
    /// warm-up, then the switch at a cycle boundary); `arg` = 0 or the
    /// active id is ignored (a warm-up is dropped by [`CANCEL_SWAP`]).
    pub const SWAP: u32 = 3;
    /// To the launcher (from `slosh swap`): start a controller of law
    /// `arg` ([`Law`](super::Law) code) in shadow and swap to it; `arg_f64`
    /// unused. With `--gains`, `slosh swap` first writes them to the user's
    /// runtime directory as `<run>.swap-<seq>.toml`, where the launcher
    /// looks for request `seq`'s.
    pub const SWAP_REQUEST: u32 = 5;
    /// To the safety filter: controller `arg` is gone (its process died):
    /// drop its scheduled warm-up and abort the one under way if it is its.
    pub const CANCEL_SWAP: u32 = 7;
    /// To the safety filter: from now on the fallback brakes the container
    /// to rest instead of following the reference (policy `stop`).
    pub const BRAKE: u32 = 8;

    /// Every code, for the layout tag (4 and 6 were INJECT and SAFE_STOP,
    /// which nothing sent).
    pub const ALL: [u32; 6] = [START, STOP, SWAP, SWAP_REQUEST, CANCEL_SWAP, BRAKE];

    /// A kind's name (exports, logs), None for a code not listed here.
    pub fn name(code: u32) -> Option<&'static str> {
        Some(match code {
            START => "start",
            STOP => "stop",
            SWAP => "swap",
            SWAP_REQUEST => "swap_request",
            CANCEL_SWAP => "cancel_swap",
            BRAKE => "brake",
            _ => return None,
        })
    }
}

/// A command from the launcher/supervisor to the processes.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[repr(C)]
#[type_name("slosh::Control")]
pub struct Control {
    /// Monotonic counter of control samples.
    pub seq: u64,
    /// When it was sent (ns).
    pub stamp_ns: u64,
    /// [`control_kind`] value.
    pub kind: u32,
    /// [`ProcessKind`] as u32 addressed, 0 = all.
    pub target: u32,
    /// Integer argument (cycles for START, controller id for SWAP).
    pub arg: u64,
    /// Time argument (ns): START's period-0 instant in realtime.
    pub arg_ns: u64,
    /// Real argument (spare).
    pub arg_f64: f64,
}

/// The planned reference (slosh-plan's fixed-capacity POD), published
/// once by the planner with history 1.
pub use slosh_reference::Trajectory;

/// Trajectory{}: a plan of the planner, one fixed-size sample. The first
/// plan has seq 1 and t0 = 0; each replan a higher seq and its t0, and
/// every stage takes it from the first cycle with t_k ≥ t0 (see
/// `slosh_reference::Schedule`).
#[derive(Debug, Clone, Copy)]
#[repr(C)]
pub struct TrajectorySample {
    /// Counter of plans published (1 = first): the plan's epoch.
    pub seq: u64,
    /// When it was published (ns).
    pub published_ns: u64,
    /// First cycle on this plan (0 for the first plan).
    pub switch_cycle: u64,
    /// The [`ReplanMsg::request`] it answers (0: the first plan or a
    /// scheduled replan).
    pub request: u64,
    /// The plan; evaluate with `slosh_model::Reference::at`.
    pub trajectory: Trajectory,
}

// SAFETY: TrajectorySample is #[repr(C)], Copy, and contains only f64/u64
// fields and fixed-size arrays of them (the Trajectory is a #[repr(C)] POD
// without pointers, references or heap data), so its bytes are meaningful in
// any process that maps them; the derive cannot be used because it cannot
// see into the foreign Trajectory type. The layout tag includes its size and
// alignment.
unsafe impl ZeroCopySend for TrajectorySample {
    unsafe fn type_name() -> &'static str {
        "slosh::TrajectorySample"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every code of `codes` has its own name, and no other code below 64.
    fn names_cover(name: fn(u32) -> Option<&'static str>, codes: &[u32]) {
        let mut seen: Vec<&str> = codes
            .iter()
            .map(|&c| name(c).unwrap_or_else(|| panic!("code {c} has no name")))
            .collect();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), codes.len(), "a name used twice");
        for c in (0..64).filter(|c| !codes.contains(c)) {
            assert_eq!(name(c), None, "code {c} is not listed but named");
        }
    }

    #[test]
    fn every_state_control_and_replan_code_has_one_name() {
        names_cover(crate::status_state::name, &crate::status_state::ALL);
        names_cover(control_kind::name, &control_kind::ALL);
        use replan_kind::{ACCEPTED, CANCEL, REFUSED, REQUEST};
        names_cover(replan_kind::name, &[REQUEST, ACCEPTED, REFUSED, CANCEL]);
    }
}
