//! slosh-recorder: the flight recorder. Subscribes to every topic of a run
//! (Measurement, Estimate, every controller's Command, Actuation, Status,
//! Control, the trajectory and its replans) with a deep buffer of its own
//! and writes every sample to a log (slosh-record: checksummed frames,
//! flushed chunk by chunk, so a crash loses at most the last chunk).
//!
//! It runs off the chain (the launcher leaves it on the other core at
//! normal priority) and never makes a publisher wait: it wakes every
//! `DRAIN_MS` and drains what arrived into its deep buffers
//! (`slosh_wire::services::RECORDER_BUFFER` samples per topic); a recorder
//! that fell further behind loses the oldest, which is counted from the
//! sequence numbers and reported, never silent. READY once subscribed, so
//! the log starts at cycle 0. With `--live ADDR` it also serves the live
//! view (`live`: Foxglove WebSocket, decimated); with `--file` it writes
//! the log; either or both.

mod live;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use serde::Serialize;
use slosh_node::args::{Common, Start};
use slosh_node::clock::now_ns;
use slosh_node::process::main_with;
use slosh_node::wait::{Ticks, Wait};
use slosh_node::{report, ProcError};
use slosh_record::{Header, PlanRecord, Record, ReplanMessage, Sample, Writer, FORMAT_VERSION};
use slosh_wire::*;

/// How often the recorder drains its subscriptions (realtime; lockstep
/// drains every `LOCKSTEP_DRAIN_MS` and reports its progress each time, the
/// plant waits for it).
const DRAIN_MS: u64 = 5;
const LOCKSTEP_DRAIN_MS: u64 = 1;

/// The flight recorder of the slosh stack.
#[derive(Parser)]
#[command(name = "slosh-recorder", version, about)]
struct Args {
    #[command(flatten)]
    common: Common,
    /// The log to write.
    #[arg(long)]
    file: Option<PathBuf>,
    /// Serve the live view (Foxglove WebSocket) on HOST:PORT.
    #[arg(long)]
    live: Option<String>,
    /// Keep the live view open this long after the run (s), showing its
    /// last state; SIGINT or SIGTERM closes it sooner.
    #[arg(long, default_value_t = 0.0)]
    live_grace: f64,
    /// Git revision of the launcher (the log's header).
    #[arg(long, default_value = "unknown")]
    git_rev: String,
    /// The run's mode (header).
    #[arg(long, default_value = "realtime")]
    mode: String,
    /// The run's controller (header).
    #[arg(long, default_value = "")]
    controller: String,
    /// The run's CBF form (header).
    #[arg(long, default_value = "")]
    cbf: String,
}

/// What the recorder kept and lost, per topic (`recorder.json`).
#[derive(Debug, Default, Serialize)]
struct RecorderReport {
    file: String,
    records: u64,
    bytes: u64,
    /// Samples per topic.
    kept: BTreeMap<&'static str, u64>,
    /// Samples missing from a topic's sequence: never published (a cycle
    /// a stage skipped) or overwritten before the recorder drained them;
    /// `slosh run` compares `kept` with what each stage published.
    gaps: BTreeMap<&'static str, u64>,
    /// The live view's port and the messages it published (null without).
    live_port: Option<u16>,
    live_published: Option<u64>,
    /// Live-view clients cut off at the end, still owed data (null without
    /// the live view).
    live_clients_cut: Option<u64>,
}

/// Counts a sequence's gaps, per source.
#[derive(Default)]
struct Gaps {
    last: BTreeMap<u64, u64>,
    lost: u64,
}

impl Gaps {
    fn see(&mut self, source: u64, seq: u64) {
        if let Some(&l) = self.last.get(&source) {
            self.lost += seq.saturating_sub(l + 1);
        }
        self.last.insert(source, seq);
    }
}

fn main() {
    main_with("slosh-recorder", || run(Args::parse()))
}

/// Every subscription of the recorder.
struct Subs {
    meas: Sub<Measurement>,
    est: Sub<Estimate>,
    cmd: Sub<Command>,
    act: Sub<Actuation>,
    status: Sub<Status>,
    control: Sub<Control>,
    traj: Sub<TrajectorySample>,
    replan: Sub<ReplanMsg>,
}

/// The log being written and its bookkeeping.
struct Recorder {
    log: Option<Writer>,
    live: Option<live::Live>,
    rep: RecorderReport,
    gaps: BTreeMap<&'static str, Gaps>,
    err: Option<ProcError>,
}

impl Recorder {
    fn push(&mut self, s: Sample, source_seq: Option<(u64, u64)>) {
        let topic = s.topic();
        *self.rep.kept.entry(topic).or_default() += 1;
        if let Some((source, seq)) = source_seq {
            self.gaps.entry(topic).or_default().see(source, seq);
        }
        let r = Record {
            recv_ns: now_ns(),
            sample: s,
        };
        if let Some(live) = &mut self.live {
            match &r.sample {
                Sample::Plan(p) => live.on_plan(p),
                Sample::Measurement(m) => live.on_measurement(m),
                Sample::Actuation(a) => live.on_actuation(a),
                _ => {}
            }
        }
        if let Some(Err(e)) = self.log.as_mut().map(|l| l.push(&r)) {
            self.err.get_or_insert(ProcError::Failed(e.to_string()));
        }
    }

