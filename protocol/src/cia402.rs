//! CiA 402 (IEC 61800-7-201) drive profile: the power drive system state machine
//! (§6.1, figure "state machine"), controlword 0x6040 and statusword 0x6041, quick-stop option
//! code 0x605A, abort connection option code 0x6007 and modes of operation 0x6060 (cyclic
//! synchronous velocity = 9).
//!
//! The machine here is pure: [`State::on_command`] gives the next state for a decoded
//! controlword, [`State::on_fault`] and [`State::on_stop_complete`] cover the drive's
//! internal events. Timing (the quick-stop ramp) belongs to whoever emulates the drive.

/// Object indices of the profile used here, named as CiA 402 names the objects.
#[allow(missing_docs)]
pub mod objects {
    pub const CONTROLWORD: u16 = 0x6040;
    pub const STATUSWORD: u16 = 0x6041;
    pub const ABORT_CONNECTION_OPTION_CODE: u16 = 0x6007;
    pub const QUICK_STOP_OPTION_CODE: u16 = 0x605A;
    pub const MODES_OF_OPERATION: u16 = 0x6060;
    pub const MODES_OF_OPERATION_DISPLAY: u16 = 0x6061;
    pub const POSITION_ACTUAL: u16 = 0x6064;
    pub const VELOCITY_ACTUAL: u16 = 0x606C;
    pub const TORQUE_ACTUAL: u16 = 0x6077;
    pub const SHUTDOWN_OPTION_CODE: u16 = 0x605B;
    pub const DISABLE_OPERATION_OPTION_CODE: u16 = 0x605C;
    pub const HALT_OPTION_CODE: u16 = 0x605D;
    pub const FAULT_REACTION_OPTION_CODE: u16 = 0x605E;
    pub const PROFILE_DECELERATION: u16 = 0x6084;
    pub const POSITION_ENCODER_RESOLUTION: u16 = 0x608F;
    pub const GEAR_RATIO: u16 = 0x6091;
    pub const QUICK_STOP_DECELERATION: u16 = 0x6085;
    pub const SUPPORTED_DRIVE_MODES: u16 = 0x6502;
    pub const TARGET_VELOCITY: u16 = 0x60FF;
    pub const ERROR_CODE: u16 = 0x603F;
}

/// Modes of operation (0x6060) this robot uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeOfOperation {
    /// Cyclic synchronous velocity.
    CyclicSynchronousVelocity,
    /// Any other mode, by its code.
    Other(i8),
}

impl ModeOfOperation {
    /// The code of cyclic synchronous velocity.
    pub const CSV_CODE: i8 = 9;

    /// The mode of code `code`.
    pub fn from_code(code: i8) -> Self {
        if code == Self::CSV_CODE { Self::CyclicSynchronousVelocity } else { Self::Other(code) }
    }

    /// The mode's code.
    pub fn code(self) -> i8 {
        match self {
            Self::CyclicSynchronousVelocity => Self::CSV_CODE,
            Self::Other(code) => code,
        }
    }
}

/// The eight states of the power drive system, named as CiA 402 names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[allow(missing_docs)]
pub enum State {
    NotReadyToSwitchOn,
    SwitchOnDisabled,
    ReadyToSwitchOn,
    SwitchedOn,
    OperationEnabled,
    QuickStopActive,
    FaultReactionActive,
    Fault,
}

/// Device control commands decoded from the controlword (bits 0–3 and 7, table "device
/// control commands"), named as the standard names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum Command {
    Shutdown,
    SwitchOn,
    /// Switch on and enable operation in one word (0x000F): transitions 3+4 or 4 or 16.
    EnableOperation,
    DisableVoltage,
    QuickStop,
    DisableOperation,
    /// Bit 7 set; acts only on its rising edge, which the caller detects.
    FaultReset,
}

/// Controlword 0x6040.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Controlword(pub u16);

impl Controlword {
    const SWITCH_ON: u16 = 1 << 0;
    const ENABLE_VOLTAGE: u16 = 1 << 1;
    const QUICK_STOP: u16 = 1 << 2;
    const ENABLE_OPERATION: u16 = 1 << 3;
    const FAULT_RESET: u16 = 1 << 7;

