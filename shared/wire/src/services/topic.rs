//! The topics of a stack, their quality-of-service settings, and the
//! sample type bound to each.

use super::*;

/// The topics of one stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// Plant → ESO.
    Measurement,
    /// ESO → controllers, safety filter.
    Estimate,
    /// Controllers → safety filter.
    Command,
    /// Safety filter → plant (exactly one publisher).
    Actuation,
    /// Planner → controllers, safety filter, plant, launcher: the plan and
    /// the replans after it (history: every plan still held).
    Trajectory,
    /// `slosh retarget` → planner (requests), planner → tools (answers).
    Replan,
    /// Every process → launcher.
    Status,
    /// Launcher → every process.
    Control,
}

/// Quality-of-service settings of a topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicSettings {
    /// Maximum publishers.
    pub max_publishers: usize,
    /// Maximum subscribers.
    pub max_subscribers: usize,
    /// Samples kept for late subscribers.
    pub history: usize,
    /// Subscriber buffer of the loop's processes (newest overwrites oldest
    /// when full).
    pub buffer: usize,
    /// Buffer of the flight recorder's subscriber (the service's maximum):
    /// it drains in batches and must not lose a sample when it is late.
    pub deep: usize,
    /// Samples one subscriber may hold at once.
    pub borrowed: usize,
}

/// Samples the recorder's subscriber holds per topic: 256 ms of one sample
/// per cycle at 1 kHz before the oldest is overwritten.
pub const RECORDER_BUFFER: usize = 256;

impl Topic {
    /// All topics.
    pub const ALL: [Topic; 8] = [
        Topic::Measurement,
        Topic::Estimate,
        Topic::Command,
        Topic::Actuation,
        Topic::Trajectory,
        Topic::Replan,
        Topic::Status,
        Topic::Control,
    ];

    /// Last element of the service name.
    pub fn name(self) -> &'static str {
        match self {
            Topic::Measurement => "measurement",
            Topic::Estimate => "estimate",
            Topic::Command => "command",
            Topic::Actuation => "actuation",
            Topic::Trajectory => "trajectory",
            Topic::Replan => "replan",
            Topic::Status => "status",
            Topic::Control => "control",
        }
    }

    /// The settings. Cycle topics keep no history (a late sample is useless)
    /// and a small overwriting buffer (a consumer that fell behind reads the
    /// newest and skips the rest).
    pub fn settings(self) -> TopicSettings {
        // One subscriber more than the loop needs: the recorder's.
        let s = |max_publishers, max_subscribers: usize, history, buffer| TopicSettings {
            max_publishers,
            max_subscribers: max_subscribers + 1,
            history,
            buffer,
            deep: RECORDER_BUFFER,
            borrowed: 2,
        };
        // A stage holds every plan of its schedule in place, and one more
        // arriving.
        let held = slosh_reference::SCHEDULE_CAPACITY;
        match self {
            // Subscribers: the ESO, the safety filter, the planner (the
            // loop's time for a replan), tools.
            Topic::Measurement => s(1, 5, 0, 4),
            Topic::Estimate => s(1, 8, 0, 4),
            // Active controller plus shadows during a swap.
            Topic::Command => s(4, 4, 0, 8),
            // The one publisher: the safety filter.
            // Subscribers: plant, old and new controller (u_prev for the
            // bumpless start), tools.
            Topic::Actuation => s(1, 6, 0, 4),
            // Kept for late joiners (a swapped-in controller).
            // The recorder copies a plan out at once: no deep buffer of
            // 180 kB chunks.
            Topic::Trajectory => TopicSettings {
                borrowed: held + 1,
                deep: held,
                ..s(1, 8, held, held)
            },
            // The planner and a few tools at once.
            Topic::Replan => s(8, 8, 0, 8),
            Topic::Status => s(16, 4, 0, 64),
            // Launcher plus `slosh swap` tools.
            Topic::Control => s(4, 16, 0, 8),
        }
    }
}

/// A sample type bound to its topic.
pub trait Topical: Debug + Copy + ZeroCopySend + 'static {
    /// Its topic.
    const TOPIC: Topic;
}

impl Topical for Measurement {
    const TOPIC: Topic = Topic::Measurement;
}
impl Topical for Estimate {
    const TOPIC: Topic = Topic::Estimate;
}
impl Topical for Command {
    const TOPIC: Topic = Topic::Command;
}
impl Topical for Actuation {
    const TOPIC: Topic = Topic::Actuation;
}
impl Topical for TrajectorySample {
    const TOPIC: Topic = Topic::Trajectory;
}
impl Topical for ReplanMsg {
    const TOPIC: Topic = Topic::Replan;
}
impl Topical for Status {
    const TOPIC: Topic = Topic::Status;
}
impl Topical for Control {
    const TOPIC: Topic = Topic::Control;
}
