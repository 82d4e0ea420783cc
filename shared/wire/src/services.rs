//! Service names, settings and ports: the loop contract.
//!
//! Every topic is a publish-subscribe service plus an event service of the
//! same name (iceoryx2 keys a service by name *and* messaging pattern): the
//! publisher writes the sample into shared memory, then notifies; the
//! subscriber's process sleeps on the event's listener (epoll) and wakes
//! only when there is data.
//!
//! Names are `slosh/<run>/<topic>` and every process of a run uses an
//! iceoryx2 [`Config`] whose file prefix is `slosh_<run>_`, so two stacks
//! with different run names share nothing and a run's files in /dev/shm and
//! /tmp/iceoryx2 are recognisable.
//!
//! Every process opens every service with `open_or_create` and the settings
//! below, so whoever comes first creates it with the same settings and the
//! tag; the settings are minimum requirements for openers. The Actuation
//! service allows exactly one publisher: the safety filter takes that slot at
//! its start, any other would-be publisher fails.

use core::fmt::Debug;
use core::time::Duration;

use crate::variant::Slosh;
use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use iceoryx2::service::builder::event::{EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::{event as event_pf, publish_subscribe as pubsub_pf};

use crate::samples::*;
use crate::status::*;
use crate::tag::{wire_tag, TAG_KEY};

mod explain;
mod ports;
mod topic;

pub use explain::explain;

pub use ports::{Member, Pub, Sub};
pub use topic::{Topic, TopicSettings, Topical, RECORDER_BUFFER};

/// The largest event id of every event service: the stack notifies with
/// id 0 only, and each listener's every wake drains the counters of all
/// ids (an atomic swap each; iceoryx2's default is 255, 256 swaps a wake).
pub const EVENT_ID_MAX: usize = 0;

/// Longest run name accepted (the shm file names embed it).
pub const MAX_RUN_NAME: usize = 48;

/// Errors while setting up the wire. Each message is one line naming the
/// service and the reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    /// The run name cannot be used in service and file names.
    #[error("run name '{name}': {reason}")]
    RunName {
        /// The name given.
        name: String,
        /// Why it was refused.
        reason: String,
    },
    /// The service was created by a process with another layout tag.
    #[error(
        "service '{service}': wire layout tag mismatch: this process has {ours}, the running stack has {theirs}; \
         the processes were built from different sources, rebuild and restart them together"
    )]
    TagMismatch {
        /// Service name.
        service: String,
        /// This process' tag.
        ours: String,
        /// The tag stored in the service ("unknown" if unreadable).
        theirs: String,
    },
    /// Any other failure to open a service or create a port.
    #[error("service '{service}': {reason}")]
    Service {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        reason: String,
    },
    /// Node creation or another global iceoryx2 failure.
    #[error("iceoryx2: {0}")]
    Node(String),
}

/// Why a sample could not be published (the loop's hot path: the
/// iceoryx2 cause is kept as it is, nothing allocates).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SendError {
    /// No chunk could be loaned (the subscribers hold every sample).
    #[error("loan failed: {}", explain(.0))]
    Loan(iceoryx2::port::LoanError),
    /// The sample could not be delivered.
    #[error("send failed: {}", explain(.0))]
    Send(iceoryx2::port::SendError),
    /// The listeners could not be woken.
    #[error("notify failed: {}", explain(.0))]
    Notify(iceoryx2::port::notifier::NotifierNotifyError),
}

/// A validated run name: 1..=48 characters of `[A-Za-z0-9_-]`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunName(String);

