//! `slosh-bench loop`: the four-stage loop with the real algorithms over
//! four transports, interleaved in short blocks so all see the same
//! machine: (a) one process, plain calls; (b) iceoryx2 between processes,
//! waiting as the stack's stages wait; (c) the same with iceoryx2's
//! `Listener` wait; (d) Unix domain sockets between the same processes.
//! After the timed rounds, one more block per lane runs under `perf stat`
//! for its syscalls and context switches per cycle.
//!
//! This process is the plant: it wakes at every 1 ms deadline, sends
//! Measurement{k} round the chain of the transport whose block it is and
//! times until Actuation{k} is back (the end-to-end latency). A cycle whose
//! actuation arrives after the next deadline is a deadline miss. Every
//! transport has its own plant and stages, so each runs its own move;
//! a finished move starts again from rest (that cycle is not timed).

pub mod child;
pub mod counters;
pub mod frame;
pub mod stages;
pub mod transport;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use serde_json::{json, Value};
use slosh_control::cbf::CbfForm;
use slosh_control::chain::Stage as _;
use slosh_control::sim::run_steps;
use slosh_control::stages::{make_plant, PlantStage};
use slosh_control::Law;
use slosh_model::{Input, Reference};
use slosh_node::clock::{now_ns, sleep_until, SleepMode};
use slosh_node::stats::{Latency, Summary};
use slosh_wire::{Actuation, Chain as Stamps, Measurement};

use crate::place::Pinning;
use frame::{Frame, RESET, STOP};
use stages::{Chain, Role, Setup};
use transport::{iox_node, Hop, IoxHop, IoxRx, IoxTx, Transport, UdsHop};

/// Arguments of `slosh-bench loop`.
#[derive(Debug, clap::Args)]
pub struct LoopArgs {
    /// Seconds of measurement (all transports together).
    #[arg(long, default_value_t = 60.0)]
    pub secs: f64,
    /// Length of one block (s); the transports take turns.
    #[arg(long, default_value_t = 2.0)]
    pub block: f64,
    /// Keep the other core busy with a spinning thread.
    #[arg(long)]
    pub hog: bool,
    /// CPU of the hog.
    #[arg(long, default_value_t = 0)]
    pub hog_cpu: usize,
    /// Scenario of the move.
    #[arg(long, default_value = "deploy/scenarios/sec43.toml")]
    pub scenario: PathBuf,
    /// Controller law (`slosh run --controller`'s name; `--law` still works).
    #[arg(long = "controller", alias = "law", default_value = "tsmc")]
    pub law: Law,
    /// CBF form.
    #[arg(long, default_value = "closed-form")]
    pub cbf: CbfForm,
    /// A priority ladder: observer < controller < safety filter < plant
    /// (SCHED_FIFO fifo, +1, +2, +3), so that three of the four notifies
    /// hand the core to the receiver at once (with a fifo priority).
    #[arg(long)]
    pub ladder: bool,
    /// Skip the payload sweep.
    #[arg(long)]
    pub no_sweep: bool,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// Directory for the .hgrm files, the PNG and the JSON (default
    /// target/slosh-bench/loop-idle or loop-hog).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Where this process runs.
    #[command(flatten)]
    pub place: Pinning,
}

/// The plant's side of one transport: its own plant, its hop, its figures.
struct Lane {
    transport: Transport,
    hop: Box<dyn Hop>,
    plant: PlantStage,
    k: u64,
    prev: Actuation,
    all: Latency,
    blocks: Vec<Latency>,
    misses: u64,
    lost: u64,
    moves: u64,
    /// Where the time goes: the hops and stages of every timed cycle.
    spans: [Latency; 7],
}

/// Names of [`Lane::spans`], in chain order.
const SPANS: [&str; 7] = [
    "plant_to_eso",
    "eso",
    "eso_to_controller",
    "controller",
    "controller_to_safety",
    "safety",
    "safety_to_plant",
];

/// The in-process transport: the three stages called in turn.
struct InProcess {
    chain: Chain,
    setup: Setup,
    pending: Option<Frame>,
}

