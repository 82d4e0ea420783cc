//! The verdict as the command line gives it: the summary's last line and
//! exit code 3 (the limits themselves are slosh-verdict's).

pub use slosh_verdict::*;

use crate::CliError;

/// The line a human summary ends with (stdout): PASS or LIMITS BROKEN and
/// the reasons; then [`verdict`].
pub fn print_verdict(v: &[Violation]) -> Result<(), CliError> {
    println!("{}", verdict_line(v));
    verdict(v)
}

/// Exit 3 with the reasons on one line if any limit was broken.
pub fn verdict(v: &[Violation]) -> Result<(), CliError> {
    if v.is_empty() {
        return Ok(());
    }
    Err(CliError::Violated(reasons(v)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_broken_limit_exits_3_with_its_reasons_on_one_line() {
        assert!(verdict(&[]).is_ok());
        let v = [
            Violation {
                kind: "eta",
                text: "max eta 12 mm over 10 mm".into(),
            },
            Violation {
                kind: "safe_stop",
                text: "safe stop from cycle 1234".into(),
            },
        ];
        let e = verdict(&v).unwrap_err();
        assert_eq!(e.exit_code(), 3);
        assert_eq!(
            e.to_string(),
            "limits broken: max eta 12 mm over 10 mm; safe stop from cycle 1234"
        );
    }
}
