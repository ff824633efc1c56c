//! Each wheel's rotary actuator: a DC motor through a gearbox, with the drive's velocity loop
//! (PI on wheel speed, CiA 402 cyclic synchronous velocity) commanding current. The current
//! loop is taken as ideal (its millisecond time constant is below the plant's interest); the
//! current is limited by the drive's current limit and by what the supply voltage can push
//! against the back-EMF, so commanded and actual speed part under load as a real drive's do.

use cmor_config_file::ConfigError;
use serde::{Deserialize, Serialize};

/// A geared DC motor with its drive's velocity loop and current limit.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotorConfig {
    /// Motor turns per wheel turn.
    pub gear_ratio: f64,
    /// Rotor inertia, at the motor.
    pub rotor_inertia_kg_m2: f64,
    /// The wheel, hub and gearbox output, about the axle.
    pub wheel_inertia_kg_m2: f64,
    /// Also the back-EMF constant in V·s/rad.
    pub torque_constant_nm_a: f64,
    /// Winding resistance.
    pub winding_resistance_ohm: f64,
    /// Supply voltage.
    pub supply_v: f64,
    /// The drive's current limit.
    pub current_limit_a: f64,
    /// 1000 ‰ of torque actual (CiA 402 object 0x6077 is in ‰ of rated torque).
    pub rated_current_a: f64,
    /// Velocity-loop gains, at the wheel.
    pub velocity_kp_nm_s_rad: f64,
    /// (See `velocity_kp_nm_s_rad`.)
    pub velocity_ki_nm_rad: f64,
    /// Gearbox and bearing friction at the wheel.
    pub viscous_nm_s_rad: f64,
    /// Motor-side encoder resolution; the wheel angle is reported in its steps.
    pub encoder_counts_per_rev: u32,
}

impl Default for MotorConfig {
    /// A 48 V actuator sized to hold 140 kg on a vertical wall with four wheels.
    fn default() -> Self {
        Self {
            gear_ratio: 30.0,
            rotor_inertia_kg_m2: 1.0e-4,
            wheel_inertia_kg_m2: 0.01,
            torque_constant_nm_a: 0.06,
            winding_resistance_ohm: 0.2,
            supply_v: 48.0,
            current_limit_a: 35.0,
            rated_current_a: 15.0,
            velocity_kp_nm_s_rad: 30.0,
            velocity_ki_nm_rad: 600.0,
            viscous_nm_s_rad: 0.05,
            encoder_counts_per_rev: 4096,
        }
    }
}

impl MotorConfig {
    /// Wheel plus rotor seen through the gearbox.
    pub fn inertia_at_wheel_kg_m2(&self) -> f64 {
        self.wheel_inertia_kg_m2 + self.gear_ratio * self.gear_ratio * self.rotor_inertia_kg_m2
    }

    /// Wheel torque per ampere.
    pub fn torque_per_amp_nm(&self) -> f64 {
        self.gear_ratio * self.torque_constant_nm_a
    }

    /// One encoder step as a wheel angle.
    pub fn wheel_angle_step_rad(&self) -> f64 {
        std::f64::consts::TAU / (f64::from(self.encoder_counts_per_rev) * self.gear_ratio)
    }

    pub(crate) fn validate(&self) -> Result<(), ConfigError> {
        for (key, value) in [
            ("gear_ratio", self.gear_ratio),
            ("rotor_inertia_kg_m2", self.rotor_inertia_kg_m2),
            ("wheel_inertia_kg_m2", self.wheel_inertia_kg_m2),
            ("torque_constant_nm_a", self.torque_constant_nm_a),
            ("winding_resistance_ohm", self.winding_resistance_ohm),
            ("supply_v", self.supply_v),
            ("current_limit_a", self.current_limit_a),
            ("rated_current_a", self.rated_current_a),
            ("velocity_kp_nm_s_rad", self.velocity_kp_nm_s_rad),
        ] {
            if !(value > 0.0 && value.is_finite()) {
                return Err(ConfigError::new(format!("motor.{key}"), format!("{value} must be > 0")));
            }
        }
        for (key, value) in
            [("velocity_ki_nm_rad", self.velocity_ki_nm_rad), ("viscous_nm_s_rad", self.viscous_nm_s_rad)]
        {
            if !(value >= 0.0 && value.is_finite()) {
                return Err(ConfigError::new(format!("motor.{key}"), format!("{value} must be ≥ 0")));
            }
        }
        if self.encoder_counts_per_rev == 0 {
            return Err(ConfigError::new("motor.encoder_counts_per_rev", "must be ≥ 1"));
        }
        Ok(())
    }
}