impl Hop for InProcess {
    fn send(&mut self, f: &Frame) -> Result<(), String> {
        let mut f = *f;
        if f.flags & RESET != 0 {
            self.chain = Chain::new(&self.setup)?;
        } else if f.flags & STOP == 0 {
            self.chain.step(&mut f, &self.setup);
        }
        self.pending = Some(f);
        Ok(())
    }

    fn recv(&mut self) -> Result<Option<Frame>, String> {
        Ok(self.pending.take())
    }
}

/// Cycles of each lane's counted (untimed) block.
const COUNTED_CYCLES: u64 = 2000;

/// A receive gives up after this long (a lost frame, counted).
const RECV_TIMEOUT: Duration = Duration::from_millis(200);

/// The stage processes of one transport.
struct Children(Vec<Child>);

impl Drop for Children {
    fn drop(&mut self) {
        // After STOP has come round, each stage is exiting on its own.
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(2);
        self.0
            .iter_mut()
            .for_each(|c| crate::place::reap_by(c, deadline));
    }
}

/// Where a stage runs (None: the plant): on the ladder's rung with
/// `--ladder`, else at the common priority.
fn rung(a: &LoopArgs, role: Option<Role>) -> Pinning {
    let step = match role {
        Some(r) => Role::CHAIN.iter().position(|&c| c == r).unwrap_or(0),
        None => Role::CHAIN.len(),
    };
    Pinning {
        fifo: if a.ladder && a.place.fifo > 0 {
            a.place.fifo + step as i32
        } else {
            a.place.fifo
        },
        ..a.place
    }
}

fn spawn_stages(
    a: &LoopArgs,
    t: Transport,
    name: &str,
    dir: Option<&Path>,
) -> Result<Children, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let mut kids = Children(Vec::new());
    for role in Role::CHAIN {
        let mut cmd = Command::new(&exe);
        cmd.arg("stage")
            .args(["--role", role.name()])
            .args(["--transport", t.arg()])
            .args(["--name", name])
            .arg("--scenario")
            .arg(&a.scenario)
            .args(["--law", a.law.name()])
            .args(["--cbf", a.cbf.name()])
            .args(rung(a, Some(role)).args())
            .stdout(Stdio::piped());
        if let Some(d) = dir {
            cmd.arg("--dir").arg(d);
        }
        kids.0
            .push(cmd.spawn().map_err(|e| format!("spawn stage: {e}"))?);
    }
    Ok(kids)
}

/// Wait until every stage process has said it is ready.
fn wait_ready(kids: &mut Children) -> Result<(), String> {
    for c in &mut kids.0 {
        let out = c.stdout.take().ok_or("stage stdout")?;
        let mut line = String::new();
        BufReader::new(out)
            .read_line(&mut line)
            .map_err(|e| e.to_string())?;
        if line.trim() != "ready" {
            return Err("a stage process failed to start (see its error above)".into());
        }
    }
    Ok(())
}

fn new_lane(t: Transport, hop: Box<dyn Hop>, setup: &Setup) -> Result<Lane, String> {
    Ok(Lane {
        transport: t,
        hop,
        plant: make_plant(&setup.scenario, 1, &*setup.reference).map_err(|e| e.to_string())?,
        k: 0,
        prev: Actuation::default(),
        all: Latency::new(),
        blocks: Vec::new(),
        misses: 0,
        lost: 0,
        moves: 0,
        spans: Default::default(),
    })
}

/// Send `f` round the lane's chain and wait for it to come back.
fn round_trip(lane: &mut Lane, f: &Frame) -> Result<Option<Frame>, String> {
    lane.hop.send(f)?;
    loop {
        match lane.hop.recv()? {
            Some(b) if b.seq == f.seq && b.flags == f.flags => return Ok(Some(b)),
            Some(_) => continue, // an older frame that came back late
            None => return Ok(None),
        }
    }
}

/// Start the lane's move again from rest (not timed).
fn restart_move(lane: &mut Lane, setup: &Setup) -> Result<(), String> {
    let f = Frame {
        seq: u64::MAX,
        flags: RESET,
        ..Default::default()
    };
    round_trip(lane, &f)?.ok_or("a stage did not answer the reset")?;
    lane.plant = make_plant(&setup.scenario, 1, &*setup.reference).map_err(|e| e.to_string())?;
    lane.k = 0;
    lane.prev = Actuation::default();
    lane.moves += 1;
    Ok(())
}

