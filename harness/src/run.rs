//! What every runner shares — lockstep, real time in one process, the two programs over
//! SocketCAN: how a run is asked for ([`RunOptions`]), the two cores a scenario describes, what
//! a runner refuses, the ground truth and a cycle's sample, and the finished run
//! ([`RunOutcome`]).

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use cmor_controller::Pose;
use cmor_controller::{Controller, Telemetry};
use cmor_drive_emulator::Emulator;
use cmor_drive_emulator::slip_parameter;
use cmor_protocol::test_bus::TestMessage;
use cmor_scenario::ScenarioVariant;
use serde::Serialize;

use crate::metrics::Metrics;
use crate::verdict::Verdict;
use cmor_protocol::cia301::NodeId;
use cmor_protocol::cia301::sdo::ObjectAddress;

/// The lockstep runner's bound on delivery rounds in one cycle (see `RunError::CycleDidNotSettle`).
/// Start-up chains about 60 SDO round trips per drive (identity, modes, options, three PDOs
/// remapped and read back), each a round on the instant bus; a protocol loop runs past any bound.
pub(crate) const MAX_ROUNDS_PER_CYCLE: usize = 512;

/// How a run is asked for, in every runner.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunOptions {
    /// Keep one [`Sample`] per cycle in the outcome (for tests and plots).
    pub keep_samples: bool,
    /// Set from elsewhere (a signal handler) to end the run early; the outcome says so.
    pub stop: Option<&'static AtomicBool>,
}

/// The ground truth as decoded from the test bus.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Truth {
    /// The true pose.
    pub pose: Pose,
    /// The true forward speed.
    pub speed_m_s: f64,
    /// The right side's true slip ratio.
    pub slip_ratio_right: f64,
    /// The left side's true slip ratio.
    pub slip_ratio_left: f64,
    /// The physical plant's: see [`TestMessage::TrueAdhesion`] and [`TestMessage::TrueMotion`].
    pub holding_margin: Option<f64>,
    /// (See `holding_margin`.)
    pub min_normal_load_n: Option<f64>,
    /// (See `holding_margin`.)
    pub lateral_speed_m_s: Option<f64>,
    /// (See `holding_margin`.)
    pub yaw_rate_rad_s: Option<f64>,
}

impl Truth {
    pub(crate) fn apply(&mut self, message: TestMessage) {
        match message {
            TestMessage::TruePoseXy { x_m, y_m } => (self.pose.x_m, self.pose.y_m) = (x_m, y_m),
            TestMessage::TrueHeadingSpeed { heading_rad, speed_m_s } => {
                (self.pose.heading_rad, self.speed_m_s) = (heading_rad, speed_m_s)
            }
            TestMessage::TrueSlip { right_ratio, left_ratio } => {
                (self.slip_ratio_right, self.slip_ratio_left) = (right_ratio, left_ratio)
            }
            TestMessage::TrueAdhesion { holding_margin, min_normal_load_n } => {
                (self.holding_margin, self.min_normal_load_n) = (Some(holding_margin), Some(min_normal_load_n))
            }
            TestMessage::TrueMotion { lateral_speed_m_s, yaw_rate_rad_s } => {
                (self.lateral_speed_m_s, self.yaw_rate_rad_s) = (Some(lateral_speed_m_s), Some(yaw_rate_rad_s))
            }
            TestMessage::SetSlip { .. } => {}
        }
    }

    /// Mean true slip parameter of the two sides.
    pub fn mean_p(&self) -> f64 {
        0.5 * (slip_parameter(self.slip_ratio_right) + slip_parameter(self.slip_ratio_left))
    }
}

/// One cycle of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sample {
    /// The controller's state after the cycle.
    pub controller: Telemetry,
    /// The truth at the cycle.
    pub truth: Truth,
}

/// Timing of a real-time run's two cores.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RealTimeFigures {
    /// The controller core's.
    pub controller: cmor_realtime::TimingFigures,
    /// The emulator core's.
    pub emulator: cmor_realtime::TimingFigures,
    /// From each SYNC on the bus to the last drive TPDO answering it, as the harness saw them.
    pub sync_to_last_tpdo: cmor_realtime::Percentiles,
    /// In the emulator: from a drive command's arrival to its application at SYNC.
    pub rpdo_to_applied: cmor_realtime::Percentiles,
}

/// A finished run.
#[derive(Debug, Clone, Serialize)]
pub struct RunOutcome {
    /// The run's name (the scenario's, with its sweep values).
    pub scenario: String,
    /// The scenario file.
    pub source: String,
    /// The law it ran with.
    pub law: String,
    /// Its seed.
    pub seed: u64,
    /// The control period.
    pub control_period_s: f64,
    /// The scenario's run time.
    pub duration_s: f64,
    /// Simulated time actually run (shorter when the run diverged).
    pub simulated_s: f64,
    /// What it measured.
    pub metrics: Metrics,
    /// The assertions' verdicts.
    pub verdicts: Vec<Verdict>,
    /// Every verdict passed.
    pub passed: bool,
    /// Stopped early by a signal: neither passed nor failed on its merits.
    pub interrupted: bool,
    /// Real-time runs: each core's timing figures.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub timing: Option<RealTimeFigures>,
    /// One sample per cycle, when asked for ([`RunOptions::keep_samples`]).
    #[serde(skip)]
    pub samples: Vec<Sample>,
    /// What the controller's start-up wrote to each node and the node confirmed (node id,
    /// object, value), where the run had the controller in process: the DCFs' values.
    #[serde(skip)]
    pub configured: Vec<(NodeId, ObjectAddress, cmor_protocol::dcf::ParameterValue)>,
}