    /// The controlword that commands `command`.
    pub fn for_command(command: Command) -> Self {
        Self(match command {
            Command::Shutdown => 0x0006,
            Command::SwitchOn | Command::DisableOperation => 0x0007,
            Command::EnableOperation => 0x000F,
            Command::DisableVoltage => 0x0000,
            Command::QuickStop => 0x0002,
            Command::FaultReset => 0x0080,
        })
    }

    /// Whether bit 7 (fault reset) is set.
    pub fn fault_reset(self) -> bool {
        self.0 & Self::FAULT_RESET != 0
    }

    /// The command of bits 0–3 (bit 7 handled by the caller as an edge). `SwitchOn` and
    /// `DisableOperation` share a code; which applies depends on the state.
    pub fn command(self) -> Command {
        let w = self.0;
        if w & Self::ENABLE_VOLTAGE == 0 {
            Command::DisableVoltage
        } else if w & Self::QUICK_STOP == 0 {
            Command::QuickStop
        } else if w & Self::SWITCH_ON == 0 {
            Command::Shutdown
        } else if w & Self::ENABLE_OPERATION == 0 {
            Command::SwitchOn
        } else {
            Command::EnableOperation
        }
    }
}

/// Statusword 0x6041.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Statusword(pub u16);

impl Statusword {
    /// Bit 4: voltage enabled.
    pub const VOLTAGE_ENABLED: u16 = 1 << 4;
    /// Bit 9: remote (the drive follows the bus).
    pub const REMOTE: u16 = 1 << 9;
    /// Bit 10: target reached.
    pub const TARGET_REACHED: u16 = 1 << 10;

    /// The state bits (0–3, 5, 6) for `state`, combined with the given extra flag bits.
    pub fn new(state: State, flags: u16) -> Self {
        let bits = match state {
            State::NotReadyToSwitchOn => 0x0000,
            State::SwitchOnDisabled => 0x0040,
            State::ReadyToSwitchOn => 0x0021,
            State::SwitchedOn => 0x0023,
            State::OperationEnabled => 0x0027,
            State::QuickStopActive => 0x0007,
            State::FaultReactionActive => 0x000F,
            State::Fault => 0x0008,
        };
        Self(bits | (flags & !0x006F))
    }

    /// The state the word reports (table "state coding"); `None` for codes no state has.
    pub fn state(self) -> Option<State> {
        let w = self.0;
        match (w & 0x004F, w & 0x006F) {
            (0x0000, _) => Some(State::NotReadyToSwitchOn),
            (0x0040, _) => Some(State::SwitchOnDisabled),
            (0x000F, _) => Some(State::FaultReactionActive),
            (0x0008, _) => Some(State::Fault),
            (_, 0x0021) => Some(State::ReadyToSwitchOn),
            (_, 0x0023) => Some(State::SwitchedOn),
            (_, 0x0027) => Some(State::OperationEnabled),
            (_, 0x0007) => Some(State::QuickStopActive),
            _ => None,
        }
    }
}

/// Quick-stop option code 0x605A: what a quick stop does, and where it ends; `quick_ramp`:
/// on the quick-stop deceleration rather than the slow-down ramp.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum QuickStopOption {
    /// 0: disable the drive function at once (the motor coasts).
    DisableDrive,
    /// 1, 2: ramp down (slow-down ramp / quick-stop ramp), then switch on disabled.
    RampThenDisable { quick_ramp: bool },
    /// 5, 6: ramp down, then stay in quick stop active (enable operation resumes).
    RampThenStay { quick_ramp: bool },
}

/// Abort connection option code (0x6007, CiA 402 §6.3.2): what a drive does when its
/// connection to the master is lost while operation is enabled: the master's heartbeat
/// expires, or NMT takes the node out of operational (where its RPDOs no longer arrive).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AbortConnectionOption {
    /// 0: no action: the drive keeps its last set-point.
    #[default]
    NoAction,
    /// 1: fault signal (fault reaction, then fault).
    Fault,
    /// 2: disable voltage command.
    DisableVoltage,
    /// 3: quick stop command.
    QuickStop,
}

