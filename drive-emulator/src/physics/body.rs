//! The robot as a rigid body on the plane: mass, yaw inertia, centre of mass, and where its
//! four wheels touch the steel; and how the weight's normal component, the load transfer and
//! the magnets' pull share out over the wheels.

use cmor_config_file::ConfigError;
use cmor_protocol::robot::{Side, Wheel};
use serde::{Deserialize, Serialize};

/// Standard gravity.
pub const GRAVITY_M_S2: f64 = 9.80665;

/// The rigid body: masses, inertia, centre of mass and footprint.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct BodyConfig {
    /// The robot without payload (paper table 5: 70 kg).
    pub mass_kg: f64,
    /// Tool or manipulator carried, 0–70 kg (paper §2.1), at the body's centre of mass.
    pub payload_kg: f64,
    /// About the plane's normal through the centre of mass; a uniform 660 × 640 mm box when absent.
    pub yaw_inertia_kg_m2: Option<f64>,
    /// Height of the centre of mass above the steel: the lever of load transfer.
    pub com_height_m: f64,
    /// How far the centre of mass lies ahead of the footprint's centre (the reported pose).
    pub com_forward_m: f64,
    /// Front axle to rear axle, `l1 + l2`.
    pub wheelbase_m: f64,
    /// `d`: half the distance between left and right wheels.
    pub half_track_m: f64,
    /// Wheel radius.
    pub wheel_radius_m: f64,
}

impl Default for BodyConfig {
    fn default() -> Self {
        Self {
            mass_kg: 70.0,
            payload_kg: 0.0,
            yaw_inertia_kg_m2: None,
            com_height_m: 0.12,
            com_forward_m: 0.0,
            wheelbase_m: 0.40,
            half_track_m: 0.22,
            wheel_radius_m: 0.10,
        }
    }
}

/// Paper table 5: 660 mm × 640 mm footprint.
const FOOTPRINT_M: (f64, f64) = (0.66, 0.64);

impl BodyConfig {
    /// The robot and its payload.
    pub fn total_mass_kg(&self) -> f64 {
        self.mass_kg + self.payload_kg
    }

    /// Yaw inertia about the plane's normal through the centre of mass.
    pub fn yaw_inertia(&self) -> f64 {
        self.yaw_inertia_kg_m2.unwrap_or_else(|| {
            self.total_mass_kg() * (FOOTPRINT_M.0 * FOOTPRINT_M.0 + FOOTPRINT_M.1 * FOOTPRINT_M.1) / 12.0
        })
    }

    /// Each wheel's contact relative to the centre of mass, in the body frame (x forward, y left).
    pub fn contact_points_m(&self) -> [[f64; 2]; 4] {
        let (front, rear) = (0.5 * self.wheelbase_m - self.com_forward_m, -0.5 * self.wheelbase_m - self.com_forward_m);
        Wheel::ALL.map(|wheel| {
            let x = if matches!(wheel, Wheel::FrontLeft | Wheel::FrontRight) { front } else { rear };
            let y = if wheel.side() == Side::Left { self.half_track_m } else { -self.half_track_m };
            [x, y]
        })
    }

    pub(crate) fn validate(&self) -> Result<(), ConfigError> {
        let check = |key: &str, value: f64, ok: bool| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(ConfigError::new(format!("body.{key}"), format!("{value} is out of range")))
            }
        };
        check("mass_kg", self.mass_kg, self.mass_kg > 0.0)?;
        check("payload_kg", self.payload_kg, self.payload_kg >= 0.0)?;
        check("yaw_inertia_kg_m2", self.yaw_inertia(), self.yaw_inertia() > 0.0)?;
        check("com_height_m", self.com_height_m, self.com_height_m >= 0.0)?;
        check("wheelbase_m", self.wheelbase_m, self.wheelbase_m > 0.0)?;
        check("half_track_m", self.half_track_m, self.half_track_m > 0.0)?;
        check("wheel_radius_m", self.wheel_radius_m, self.wheel_radius_m > 0.0)?;
        check("com_forward_m", self.com_forward_m, self.com_forward_m.abs() < 0.5 * self.wheelbase_m)?;
        Ok(())
    }

    /// Each wheel's normal load before the magnets: the weight's normal component shared by
    /// the lever rule, plus the load transfer of the in-plane force `F` the contacts must
    /// resist at the centre of mass's height (`F = m·(g_plane − a)`, body frame). The four-wheel
    /// split is statically indeterminate; each axle's and side's transfer is shared equally.
    pub fn normal_loads_n(&self, weight_normal_n: f64, inplane_force_n: [f64; 2]) -> [f64; 4] {
        let front_lever = 0.5 * self.wheelbase_m + self.com_forward_m;
        let front_share = front_lever / self.wheelbase_m;
        let front_transfer = inplane_force_n[0] * self.com_height_m / self.wheelbase_m;
        let left_transfer = inplane_force_n[1] * self.com_height_m / (2.0 * self.half_track_m);
        Wheel::ALL.map(|wheel| {
            let front = matches!(wheel, Wheel::FrontLeft | Wheel::FrontRight);
            let axle = if front {
                weight_normal_n * front_share + front_transfer
            } else {
                weight_normal_n * (1.0 - front_share) - front_transfer
            };
            let side = if wheel.side() == Side::Left { left_transfer } else { -left_transfer };
            0.5 * (axle + side)
        })
    }
}

/// The plane, tilted by α from horizontal about its x axis; its y axis points uphill.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Incline {
    /// α, from horizontal.
    pub tilt_rad: f64,
}

impl Incline {
    /// Gravity's component into the plane (pressing the robot on it) per kilogram.
    pub fn normal_m_s2(&self) -> f64 {
        GRAVITY_M_S2 * self.tilt_rad.cos()
    }

    /// Gravity's in-plane component per kilogram: downhill (−y), whatever the heading.
    pub fn downhill_m_s2(&self) -> f64 {
        GRAVITY_M_S2 * self.tilt_rad.sin()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loads_sum_to_the_normal_weight_whatever_the_transfer() {
        let body = BodyConfig { com_forward_m: 0.05, ..BodyConfig::default() };
        let loads = body.normal_loads_n(600.0, [120.0, -80.0]);
        assert!((loads.iter().sum::<f64>() - 600.0).abs() < 1e-9);
    }

    #[test]
    fn a_forward_pull_at_height_loads_the_front_and_a_leftward_one_the_left() {
        let body = BodyConfig::default();
        let forward = body.normal_loads_n(400.0, [100.0, 0.0]);
        let front = forward[Wheel::FrontLeft.index()];
        assert!((front - (100.0 + 0.5 * 100.0 * 0.12 / 0.40)).abs() < 1e-9, "{forward:?}");
        let left = body.normal_loads_n(400.0, [0.0, 100.0]);
        assert!(left[Wheel::RearLeft.index()] > left[Wheel::RearRight.index()]);
    }

    #[test]
    fn the_centre_of_mass_ahead_of_centre_loads_the_front_axle_more() {
        let body = BodyConfig { com_forward_m: 0.1, ..BodyConfig::default() };
        let loads = body.normal_loads_n(400.0, [0.0, 0.0]);
        assert!((loads[Wheel::FrontRight.index()] - 150.0).abs() < 1e-9, "{loads:?}");
        assert!(body.contact_points_m()[Wheel::FrontRight.index()] == [0.1, -0.22]);
    }
}