    /// Everything that arrived since the last drain, topic by topic;
    /// returns the newest measurement's cycle.
    fn drain(&mut self, s: &Subs) -> Option<u64> {
        let mut newest = None;
        while let Some(t) = s.traj.next_in_place() {
            // Copied out at once: the recorder must not hold a plan chunk.
            let p = PlanRecord::of(t.payload());
            drop(t);
            self.push(Sample::Plan(p), None);
        }
        // Measurement and Actuation interleaved by cycle, so the live view
        // pairs each published cycle's two.
        loop {
            let m = s.meas.next();
            if let Some(m) = m {
                newest = Some(m.seq);
                self.push(Sample::Measurement(m), Some((0, m.seq)));
            }
            let a = s.act.next();
            if let Some(a) = a {
                self.push(Sample::Actuation(a), Some((0, a.seq)));
            }
            if m.is_none() && a.is_none() {
                break;
            }
        }
        while let Some(e) = s.est.next() {
            self.push(Sample::Estimate(e), Some((0, e.seq)));
        }
        while let Some(c) = s.cmd.next() {
            self.push(Sample::Command(c), Some((c.controller_id as u64, c.seq)));
        }
        while let Some(st) = s.status.next() {
            self.push(Sample::Status(st), Some((st.pid as u64, st.seq)));
        }
        while let Some(c) = s.control.next() {
            self.push(Sample::Control(c), None);
        }
        while let Some(r) = s.replan.next() {
            self.push(Sample::Replan(ReplanMessage::from(&r)), None);
        }
        newest
    }
}

fn run(args: Args) -> Result<(), ProcError> {
    let Start {
        run, out, scenario, ..
    } = args.common.start()?;
    if args.file.is_none() && args.live.is_none() {
        return Err(ProcError::Input("give --file and/or --live".into()));
    }
    let scenario_text = std::fs::read_to_string(&args.common.scenario)
        .map_err(|e| ProcError::Input(format!("{}: {e}", args.common.scenario.display())))?;
    let member = Member::join(&run, ProcessKind::Recorder, 0)?;
    let st = member.stack();
    let subs = Subs {
        meas: st.subscriber_deep::<Measurement>()?,
        est: st.subscriber_deep::<Estimate>()?,
        cmd: st.subscriber_deep::<Command>()?,
        act: st.subscriber_deep::<Actuation>()?,
        status: st.subscriber_deep::<Status>()?,
        control: st.subscriber_deep::<Control>()?,
        traj: st.subscriber_quiet::<TrajectorySample>()?,
        replan: st.subscriber_deep::<ReplanMsg>()?,
    };
    let header = Header {
        format: FORMAT_VERSION,
        slosh_version: env!("CARGO_PKG_VERSION").into(),
        git_rev: args.git_rev.clone(),
        layout_tag: wire_tag(),
        run: run.as_str().into(),
        mode: args.mode.clone(),
        scenario_path: args.common.scenario.display().to_string(),
        scenario_text,
        controller: args.controller.clone(),
        cbf: args.cbf.clone(),
        created_unix_ms: slosh_node::clock::unix_ms(),
        created_monotonic_ns: now_ns(),
    };
    let log = match &args.file {
        Some(f) => Some(Writer::create(f, &header).map_err(|e| ProcError::Input(e.to_string()))?),
        None => None,
    };
    let live = match &args.live {
        Some(addr) => Some(live::Live::start(addr, &scenario).map_err(ProcError::Input)?),
        None => None,
    };
    let mut rec = Recorder {
        log,
        rep: RecorderReport {
            file: args
                .file
                .as_ref()
                .map_or(String::new(), |f| f.display().to_string()),
            live_port: live.as_ref().map(live::Live::port),
            ..Default::default()
        },
        live,
        gaps: BTreeMap::new(),
        err: None,
    };
    member.report(Status {
        state: Life::Ready.code(),
        ..Default::default()
    });

    let lockstep = args.mode == "lockstep";
    let every = if lockstep {
        LOCKSTEP_DRAIN_MS
    } else {
        DRAIN_MS
    };
    let mut wait = Wait::new()?;
    let on_ctl = wait.on(member.control())?;
    let mut ticks = Ticks::new(Duration::from_millis(every));
    let mut drained = 0u64;
    loop {
        let woke = wait.until(Some(ticks.next()))?;
        let stop = woke.stop || (woke.has(on_ctl) && member.stop_requested());
        ticks.due();
        if let Some(k) = rec.drain(&subs) {
            drained += 1;
            // The lockstep plant runs only so far ahead of this.
            if lockstep || drained.is_multiple_of(20) {
                member.status(Life::Running, drained, k);
            }
        }
        if stop || rec.err.is_some() {
            break;
        }
    }
    // What the stages sent just before STOP.
    std::thread::sleep(Duration::from_millis(2 * DRAIN_MS));
    rec.drain(&subs);
    let Recorder {
        log,
        live,
        mut rep,
        gaps,
        err,
    } = rec;
    rep.gaps = gaps.iter().map(|(t, g)| (*t, g.lost)).collect();
    if let Some(log) = log {
        rep.records = log.records();
        let (_, bytes) = log.finish().map_err(|e| ProcError::Failed(e.to_string()))?;
        rep.bytes = bytes;
    }
    if let Some(live) = live {
        if args.live_grace > 0.0 {
            // The log is whole already; the view shows the run's end.
            let until = now_ns() + (args.live_grace * 1e9) as u64;
            while now_ns() < until && !slosh_node::process::interrupted_by_termination() {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        rep.live_published = Some(live.published);
        rep.live_clients_cut = Some(live.stop());
    }
    report::write(&out, "recorder.json", &rep)?;
    member.status(Life::Exited, 0, 0);
    match err {
        Some(e) => Err(e),
        None => Ok(()),
    }
}
