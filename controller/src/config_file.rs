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
use cmor_config_file::{ConfigError, FileError};

/// The file's contents, key for key (the same sections, with the same defaults, as a scenario).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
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
}

impl ControllerFile {
    /// Read, parse and check a configuration file (`controller --config`): every number in its
    /// range (see `cmor_config_file::numeric_ranges`), then the configuration's own rules.
    pub fn load(path: &std::path::Path) -> Result<ControllerConfig, FileError> {
        Self::from_text(&cmor_config_file::text::read(path)?, path)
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
            network: self.network,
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
            network: config.network,
            trajectory: config.trajectory,
            supervisor: config.supervisor,
        }
    }
}
