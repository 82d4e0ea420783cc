//! What a running launcher says about its run, for `slosh ps` and
//! `slosh status`: a small JSON file in the runtime directory, rewritten
//! a few times a second (write, then rename: a reader never sees half of
//! it) and removed with the run's lock.

use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
pub use slosh_node::clock::unix_ms;
use slosh_wire::RunName;

use crate::rundir::{open_private, read_private, runtime_dir};
use crate::LaunchError;
use crate::RunLock;

/// How often the launcher rewrites the file (ms).
pub const EVERY_MS: u64 = 250;

/// One process of the run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ProcessState {
    /// plant, eso, controller, safety, planner.
    pub name: String,
    /// Controller id (controllers), else 0.
    pub id: u32,
    pub pid: u32,
    /// Still running (a lost controller or observer is `false` until reaped
    /// and replaced).
    pub running: bool,
    /// A controller stopped after a swap away from it (its exit is no fault).
    pub retired: bool,
}

/// The run as its launcher sees it now.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunStatus {
    pub schema: u32,
    pub run: String,
    pub launcher_pid: u32,
    /// realtime or lockstep.
    pub mode: String,
    /// The scenario file, and the `--set` overrides applied to it.
    pub scenario: String,
    pub set: Vec<String>,
    /// Controller id and law whose commands the safety filter applies.
    pub active_id: u32,
    pub active_law: String,
    /// A swap in progress: the id warming up in shadow.
    pub swapping_to: Option<u32>,
    /// Newest cycle a process reported, and the cycles the move plus
    /// settle take (`--hold`: runs until stopped).
    pub cycle: u64,
    pub cycles: u64,
    pub hold: bool,
    /// The loop rate (Hz): cycles to plan time.
    pub rate_hz: f64,
    /// The chain's CPU and SCHED_FIFO priority (another run's launcher
    /// reads them to keep off this run's core).
    #[serde(default)]
    pub chain_cpu: Option<usize>,
    #[serde(default)]
    pub fifo: Option<i32>,
    pub processes: Vec<ProcessState>,
    /// Alarms raised so far (the safety filter's and the launcher's), the
    /// newest one's text. Peak sloshing and final error are judged when
    /// the run ends.
    pub alarms: usize,
    pub last_alarm: Option<String>,
    pub started_unix_ms: u64,
    pub updated_unix_ms: u64,
}

/// `<runtime dir>/<run>.status.json`.
pub fn path(run: &RunName) -> Result<PathBuf, LaunchError> {
    Ok(runtime_dir()?.join(format!("{}.status.json", run.as_str())))
}

/// Replace the file with `s` (the launcher; a failure is not the run's).
pub fn write(run: &RunName, s: &RunStatus) -> Result<(), LaunchError> {
    let dst = path(run)?;
    let tmp = dst.with_extension("json.tmp");
    let _ = std::fs::remove_file(&tmp);
    let mut f = open_private(&tmp, true)?;
    let text = serde_json::to_vec(s).map_err(|e| LaunchError::Failed(e.to_string()))?;
    f.write_all(&text)
        .map_err(|e| LaunchError::Failed(format!("{}: {e}", tmp.display())))?;
    std::fs::rename(&tmp, &dst).map_err(|e| LaunchError::Failed(format!("{}: {e}", dst.display())))
}

/// Every run whose launcher holds its lock, by name, with what its
/// launcher last wrote (None while it is still starting).
pub fn running() -> Result<Vec<(RunName, Option<RunStatus>)>, LaunchError> {
    let dir = runtime_dir()?;
    let mut runs: Vec<(RunName, Option<RunStatus>)> = std::fs::read_dir(&dir)
        .map_err(|e| LaunchError::Failed(format!("{}: {e}", dir.display())))?
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let stem = name.strip_suffix(".lock")?;
            // `<run>.requests.lock` is the tools' turn, not a run.
            let run = RunName::new(stem).ok()?;
            RunLock::is_held(&run).then(|| (run.clone(), read(&run)))
        })
        .collect();
    runs.sort_by(|a, b| a.0.as_str().cmp(b.0.as_str()));
    Ok(runs)
}

/// The run's status, if its launcher wrote one.
pub fn read(run: &RunName) -> Option<RunStatus> {
    serde_json::from_str(&read_private(&path(run).ok()?)?).ok()
}

/// Wait until run `run` takes requests (its launcher holds the lock and
/// supervises: it has written its status), at most `timeout`. A tool
/// started together with its run (`slosh run ... & slosh swap ...`) thus
/// waits for it instead of being told it is not running.
pub fn wait_running(run: &RunName, timeout: Duration) -> Result<(), LaunchError> {
    let t0 = Instant::now();
    loop {
        let held = RunLock::is_held(run);
        if held && read(run).is_some() {
            return Ok(());
        }
        if t0.elapsed() >= timeout {
            return Err(if held {
                LaunchError::Failed(format!(
                    "run '{}' is still starting after {:.1} s (--timeout)",
                    run.as_str(),
                    timeout.as_secs_f64()
                ))
            } else {
                LaunchError::Input(format!(
                    "run '{}' is not running (waited {:.1} s; start it with slosh run --run {})",
                    run.as_str(),
                    timeout.as_secs_f64(),
                    run.as_str()
                ))
            });
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}
