//! What a log holds: its header and its records.

use serde::{Deserialize, Serialize};
use slosh_reference::Trajectory;
use slosh_wire::{
    Actuation, Command, Control, Estimate, Measurement, ReplanMsg, Status, TrajectorySample,
};

/// First bytes of every log.
pub const MAGIC: &[u8; 8] = b"SLOSHLOG";
/// Version of the frame and record layout; a reader refuses others
/// (4: a log that was finished ends with an empty frame, the end marker;
/// 5: the header has the monotonic instant of its wall-clock start).
pub const FORMAT_VERSION: u32 = 5;

/// Where a log came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// [`FORMAT_VERSION`] of the writer.
    pub format: u32,
    /// slosh's version (Cargo) of the writer.
    pub slosh_version: String,
    /// Git revision the writer was built from ("unknown" outside git).
    pub git_rev: String,
    /// Layout tag of the wire samples (`slosh_wire::LAYOUT_TAG`): a plan
    /// record's bytes are a `Trajectory` of this layout.
    pub layout_tag: String,
    /// Run name.
    pub run: String,
    /// `realtime`, `lockstep` or `sim`.
    pub mode: String,
    /// Path of the scenario as given.
    pub scenario_path: String,
    /// The scenario file's text.
    pub scenario_text: String,
    /// Controller law of the run and its CBF form ("none" without).
    pub controller: String,
    /// CBF form.
    pub cbf: String,
    /// Wall-clock start, ms since the Unix epoch.
    pub created_unix_ms: u64,
    /// CLOCK_MONOTONIC (ns) at `created_unix_ms`: a record's `recv_ns`
    /// is at `created_unix_ms` + (`recv_ns` − this). 0 in a log without a
    /// clock, whose `recv_ns` are plan times.
    pub created_monotonic_ns: u64,
}

/// What a replay's run name adds to the recorded run's.
const REPLAY_MARK: &str = " (replay: ";

impl Header {
    /// The header of a replay of this log under `controller` and `cbf`:
    /// the same scenario and clock, the run named as a replay of this one.
    pub fn replayed(&self, controller: &str, cbf: &str) -> Self {
        Self {
            run: format!("{}{REPLAY_MARK}{controller}, cbf {cbf})", self.run),
            controller: controller.into(),
            cbf: cbf.into(),
            ..self.clone()
        }
    }

    /// A replay's log ([`Header::replayed`]): its measurements are the
    /// recorded run's, only what the stages computed from them differs.
    pub fn is_replay(&self) -> bool {
        self.run.contains(REPLAY_MARK)
    }

    /// When a record received at `recv_ns` was received, in ns since the
    /// Unix epoch (a log without a clock: its start plus the plan time).
    pub fn unix_ns(&self, recv_ns: u64) -> u64 {
        let start = self.created_unix_ms.saturating_mul(1_000_000);
        if self.created_monotonic_ns == 0 {
            return start.saturating_add(recv_ns);
        }
        let since = recv_ns as i128 - self.created_monotonic_ns as i128;
        (start as i128 + since).clamp(0, u64::MAX as i128) as u64
    }
}

/// One sample as it travelled on its topic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Sample {
    /// Plant → observer.
    Measurement(Measurement),
    /// Observer → controllers, safety filter.
    Estimate(Estimate),
    /// A controller (active or shadow) → safety filter.
    Command(Command),
    /// Safety filter → plant.
    Actuation(Actuation),
    /// A process' state.
    Status(Status),
    /// Launcher or tool → processes.
    Control(Control),
    /// A plan (the first one, or a replan) and its epoch.
    Plan(PlanRecord),
    /// A replan request or its answer.
    Replan(ReplanMessage),
}

impl Sample {
    /// Topic name (the CSV file's stem).
    pub fn topic(&self) -> &'static str {
        match self {
            Sample::Measurement(_) => "measurement",
            Sample::Estimate(_) => "estimate",
            Sample::Command(_) => "command",
            Sample::Actuation(_) => "actuation",
            Sample::Status(_) => "status",
            Sample::Control(_) => "control",
            Sample::Plan(_) => "plan",
            Sample::Replan(_) => "replan",
        }
    }
}

/// One record: a sample and when the recorder took it (CLOCK_MONOTONIC ns;
/// in a sim log, the cycle's plan time in ns).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Record {
    /// When it was received (ns).
    pub recv_ns: u64,
    /// The sample.
    pub sample: Sample,
}

