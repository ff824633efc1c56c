//! The pass/fail assertions of a scenario (`[assert]`): the limits a run's metrics must meet
//! and the reaction it must show. The runners judge them (the harness's verdicts).

use serde::{Deserialize, Serialize};

use cmor_config_file::ConfigError;

/// `[assert]`: each limit given is a verdict of its own; absent ones are not checked.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Assertions {
    /// Root-mean-square error of the true x against the reference's (world frame).
    pub max_rmse_x_m: Option<f64>,
    /// Root-mean-square error of the true y against the reference's (world frame).
    pub max_rmse_y_m: Option<f64>,
    /// Root-mean-square longitudinal error (eq. 11, robot frame).
    pub max_rmse_xe_m: Option<f64>,
    /// Root-mean-square lateral error (eq. 11, robot frame).
    pub max_rmse_ye_m: Option<f64>,
    /// Root-mean-square heading error.
    pub max_rmse_heading_rad: Option<f64>,
    /// Largest distance of the true position from the reference's.
    pub max_position_error_m: Option<f64>,
    /// Distance of the true position from the reference's at the end.
    pub max_final_position_error_m: Option<f64>,
    /// |Heading error| at the end.
    pub max_final_heading_error_rad: Option<f64>,
    /// |p̂ − p| / p at the end of the run.
    pub max_final_slip_error: Option<f64>,
    /// Cycles the paper law's guard near its singular set was active.
    pub max_guard_cycles: Option<u64>,
    /// Largest |wheel set-point| sent to a drive.
    pub max_peak_wheel_command_rad_s: Option<f64>,
    /// Physical plant: the holding margin never fell below this.
    pub min_holding_margin: Option<f64>,
    /// The supervisor's first reaction to the fault timeline. With `safe_stop` the built-in
    /// `tracked_without_safe_stop` is not given.
    pub reaction: Option<ExpectedReaction>,
    /// From the first fault's start to the supervisor's reaction.
    pub max_detection_s: Option<f64>,
    /// Path the robot travels after the safe stop.
    pub max_stop_distance_m: Option<f64>,
    /// How far it slides downhill once at rest after the safe stop.
    pub max_slide_m: Option<f64>,
    /// Whether the run ends in a safe stop (the built-in `tracked_without_safe_stop` is then
    /// not given).
    pub ends_in_safe_stop: Option<bool>,
    /// The robot at rest for good within this of the first fault, whoever stopped it (the
    /// drives, when the controller is gone).
    pub max_rest_s: Option<f64>,
    /// After degrading, the supervisor is back to tracking at the end.
    pub recovers: Option<bool>,
    /// Whether the robot bus carries the run as a real one could (no tracking cycle overran its
    /// period, no frame lost to a full transmit queue). Every lockstep run is judged on it, true
    /// unless a scenario floods its bus on purpose and says so with `false`.
    pub bus_fits: Option<bool>,
}

/// What the supervisor is to do about a scenario's faults.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, strum::IntoStaticStr)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum ExpectedReaction {
    /// A safe stop.
    SafeStop,
    /// Degraded tracking (on odometry alone).
    Degraded,
    /// Neither degrade nor stop: the fault is within what the controller rides out.
    None,
}

impl ExpectedReaction {
    /// The name as written, and as a run's metrics report the reaction.
    pub fn name(self) -> &'static str {
        self.into()
    }
}

impl Assertions {
    /// Every limit a number the measure can be held to.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let limits = [
            ("max_rmse_x_m", self.max_rmse_x_m),
            ("max_rmse_y_m", self.max_rmse_y_m),
            ("max_rmse_xe_m", self.max_rmse_xe_m),
            ("max_rmse_ye_m", self.max_rmse_ye_m),
            ("max_rmse_heading_rad", self.max_rmse_heading_rad),
            ("max_position_error_m", self.max_position_error_m),
            ("max_final_position_error_m", self.max_final_position_error_m),
            ("max_final_heading_error_rad", self.max_final_heading_error_rad),
            ("max_final_slip_error", self.max_final_slip_error),
            ("max_peak_wheel_command_rad_s", self.max_peak_wheel_command_rad_s),
            ("max_detection_s", self.max_detection_s),
            ("max_stop_distance_m", self.max_stop_distance_m),
            ("max_slide_m", self.max_slide_m),
            ("max_rest_s", self.max_rest_s),
        ];
        if let Some(limit) = self.min_holding_margin
            && !(limit <= 1.0 && limit.is_finite())
        {
            return Err(ConfigError::new("min_holding_margin", format!("{limit} is not a margin ≤ 1")));
        }
        for (key, limit) in limits {
            if let Some(limit) = limit
                && !(limit >= 0.0 && limit.is_finite())
            {
                return Err(ConfigError::new(key, format!("{limit} is not a limit ≥ 0")));
            }
        }
        Ok(())
    }
}
