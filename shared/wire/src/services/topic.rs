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
    /// Planner → controllers, safety filter, plant, launcher (history 1).
    Trajectory,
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
    /// Subscriber buffer (newest overwrites oldest when full).
    pub buffer: usize,
}

impl Topic {
    /// All topics.
    pub const ALL: [Topic; 7] = [
        Topic::Measurement,
        Topic::Estimate,
        Topic::Command,
        Topic::Actuation,
        Topic::Trajectory,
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
            Topic::Status => "status",
            Topic::Control => "control",
        }
    }

    /// The settings. Cycle topics keep no history (a late sample is useless)
    /// and a small overwriting buffer (a consumer that fell behind reads the
    /// newest and skips the rest).
    pub fn settings(self) -> TopicSettings {
        let s = |max_publishers, max_subscribers, history, buffer| TopicSettings {
            max_publishers,
            max_subscribers,
            history,
            buffer,
        };
        match self {
            Topic::Measurement => s(1, 4, 0, 4),
            Topic::Estimate => s(1, 8, 0, 4),
            // Active controller plus shadows during a swap.
            Topic::Command => s(4, 4, 0, 8),
            // The one publisher: the safety filter.
            // Subscribers: plant, old and new controller (u_prev for the
            // bumpless start), tools.
            Topic::Actuation => s(1, 6, 0, 4),
            // Published once; kept for late joiners (a swapped-in controller).
            Topic::Trajectory => s(1, 8, 1, 1),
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
impl Topical for Status {
    const TOPIC: Topic = Topic::Status;
}
impl Topical for Control {
    const TOPIC: Topic = Topic::Control;
}
