//! The EtherCAT CiA 402 bridge: one servo drive in cyclic synchronous
//! velocity mode (the thesis rig's Omron R88D-KN04H-ECT), driven through
//! ethercrab (pinned 0.7.1).
//!
//! * prepare (PRE-OP, off the chain): the device must be the expected one;
//!   the PDOs are assigned by revision ([`pdo::Assignment`]), mode 9 set,
//!   CSV checked in 0x6502, the mapping read back for the offsets, then
//!   SAFE-OP;
//! * enable: OP, then the power state machine one transition per cycle
//!   (0x06 → 0x07 → 0x0F) with 0x60FF = 0, each step within its timeout;
//! * each cycle one process-data exchange in [`Bridge::measure`]: the
//!   working counter, the AL state and the statusword are checked, x0 and
//!   v0 come from 0x6064/0x606C; [`Bridge::apply`] writes the integrated
//!   set-point v_set(t_{k+1}) = v_set(t_k) + u_k·dt that the next exchange
//!   sends;
//! * faults are latched, never reset here: a drive fault (with 0x603F),
//!   lost process data (`lost_cycles` bad exchanges in a row; the drive's
//!   own sync-manager watchdog stops the axis), the soft travel limits and
//!   the following error (the plant's safe stop then brakes through CSV);
//! * disable: 0x07 → 0x06 → 0x00, then back to INIT.
//!
//! [`Bridge::measure`]: crate::Bridge::measure
//! [`Bridge::apply`]: crate::Bridge::apply

pub mod cia402;
pub mod config;
pub mod link;
pub mod pdo;

use std::any::Any;
use std::sync::Arc;
use std::task::Waker;
use std::thread::JoinHandle;
use std::thread::ThreadId;
use std::time::{Duration, Instant};

use ethercrab::error::{Error as EcError, MailboxError};
use ethercrab::subdevice_group::{Op, PreOp, SafeOp};
use ethercrab::{MainDevice, MainDeviceConfig, PduRx, PduStorage, PduTx, SubDeviceGroup, Timeouts};
use futures_lite::future::block_on;
use serde::Serialize;
use slosh_control::sim::actuator;
use slosh_model::{Input, Params, State, Q4};

use crate::liquid::VirtualLiquid;
use crate::{BridgeError, BridgeKind, Fault, FaultKind, LiquidSource, ServoBridge};
pub use config::{EthercatConfig, Transport};
use pdo::{Assignment, Offsets};

/// Frames in flight at once.
const FRAMES: usize = 4;
/// Largest PDU payload.
const PDU: usize = PduStorage::element_size(256);
/// Largest process image (inputs and outputs of the one drive).
const PDI: usize = 128;

/// ethercrab wants room for at least two; the bridge checks there is one.
const SUBDEVICES: usize = 2;

type Group<S> = SubDeviceGroup<SUBDEVICES, PDI, ethercrab::DefaultLock, S>;

/// What the plant knows that the bridge needs: the model for the virtual
/// liquid sensor and the loop's period.
#[derive(Debug, Clone, Copy)]
pub struct Setup {
    /// The first mode's parameters.
    pub params: Params,
    /// The scenario's start [x, y] (m).
    pub start: [f64; 2],
    /// Loop period (s).
    pub dt: f64,
    /// RK4 sub-steps of the liquid model per period.
    pub substeps: usize,
    /// The actuator's bound on |u| (m/s²).
    pub u_bound: f64,
    /// The plan moves the container in y, which this one-axis rig cannot.
    pub moves_y: bool,
}

/// Starts a transport for ethercrab's PDU loop and returns what keeps it
/// running (dropped at the end).
pub type LinkStart = Box<dyn FnOnce(PduTx<'static>, PduRx<'static>) -> Box<dyn Any + Send> + Send>;

/// How frames reach the drive.
pub enum Link {
    /// The profile's interface and transport; `on_thread` runs first on
    /// each exchange thread (its placement: CPU, SCHED_FIFO).
    Interface {
        /// Placement of the exchange threads.
        on_thread: Arc<dyn Fn() -> Result<(), String> + Send + Sync>,
    },
    /// A transport in this process (the simulated drive in tests).
    InProcess(LinkStart),
}