impl RunName {
    /// Validate a run name.
    pub fn new(name: &str) -> Result<Self, WireError> {
        let bad = |reason: &str| WireError::RunName {
            name: name.into(),
            reason: reason.into(),
        };
        if name.is_empty() {
            return Err(bad("must not be empty"));
        }
        if name.len() > MAX_RUN_NAME {
            return Err(bad(&format!("longer than {MAX_RUN_NAME} characters")));
        }
        if !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return Err(bad("only letters, digits, '_' and '-' are allowed"));
        }
        Ok(Self(name.into()))
    }

    /// Make a valid run name out of arbitrary text (scenario names): bad
    /// characters become '-', the result is cut to fit `suffix`.
    pub fn sanitize(text: &str, suffix: &str) -> Self {
        let mut s: String = text
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                    c
                } else {
                    '-'
                }
            })
            .collect();
        if s.is_empty() {
            s.push_str("run");
        }
        s.truncate(MAX_RUN_NAME.saturating_sub(suffix.len() + 1).max(1));
        if !suffix.is_empty() {
            s.push('-');
            s.push_str(suffix);
        }
        Self(s)
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// Service name of a topic in this run: `slosh/<run>/<topic>`.
    pub fn service(&self, topic: Topic) -> String {
        format!("slosh/{}/{}", self.0, topic.name())
    }

    /// File prefix of this run's iceoryx2 resources.
    pub fn prefix(&self) -> String {
        format!("slosh_{}_", self.0)
    }

    /// The iceoryx2 configuration every process of this run uses.
    pub fn config(&self) -> Result<Config, WireError> {
        let mut c = Config::default();
        c.global.prefix = FileName::new(self.prefix().as_bytes())
            .map_err(|e| WireError::Node(format!("file prefix: {}", explain(&e))))?;
        Ok(c)
    }
}

impl core::fmt::Display for RunName {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Maximum nodes per service: five processes, shadows, launcher, tools.
const MAX_NODES: usize = 16;

/// One process' membership in a stack: its iceoryx2 node and its tag.
pub struct Stack {
    node: Node<Slosh>,
    run: RunName,
    config: Config,
    tag: String,
}

impl Stack {
    /// Join the stack of `run` as `process` (node name) with this binary's
    /// tag (or the hidden override). Cleans up nodes of crashed processes of
    /// the same run first, so a SIGKILLed run never blocks a restart.
    pub fn join(run: &RunName, process: &str) -> Result<Self, WireError> {
        Self::join_with_tag(run, process, &wire_tag())
    }

    /// Join with an explicit tag (tests).
    pub fn join_with_tag(run: &RunName, process: &str, tag: &str) -> Result<Self, WireError> {
        let config = run.config()?;
        let name = NodeName::new(process)
            .map_err(|e| WireError::Node(format!("node name '{process}': {}", explain(&e))))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .create::<Slosh>()
            .map_err(|e| {
                WireError::Node(format!("cannot create node '{process}': {}", explain(&e)))
            })?;
        let stack = Self {
            node,
            run: run.clone(),
            config,
            tag: tag.into(),
        };
        tighten_global_mgmt(run);
        stack.remove_dead_nodes();
        Ok(stack)
    }

    /// Remove the resources of dead nodes of this run (SIGKILLed processes).
    /// Returns how many were removed.
    pub fn remove_dead_nodes(&self) -> usize {
        let mut dead = Vec::new();
        let _ = Node::<Slosh>::list(&self.config, |state| {
            if let NodeState::Dead(view) = state {
                dead.push(view);
            }
            CallbackProgression::Continue
        });
        let mut n = 0;
        for view in dead {
            if view.try_remove_stale_resources().is_ok() {
                n += 1;
            }
        }
        n
    }

    /// The run.
    pub fn run(&self) -> &RunName {
        &self.run
    }

    /// The node (for WaitSets and signal checks).
    pub fn node(&self) -> &Node<Slosh> {
        &self.node
    }

    /// The tag this process presents.
    pub fn tag(&self) -> &str {
        &self.tag
    }

    fn verifier(&self, service: &str) -> Result<AttributeVerifier, WireError> {
        let err = |reason: String| WireError::Service {
            service: service.into(),
            reason,
        };
        let key = AttributeKey::try_from(TAG_KEY)
            .map_err(|e| err(format!("tag key: {}", explain(&e))))?;
        let value = AttributeValue::try_from(self.tag.as_str())
            .map_err(|e| err(format!("tag: {}", explain(&e))))?;
        AttributeVerifier::new()
            .require(&key, &value)
            .map_err(|e| err(format!("tag: {}", explain(&e))))
    }

    fn mismatch(&self, service: &str, pattern: MessagingPattern) -> WireError {
        let theirs = ServiceName::new(service)
            .ok()
            .and_then(|n| Slosh::details(&n, &self.config, pattern).ok().flatten())
            .and_then(|d| {
                let key = AttributeKey::try_from(TAG_KEY).ok()?;
                d.static_details
                    .attributes()
                    .key_value(&key, 0)
                    .map(|v| v.to_string())
            })
            .unwrap_or_else(|| "none".into());
        WireError::TagMismatch {
            service: service.into(),
            ours: self.tag.clone(),
            theirs,
        }
    }

