//! The application layer state machine (ETG.1000.6 §6.4.1): INIT → PREOP → SAFEOP → OP and
//! back, with the status codes a SubDevice refuses a transition with.

/// An AL state, as 0x0120/0x0130 code it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum AlState {
    /// INIT: no mailbox, no process data.
    Init = 1,
    /// PRE-OPERATIONAL: mailbox.
    PreOp = 2,
    /// BOOTSTRAP: firmware update (not supported here).
    Bootstrap = 3,
    /// SAFE-OPERATIONAL: inputs, outputs held safe.
    SafeOp = 4,
    /// OPERATIONAL: inputs and outputs.
    Op = 8,
}

impl AlState {
    /// The state of a code; `None` for anything else.
    pub fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            1 => Self::Init,
            2 => Self::PreOp,
            3 => Self::Bootstrap,
            4 => Self::SafeOp,
            8 => Self::Op,
            _ => return None,
        })
    }

    /// Its code.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The name tools print.
    pub fn name(self) -> &'static str {
        match self {
            Self::Init => "INIT",
            Self::PreOp => "PREOP",
            Self::Bootstrap => "BOOT",
            Self::SafeOp => "SAFEOP",
            Self::Op => "OP",
        }
    }
}

/// Why a SubDevice refused a transition or left a state (AL status code, 0x0134; ETG.1000.6
/// table 11). In a file, by its name in snake case (`code = "synchronization_error"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AlStatusCode {
    /// 0x0000.
    NoError = 0x0000,
    /// An error the SubDevice does not specify.
    UnspecifiedError = 0x0001,
    /// The requested state change is not allowed from this state.
    InvalidStateChange = 0x0011,
    /// The requested state is unknown.
    UnknownState = 0x0012,
    /// BOOTSTRAP is not supported.
    BootstrapNotSupported = 0x0013,
    /// The mailbox SyncManagers are not configured as the SII says.
    InvalidMailboxConfiguration = 0x0016,
    /// A process-data SyncManager is not configured as the PDO assignment needs.
    InvalidSyncManagerConfiguration = 0x0017,
    /// The application lost synchronisation with the cycle.
    SynchronizationError = 0x001A,
    /// The SyncManager watchdog expired: outputs not refreshed in time.
    SyncManagerWatchdog = 0x001B,
    /// The output SyncManager does not match the output mapping.
    InvalidOutputConfiguration = 0x001D,
    /// The input SyncManager does not match the input mapping.
    InvalidInputConfiguration = 0x001E,
    /// SYNC0 stopped or its events were missed: the application cannot run.
    FatalSyncError = 0x002C,
    /// The distributed-clock synchronisation is not configured as the application needs.
    InvalidDcSyncConfiguration = 0x0030,
}

impl AlStatusCode {
    /// Its code.
    pub fn code(self) -> u16 {
        self as u16
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_read_back_from_their_codes() {
        for state in [AlState::Init, AlState::PreOp, AlState::Bootstrap, AlState::SafeOp, AlState::Op] {
            assert_eq!(AlState::from_code(state.code()), Some(state));
        }
        assert_eq!(AlState::from_code(5), None);
        assert!(AlState::SafeOp < AlState::Op && AlState::Init < AlState::PreOp);
    }
}
