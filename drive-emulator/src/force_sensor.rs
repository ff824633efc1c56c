//! The adhesion force sensors: one node per wheel module, each measuring its three
//! permanent-magnet groups (paper §2.2). Each reads its group's real pull (the physical
//! plant's, or the nominal force behind the kinematic plant) with an offset and noise.

use cmor_protocol::robot::MAGNET_GROUPS;
use serde::{Deserialize, Serialize};

use crate::injection::WheelFaults;
use cmor_noise::NoiseSource;

/// One force-sensor node per wheel: three magnet groups' pull, with noise and an offset.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ForceSensorConfig {
    /// Attraction of one magnet group on clean steel, read behind the kinematic plant (the
    /// physical plant supplies the real pull).
    pub nominal_group_force_n: f64,
    /// Standard deviation of each reading's noise.
    #[serde(default)]
    pub noise_n: f64,
    /// Calibration offset added to every reading.
    #[serde(default)]
    pub offset_n: f64,
    /// Measurements per second. The TPDO is synchronous every n-th SYNC (CiA 301
    /// transmission type n), n chosen so the rate is at most this.
    #[serde(default = "ForceSensorConfig::default_rate_hz")]
    pub rate_hz: f64,
}

impl ForceSensorConfig {
    fn default_rate_hz() -> f64 {
        100.0
    }

    /// The transmission type: send on every n-th SYNC of period `sync_period_s`.
    pub fn syncs_per_sample(&self, sync_period_s: f64) -> u32 {
        ((1.0 / (self.rate_hz * sync_period_s)).round() as u32).clamp(1, 240)
    }
}

impl Default for ForceSensorConfig {
    fn default() -> Self {
        Self { nominal_group_force_n: 400.0, noise_n: 2.0, offset_n: 0.0, rate_hz: Self::default_rate_hz() }
    }
}

/// One wheel's force sensor: readings from the pull, its noise and the faults.
#[derive(Debug, Clone)]
pub struct ForceSensor {
    config: ForceSensorConfig,
    noise: NoiseSource,
    last: Option<[f64; MAGNET_GROUPS]>,
}

/// A reading beyond any group's pull: what an out-of-range sensor sends (the PDO saturates it).
pub const OUT_OF_RANGE_N: f64 = 1e6;

impl ForceSensor {
    /// A sensor as `config` describes it, its noise from `noise`.
    pub fn new(config: ForceSensorConfig, noise: NoiseSource) -> Self {
        Self { config, noise, last: None }
    }

    /// A reading of each group; `true_forces_n` is `None` where the plant has no magnets.
    /// `faults` are this wheel's active faults (stuck, offset, out of range).
    pub fn measure(
        &mut self,
        true_forces_n: Option<[f64; MAGNET_GROUPS]>,
        faults: &WheelFaults,
    ) -> [f64; MAGNET_GROUPS] {
        if faults.force_out_of_range {
            return [OUT_OF_RANGE_N; MAGNET_GROUPS];
        }
        if let (true, Some(last)) = (faults.force_stuck, self.last) {
            return last;
        }
        let truth = true_forces_n.unwrap_or([self.config.nominal_group_force_n; MAGNET_GROUPS]);
        let offset = self.config.offset_n + faults.force_offset_n;
        let reading = truth.map(|force| (force + offset + self.noise.gaussian(self.config.noise_n)).max(0.0));
        self.last = Some(reading);
        reading
    }
}
