//! The paper's adaptive law (eq. 18 = eq. 28) with the slip update of eq. 29, as checked in
//! `design/control-law.md`:
//!
//! `v = v_d cosθe + b ω_d sinθe + k1 Xe`
//! `ω = (ω_d sinθe + k2 Ye v_d sinθe − k2 Ye b ω_d cosθe + k3 sin²θe) / (sinθe − k2 Ye b)`
//! `dp̂/dt = β [v Xe − ω (k2 Ye b − sinθe) / k2]`
//!
//! The denominator vanishes on the whole set `sinθe = k2·b·Ye`, which passes through the
//! equilibrium. Within `guard_eps` of that set the law falls back to its own `b → 0` limit,
//! Kanayama's `ω = ω_d + k2 v_d Ye + k3 sinθe` (bounded everywhere), and counts the cycle.

use super::{LawInput, LawOutput};
use crate::config::PaperGains;
use crate::pose::{BodyTwist, TrackingError};

/// The paper's law (eq. 18), with the eq. 29 slip update when it adapts.
#[derive(Debug, Clone)]
pub struct PaperLaw {
    gains: PaperGains,
    icr_offset_m: f64,
    adapts_slip: bool,
}

impl PaperLaw {
    /// The law with `gains` on a robot whose ICR is `icr_offset_m` ahead; `adapts_slip`: eq. 29.
    pub fn new(gains: PaperGains, icr_offset_m: f64, adapts_slip: bool) -> Self {
        Self { gains, icr_offset_m, adapts_slip }
    }

    /// One cycle's command.
    pub fn compute(&mut self, input: &LawInput) -> LawOutput {
        let PaperGains { k1, k2, k3, beta, guard_eps } = self.gains;
        let b = self.icr_offset_m;
        let error = TrackingError::between(&input.estimate, &input.reference.pose);
        let (xe, ye) = (error.longitudinal_m, error.lateral_m);
        let (sin_e, cos_e) = error.heading_rad.sin_cos();
        let (v_d, w_d) = (input.reference.twist.speed_m_s, input.reference.twist.yaw_rate_rad_s);

        let v = v_d * cos_e + b * w_d * sin_e + k1 * xe;
        let denominator = sin_e - k2 * ye * b;
        let guarded = denominator.abs() < guard_eps;
        let w = if guarded {
            w_d + k2 * v_d * ye + k3 * sin_e
        } else {
            let numerator = w_d * sin_e + k2 * ye * v_d * sin_e - k2 * ye * b * w_d * cos_e + k3 * sin_e * sin_e;
            numerator / denominator
        };
        let p_hat_rate_per_s = if self.adapts_slip { beta * (v * xe - w * (k2 * ye * b - sin_e) / k2) } else { 0.0 };
        LawOutput { command: BodyTwist { speed_m_s: v, yaw_rate_rad_s: w }, p_hat_rate_per_s, error, guarded }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::Pose;
    use crate::trajectory::ReferenceState;

    fn input(estimate: Pose, reference: Pose, v_d: f64, w_d: f64) -> LawInput {
        LawInput {
            estimate,
            reference: ReferenceState { pose: reference, twist: BodyTwist { speed_m_s: v_d, yaw_rate_rad_s: w_d } },
            dt_s: 0.001,
            slip: None,
        }
    }

    #[test]
    fn with_zero_icr_offset_it_is_kanayamas_law() {
        let gains = PaperGains::default();
        let mut law = PaperLaw::new(gains, 0.0, true);
        let reference = Pose::new(0.1, 0.05, 0.3);
        let out = law.compute(&input(Pose::default(), reference, 1.0, 0.5));
        let e = out.error;
        let kanayama = 0.5 + gains.k2 * 1.0 * e.lateral_m + gains.k3 * e.heading_rad.sin();
        assert!(!out.guarded);
        assert!((out.command.yaw_rate_rad_s - kanayama).abs() < 1e-9);
    }

    #[test]
    fn at_the_equilibrium_the_guard_fires_and_the_command_is_the_reference() {
        let mut law = PaperLaw::new(PaperGains::default(), 0.0107, true);
        let pose = Pose::new(1.0, 2.0, 0.5);
        let out = law.compute(&input(pose, pose, 1.0, 0.4));
        assert!(out.guarded);
        assert!((out.command.yaw_rate_rad_s - 0.4).abs() < 1e-12 && (out.command.speed_m_s - 1.0).abs() < 1e-12);
        assert_eq!(out.p_hat_rate_per_s, 0.0);
    }

    #[test]
    fn without_slip_adaptation_the_rate_is_zero() {
        let mut law = PaperLaw::new(PaperGains::default(), 0.0107, false);
        let out = law.compute(&input(Pose::default(), Pose::new(0.2, 0.0, 0.0), 1.0, 0.0));
        assert_eq!(out.p_hat_rate_per_s, 0.0);
    }
}
