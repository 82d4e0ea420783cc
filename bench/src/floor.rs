//! `slosh-bench floor`: this machine's floor for the loop's four hops. A
//! ring of four processes (this one and three children) on one core at
//! SCHED_FIFO passes a token round once per millisecond, with nothing but
//! the wake-up mechanism: a shared-memory futex word per process (what the
//! doorbell does without iceoryx2), or a FIFO per process (a pipe
//! ping-pong). The round trip is four hops' worth of kernel and scheduler;
//! the loop can be no faster than the in-process chain plus it.

use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use rustix::thread::futex;
use serde_json::{json, Value};
use slosh_node::clock::{now_ns, sleep_until, SleepMode};
use slosh_node::stats::Latency;

use crate::place::Pinning;

/// Processes in the ring (the loop's four stages).
const RING: usize = 4;
/// The token that stops a member.
const STOP: u32 = u32::MAX;

/// The wake-up mechanism of the ring.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mechanism {
    /// A futex word per process in a shared mapping.
    Futex,
    /// A named pipe per process.
    Pipe,
}

/// Arguments of `slosh-bench floor`.
#[derive(Debug, clap::Args)]
pub struct FloorArgs {
    /// Round trips per mechanism (one per ms).
    #[arg(long, default_value_t = 5000)]
    pub count: usize,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Where every member runs.
    #[command(flatten)]
    pub place: Pinning,
}

/// Arguments of one member (`slosh-bench floor-member`).
#[derive(Debug, clap::Args)]
pub struct MemberArgs {
    /// The mechanism.
    #[arg(long, value_enum)]
    pub mechanism: Mechanism,
    /// Position in the ring (1..=3; 0 is the parent).
    #[arg(long)]
    pub index: usize,
    /// The ring's directory.
    #[arg(long)]
    pub dir: PathBuf,
    /// Where this member runs.
    #[command(flatten)]
    pub place: Pinning,
}

/// One cache line per word, so members do not share lines.
const STRIDE: usize = 16;

/// The futex words, mapped from `dir/words`.
struct Words {
    base: *mut AtomicU32,
}

