//! Why the controller stopped the robot: the reasons the supervisor and the master's own
//! checks give for a safe stop, as a run reports them.

use serde::Serialize;

use crate::master::ConfigurationFailure;
use crate::supervisor::ForeignService;
use cmor_protocol::cia301::nmt::NmtState;

/// Why the controller stopped the robot. The fields name the node (`node`: its CANopen id)
/// and the figure that tripped the rule, in the unit their names carry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
#[allow(missing_docs)]
pub enum StopReason {
    /// A monitored node's heartbeat stopped.
    HeartbeatLost { node: u8 },
    /// A drive reported an emergency with this error code.
    DriveEmergency { node: u8, error_code: u16 },
    /// A drive left operation enabled while tracking.
    DriveLeftOperation { node: u8 },
    /// Start-up could not configure a node.
    ConfigurationFailed(ConfigurationFailure),
    /// Enabling did not complete (a drive stayed faulted through its resets).
    EnableFailed { node: u8 },
    /// The program was asked to stop (SIGINT/SIGTERM).
    Requested,
    /// The supervisor: no pose fix for this long.
    PoseLost { age_ms: u32 },
    /// The supervisor: a wheel's force sensor stopped reporting.
    ForceSensorSilent { node: u8 },
    /// The supervisor: the force readings leave too little holding margin on the plane.
    AdhesionLow { margin_permille: i32 },
    /// The supervisor: the position error grew beyond its bound.
    TrackingErrorTooLarge { error_mm: u32 },
    /// The supervisor: the slip estimate grew beyond its bound.
    SlipTooLarge { p_hat_permille: u32 },
    /// The supervisor: a force sensor reads beyond any magnet's pull.
    ForceImplausible { node: u8 },
    /// The supervisor: a force sensor repeated its reading exactly this many times in a row.
    ForceSensorStuck { node: u8, readings: u32 },
    /// The drives were not all enabled in time; `node` is the first that was not.
    EnableTimedOut { node: u8 },
    /// A monitored node reported a state other than operational while tracking.
    NodeNotOperational { node: u8, state: ReportedState },
    /// No TPDO1 from a drive for this long (due at every SYNC).
    DrivePdoMissing { node: u8, missing_ms: u32 },
    /// A drive's velocity actual stayed away from its set-point.
    DriveNotFollowing { node: u8, deviation_milli_rad_s: i32 },
    /// Another master used a service only the controller may use.
    ForeignMaster { service: ForeignService, cob_id: u16 },
    /// EtherCAT: the process image's LRW short of its working counter (or lost) on `cycles`
    /// cycles in a row; `received` is the last one's (0 when lost).
    WorkingCounterShort { expected: u16, received: u16, cycles: u32 },
    /// EtherCAT: SubDevice `node` (chain position + 1) did not reach OP in time; its AL state
    /// and AL status code.
    SubDeviceRefusedOp { node: u8, state: u8, al_status_code: u16 },
    /// EtherCAT: SubDevice `node` (chain position + 1) left OP.
    SubDeviceLeftOp { node: u8, state: u8, al_status_code: u16 },
}

/// A node's NMT state as its heartbeat reported it, where that is not operational.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReportedState {
    /// A boot-up message: the node was reset.
    BootUp,
    /// Stopped by NMT.
    Stopped,
    /// Pre-operational (NMT enter pre-operational, or back from a reset).
    PreOperational,
}

impl ReportedState {
    pub(crate) fn of(state: NmtState) -> Option<Self> {
        match state {
            NmtState::Initialising => Some(Self::BootUp),
            NmtState::Stopped => Some(Self::Stopped),
            NmtState::PreOperational => Some(Self::PreOperational),
            NmtState::Operational => None,
        }
    }

    pub(crate) fn name(self) -> &'static str {
        match self {
            Self::BootUp => "booted (reset)",
            Self::Stopped => "stopped",
            Self::PreOperational => "pre-operational",
        }
    }
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::HeartbeatLost { node } => write!(f, "heartbeat of node 0x{node:02X} lost"),
            Self::DriveEmergency { node, error_code } => {
                write!(f, "drive 0x{node:02X} emergency 0x{error_code:04X}")
            }
            Self::DriveLeftOperation { node } => {
                write!(f, "drive 0x{node:02X} left operation enabled")
            }
            Self::ConfigurationFailed(failure) => write!(f, "configuration failed: {failure}"),
            Self::EnableFailed { node } => write!(f, "drive 0x{node:02X} could not be enabled"),
            Self::Requested => write!(f, "stop requested"),
            Self::PoseLost { age_ms } => write!(f, "no pose fix for {age_ms} ms"),
            Self::ForceSensorSilent { node } => write!(f, "force sensor 0x{node:02X} silent"),
            Self::AdhesionLow { margin_permille } => {
                write!(f, "holding margin {:.3} below the limit", f64::from(*margin_permille) / 1e3)
            }
            Self::ForceImplausible { node } => write!(f, "force sensor 0x{node:02X} out of range"),
            Self::ForceSensorStuck { node, readings } => {
                write!(f, "force sensor 0x{node:02X} stuck: {readings} identical readings in a row")
            }
            Self::EnableTimedOut { node } => write!(f, "drive 0x{node:02X} not enabled in time"),
            Self::NodeNotOperational { node, state } => write!(f, "node 0x{node:02X} {}", state.name()),
            Self::DrivePdoMissing { node, missing_ms } => {
                write!(f, "no TPDO1 from drive 0x{node:02X} for {missing_ms} ms")
            }
            Self::DriveNotFollowing { node, deviation_milli_rad_s } => write!(
                f,
                "drive 0x{node:02X} not following its set-point ({:.3} rad/s off)",
                f64::from(*deviation_milli_rad_s) / 1e3
            ),
            Self::ForeignMaster { service, cob_id } => {
                write!(f, "another master on the bus: {} (0x{cob_id:03X})", service.name())
            }
            Self::WorkingCounterShort { expected, received, cycles } => {
                write!(f, "EtherCAT working counter {received} of {expected} on {cycles} cycles in a row")
            }
            Self::SubDeviceRefusedOp { node, state, al_status_code } => write!(
                f,
                "EtherCAT SubDevice {} did not reach OP (AL state 0x{state:02X}, AL status code 0x{al_status_code:04X})",
                node - 1
            ),
            Self::SubDeviceLeftOp { node, state, al_status_code } => write!(
                f,
                "EtherCAT SubDevice {} left OP (AL state 0x{state:02X}, AL status code 0x{al_status_code:04X})",
                node - 1
            ),
            Self::TrackingErrorTooLarge { error_mm } => write!(f, "tracking error {error_mm} mm beyond the limit"),
            Self::SlipTooLarge { p_hat_permille } => {
                write!(f, "slip estimate p̂ = {:.3} beyond the limit", f64::from(*p_hat_permille) / 1e3)
            }
        }
    }
}