/// The velocity loop's integrator and the current it last commanded.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Motor {
    integral_nm: f64,
    /// The current the velocity loop last commanded.
    pub current_a: f64,
}

impl Motor {
    /// The wheel torque the drive applies over the next `h_s` to bring `speed_rad_s` to
    /// `demand_rad_s`. The integrator stops while the current is limited (anti-windup).
    pub fn torque_nm(&mut self, config: &MotorConfig, demand_rad_s: f64, speed_rad_s: f64, h_s: f64) -> f64 {
        let error = demand_rad_s - speed_rad_s;
        let per_amp = config.torque_per_amp_nm();
        let wanted_a = (config.velocity_kp_nm_s_rad * error + self.integral_nm) / per_amp;
        let back_emf_v = config.torque_constant_nm_a * config.gear_ratio * speed_rad_s;
        let upper = config.current_limit_a.min((config.supply_v - back_emf_v) / config.winding_resistance_ohm);
        let lower = (-config.current_limit_a).max((-config.supply_v - back_emf_v) / config.winding_resistance_ohm);
        // Past the supply's reach both bounds may cross: the drive can then only brake.
        let current = if lower <= upper { wanted_a.clamp(lower, upper) } else { 0.5 * (lower + upper) };
        let saturated = current != wanted_a;
        if !saturated || (wanted_a - current).signum() != error.signum() {
            self.integral_nm += config.velocity_ki_nm_rad * error * h_s;
        }
        self.current_a = current;
        current * per_amp
    }

    /// The current as CiA 402 torque actual, in ‰ of rated.
    pub fn torque_permille(&self, config: &MotorConfig) -> f64 {
        1000.0 * self.current_a / config.rated_current_a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_free_wheel_reaches_its_demand_without_steady_error() {
        let config = MotorConfig::default();
        let (mut motor, mut speed) = (Motor::default(), 0.0);
        let inertia = config.inertia_at_wheel_kg_m2();
        for _ in 0..10_000 {
            let torque = motor.torque_nm(&config, 10.0, speed, 1e-4) - config.viscous_nm_s_rad * speed;
            speed += torque / inertia * 1e-4;
        }
        assert!((speed - 10.0).abs() < 1e-3, "{speed}");
    }

    #[test]
    fn current_never_exceeds_the_drive_limit() {
        let config = MotorConfig::default();
        let mut motor = Motor::default();
        let torque = motor.torque_nm(&config, 1000.0, 0.0, 1e-3);
        assert_eq!(motor.current_a, config.current_limit_a);
        assert!((torque - config.current_limit_a * config.torque_per_amp_nm()).abs() < 1e-9);
    }

    #[test]
    fn back_emf_caps_the_current_near_the_supply_limited_speed() {
        let config = MotorConfig::default();
        let no_load_speed = config.supply_v / (config.torque_constant_nm_a * config.gear_ratio);
        let mut motor = Motor::default();
        motor.torque_nm(&config, 2.0 * no_load_speed, 0.99 * no_load_speed, 1e-3);
        let expected = 0.01 * config.supply_v / config.winding_resistance_ohm;
        assert!((motor.current_a - expected).abs() < 1e-6, "{}", motor.current_a);
    }
}
