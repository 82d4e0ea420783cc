//! CLOCK_MONOTONIC time, absolute-deadline sleeps and CPU placement (Linux).

/// CLOCK_MONOTONIC now, in ns (the clock of every sample's stamps).
pub use slosh_wire::stamp::now_ns;

/// Wall-clock now, in ms since the Unix epoch (for people and files, never
/// for the loop's timing).
pub fn unix_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// How the plant waits for its next period.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SleepMode {
    /// clock_nanosleep(TIMER_ABSTIME) to the deadline.
    Sleep,
    /// Sleep to `spin_ns` before the deadline, then spin on the clock.
    SleepSpin {
        /// Length of the final spin (ns).
        spin_ns: u64,
    },
}

/// Result of a sleep: woken normally or interrupted by a signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Woke {
    /// The deadline passed.
    OnTime,
    /// A signal interrupted the sleep (check for termination).
    Interrupted,
}

/// Sleep until the absolute CLOCK_MONOTONIC instant `deadline_ns`.
#[inline]
pub fn sleep_until(deadline_ns: u64, mode: SleepMode) -> Woke {
    let target = match mode {
        SleepMode::Sleep => deadline_ns,
        SleepMode::SleepSpin { spin_ns } => deadline_ns.saturating_sub(spin_ns),
    };
    let ts = libc::timespec {
        tv_sec: (target / 1_000_000_000) as libc::time_t,
        tv_nsec: (target % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: ts is valid; a null remain pointer is allowed with TIMER_ABSTIME.
    let rc = unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            core::ptr::null_mut(),
        )
    };
    if rc == libc::EINTR {
        return Woke::Interrupted;
    }
    if let SleepMode::SleepSpin { .. } = mode {
        while now_ns() < deadline_ns {
            core::hint::spin_loop();
        }
    }
    Woke::OnTime
}

/// Pin the thread or process `pid` (0 = calling thread) to one CPU.
pub fn set_affinity(pid: i32, cpu: usize) -> Result<(), String> {
    // SAFETY: cpu_set_t is plain data; CPU_SET writes inside it.
    unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(pid, core::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(format!(
                "affinity to CPU {cpu}: {}",
                std::io::Error::last_os_error()
            ));
        }
    }
    Ok(())
}

/// Give the thread or process `pid` (0 = calling thread) SCHED_FIFO at
/// `priority` (1..=99).
pub fn set_fifo(pid: i32, priority: i32) -> Result<(), String> {
    let p = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: p is a valid sched_param.
    if unsafe { libc::sched_setscheduler(pid, libc::SCHED_FIFO, &p) } != 0 {
        return Err(format!(
            "SCHED_FIFO {priority}: {}",
            std::io::Error::last_os_error()
        ));
    }
    Ok(())
}

/// Place the calling thread on `cpu` (None: leave it) at SCHED_FIFO
/// `fifo` (0: leave it): a thread's placement from a profile.
pub fn place_thread(cpu: Option<usize>, fifo: i32) -> Result<(), String> {
    if let Some(c) = cpu {
        set_affinity(0, c)?;
    }
    if fifo > 0 {
        set_fifo(0, fifo)?;
    }
    Ok(())
}

/// Give the thread or process `pid` (0 = calling thread) the normal
/// scheduling policy (SCHED_OTHER): below every real-time thread.
pub fn set_normal(pid: i32) -> Result<(), String> {
    let p = libc::sched_param { sched_priority: 0 };
    // SAFETY: p is a valid sched_param.
    if unsafe { libc::sched_setscheduler(pid, libc::SCHED_OTHER, &p) } != 0 {
        return Err(format!("SCHED_OTHER: {}", std::io::Error::last_os_error()));
    }
    Ok(())
}

/// Number of CPUs online.
pub fn cpus() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// Lock current and future pages in RAM (no page faults on the hot path).
/// Best effort: returns the error text if not permitted.
pub fn lock_memory() -> Result<(), String> {
    // SAFETY: plain syscall.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        return Err(format!("mlockall: {}", std::io::Error::last_os_error()));
    }
    Ok(())
}

/// Set (to anything) to skip the memory lock (to compare, or where
/// mlockall is not wanted); the processes report it as not locked.
pub const NO_LOCK_ENV: &str = "SLOSH_NO_MLOCK";

/// Bytes of stack a real-time process touches before its loop.
pub const PREFAULT_STACK: usize = 256 * 1024;

/// Touch `PREFAULT_STACK` bytes of the stack so its pages are mapped (and,
/// after [`lock_memory`], locked) before the first cycle.
#[inline(never)]
pub fn prefault_stack() {
    let mut buf = [0u8; PREFAULT_STACK];
    for i in (0..PREFAULT_STACK).step_by(4096) {
        // SAFETY: in bounds; volatile so the writes are not optimised away.
        unsafe { core::ptr::write_volatile(buf.as_mut_ptr().add(i), 1) };
    }
    core::hint::black_box(&buf);
}

/// What every real-time process does before it reports READY: lock its
/// pages (current and future) and pre-fault its stack. Ok, or why the lock
/// was not taken (the run goes on and reports it).
pub fn prepare_realtime() -> Result<(), String> {
    if std::env::var_os(NO_LOCK_ENV).is_some() {
        prefault_stack();
        return Err(format!("{NO_LOCK_ENV} is set"));
    }
    // With MCL_FUTURE every new mapping is faulted in and locked at once:
    // keep malloc on its heap (no mmap per large block, no trimming) so a
    // free/malloc pair in the loop reuses memory instead of mapping anew.
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes malloc's tuning parameters.
    unsafe {
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, -1);
    }
    let locked = lock_memory();
    prefault_stack();
    locked
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_and_sleep_reaches_deadline() {
        let a = now_ns();
        let d = a + 2_000_000;
        assert_eq!(sleep_until(d, SleepMode::Sleep), Woke::OnTime);
        assert!(now_ns() >= d);
        let d2 = now_ns() + 1_000_000;
        sleep_until(d2, SleepMode::SleepSpin { spin_ns: 200_000 });
        assert!(now_ns() >= d2);
    }
}