    fn open_pubsub<T: Topical>(
        &self,
    ) -> Result<(String, pubsub_pf::PortFactory<Slosh, T, ()>), WireError> {
        let service = self.run.service(T::TOPIC);
        let err = |reason: String| WireError::Service {
            service: service.clone(),
            reason,
        };
        let name = ServiceName::new(&service).map_err(|e| err(format!("name: {}", explain(&e))))?;
        let s = T::TOPIC.settings();
        let verifier = self.verifier(&service)?;
        let mut last = None;
        // SystemInFlux: another process is creating/removing it right now.
        for _ in 0..50 {
            let r = self
                .node
                .service_builder(&name)
                .publish_subscribe::<T>()
                .enable_safe_overflow(true)
                .max_publishers(s.max_publishers)
                .max_subscribers(s.max_subscribers)
                .history_size(s.history)
                .subscriber_max_buffer_size(s.buffer.max(s.deep))
                .subscriber_max_borrowed_samples(s.borrowed)
                .max_nodes(MAX_NODES)
                .open_or_create_with_attributes(&verifier);
            match r {
                Ok(f) => return Ok((service, f)),
                Err(PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IncompatibleAttributes,
                )) => return Err(self.mismatch(&service, MessagingPattern::PublishSubscribe)),
                Err(PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IncompatibleTypes,
                )) => {
                    return Err(err(
                        "sample type (name, size or alignment) differs from the running stack's: \
                                    the processes were built from different sources"
                            .into(),
                    ))
                }
                Err(e) => {
                    last = Some(e);
                    std::thread::sleep(Duration::from_millis(10));
                }
            }
        }
        Err(err(format!("cannot open: {}", explain(&last))))
    }

    fn open_event<T: Topical>(&self) -> Result<(String, event_pf::PortFactory<Slosh>), WireError> {
        let service = self.run.service(T::TOPIC);
        let err = |reason: String| WireError::Service {
            service: service.clone(),
            reason,
        };
        let name = ServiceName::new(&service).map_err(|e| err(format!("name: {}", explain(&e))))?;
        let s = T::TOPIC.settings();
        let verifier = self.verifier(&service)?;
        let mut last = None;
        for _ in 0..50 {
            let r = self
                .node
                .service_builder(&name)
                .event()
                .event_id_max_value(EVENT_ID_MAX)
                .max_notifiers(s.max_publishers + 1)
                .max_listeners(s.max_subscribers)
                .max_nodes(MAX_NODES)
                .open_or_create_with_attributes(&verifier);
            match r {
                Ok(f) => return Ok((service, f)),
                Err(EventOpenOrCreateError::EventOpenError(
                    EventOpenError::IncompatibleAttributes,
                )) => return Err(self.mismatch(&service, MessagingPattern::Event)),
                Err(e) => {
                    last = Some(e);
                    std::thread::sleep(Duration::from_millis(10));
                }
            }
        }
        Err(err(format!("cannot open event: {}", explain(&last))))
    }

    /// Open the topic of `T` and create its publisher and notifier.
    pub fn publisher<T: Topical>(&self) -> Result<Pub<T>, WireError> {
        let (service, ps) = self.open_pubsub::<T>()?;
        let (_, ev) = self.open_event::<T>()?;
        let publisher = ps
            .publisher_builder()
            .create()
            .map_err(|e| WireError::Service {
                service: service.clone(),
                reason: format!("cannot create publisher: {}", explain(&e)),
            })?;
        let notifier = ev
            .notifier_builder()
            .create()
            .map_err(|e| WireError::Service {
                service: service.clone(),
                reason: format!("cannot create notifier: {}", explain(&e)),
            })?;
        Ok(Pub {
            publisher,
            notifier,
            _ps: ps,
            _ev: ev,
        })
    }

    /// Open the topic of `T` and create a subscriber with `buffer`, and its
    /// listener if `wake`.
    fn make_subscriber<T: Topical>(&self, buffer: usize, wake: bool) -> Result<Sub<T>, WireError> {
        let (service, ps) = self.open_pubsub::<T>()?;
        let (_, ev) = self.open_event::<T>()?;
        let failed = |what: &str, e: String| WireError::Service {
            service: service.clone(),
            reason: format!("cannot create {what}: {e}"),
        };
        let subscriber = ps
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| failed("subscriber", explain(&e)))?;
        let listener = if wake {
            Some(
                ev.listener_builder()
                    .create()
                    .map_err(|e| failed("listener", explain(&e)))?,
            )
        } else {
            None
        };
        Ok(Sub {
            subscriber,
            listener,
            _ps: ps,
            _ev: ev,
        })
    }

    /// Open the topic of `T` and create its subscriber and listener.
    pub fn subscriber<T: Topical>(&self) -> Result<Sub<T>, WireError> {
        self.make_subscriber(T::TOPIC.settings().buffer, true)
    }

    /// Open the topic of `T` and create only its subscriber: for inputs read
    /// on another input's wake-up (the safety filter reads the newest
    /// Estimate when Command{k} arrives), so nobody is woken for them.
    pub fn subscriber_quiet<T: Topical>(&self) -> Result<Sub<T>, WireError> {
        self.make_subscriber(T::TOPIC.settings().buffer, false)
    }

    /// A quiet subscriber with the deep buffer ([`TopicSettings::deep`]):
    /// the flight recorder's, drained in batches, never the loop's.
    pub fn subscriber_deep<T: Topical>(&self) -> Result<Sub<T>, WireError> {
        self.make_subscriber(T::TOPIC.settings().deep, false)
    }

    /// Open every topic of the stack without creating ports (the launcher
    /// keeps the services alive for the whole run with this).
    pub fn open_all(&self) -> Result<Services, WireError> {
        Ok(Services {
            _m: (
                self.open_pubsub::<Measurement>()?.1,
                self.open_event::<Measurement>()?.1,
            ),
            _e: (
                self.open_pubsub::<Estimate>()?.1,
                self.open_event::<Estimate>()?.1,
            ),
            _c: (
                self.open_pubsub::<Command>()?.1,
                self.open_event::<Command>()?.1,
            ),
            _a: (
                self.open_pubsub::<Actuation>()?.1,
                self.open_event::<Actuation>()?.1,
            ),
            _t: (
                self.open_pubsub::<TrajectorySample>()?.1,
                self.open_event::<TrajectorySample>()?.1,
            ),
            _r: (
                self.open_pubsub::<ReplanMsg>()?.1,
                self.open_event::<ReplanMsg>()?.1,
            ),
            _s: (
                self.open_pubsub::<Status>()?.1,
                self.open_event::<Status>()?.1,
            ),
            _k: (
                self.open_pubsub::<Control>()?.1,
                self.open_event::<Control>()?.1,
            ),
        })
    }
}

