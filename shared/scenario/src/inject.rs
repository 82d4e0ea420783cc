//! Fault injection into a controller process (tests and drills):
//! `KIND@CYCLE[+N]`, from cycle CYCLE for N cycles (default: to the end).

/// What an injected fault does to the command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// u = NaN.
    Nan,
    /// u = ±1e6 m/s².
    Huge,
    /// The command carries the previous cycle's seq.
    Stale,
    /// No command at all.
    Silent,
    /// The controller computes forever from this cycle on (a runaway at
    /// SCHED_FIFO: see the runaway guard of slosh_node::process).
    Spin,
}

/// One injection: `fault` over cycles [from, from + len).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Inject {
    /// The fault.
    pub fault: Fault,
    /// First cycle.
    pub from: u64,
    /// Number of cycles (u64::MAX: to the end).
    pub len: u64,
}

impl Inject {
    /// Parse `KIND@CYCLE[+N]`.
    pub fn parse(s: &str) -> Result<Self, String> {
        let (kind, at) = s
            .split_once('@')
            .ok_or_else(|| format!("'{s}' is not KIND@CYCLE[+N]"))?;
        let fault = match kind {
            "nan" => Fault::Nan,
            "huge" => Fault::Huge,
            "stale" => Fault::Stale,
            "silent" => Fault::Silent,
            "spin" => Fault::Spin,
            k => {
                return Err(format!(
                    "unknown fault '{k}' in '{s}', expected nan, huge, stale, silent or spin"
                ))
            }
        };
        let (from, len) = match at.split_once('+') {
            Some((a, b)) => (a, Some(b)),
            None => (at, None),
        };
        let from: u64 = from
            .parse()
            .map_err(|_| format!("cycle '{from}' of '{s}' is not a number"))?;
        let len = match len {
            Some(b) => b
                .parse()
                .map_err(|_| format!("length '{b}' of '{s}' is not a number"))?,
            None => u64::MAX,
        };
        Ok(Inject { fault, from, len })
    }

    /// The fault of cycle `k` among `inj`, if any.
    pub fn at(inj: &[Inject], k: u64) -> Option<Fault> {
        inj.iter()
            .find(|i| k >= i.from && k - i.from < i.len)
            .map(|i| i.fault)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_finds() {
        let i = [
            Inject::parse("nan@10+2").unwrap(),
            Inject::parse("silent@20").unwrap(),
        ];
        assert_eq!(Inject::at(&i, 9), None);
        assert_eq!(Inject::at(&i, 11), Some(Fault::Nan));
        assert_eq!(Inject::at(&i, 12), None);
        assert_eq!(Inject::at(&i, 1_000_000), Some(Fault::Silent));
        assert!(Inject::parse("bogus@1").unwrap_err().contains("bogus"));
        assert!(Inject::parse("nan").is_err());
        assert!(Inject::parse("nan@x").is_err());
    }
}
