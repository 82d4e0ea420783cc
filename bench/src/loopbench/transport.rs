//! The hops of the benchmark's loop over iceoryx2 (publish-subscribe of a
//! [`Frame`] plus the doorbell event that wakes the receiver, as the
//! stack's processes do) and over Unix domain stream sockets (what one
//! would otherwise write). An iceoryx2 receiver waits as the stack's
//! stages wait (`slosh_node::wait`: one futex_waitv with the deadline), or,
//! in the listener lane, through iceoryx2's own `Listener::timed_wait`.

use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::Path;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event as event_pf, publish_subscribe as pubsub_pf};
use slosh_node::wait::{Source, Wait};
use slosh_wire::RunName;

use super::frame::Frame;

/// The transports the loop runs over, in rotation order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// One process, plain calls.
    InProcess,
    /// iceoryx2 shared memory between processes, waiting as the stack's
    /// stages wait.
    Iceoryx2,
    /// The same, waiting through iceoryx2's `Listener` API.
    Iceoryx2Listener,
    /// Unix domain sockets between processes.
    Uds,
}

impl Transport {
    /// All of them, in the order the blocks rotate.
    pub const ALL: [Transport; 4] = [
        Transport::InProcess,
        Transport::Iceoryx2,
        Transport::Iceoryx2Listener,
        Transport::Uds,
    ];

    /// The command-line value (clap's name of the variant).
    pub fn arg(self) -> &'static str {
        match self {
            Transport::InProcess => "in-process",
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Iceoryx2Listener => "iceoryx2-listener",
            Transport::Uds => "uds",
        }
    }

    /// Over iceoryx2 (either wait).
    pub fn is_iceoryx2(self) -> bool {
        matches!(self, Transport::Iceoryx2 | Transport::Iceoryx2Listener)
    }

    /// JSON key.
    pub fn key(self) -> &'static str {
        match self {
            Transport::InProcess => "in_process",
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Iceoryx2Listener => "iceoryx2_listener",
            Transport::Uds => "uds",
        }
    }
}

/// One end of a hop: send a frame, or wait for the next one.
pub trait Hop {
    /// Deliver `f` to the next stage.
    fn send(&mut self, f: &Frame) -> Result<(), String>;
    /// The next frame, or None after the hop's timeout (None: blocks).
    fn recv(&mut self) -> Result<Option<Frame>, String>;
}

/// The iceoryx2 domains (run names) this process has joined.
static DOMAINS: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());

/// An iceoryx2 node of benchmark run `name` (its files owner-only, as the
/// stack's).
pub fn iox_node(name: &str, process: &str) -> Result<Node<slosh_wire::Slosh>, String> {
    let run = RunName::new(name).map_err(|e| e.to_string())?;
    let config = run.config().map_err(|e| e.to_string())?;
    let node = NodeBuilder::new()
        .name(&NodeName::new(process).map_err(|e| format!("{e:?}"))?)
        .config(&config)
        .create::<slosh_wire::Slosh>()
        .map_err(|e| format!("node: {e}"))?;
    slosh_wire::services::tighten_global_mgmt(&run);
    if let Ok(mut d) = DOMAINS.lock() {
        if !d.iter().any(|n| n == name) {
            d.push(name.to_string());
        }
    }
    Ok(node)
}

/// Remove what iceoryx2 leaves of every domain joined (its node counter in
/// /dev/shm), once all nodes of this process are gone.
pub fn release_domains() {
    let names = DOMAINS.lock().map(|d| d.clone()).unwrap_or_default();
    for n in names {
        if let Ok(run) = RunName::new(&n) {
            let _ = slosh_wire::release_run(&run);
        }
    }
}

/// A hop's publish-subscribe and event services, held open.
type HopServices = (
    pubsub_pf::PortFactory<slosh_wire::Slosh, Frame, ()>,
    event_pf::PortFactory<slosh_wire::Slosh>,
);

