//! The `drive-emulator` program's configuration file, `emulator.toml`: the hardware it stands in
//! for — the plant and its timelines, the sensors, the drives' own settings, the sensor and
//! device faults to inject, the start pose, the network's SYNC period and the seed. A bench
//! (the harness) writes it beside the `controller.toml` it gives the controller; nothing of a
//! test scenario is in it.
//!
//! ```toml
//! sync_period_s = 0.01
//! seed = 5
//! [plant]
//! model = "lagged"
//! time_constant_s = 0.02
//! [initial_pose]
//! x_m = 0.0
//! y_m = -1.5
//! heading_rad = 0.0
//! ```

use std::path::Path;
use std::time::Duration;

use cmor_config_file::{ConfigError, FileError};
use serde::{Deserialize, Serialize};

use crate::drive::DriveSettings;
use crate::force_sensor::ForceSensorConfig;
use crate::injection::NodeFault;
use crate::plant::{PlanePose, PlantGeometry};
use crate::plant_model::PlantModel;
use crate::pose_sensor::PoseSensorConfig;
use crate::slip::SlipSchedule;
use crate::{Emulator, EmulatorConfig};

/// The file's contents, key for key.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct EmulatorFile {
    /// The SYNC period the network runs at.
    pub sync_period_s: f64,
    /// Seeds every noise stream.
    #[serde(default)]
    pub seed: u64,
    /// Longest plant integration step; ticks further apart are sub-stepped.
    #[serde(default = "EmulatorFile::default_max_substep_s")]
    pub max_substep_s: f64,
    /// The kinematic plant's geometry.
    #[serde(default)]
    pub geometry: PlantGeometry,
    /// The plant behind the drives, with its timelines.
    #[serde(default)]
    pub plant: PlantModel,
    /// The kinematic plants' slip schedule.
    #[serde(default)]
    pub slip: SlipSchedule,
    /// The pose source.
    #[serde(default)]
    pub pose_sensor: PoseSensorConfig,
    /// The magnet force sensors.
    #[serde(default)]
    pub force_sensor: ForceSensorConfig,
    /// `[gyro]`: the yaw-rate gyro's errors (where `[network.nodes]` has a gyro).
    #[serde(default)]
    pub gyro: crate::gyro::GyroConfig,
    /// Where the robot starts.
    #[serde(default)]
    pub initial_pose: PlanePose,
    /// The drives' own settings.
    #[serde(default)]
    pub drive: DriveSettings,
    /// `[network]`: the node ids and the kind of drive.
    #[serde(default)]
    pub network: EmulatedNetwork,
    /// The sensor and device faults to inject.
    #[serde(default)]
    pub faults: Vec<NodeFault>,
    /// The faults on the EtherCAT segment (`drive-emulator --ethercat`).
    #[serde(default)]
    pub segment_faults: Vec<cmor_ethercat::segment_fault::SegmentFault>,
    /// `[ethercat]`: how the segment is built.
    #[serde(default)]
    pub ethercat: crate::ethercat_hardware::EthercatSettings,
}

/// `[network]`: which node id each emulated node answers on, and what kind of drive the
/// wheels have.
///
/// ```toml
/// [network]
/// drive_profile = "vendor-rpm"
/// [network.nodes]
/// drives = [5, 6, 7, 8]
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmulatedNetwork {
    /// The drive model of every wheel.
    pub drive_profile: cmor_protocol::drive_profile::DriveProfile,
    /// The node ids.
    pub nodes: cmor_protocol::network::NodeIds,
}

impl EmulatorFile {
    fn default_max_substep_s() -> f64 {
        EmulatorConfig::default().max_substep.as_secs_f64()
    }

    /// Read, parse and check a configuration file (`drive-emulator --config`): every number in
    /// its range (see `cmor_config_file::numeric_ranges`), then the emulator's own rules.
    pub fn load(path: &Path) -> Result<EmulatorConfig, FileError> {
        Self::from_text(&cmor_config_file::text::read(path)?, path)
    }

    /// [`load`](Self::load) of text already read; `path` names it in errors.
    pub fn from_text(text: &str, path: &Path) -> Result<EmulatorConfig, FileError> {
        let file: Self = cmor_config_file::parse(text, path)?;
        let config = file.config().map_err(|e| FileError::invalid(text, path, e))?;
        // The emulator's own checks, with their keys.
        Emulator::new(config.clone()).map_err(|e| {
            let message = e.to_string();
            let (key, reason) = message.split_once(": ").unwrap_or(("", &message));
            FileError::invalid(text, path, ConfigError::new(key, reason))
        })?;
        Ok(config)
    }