impl Record {
    /// A record of a log without a clock (`slosh sim`, `slosh replay`),
    /// stamped with its cycle's plan time `t` (s) in ns.
    pub fn at_plan_time(t: f64, sample: Sample) -> Self {
        Self {
            recv_ns: (t * 1e9).round().max(0.0) as u64,
            sample,
        }
    }
}

/// A plan as published: its epoch and the trajectory's bytes (the fixed
/// `#[repr(C)]` layout named by [`Header::layout_tag`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanRecord {
    /// Epoch: 1 = the first plan, +1 per replan.
    pub seq: u64,
    /// When it was published (ns).
    pub published_ns: u64,
    /// First cycle on this plan.
    pub switch_cycle: u64,
    /// Replan request answered (0: none).
    pub request: u64,
    /// Start of the plan on the run's clock (s).
    pub t0: f64,
    /// Its end (s).
    pub t_end: f64,
    /// `Trajectory` bytes.
    pub bytes: Vec<u8>,
}

impl PlanRecord {
    /// The record of a published plan.
    pub fn of(s: &TrajectorySample) -> Self {
        Self::from_trajectory(
            s.seq,
            s.published_ns,
            s.switch_cycle,
            s.request,
            &s.trajectory,
        )
    }

    /// The record of a plan with its epoch `seq`.
    pub fn from_trajectory(
        seq: u64,
        published_ns: u64,
        switch_cycle: u64,
        request: u64,
        tr: &Trajectory,
    ) -> Self {
        // SAFETY: Trajectory is #[repr(C)] plain data of u32 pairs and f64
        // fields without padding, so every byte is initialised.
        let bytes = unsafe {
            core::slice::from_raw_parts(
                (tr as *const Trajectory).cast::<u8>(),
                core::mem::size_of::<Trajectory>(),
            )
        }
        .to_vec();
        Self {
            seq,
            published_ns,
            switch_cycle,
            request,
            t0: tr.t0,
            t_end: tr.t0 + tr.t_f,
            bytes,
        }
    }

    /// The trajectory, if the bytes are one of this build's layout.
    pub fn trajectory(&self) -> Option<Box<Trajectory>> {
        if self.bytes.len() != core::mem::size_of::<Trajectory>() {
            return None;
        }
        let mut tr = Trajectory::boxed_zeroed();
        // SAFETY: same size, Trajectory is plain data: every bit pattern of
        // its f64/u64 fields is a value (validity is checked by the caller
        // through Trajectory::validate).
        unsafe {
            core::ptr::copy_nonoverlapping(
                self.bytes.as_ptr(),
                (&mut *tr as *mut Trajectory).cast::<u8>(),
                self.bytes.len(),
            );
        }
        Some(tr)
    }
}

/// A replan request or answer, with its reason as text.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplanMessage {
    /// Sender's counter.
    pub seq: u64,
    /// When it was sent (ns).
    pub stamp_ns: u64,
    /// Request id.
    pub request: u64,
    /// `slosh_wire::replan_kind`.
    pub kind: u32,
    /// New goal (m).
    pub goal: [f64; 2],
    /// Obstacles added: [kind, a, b, c, d] each.
    pub obstacles: Vec<[f64; 5]>,
    /// Requested lead (s).
    pub lead_s: f64,
    /// Answer: switch time (s).
    pub t_s: f64,
    /// Answer: new end (s).
    pub t_end: f64,
    /// Answer: planning time (ms).
    pub solve_ms: f64,
    /// Answer: first cycle on the new plan.
    pub switch_cycle: u64,
    /// Answer: why refused.
    pub reason: String,
}

impl From<&ReplanMsg> for ReplanMessage {
    fn from(m: &ReplanMsg) -> Self {
        let n = (m.n_obstacles as usize).min(m.obstacles.len());
        Self {
            seq: m.seq,
            stamp_ns: m.stamp_ns,
            request: m.request,
            kind: m.kind,
            goal: m.goal,
            obstacles: m.obstacles[..n].to_vec(),
            lead_s: m.lead_s,
            t_s: m.t_s,
            t_end: m.t_end,
            solve_ms: m.solve_ms,
            switch_cycle: m.switch_cycle,
            reason: m.reason().to_string(),
        }
    }
}
