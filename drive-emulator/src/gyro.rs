//! The yaw-rate gyro a robot may carry (a MEMS rate gyro about the plane's normal): sampled on
//! every SYNC as the drives' encoders are, with white rate noise, a bias that starts off and
//! walks, and a measuring range. It reports the mean rate over the SYNC period and its
//! integrated angle (the delta-angle output such gyros have), so a lost sample loses no turn.

use std::time::Duration;

use crate::injection::GyroFaults;
use cmor_config_file::ConfigError;
use cmor_noise::NoiseSource;
use serde::{Deserialize, Serialize};

/// `[gyro]`: the gyro's errors. Used where the robot network has a gyro node
/// (`[network.nodes] gyro`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct GyroConfig {
    /// The angle random walk (rad/√s): the white rate noise density in rad/s/√Hz.
    pub angle_random_walk_rad_per_sqrt_s: f64,
    /// The bias at power-on (rad/s).
    pub bias_rad_s: f64,
    /// The bias's random walk (rad/s per √s).
    pub bias_walk_rad_s_per_sqrt_s: f64,
    /// The largest |rate| it measures (rad/s); beyond, it reads the limit.
    pub range_rad_s: f64,
}

impl Default for GyroConfig {
    /// A MEMS yaw-rate gyro: 0.01°/s/√Hz of noise, 0.2°/s of bias drifting 0.001°/s per √s,
    /// ±300°/s of range.
    fn default() -> Self {
        Self {
            angle_random_walk_rad_per_sqrt_s: 1.75e-4,
            bias_rad_s: 3.5e-3,
            bias_walk_rad_s_per_sqrt_s: 1.75e-5,
            range_rad_s: 5.2,
        }
    }
}

impl GyroConfig {
    /// Every value within its range; the error names the key under `[gyro]`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (key, value) in [
            ("angle_random_walk_rad_per_sqrt_s", self.angle_random_walk_rad_per_sqrt_s),
            ("bias_walk_rad_s_per_sqrt_s", self.bias_walk_rad_s_per_sqrt_s),
        ] {
            if !(value >= 0.0 && value.is_finite()) {
                return Err(ConfigError::new(key, format!("{value} must be ≥ 0")));
            }
        }
        if !self.bias_rad_s.is_finite() {
            return Err(ConfigError::new("bias_rad_s", format!("{} is not a number", self.bias_rad_s)));
        }
        if !(self.range_rad_s > 0.0 && self.range_rad_s.is_finite()) {
            return Err(ConfigError::new("range_rad_s", format!("{} must be > 0", self.range_rad_s)));
        }
        Ok(())
    }
}

/// One sample: the mean rate over the period, and the angle integrated since power-on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroReading {
    /// Mean measured yaw rate since the last sample.
    pub rate_rad_s: f64,
    /// The integrated measured angle in 1 µrad counts, wrapping at the i32's range.
    pub angle_counts: i32,
}

/// The gyro's state between samples.
#[derive(Debug, Clone)]
pub struct Gyro {
    config: GyroConfig,
    noise: NoiseSource,
    bias_rad_s: f64,
    /// The integrated measured angle.
    angle_rad: f64,
    /// The last sample's time and true heading.
    last: Option<(Duration, f64)>,
    /// The last rate read.
    last_rate_rad_s: f64,
}

impl Gyro {
    /// A gyro as `config` describes it, its noise from `noise`.
    pub fn new(config: GyroConfig, noise: NoiseSource) -> Self {
        Self { config, noise, bias_rad_s: config.bias_rad_s, angle_rad: 0.0, last: None, last_rate_rad_s: 0.0 }
    }

    /// The sample at `now`, the robot's true heading then being `heading_rad`, as the active
    /// `faults` distort it. The first sample reads zero (the turn before it is not the gyro's).
    pub fn sample(&mut self, now: Duration, heading_rad: f64, faults: &GyroFaults) -> GyroReading {
        let Some((last_at, last_heading)) = self.last.replace((now, heading_rad)) else {
            return GyroReading { rate_rad_s: 0.0, angle_counts: self.angle_counts() };
        };
        let dt_s = now.saturating_sub(last_at).as_secs_f64();
        if dt_s <= 0.0 {
            return GyroReading { rate_rad_s: 0.0, angle_counts: self.angle_counts() };
        }
        let true_rate = wrapped(heading_rad - last_heading) / dt_s;
        // White rate noise of density n over a mean of dt: σ = n/√dt.
        let noise = self.noise.gaussian(self.config.angle_random_walk_rad_per_sqrt_s / dt_s.sqrt());
        let range = self.config.range_rad_s;
        let measured = (true_rate + self.bias_rad_s + faults.extra_bias_rad_s + noise).clamp(-range, range);
        let rate_rad_s = if faults.stuck { self.last_rate_rad_s } else { measured };
        self.last_rate_rad_s = rate_rad_s;
        self.bias_rad_s += self.noise.gaussian(self.config.bias_walk_rad_s_per_sqrt_s * dt_s.sqrt());
        self.angle_rad += rate_rad_s * dt_s;
        GyroReading { rate_rad_s, angle_counts: self.angle_counts() }
    }

