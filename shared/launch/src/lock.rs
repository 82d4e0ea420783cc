//! The launcher's lock on a run name, and the control-plane tools' turn.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use slosh_wire::RunName;

use crate::rundir::{open_private, runtime_dir};
use crate::LaunchError;

/// refused. flock(2) is released by the kernel when the holder dies, even
/// by SIGKILL, so a crash never blocks the next run. The holder removes the
/// file when it is done; a taker checks that the file it locked is still the
/// one at the path (else a finishing holder unlinked it, and it retries).
pub struct RunLock {
    file: std::fs::File,
    path: PathBuf,
}

impl RunLock {
    /// Take the lock of `run` or fail with a one-line reason.
    pub fn take(run: &RunName) -> Result<Self, LaunchError> {
        use std::os::unix::fs::MetadataExt;
        use std::os::unix::io::AsRawFd;
        let path = runtime_dir()?.join(format!("{}.lock", run.as_str()));
        let mut busy = 0;
        loop {
            let file = open_private(&path, false)?;
            // SAFETY: plain syscall on an fd we own.
            if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
                // A tool's probe ([`RunLock::is_held`]) holds it for microseconds.
                busy += 1;
                if busy < 20 {
                    std::thread::sleep(std::time::Duration::from_millis(5));
                    continue;
                }
                return Err(LaunchError::Input(format!(
                    "run '{}' is already running (another launcher holds {}); pick another --run name",
                    run.as_str(),
                    path.display()
                )));
            }
            let same = match (file.metadata(), std::fs::metadata(&path)) {
                (Ok(a), Ok(b)) => a.ino() == b.ino() && a.dev() == b.dev(),
                _ => false,
            };
            if same {
                // A launcher killed outright leaves its status behind: the
                // tools must not take it for this run's.
                let _ = std::fs::remove_file(path.with_extension("status.json"));
                return Ok(Self { file, path });
            }
        }
    }
}

impl RunLock {
    /// Whether a launcher holds the lock of `run`, without taking it (a
    /// shared lock for an instant; the file is neither created nor removed).
    pub fn is_held(run: &RunName) -> bool {
        use std::os::unix::fs::OpenOptionsExt;
        use std::os::unix::io::AsRawFd;
        let Ok(dir) = runtime_dir() else {
            return false;
        };
        let Ok(file) = std::fs::OpenOptions::new()
            .read(true)
            .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
            .open(dir.join(format!("{}.lock", run.as_str())))
        else {
            return false;
        };
        // SAFETY: plain syscalls on an fd we own; closing it unlocks.
        unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_SH | libc::LOCK_NB) != 0 }
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // Unlink while still holding the lock, then the fd closes and unlocks.
        let _ = std::fs::remove_file(self.path.with_extension("requests.lock"));
        let _ = std::fs::remove_file(self.path.with_extension("status.json"));
        let _ = std::fs::remove_file(&self.path);
        let _ = &self.file;
    }
}

/// A control-plane tool's turn on a run: `slosh swap` and `slosh retarget`
/// talk to a run one at a time. Each of a run's services has room for a
/// few tools' ports; twenty requests at once failed with iceoryx2's
/// `ExceedsMaxSupportedSubscribers` (exit 1). Now they queue on an flock
/// of `<run>.requests.lock` (the launcher removes it at its end).
pub struct RequestTurn {
    _file: std::fs::File,
}

impl RequestTurn {
    /// Wait for the turn on `run` at most `within`; refused (exit 3) after.
    pub fn wait(run: &RunName, within: Duration) -> Result<Self, LaunchError> {
        use std::os::unix::io::AsRawFd;
        let path = runtime_dir()?.join(format!("{}.requests.lock", run.as_str()));
        let file = open_private(&path, false)?;
        let t0 = Instant::now();
        // SAFETY: plain syscall on an fd we own; closing it unlocks.
        while unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            if t0.elapsed() >= within {
                return Err(LaunchError::Busy(format!(
                    "run '{}': other requests kept it busy for {:.1} s (--timeout); nothing was sent",
                    run.as_str(),
                    within.as_secs_f64()
                )));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        Ok(Self { _file: file })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_take_turns_and_one_that_waits_too_long_is_refused() {
        let run = RunName::new(&format!("turns-{}", std::process::id())).unwrap();
        let first = RequestTurn::wait(&run, Duration::from_secs(1)).unwrap();
        let t0 = Instant::now();
        let e = RequestTurn::wait(&run, Duration::from_millis(100))
            .err()
            .unwrap();
        assert!(t0.elapsed() >= Duration::from_millis(100));
        assert!(matches!(e, LaunchError::Busy(_)), "{e}");
        drop(first);
        let _second = RequestTurn::wait(&run, Duration::from_millis(100)).unwrap();
        // The launcher's end removes the file.
        drop(RunLock::take(&run).unwrap());
        let dir = runtime_dir().unwrap();
        assert!(!dir.join(format!("{}.requests.lock", run.as_str())).exists());
    }

    #[test]
    fn a_probe_sees_the_lock_without_taking_it() {
        let run = RunName::new(&format!("lockprobe-{}", std::process::id())).unwrap();
        assert!(!RunLock::is_held(&run));
        let held = RunLock::take(&run).unwrap();
        assert!(RunLock::is_held(&run));
        // The probe left it alone: a second launcher is still refused.
        assert!(RunLock::take(&run).is_err());
        drop(held);
        assert!(!RunLock::is_held(&run));
        drop(RunLock::take(&run).unwrap());
    }
}