/// The drive's state for the report.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, serde::Deserialize)]
pub struct DriveReport {
    /// Exchanges done in the loop.
    pub exchanges: u64,
    /// Exchanges that failed (timeout, working counter, AL state).
    pub bad_exchanges: u64,
    /// Longest run of bad exchanges.
    pub worst_bad_run: u32,
    /// The statusword last read.
    pub statusword: u16,
    /// The counts last read.
    pub position_counts: i32,
    /// Answers that came after their exchange gave up (raw transport).
    pub late_answers: u64,
}

enum Phase {
    Down,
    SafeOp(Group<SafeOp>),
    Op(Group<Op>),
}

/// The bridge.
pub struct EthercatBridge {
    cfg: EthercatConfig,
    setup: Setup,
    link: Option<Link>,
    md: Option<MainDevice<'static>>,
    guard: Option<Box<dyn Any + Send>>,
    exchange: Option<JoinHandle<()>>,
    phase: Phase,
    offsets: Option<Offsets>,
    /// Counts at x = 0.
    home: f64,
    liquid: VirtualLiquid,
    v_set: f64,
    x_cmd: f64,
    control: u16,
    bad_run: u32,
    cycle: u64,
    fault: Option<Fault>,
    report: DriveReport,
    link_stats: Option<Arc<link::LinkStats>>,
    /// The exchanging thread's waker, made once (not per cycle).
    waker: Option<(ThreadId, Waker)>,
}

impl EthercatBridge {
    /// A bridge on `link`, not yet opened.
    pub fn new(cfg: EthercatConfig, setup: Setup, link: Link) -> Self {
        let liquid = VirtualLiquid::new(
            setup.params,
            setup.start,
            setup.dt,
            setup.substeps,
            setup.u_bound,
        );
        Self {
            cfg,
            setup,
            link: Some(link),
            md: None,
            guard: None,
            exchange: None,
            phase: Phase::Down,
            offsets: None,
            home: 0.0,
            liquid,
            v_set: 0.0,
            x_cmd: setup.start[0],
            control: cia402::command::DISABLE_VOLTAGE,
            bad_run: 0,
            cycle: 0,
            fault: None,
            report: DriveReport::default(),
            link_stats: None,
            waker: None,
        }
    }

    /// Exchange counts and the last statusword.
    pub fn report(&self) -> DriveReport {
        let late = self.link_stats.as_ref();
        DriveReport {
            late_answers: late.map_or(0, |s| s.late.load(std::sync::atomic::Ordering::Relaxed)),
            ..self.report
        }
    }

    fn device(&self, what: String) -> BridgeError {
        BridgeError::Device(format!("ethercat {}: {what}", self.cfg.interface))
    }