    fn angle_counts(&self) -> i32 {
        // The count wraps as the gyro's 32-bit register does.
        (self.angle_rad * cmor_protocol::robot::GYRO_ANGLE_COUNTS_PER_RAD).round() as i64 as i32
    }
}

/// An angle difference into (−π, π].
fn wrapped(angle_rad: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    angle_rad - tau * (angle_rad / tau).round()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn turning(config: GyroConfig, rate_rad_s: f64, seconds: u64) -> Vec<GyroReading> {
        let mut gyro = Gyro::new(config, NoiseSource::new(5, 9));
        (0..=seconds * 1000)
            .map(|ms| gyro.sample(Duration::from_millis(ms), rate_rad_s * ms as f64 * 1e-3, &GyroFaults::default()))
            .collect()
    }

    #[test]
    fn a_steady_turn_reads_its_rate_plus_the_bias_with_the_stated_noise() {
        let config = GyroConfig { bias_walk_rad_s_per_sqrt_s: 0.0, ..GyroConfig::default() };
        let readings = turning(config, 0.5, 10);
        let rates: Vec<f64> = readings[1..].iter().map(|r| r.rate_rad_s).collect();
        let mean = rates.iter().sum::<f64>() / rates.len() as f64;
        let sigma = (rates.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / rates.len() as f64).sqrt();
        assert!((mean - 0.5 - config.bias_rad_s).abs() < 2e-4, "{mean}");
        // 1.75e-4 /√(1 ms) = 5.5 mrad/s per sample.
        let expected = config.angle_random_walk_rad_per_sqrt_s / 1e-3_f64.sqrt();
        assert!((sigma / expected - 1.0).abs() < 0.05, "{sigma} against {expected}");
        // The integrated angle is the turn and the bias's share, to the noise's walk.
        let angle_rad = f64::from(readings.last().unwrap().angle_counts) * 1e-6;
        assert!((angle_rad - 10.0 * (0.5 + config.bias_rad_s)).abs() < 3e-3, "{angle_rad}");
    }

    #[test]
    fn a_turn_beyond_the_range_reads_the_limit_and_the_angle_wraps_as_a_32_bit_count() {
        let config = GyroConfig { range_rad_s: 1.0, bias_rad_s: 0.0, ..GyroConfig::default() };
        let readings = turning(config, 3.0, 1);
        assert!(readings[1..].iter().all(|r| (r.rate_rad_s - 1.0).abs() < 1e-12));
        let mut gyro = Gyro::new(GyroConfig::default(), NoiseSource::new(1, 1));
        gyro.angle_rad = 2_147.483_647 + 0.5;
        assert!(gyro.angle_counts() < 0, "wrapped: {}", gyro.angle_counts());
    }

    #[test]
    fn a_stuck_gyro_repeats_its_last_rate_and_a_bias_step_adds_to_every_rate() {
        let config = GyroConfig {
            angle_random_walk_rad_per_sqrt_s: 0.0,
            bias_rad_s: 0.0,
            bias_walk_rad_s_per_sqrt_s: 0.0,
            ..GyroConfig::default()
        };
        let mut gyro = Gyro::new(config, NoiseSource::new(1, 1));
        let none = GyroFaults::default();
        gyro.sample(Duration::ZERO, 0.0, &none);
        assert!((gyro.sample(Duration::from_millis(10), 0.01, &none).rate_rad_s - 1.0).abs() < 1e-9);
        let stuck = GyroFaults { stuck: true, ..none };
        // The robot stops turning; the stuck gyro still reads 1 rad/s, and integrates it.
        let reading = gyro.sample(Duration::from_millis(20), 0.01, &stuck);
        assert!((reading.rate_rad_s - 1.0).abs() < 1e-9 && reading.angle_counts == 20_000, "{reading:?}");
        let biased = GyroFaults { extra_bias_rad_s: 0.05, ..none };
        assert!((gyro.sample(Duration::from_millis(30), 0.01, &biased).rate_rad_s - 0.05).abs() < 1e-9);
    }

    #[test]
    fn a_bad_value_names_its_key() {
        let error = GyroConfig { range_rad_s: f64::NAN, ..GyroConfig::default() }.validate().unwrap_err();
        assert_eq!(error.key, "range_rad_s");
    }
}
