//! The control-plane tools' time arguments, bounded: a wait or a lead
//! beyond these is a mistake (a lead of an hour keeps every later replan
//! refused as pending), and `Duration` cannot hold 1e300 s.

use crate::CliError;

/// Longest `--timeout` of `slosh swap` and `slosh retarget` (s).
pub const MAX_TIMEOUT_S: f64 = 3600.0;

/// Longest `slosh retarget --lead` (s).
pub const MAX_LEAD_S: f64 = 60.0;

/// `v` if it is a number of seconds in (0, max], else the one-line reason.
pub fn check(flag: &str, v: f64, max: f64) -> Result<f64, CliError> {
    if v.is_finite() && v > 0.0 && v <= max {
        return Ok(v);
    }
    Err(CliError::Input(format!(
        "{flag}: must be a number of seconds in (0, {max}], got {}",
        short(v)
    )))
}

/// A number as a person would write it (1e300, not 301 digits).
pub fn short(v: f64) -> String {
    if v.is_finite() && v != 0.0 && !(1e-3..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        v.to_string()
    }
}