/// Why a run could not start or go on. (Each variant's fields are what its message says.)
#[derive(Debug, thiserror::Error)]
#[allow(missing_docs)]
pub enum RunError {
    #[error("{scenario}: controller configuration")]
    Controller { scenario: String, source: cmor_config_file::ConfigError },
    #[error("{scenario}: emulator configuration")]
    Emulator { scenario: String, source: cmor_drive_emulator::EmulatorConfigError },
    #[error("{scenario}: {source}")]
    Scenario { scenario: String, source: cmor_scenario::ConfigError },
    #[error("{scenario}: {source}")]
    Ethercat { scenario: String, source: cmor_controller::EthercatError },
    #[error("{scenario}: cycle at {at:?} did not settle within {MAX_ROUNDS_PER_CYCLE} delivery rounds")]
    CycleDidNotSettle { scenario: String, at: Duration },
    #[error(
        "{scenario}: faults[{index}] ({kind}) is a bus event, which only the lockstep runner applies, \
         or the fault-gateway program between two SocketCAN buses (harness run --bus … --emulator-bus …)"
    )]
    BusFaultNeedsLockstep { scenario: String, index: usize, kind: &'static str },
    #[error(
        "{scenario}: faults[{index}] (process_crash) runs in lockstep; over SocketCAN only the drive \
         emulator's crash runs (the harness measures by the controller's telemetry), not in --realtime"
    )]
    ProcessCrashNeedsLockstep { scenario: String, index: usize },
    #[error(
        "{scenario}: faults[{index}] ({kind}) is a CAN fault; a run over EtherCAT ([bus] kind = \"ethercat\") \
         takes the segment's faults (an EtherCAT cable break, frame loss, a SubDevice leaving OP) instead"
    )]
    FaultNeedsCan { scenario: String, index: usize, kind: &'static str },
    #[error(
        "{scenario}: [hardware] drive_profile = \"{profile}\" is a CANopen drive; the EtherCAT segment's drives \
         are the CMo-R's (drive_profile = \"cmor\")"
    )]
    DriveProfileNeedsCan { scenario: String, profile: String },
    #[error(
        "{scenario}: [bus] kind = \"ethercat\" runs in lockstep, with --realtime and with --ethercat (the two \
         programs over veth); the programs over SocketCAN (--bus) and socketcand carry CANopen"
    )]
    EthercatNeedsInProcess { scenario: String },
    #[error(
        "{scenario}: --ethercat runs the two programs over EtherCAT: the scenario needs [bus] kind = \"ethercat\" \
         (its bus is CANopen: run it with --bus for the programs over SocketCAN)"
    )]
    NeedsEthercat { scenario: String },
    #[error("{scenario}: could not start the {what} thread")]
    NoThread { scenario: String, what: &'static str },
}

/// Refuse a scenario with `process_crash` events in a runner that does not apply them.
pub fn refuse_process_crashes(variant: &ScenarioVariant) -> Result<(), RunError> {
    match variant.scenario.faults.iter().enumerate().find(|(_, f)| f.crashed_program().is_some()) {
        Some((index, _)) => Err(RunError::ProcessCrashNeedsLockstep { scenario: variant.name.clone(), index }),
        None => Ok(()),
    }
}

/// Refuse a scenario on EtherCAT in a runner that carries CANopen only.
pub fn refuse_ethercat(variant: &ScenarioVariant) -> Result<(), RunError> {
    match variant.scenario.bus.kind {
        cmor_bus::Fieldbus::Ethercat => Err(RunError::EthercatNeedsInProcess { scenario: variant.name.clone() }),
        cmor_bus::Fieldbus::Canopen => Ok(()),
    }
}

/// Refuse a scenario with bus events in a runner that cannot apply them.
pub fn refuse_bus_faults(variant: &ScenarioVariant) -> Result<(), RunError> {
    match variant.scenario.faults.iter().enumerate().find(|(_, f)| f.is_bus()) {
        Some((index, fault)) => {
            Err(RunError::BusFaultNeedsLockstep { scenario: variant.name.clone(), index, kind: fault.name() })
        }
        None => Ok(()),
    }
}

/// The two cores a scenario describes, as every runner starts them.
pub fn cores(variant: &ScenarioVariant) -> Result<(Controller, Emulator), RunError> {
    let scenario = &variant.scenario;
    let name = || variant.name.clone();
    let mut controller = Controller::new(scenario.controller_config())
        .map_err(|source| RunError::Controller { scenario: name(), source })?;
    controller.set_object_names(crate::dcf_record::object_names(scenario, controller.network()));
    let config = scenario.emulator_config().map_err(|source| RunError::Scenario { scenario: name(), source })?;
    let emulator = Emulator::new(config).map_err(|source| RunError::Emulator { scenario: name(), source })?;
    Ok((controller, emulator))
}
