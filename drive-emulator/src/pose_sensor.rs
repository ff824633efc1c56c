//! The localisation pose source (lidar + AMCL on the real robot): samples the true pose at its
//! own rate, adds Gaussian noise and, now and then, an AMCL-style jump (a fix off by a fixed
//! distance in a random direction), and delivers each fix after its latency with its age.

use cmor_config_file::ConfigError;
use std::collections::VecDeque;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::injection::PoseFaults;
use crate::plant::PlanePose;
use cmor_noise::NoiseSource;

/// The pose source, modelled on a lidar with AMCL: rate, latency, noise and jumps.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSensorConfig {
    /// Fixes per second. At or above the control rate, one fix arrives every cycle.
    pub rate_hz: f64,
    /// From measurement to delivery.
    #[serde(default)]
    pub latency_s: f64,
    /// Standard deviation of the position noise on each axis.
    #[serde(default)]
    pub position_noise_m: f64,
    /// Standard deviation of the heading noise.
    #[serde(default)]
    pub heading_noise_rad: f64,
    /// Chance that a fix is a jump, `jump_m` off in a random direction.
    #[serde(default)]
    pub jump_probability: f64,
    /// How far a jump is off.
    #[serde(default)]
    pub jump_m: f64,
}

impl Default for PoseSensorConfig {
    /// A perfect pose at 1 kHz, the paper's simulation.
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            latency_s: 0.0,
            position_noise_m: 0.0,
            heading_noise_rad: 0.0,
            jump_probability: 0.0,
            jump_m: 0.0,
        }
    }
}

impl PoseSensorConfig {
    /// Every value within its range; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.rate_hz > 0.0 && self.rate_hz.is_finite()) {
            return Err(ConfigError::new("rate_hz", format!("{} is not a rate > 0", self.rate_hz)));
        }
        for (key, value) in [
            ("latency_s", self.latency_s),
            ("position_noise_m", self.position_noise_m),
            ("heading_noise_rad", self.heading_noise_rad),
            ("jump_m", self.jump_m),
        ] {
            if !(value >= 0.0 && value.is_finite()) {
                return Err(ConfigError::new(key, format!("{value} must be ≥ 0")));
            }
        }
        if !(0.0..=1.0).contains(&self.jump_probability) {
            return Err(ConfigError::new("jump_probability", format!("{} is outside 0..=1", self.jump_probability)));
        }
        Ok(())
    }
}

/// A fix ready to send: the measured pose and when it was measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseFix {
    /// The pose as measured (noise included).
    pub pose: PlanePose,
    /// When it was measured.
    pub measured_at: Duration,
}

/// The pose source's sampling and delivery queue.
#[derive(Debug, Clone)]
pub struct PoseSensor {
    config: PoseSensorConfig,
    period: Duration,
    latency: Duration,
    next_sample: Duration,
    /// Fixes measured and when each is due.
    in_flight: VecDeque<(PoseFix, Duration)>,
    noise: NoiseSource,
    last_pose: Option<PlanePose>,
}

impl PoseSensor {
    /// A source as `config` describes it, its noise from `noise`.
    pub fn new(config: PoseSensorConfig, noise: NoiseSource) -> Self {
        Self {
            config,
            period: Duration::from_secs_f64(1.0 / config.rate_hz),
            latency: Duration::from_secs_f64(config.latency_s),
            next_sample: Duration::ZERO,
            in_flight: VecDeque::new(),
            noise,
            last_pose: None,
        }
    }

    /// Sample the true pose if a sample is due at `now`, as the active `faults` distort it.
    pub fn sample(&mut self, now: Duration, truth: PlanePose, faults: &PoseFaults) {
        if now < self.next_sample {
            return;
        }
        // Keep the nominal grid even when ticks are coarser than the sensor period.
        while self.next_sample <= now {
            self.next_sample += self.period;
        }
        if faults.dropout {
            return;
        }
        let due = now + self.latency + Duration::from_secs_f64(faults.extra_latency_s);
        if let (true, Some(last)) = (faults.freeze, self.last_pose) {
            self.in_flight.push_back((PoseFix { pose: last, measured_at: now }, due));
            return;
        }
        let sigma = self.config.position_noise_m.hypot(faults.extra_noise_m);
        let mut pose = PlanePose {
            x_m: truth.x_m + self.noise.gaussian(sigma) + faults.offset_m[0],
            y_m: truth.y_m + self.noise.gaussian(sigma) + faults.offset_m[1],
            heading_rad: truth.heading_rad + self.noise.gaussian(self.config.heading_noise_rad),
        };
        // Drawn only when jumps are on, so enabling them does not shift the noise of other runs.
        if self.config.jump_probability > 0.0 && self.noise.uniform() < self.config.jump_probability {
            let (sin, cos) = (std::f64::consts::TAU * self.noise.uniform()).sin_cos();
            pose.x_m += self.config.jump_m * cos;
            pose.y_m += self.config.jump_m * sin;
        }
        self.last_pose = Some(pose);
        self.in_flight.push_back((PoseFix { pose, measured_at: now }, due));
    }