impl AbortConnectionOption {
    /// The option of code `code` (0x6007); `None` for codes this drive does not offer.
    pub fn from_code(code: i16) -> Option<Self> {
        Some(match code {
            0 => Self::NoAction,
            1 => Self::Fault,
            2 => Self::DisableVoltage,
            3 => Self::QuickStop,
            _ => return None,
        })
    }

    /// The option's code.
    pub fn code(self) -> i16 {
        match self {
            Self::NoAction => 0,
            Self::Fault => 1,
            Self::DisableVoltage => 2,
            Self::QuickStop => 3,
        }
    }
}

impl QuickStopOption {
    /// The option of code `code` (0x605A); `None` for codes this drive does not offer.
    pub fn from_code(code: i16) -> Option<Self> {
        Some(match code {
            0 => Self::DisableDrive,
            1 => Self::RampThenDisable { quick_ramp: false },
            2 => Self::RampThenDisable { quick_ramp: true },
            5 => Self::RampThenStay { quick_ramp: false },
            6 => Self::RampThenStay { quick_ramp: true },
            _ => return None,
        })
    }

    /// The option's code.
    pub fn code(self) -> i16 {
        match self {
            Self::DisableDrive => 0,
            Self::RampThenDisable { quick_ramp: false } => 1,
            Self::RampThenDisable { quick_ramp: true } => 2,
            Self::RampThenStay { quick_ramp: false } => 5,
            Self::RampThenStay { quick_ramp: true } => 6,
        }
    }
}

impl State {
    /// The state after a device control command; unchanged where the command has no
    /// transition from this state. Transition numbers follow the standard's figure.
    pub fn on_command(self, command: Command, quick_stop: QuickStopOption) -> Self {
        use Command as C;
        use State as S;
        match (self, command) {
            (S::SwitchOnDisabled, C::Shutdown) => S::ReadyToSwitchOn, // 2
            (S::ReadyToSwitchOn, C::SwitchOn) => S::SwitchedOn,       // 3
            // 0x000F from ready to switch on performs 3 and 4 at once, as drives accept.
            (S::ReadyToSwitchOn | S::SwitchedOn, C::EnableOperation) => S::OperationEnabled, // 4
            (S::OperationEnabled, C::SwitchOn | C::DisableOperation) => S::SwitchedOn,       // 5
            (S::SwitchedOn | S::OperationEnabled, C::Shutdown) => S::ReadyToSwitchOn,        // 6, 8
            (S::ReadyToSwitchOn | S::SwitchedOn, C::DisableVoltage | C::QuickStop) => {
                S::SwitchOnDisabled // 7, 10
            }
            (S::OperationEnabled | S::QuickStopActive, C::DisableVoltage) => S::SwitchOnDisabled, // 9, 12
            (S::OperationEnabled, C::QuickStop) => match quick_stop {
                QuickStopOption::DisableDrive => S::SwitchOnDisabled,
                _ => S::QuickStopActive, // 11
            },
            (S::QuickStopActive, C::EnableOperation) => match quick_stop {
                QuickStopOption::RampThenStay { .. } => S::OperationEnabled, // 16
                _ => S::QuickStopActive,
            },
            (S::Fault, C::FaultReset) => S::SwitchOnDisabled, // 15
            (state, _) => state,
        }
    }

    /// A fault detected in any state but fault (transition 13).
    pub fn on_fault(self) -> Self {
        match self {
            Self::Fault => Self::Fault,
            _ => Self::FaultReactionActive,
        }
    }

    /// The drive finished its quick-stop ramp or fault reaction (transitions 12 and 14).
    pub fn on_stop_complete(self, quick_stop: QuickStopOption) -> Self {
        match (self, quick_stop) {
            (Self::FaultReactionActive, _) => Self::Fault,
            (Self::QuickStopActive, QuickStopOption::RampThenDisable { .. }) => Self::SwitchOnDisabled,
            (state, _) => state,
        }
    }