    fn start_link(&mut self) -> Result<MainDevice<'static>, BridgeError> {
        // One PDU storage per bridge, for the process' lifetime (a bridge is
        // made once per run).
        let storage: &'static PduStorage<FRAMES, PDU> = Box::leak(Box::new(PduStorage::new()));
        let (tx, rx, pdu_loop) = storage
            .try_split()
            .map_err(|()| self.device("PDU storage already in use".into()))?;
        match self.link.take() {
            Some(Link::InProcess(start)) => self.guard = Some(start(tx, rx)),
            Some(Link::Interface { on_thread }) if self.cfg.transport == Transport::Raw => {
                let raw = link::RawLink::start(&self.cfg.interface, tx, rx, on_thread)
                    .map_err(|e| self.device(e))?;
                self.link_stats = Some(raw.stats.clone());
                self.guard = Some(Box::new(raw));
            }
            Some(Link::Interface { on_thread }) => {
                let iface = self.cfg.interface.clone();
                let (ok_tx, ok_rx) = std::sync::mpsc::channel::<Result<(), String>>();
                let handle = std::thread::Builder::new()
                    .name("ethercat".into())
                    .spawn(move || {
                        if let Err(e) = on_thread() {
                            let _ = ok_tx.send(Err(format!("exchange thread placement: {e}")));
                            return;
                        }
                        let _ = ok_tx.send(Ok(()));
                        if let Err(e) = ethercrab::std::tx_rx_task_io_uring(&iface, tx, rx) {
                            eprintln!(
                                "slosh-plant: ethercat {iface}: io_uring transport ended: {e}"
                            );
                        }
                    })
                    .map_err(|e| self.device(format!("exchange thread: {e}")))?;
                match ok_rx.recv() {
                    Ok(Ok(())) => {}
                    Ok(Err(e)) => return Err(BridgeError::Config(e)),
                    Err(_) => return Err(self.device("exchange thread ended at start".into())),
                }
                self.exchange = Some(handle);
            }
            None => return Err(self.device("prepared twice".into())),
        }
        let step = Duration::from_millis(self.cfg.step_timeout_ms);
        // Start-up is off the chain: generous PDU timeouts and retries. The
        // cycle's exchange has its own, short deadline (`exchange_on`).
        Ok(MainDevice::new(
            pdu_loop,
            Timeouts {
                pdu: Duration::from_millis(20),
                state_transition: step,
                wait_loop_delay: Duration::from_millis(1),
                mailbox_echo: step,
                mailbox_response: step,
                ..Timeouts::default()
            },
            MainDeviceConfig {
                retry_behaviour: ethercrab::RetryBehaviour::Count(3),
                ..MainDeviceConfig::default()
            },
        ))
    }

    fn configure(&mut self, md: &MainDevice<'static>) -> Result<Group<SafeOp>, BridgeError> {
        let iface = self.cfg.interface.clone();
        let group: Group<PreOp> =
            block_on(md.init_single_group::<SUBDEVICES, PDI>(ethercrab::std::ethercat_now))
                .map_err(|e| self.device(format!("no EtherCAT device answered ({e})")))?;
        if group.len() != 1 {
            return Err(self.device(format!(
                "found {} devices; the bridge drives exactly one drive",
                group.len()
            )));
        }
        let sd = group
            .subdevice(md, 0)
            .map_err(|e| self.device(format!("device 0: {e}")))?;
        let id = sd.identity();
        let want = self.cfg.expect;
        if (id.vendor_id, id.product_id) != (want.vendor, want.product) {
            return Err(self.device(format!(
                "device 0 ({}) is vendor {:#x} product {:#x}, not the expected vendor {:#x} product {:#x} (R88D-KN04H-ECT)",
                sd.name(),
                id.vendor_id,
                id.product_id,
                want.vendor,
                want.product
            )));
        }
        let sdo_err = |what: String, e: EcError| match e {
            EcError::Mailbox(MailboxError::Aborted { code, .. }) => BridgeError::Device(format!(
                "ethercat {iface}: {what} refused by the drive: abort code {code:?} ({code})"
            )),
            e => BridgeError::Device(format!("ethercat {iface}: {what}: {e}")),
        };
        let modes: u32 = block_on(sd.sdo_read(pdo::object::SUPPORTED_MODES, 0))
            .map_err(|e| sdo_err("SDO read 0x6502:00 (supported drive modes)".into(), e))?;
        if modes & (1 << 8) == 0 {
            return Err(self.device(format!(
                "the drive does not support cyclic synchronous velocity (0x6502 = {modes:#010x}, bit 8 clear)"
            )));
        }
        let plan = Assignment::for_revision(id.revision);
        let write_array = |index: u16, values: &[u32]| -> Result<(), BridgeError> {
            block_on(sd.sdo_write(index, 0, 0u8))
                .map_err(|e| sdo_err(format!("SDO write {index:#06x}:00 = 0"), e))?;
            for (i, v) in values.iter().enumerate() {
                let sub = i as u8 + 1;
                let r = if matches!(index, 0x1C12 | 0x1C13) {
                    block_on(sd.sdo_write(index, sub, *v as u16))
                } else {
                    block_on(sd.sdo_write(index, sub, *v))
                };
                r.map_err(|e| sdo_err(format!("SDO write {index:#06x}:{sub:02x} = {v:#x}"), e))?;
            }
            let n = values.len() as u8;
            block_on(sd.sdo_write(index, 0, n))
                .map_err(|e| sdo_err(format!("SDO write {index:#06x}:00 = {n}"), e))
        };
        if !plan.rx_map.is_empty() {
            let rx: Vec<u32> = plan.rx_map.iter().map(|&e| pdo::encode(e)).collect();
            let tx: Vec<u32> = plan.tx_map.iter().map(|&e| pdo::encode(e)).collect();
            write_array(plan.rx, &rx)?;
            write_array(plan.tx, &tx)?;
        }
        write_array(0x1C12, &[plan.rx as u32])?;
        write_array(0x1C13, &[plan.tx as u32])?;
        block_on(sd.sdo_write(pdo::object::MODE, 0, pdo::CSV)).map_err(|e| {
            sdo_err(
                "SDO write 0x6060:00 = 9 (cyclic synchronous velocity)".into(),
                e,
            )
        })?;
        // The offsets come from what the drive reports, not from our plan.
        let mut mapped = [Vec::new(), Vec::new()];
        for (m, assign) in mapped.iter_mut().zip([0x1C12u16, 0x1C13]) {
            let read_u8 = |i: u16, s: u8| {
                block_on(sd.sdo_read::<u8>(i, s))
                    .map_err(|e| sdo_err(format!("SDO read {i:#06x}:{s:02x}"), e))
            };
            for a in 1..=read_u8(assign, 0)? {
                let pdo_index: u16 = block_on(sd.sdo_read(assign, a))
                    .map_err(|e| sdo_err(format!("SDO read {assign:#06x}:{a:02x}"), e))?;
                for s in 1..=read_u8(pdo_index, 0)? {
                    let v: u32 = block_on(sd.sdo_read(pdo_index, s))
                        .map_err(|e| sdo_err(format!("SDO read {pdo_index:#06x}:{s:02x}"), e))?;
                    m.push(pdo::decode(v));
                }
            }
        }
        let offsets = Offsets::from_mapping(&mapped[0], &mapped[1]).map_err(|e| self.device(e))?;
        let group = block_on(group.into_safe_op(md))
            .map_err(|e| self.device(format!("PRE-OP -> SAFE-OP: {e}")))?;
        let sd = group
            .subdevice(md, 0)
            .map_err(|e| self.device(format!("device 0: {e}")))?;
        let io = sd.io_raw();
        if (io.outputs().len(), io.inputs().len()) != (offsets.out_len, offsets.in_len) {
            return Err(self.device(format!(
                "process data is {} out / {} in bytes, the mapping says {} / {}",
                io.outputs().len(),
                io.inputs().len(),
                offsets.out_len,
                offsets.in_len
            )));
        }
        drop(io);
        self.offsets = Some(offsets);
        Ok(group)
    }

    /// One exchange: write the outputs, read the inputs; `None` on a bad
    /// exchange (timeout, working counter, AL state).
    fn exchange(&mut self) -> Option<pdo::Inputs> {
        let (Some(md), Some(off)) = (self.md.as_ref(), self.offsets) else {
            return None;
        };
        let v_counts = (self.v_set * self.cfg.counts_per_m())
            .round()
            .clamp(i32::MIN as f64, i32::MAX as f64) as i32;
        let control = self.control;
        let deadline = Duration::from_micros(self.cfg.exchange_timeout_us);
        let me = std::thread::current().id();
        if self.waker.as_ref().map(|w| w.0) != Some(me) {
            let w = Waker::from(Arc::new(Unpark(std::thread::current())));
            self.waker = Some((me, w));
        }
        let (_, waker) = self.waker.as_ref()?;
        let cmd = (control, v_counts);
        let (ok, inputs) = match &self.phase {
            Phase::Op(g) => exchange_on(g, md, &off, cmd, deadline, (true, waker)),
            Phase::SafeOp(g) => exchange_on(g, md, &off, cmd, deadline, (false, waker)),
            Phase::Down => (false, None),
        };
        if ok {
            self.bad_run = 0;
            if let Some(i) = inputs {
                self.report.statusword = i.status;
                self.report.position_counts = i.position;
            }
            inputs
        } else {
            self.bad_run += 1;
            self.report.bad_exchanges += 1;
            self.report.worst_bad_run = self.report.worst_bad_run.max(self.bad_run);
            None
        }
    }

    /// Exchange every millisecond until `done` says so or the step times out.
    fn paced(
        &mut self,
        what: &str,
        mut done: impl FnMut(&mut Self, Option<pdo::Inputs>) -> Result<bool, BridgeError>,
    ) -> Result<(), BridgeError> {
        let t0 = Instant::now();
        let limit = Duration::from_millis(self.cfg.step_timeout_ms);
        loop {
            let inputs = self.exchange();
            if done(self, inputs)? {
                return Ok(());
            }
            if t0.elapsed() > limit {
                return Err(self.device(format!(
                    "{what} not reached within {} ms (statusword {:#06x})",
                    self.cfg.step_timeout_ms, self.report.statusword
                )));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn latch(&mut self, kind: FaultKind, code: u32) {
        if self.fault.is_none() {
            self.fault = Some(Fault {
                kind,
                code,
                cycle: self.cycle,
            });
        }
    }

    fn metres(&self, counts: i32) -> f64 {
        (counts as f64 - self.home) / self.cfg.counts_per_m()
    }
}

/// One process-data exchange within `deadline` (a frame still out then
/// is dropped; ethercrab releases it).
fn exchange_on<S>(
    g: &Group<S>,
    md: &MainDevice<'static>,
    off: &Offsets,
    (control, v_counts): (u16, i32),
    deadline: Duration,
    (op, waker): (bool, &Waker),
) -> (bool, Option<pdo::Inputs>)
where
    S: ethercrab::subdevice_group::HasPdi,
{
    let Ok(sd) = g.subdevice(md, 0) else {
        return (false, None);
    };
    off.write(&mut sd.outputs_raw_mut(), control, v_counts);
    let until = Instant::now() + deadline;
    let Some(Ok(r)) = run_until(g.tx_rx(md), until, waker) else {
        return (false, None);
    };
    // LRW: read (1) + write (2) by the one drive.
    let want_state = if op {
        ethercrab::SubDeviceState::Op
    } else {
        ethercrab::SubDeviceState::SafeOp
    };
    let ok = r.working_counter == 3 && r.subdevice_states.first() == Some(&want_state);
    (ok, if ok { off.read(&sd.inputs_raw()) } else { None })
}

/// Wakes the thread that waits in [`run_until`].
struct Unpark(std::thread::Thread);

impl std::task::Wake for Unpark {
    fn wake(self: Arc<Self>) {
        self.0.unpark();
    }
}

/// Poll `fut` on this thread until it is ready or `until` passes (then it
/// is dropped): parked in between, woken by `waker` (this thread's). No
/// allocation, unlike a reactor's timer.
fn run_until<F: std::future::Future>(fut: F, until: Instant, waker: &Waker) -> Option<F::Output> {
    let mut fut = std::pin::pin!(fut);
    let mut cx = std::task::Context::from_waker(waker);
    loop {
        if let std::task::Poll::Ready(v) = fut.as_mut().poll(&mut cx) {
            return Some(v);
        }
        let now = Instant::now();
        if now >= until {
            return None;
        }
        std::thread::park_timeout(until - now);
    }
}

impl ServoBridge for EthercatBridge {
    fn kind(&self) -> BridgeKind {
        BridgeKind::Ethercat
    }

    fn liquid(&self) -> LiquidSource {
        LiquidSource::Model
    }

    fn prepare(&mut self) -> Result<(), BridgeError> {
        if self.setup.moves_y {
            return Err(BridgeError::Config(
                "bridge.kind = \"ethercat\": the rig drives one axis (x), but the plan moves the container in y".into(),
            ));
        }
        let md = self.start_link()?;
        let group = self.configure(&md);
        self.md = Some(md);
        self.phase = Phase::SafeOp(group?);
        Ok(())
    }

    fn enable(&mut self) -> Result<(), BridgeError> {
        let Some(md) = self.md.as_ref() else {
            return Err(self.device("not prepared".into()));
        };
        let Phase::SafeOp(g) = std::mem::replace(&mut self.phase, Phase::Down) else {
            return Err(self.device("not in SAFE-OP".into()));
        };
        let g = block_on(g.request_into_op(md))
            .map_err(|e| self.device(format!("SAFE-OP -> OP: {e}")))?;
        self.phase = Phase::Op(g);
        self.control = cia402::command::DISABLE_VOLTAGE;
        self.paced("AL state OP", |_, i| Ok(i.is_some()))?;
        loop {
            let mut state = cia402::State::NotReady;
            self.paced("a statusword", |_, i| {
                if let Some(i) = i {
                    state = cia402::State::of(i.status);
                    if cia402::State::is_fault(i.status) {
                        return Err(BridgeError::Device(format!(
                            "the drive is in fault (0x603F = {:#06x}); the bridge never resets a fault: clear it at the drive",
                            i.error_code
                        )));
                    }
                }
                Ok(i.is_some())
            })?;
            let Some((cw, next)) = cia402::step_up(state) else {
                break;
            };
            self.control = cw;
            self.paced(next.name(), |_, i| {
                Ok(i.is_some_and(|i| cia402::State::of(i.status) == next))
            })?;
        }
        let mut first = None;
        self.paced("position", |_, i| {
            first = i;
            Ok(i.is_some())
        })?;
        let Some(first) = first else {
            return Err(self.device("no position read".into()));
        };
        let cpm = self.cfg.counts_per_m();
        self.home = match self.cfg.home_counts {
            Some(h) => h as f64,
            None => first.position as f64 - self.setup.start[0] * cpm,
        };
        let x0 = self.metres(first.position);
        self.x_cmd = x0;
        self.v_set = 0.0;
        self.liquid.correct_x(x0, first.velocity as f64 / cpm);
        Ok(())
    }

    fn measure(&mut self) -> Q4 {
        self.report.exchanges += 1;
        let cpm = self.cfg.counts_per_m();
        match self.exchange() {
            Some(i) => {
                let (x0, v0) = (self.metres(i.position), i.velocity as f64 / cpm);
                self.liquid.correct_x(x0, v0);
                // A fault, or power lost without one (a quick stop at the
                // drive, safe torque off): the axis no longer follows.
                if cia402::State::is_fault(i.status)
                    || cia402::State::of(i.status) != cia402::State::OperationEnabled
                {
                    self.latch(FaultKind::Drive, i.error_code as u32);
                }
                let [lo, hi] = self.cfg.soft_limits;
                if !(lo..=hi).contains(&x0) {
                    self.latch(FaultKind::TravelLimit, 0);
                }
                if (self.x_cmd - x0).abs() > self.cfg.following_error_max {
                    self.latch(FaultKind::Following, 0);
                }
            }
            None if self.bad_run >= self.cfg.lost_cycles => self.latch(FaultKind::ProcessData, 0),
            None => {}
        }
        self.liquid.q()
    }

    fn apply(&mut self, k: u64, u: Input) {
        self.cycle = k;
        let a = actuator(u, self.setup.u_bound).x;
        let dt = self.setup.dt;
        // The set-point the next exchange sends; its integral is where the
        // container should be.
        self.x_cmd += (self.v_set + 0.5 * a * dt) * dt;
        self.v_set += a * dt;
        self.control = cia402::command::ENABLE_OPERATION;
        self.liquid.predict(Input::new(a, 0.0));
    }

    fn state(&self) -> State {
        self.liquid.state()
    }

    fn container_velocity(&self) -> [f64; 2] {
        let x = self.liquid.state();
        [x[6], 0.0]
    }

    fn fault(&self) -> Option<Fault> {
        self.fault
    }

    fn drive_report(&self) -> Option<DriveReport> {
        Some(self.report())
    }

    fn disable(&mut self) {
        // Power down one transition per cycle, then INIT; best effort: a
        // lost link leaves the drive to its own watchdog.
        self.v_set = 0.0;
        if matches!(self.phase, Phase::Op(_)) {
            for _ in 0..4 {
                let mut state = None;
                let _ = self.paced("a statusword", |_, i| {
                    state = i.map(|i| cia402::State::of(i.status));
                    Ok(i.is_some())
                });
                let Some((cw, next)) = state.and_then(cia402::step_down) else {
                    break;
                };
                self.control = cw;
                let _ = self.paced(next.name(), |_, i| {
                    Ok(i.is_some_and(|i| cia402::State::of(i.status) == next))
                });
            }
        }
        if let Some(md) = self.md.as_ref() {
            let phase = std::mem::replace(&mut self.phase, Phase::Down);
            let _ = match phase {
                Phase::Op(g) => block_on(async {
                    let g = g.into_safe_op(md).await?;
                    let g = g.into_pre_op(md).await?;
                    g.into_init(md).await.map(drop)
                }),
                Phase::SafeOp(g) => block_on(async {
                    let g = g.into_pre_op(md).await?;
                    g.into_init(md).await.map(drop)
                }),
                Phase::Down => Ok(()),
            };
        }
        if let Some(md) = self.md.take() {
            // SAFETY: every group of this main device was dropped above.
            let _ = unsafe { md.release_all() };
        }
        self.guard = None;
        if let Some(t) = self.exchange.take() {
            let _ = t.join();
        }
    }
}

impl Drop for EthercatBridge {
    fn drop(&mut self) {
        if self.md.is_some() {
            self.disable();
        }
    }
}
