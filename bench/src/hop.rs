//! One hop between two processes, timed from the sender's stamp to the
//! moment the receiver holds the whole payload: iceoryx2 (the sender writes
//! into the shared-memory chunk, the receiver reads it where it is) against
//! a Unix domain socket (copied into the kernel and out again). Used by the
//! payload sweep of `slosh-bench loop` and by `slosh-bench hops`.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event as event_pf, publish_subscribe as pubsub_pf};
use serde_json::{json, Value};
use slosh_node::clock::{now_ns, sleep_until, SleepMode};
use slosh_node::stats::{Latency, Summary};

use crate::loopbench::transport::{iox_node, Transport};
use crate::place::Pinning;

/// Header at the start of every payload: stamp, length, class, flags.
const HEADER: usize = 32;
/// Header flag: the receiver prints its figures and exits.
const STOP: u64 = 1;

/// How the receiver waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Wait {
    /// Sleep until woken (iceoryx2 event, blocking read).
    Event,
    /// Spin on the subscriber (iceoryx2 only).
    Poll,
    /// Spin, yielding the CPU between tries (for a receiver sharing the
    /// sender's core below its priority).
    PollYield,
}

/// Arguments of the receiving process (`slosh-bench hop-rx`).
#[derive(Debug, clap::Args)]
pub struct RxArgs {
    /// iceoryx2 or uds.
    #[arg(long, value_enum)]
    pub transport: Transport,
    /// How to wait.
    #[arg(long, value_enum, default_value = "event")]
    pub wait: Wait,
    /// Benchmark run name (iceoryx2 services).
    #[arg(long)]
    pub name: String,
    /// Socket directory (uds).
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// Largest payload (bytes).
    #[arg(long)]
    pub max_bytes: usize,
    /// Where this process runs.
    #[command(flatten)]
    pub place: Pinning,
}

fn header(b: &[u8]) -> [u64; 4] {
    let w = |i: usize| {
        let mut a = [0u8; 8];
        a.copy_from_slice(&b[i * 8..i * 8 + 8]);
        u64::from_le_bytes(a)
    };
    [w(0), w(1), w(2), w(3)]
}

fn write_header(b: &mut [u8], h: [u64; 4]) {
    for (i, v) in h.iter().enumerate() {
        b[i * 8..i * 8 + 8].copy_from_slice(&v.to_le_bytes());
    }
}

type SliceService = pubsub_pf::PortFactory<slosh_wire::Slosh, [u8], ()>;

fn services(
    node: &Node<slosh_wire::Slosh>,
    name: &str,
) -> Result<(SliceService, event_pf::PortFactory<slosh_wire::Slosh>), String> {
    let service =
        ServiceName::new(&format!("slosh-bench/{name}/payload")).map_err(|e| format!("{e:?}"))?;
    let ps = node
        .service_builder(&service)
        .publish_subscribe::<[u8]>()
        .enable_safe_overflow(true)
        .max_publishers(1)
        .max_subscribers(1)
        .subscriber_max_buffer_size(8)
        .history_size(0)
        .open_or_create()
        .map_err(|e| format!("payload service: {e}"))?;
    let ev = node
        .service_builder(&service)
        .event()
        .event_id_max_value(slosh_wire::services::EVENT_ID_MAX)
        .open_or_create()
        .map_err(|e| format!("payload event: {e}"))?;
    Ok((ps, ev))
}

/// Per-class latencies of the receiver, printed as one JSON line at STOP.
fn finish(classes: &[Latency]) -> Result<(), String> {
    let v: Vec<Summary> = classes.iter().map(|l| l.summary()).collect();
    println!("{}", serde_json::to_string(&v).map_err(|e| e.to_string())?);
    let _ = std::io::stdout().flush();
    Ok(())
}

