//! One CiA 402 drive over EtherCAT, without the bridge's physics: open and
//! configure it (PRE-OP → SAFE-OP), take it to OP, exchange process data,
//! walk the power state machine one transition per exchange, reset a
//! fault on the operator's word, shut it down. The bridge drives it each
//! cycle; `slosh drive` uses it alone.

use std::any::Any;
use std::sync::Arc;
use std::task::Waker;
use std::thread::{JoinHandle, ThreadId};
use std::time::{Duration, Instant};

use ethercrab::error::{Error as EcError, MailboxError, TimeoutError};
use ethercrab::subdevice_group::{Op, PreOp, SafeOp};
use ethercrab::{MainDevice, MainDeviceConfig, PduStorage, SubDeviceGroup, Timeouts};
use serde::Serialize;

use super::cia402::{self, State};
use super::pdo::{self, Assignment, Inputs, Offsets};
use super::{link, DriveReport, EthercatConfig, Link, Transport};
use crate::BridgeError;

/// Frames in flight at once.
const FRAMES: usize = 4;
/// Largest PDU payload.
const PDU: usize = PduStorage::element_size(256);
/// Largest process image (inputs and outputs of the one drive).
const PDI: usize = 128;

/// ethercrab wants room for at least two; the drive checks there is one.
const SUBDEVICES: usize = 2;

type Group<S> = SubDeviceGroup<SUBDEVICES, PDI, ethercrab::DefaultLock, S>;

enum Phase {
    Down,
    SafeOp(Group<SafeOp>),
    Op(Group<Op>),
}

/// Who answered.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Identity {
    /// Its name from the EEPROM.
    pub name: String,
    /// Vendor ID.
    pub vendor: u32,
    /// Product code.
    pub product: u32,
    /// Revision (it chooses the PDO assignment).
    pub revision: u32,
    /// Serial number.
    pub serial: u32,
}

/// The drive.
pub struct Drive {
    cfg: EthercatConfig,
    link: Option<Link>,
    md: Option<MainDevice<'static>>,
    guard: Option<Box<dyn Any + Send>>,
    exchange: Option<JoinHandle<()>>,
    phase: Phase,
    offsets: Option<Offsets>,
    identity: Option<Identity>,
    /// What the next exchange sends: controlword and 0x60FF in counts/s.
    control: u16,
    v_counts: i32,
    bad_run: u32,
    report: DriveReport,
    link_stats: Option<Arc<link::LinkStats>>,
    /// The exchanging thread's waker, made once (not per cycle).
    waker: Option<(ThreadId, Waker)>,
    /// The interface is this drive's until it is closed.
    lock: Option<slosh_packet::InterfaceLock>,
}

impl Drive {
    /// A drive on `link`, not yet opened.
    pub fn new(cfg: EthercatConfig, link: Link) -> Self {
        Self {
            cfg,
            link: Some(link),
            md: None,
            guard: None,
            exchange: None,
            phase: Phase::Down,
            offsets: None,
            identity: None,
            control: cia402::command::DISABLE_VOLTAGE,
            v_counts: 0,
            bad_run: 0,
            report: DriveReport::default(),
            link_stats: None,
            waker: None,
            lock: None,
        }
    }

    /// Its settings.
    pub fn config(&self) -> &EthercatConfig {
        &self.cfg
    }

    /// Who answered (after [`Drive::open`]).
    pub fn identity(&self) -> Option<&Identity> {
        self.identity.as_ref()
    }

    /// Exchange counts and the last statusword.
    pub fn report(&self) -> DriveReport {
        let late = self.link_stats.as_ref();
        DriveReport {
            late_answers: late.map_or(0, |s| s.late.load(std::sync::atomic::Ordering::Relaxed)),
            ..self.report
        }
    }

    /// Bad exchanges in a row, up to the last one.
    pub fn bad_run(&self) -> u32 {
        self.bad_run
    }

    /// An error naming the interface.
    pub fn error(&self, what: String) -> BridgeError {
        BridgeError::Device(format!("ethercat {}: {what}", self.cfg.interface))
    }

    /// What the next exchanges send (0x6040, 0x60FF in counts/s).
    pub fn set_outputs(&mut self, control: u16, v_counts: i32) {
        self.control = control;
        self.v_counts = v_counts;
    }

    /// Start the transport, check and configure the device, up to SAFE-OP.
    pub fn open(&mut self) -> Result<(), BridgeError> {
        let md = self.start_link()?;
        let group = self.configure(&md);
        self.md = Some(md);
        self.phase = Phase::SafeOp(group?);
        Ok(())
    }

