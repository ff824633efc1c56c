//! Reference trajectories the wheels can follow: a circle of radius R at speed v and a
//! straight line driven back and forth, both produced from `(v_d, ω_d)` through eq. 12.
//!
//! The paper steps the speed from 0 to v and reverses from +v to −v instantly; no drive with an
//! acceleration limit can follow that. Here starts are raised-cosine ramps and reversals are
//! half-cosine speed profiles, both with peak acceleration `max_accel_m_s2`.

use cmor_config_file::ConfigError;
use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use crate::pose::{BodyTwist, Pose};

/// What to track.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum TrajectoryShape {
    /// A circle through the start point, counter-clockwise unless `clockwise`.
    Circle {
        /// The circle's radius.
        radius_m: f64,
        /// Speed along it.
        speed_m_s: f64,
        /// Clockwise instead.
        #[serde(default)]
        clockwise: bool,
        /// Heading at the start point.
        #[serde(default)]
        start_heading_deg: f64,
    },
    /// Forward `length_m` along `heading_deg`, back in reverse, and again, for as long as
    /// the run lasts. The heading never turns: the robot drives backwards on return legs.
    /// A negative speed starts with the reverse leg.
    Line {
        /// The line's direction.
        heading_deg: f64,
        /// Speed along it.
        speed_m_s: f64,
        /// Length of a leg.
        length_m: f64,
    },
}

/// Unknown keys are rejected by the flattened shape (serde cannot deny them on both).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryConfig {
    /// The path and its speed.
    #[serde(flatten)]
    pub shape: TrajectoryShape,
    /// Where it starts, along the plane's x.
    #[serde(default)]
    pub start_x_m: f64,
    /// Where it starts, along the plane's y.
    #[serde(default)]
    pub start_y_m: f64,
    /// Peak longitudinal acceleration of the reference.
    #[serde(default = "TrajectoryConfig::default_max_accel_m_s2")]
    pub max_accel_m_s2: f64,
}

impl TrajectoryConfig {
    fn default_max_accel_m_s2() -> f64 {
        1.0
    }

    /// The reference pose at t = 0.
    pub fn start_pose(&self) -> Pose {
        let heading_deg = match self.shape {
            TrajectoryShape::Circle { start_heading_deg, .. } => start_heading_deg,
            TrajectoryShape::Line { heading_deg, .. } => heading_deg,
        };
        Pose::new(self.start_x_m, self.start_y_m, heading_deg.to_radians())
    }

    /// Cruise speed, signed (a line may start in reverse).
    pub fn speed_m_s(&self) -> f64 {
        match self.shape {
            TrajectoryShape::Circle { speed_m_s, .. } | TrajectoryShape::Line { speed_m_s, .. } => speed_m_s,
        }
    }

    fn cruise_speed_m_s(&self) -> f64 {
        self.speed_m_s().abs()
    }

    /// Duration of the start ramp from standstill to cruise speed.
    fn ramp_s(&self) -> f64 {
        self.cruise_speed_m_s() * PI / (2.0 * self.max_accel_m_s2)
    }

    /// Duration of a reversal from +v to −v.
    fn reversal_s(&self) -> f64 {
        self.cruise_speed_m_s() * PI / self.max_accel_m_s2
    }

    /// Reference body velocity `(v_d, ω_d)` at trajectory time `t_s`.
    pub fn twist_at(&self, t_s: f64) -> BodyTwist {
        let v = self.cruise_speed_m_s();
        let direction = self.speed_m_s().signum();
        let ramp_s = self.ramp_s();
        let ramped = |t_s: f64| {
            if t_s < ramp_s { 0.5 * v * (1.0 - (PI * t_s / ramp_s).cos()) } else { v }
        };
        match self.shape {
            TrajectoryShape::Circle { radius_m, clockwise, .. } => {
                let speed = ramped(t_s.max(0.0));
                let turn = if clockwise { -1.0 } else { 1.0 };
                BodyTwist { speed_m_s: speed, yaw_rate_rad_s: turn * speed / radius_m }
            }
            TrajectoryShape::Line { length_m, .. } => {
                let reversal_s = self.reversal_s();
                let overshoot_m = v * reversal_s / PI;
                let first_cruise_s = (length_m - overshoot_m - 0.5 * v * ramp_s) / v;
                let cruise_s = (length_m - 2.0 * overshoot_m) / v;
                let since_first_reversal_s = t_s - ramp_s - first_cruise_s;
                let speed = if since_first_reversal_s < 0.0 {
                    ramped(t_s.max(0.0))
                } else {
                    let phase = since_first_reversal_s.rem_euclid(2.0 * (reversal_s + cruise_s));
                    if phase < reversal_s {
                        v * (PI * phase / reversal_s).cos()
                    } else if phase < reversal_s + cruise_s {
                        -v
                    } else if phase < 2.0 * reversal_s + cruise_s {
                        -v * (PI * (phase - reversal_s - cruise_s) / reversal_s).cos()
                    } else {
                        v
                    }
                };
                BodyTwist { speed_m_s: direction * speed, yaw_rate_rad_s: 0.0 }
            }
        }
    }

