//! The localisation pose source (lidar + AMCL on the real robot): samples the true pose at its
//! own rate, adds Gaussian noise, and delivers each fix after its latency with the fix's age.

use std::collections::VecDeque;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::noise::NoiseSource;
use crate::plant::PlanePose;

#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSensorConfig {
    /// Fixes per second. At or above the control rate, one fix arrives every cycle.
    pub rate_hz: f64,
    #[serde(default)]
    pub latency_s: f64,
    /// Standard deviation of the position noise on each axis.
    #[serde(default)]
    pub position_noise_m: f64,
    #[serde(default)]
    pub heading_noise_rad: f64,
}

impl Default for PoseSensorConfig {
    /// A perfect pose at 1 kHz, the paper's simulation.
    fn default() -> Self {
        Self { rate_hz: 1000.0, latency_s: 0.0, position_noise_m: 0.0, heading_noise_rad: 0.0 }
    }
}

impl PoseSensorConfig {
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if !(self.rate_hz > 0.0 && self.rate_hz.is_finite()) {
            return Err(("rate_hz", format!("{} is not a rate > 0", self.rate_hz)));
        }
        for (key, value) in [
            ("latency_s", self.latency_s),
            ("position_noise_m", self.position_noise_m),
            ("heading_noise_rad", self.heading_noise_rad),
        ] {
            if !(value >= 0.0 && value.is_finite()) {
                return Err((key, format!("{value} must be ≥ 0")));
            }
        }
        Ok(())
    }
}

/// A fix ready to send: the measured pose and when it was measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseFix {
    pub pose: PlanePose,
    pub measured_at: Duration,
}

#[derive(Debug, Clone)]
pub struct PoseSensor {
    config: PoseSensorConfig,
    period: Duration,
    latency: Duration,
    next_sample: Duration,
    in_flight: VecDeque<PoseFix>,
    noise: NoiseSource,
}

impl PoseSensor {
    pub fn new(config: PoseSensorConfig, noise: NoiseSource) -> Self {
        Self {
            config,
            period: Duration::from_secs_f64(1.0 / config.rate_hz),
            latency: Duration::from_secs_f64(config.latency_s),
            next_sample: Duration::ZERO,
            in_flight: VecDeque::new(),
            noise,
        }
    }

    /// Sample the true pose if a sample is due at `now`.
    pub fn sample(&mut self, now: Duration, truth: PlanePose) {
        if now < self.next_sample {
            return;
        }
        let pose = PlanePose {
            x_m: truth.x_m + self.noise.gaussian(self.config.position_noise_m),
            y_m: truth.y_m + self.noise.gaussian(self.config.position_noise_m),
            heading_rad: truth.heading_rad + self.noise.gaussian(self.config.heading_noise_rad),
        };
        self.in_flight.push_back(PoseFix { pose, measured_at: now });
        // Keep the nominal grid even when ticks are coarser than the sensor period.
        while self.next_sample <= now {
            self.next_sample += self.period;
        }
    }

    /// The next fix whose latency has passed by `now`.
    pub fn deliver(&mut self, now: Duration) -> Option<PoseFix> {
        let ready = self.in_flight.front().is_some_and(|fix| fix.measured_at + self.latency <= now);
        if ready { self.in_flight.pop_front() } else { None }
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
            sensor.sample(now, PlanePose { x_m: ms as f64, ..PlanePose::default() });
            while let Some(fix) = sensor.deliver(now) {
                delivered.push((ms, fix.measured_at.as_millis() as u64, fix.pose.x_m));
            }
        }
        assert_eq!(delivered, [(30, 0, 0.0), (80, 50, 50.0), (130, 100, 100.0), (180, 150, 150.0)]);
    }
}
