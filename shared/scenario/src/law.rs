//! The tracking laws: one vocabulary for the scenario, the core, the wire
//! and the command line (name, wire code, parse).

use std::fmt;
use std::str::FromStr;

/// The four tracking laws; the discriminant is the code carried on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
#[repr(u32)]
pub enum Law {
    /// Terminal sliding mode control (3.32)-(3.36): the thesis' law of
    /// choice, the default when neither the scenario (`controller.law`)
    /// nor `--controller` names one.
    #[default]
    Tsmc = 1,
    /// Sliding mode control (3.20)-(3.23).
    Smc = 2,
    /// LQR on the linearised model (4.1)-(4.3) with disturbance compensation.
    Lqr = 3,
    /// Lyapunov MPC (3.29).
    Lmpc = 4,
}

impl Law {
    /// All laws, in the thesis' table order.
    pub const ALL: [Law; 4] = [Law::Tsmc, Law::Lmpc, Law::Smc, Law::Lqr];

    /// The name used on the command line, in scenarios and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Law::Tsmc => "tsmc",
            Law::Smc => "smc",
            Law::Lqr => "lqr",
            Law::Lmpc => "lmpc",
        }
    }

    /// The wire code.
    pub fn code(self) -> u32 {
        self as u32
    }

    /// From the wire code.
    pub fn from_code(v: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|l| l.code() == v)
    }
}

impl fmt::Display for Law {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Law {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|l| l.name() == s.to_ascii_lowercase())
            .ok_or_else(|| format!("unknown controller '{s}', expected tsmc, smc, lqr or lmpc"))
    }
}

impl serde::Serialize for Law {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> serde::Deserialize<'de> for Law {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_codes_round_trip() {
        for l in Law::ALL {
            assert_eq!(l.name().parse::<Law>(), Ok(l));
            assert_eq!(Law::from_code(l.code()), Some(l));
        }
        assert_eq!(Law::from_code(0), None);
        assert!("pid".parse::<Law>().unwrap_err().contains("pid"));
    }
}