impl Words {
    fn map(dir: &Path, create: bool) -> Result<Self, String> {
        let path = dir.join("words");
        let f = OpenOptions::new()
            .read(true)
            .write(true)
            .create(create)
            .truncate(false)
            .open(&path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        let len = RING * STRIDE * 4;
        f.set_len(len as u64).map_err(|e| e.to_string())?;
        // SAFETY: a shared mapping of a file we hold open, len bytes.
        let p = unsafe {
            libc::mmap(
                core::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                std::os::fd::AsRawFd::as_raw_fd(&f),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err("mmap of the ring's words failed".into());
        }
        Ok(Self { base: p.cast() })
    }

    fn word(&self, i: usize) -> &AtomicU32 {
        // SAFETY: i < RING, inside the mapping, which is never unmapped.
        unsafe { &*self.base.add(i * STRIDE) }
    }

    /// Wait until word `i` differs from `seen`; its new value.
    fn wait(&self, i: usize, seen: u32) -> u32 {
        let w = self.word(i);
        loop {
            let v = w.load(Ordering::Acquire);
            if v != seen {
                return v;
            }
            let _ = futex::wait(w, futex::Flags::empty(), seen, None);
        }
    }

    fn ring(&self, i: usize, v: u32) {
        let w = self.word(i);
        w.store(v, Ordering::Release);
        let _ = futex::wake(w, futex::Flags::empty(), 1);
    }
}

/// The pipes: member i reads `dir/pipe<i>` and writes the next one's.
struct Pipes {
    rx: File,
    tx: File,
}

impl Pipes {
    fn open(dir: &Path, i: usize) -> Result<Self, String> {
        // Read-write opens of a FIFO do not wait for the other end.
        let open = |k: usize| {
            let p = dir.join(format!("pipe{k}"));
            OpenOptions::new()
                .read(true)
                .write(true)
                .open(&p)
                .map_err(|e| format!("{}: {e}", p.display()))
        };
        Ok(Self {
            rx: open(i)?,
            tx: open((i + 1) % RING)?,
        })
    }

    fn wait(&mut self) -> Result<u32, String> {
        let mut b = [0u8; 4];
        self.rx.read_exact(&mut b).map_err(|e| e.to_string())?;
        Ok(u32::from_le_bytes(b))
    }

    fn ring(&mut self, v: u32) -> Result<(), String> {
        self.tx
            .write_all(&v.to_le_bytes())
            .map_err(|e| e.to_string())
    }
}

/// A member: pass every token on until STOP (which it passes on too).
pub fn run_member(a: MemberArgs) -> Result<(), String> {
    let next = (a.index + 1) % RING;
    match a.mechanism {
        Mechanism::Futex => {
            let words = Words::map(&a.dir, false)?;
            a.place.apply();
            println!("ready");
            let _ = std::io::stdout().flush();
            let mut seen = 0;
            loop {
                seen = words.wait(a.index, seen);
                words.ring(next, seen);
                if seen == STOP {
                    return Ok(());
                }
            }
        }
        Mechanism::Pipe => {
            let mut pipes = Pipes::open(&a.dir, a.index)?;
            a.place.apply();
            println!("ready");
            let _ = std::io::stdout().flush();
            loop {
                let v = pipes.wait()?;
                pipes.ring(v)?;
                if v == STOP {
                    return Ok(());
                }
            }
        }
    }
}

fn spawn_members(a: &FloorArgs, m: Mechanism, dir: &Path) -> Result<Vec<Child>, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let mut kids = Vec::new();
    for i in 1..RING {
        let mut c = Command::new(&exe)
            .arg("floor-member")
            .args([
                "--mechanism",
                if m == Mechanism::Futex {
                    "futex"
                } else {
                    "pipe"
                },
            ])
            .args(["--index", &i.to_string()])
            .arg("--dir")
            .arg(dir)
            .args(a.place.args())
            .stdout(Stdio::piped())
            .spawn()
            .map_err(|e| format!("spawn: {e}"))?;
        let mut line = [0u8; 6];
        c.stdout
            .take()
            .ok_or("member stdout")?
            .read_exact(&mut line)
            .map_err(|_| "a ring member failed to start".to_string())?;
        kids.push(c);
    }
    Ok(kids)
}

/// The round trips of one mechanism, paced at 1 ms.
fn ring_trips(a: &FloorArgs, m: Mechanism) -> Result<Latency, String> {
    let dir = tempfile::Builder::new()
        .prefix("slosh-floor-")
        .tempdir_in("/dev/shm")
        .map_err(|e| e.to_string())?;
    let mut lat = Latency::new();
    let mut at = now_ns() + 1_000_000;
    match m {
        Mechanism::Futex => {
            let words = Words::map(dir.path(), true)?;
            let mut kids = spawn_members(a, m, dir.path())?;
            let mut seen = 0;
            for k in 1..=a.count as u32 {
                sleep_until(at, SleepMode::Sleep);
                let t0 = now_ns();
                words.ring(1, k);
                seen = words.wait(0, seen);
                lat.record(now_ns() - t0);
                at += 1_000_000;
            }
            words.ring(1, STOP);
            kids.iter_mut().for_each(crate::place::reap);
        }
        Mechanism::Pipe => {
            for i in 0..RING {
                let p = dir.path().join(format!("pipe{i}"));
                rustix::fs::mkfifoat(
                    rustix::fs::CWD,
                    &p,
                    rustix::fs::Mode::RUSR | rustix::fs::Mode::WUSR,
                )
                .map_err(|e| format!("mkfifo: {e}"))?;
            }
            let mut pipes = Pipes::open(dir.path(), 0)?;
            let mut kids = spawn_members(a, m, dir.path())?;
            for k in 1..=a.count as u32 {
                sleep_until(at, SleepMode::Sleep);
                let t0 = now_ns();
                pipes.ring(k)?;
                pipes.wait()?;
                lat.record(now_ns() - t0);
                at += 1_000_000;
            }
            pipes.ring(STOP)?;
            std::thread::sleep(Duration::from_millis(20));
            kids.iter_mut().for_each(crate::place::reap);
        }
    }
    Ok(lat)
}

/// `slosh-bench floor`: round trips of the four-process ring, per mechanism.
pub fn floor(a: &FloorArgs) -> Result<Value, String> {
    a.place.apply();
    let mut rows = Vec::new();
    for m in [Mechanism::Futex, Mechanism::Pipe] {
        let s = ring_trips(a, m)?.summary();
        rows.push(json!({
            "mechanism": if m == Mechanism::Futex { "futex" } else { "pipe" },
            "round_trip_us": {"p50": s.p50, "p90": s.p90, "p99": s.p99, "p999": s.p999, "max": s.max},
            "per_hop_p50_us": s.p50 / RING as f64,
            "count": s.count,
        }));
    }
    Ok(json!({"processes": RING, "cpu": a.place.cpu, "fifo": a.place.fifo, "rows": rows}))
}
