//! From a body command to the drives' set-points: eq. 22 with the slip estimate, then the
//! wheels' speed and acceleration limits.

use serde::Serialize;

use crate::config::{RobotLimits, RobotModel};
use crate::pose::BodyTwist;

/// Set-points of the right and left wheel pairs (both wheels of a pair get the same).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, serde::Deserialize)]
pub struct WheelSetpoints {
    /// Both right wheels.
    pub right_rad_s: f64,
    /// Both left wheels.
    pub left_rad_s: f64,
}

/// Which limit shaped the set-points this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
pub struct Saturation {
    /// A wheel speed limit.
    pub speed: bool,
    /// The acceleration limit.
    pub accel: bool,
}

impl Saturation {
    /// Whether either limit acted.
    pub fn any(self) -> bool {
        self.speed || self.accel
    }
}

impl WheelSetpoints {
    /// Eq. 22 with each side's own slip: `φ̇_R = p_R (v + d ω) / r`, `φ̇_L = p_L (v − d ω) / r`
    /// (the paper's one `p̂` is `p_R = p_L = p̂`).
    pub fn from_body_per_side(command: BodyTwist, p_right: f64, p_left: f64, model: &RobotModel) -> Self {
        let d = model.half_track_m;
        Self {
            right_rad_s: p_right * (command.speed_m_s + d * command.yaw_rate_rad_s) / model.wheel_radius_m,
            left_rad_s: p_left * (command.speed_m_s - d * command.yaw_rate_rad_s) / model.wheel_radius_m,
        }
    }

    /// Within the speed limit (scaling both sides, so the path's curvature is kept) and within
    /// the acceleration limit from `previous` over `dt_s` (moving both sides along the same
    /// line in wheel space, so the change of curvature is kept too).
    pub fn limited(self, previous: Self, limits: &RobotLimits, dt_s: f64) -> (Self, Saturation) {
        let mut saturation = Saturation::default();
        let mut target = self;
        if !(target.right_rad_s.is_finite() && target.left_rad_s.is_finite()) {
            target = previous;
            saturation.speed = true;
        }
        let peak = target.right_rad_s.abs().max(target.left_rad_s.abs());
        if peak > limits.max_wheel_speed_rad_s {
            let scale = limits.max_wheel_speed_rad_s / peak;
            target.right_rad_s *= scale;
            target.left_rad_s *= scale;
            saturation.speed = true;
        }
        let max_change = limits.max_wheel_accel_rad_s2 * dt_s;
        let change =
            (target.right_rad_s - previous.right_rad_s).abs().max((target.left_rad_s - previous.left_rad_s).abs());
        if change > max_change {
            let fraction = max_change / change;
            target.right_rad_s = previous.right_rad_s + (target.right_rad_s - previous.right_rad_s) * fraction;
            target.left_rad_s = previous.left_rad_s + (target.left_rad_s - previous.left_rad_s) * fraction;
            saturation.accel = true;
        }
        (target, saturation)
    }

    /// The body command these set-points give with slip `p` on both sides (eq. 9).
    pub fn body_twist(self, p: f64, model: &RobotModel) -> BodyTwist {
        let (right, left) = (self.right_rad_s / p, self.left_rad_s / p);
        BodyTwist {
            speed_m_s: model.wheel_radius_m / 2.0 * (right + left),
            yaw_rate_rad_s: model.wheel_radius_m / (2.0 * model.half_track_m) * (right - left),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq22_inverts_eq9_for_the_estimated_slip() {
        let model = RobotModel::default();
        let command = BodyTwist { speed_m_s: 1.0, yaw_rate_rad_s: 0.5 };
        let setpoints = WheelSetpoints::from_body_per_side(command, 1.25, 1.25, &model);
        let back = setpoints.body_twist(1.25, &model);
        assert!((back.speed_m_s - 1.0).abs() < 1e-12 && (back.yaw_rate_rad_s - 0.5).abs() < 1e-12);
    }

    #[test]
    fn per_side_slip_scales_each_side_by_its_own_p() {
        let model = RobotModel::default();
        let command = BodyTwist { speed_m_s: 1.0, yaw_rate_rad_s: 0.5 };
        let nominal = WheelSetpoints::from_body_per_side(command, 1.0, 1.0, &model);
        let per_side = WheelSetpoints::from_body_per_side(command, 1.1, 0.9, &model);
        assert!((per_side.right_rad_s - 1.1 * nominal.right_rad_s).abs() < 1e-12);
        assert!((per_side.left_rad_s - 0.9 * nominal.left_rad_s).abs() < 1e-12);
    }

    #[test]
    fn speed_limit_keeps_the_curvature() {
        let model = RobotModel::default();
        let limits = RobotLimits::default();
        let wanted = WheelSetpoints { right_rad_s: 60.0, left_rad_s: 30.0 };
        let previous = WheelSetpoints { right_rad_s: 30.0, left_rad_s: 15.0 };
        let (got, saturation) = wanted.limited(previous, &limits, 0.001);
        assert!(saturation.speed && !saturation.accel);
        assert!((got.right_rad_s - 30.0).abs() < 1e-12 && (got.left_rad_s - 15.0).abs() < 1e-12);
        let curvature = |s: WheelSetpoints| {
            let t = s.body_twist(1.0, &model);
            t.yaw_rate_rad_s / t.speed_m_s
        };
        assert!((curvature(got) - curvature(wanted)).abs() < 1e-12);
    }

    #[test]
    fn acceleration_limit_bounds_the_change_per_cycle() {
        let limits = RobotLimits::default();
        let previous = WheelSetpoints { right_rad_s: 1.0, left_rad_s: 1.0 };
        let (got, saturation) = WheelSetpoints { right_rad_s: 11.0, left_rad_s: 6.0 }.limited(previous, &limits, 0.01);
        assert!(saturation.accel);
        assert!((got.right_rad_s - 1.5).abs() < 1e-12 && (got.left_rad_s - 1.25).abs() < 1e-12);
    }
}
