//! The kinematic plant of the paper (§3): four wheels in two pairs, slip per pair (eq. 9) and
//! the ICR offset `b` (eq. 8), with an optional first-order wheel-speed lag and acceleration
//! limit standing in for real drives. It is the reference case against which richer plants
//! are checked: a controller tested only on it is tested against its own model.

use cmor_protocol::robot::{Side, Wheel};
use serde::{Deserialize, Serialize};

/// The plant's true geometry. It may differ from the controller's nominal model on purpose.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlantGeometry {
    /// Wheel radius.
    pub wheel_radius_m: f64,
    /// Half the track width, `d` of eq. 9.
    pub half_track_m: f64,
    /// Longitudinal offset `b` of the instantaneous centre of rotation (eq. 8).
    pub icr_offset_m: f64,
}

impl Default for PlantGeometry {
    /// The paper's table 3.
    fn default() -> Self {
        Self { wheel_radius_m: 0.10, half_track_m: 0.22, icr_offset_m: 0.0107 }
    }
}

/// How the wheels follow their drives' demanded speed.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum WheelDynamics {
    /// The wheel turns at the demanded speed from the SYNC that applies it.
    Ideal,
    /// `τ·φ̈ = φ̇_demand − φ̇`, with `|φ̈|` limited.
    Lagged {
        /// τ.
        time_constant_s: f64,
        /// The bound on |φ̈|.
        accel_limit_rad_s2: f64,
    },
}

/// Pose in the plane's frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlanePose {
    /// Along the plane's x.
    pub x_m: f64,
    /// Along the plane's y.
    pub y_m: f64,
    /// From the plane's x axis.
    pub heading_rad: f64,
}

/// One wheel's state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelState {
    /// Wheel speed.
    pub speed_rad_s: f64,
    /// Accumulated angle (not wrapped; the drive wraps it for the wire).
    pub angle_rad: f64,
    /// Last acceleration, for the drive's torque estimate.
    pub accel_rad_s2: f64,
}

/// Body velocity `u = (v, ω)` of eq. 9.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodyVelocity {
    /// Forward speed v.
    pub speed_m_s: f64,
    /// Yaw rate ω.
    pub yaw_rate_rad_s: f64,
}

/// The paper's kinematic plant (eq. 8 with the ICR offset, eq. 9 with per-side slip).
#[derive(Debug, Clone)]
pub struct KinematicPlant {
    geometry: PlantGeometry,
    dynamics: WheelDynamics,
    pose: PlanePose,
    wheels: [WheelState; 4],
    body: BodyVelocity,
}

impl KinematicPlant {
    /// At rest at `pose`.
    pub fn new(geometry: PlantGeometry, dynamics: WheelDynamics, pose: PlanePose) -> Self {
        Self { geometry, dynamics, pose, wheels: [WheelState::default(); 4], body: BodyVelocity::default() }
    }

    /// Where it is.
    pub fn pose(&self) -> PlanePose {
        self.pose
    }

    /// One wheel's state.
    pub fn wheel(&self, wheel: Wheel) -> WheelState {
        self.wheels[wheel.index()]
    }

    /// How it moves.
    pub fn body_velocity(&self) -> BodyVelocity {
        self.body
    }

    /// Mean wheel speed of a pair (eq. 1: the paper's model treats each pair as one wheel).
    pub fn side_speed_rad_s(&self, side: Side) -> f64 {
        let speed = |wheel: Wheel| self.wheels[wheel.index()].speed_rad_s;
        match side {
            Side::Right => 0.5 * (speed(Wheel::FrontRight) + speed(Wheel::RearRight)),
            Side::Left => 0.5 * (speed(Wheel::FrontLeft) + speed(Wheel::RearLeft)),
        }
    }