/// One block of `cycles` cycles of `lane` at the period; `timed` false for
/// the warm-up.
fn run_block(
    lane: &mut Lane,
    setup: &Setup,
    cycles: u64,
    timed: bool,
    timer: &mut Latency,
) -> Result<(), String> {
    let period = (1e9 / setup.scenario.loop_.rate_hz).round() as u64;
    let n = run_steps(&setup.scenario, setup.reference.duration()) as u64;
    let dt = setup.dt();
    let mut block = Latency::new();
    let mut deadline = now_ns() + period;
    for _ in 0..cycles {
        if lane.k >= n {
            restart_move(lane, setup)?;
            deadline = now_ns() + period;
        }
        sleep_until(deadline, SleepMode::Sleep);
        let woke = now_ns();
        let k = lane.k;
        let q = lane.plant.axis.plant.measure();
        let mut f = Frame {
            seq: k,
            flags: 0,
            m: Measurement {
                seq: k,
                t: k as f64 * dt,
                q: q.into(),
                u_applied: lane.prev.u,
                deadline_ns: deadline,
                chain: Stamps::default(),
            },
            a: lane.prev,
            ..Default::default()
        };
        let t0 = now_ns();
        f.m.chain.m_pub = t0;
        let back = round_trip(lane, &f)?;
        let t1 = now_ns();
        match back {
            Some(b) => {
                if timed {
                    timer.record(woke.saturating_sub(deadline));
                    block.record(t1 - t0);
                    lane.all.record(t1 - t0);
                    if t1 > deadline + period {
                        lane.misses += 1;
                    }
                    let c = &b.a.chain;
                    let stamps = [
                        c.m_pub, c.e_recv, c.e_pub, c.c_recv, c.c_pub, c.a_recv, c.a_pub, t1,
                    ];
                    for (i, span) in lane.spans.iter_mut().enumerate() {
                        span.record_span(stamps[i], stamps[i + 1]);
                    }
                }
                let u = Input::new(b.a.u[0], b.a.u[1]);
                let _ = lane.plant.axis.step(k, u);
                lane.prev = b.a;
            }
            None => {
                if timed {
                    lane.lost += 1;
                    lane.misses += 1;
                }
            }
        }
        lane.k += 1;
        deadline += period;
        let now = now_ns();
        if now > deadline {
            // Overran a whole period: the next cycle starts at the next
            // period boundary (the skipped one was a miss already).
            deadline += (now - deadline).div_ceil(period) * period;
        }
    }
    if timed {
        lane.blocks.push(block);
    }
    Ok(())
}

fn stop_lane(lane: &mut Lane) {
    let f = Frame {
        seq: u64::MAX - 1,
        flags: STOP,
        ..Default::default()
    };
    let _ = round_trip(lane, &f);
}

/// Median, smallest and largest of per-round ratios.
fn spread(mut r: Vec<f64>) -> Value {
    r.retain(|v| v.is_finite());
    if r.is_empty() {
        return Value::Null;
    }
    r.sort_by(f64::total_cmp);
    json!({
        "median": r[r.len() / 2],
        "min": r[0],
        "max": r[r.len() - 1],
        "rounds": r.len(),
    })
}

/// Per-round ratios of `num` over `den` at quantile `q`.
fn ratios(num: &Lane, den: &Lane, q: f64) -> Value {
    let at = |l: &Latency| l.histogram().value_at_quantile(q) as f64;
    spread(
        num.blocks
            .iter()
            .zip(&den.blocks)
            .map(|(a, b)| at(a) / at(b))
            .collect(),
    )
}

fn summary_json(s: &Summary) -> Value {
    json!({
        "p50": s.p50, "p90": s.p90, "p99": s.p99,
        "p999": s.p999, "p9999": s.p9999, "max": s.max,
    })
}