/// The receiving process.
pub fn run_rx(a: RxArgs) -> Result<(), String> {
    let mut classes: Vec<Latency> = (0..8).map(|_| Latency::new()).collect();
    let mut record = |h: [u64; 4], at: u64| {
        if let Some(l) = classes.get_mut(h[2] as usize) {
            l.record(at.saturating_sub(h[0]));
        }
    };
    match a.transport {
        Transport::Iceoryx2 | Transport::Iceoryx2Listener => {
            let node = iox_node(&a.name, "hop-rx")?;
            let (ps, ev) = services(&node, &a.name)?;
            let sub = ps
                .subscriber_builder()
                .create()
                .map_err(|e| e.to_string())?;
            let listener: Listener<slosh_wire::Slosh> =
                ev.listener_builder().create().map_err(|e| e.to_string())?;
            // The stack's wait, or iceoryx2's listener wait.
            let mut stack = slosh_node::wait::Wait::new().map_err(|e| e.to_string())?;
            let stack_wait = a.transport == Transport::Iceoryx2;
            if stack_wait {
                stack.listener(&listener).map_err(|e| e.to_string())?;
            }
            a.place.apply();
            println!("ready");
            let _ = std::io::stdout().flush();
            loop {
                match sub.receive().map_err(|e| e.to_string())? {
                    Some(s) => {
                        let at = now_ns();
                        let h = header(s.payload());
                        if h[3] & STOP != 0 {
                            break;
                        }
                        record(h, at);
                    }
                    None => match a.wait {
                        Wait::Event if stack_wait => {
                            let _ = listener.try_wait(|_| {});
                            if sub.has_samples().unwrap_or(false) {
                                continue;
                            }
                            stack.until(None).map_err(|e| e.to_string())?;
                        }
                        Wait::Event => {
                            listener.blocking_wait(|_| {}).map_err(|e| e.to_string())?;
                        }
                        Wait::Poll => core::hint::spin_loop(),
                        Wait::PollYield => std::thread::yield_now(),
                    },
                }
            }
        }
        Transport::Uds => {
            let dir = a.dir.as_ref().ok_or("--dir is required with uds")?;
            let l = UnixListener::bind(dir.join("rx.sock")).map_err(|e| format!("bind: {e}"))?;
            a.place.apply();
            println!("ready");
            let _ = std::io::stdout().flush();
            let (mut s, _) = l.accept().map_err(|e| format!("accept: {e}"))?;
            let mut buf = vec![0u8; a.max_bytes.max(HEADER)];
            loop {
                s.read_exact(&mut buf[..HEADER])
                    .map_err(|e| e.to_string())?;
                let h = header(&buf[..HEADER]);
                let len = (h[1] as usize).clamp(HEADER, buf.len());
                s.read_exact(&mut buf[HEADER..len])
                    .map_err(|e| e.to_string())?;
                let at = now_ns();
                if h[3] & STOP != 0 {
                    break;
                }
                record(h, at);
            }
        }
        Transport::InProcess => return Err("a hop is between two processes".into()),
    }
    finish(&classes)
}

/// The sending side of a hop (one per row: the size difference of the
/// variants does not matter).
#[allow(clippy::large_enum_variant)]
enum Tx {
    Iox {
        publisher: Publisher<slosh_wire::Slosh, [u8], ()>,
        notifier: Notifier<slosh_wire::Slosh>,
        notify: bool,
        _s: (SliceService, event_pf::PortFactory<slosh_wire::Slosh>),
        _node: Node<slosh_wire::Slosh>,
    },
    Uds {
        stream: UnixStream,
        buf: Vec<u8>,
    },
}

impl Tx {
    /// Produce `len` bytes (the producer writes every byte, on both
    /// transports), stamp, deliver; returns the ns spent delivering.
    fn send(&mut self, len: usize, class: u64, flags: u64, fill: u8) -> Result<u64, String> {
        match self {
            Tx::Iox {
                publisher,
                notifier,
                notify,
                ..
            } => {
                let mut s = publisher
                    .loan_slice_uninit(len)
                    .map_err(|e| format!("loan: {e}"))?;
                let p = s.payload_mut();
                // SAFETY: `p` is `len` bytes of the loaned chunk; u8 has
                // no invalid bit patterns, every byte is written here.
                let bytes = unsafe {
                    core::ptr::write_bytes(p.as_mut_ptr(), fill, len);
                    core::slice::from_raw_parts_mut(p.as_mut_ptr().cast::<u8>(), len)
                };
                let t0 = now_ns();
                write_header(bytes, [t0, len as u64, class, flags]);
                // SAFETY: every byte was initialised above.
                let s = unsafe { s.assume_init() };
                s.send().map_err(|e| format!("send: {e}"))?;
                if *notify {
                    notifier.notify().map_err(|e| format!("notify: {e}"))?;
                }
                Ok(now_ns() - t0)
            }
            Tx::Uds { stream, buf } => {
                let b = &mut buf[..len];
                b.fill(fill);
                let t0 = now_ns();
                write_header(b, [t0, len as u64, class, flags]);
                stream.write_all(b).map_err(|e| format!("write: {e}"))?;
                Ok(now_ns() - t0)
            }
        }
    }
}