    /// SAFE-OP → OP, then the first good exchange.
    pub fn into_op(&mut self) -> Result<(), BridgeError> {
        let Some(md) = self.md.as_ref() else {
            return Err(self.error("not opened".into()));
        };
        let Phase::SafeOp(g) = std::mem::replace(&mut self.phase, Phase::Down) else {
            return Err(self.error("not in SAFE-OP".into()));
        };
        let g = within(self.start_limit(), g.request_into_op(md))
            .map_err(|e| self.error(format!("SAFE-OP -> OP: {e}")))?;
        self.phase = Phase::Op(g);
        self.paced("AL state OP", |_, i| Ok(i.is_some()))
    }

    /// The inputs of the next good exchange.
    pub fn read(&mut self) -> Result<Inputs, BridgeError> {
        let mut got = None;
        self.paced("an answer", |_, i| {
            got = i;
            Ok(i.is_some())
        })?;
        got.ok_or_else(|| self.error("no answer".into()))
    }

    /// Power to operation enabled, one transition per step (0x06 → 0x07 →
    /// 0x0F); a drive in fault is refused with its code (the drive is
    /// never reset here: that is [`Drive::reset_fault`], the operator's).
    pub fn power_up(&mut self) -> Result<(), BridgeError> {
        loop {
            let i = self.read()?;
            if State::is_fault(i.status) {
                return Err(self.error(format!(
                    "the drive is in fault (0x603F = {:#06x}); the bridge never resets a fault: see to its cause, then `slosh drive reset`",
                    i.error_code
                )));
            }
            let Some((cw, next)) = cia402::step_up(State::of(i.status)) else {
                return Ok(());
            };
            self.step(cw, next)?;
        }
    }

    /// Power down, one transition per step (0x07 → 0x06 → 0x00), with
    /// zero velocity.
    pub fn power_down(&mut self) -> Result<(), BridgeError> {
        self.v_counts = 0;
        for _ in 0..4 {
            let i = self.read()?;
            let Some((cw, next)) = cia402::step_down(State::of(i.status)) else {
                return Ok(());
            };
            self.step(cw, next)?;
        }
        Ok(())
    }

    /// The operator's fault reset: from fault, controlword 0x00 then the
    /// rising edge of bit 7 (0x80) until switch on disabled. Returns the
    /// code that was cleared (None: there was no fault); an error when the
    /// fault stays (its cause is still present).
    pub fn reset_fault(&mut self) -> Result<Option<u16>, BridgeError> {
        self.v_counts = 0;
        let mut i = self.read()?;
        // A fault reaction ends in fault by itself.
        if State::of(i.status) == State::FaultReactionActive {
            self.paced("fault", |_, i| {
                Ok(i.is_some_and(|i| State::of(i.status) == State::Fault))
            })?;
            i = self.read()?;
        }
        if !State::is_fault(i.status) {
            return Ok(None);
        }
        let code = i.error_code;
        self.control = cia402::command::DISABLE_VOLTAGE;
        self.read()?;
        let cleared = self.step(cia402::command::FAULT_RESET, State::SwitchOnDisabled);
        self.control = cia402::command::DISABLE_VOLTAGE;
        match cleared {
            Ok(()) => Ok(Some(code)),
            Err(_) => {
                let now = self.read().map(|i| i.error_code).unwrap_or(code);
                Err(self.error(format!(
                    "fault 0x603F = {code:#06x} did not clear within {} ms (now {now:#06x}): its cause is still present",
                    self.cfg.step_timeout_ms
                )))
            }
        }
    }

    /// Send `cw` until the drive shows `next`, within the step timeout.
    fn step(&mut self, cw: u16, next: State) -> Result<(), BridgeError> {
        self.control = cw;
        self.paced(next.name(), |_, i| {
            Ok(i.is_some_and(|i| State::of(i.status) == next))
        })
    }