    /// The next fix whose latency has passed by `now`.
    pub fn deliver(&mut self, now: Duration) -> Option<PoseFix> {
        let ready = self.in_flight.front().is_some_and(|(_, due)| *due <= now);
        if ready { self.in_flight.pop_front().map(|(fix, _)| fix) } else { None }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixes_arrive_after_their_latency_at_the_configured_rate() {
        let config = PoseSensorConfig { rate_hz: 20.0, latency_s: 0.03, ..PoseSensorConfig::default() };
        let mut sensor = PoseSensor::new(config, NoiseSource::new(1, 1));
        let mut delivered = Vec::new();
        for ms in 0..=200u64 {
            let now = Duration::from_millis(ms);
            sensor.sample(now, PlanePose { x_m: ms as f64, ..PlanePose::default() }, &PoseFaults::default());
            while let Some(fix) = sensor.deliver(now) {
                delivered.push((ms, fix.measured_at.as_millis() as u64, fix.pose.x_m));
            }
        }
        assert_eq!(delivered, [(30, 0, 0.0), (80, 50, 50.0), (130, 100, 100.0), (180, 150, 150.0)]);
    }

    #[test]
    fn jumps_land_at_their_distance_about_as_often_as_configured() {
        let config = PoseSensorConfig { jump_probability: 0.1, jump_m: 0.3, ..PoseSensorConfig::default() };
        let mut sensor = PoseSensor::new(config, NoiseSource::new(3, 1));
        let mut jumps = 0;
        for ms in 0..10_000u64 {
            let now = Duration::from_millis(ms);
            sensor.sample(now, PlanePose::default(), &PoseFaults::default());
            let fix = sensor.deliver(now).unwrap();
            let distance = fix.pose.x_m.hypot(fix.pose.y_m);
            if distance > 0.0 {
                assert!((distance - 0.3).abs() < 1e-12);
                jumps += 1;
            }
        }
        assert!((850..1150).contains(&jumps), "{jumps} jumps in 10 000 fixes");
    }

    #[test]
    fn a_frozen_source_repeats_its_last_fix_and_a_dropout_sends_nothing() {
        let mut sensor =
            PoseSensor::new(PoseSensorConfig { rate_hz: 100.0, ..PoseSensorConfig::default() }, NoiseSource::new(1, 1));
        let mut seen = Vec::new();
        for ms in (0..60u64).step_by(10) {
            let faults = PoseFaults { freeze: (20..40).contains(&ms), dropout: ms >= 40, ..PoseFaults::default() };
            let now = Duration::from_millis(ms);
            sensor.sample(now, PlanePose { x_m: ms as f64, ..PlanePose::default() }, &faults);
            while let Some(fix) = sensor.deliver(now) {
                seen.push((ms, fix.pose.x_m));
            }
        }
        assert_eq!(seen, [(0, 0.0), (10, 10.0), (20, 10.0), (30, 10.0)]);
    }

    #[test]
    fn growing_latency_delays_delivery() {
        let mut sensor =
            PoseSensor::new(PoseSensorConfig { rate_hz: 100.0, ..PoseSensorConfig::default() }, NoiseSource::new(1, 1));
        let faults = PoseFaults { extra_latency_s: 0.05, ..PoseFaults::default() };
        sensor.sample(Duration::ZERO, PlanePose::default(), &faults);
        assert!(sensor.deliver(Duration::from_millis(49)).is_none());
        assert!(sensor.deliver(Duration::from_millis(50)).is_some());
    }
}
