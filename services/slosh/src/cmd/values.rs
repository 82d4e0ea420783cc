//! The command line's named values, each parser defined once with its
//! names: `--help` lists them and the shell completions offer them.

use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use slosh_control::cbf::{parse_filter, CbfForm};
use slosh_control::Law;
use slosh_wire::Mode;

/// A tracking law: tsmc, smc, lqr or lmpc.
pub fn law() -> impl TypedValueParser<Value = Law> {
    PossibleValuesParser::new(Law::ALL.map(|l| PossibleValue::new(l.name())))
        .try_map(|s| s.parse::<Law>())
}

/// A safety filter: closed-form (or closed), qp or none.
pub fn filter() -> impl TypedValueParser<Value = Option<CbfForm>> {
    PossibleValuesParser::new([
        PossibleValue::new(CbfForm::ClosedForm.name()).alias("closed"),
        PossibleValue::new(CbfForm::Qp.name()),
        PossibleValue::new("none"),
    ])
    .try_map(|s| parse_filter(&s))
}

/// A loop mode: realtime or lockstep.
pub fn mode() -> impl TypedValueParser<Value = Mode> {
    PossibleValuesParser::new(Mode::ALL.map(|m| PossibleValue::new(m.name())))
        .try_map(|s| s.parse::<Mode>())
}