    /// Checks against the robot's limits; errors name the offending key.
    pub fn validate(
        &self,
        limits: &crate::config::RobotLimits,
        model: &crate::config::RobotModel,
    ) -> Result<(), ConfigError> {
        let v = self.cruise_speed_m_s();
        let reverse_allowed = matches!(self.shape, TrajectoryShape::Line { .. });
        if !(v > 0.0 && v.is_finite()) || (self.speed_m_s() < 0.0 && !reverse_allowed) {
            let need = if reverse_allowed { "non-zero" } else { "> 0" };
            return Err(ConfigError::new("speed_m_s", format!("{} must be {need}", self.speed_m_s())));
        }
        if v > limits.max_speed_m_s {
            return Err(ConfigError::new(
                "speed_m_s",
                format!("{v} m/s exceeds the robot's {} m/s", limits.max_speed_m_s),
            ));
        }
        if !(self.max_accel_m_s2 > 0.0 && self.max_accel_m_s2.is_finite()) {
            return Err(ConfigError::new("max_accel_m_s2", format!("{} must be > 0", self.max_accel_m_s2)));
        }
        let wheel_accel_m_s2 = limits.max_wheel_accel_rad_s2 * model.wheel_radius_m;
        if self.max_accel_m_s2 > wheel_accel_m_s2 {
            return Err(ConfigError::new(
                "max_accel_m_s2",
                format!("{} m/s² exceeds what the wheels give ({wheel_accel_m_s2} m/s²)", self.max_accel_m_s2),
            ));
        }
        let peak_wheel_m_s = match self.shape {
            TrajectoryShape::Circle { radius_m, .. } => {
                if !(radius_m >= limits.min_turn_radius_m) {
                    return Err(ConfigError::new(
                        "radius_m",
                        format!("{radius_m} m is below the robot's minimum turn radius {} m", limits.min_turn_radius_m),
                    ));
                }
                v * (1.0 + model.half_track_m / radius_m)
            }
            TrajectoryShape::Line { length_m, .. } => {
                let needed_m = 2.0 * v * self.reversal_s() / PI + 0.5 * v * self.ramp_s();
                if !(length_m >= needed_m) {
                    return Err(ConfigError::new(
                        "length_m",
                        format!(
                            "{length_m} m is too short to reach {v} m/s and reverse smoothly (needs ≥ {needed_m:.3} m)"
                        ),
                    ));
                }
                v
            }
        };
        let peak_wheel_rad_s = peak_wheel_m_s / model.wheel_radius_m;
        if peak_wheel_rad_s > limits.max_wheel_speed_rad_s {
            return Err(ConfigError::new(
                "speed_m_s",
                format!(
                    "needs {peak_wheel_rad_s:.1} rad/s at the outer wheels, above the limit {} rad/s",
                    limits.max_wheel_speed_rad_s
                ),
            ));
        }
        Ok(())
    }
}

/// The reference state at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, serde::Deserialize)]
pub struct ReferenceState {
    /// Where the reference is.
    pub pose: Pose,
    /// How it moves there (the feed-forward).
    pub twist: BodyTwist,
}

/// Integrates eq. 12 step by step from the start pose.
///
/// The feed-forward of a cycle is the twist the reference moves on until the next cycle: the
/// twist at the middle of that period, the same one [`ReferenceGenerator::advance_to`]
/// integrates. Taking it at the cycle's own instant instead would start every run with
/// `twist_at(0) = 0` while the reference already moves, leaving the robot `v·T` behind from the
/// first cycle (issue 17).
#[derive(Debug, Clone)]
pub struct ReferenceGenerator {
    config: TrajectoryConfig,
    icr_offset_m: f64,
    /// Half the control period: how far ahead of a cycle its feed-forward is taken.
    feed_forward_lead_s: f64,
    t_s: f64,
    state: ReferenceState,
}

impl ReferenceGenerator {
    /// The reference of `config` for a robot whose ICR is `icr_offset_m` ahead, at its start,
    /// for a controller running every `period`.
    pub fn new(config: TrajectoryConfig, icr_offset_m: f64, period: std::time::Duration) -> Self {
        let feed_forward_lead_s = 0.5 * period.as_secs_f64();
        let state = ReferenceState { pose: config.start_pose(), twist: config.twist_at(feed_forward_lead_s) };
        Self { config, icr_offset_m, feed_forward_lead_s, t_s: 0.0, state }
    }

    /// The reference now.
    pub fn state(&self) -> ReferenceState {
        self.state
    }