    /// Power down (best effort: a lost link leaves the drive to its own
    /// watchdog), back to INIT, release the device and stop the transport.
    pub fn close(&mut self) {
        if matches!(self.phase, Phase::Op(_)) {
            let _ = self.power_down();
        }
        if let Some(md) = self.md.as_ref() {
            let phase = std::mem::replace(&mut self.phase, Phase::Down);
            let limit = self.start_limit();
            let _ = match phase {
                Phase::Op(g) => within(limit, async {
                    let g = g.into_safe_op(md).await?;
                    let g = g.into_pre_op(md).await?;
                    g.into_init(md).await.map(drop)
                }),
                Phase::SafeOp(g) => within(limit, async {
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
        self.lock = None;
    }

    fn start_link(&mut self) -> Result<MainDevice<'static>, BridgeError> {
        // One PDU storage per bridge, for the process' lifetime (a bridge is
        // made once per run).
        let storage: &'static PduStorage<FRAMES, PDU> = Box::leak(Box::new(PduStorage::new()));
        let (tx, rx, pdu_loop) = storage
            .try_split()
            .map_err(|()| self.error("PDU storage already in use".into()))?;
        if matches!(self.link, Some(Link::Interface { .. })) {
            let lock = slosh_packet::InterfaceLock::take(&self.cfg.interface);
            self.lock = Some(lock.map_err(|e| self.error(e))?);
            wait_for_link(&self.cfg.interface, self.start_limit()).map_err(|e| self.error(e))?;
        }
        match self.link.take() {
            Some(Link::InProcess(start)) => self.guard = Some(start(tx, rx)),
            Some(Link::Interface { on_thread }) if self.cfg.transport == Transport::Raw => {
                let raw = link::RawLink::start(&self.cfg.interface, tx, rx, on_thread)
                    .map_err(|e| self.error(e))?;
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
                    .map_err(|e| self.error(format!("exchange thread: {e}")))?;
                match ok_rx.recv() {
                    Ok(Ok(())) => {}
                    Ok(Err(e)) => return Err(BridgeError::Config(e)),
                    Err(_) => return Err(self.error("exchange thread ended at start".into())),
                }
                self.exchange = Some(handle);
            }
            None => return Err(self.error("prepared twice".into())),
        }
        let step = Duration::from_millis(self.cfg.step_timeout_ms);
        // Start-up is off the chain: each step within `start_limit`. The
        // cycle's exchange has its own, short deadline (`exchange_on`).
        Ok(MainDevice::new(
            pdu_loop,
            Timeouts {
                // With retries: a frame lost at start-up (the first ones on a
                // link that has just come up) is sent again.
                pdu: Duration::from_millis(20),
                state_transition: step,
                wait_loop_delay: Duration::from_millis(1),
                mailbox_echo: step,
                mailbox_response: step,
                // The default 10 ms is missed now and then when the exchange
                // threads are not real-time.
                eeprom: step,
            },
            MainDeviceConfig {
                retry_behaviour: ethercrab::RetryBehaviour::Count(3),
                ..MainDeviceConfig::default()
            },
        ))
    }

    fn configure(&mut self, md: &MainDevice<'static>) -> Result<Group<SafeOp>, BridgeError> {
        let iface = self.cfg.interface.clone();
        let limit = self.start_limit();
        let group: Group<PreOp> = within(
            limit,
            md.init_single_group::<SUBDEVICES, PDI>(ethercrab::std::ethercat_now),
        )
        .map_err(|e| self.error(format!("no EtherCAT device answered ({e})")))?;
        if group.len() != 1 {
            return Err(self.error(format!(
                "found {} devices; the bridge drives exactly one drive",
                group.len()
            )));
        }
        let sd = group
            .subdevice(md, 0)
            .map_err(|e| self.error(format!("device 0: {e}")))?;
        let id = sd.identity();
        self.identity = Some(Identity {
            name: sd.name().to_string(),
            vendor: id.vendor_id,
            product: id.product_id,
            revision: id.revision,
            serial: id.serial,
        });
        let want = self.cfg.expect;
        if (id.vendor_id, id.product_id) != (want.vendor, want.product) {
            return Err(self.error(format!(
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
        let modes: u32 = within(limit, sd.sdo_read(pdo::object::SUPPORTED_MODES, 0))
            .map_err(|e| sdo_err("SDO read 0x6502:00 (supported drive modes)".into(), e))?;
        if modes & (1 << 8) == 0 {
            return Err(self.error(format!(
                "the drive does not support cyclic synchronous velocity (0x6502 = {modes:#010x}, bit 8 clear)"
            )));
        }
        let plan = Assignment::for_revision(id.revision);
        let write_array = |index: u16, values: &[u32]| -> Result<(), BridgeError> {
            within(limit, sd.sdo_write(index, 0, 0u8))
                .map_err(|e| sdo_err(format!("SDO write {index:#06x}:00 = 0"), e))?;
            for (i, v) in values.iter().enumerate() {
                let sub = i as u8 + 1;
                let r = if matches!(index, 0x1C12 | 0x1C13) {
                    within(limit, sd.sdo_write(index, sub, *v as u16))
                } else {
                    within(limit, sd.sdo_write(index, sub, *v))
                };
                r.map_err(|e| sdo_err(format!("SDO write {index:#06x}:{sub:02x} = {v:#x}"), e))?;
            }
            let n = values.len() as u8;
            within(limit, sd.sdo_write(index, 0, n))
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
        within(limit, sd.sdo_write(pdo::object::MODE, 0, pdo::CSV)).map_err(|e| {
            sdo_err(
                "SDO write 0x6060:00 = 9 (cyclic synchronous velocity)".into(),
                e,
            )
        })?;
        // The offsets come from what the drive reports, not from our plan.
        let mut mapped = [Vec::new(), Vec::new()];
        for (m, assign) in mapped.iter_mut().zip([0x1C12u16, 0x1C13]) {
            let read_u8 = |i: u16, s: u8| {
                within(limit, sd.sdo_read::<u8>(i, s))
                    .map_err(|e| sdo_err(format!("SDO read {i:#06x}:{s:02x}"), e))
            };
            for a in 1..=read_u8(assign, 0)? {
                let pdo_index: u16 = within(limit, sd.sdo_read(assign, a))
                    .map_err(|e| sdo_err(format!("SDO read {assign:#06x}:{a:02x}"), e))?;
                for s in 1..=read_u8(pdo_index, 0)? {
                    let v: u32 = within(limit, sd.sdo_read(pdo_index, s))
                        .map_err(|e| sdo_err(format!("SDO read {pdo_index:#06x}:{s:02x}"), e))?;
                    m.push(pdo::decode(v));
                }
            }
        }
        let offsets = Offsets::from_mapping(&mapped[0], &mapped[1]).map_err(|e| self.error(e))?;
        let group = within(limit, group.into_safe_op(md))
            .map_err(|e| self.error(format!("PRE-OP -> SAFE-OP: {e}")))?;
        let sd = group
            .subdevice(md, 0)
            .map_err(|e| self.error(format!("device 0: {e}")))?;
        let io = sd.io_raw();
        if (io.outputs().len(), io.inputs().len()) != (offsets.out_len, offsets.in_len) {
            return Err(self.error(format!(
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

    /// The bound on one start-up or shut-down step (ethercrab call): ten
    /// power-step timeouts, 5 s by default.
    fn start_limit(&self) -> Duration {
        Duration::from_millis(10 * self.cfg.step_timeout_ms)
    }

    /// One exchange: write the outputs, read the inputs; `None` on a bad
    /// exchange (timeout, working counter, AL state).
    pub fn exchange(&mut self) -> Option<Inputs> {
        let (Some(md), Some(off)) = (self.md.as_ref(), self.offsets) else {
            return None;
        };
        let deadline = Duration::from_micros(self.cfg.exchange_timeout_us);
        let me = std::thread::current().id();
        if self.waker.as_ref().map(|w| w.0) != Some(me) {
            let w = Waker::from(Arc::new(Unpark(std::thread::current())));
            self.waker = Some((me, w));
        }
        let (_, waker) = self.waker.as_ref()?;
        let cmd = (self.control, self.v_counts);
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
        mut done: impl FnMut(&mut Self, Option<Inputs>) -> Result<bool, BridgeError>,
    ) -> Result<(), BridgeError> {
        let t0 = Instant::now();
        let limit = Duration::from_millis(self.cfg.step_timeout_ms);
        loop {
            let inputs = self.exchange();
            if done(self, inputs)? {
                return Ok(());
            }
            if t0.elapsed() > limit {
                return Err(self.error(format!(
                    "{what} not reached within {} ms (statusword {:#06x})",
                    self.cfg.step_timeout_ms, self.report.statusword
                )));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

impl Drop for Drive {
    fn drop(&mut self) {
        if self.md.is_some() || self.lock.is_some() {
            self.close();
        }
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
) -> (bool, Option<Inputs>)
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

/// Run an ethercrab call to its end within `limit` on this thread; a timeout
/// is ethercrab's PDU timeout error.
///
/// ethercrab's own PDU timeout (20 ms, three retries) stays on: with it off
/// (`Duration::MAX`, so that its async-io timer never registers with the
/// reactor, which allocates twice per exchange on async-io's thread) a
/// frame lost at start-up failed it, 2 of 7 times on a fresh veth pair.
fn within<T>(
    limit: Duration,
    fut: impl std::future::Future<Output = Result<T, EcError>>,
) -> Result<T, EcError> {
    let waker = Waker::from(Arc::new(Unpark(std::thread::current())));
    run_until(fut, Instant::now() + limit, &waker)
        .unwrap_or(Err(EcError::Timeout(TimeoutError::Pdu)))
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

/// Wait up to `limit` for the interface's link to be up. An interface just
/// brought up (a veth pair, a cable plugged in) drops every frame until the
/// kernel has seen its carrier, up to a second later (linkwatch): the
/// device's discovery then failed with "no EtherCAT device answered", 1 in
/// 5 runs of shared/bridge/tests/alloc.rs. An interface whose state the
/// kernel does not know ("unknown", or no such file) is tried as it is.
fn wait_for_link(interface: &str, limit: Duration) -> Result<(), String> {
    let path = format!("/sys/class/net/{interface}/operstate");
    let t0 = Instant::now();
    loop {
        let state = std::fs::read_to_string(&path).unwrap_or_default();
        let state = state.trim();
        if !matches!(state, "down" | "lowerlayerdown" | "dormant" | "notpresent") {
            return Ok(());
        }
        if t0.elapsed() >= limit {
            return Err(format!(
                "link is {state} after {limit:?} (no carrier: check the cable; `ip link set {interface} up`)"
            ));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}