    /// Whether the drive is ramping to standstill under power.
    pub fn is_stopping(self) -> bool {
        matches!(self, Self::QuickStopActive | Self::FaultReactionActive)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STAY: QuickStopOption = QuickStopOption::RampThenStay { quick_ramp: true };
    const DISABLE: QuickStopOption = QuickStopOption::RampThenDisable { quick_ramp: true };

    #[test]
    fn abort_connection_option_codes_round_trip_and_reject_the_rest() {
        for code in 0..=3 {
            assert_eq!(AbortConnectionOption::from_code(code).map(AbortConnectionOption::code), Some(code));
        }
        assert_eq!(AbortConnectionOption::from_code(4), None);
        assert_eq!(AbortConnectionOption::from_code(-1), None);
    }

    #[test]
    fn statusword_codes_decode_to_their_state_for_every_state() {
        for state in [
            State::NotReadyToSwitchOn,
            State::SwitchOnDisabled,
            State::ReadyToSwitchOn,
            State::SwitchedOn,
            State::OperationEnabled,
            State::QuickStopActive,
            State::FaultReactionActive,
            State::Fault,
        ] {
            let word = Statusword::new(state, Statusword::VOLTAGE_ENABLED | Statusword::REMOTE);
            assert_eq!(word.state(), Some(state), "{word:?}");
        }
    }

    #[test]
    fn enable_sequence_reaches_operation_enabled() {
        let mut state = State::SwitchOnDisabled;
        for command in [Command::Shutdown, Command::SwitchOn, Command::EnableOperation] {
            state = state.on_command(Controlword::for_command(command).command(), STAY);
        }
        assert_eq!(state, State::OperationEnabled);
    }

    #[test]
    fn enable_operation_is_ignored_before_shutdown() {
        let state = State::SwitchOnDisabled.on_command(Command::EnableOperation, STAY);
        assert_eq!(state, State::SwitchOnDisabled);
    }

    #[test]
    fn quick_stop_then_ramp_then_disable_or_stay_by_option_code() {
        let active = State::OperationEnabled.on_command(Command::QuickStop, DISABLE);
        assert_eq!(active, State::QuickStopActive);
        assert_eq!(active.on_stop_complete(DISABLE), State::SwitchOnDisabled);
        assert_eq!(active.on_stop_complete(STAY), State::QuickStopActive);
        assert_eq!(active.on_command(Command::EnableOperation, STAY), State::OperationEnabled);
        assert_eq!(active.on_command(Command::EnableOperation, DISABLE), State::QuickStopActive);
        let coast = State::OperationEnabled.on_command(Command::QuickStop, QuickStopOption::DisableDrive);
        assert_eq!(coast, State::SwitchOnDisabled);
    }

    #[test]
    fn fault_goes_through_reaction_and_clears_only_by_fault_reset() {
        let reacting = State::OperationEnabled.on_fault();
        assert_eq!(reacting, State::FaultReactionActive);
        let fault = reacting.on_stop_complete(STAY);
        assert_eq!(fault, State::Fault);
        assert_eq!(fault.on_command(Command::EnableOperation, STAY), State::Fault);
        assert_eq!(fault.on_command(Command::FaultReset, STAY), State::SwitchOnDisabled);
    }

    #[test]
    fn controlword_commands_decode_back() {
        for command in [
            Command::Shutdown,
            Command::SwitchOn,
            Command::EnableOperation,
            Command::DisableVoltage,
            Command::QuickStop,
        ] {
            assert_eq!(Controlword::for_command(command).command(), command);
        }
        assert!(Controlword::for_command(Command::FaultReset).fault_reset());
    }

    #[test]
    fn quick_stop_option_codes_round_trip() {
        for code in [0, 1, 2, 5, 6] {
            assert_eq!(QuickStopOption::from_code(code).map(QuickStopOption::code), Some(code));
        }
        assert_eq!(QuickStopOption::from_code(3), None);
    }
}
