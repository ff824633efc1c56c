//! A scenario as its file describes it: the robot, the plant, slip, sensors, the trajectory,
//! the controller and its gains, timing, seed, the bus, the fault timeline and the assertions a
//! run must meet; and the typed configurations of the controller, the emulator and the bus it
//! gives.

use std::collections::BTreeMap;
use std::time::Duration;

use cmor_controller::SupervisorConfig;
use cmor_controller::TrajectoryConfig;
use cmor_controller::{ControllerConfig, LawKind};
use cmor_controller::{LawConfig, NetworkConfig, RobotLimits, RobotModel};
use cmor_drive_emulator::EmulatorConfig;
use cmor_drive_emulator::ForceSensorConfig;
use cmor_drive_emulator::PlantModel;
use cmor_drive_emulator::PoseSensorConfig;
use cmor_drive_emulator::SlipSchedule;
use cmor_drive_emulator::{PlanePose, PlantGeometry};
use serde::{Deserialize, Serialize};

use cmor_bus::{BusConfig, BusFault};

use crate::assertions::Assertions;
use crate::fault::{Fault, LoopProgram};
use cmor_config_file::ConfigError;

/// A scenario as written in its file (before sweep expansion).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Names the run and its folder.
    pub name: String,
    /// What the scenario is for, for people.
    #[serde(default)]
    pub description: String,
    /// Run time.
    pub duration_s: f64,
    /// The control period = SYNC period.
    pub control_period_s: f64,
    /// Seeds every noise stream of the run: same seed, same results.
    #[serde(default)]
    pub seed: u64,
    /// The controller's model of the robot; also the plant's geometry unless `plant_geometry`.
    #[serde(default)]
    pub robot: RobotModel,
    /// What the controller may ask of the wheels.
    #[serde(default)]
    pub limits: RobotLimits,
    /// The plant behind the drives: ideal, lagged or physical.
    #[serde(default)]
    pub plant: PlantModel,
    /// The plant's true geometry, where it differs from the controller's model.
    pub plant_geometry: Option<PlantGeometry>,
    /// The kinematic plants' slip schedule (a physical plant's slip emerges).
    #[serde(default)]
    pub slip: SlipSchedule,
    /// The pose source: rate, latency, noise, jumps.
    #[serde(default)]
    pub pose_sensor: PoseSensorConfig,
    /// The magnet force sensors.
    #[serde(default)]
    pub force_sensor: ForceSensorConfig,
    /// `[gyro]`: the yaw-rate gyro's errors, where `[network.nodes]` has a gyro.
    #[serde(default)]
    pub gyro: cmor_drive_emulator::GyroConfig,
    /// The reference the robot tracks.
    pub trajectory: TrajectoryConfig,
    /// The robot's true start relative to the reference's start, in the plane's frame.
    #[serde(default)]
    pub start_offset: StartOffset,
    /// The law and its gains.
    #[serde(default)]
    pub controller: LawConfig,
    /// Heartbeat and start-up timing of the CANopen network.
    #[serde(default)]
    pub network: NetworkConfig,
    /// The controller's safety supervisor (see `controller/src/supervisor.rs`).
    #[serde(default)]
    pub supervisor: SupervisorConfig,
    /// The robot bus a real bench would have: its bitrate, for the bus-load figures.
    #[serde(default)]
    pub bus: BusConfig,
    /// `[hardware]`: what the bench emulates, where it is not the CMo-R's own.
    #[serde(default)]
    pub hardware: Hardware,
    /// The fault timeline (`[[faults]]`; see [`crate::fault`]).
    #[serde(default)]
    pub faults: Vec<Fault>,
    /// `[[segment_faults]]`: the EtherCAT segment's faults (a cable break, frame loss or
    /// corruption, a SubDevice falling to SAFE-OP or refusing OP, a watchdog expiry, a silent
    /// mailbox), for a run over EtherCAT (`[bus] kind = "ethercat"`).
    #[serde(default)]
    pub segment_faults: Vec<cmor_drive_emulator::SegmentFault>,
    /// How the run is measured.
    #[serde(default)]
    pub metrics: MetricsConfig,
    /// What the run must show.
    #[serde(default, rename = "assert")]
    pub assertions: Assertions,
    /// Dotted key → list of values; each combination is one run.
    #[serde(default)]
    pub sweep: BTreeMap<String, toml::Value>,
    /// Random variations of each sweep combination.
    pub monte_carlo: Option<MonteCarlo>,
}

/// `[monte_carlo]`: `runs` variations of the scenario (of each sweep combination), run k with
/// seed `seed_from + k` and each `ranges` key drawn uniformly from its `[low, high]` with that
/// seed, e.g. `"faults[0].start_s" = [4.0, 6.0]`, `"plant.friction.mu" = [0.4, 0.6]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MonteCarlo {
    /// Variations of each sweep combination.
    pub runs: u32,
    /// The scenario's seed when absent.
    pub seed_from: Option<u64>,
    /// Dotted key → the range its value is drawn from.
    #[serde(default)]
    pub ranges: BTreeMap<String, [f64; 2]>,
}

/// `[hardware]`: the kind of hardware the emulator stands in for.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Hardware {
    /// The drive model every wheel has (`cmor`, `vendor-rpm`, `vendor-increments`); the
    /// controller is told about its drives in `[network.drives]`, and a mismatch is what a
    /// bench is for.
    pub drive_profile: cmor_protocol::drive_profile::DriveProfile,
}