/// The services of hop `i` (from stage i to stage i + 1, 0 = the plant).
fn hop_services(
    node: &Node<slosh_wire::Slosh>,
    name: &str,
    i: usize,
) -> Result<HopServices, String> {
    let service =
        ServiceName::new(&format!("slosh-bench/{name}/hop{i}")).map_err(|e| format!("{e:?}"))?;
    let mut last = String::new();
    // Another process may be creating the same service right now.
    for _ in 0..100 {
        let ps = node
            .service_builder(&service)
            .publish_subscribe::<Frame>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(4)
            .history_size(0)
            .open_or_create();
        let ev = node
            .service_builder(&service)
            .event()
            .event_id_max_value(slosh_wire::services::EVENT_ID_MAX)
            .open_or_create();
        match (ps, ev) {
            (Ok(p), Ok(e)) => return Ok((p, e)),
            (p, e) => {
                last = format!("{:?} / {:?}", p.err(), e.err());
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
    Err(format!("hop {i}: {last}"))
}

/// Sending side of an iceoryx2 hop.
pub struct IoxTx {
    publisher: Publisher<slosh_wire::Slosh, Frame, ()>,
    notifier: Notifier<slosh_wire::Slosh>,
    _s: HopServices,
}

/// Receiving side of an iceoryx2 hop.
pub struct IoxRx {
    subscriber: Subscriber<slosh_wire::Slosh, Frame, ()>,
    listener: Listener<slosh_wire::Slosh>,
    _s: HopServices,
}

impl IoxTx {
    /// The publisher of hop `i`.
    pub fn new(node: &Node<slosh_wire::Slosh>, name: &str, i: usize) -> Result<Self, String> {
        let s = hop_services(node, name, i)?;
        Ok(Self {
            publisher: s
                .0
                .publisher_builder()
                .create()
                .map_err(|e| e.to_string())?,
            notifier: s.1.notifier_builder().create().map_err(|e| e.to_string())?,
            _s: s,
        })
    }
}

impl IoxRx {
    /// The subscriber of hop `i`.
    pub fn new(node: &Node<slosh_wire::Slosh>, name: &str, i: usize) -> Result<Self, String> {
        let s = hop_services(node, name, i)?;
        Ok(Self {
            subscriber: s
                .0
                .subscriber_builder()
                .create()
                .map_err(|e| e.to_string())?,
            listener: s.1.listener_builder().create().map_err(|e| e.to_string())?,
            _s: s,
        })
    }
}

/// Both ends a process holds: in from the previous stage, out to the next.
pub struct IoxHop {
    tx: IoxTx,
    rx: IoxRx,
    /// The stack's wait on the receiving side (None: iceoryx2's listener).
    wait: Option<(Wait, Source)>,
    /// Give up a receive after this long (None: wait for ever).
    timeout: Option<Duration>,
}

impl IoxHop {
    /// The hop of `transport` (one of the iceoryx2 two).
    pub fn new(
        tx: IoxTx,
        rx: IoxRx,
        transport: Transport,
        timeout: Option<Duration>,
    ) -> Result<Self, String> {
        let wait = match transport {
            Transport::Iceoryx2 => {
                let mut w = Wait::new().map_err(|e| e.to_string())?;
                let s = w.listener(&rx.listener).map_err(|e| e.to_string())?;
                Some((w, s))
            }
            _ => None,
        };
        Ok(Self {
            tx,
            rx,
            wait,
            timeout,
        })
    }
}

impl Hop for IoxHop {
    fn send(&mut self, f: &Frame) -> Result<(), String> {
        let sample = self.tx.publisher.loan_uninit().map_err(|e| e.to_string())?;
        sample.write_payload(*f).send().map_err(|e| e.to_string())?;
        self.tx.notifier.notify().map_err(|e| e.to_string())?;
        Ok(())
    }

    fn recv(&mut self) -> Result<Option<Frame>, String> {
        let t0 = Instant::now();
        let deadline = self
            .timeout
            .map(|t| slosh_node::clock::now_ns() + t.as_nanos() as u64);
        loop {
            if let Some((_, _)) = &self.wait {
                // As a stage: collect the notification, then the samples.
                let _ = self.rx.listener.try_wait(|_| {});
            }
            if let Some(s) = self.rx.subscriber.receive().map_err(|e| e.to_string())? {
                return Ok(Some(*s.payload()));
            }
            if let Some((w, _)) = &self.wait {
                let woke = w.until(deadline).map_err(|e| e.to_string())?;
                if woke.timed_out() && deadline.is_some() {
                    return Ok(None);
                }
                continue;
            }
            let r = match self.timeout {
                None => self.rx.listener.blocking_wait(|_| {}),
                Some(t) => {
                    let left = t.saturating_sub(t0.elapsed());
                    if left.is_zero() {
                        return Ok(None);
                    }
                    self.rx.listener.timed_wait(|_| {}, left)
                }
            };
            r.map_err(|e| e.to_string())?;
        }
    }
}

/// Both ends over Unix domain stream sockets.
pub struct UdsHop {
    /// Out.
    pub tx: UnixStream,
    /// In.
    pub rx: UnixStream,
}

impl UdsHop {
    /// Bind `dir/<me>.sock`, connect to `dir/<next>.sock` (waiting for it
    /// to be bound) and accept the previous stage's connection. Every
    /// process binds before it connects, so the ring always closes.
    pub fn ring(dir: &Path, me: &str, next: &str) -> Result<Self, String> {
        let listener = UnixListener::bind(dir.join(format!("{me}.sock")))
            .map_err(|e| format!("bind {me}.sock: {e}"))?;
        Self::ring_bound(listener, dir, next, None)
    }

    /// As [`UdsHop::ring`] with the listener already bound; receives give
    /// up after `timeout` (None: block).
    pub fn ring_bound(
        listener: UnixListener,
        dir: &Path,
        next: &str,
        timeout: Option<Duration>,
    ) -> Result<Self, String> {
        let path = dir.join(format!("{next}.sock"));
        let t0 = Instant::now();
        let tx = loop {
            match UnixStream::connect(&path) {
                Ok(s) => break s,
                Err(_) if t0.elapsed() < Duration::from_secs(30) => {
                    std::thread::sleep(Duration::from_millis(5))
                }
                Err(e) => return Err(format!("connect {next}.sock: {e}")),
            }
        };
        let (rx, _) = listener.accept().map_err(|e| format!("accept: {e}"))?;
        // Set once: a per-receive setsockopt would bill the sockets a syscall.
        rx.set_read_timeout(timeout).map_err(|e| e.to_string())?;
        Ok(Self { tx, rx })
    }
}

impl Hop for UdsHop {
    fn send(&mut self, f: &Frame) -> Result<(), String> {
        self.tx.write_all(f.as_bytes()).map_err(|e| e.to_string())
    }

    fn recv(&mut self) -> Result<Option<Frame>, String> {
        let mut f = Frame::default();
        match self.rx.read_exact(f.as_bytes_mut()) {
            Ok(()) => Ok(Some(f)),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                Ok(None)
            }
            Err(e) => Err(e.to_string()),
        }
    }
}
