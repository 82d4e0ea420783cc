//! The CiA 402 power state machine as the main device sees it: the state a
//! statusword shows, and the controlword that takes one step towards a
//! wanted state (IEC 61800-7-201 Table 27 and 30).

/// A drive's power state, decoded from its statusword.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    /// Not ready to switch on.
    NotReady,
    /// Switch on disabled.
    SwitchOnDisabled,
    /// Ready to switch on.
    ReadyToSwitchOn,
    /// Switched on.
    SwitchedOn,
    /// Operation enabled.
    OperationEnabled,
    /// Quick stop active.
    QuickStopActive,
    /// Fault reaction active.
    FaultReactionActive,
    /// Fault.
    Fault,
}

impl State {
    /// From bits 0-3, 5, 6 of the statusword.
    pub fn of(statusword: u16) -> State {
        match (statusword & 0x4F, statusword & 0x6F) {
            (0x00, _) => State::NotReady,
            (0x40, _) => State::SwitchOnDisabled,
            (_, 0x21) => State::ReadyToSwitchOn,
            (_, 0x23) => State::SwitchedOn,
            (_, 0x27) => State::OperationEnabled,
            (_, 0x07) => State::QuickStopActive,
            (0x0F, _) => State::FaultReactionActive,
            (0x08, _) => State::Fault,
            _ => State::NotReady,
        }
    }

    /// Its name in messages.
    pub fn name(self) -> &'static str {
        match self {
            State::NotReady => "not ready to switch on",
            State::SwitchOnDisabled => "switch on disabled",
            State::ReadyToSwitchOn => "ready to switch on",
            State::SwitchedOn => "switched on",
            State::OperationEnabled => "operation enabled",
            State::QuickStopActive => "quick stop active",
            State::FaultReactionActive => "fault reaction active",
            State::Fault => "fault",
        }
    }

    /// The fault bit (3) is set.
    pub fn is_fault(statusword: u16) -> bool {
        statusword & 0x08 != 0
    }
}

/// Controlword commands.
pub mod command {
    /// Shutdown: to ready to switch on.
    pub const SHUTDOWN: u16 = 0x0006;
    /// Switch on: to switched on (also: disable operation).
    pub const SWITCH_ON: u16 = 0x0007;
    /// Enable operation.
    pub const ENABLE_OPERATION: u16 = 0x000F;
    /// Disable voltage: to switch on disabled.
    pub const DISABLE_VOLTAGE: u16 = 0x0000;
    /// Fault reset (bit 7; acts on its rising edge): fault to switch on
    /// disabled. Sent only on the operator's word (`slosh drive reset`).
    pub const FAULT_RESET: u16 = 0x0080;
}

/// The controlword that takes `from` one step towards operation enabled,
/// and the state that step reaches; None when there is nothing to do or
/// nothing the bridge may do (a fault is never reset by the bridge).
pub fn step_up(from: State) -> Option<(u16, State)> {
    match from {
        State::SwitchOnDisabled => Some((command::SHUTDOWN, State::ReadyToSwitchOn)),
        State::ReadyToSwitchOn => Some((command::SWITCH_ON, State::SwitchedOn)),
        State::SwitchedOn => Some((command::ENABLE_OPERATION, State::OperationEnabled)),
        _ => None,
    }
}

/// The controlword that takes `from` one step down towards switch on
/// disabled: 0x07 → 0x06 → 0x00.
pub fn step_down(from: State) -> Option<(u16, State)> {
    match from {
        State::OperationEnabled => Some((command::SWITCH_ON, State::SwitchedOn)),
        State::SwitchedOn => Some((command::SHUTDOWN, State::ReadyToSwitchOn)),
        State::ReadyToSwitchOn | State::QuickStopActive => {
            Some((command::DISABLE_VOLTAGE, State::SwitchOnDisabled))
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statuswords_decode_with_and_without_the_voltage_and_remote_bits() {
        assert_eq!(State::of(0x0250), State::SwitchOnDisabled);
        assert_eq!(State::of(0x0231), State::ReadyToSwitchOn);
        assert_eq!(State::of(0x0233), State::SwitchedOn);
        assert_eq!(State::of(0x1237), State::OperationEnabled);
        assert_eq!(State::of(0x0027), State::OperationEnabled);
        assert_eq!(State::of(0x0217), State::QuickStopActive);
        assert_eq!(State::of(0x021F), State::FaultReactionActive);
        assert_eq!(State::of(0x0208), State::Fault);
        assert_eq!(State::of(0x0000), State::NotReady);
    }

    #[test]
    fn enabling_is_shutdown_switch_on_enable_and_never_a_fault_reset() {
        let mut s = State::SwitchOnDisabled;
        let mut words = Vec::new();
        while let Some((cw, next)) = step_up(s) {
            words.push(cw);
            s = next;
        }
        assert_eq!(words, [0x06, 0x07, 0x0F]);
        assert_eq!(s, State::OperationEnabled);
        assert_eq!(step_up(State::Fault), None);
        let mut down = Vec::new();
        while let Some((cw, next)) = step_down(s) {
            down.push(cw);
            s = next;
        }
        assert_eq!(down, [0x07, 0x06, 0x00]);
    }
}
