//! How much every process says: `slosh -q` (errors only), the default
//! (warnings and notes), `-v` (debug), `-vv` (trace). The launcher passes
//! its level to the processes it starts in [`LOG_ENV`]; events go to stderr
//! through `tracing`. iceoryx2's own log stays off unless `-v` (its
//! failures are ours to report, one line each); `IOX2_LOG_LEVEL` still
//! overrides it.

use iceoryx2::prelude::{set_log_level_from_env_or, LogLevel};
use tracing::Level;

/// Environment variable carrying the level to the processes.
pub const LOG_ENV: &str = "SLOSH_LOG";

/// The level of `-v` given `verbose` times, or of `-q`.
pub fn level_of(verbose: u8, quiet: bool) -> Level {
    match (quiet, verbose) {
        (true, _) => Level::ERROR,
        (false, 0) => Level::INFO,
        (false, 1) => Level::DEBUG,
        _ => Level::TRACE,
    }
}

/// Where the live view's WebSocket server logs what a client did wrong, at
/// ERROR, one line per bad channel id (one subscribe naming 200 000 unknown
/// channels wrote 200 000 lines). The client is told each in a status
/// message; the log shows them only from `-v` on.
const CLIENT_FAULTS: &str = "foxglove::websocket::connected_client";

/// Start logging at `level` (and tell the processes started from here).
pub fn init(level: Level) {
    use tracing_subscriber::filter::{LevelFilter, Targets};
    use tracing_subscriber::prelude::*;
    std::env::set_var(LOG_ENV, level.as_str());
    let clients = if level >= Level::DEBUG {
        LevelFilter::from_level(level)
    } else {
        LevelFilter::OFF
    };
    let filter = Targets::new()
        .with_default(level)
        .with_target(CLIENT_FAULTS, clients);
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_max_level(level)
        .without_time()
        .with_target(false)
        .finish()
        .with(filter)
        .try_init();
    set_log_level_from_env_or(match level {
        Level::TRACE => LogLevel::Info,
        Level::DEBUG => LogLevel::Warn,
        _ => LogLevel::Fatal,
    });
}

/// Start logging at the launcher's level ([`LOG_ENV`]; default info).
pub fn init_from_env() {
    let level = std::env::var(LOG_ENV)
        .ok()
        .and_then(|v| v.parse::<Level>().ok())
        .unwrap_or(Level::INFO);
    init(level);
}
