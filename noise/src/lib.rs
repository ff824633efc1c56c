//! Seeded noise for the emulated sensors, the bus faults and the Monte-Carlo draws: one named
//! stream per user, so adding a sensor does not shift the noise of the others. The generator is
//! this crate's own (SplitMix64 with a Box–Muller transform) so a seed gives the same noise on
//! every platform and for every future version of every dependency: same scenario, same seed,
//! same bytes. It is not a cryptographic generator, nor a general random-number library.

#![warn(missing_docs)]

/// SplitMix64 (Steele, Lea, Flood 2014): small, fast, and good enough for sensor noise.
#[derive(Debug, Clone)]
pub struct NoiseSource {
    state: u64,
    spare_gaussian: Option<f64>,
}

impl NoiseSource {
    /// A generator for one named stream of a run, so adding a sensor does not shift the noise
    /// of the others.
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut source = Self { state: seed ^ stream.wrapping_mul(0xD1B5_4A32_D192_ED03), spare_gaussian: None };
        source.next_u64();
        source
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in (0, 1].
    fn uniform_open_closed(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64
    }

    /// A zero-mean Gaussian sample with standard deviation `sigma`.
    pub fn gaussian(&mut self, sigma: f64) -> f64 {
        if sigma == 0.0 {
            return 0.0;
        }
        if let Some(spare) = self.spare_gaussian.take() {
            return spare * sigma;
        }
        let radius = (-2.0 * self.uniform_open_closed().ln()).sqrt();
        let angle = std::f64::consts::TAU * self.uniform_open_closed();
        self.spare_gaussian = Some(radius * angle.sin());
        radius * angle.cos() * sigma
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_and_stream_give_the_same_sequence() {
        let mut a = NoiseSource::new(42, 1);
        let mut b = NoiseSource::new(42, 1);
        let mut c = NoiseSource::new(42, 2);
        let xs: Vec<f64> = (0..5).map(|_| a.gaussian(1.0)).collect();
        let ys: Vec<f64> = (0..5).map(|_| b.gaussian(1.0)).collect();
        let zs: Vec<f64> = (0..5).map(|_| c.gaussian(1.0)).collect();
        assert_eq!(xs, ys);
        assert_ne!(xs, zs);
    }

    #[test]
    fn gaussian_has_the_requested_spread() {
        let mut source = NoiseSource::new(7, 0);
        let n = 20_000;
        let samples: Vec<f64> = (0..n).map(|_| source.gaussian(0.005)).collect();
        let mean = samples.iter().sum::<f64>() / n as f64;
        let sd = (samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
        assert!(mean.abs() < 0.0002, "mean {mean}");
        assert!((sd - 0.005).abs() < 0.0002, "sd {sd}");
    }
}
