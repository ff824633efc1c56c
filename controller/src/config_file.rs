//! The `controller` program's configuration file: the robot, its limits, the law, the network
//! and the mission — what a robot would be given, nothing of a test scenario.
//!
//! ```toml
//! control_period_s = 0.01
//! [controller]
//! law = "shifted"
//! [trajectory]
//! kind = "circle"
//! radius_m = 1.5
//! speed_m_s = 1.0
//! ```

use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::ControllerConfig;
use crate::config::{LawConfig, NetworkConfig, RobotLimits, RobotModel};
use crate::supervisor::SupervisorConfig;
use crate::trajectory::TrajectoryConfig;
use cmor_config_file::text::TextFileError;
use cmor_config_file::{ConfigError, FileError};
use cmor_protocol::eds_names::ObjectNames;

/// The file's contents, key for key (the same sections, with the same defaults, as a scenario).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerFile {
    /// Control period = SYNC period.
    pub control_period_s: f64,
    /// `[robot]`.
    #[serde(default)]
    pub robot: RobotModel,
    /// `[limits]`.
    #[serde(default)]
    pub limits: RobotLimits,
    /// `[controller]`.
    #[serde(default)]
    pub controller: LawConfig,
    /// `[network]`.
    #[serde(default)]
    pub network: NetworkConfig,
    /// `[trajectory]`.
    pub trajectory: TrajectoryConfig,
    /// `[supervisor]`.
    #[serde(default)]
    pub supervisor: SupervisorConfig,
    /// `[eds]`: each role's EDS file, for the DCF files the program writes after start-up.
    #[serde(default, skip_serializing_if = "EdsFiles::is_empty")]
    pub eds: EdsFiles,
}

/// `[eds]`: the EDS file of each kind of node, relative to the configuration file's folder:
/// what a DCF (`controller --dcf-dir`) is made from.
///
/// ```toml
/// [eds]
/// drives = "vendor-rpm-drive.eds"
/// force_sensors = "cmor-force-sensor.eds"
/// pose_source = "cmor-pose-source.eds"
/// ```
#[derive(Debug, Clone, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct EdsFiles {
    /// The four drives'.
    pub drives: Option<std::path::PathBuf>,
    /// The force sensors'.
    pub force_sensors: Option<std::path::PathBuf>,
    /// The pose source's.
    pub pose_source: Option<std::path::PathBuf>,
    /// The gyro's, where the robot has one.
    pub gyro: Option<std::path::PathBuf>,
}

impl EdsFiles {
    /// None given.
    pub fn is_empty(&self) -> bool {
        self.drives.is_none() && self.force_sensors.is_none() && self.pose_source.is_none() && self.gyro.is_none()
    }

    /// The EDS file of a node of `role`, resolved against the folder of `config_file`.
    pub fn of(&self, role: cmor_protocol::network::Role, config_file: &std::path::Path) -> Option<std::path::PathBuf> {
        use cmor_protocol::network::Role;
        let path = match role {
            Role::Drive(_) => self.drives.as_ref(),
            Role::ForceSensor(_) => self.force_sensors.as_ref(),
            Role::PoseSource => self.pose_source.as_ref(),
            Role::Gyro => self.gyro.as_ref(),
            Role::Controller => None,
        }?;
        Some(config_file.parent().map_or_else(|| path.clone(), |folder| folder.join(path)))
    }
}

impl EdsFiles {
    /// Each node's entry names from its role's EDS file (resolved against `config_file`'s
    /// folder); nodes of a role without a file have none. An EDS that cannot be read is an
    /// error naming it.
    pub fn object_names(
        &self,
        config_file: &std::path::Path,
        network: &cmor_protocol::network::RobotNetwork,
    ) -> Result<std::collections::BTreeMap<cmor_protocol::cia301::NodeId, ObjectNames>, TextFileError> {
        let mut texts: std::collections::BTreeMap<std::path::PathBuf, ObjectNames> = Default::default();
        let mut names = std::collections::BTreeMap::new();
        for (node, role) in network.ids().all() {
            let Some(path) = self.of(role, config_file) else { continue };
            if !texts.contains_key(&path) {
                let text = cmor_config_file::text::read(&path)?;
                texts.insert(path.clone(), ObjectNames::from_eds(&text));
            }
            names.insert(node, texts[&path].clone());
        }
        Ok(names)
    }
}

impl ControllerFile {
    /// Read, parse and check a configuration file (`controller --config`): every number in its
    /// range (see `cmor_config_file::numeric_ranges`), then the configuration's own rules.
    pub fn load(path: &std::path::Path) -> Result<ControllerConfig, FileError> {
        Self::from_text(&cmor_config_file::text::read(path)?, path)
    }

    /// The file's `[eds]` table (after [`load`](Self::load) has checked the rest).
    pub fn load_eds_files(path: &std::path::Path) -> Result<EdsFiles, FileError> {
        let text = cmor_config_file::text::read(path)?;
        let file: Self = cmor_config_file::parse(&text, path)?;
        Ok(file.eds)
    }

    /// [`load`](Self::load) of text already read; `path` names it in errors.
    pub fn from_text(text: &str, path: &std::path::Path) -> Result<ControllerConfig, FileError> {
        let file: Self = cmor_config_file::parse(text, path)?;
        file.config().map_err(|e| FileError::invalid(text, path, e))
    }

    /// The configuration this file describes, checked.
    pub fn config(&self) -> Result<ControllerConfig, ConfigError> {
        if !(self.control_period_s > 0.0 && self.control_period_s <= 0.1) {
            return Err(ConfigError {
                key: "control_period_s".into(),
                reason: format!("{} s is outside (0, 0.1]", self.control_period_s),
            });
        }
        let config = ControllerConfig {
            model: self.robot,
            limits: self.limits,
            law: self.controller,
            network: self.network.clone(),
            period: Duration::from_secs_f64(self.control_period_s),
            trajectory: self.trajectory,
            supervisor: self.supervisor,
        };
        config.validate()?;
        Ok(config)
    }

    /// The file that describes `config` (what a bench writes for the program).
    pub fn from_config(config: &ControllerConfig) -> Self {
        Self {
            control_period_s: config.period.as_secs_f64(),
            robot: config.model,
            limits: config.limits,
            controller: config.law,
            network: config.network.clone(),
            trajectory: config.trajectory,
            supervisor: config.supervisor,
            eds: EdsFiles::default(),
        }
    }
}