/// A receiver process and the sender's end connected to it.
struct Pair {
    child: Child,
    tx: Tx,
    _dir: Option<tempfile::TempDir>,
}

impl Drop for Pair {
    fn drop(&mut self) {
        crate::place::reap(&mut self.child);
    }
}

fn open_pair(
    t: Transport,
    wait: Wait,
    name: &str,
    max_bytes: usize,
    rx_place: Pinning,
) -> Result<Pair, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let name = format!("{name}-{}-{wait:?}", t.key()).to_lowercase();
    let dir = match t {
        Transport::Uds => Some(
            tempfile::Builder::new()
                .prefix("slosh-bench-")
                .tempdir()
                .map_err(|e| e.to_string())?,
        ),
        _ => None,
    };
    // iceoryx2: the sender's ports exist before the receiver connects.
    let iox = match t {
        Transport::Iceoryx2 | Transport::Iceoryx2Listener => {
            let node = iox_node(&name, "hop-tx")?;
            let s = services(&node, &name)?;
            let publisher =
                s.0.publisher_builder()
                    .initial_max_slice_len(max_bytes)
                    .create()
                    .map_err(|e| format!("publisher: {e}"))?;
            let notifier = s.1.notifier_builder().create().map_err(|e| e.to_string())?;
            Some((node, s, publisher, notifier))
        }
        _ => None,
    };
    let mut cmd = Command::new(exe);
    cmd.arg("hop-rx")
        .args(["--transport", t.arg()])
        .args([
            "--wait",
            match wait {
                Wait::Event => "event",
                Wait::Poll => "poll",
                Wait::PollYield => "poll-yield",
            },
        ])
        .args(["--name", &name])
        .args(["--max-bytes", &max_bytes.to_string()])
        .args(rx_place.args())
        .stdout(Stdio::piped());
    if let Some(d) = &dir {
        cmd.arg("--dir").arg(d.path());
    }
    let mut child = cmd.spawn().map_err(|e| format!("spawn receiver: {e}"))?;
    let mut line = String::new();
    let out = child.stdout.take().ok_or("receiver stdout")?;
    let mut out = BufReader::new(out);
    out.read_line(&mut line).map_err(|e| e.to_string())?;
    if line.trim() != "ready" {
        let _ = child.kill();
        return Err("the receiver failed to start (see its error above)".into());
    }
    child.stdout = Some(out.into_inner());
    let tx = match (iox, &dir) {
        (Some((node, s, publisher, notifier)), _) => Tx::Iox {
            publisher,
            notifier,
            notify: wait == Wait::Event,
            _s: s,
            _node: node,
        },
        (None, Some(d)) => Tx::Uds {
            stream: UnixStream::connect(d.path().join("rx.sock"))
                .map_err(|e| format!("connect: {e}"))?,
            buf: vec![0u8; max_bytes.max(HEADER)],
        },
        _ => return Err("no transport".into()),
    };
    Ok(Pair {
        child,
        tx,
        _dir: dir,
    })
}

/// Stop the receiver and read its per-class figures.
fn close_pair(mut p: Pair) -> Result<Vec<Summary>, String> {
    p.tx.send(HEADER, 0, STOP, 0)?;
    let mut out = p.child.stdout.take().ok_or("receiver stdout")?;
    let mut text = String::new();
    out.read_to_string(&mut text).map_err(|e| e.to_string())?;
    let _ = p.child.wait();
    serde_json::from_str(text.trim()).map_err(|e| format!("receiver figures: {e}"))
}