    /// Advance to trajectory time `t_s` (≥ the current time), holding the midpoint twist; the
    /// feed-forward is then the midpoint twist of the period ahead.
    pub fn advance_to(&mut self, t_s: f64) -> ReferenceState {
        let dt_s = t_s - self.t_s;
        if dt_s > 0.0 {
            let mid = self.config.twist_at(self.t_s + 0.5 * dt_s);
            self.state.pose = self.state.pose.advanced(mid, self.icr_offset_m, dt_s);
            self.t_s = t_s;
        }
        self.state.twist = self.config.twist_at(self.t_s + self.feed_forward_lead_s);
        self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{RobotLimits, RobotModel};

    fn line() -> TrajectoryConfig {
        TrajectoryConfig {
            shape: TrajectoryShape::Line { heading_deg: 45.0, speed_m_s: 0.5, length_m: 2.0 },
            start_x_m: 0.0,
            start_y_m: 0.0,
            max_accel_m_s2: 1.0,
        }
    }

    /// A counter-clockwise circle of `radius_m` at 1 m/s from the origin.
    fn circle(radius_m: f64) -> TrajectoryConfig {
        TrajectoryConfig {
            shape: TrajectoryShape::Circle { radius_m, speed_m_s: 1.0, clockwise: false, start_heading_deg: 0.0 },
            start_x_m: 0.0,
            start_y_m: 0.0,
            max_accel_m_s2: 1.0,
        }
    }

    #[test]
    fn line_goes_back_and_forth_between_its_ends_without_exceeding_the_acceleration() {
        let config = line();
        config.validate(&RobotLimits::default(), &RobotModel::default()).unwrap();
        let mut generator = ReferenceGenerator::new(config, 0.0107, std::time::Duration::from_millis(1));
        let dt = 0.001;
        let (mut min_s, mut max_s) = (f64::MAX, f64::MIN);
        let mut previous = 0.0;
        let mut peak_accel: f64 = 0.0;
        for k in 1..=30_000 {
            let state = generator.advance_to(k as f64 * dt);
            let along = state.pose.x_m.hypot(state.pose.y_m) * state.pose.x_m.signum();
            min_s = min_s.min(along);
            max_s = max_s.max(along);
            peak_accel = peak_accel.max((state.twist.speed_m_s - previous).abs() / dt);
            previous = state.twist.speed_m_s;
            assert!((state.pose.heading_rad - 45f64.to_radians()).abs() < 1e-12);
        }
        assert!(min_s > -1e-6 && (max_s - 2.0).abs() < 1e-3, "{min_s} {max_s}");
        assert!(peak_accel <= 1.0 + 1e-3, "{peak_accel}");
    }

    #[test]
    fn circle_returns_to_its_start_after_one_lap_at_cruise() {
        let config = circle(1.5);
        let mut generator = ReferenceGenerator::new(config, 0.0107, std::time::Duration::from_millis(1));
        let dt = 0.001;
        let mut k = 0;
        let mut max_radius_error: f64 = 0.0;
        while k as f64 * dt < 20.0 {
            k += 1;
            let pose = generator.advance_to(k as f64 * dt).pose;
            // The shifted point starts at (b, 0) heading along x and runs on the circle of
            // radius R about (b, R); ramping v and ω together keeps the curvature exact.
            let shifted = pose.shifted(0.0107);
            let radius = ((shifted.x - 0.0107).powi(2) + (shifted.y - 1.5).powi(2)).sqrt();
            max_radius_error = max_radius_error.max((radius - 1.5).abs());
        }
        assert!(max_radius_error < 1e-9, "{max_radius_error}");
    }

    #[test]
    fn the_feed_forward_of_each_cycle_carries_the_robot_where_the_reference_goes() {
        let config = circle(1.5);
        let period = std::time::Duration::from_millis(5);
        let mut generator = ReferenceGenerator::new(config, 0.0107, period);
        // A robot that applies each cycle's feed-forward for one period, from the start pose.
        let mut robot = generator.state().pose;
        assert!(generator.state().twist.speed_m_s > 0.0, "the first cycle already moves");
        for k in 1..=400 {
            let feed_forward = generator.state().twist;
            robot = robot.advanced(feed_forward, 0.0107, period.as_secs_f64());
            let reference = generator.advance_to(k as f64 * period.as_secs_f64()).pose;
            let gap_m = (reference.x_m - robot.x_m).hypot(reference.y_m - robot.y_m);
            assert!(gap_m < 1e-12 && (reference.heading_rad - robot.heading_rad).abs() < 1e-12, "cycle {k}: {gap_m}");
        }
    }

    #[test]
    fn too_tight_a_circle_is_rejected_with_its_key() {
        let config = circle(0.2);
        let key = config.validate(&RobotLimits::default(), &RobotModel::default()).unwrap_err().key;
        assert_eq!(key, "radius_m");
    }
}
