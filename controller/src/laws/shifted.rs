//! The default law: Kanayama's tracking law applied to the body point `(b, 0)`, which obeys
//! the pure unicycle `Ṗ = v (cosθ, sinθ)` (design note, "a singularity-free equivalent"):
//!
//! `v = v_d cosθe + k1 Xe`, `ω = ω_d + k2 v_d Ye + k3 sinθe`, `dp̂/dt = β [v Xe + ω sinθe / k2]`
//!
//! with the errors of eq. 11 taken between the shifted points. Lyapunov function
//! `V = ½Xe² + ½Ye² + (1 − cosθe)/k2 + p̃²/(2βp)`, `V̇ = −k1 Xe² − (k3/k2) sin²θe`. No division.

use super::{LawInput, LawOutput};
use crate::config::ShiftedGains;
use crate::pose::{BodyTwist, TrackingError};

/// Kanayama's law on the ICR-shifted point, with its slip update.
#[derive(Debug, Clone)]
pub struct ShiftedLaw {
    gains: ShiftedGains,
    icr_offset_m: f64,
}

impl ShiftedLaw {
    /// The law with `gains` on a robot whose ICR is `icr_offset_m` ahead.
    pub fn new(gains: ShiftedGains, icr_offset_m: f64) -> Self {
        Self { gains, icr_offset_m }
    }

    /// One cycle's command.
    pub fn compute(&mut self, input: &LawInput) -> LawOutput {
        let ShiftedGains { k1, k2, k3, beta } = self.gains;
        let error = TrackingError::between_shifted(&input.estimate, &input.reference.pose, self.icr_offset_m);
        let sin_e = error.heading_rad.sin();
        let (v_d, w_d) = (input.reference.twist.speed_m_s, input.reference.twist.yaw_rate_rad_s);
        let v = v_d * error.heading_rad.cos() + k1 * error.longitudinal_m;
        let w = w_d + k2 * v_d * error.lateral_m + k3 * sin_e;
        let p_hat_rate_per_s = beta * (v * error.longitudinal_m + w * sin_e / k2);
        LawOutput { command: BodyTwist { speed_m_s: v, yaw_rate_rad_s: w }, p_hat_rate_per_s, error, guarded: false }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::Pose;
    use crate::trajectory::ReferenceState;

    #[test]
    fn a_robot_lagging_behind_speeds_up_and_raises_the_slip_estimate() {
        let mut law = ShiftedLaw::new(ShiftedGains::default(), 0.0107);
        let reference =
            ReferenceState { pose: Pose::new(0.1, 0.0, 0.0), twist: BodyTwist { speed_m_s: 1.0, yaw_rate_rad_s: 0.0 } };
        let out = law.compute(&LawInput { estimate: Pose::default(), reference, dt_s: 0.001, slip: None });
        assert!((out.command.speed_m_s - 1.3).abs() < 1e-12);
        assert!(out.p_hat_rate_per_s > 0.0);
        assert!(!out.guarded);
    }
}