    /// Advance by `dt_s` with the drives' demanded wheel speeds held and slip parameters
    /// `p_right`, `p_left` (eq. 3) held. Callers sub-step so that both are near constant.
    pub fn step(&mut self, demand_rad_s: [f64; 4], p_right: f64, p_left: f64, dt_s: f64) {
        for (state, demand) in self.wheels.iter_mut().zip(demand_rad_s) {
            let start = state.speed_rad_s;
            let end = match self.dynamics {
                WheelDynamics::Ideal => demand,
                WheelDynamics::Lagged { time_constant_s, accel_limit_rad_s2 } => {
                    // Exact first-order response over the step, then the acceleration limit.
                    let unlimited = demand + (start - demand) * (-dt_s / time_constant_s).exp();
                    let max_change = accel_limit_rad_s2 * dt_s;
                    start + (unlimited - start).clamp(-max_change, max_change)
                }
            };
            state.speed_rad_s = end;
            state.accel_rad_s2 = if dt_s > 0.0 { (end - start) / dt_s } else { 0.0 };
            // Ideal wheels change speed at the step's start; lagged ones move on a near-linear
            // segment within a short sub-step, so the trapezoid is their angle.
            state.angle_rad += match self.dynamics {
                WheelDynamics::Ideal => end * dt_s,
                WheelDynamics::Lagged { .. } => 0.5 * (start + end) * dt_s,
            };
        }
        let g = self.geometry;
        let right = self.side_speed_rad_s(Side::Right) / p_right;
        let left = self.side_speed_rad_s(Side::Left) / p_left;
        // Eq. 9.
        self.body = BodyVelocity {
            speed_m_s: g.wheel_radius_m / 2.0 * (right + left),
            yaw_rate_rad_s: g.wheel_radius_m / (2.0 * g.half_track_m) * (right - left),
        };
        self.pose = integrate_eq8(self.pose, self.body, g.icr_offset_m, dt_s);
    }
}

/// Integrates eq. 8 exactly for constant `(v, ω)`: the body point at `(b, 0)` moves as a
/// unicycle on an arc, and the reference point follows it rigidly.
pub fn integrate_eq8(pose: PlanePose, body: BodyVelocity, icr_offset_m: f64, dt_s: f64) -> PlanePose {
    let b = icr_offset_m;
    let (v, w) = (body.speed_m_s, body.yaw_rate_rad_s);
    let theta0 = pose.heading_rad;
    let theta1 = theta0 + w * dt_s;
    let (mut px, mut py) = (pose.x_m + b * theta0.cos(), pose.y_m + b * theta0.sin());
    if (w * dt_s).abs() > 1e-9 {
        px += v / w * (theta1.sin() - theta0.sin());
        py -= v / w * (theta1.cos() - theta0.cos());
    } else {
        let mid = 0.5 * (theta0 + theta1);
        px += v * dt_s * mid.cos();
        py += v * dt_s * mid.sin();
    }
    PlanePose { x_m: px - b * theta1.cos(), y_m: py - b * theta1.sin(), heading_rad: theta1 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plant(dynamics: WheelDynamics) -> KinematicPlant {
        KinematicPlant::new(PlantGeometry::default(), dynamics, PlanePose::default())
    }

    #[test]
    fn equal_wheel_speeds_drive_straight_at_r_phi_over_p() {
        let mut plant = plant(WheelDynamics::Ideal);
        for _ in 0..1000 {
            plant.step([10.0; 4], 2.0, 2.0, 0.001);
        }
        let pose = plant.pose();
        assert!((pose.x_m - 0.5).abs() < 1e-9, "{pose:?}");
        assert!(pose.y_m.abs() < 1e-12 && pose.heading_rad.abs() < 1e-12);
    }

    #[test]
    fn turning_on_the_spot_moves_the_reference_point_on_a_circle_of_radius_b() {
        let mut plant = plant(WheelDynamics::Ideal);
        // Right pair forward, left pair backward: ω = r/(2d)·2φ̇, v = 0.
        let demand = [-1.0, 1.0, 1.0, -1.0];
        let steps = 10_000;
        let omega = 0.1 / 0.22;
        let dt = std::f64::consts::PI / omega / steps as f64;
        for _ in 0..steps {
            plant.step(demand, 1.0, 1.0, dt);
        }
        let pose = plant.pose();
        assert!((pose.heading_rad - std::f64::consts::PI).abs() < 1e-9);
        // Half a turn about the ICR at (b, 0) puts the reference point at (2b, 0).
        assert!((pose.x_m - 2.0 * 0.0107).abs() < 1e-9 && pose.y_m.abs() < 1e-9, "{pose:?}");
    }

    #[test]
    fn lagged_wheel_respects_its_acceleration_limit_and_time_constant() {
        let mut plant = plant(WheelDynamics::Lagged { time_constant_s: 0.02, accel_limit_rad_s2: 50.0 });
        plant.step([100.0; 4], 1.0, 1.0, 0.01);
        assert!((plant.wheel(Wheel::FrontLeft).speed_rad_s - 0.5).abs() < 1e-12);
        let mut small = plant_with_small_step();
        small.step([0.1; 4], 1.0, 1.0, 0.02);
        let expected = 0.1 * (1.0 - (-1.0f64).exp());
        assert!((small.wheel(Wheel::RearRight).speed_rad_s - expected).abs() < 1e-12);
    }

    fn plant_with_small_step() -> KinematicPlant {
        plant(WheelDynamics::Lagged { time_constant_s: 0.02, accel_limit_rad_s2: 50.0 })
    }
}
