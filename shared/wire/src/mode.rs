//! The loop mode every process of a run is started in (one definition for
//! the launcher, the plant and the safety filter).

use core::fmt;
use core::str::FromStr;

/// How the loop is paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    /// The plant paces the loop with absolute-deadline sleeps at
    /// `loop.rate_hz`; the safety filter gives up on a command at 70 % of
    /// the period (the rig mode).
    Realtime,
    /// The plant advances when Actuation{k} arrived; the safety filter
    /// waits for commands (deterministic: equals the in-process loop).
    Lockstep,
}

impl Mode {
    /// Both modes.
    pub const ALL: [Mode; 2] = [Mode::Realtime, Mode::Lockstep];

    /// Name on the command line and in the JSON.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        }
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Mode::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown mode '{s}', expected realtime or lockstep"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_bad_ones_say_what_is_expected() {
        for m in Mode::ALL {
            assert_eq!(m.name().parse::<Mode>(), Ok(m));
        }
        assert!("fast"
            .parse::<Mode>()
            .unwrap_err()
            .contains("realtime or lockstep"));
    }
}
