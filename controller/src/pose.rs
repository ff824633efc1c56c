//! Planar poses and the paper's kinematic model (eq. 8) as the controller uses it.

use nalgebra::{Isometry2, Rotation2, Vector2};
use serde::{Deserialize, Serialize};

/// A pose in the plane's frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
}

impl Pose {
    pub fn new(x_m: f64, y_m: f64, heading_rad: f64) -> Self {
        Self { x_m, y_m, heading_rad }
    }

    pub fn isometry(&self) -> Isometry2<f64> {
        Isometry2::new(Vector2::new(self.x_m, self.y_m), self.heading_rad)
    }

    /// From an isometry; the heading is kept continuous with `near_heading_rad` (no ±π jump),
    /// so headings integrate over many turns without wrapping.
    pub fn from_isometry(iso: &Isometry2<f64>, near_heading_rad: f64) -> Self {
        let angle = iso.rotation.angle();
        let heading_rad = near_heading_rad + wrap_angle(angle - near_heading_rad);
        Self { x_m: iso.translation.vector.x, y_m: iso.translation.vector.y, heading_rad }
    }

    /// The body point `(b, 0)`, which moves as a pure unicycle (the ICR's foot on the axis).
    pub fn shifted(&self, icr_offset_m: f64) -> Vector2<f64> {
        Vector2::new(self.x_m, self.y_m) + Rotation2::new(self.heading_rad) * Vector2::new(icr_offset_m, 0.0)
    }

    /// Advance by eq. 8 for constant body velocity over `dt_s`: the shifted point follows
    /// an exact arc and the reference point is carried rigidly with it.
    pub fn advanced(&self, body: BodyTwist, icr_offset_m: f64, dt_s: f64) -> Self {
        let dtheta = body.yaw_rate_rad_s * dt_s;
        let chord = if dtheta.abs() > 1e-9 {
            // Arc of length v·dt turning by dθ: its chord in the start frame.
            let radius = body.speed_m_s / body.yaw_rate_rad_s;
            Vector2::new(radius * dtheta.sin(), radius * (1.0 - dtheta.cos()))
        } else {
            let s = body.speed_m_s * dt_s;
            Vector2::new(s * (0.5 * dtheta).cos(), s * (0.5 * dtheta).sin())
        };
        let shifted = self.shifted(icr_offset_m) + Rotation2::new(self.heading_rad) * chord;
        let heading_rad = self.heading_rad + dtheta;
        let reference = shifted - Rotation2::new(heading_rad) * Vector2::new(icr_offset_m, 0.0);
        Self { x_m: reference.x, y_m: reference.y, heading_rad }
    }
}

/// Body velocity `u = (v, ω)`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BodyTwist {
    pub speed_m_s: f64,
    pub yaw_rate_rad_s: f64,
}

/// The angle in (−π, π].
pub fn wrap_angle(angle_rad: f64) -> f64 {
    let wrapped = (angle_rad + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if wrapped <= -std::f64::consts::PI { wrapped + std::f64::consts::TAU } else { wrapped }
}

/// Tracking error of eq. 11: the reference expressed in the robot's frame, and the heading
/// error wrapped to (−π, π].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TrackingError {
    pub longitudinal_m: f64,
    pub lateral_m: f64,
    pub heading_rad: f64,
}

impl TrackingError {
    /// Eq. 11 between the reference points.
    pub fn between(actual: &Pose, reference: &Pose) -> Self {
        Self::of_points(
            Vector2::new(actual.x_m, actual.y_m),
            Vector2::new(reference.x_m, reference.y_m),
            actual.heading_rad,
            reference.heading_rad,
        )
    }

    /// Eq. 11 between the shifted points `(b, 0)` of robot and reference.
    pub fn between_shifted(actual: &Pose, reference: &Pose, icr_offset_m: f64) -> Self {
        Self::of_points(
            actual.shifted(icr_offset_m),
            reference.shifted(icr_offset_m),
            actual.heading_rad,
            reference.heading_rad,
        )
    }

    fn of_points(
        actual: Vector2<f64>,
        reference: Vector2<f64>,
        actual_heading_rad: f64,
        reference_heading_rad: f64,
    ) -> Self {
        let in_body = Rotation2::new(actual_heading_rad).inverse() * (reference - actual);
        Self {
            longitudinal_m: in_body.x,
            lateral_m: in_body.y,
            heading_rad: wrap_angle(reference_heading_rad - actual_heading_rad),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn wrap_angle_maps_into_half_open_interval() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.1 - 2.0 * PI) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn tracking_error_is_the_reference_in_the_robot_frame() {
        let actual = Pose::new(1.0, 1.0, FRAC_PI_2);
        let reference = Pose::new(1.0, 2.0, FRAC_PI_2 + 0.1);
        let error = TrackingError::between(&actual, &reference);
        assert!((error.longitudinal_m - 1.0).abs() < 1e-12 && error.lateral_m.abs() < 1e-12);
        assert!((error.heading_rad - 0.1).abs() < 1e-12);
    }

    #[test]
    fn constant_twist_over_a_quarter_turn_lands_on_the_circle() {
        let start = Pose::default();
        let twist = BodyTwist { speed_m_s: 1.0, yaw_rate_rad_s: 1.0 };
        let mut stepped = start;
        for _ in 0..1000 {
            stepped = stepped.advanced(twist, 0.0, FRAC_PI_2 / 1000.0);
        }
        let once = start.advanced(twist, 0.0, FRAC_PI_2);
        for pose in [stepped, once] {
            assert!((pose.x_m - 1.0).abs() < 1e-9 && (pose.y_m - 1.0).abs() < 1e-9, "{pose:?}");
        }
    }

    #[test]
    fn with_icr_offset_the_body_slides_sideways_by_minus_b_omega() {
        let b = 0.0107;
        let pose = Pose::default().advanced(BodyTwist { speed_m_s: 0.0, yaw_rate_rad_s: 1.0 }, b, 1e-6);
        // Eq. 8: Ẏ = −b·ω·cosθ at θ = 0.
        assert!((pose.y_m / 1e-6 + b).abs() < 1e-6, "{pose:?}");
    }
}