    /// The configuration this file describes.
    pub fn config(&self) -> Result<EmulatorConfig, ConfigError> {
        let period = |key: &str, seconds: f64| {
            if seconds > 0.0 && seconds <= 1.0 {
                Ok(Duration::from_secs_f64(seconds))
            } else {
                Err(ConfigError::new(key, format!("{seconds} s is outside (0, 1]")))
            }
        };
        Ok(EmulatorConfig {
            geometry: self.geometry,
            plant: self.plant.clone(),
            slip: self.slip.clone(),
            pose_sensor: self.pose_sensor,
            force_sensor: self.force_sensor,
            gyro: self.gyro,
            initial_pose: self.initial_pose,
            drive: self.drive,
            drive_profile: self.network.drive_profile,
            nodes: self.network.nodes,
            sync_period: period("sync_period_s", self.sync_period_s)?,
            seed: self.seed,
            max_substep: period("max_substep_s", self.max_substep_s)?,
            faults: self.faults.clone(),
            segment_faults: self.segment_faults.clone(),
            ethercat: self.ethercat,
        })
    }

    /// The file that describes `config` (what a bench writes for the program).
    pub fn from_config(config: &EmulatorConfig) -> Self {
        Self {
            sync_period_s: config.sync_period.as_secs_f64(),
            seed: config.seed,
            max_substep_s: config.max_substep.as_secs_f64(),
            geometry: config.geometry,
            plant: config.plant.clone(),
            slip: config.slip.clone(),
            pose_sensor: config.pose_sensor,
            force_sensor: config.force_sensor,
            gyro: config.gyro,
            initial_pose: config.initial_pose,
            drive: config.drive,
            network: EmulatedNetwork { drive_profile: config.drive_profile, nodes: config.nodes },
            faults: config.faults.clone(),
            segment_faults: config.segment_faults.clone(),
            ethercat: config.ethercat,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::injection::NodeFaultKind;
    use crate::physics::schedule::WheelSet;

    fn physical_config() -> EmulatorConfig {
        EmulatorConfig {
            plant: PlantModel::Physical(Box::default()),
            initial_pose: PlanePose { x_m: 0.5, y_m: -1.5, heading_rad: 0.25 },
            sync_period: Duration::from_millis(1),
            seed: 7,
            faults: vec![
                NodeFault {
                    start_s: 5.0,
                    end_s: Some(6.5),
                    kind: NodeFaultKind::DriveFault { wheels: WheelSet::FrontLeft, error_code: 0x2310 },
                },
                NodeFault {
                    start_s: 2.0,
                    end_s: None,
                    kind: NodeFaultKind::PoseLatency { latency_s: 0.2, ramp_s: 1.0 },
                },
                NodeFault { start_s: 3.0, end_s: Some(4.0), kind: NodeFaultKind::PoseFreeze {} },
            ],
            ..EmulatorConfig::default()
        }
    }

    #[test]
    fn a_configuration_written_and_read_back_is_the_same_configuration() {
        for config in [EmulatorConfig::default(), physical_config()] {
            let text = toml::to_string(&EmulatorFile::from_config(&config)).unwrap();
            let read = EmulatorFile::from_text(&text, Path::new("emulator.toml")).unwrap();
            assert_eq!(read, config, "{text}");
        }
    }

    #[test]
    fn an_unknown_key_or_fault_field_is_refused_with_the_file() {
        let base = "sync_period_s = 0.01\n";
        let unknown = EmulatorFile::from_text(&format!("{base}speed = 3\n"), Path::new("e.toml")).unwrap_err();
        assert!(unknown.to_string().contains("e.toml") && unknown.to_string().contains("speed"), "{unknown}");
        let fault = format!("{base}[[faults]]\nstart_s = 1.0\n[faults.what]\nkind = \"pose_freeze\"\nsigma_m = 0.1\n");
        let error = EmulatorFile::from_text(&fault, Path::new("e.toml")).unwrap_err().to_string();
        assert!(error.contains("sigma_m"), "{error}");
    }

    #[test]
    fn a_segment_fault_is_read_by_kind_and_one_outside_the_segment_is_refused_with_its_index() {
        let fault = |after: u32| {
            format!(
                "sync_period_s = 0.001\n[[segment_faults]]\nstart_s = 1.0\n[segment_faults.what]\n\
                 kind = \"cable_break\"\nafter = {after}\n"
            )
        };
        let config = EmulatorFile::from_text(&fault(3), Path::new("e.toml")).unwrap();
        assert_eq!(
            config.segment_faults[0].kind,
            cmor_ethercat::segment_fault::SegmentFaultKind::CableBreak { after: 3 }
        );
        let error = EmulatorFile::from_text(&fault(8), Path::new("e.toml")).unwrap_err().to_string();
        assert!(error.contains("segment_faults[0]") && error.contains("after = 8"), "{error}");
    }

    #[test]
    fn an_out_of_range_value_names_its_line_and_key() {
        let text = "sync_period_s = 0.01\n[pose_sensor]\nrate_hz = nan\n";
        let error = EmulatorFile::from_text(text, Path::new("e.toml")).unwrap_err();
        let FileError::Invalid { line, key, .. } = &error else { panic!("{error}") };
        assert_eq!((*line, key.as_str()), (Some(3), "pose_sensor.rate_hz"), "{error}");
        let slow = EmulatorFile::from_text("sync_period_s = 5.0\n", Path::new("e.toml")).unwrap_err();
        assert!(slow.to_string().contains("sync_period_s"), "{slow}");
    }
}