/// Where the robot really starts against the reference's start.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct StartOffset {
    /// Along the plane's x.
    pub x_m: f64,
    /// Along the plane's y.
    pub y_m: f64,
    /// Heading.
    pub heading_rad: f64,
}

/// `[metrics]`: how a run is measured.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct MetricsConfig {
    /// Tracking time excluded from the error statistics (initial convergence).
    pub settle_s: f64,
    /// Position error at which a run is declared diverged and stopped.
    pub divergence_m: f64,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        Self { settle_s: 0.0, divergence_m: 2.0 }
    }
}

impl Scenario {
    /// `control_period_s` as a duration.
    pub fn control_period(&self) -> Duration {
        Duration::from_secs_f64(self.control_period_s)
    }

    /// The controller's configuration: what the robot would be given.
    pub fn controller_config(&self) -> ControllerConfig {
        ControllerConfig {
            model: self.robot,
            limits: self.limits,
            law: self.controller,
            network: self.network.clone(),
            period: self.control_period(),
            trajectory: self.trajectory,
            supervisor: self.supervisor,
        }
    }

    /// The plant with the timeline's plant events in it, and the slip schedule.
    fn plant_with_faults(&self) -> Result<(PlantModel, SlipSchedule), ConfigError> {
        let (mut plant, mut slip) = (self.plant.clone(), self.slip.clone());
        crate::plant_events::apply_to_plant(&self.faults, &mut plant, &mut slip)?;
        Ok((plant, slip))
    }

    /// The emulator's configuration: the plant with the timeline's plant events, the sensor and
    /// device events, the start pose.
    pub fn emulator_config(&self) -> Result<EmulatorConfig, ConfigError> {
        let start = self.trajectory.start_pose();
        let (plant, slip) = self.plant_with_faults()?;
        Ok(EmulatorConfig {
            geometry: self.plant_geometry.unwrap_or(PlantGeometry {
                wheel_radius_m: self.robot.wheel_radius_m,
                half_track_m: self.robot.half_track_m,
                icr_offset_m: self.robot.icr_offset_m,
            }),
            plant,
            slip,
            faults: self.faults.iter().filter_map(Fault::node_fault).collect(),
            pose_sensor: self.pose_sensor,
            force_sensor: self.force_sensor,
            gyro: self.gyro,
            initial_pose: PlanePose {
                x_m: start.x_m + self.start_offset.x_m,
                y_m: start.y_m + self.start_offset.y_m,
                heading_rad: start.heading_rad + self.start_offset.heading_rad,
            },
            sync_period: self.control_period(),
            seed: self.seed,
            drive_profile: self.hardware.drive_profile,
            // The emulated nodes answer on the ids the robot's network has.
            nodes: self.network.nodes,
            segment_faults: self.segment_faults.clone(),
            ..EmulatorConfig::default()
        })
    }

    /// When the first fault of the timeline starts, the segment's included.
    pub fn first_fault_s(&self) -> Option<f64> {
        let segment = self.segment_faults.iter().map(|f| f.start_s);
        crate::fault::first_start_s(&self.faults).into_iter().chain(segment).reduce(f64::min)
    }

    /// The timeline's robot-bus events, in their order, for the bus's fault layer.
    pub fn bus_faults(&self) -> Vec<BusFault> {
        self.faults.iter().filter_map(Fault::bus_fault).collect()
    }

    /// The timeline's `process_crash` events: when which program dies.
    pub fn crashes(&self) -> Vec<(f64, LoopProgram)> {
        self.faults.iter().filter_map(|f| Some((f.start_s(), f.crashed_program()?))).collect()
    }

    /// This scenario with another law.
    pub fn with_law(&self, law: LawKind) -> Self {
        let mut scenario = self.clone();
        scenario.controller.law = law;
        scenario
    }

    /// Semantic checks beyond the file's syntax; the error names the key.
    pub(crate) fn validate(&self) -> Result<(), ConfigError> {
        if !(self.duration_s > 0.0 && self.duration_s.is_finite()) {
            return Err(ConfigError::new("duration_s", format!("{} must be > 0", self.duration_s)));
        }
        if !(self.control_period_s > 0.0 && self.control_period_s <= 0.1) {
            return Err(ConfigError::new(
                "control_period_s",
                format!("{} s is outside (0, 0.1]", self.control_period_s),
            ));
        }
        self.controller_config().validate().map_err(|e| ConfigError::new(e.key, e.reason))?;
        cmor_drive_emulator::Emulator::new(self.emulator_config()?).map_err(|e| {
            let text = e.to_string();
            match text.split_once(": ") {
                Some((key, reason)) => ConfigError::new(key, reason),
                None => ConfigError::new("", text),
            }
        })?;
        self.bus.validate()?;
        let gyro_fault =
            self.faults.iter().position(|f| matches!(f, Fault::GyroStuck { .. } | Fault::GyroBiasStep { .. }));
        if let (Some(index), None) = (gyro_fault, self.network.nodes.gyro) {
            return Err(ConfigError::new(
                format!("faults[{index}].kind"),
                format!("{} needs a gyro on the robot ([network.nodes] gyro)", self.faults[index].name()),
            ));
        }
        if !self.segment_faults.is_empty() && self.bus.kind != cmor_bus::Fieldbus::Ethercat {
            return Err(ConfigError::new(
                "segment_faults",
                "faults of the EtherCAT segment need a run over EtherCAT ([bus] kind = \"ethercat\")",
            ));
        }
        self.assertions.validate().map_err(|e| ConfigError::new(format!("assert.{}", e.key), e.reason))?;
        Ok(())
    }
}