/// Send `count` messages of `len` bytes as class `class`, one every
/// `spacing`; returns the sender's delivery costs.
fn send_paced(
    tx: &mut Tx,
    len: usize,
    class: u64,
    count: usize,
    spacing: Duration,
) -> Result<Latency, String> {
    let mut cost = Latency::new();
    let step = spacing.as_nanos() as u64;
    let mut at = now_ns() + step;
    for i in 0..count {
        sleep_until(at, SleepMode::Sleep);
        cost.record(tx.send(len, class, 0, i as u8)?);
        at += step;
    }
    Ok(cost)
}

/// Run `f` on a new thread placed at `place` (the sender's CPU).
fn on_thread<T: Send + 'static>(
    place: Pinning,
    f: impl FnOnce() -> Result<T, String> + Send + 'static,
) -> Result<T, String> {
    std::thread::spawn(move || {
        place.apply();
        f()
    })
    .join()
    .map_err(|_| "the sender thread panicked".to_string())?
}

/// Payload sizes of the sweep: a loop sample, a page, the trajectory, 4 MiB.
pub fn sweep_sizes() -> [(&'static str, usize); 4] {
    [
        ("64 B", 64),
        ("4 kB", 4096),
        (
            "trajectory",
            core::mem::size_of::<slosh_wire::TrajectorySample>(),
        ),
        ("4 MiB", 4 << 20),
    ]
}

/// iceoryx2 against UDS for each payload size, cross-core (sender on the
/// other CPU, receiver on the chain's), in alternating blocks of 50.
pub fn payload_sweep(name: &str, chain: Pinning) -> Result<Value, String> {
    let sizes = sweep_sizes();
    let max = sizes.iter().map(|s| s.1).max().unwrap_or(64);
    let sender = Pinning {
        cpu: if chain.cpu == 0 { 1 } else { 0 },
        ..chain
    };
    let name = format!("{name}-sweep");
    on_thread(sender, move || {
        let mut iox = open_pair(Transport::Iceoryx2, Wait::Event, &name, max, chain)?;
        let mut uds = open_pair(Transport::Uds, Wait::Event, &name, max, chain)?;
        let mut sent = [0u64; 4];
        for (class, &(_, len)) in sizes.iter().enumerate() {
            let big = len > 1 << 20;
            let (count, spacing) = if big { (100, 10) } else { (500, 1) };
            for _ in 0..count / 50 {
                for p in [&mut iox, &mut uds] {
                    send_paced(
                        &mut p.tx,
                        len,
                        class as u64,
                        50,
                        Duration::from_millis(spacing),
                    )?;
                }
            }
            sent[class] = count as u64;
        }
        let (a, b) = (close_pair(iox)?, close_pair(uds)?);
        let rows: Vec<Value> = sizes
            .iter()
            .enumerate()
            .map(|(i, &(label, len))| {
                json!({
                    "payload": label,
                    "bytes": len,
                    "sent": sent[i],
                    // A receiver that fell behind lost the oldest samples
                    // (iceoryx2's safe overflow); counted, not hidden.
                    "iceoryx2_us": {"p50": a[i].p50, "p99": a[i].p99, "max": a[i].max, "count": a[i].count, "lost": sent[i] - a[i].count},
                    "uds_us": {"p50": b[i].p50, "p99": b[i].p99, "max": b[i].max, "count": b[i].count, "lost": sent[i] - b[i].count},
                    "uds_over_iceoryx2_p50": b[i].p50 / a[i].p50,
                })
            })
            .collect();
        Ok(Value::Array(rows))
    })
}

/// Arguments of `slosh-bench hops`.
#[derive(Debug, clap::Args)]
pub struct HopsArgs {
    /// Messages per row (one per ms).
    #[arg(long, default_value_t = 2000)]
    pub count: usize,
    /// The chain's CPU (same-core rows run both ends there).
    #[arg(long, default_value_t = 1)]
    pub cpu: usize,
    /// SCHED_FIFO priority of both ends (0 = normal).
    #[arg(long, default_value_t = 50)]
    pub fifo: i32,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// One row of the hop table.
struct Row {
    what: &'static str,
    transport: Transport,
    wait: Wait,
    same_core: bool,
}

const ROWS: &[Row] = &[
    Row {
        what: "iceoryx2, doorbell in the stages' wait, same core",
        transport: Transport::Iceoryx2,
        wait: Wait::Event,
        same_core: true,
    },
    Row {
        what: "iceoryx2, doorbell in the stages' wait, cross core",
        transport: Transport::Iceoryx2,
        wait: Wait::Event,
        same_core: false,
    },
    Row {
        what: "iceoryx2, doorbell through iceoryx2's Listener wait, same core",
        transport: Transport::Iceoryx2Listener,
        wait: Wait::Event,
        same_core: true,
    },
    Row {
        what: "iceoryx2, doorbell through iceoryx2's Listener wait, cross core",
        transport: Transport::Iceoryx2Listener,
        wait: Wait::Event,
        same_core: false,
    },
    Row {
        what: "iceoryx2, busy poll, cross core",
        transport: Transport::Iceoryx2,
        wait: Wait::Poll,
        same_core: false,
    },
    Row {
        what: "iceoryx2, poll + yield, same core (receiver below the sender)",
        transport: Transport::Iceoryx2,
        wait: Wait::PollYield,
        same_core: true,
    },
    Row {
        what: "UDS, blocking read, same core",
        transport: Transport::Uds,
        wait: Wait::Event,
        same_core: true,
    },
    Row {
        what: "UDS, blocking read, cross core",
        transport: Transport::Uds,
        wait: Wait::Event,
        same_core: false,
    },
];

/// Lateness of clock_nanosleep(TIMER_ABSTIME) to 1 ms deadlines (the
/// plant's timer) at `place`.
fn timer_lateness(place: Pinning, count: usize) -> Result<Summary, String> {
    on_thread(place, move || {
        let mut late = Latency::new();
        let mut at = now_ns() + 1_000_000;
        for _ in 0..count {
            sleep_until(at, SleepMode::Sleep);
            late.record(now_ns().saturating_sub(at));
            at += 1_000_000;
        }
        Ok(late.summary())
    })
}

/// `slosh-bench hops`: per-hop latency and wake-up costs, one table.
pub fn hops(a: &HopsArgs) -> Result<Value, String> {
    let frame = core::mem::size_of::<crate::loopbench::frame::Frame>();
    let other = if a.cpu == 0 { 1 } else { 0 };
    let chain = Pinning {
        cpu: a.cpu,
        fifo: a.fifo,
    };
    let name = format!("hops{}", std::process::id());
    let t0 = Instant::now();
    let mut rows = Vec::new();
    for (i, r) in ROWS.iter().enumerate() {
        let sender = Pinning {
            cpu: if r.same_core { a.cpu } else { other },
            fifo: a.fifo,
        };
        // A spinning receiver on the sender's core must sit below it.
        let rx = Pinning {
            fifo: if r.wait == Wait::PollYield { 0 } else { a.fifo },
            ..chain
        };
        let pair_name = format!("{name}-{i}");
        let (t, w, count) = (r.transport, r.wait, a.count);
        let (cost, seen) = on_thread(sender, move || {
            let mut p = open_pair(t, w, &pair_name, frame, rx)?;
            let cost = send_paced(&mut p.tx, frame, 0, count, Duration::from_millis(1))?;
            Ok((cost.summary(), close_pair(p)?))
        })?;
        rows.push(json!({
            "hop": r.what,
            "latency_us": {"p50": seen[0].p50, "p90": seen[0].p90, "p99": seen[0].p99, "max": seen[0].max},
            "sender_us": {"p50": cost.p50, "p99": cost.p99},
            "count": seen[0].count,
            "lost": cost.count - seen[0].count,
        }));
    }
    let fifo = timer_lateness(chain, a.count)?;
    let normal = timer_lateness(Pinning { fifo: 0, ..chain }, a.count)?;
    for (what, s) in [
        ("plant timer lateness, SCHED_FIFO", fifo),
        ("plant timer lateness, normal priority", normal),
    ] {
        rows.push(json!({
            "hop": what,
            "latency_us": {"p50": s.p50, "p90": s.p90, "p99": s.p99, "max": s.max},
            "count": s.count,
        }));
    }
    Ok(json!({
        "payload_bytes": frame,
        "chain_cpu": a.cpu,
        "fifo": a.fifo,
        "secs": t0.elapsed().as_secs_f64(),
        "rows": rows,
    }))
}
