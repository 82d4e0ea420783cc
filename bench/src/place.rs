//! Where a benchmark process runs: its CPU, its scheduling, its memory lock.

/// The CPU and priority of a benchmark process (the launcher's `Placement`
/// is the stack's per-process map).
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct Pinning {
    /// CPU to pin to.
    #[arg(long, default_value_t = 1)]
    pub cpu: usize,
    /// SCHED_FIFO priority (0 = normal scheduling).
    #[arg(long, default_value_t = 50)]
    pub fifo: i32,
}

impl Pinning {
    /// The arguments that give a child the same placement.
    pub fn args(&self) -> Vec<String> {
        vec![
            "--cpu".into(),
            self.cpu.to_string(),
            "--fifo".into(),
            self.fifo.to_string(),
        ]
    }

    /// Pin the calling thread, set its priority, lock memory (best effort:
    /// what was refused is returned, one line each).
    pub fn apply(&self) -> Vec<String> {
        let mut refused = Vec::new();
        if let Err(e) = slosh_node::clock::set_affinity(0, self.cpu) {
            refused.push(format!("cpu {}: {e}", self.cpu));
        }
        if self.fifo > 0 {
            if let Err(e) = slosh_node::clock::set_fifo(0, self.fifo) {
                refused.push(format!("SCHED_FIFO {}: {e}", self.fifo));
            }
        }
        if let Err(e) = slosh_node::clock::prepare_realtime() {
            refused.push(e);
        }
        refused
    }
}

/// A thread spinning on `cpu` until `stop` is set: the CPU hog.
pub fn hog(
    cpu: usize,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let _ = slosh_node::clock::set_affinity(0, cpu);
        let mut x = 0u64;
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            x = core::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
    })
}

/// End a child process: kill it if it still runs, then reap it.
pub fn reap(child: &mut std::process::Child) {
    reap_by(child, std::time::Instant::now());
}

/// End a child process that was told to stop: let it exit by `deadline`,
/// then kill it. A stage killed while it releases its iceoryx2 ports leaves
/// their service files in /tmp/iceoryx2/services.
pub fn reap_by(child: &mut std::process::Child, deadline: std::time::Instant) {
    while matches!(child.try_wait(), Ok(None)) && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    if matches!(child.try_wait(), Ok(None)) {
        let _ = child.kill();
    }
    let _ = child.wait();
}
