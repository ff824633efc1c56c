//! Planar poses and the paper's kinematic model (eq. 8) as the controller uses it.

use nalgebra::{Isometry2, UnitComplex, Vector2};
use serde::{Deserialize, Serialize};

/// A pose in the plane's frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// Position along the plane's x.
    pub x_m: f64,
    /// Position along the plane's y.
    pub y_m: f64,
    /// Heading from the plane's x axis.
    pub heading_rad: f64,
}

impl Pose {
    /// A pose at `(x_m, y_m)` heading `heading_rad`.
    pub fn new(x_m: f64, y_m: f64, heading_rad: f64) -> Self {
        Self { x_m, y_m, heading_rad }
    }

    /// As a rigid transform of the plane.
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
        self.shifted_with(&UnitComplex::new(self.heading_rad), icr_offset_m)
    }

    /// [`Pose::shifted`] with the heading's rotation already at hand (saves a sine and cosine on
    /// the control path).
    fn shifted_with(&self, rotation: &UnitComplex<f64>, icr_offset_m: f64) -> Vector2<f64> {
        Vector2::new(self.x_m, self.y_m) + rotation * Vector2::new(icr_offset_m, 0.0)
    }

    /// Advance by eq. 8 for constant body velocity over `dt_s`: the shifted point follows
    /// an exact arc and the reference point is carried rigidly with it.
    pub fn advanced(&self, body: BodyTwist, icr_offset_m: f64, dt_s: f64) -> Self {
        let dtheta = body.yaw_rate_rad_s * dt_s;
        let (sin_d, cos_d) = dtheta.sin_cos();
        let chord = if dtheta.abs() > 1e-9 {
            // Arc of length v·dt turning by dθ: its chord in the start frame.
            let radius = body.speed_m_s / body.yaw_rate_rad_s;
            Vector2::new(radius * sin_d, radius * (1.0 - cos_d))
        } else {
            let s = body.speed_m_s * dt_s;
            Vector2::new(s, 0.5 * s * dtheta)
        };
        let start = UnitComplex::new(self.heading_rad);
        let end = start * UnitComplex::from_cos_sin_unchecked(cos_d, sin_d);
        let shifted = self.shifted_with(&start, icr_offset_m) + start * chord;
        let reference = shifted - end * Vector2::new(icr_offset_m, 0.0);
        Self { x_m: reference.x, y_m: reference.y, heading_rad: self.heading_rad + dtheta }
    }
}

/// Body velocity `u = (v, ω)`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BodyTwist {
    /// Forward speed v.
    pub speed_m_s: f64,
    /// Yaw rate ω.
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
    /// Along the robot's heading.
    pub longitudinal_m: f64,
    /// To the robot's left.
    pub lateral_m: f64,
    /// Reference heading minus the robot's.
    pub heading_rad: f64,
}

impl TrackingError {
    /// Eq. 11 between the reference points.
    pub fn between(actual: &Pose, reference: &Pose) -> Self {
        Self::of_points(actual, reference, 0.0)
    }

    /// Eq. 11 between the shifted points `(b, 0)` of robot and reference.
    pub fn between_shifted(actual: &Pose, reference: &Pose, icr_offset_m: f64) -> Self {
        Self::of_points(actual, reference, icr_offset_m)
    }

    fn of_points(actual: &Pose, reference: &Pose, icr_offset_m: f64) -> Self {
        let rotation = UnitComplex::new(actual.heading_rad);
        let actual_point = actual.shifted_with(&rotation, icr_offset_m);
        let reference_point = if icr_offset_m == 0.0 {
            Vector2::new(reference.x_m, reference.y_m)
        } else {
            reference.shifted(icr_offset_m)
        };
        let in_body = rotation.inverse() * (reference_point - actual_point);
        Self {
            longitudinal_m: in_body.x,
            lateral_m: in_body.y,
            heading_rad: wrap_angle(reference.heading_rad - actual.heading_rad),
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
