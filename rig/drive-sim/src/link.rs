//! The two ways frames reach the simulated drive: in-process, on
//! ethercrab's PDU loop (tests without privileges), and a raw Ethernet
//! socket on an interface (the virtual rig: one end of a veth pair).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Wake, Waker};
use std::thread::{self, JoinHandle, Thread};
use std::time::{Duration, Instant};

use ethercrab::{PduRx, PduTx};

use crate::DriveSim;

/// The drive's own clock: seconds since it was powered.
#[derive(Debug, Clone, Copy)]
pub struct Clock(Instant);

impl Clock {
    /// Starting now.
    pub fn start() -> Self {
        Self(Instant::now())
    }

    /// Seconds since the start.
    pub fn now(&self) -> f64 {
        self.0.elapsed().as_secs_f64()
    }
}

/// The largest Ethernet frame.
const FRAME_MAX: usize = 1518;

struct Unpark(Thread);

impl Wake for Unpark {
    fn wake(self: Arc<Self>) {
        self.0.unpark();
    }
}

/// A drive answering a main device's PDU loop in this process.
pub struct InProcess {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl InProcess {
    /// Serve `tx`/`rx` with `sim` on a thread until dropped.
    pub fn start(
        mut tx: PduTx<'static>,
        mut rx: PduRx<'static>,
        sim: Arc<Mutex<DriveSim>>,
        clock: Clock,
    ) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = thread::spawn(move || {
            let waker = Waker::from(Arc::new(Unpark(thread::current())));
            let mut buf = [0u8; FRAME_MAX];
            while !flag.load(Ordering::Relaxed) && !tx.should_exit() {
                tx.replace_waker(&waker);
                while let Some(frame) = tx.next_sendable_frame() {
                    let mut n = 0;
                    let sent = frame.send_blocking(|b| {
                        n = b.len().min(FRAME_MAX);
                        buf[..n].copy_from_slice(&b[..n]);
                        Ok(b.len())
                    });
                    if sent.is_err() {
                        continue;
                    }
                    let (answered, delay) = match sim.lock() {
                        Ok(mut s) => {
                            let now = clock.now();
                            (s.process(&mut buf[..n], now), s.answer_delay(now))
                        }
                        Err(_) => return,
                    };
                    if answered {
                        if let Some(d) = delay {
                            thread::sleep(d);
                        }
                        let _ = rx.receive_frame(&buf[..n]);
                    }
                }
                thread::park_timeout(Duration::from_micros(250));
                if let Ok(mut s) = sim.lock() {
                    s.tick(clock.now());
                }
            }
        });
        Self {
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for InProcess {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

/// Serve frames arriving on `interface` until `stop` is set; the drive is
/// locked only while a frame is processed, so another thread can inject
/// faults and read its state.
pub fn serve_interface(
    interface: &str,
    sim: Arc<Mutex<DriveSim>>,
    clock: Clock,
    stop: &AtomicBool,
) -> Result<(), String> {
    let sock = slosh_packet::PacketSocket::open(
        interface,
        slosh_packet::ETHERTYPE_ETHERCAT,
        Duration::from_millis(1),
    )?;
    let mut buf = [0u8; FRAME_MAX];
    while !stop.load(Ordering::Relaxed) {
        match sock.recv(&mut buf) {
            Ok(Some(n)) => {
                // Our own answers come back on a raw socket: skip them.
                if n < 14 || buf[6] & 0x02 != 0 {
                    continue;
                }
                let (answered, delay) = match sim.lock() {
                    Ok(mut s) => {
                        let now = clock.now();
                        (s.process(&mut buf[..n], now), s.answer_delay(now))
                    }
                    Err(_) => return Err("drive state poisoned".into()),
                };
                if answered {
                    if let Some(d) = delay {
                        std::thread::sleep(d);
                    }
                    if let Err(e) = sock.send(&buf[..n]) {
                        return Err(format!("interface {interface}: send: {e}"));
                    }
                }
            }
            Ok(None) => {}
            Err(e) => return Err(format!("interface {interface}: receive: {e}")),
        }
        if let Ok(mut s) = sim.lock() {
            s.tick(clock.now());
        }
    }
    Ok(())
}