type Pair<T> = (
    pubsub_pf::PortFactory<Slosh, T, ()>,
    event_pf::PortFactory<Slosh>,
);

/// Every service of a stack, held open.
pub struct Services {
    _m: Pair<Measurement>,
    _e: Pair<Estimate>,
    _c: Pair<Command>,
    _a: Pair<Actuation>,
    _t: Pair<TrajectorySample>,
    _r: Pair<ReplanMsg>,
    _s: Pair<Status>,
    _k: Pair<Control>,
}

/// iceoryx2 0.10 creates the domain's node counter segment
/// (`<prefix>…global_mgmt` in /dev/shm) with global access (0666) whatever
/// the umask or Config (`GlobalManagementSegment::open_or_create` sets
/// `enable_global_access(true)`); every other file of a run is owner-only.
/// The node counter is only ever opened by processes of the owner, so the
/// first joiner makes it 0600. Returns how many files were tightened.
pub fn tighten_global_mgmt(run: &RunName) -> usize {
    use std::os::unix::fs::PermissionsExt;
    let prefix = run.prefix();
    let mut n = 0;
    if let Ok(rd) = std::fs::read_dir("/dev/shm") {
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if !(name.starts_with(&prefix) && name.ends_with(".global_mgmt")) {
                continue;
            }
            let Ok(m) = e.metadata() else { continue };
            if m.permissions().mode() & 0o077 != 0
                && std::fs::set_permissions(e.path(), std::fs::Permissions::from_mode(0o600))
                    .is_ok()
            {
                n += 1;
            }
        }
    }
    n
}

