//! The bridge's own transport for ethercrab's PDU loop on a raw Ethernet
//! socket: a sending thread woken by the PDU loop and a receiving thread,
//! sharing one AF_PACKET socket ([`PacketSocket`]: no allocation per frame).
//!
//! ethercrab's own loops (io_uring and async-io, 0.7.1) end with an error
//! when an answer arrives for a frame that already timed out ("invalid PDU
//! index"), and the bridge then loses the drive for the rest of the run. A
//! cycle's exchange has a deadline shorter than the worst round trip, so
//! late answers happen; here they are dropped and counted.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::task::{Wake, Waker};
use std::thread::{self, JoinHandle, Thread};
use std::time::Duration;

use ethercrab::{PduRx, PduTx};
use slosh_packet::PacketSocket;

/// Largest Ethernet frame with a VLAN tag (EtherCAT frames are at most 1514).
const FRAME_MAX: usize = 1518;

/// Counters shared with the bridge.
#[derive(Debug, Default)]
pub struct LinkStats {
    /// Answers that came after their exchange gave up.
    pub late: AtomicU64,
    /// Frames the socket refused to send.
    pub send_errors: AtomicU64,
}

/// The two threads; stopped when dropped.
pub struct RawLink {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    /// What the threads counted.
    pub stats: Arc<LinkStats>,
}

struct Unpark(Thread);

impl Wake for Unpark {
    fn wake(self: Arc<Self>) {
        self.0.unpark();
    }
}

impl RawLink {
    /// Open `interface` and serve the PDU loop; `place` runs first on each
    /// thread (CPU, SCHED_FIFO).
    pub fn start(
        interface: &str,
        mut pdu_tx: PduTx<'static>,
        mut pdu_rx: PduRx<'static>,
        place: Arc<dyn Fn() -> Result<(), String> + Send + Sync>,
    ) -> Result<Self, String> {
        let sock = Arc::new(PacketSocket::open(
            interface,
            slosh_packet::ETHERTYPE_ETHERCAT,
            Duration::from_millis(5),
        )?);
        let tx = sock.clone();
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(LinkStats::default());
        let (ok_tx, ok_rx) = std::sync::mpsc::channel::<Result<(), String>>();

        let (s, st, p, ok) = (stop.clone(), stats.clone(), place.clone(), ok_tx.clone());
        let sender = thread::Builder::new()
            .name("ethercat-tx".into())
            .spawn(move || {
                if ok.send(p()).is_err() {
                    return;
                }
                let waker = Waker::from(Arc::new(Unpark(thread::current())));
                while !s.load(Ordering::Relaxed) && !pdu_tx.should_exit() {
                    pdu_tx.replace_waker(&waker);
                    while let Some(frame) = pdu_tx.next_sendable_frame() {
                        let sent = frame.send_blocking(|b| {
                            tx.send(b).map_err(|_| ethercrab::error::Error::SendFrame)
                        });
                        if sent.is_err() {
                            st.send_errors.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    thread::park_timeout(Duration::from_millis(5));
                }
            })
            .map_err(|e| e.to_string())?;

        let (s, st, p, ok) = (stop.clone(), stats.clone(), place, ok_tx);
        let receiver = thread::Builder::new()
            .name("ethercat-rx".into())
            .spawn(move || {
                if ok.send(p()).is_err() {
                    return;
                }
                let mut buf = [0u8; FRAME_MAX];
                while !s.load(Ordering::Relaxed) && !pdu_rx.should_exit() {
                    match sock.recv(&mut buf) {
                        Ok(Some(n)) => {
                            // Foreign traffic is ignored by ethercrab; an error
                            // is an answer it no longer waits for.
                            if pdu_rx.receive_frame(&buf[..n]).is_err() {
                                st.late.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                        Ok(None) => {}
                        Err(_) => thread::sleep(Duration::from_millis(1)),
                    }
                }
            })
            .map_err(|e| e.to_string())?;
        let link = Self {
            stop,
            threads: vec![sender, receiver],
            stats,
        };
        for _ in 0..2 {
            match ok_rx.recv() {
                Ok(Ok(())) => {}
                Ok(Err(e)) => return Err(format!("exchange thread placement: {e}")),
                Err(_) => return Err("exchange thread ended at start".into()),
            }
        }
        Ok(link)
    }
}

impl Drop for RawLink {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}
