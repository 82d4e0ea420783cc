//! One error type for every subcommand: a one-line message and an exit code.

use std::fmt;

/// A failed command: bad input (exit 2), a failure while running (exit 1),
/// done but a limit was broken (exit 3), or stopped by Ctrl-C or SIGTERM
/// before it was done (exit 130, the shell's 128 + SIGINT).
#[derive(Debug)]
pub enum CliError {
    /// The user's input is wrong: file, field and reason in one line.
    Input(String),
    /// The command ran and failed (I/O, infeasible problem, solver failure).
    Failed(String),
    /// The command finished and printed its result, but the result broke a
    /// limit: the reasons, one line.
    Violated(String),
    /// Stopped by a signal before it was done: where, and what that means
    /// for its result.
    Interrupted(String),
}

impl CliError {
    /// Process exit code for this error.
    pub fn exit_code(&self) -> i32 {
        match self {
            CliError::Input(_) => 2,
            CliError::Failed(_) => 1,
            CliError::Violated(_) => 3,
            CliError::Interrupted(_) => 130,
        }
    }
}

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CliError::Input(m) | CliError::Failed(m) => f.write_str(m),
            CliError::Violated(m) => write!(f, "limits broken: {m}"),
            CliError::Interrupted(m) => write!(f, "interrupted {m}"),
        }
    }
}

impl std::error::Error for CliError {}

/// A launch's failure as the command line reports it: a process that
/// refused its input at start-up (exit 2) is the caller's input, a planner
/// that refused an infeasible plan (exit 3) broke a limit.
impl From<slosh_launch::LaunchError> for CliError {
    fn from(e: slosh_launch::LaunchError) -> Self {
        use slosh_launch::{Failure, LaunchError as L};
        use slosh_wire::ProcessKind;
        match e {
            L::Input(m) => CliError::Input(m),
            L::Failed(m) => CliError::Failed(m),
            L::Busy(m) => CliError::Violated(m),
            L::Interrupted(m) => CliError::Interrupted(m),
            L::Ended(f @ Failure::StartupExit { code: Some(2), .. }) => {
                CliError::Input(f.to_string())
            }
            L::Ended(Failure::StartupExit {
                kind: ProcessKind::Planner,
                code: Some(3),
                ..
            }) => CliError::Violated(
                "the planner refused an infeasible plan (its reasons are above; --allow-infeasible runs it anyway)".into(),
            ),
            L::Ended(f) => CliError::Failed(f.to_string()),
        }
    }
}

impl From<slosh_replay::ReplayError> for CliError {
    fn from(e: slosh_replay::ReplayError) -> Self {
        match e {
            slosh_replay::ReplayError::Input(m) => CliError::Input(m),
            slosh_replay::ReplayError::Failed(m) => CliError::Failed(m),
        }
    }
}
