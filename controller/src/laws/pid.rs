//! The kinematic PID baseline (paper eq. 10, with the error assignment the paper leaves out):
//!
//! `v = v_d + PID_l(Xe)`, `ω = ω_d + PID_a(θe + c·sign(v_d)·Ye)`, slip ignored (p̂ ≡ 1).
//!
//! `sign(v_d)` makes the lateral term change sign when driving in reverse; with a fixed `+c`
//! the loop diverges on the return legs of a back-and-forth line. Integrals are clamped
//! (anti-windup); derivatives are backward differences of the error.

use super::{LawInput, LawOutput};
use crate::config::PidGains;
use crate::pose::TrackingError;

#[derive(Debug, Clone, Copy, Default)]
struct PidTerm {
    integral: f64,
    previous: Option<f64>,
}

impl PidTerm {
    fn update(&mut self, error: f64, kp: f64, ki: f64, kd: f64, limit: f64, dt_s: f64) -> f64 {
        self.integral = (self.integral + error * dt_s).clamp(-limit, limit);
        let derivative = match self.previous {
            Some(previous) if dt_s > 0.0 => (error - previous) / dt_s,
            _ => 0.0,
        };
        self.previous = Some(error);
        kp * error + ki * self.integral + kd * derivative
    }
}

/// The PID baseline with its integrators.
#[derive(Debug, Clone)]
pub struct PidLaw {
    gains: PidGains,
    linear: PidTerm,
    angular: PidTerm,
}

impl PidLaw {
    /// The baseline with `gains`, integrators at zero.
    pub fn new(gains: PidGains) -> Self {
        Self { gains, linear: PidTerm::default(), angular: PidTerm::default() }
    }

    /// One cycle's command.
    pub fn compute(&mut self, input: &LawInput) -> LawOutput {
        let g = self.gains;
        let error = TrackingError::between(&input.estimate, &input.reference.pose);
        let v_d = input.reference.twist.speed_m_s;
        let direction = if !g.lateral_sign_follows_direction || v_d > 0.0 {
            1.0
        } else if v_d < 0.0 {
            -1.0
        } else {
            0.0
        };
        let angular_error = error.heading_rad + g.lateral_weight_rad_per_m * direction * error.lateral_m;
        let dt = input.dt_s;
        let v =
            v_d + self.linear.update(error.longitudinal_m, g.kp_linear, g.ki_linear, g.kd_linear, g.integral_limit, dt);
        let w = input.reference.twist.yaw_rate_rad_s
            + self.angular.update(angular_error, g.kp_angular, g.ki_angular, g.kd_angular, g.integral_limit, dt);
        LawOutput::plain(v, w, error)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::{BodyTwist, Pose};
    use crate::trajectory::ReferenceState;

    fn yaw_command_for_lateral_offset(v_d: f64) -> f64 {
        let mut law = PidLaw::new(PidGains::default());
        // Reference 1 cm to the robot's left.
        let reference = ReferenceState {
            pose: Pose::new(0.0, 0.01, 0.0),
            twist: BodyTwist { speed_m_s: v_d, yaw_rate_rad_s: 0.0 },
        };
        law.compute(&LawInput { estimate: Pose::default(), reference, dt_s: 0.001, slip: None }).command.yaw_rate_rad_s
    }

    #[test]
    fn lateral_correction_turns_towards_the_path_forwards_and_away_in_reverse() {
        // Forward: turn left (ω > 0) to reach a path on the left. In reverse the same turn
        // would carry the robot further right, so the sign flips.
        assert!(yaw_command_for_lateral_offset(1.0) > 0.0);
        assert!(yaw_command_for_lateral_offset(-1.0) < 0.0);
    }
}