/// The directories iceoryx2 keeps a run's files in.
const RUN_DIRS: [&str; 4] = [
    "/dev/shm",
    "/tmp/iceoryx2",
    "/tmp/iceoryx2/services",
    "/tmp/iceoryx2/nodes",
];

/// Whether `file` is one of `run`'s iceoryx2 files: the run's prefix, then
/// an id of at least 20 hex digits (so the files of a run named
/// `NAME_x` are not taken for `NAME`'s).
fn is_run_file(run: &RunName, file: &str) -> bool {
    let Some(rest) = file.strip_prefix(&run.prefix()) else {
        return false;
    };
    let id = rest.len()
        - rest
            .trim_start_matches(|c: char| c.is_ascii_hexdigit())
            .len();
    id >= 20 && matches!(rest.as_bytes().get(id), Some(b'_' | b'.'))
}

/// Every iceoryx2 file of `run` there is now.
pub fn run_files(run: &RunName) -> Vec<std::path::PathBuf> {
    let mut files = Vec::new();
    for dir in RUN_DIRS {
        let Ok(rd) = std::fs::read_dir(dir) else {
            continue;
        };
        for e in rd.flatten() {
            if is_run_file(run, &e.file_name().to_string_lossy()) {
                files.push(e.path());
            }
        }
    }
    files
}

/// Before a run starts (its name locked): when no node of `run` is alive,
/// remove every file of the run left by a killed launcher or planted by
/// someone else (iceoryx2 then refuses to create the node: "unable to
/// generate unique node id"). Returns how many were removed.
pub fn clear_run(run: &RunName) -> Result<usize, WireError> {
    if !release_run(run)? {
        return Ok(0);
    }
    let mut n = 0;
    for f in run_files(run) {
        // Never follows a link: remove_file unlinks the link itself.
        if std::fs::remove_file(&f).is_ok() {
            n += 1;
        }
    }
    Ok(n)
}

/// After the last process of a run has exited: remove its dead nodes and
/// the run's global node counter (a 16-byte segment iceoryx2 keeps per
/// file prefix by design; with one prefix per run it would pile up in
/// /dev/shm). Does nothing while any node of the run is alive. Returns true
/// if the run left nothing behind.
pub fn release_run(run: &RunName) -> Result<bool, WireError> {
    let config = run.config()?;
    let mut alive = 0;
    let mut dead = Vec::new();
    Node::<Slosh>::list(&config, |state| {
        match state {
            NodeState::Alive(_) | NodeState::Inaccessible(_) | NodeState::Undefined(_) => {
                alive += 1
            }
            NodeState::Dead(view) => dead.push(view),
        }
        CallbackProgression::Continue
    })
    .map_err(|e| WireError::Node(format!("listing nodes: {}", explain(&e))))?;
    for view in dead {
        let _ = view.try_remove_stale_resources();
    }
    if alive > 0 {
        return Ok(false);
    }
    // SAFETY: no node of this run's domain (prefix) is alive, so nobody
    // uses its global management segment; a process joining later simply
    // creates a fresh one.
    unsafe { iceoryx2::testing::remove_global_mgmt_segment::<Slosh>(&config) }
        .map_err(|e| WireError::Node(format!("removing the node counter: {}", explain(&e))))?;
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_file_is_the_prefix_then_a_long_id() {
        let run = RunName::new("plant1").unwrap();
        let ours = [
            "slosh_plant1_9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt",
            "slosh_plant1_1743019855264458400383333565385.event",
            "slosh_plant1_158456605034609464769960215497.node_monitor",
        ];
        for f in ours {
            assert!(is_run_file(&run, f), "{f}");
        }
        let theirs = [
            // Run `plant1_ab`'s files, and other names.
            "slosh_plant1_ab_9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt",
            "slosh_plant1_x_1743019855264458400383333565385.event",
            "slosh_plant10_1743019855264458400383333565385.event",
            "slosh_plant1_",
            "other",
        ];
        for f in theirs {
            assert!(!is_run_file(&run, f), "{f}");
        }
    }
}