/// Run the benchmark; returns the JSON object (also written to `out`).
pub fn run(a: LoopArgs) -> Result<Value, String> {
    let setup = Setup::plan(&a.scenario, a.law, a.cbf)?;
    let out = a.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!(
            "target/slosh-bench/loop-{}",
            if a.hog { "hog" } else { "idle" }
        ))
    });
    slosh_outfile::prepare_dir(&out).map_err(|e| format!("--out {e}"))?;
    let name = format!("bench{}", std::process::id());
    // Socket files in a fresh private directory (no predictable /tmp path).
    let sockets = tempfile::Builder::new()
        .prefix("slosh-bench-")
        .tempdir()
        .map_err(|e| format!("socket directory: {e}"))?;

    // The plant's ends are made first: the children connect to them.
    let node = iox_node(&name, "plant")?;
    let iox_hop = |t: Transport| -> Result<IoxHop, String> {
        let lane = format!("{name}/{}", t.key());
        IoxHop::new(
            IoxTx::new(&node, &lane, 0)?,
            IoxRx::new(&node, &lane, 3)?,
            t,
            Some(RECV_TIMEOUT),
        )
    };
    let iox = iox_hop(Transport::Iceoryx2)?;
    let iox_listener = iox_hop(Transport::Iceoryx2Listener)?;
    let plant_sock = std::os::unix::net::UnixListener::bind(sockets.path().join("plant.sock"))
        .map_err(|e| format!("bind plant.sock: {e}"))?;
    let mut iox_kids = spawn_stages(&a, Transport::Iceoryx2, &name, None)?;
    let mut listener_kids = spawn_stages(&a, Transport::Iceoryx2Listener, &name, None)?;
    let mut uds_kids = spawn_stages(&a, Transport::Uds, &name, Some(sockets.path()))?;
    let uds = UdsHop::ring_bound(plant_sock, sockets.path(), "eso", Some(RECV_TIMEOUT))?;
    wait_ready(&mut iox_kids)?;
    wait_ready(&mut listener_kids)?;
    wait_ready(&mut uds_kids)?;

    let mut lanes = vec![
        new_lane(
            Transport::InProcess,
            Box::new(InProcess {
                chain: Chain::new(&setup)?,
                setup: setup.clone(),
                pending: None,
            }),
            &setup,
        )?,
        new_lane(Transport::Iceoryx2, Box::new(iox), &setup)?,
        new_lane(Transport::Iceoryx2Listener, Box::new(iox_listener), &setup)?,
        new_lane(Transport::Uds, Box::new(uds), &setup)?,
    ];
    // The processes of each lane, for the syscall count.
    let me = std::process::id();
    let pids = |k: &Children| -> Vec<u32> {
        std::iter::once(me)
            .chain(k.0.iter().map(|c| c.id()))
            .collect()
    };
    let lane_pids = [
        vec![me],
        pids(&iox_kids),
        pids(&listener_kids),
        pids(&uds_kids),
    ];

    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let hog = a.hog.then(|| crate::place::hog(a.hog_cpu, stop.clone()));
    let refused = rung(&a, None).apply();
    for r in &refused {
        tracing::warn!("slosh-bench: placement refused: {r}");
    }
    let rate = setup.scenario.loop_.rate_hz;
    let block_cycles = (a.block * rate).round().max(1.0) as u64;
    let mut timers: Vec<Latency> = (0..lanes.len()).map(|_| Latency::new()).collect();
    let rounds = ((a.secs / a.block / lanes.len() as f64).round() as usize).max(1);
    // One step per block: the warm-up, the timed rounds, the counted
    // blocks, and the payload sweep as one.
    let n = lanes.len() as u64;
    let steps = n * (rounds as u64 + 2) + u64::from(!a.no_sweep);
    tracing::info!(
        "{rounds} rounds of a {} s block per lane ({}), then one counted block per lane{}",
        a.block,
        lanes
            .iter()
            .map(|l| l.transport.key())
            .collect::<Vec<_>>()
            .join(", "),
        if a.no_sweep {
            ""
        } else {
            ", then the payload sweep (--no-sweep skips it)"
        }
    );
    let bar = slosh_progress::bar(steps, "blocks", a.json);
    // Warm-up: half a block each, not timed.
    bar.set_message("warm-up");
    for (lane, timer) in lanes.iter_mut().zip(&mut timers) {
        run_block(lane, &setup, block_cycles / 2, false, timer)?;
        bar.inc(1);
    }
    for round in 0..rounds {
        bar.set_message(format!("round {} of {rounds}", round + 1));
        for (lane, timer) in lanes.iter_mut().zip(&mut timers) {
            run_block(lane, &setup, block_cycles, true, timer)?;
            bar.inc(1);
        }
    }
    bar.set_message("syscalls and context switches (perf stat)");
    let mut counts = Vec::new();
    for ((lane, timer), pids) in lanes.iter_mut().zip(&mut timers).zip(&lane_pids) {
        counts.push(counters::per_cycle(pids, COUNTED_CYCLES, || {
            run_block(lane, &setup, COUNTED_CYCLES, false, timer)
        })?);
        bar.inc(1);
    }
    let sweep = if a.no_sweep {
        Value::Null
    } else {
        bar.set_message("payload sweep (--no-sweep skips it)");
        crate::hop::payload_sweep(&name, a.place)?
    };
    bar.finish_and_clear();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    if let Some(h) = hog {
        let _ = h.join();
    }
    for lane in &mut lanes {
        stop_lane(lane);
    }
    drop(iox_kids);
    drop(listener_kids);
    drop(uds_kids);

    let mut transports = serde_json::Map::new();
    for ((lane, timer), count) in lanes.iter().zip(&timers).zip(&counts) {
        let s = lane.all.summary();
        let key = lane.transport.key();
        lane.all
            .write_hgrm(&out.join(format!("{key}.hgrm")))
            .map_err(|e| e.to_string())?;
        transports.insert(
            key.into(),
            json!({
                "latency_us": summary_json(&s),
                "deadline_misses": lane.misses,
                "lost": lane.lost,
                "cycles": s.count,
                "moves_completed": lane.moves,
                "plant_timer_late_us": summary_json(&timer.summary()),
                "per_cycle": count,
                "spans_us": SPANS.iter().zip(&lane.spans).map(|(n, l)| {
                    let s = l.summary();
                    (n.to_string(), json!({"p50": s.p50, "p99": s.p99}))
                }).collect::<serde_json::Map<_, _>>(),
                // The plant after the same number of cycles on every
                // transport: equal bit for bit when every frame arrived intact.
                "x_final": lane.plant.axis.plant.state().iter().copied().collect::<Vec<f64>>(),
            }),
        );
    }
    let (inp, iox, listener, uds) = (&lanes[0], &lanes[1], &lanes[2], &lanes[3]);
    let quantiles = |num: &Lane, den: &Lane| {
        json!({
            "p50": ratios(num, den, 0.5),
            "p90": ratios(num, den, 0.9),
            "p99": ratios(num, den, 0.99),
            "p999": ratios(num, den, 0.999),
        })
    };
    let result = json!({
        "scenario": a.scenario.display().to_string(),
        "law": a.law.name(),
        "cbf": a.cbf.name(),
        "hog": a.hog,
        "secs": a.secs,
        "block_s": a.block,
        "rate_hz": rate,
        "placement": {"cpu": a.place.cpu, "fifo": a.place.fifo, "ladder": a.ladder, "refused": refused},
        "frame_bytes": std::mem::size_of::<Frame>(),
        "transports": transports,
        "ratios": {
            "iceoryx2_over_uds": quantiles(iox, uds),
            "iceoryx2_listener_over_uds": quantiles(listener, uds),
            "iceoryx2_over_iceoryx2_listener": quantiles(iox, listener),
            "iceoryx2_over_in_process": quantiles(iox, inp),
        },
        "payload_sweep": sweep,
    });
    crate::plot::percentiles(
        &out.join("loop_percentiles.png"),
        &format!(
            "loop end-to-end latency, {}",
            if a.hog {
                "CPU hog on the other core"
            } else {
                "idle"
            }
        ),
        &lanes
            .iter()
            .map(|l| (l.transport.key(), l.all.histogram()))
            .collect::<Vec<_>>(),
    )?;
    slosh_outfile::write(
        &out.join("loop.json"),
        serde_json::to_string_pretty(&result)
            .unwrap_or_default()
            .as_bytes(),
    )
    .map_err(|e| e.to_string())?;
    Ok(result)
}
