//! Timing figures of a real-time run: cycle start jitter (how late each tick began against its
//! absolute deadline), compute time per cycle, deadline misses, frames per second.

use std::time::Duration;

use serde::{Deserialize, Serialize};

/// Histogram bins of 1 µs up to 100 ms; later values land in the last bin (and in `max`).
const BIN: Duration = Duration::from_micros(1);
const BINS: usize = 100_000;

/// Durations in 1 µs bins, for percentiles without keeping every value.
#[derive(Debug, Clone)]
pub struct Histogram {
    counts: Vec<u64>,
    total: u64,
    max: Duration,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    pub fn new() -> Self {
        Self { counts: vec![0; BINS], total: 0, max: Duration::ZERO }
    }

    pub fn add(&mut self, value: Duration) {
        let bin = (value.as_nanos() / BIN.as_nanos()) as usize;
        self.counts[bin.min(BINS - 1)] += 1;
        self.total += 1;
        self.max = self.max.max(value);
    }

    pub fn count(&self) -> u64 {
        self.total
    }

    /// p50, p99, p99.9 and max.
    pub fn percentiles(&self) -> Percentiles {
        Percentiles {
            p50_us: self.quantile_us(0.5),
            p99_us: self.quantile_us(0.99),
            p999_us: self.quantile_us(0.999),
            max_us: self.max.as_secs_f64() * 1e6,
        }
    }

    /// The upper edge of the bin holding the `fraction` quantile, in µs.
    fn quantile_us(&self, fraction: f64) -> f64 {
        if self.total == 0 {
            return f64::NAN;
        }
        let wanted = ((fraction * self.total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (bin, count) in self.counts.iter().enumerate() {
            seen += count;
            if seen >= wanted {
                return (bin + 1) as f64;
            }
        }
        self.max.as_secs_f64() * 1e6
    }
}

/// p50, p99, p99.9 and max of one quantity, in µs.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Percentiles {
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TimingFigures {
    pub period_us: f64,
    pub cycles: u64,
    /// Tick start minus its deadline.
    pub start_jitter: Percentiles,
    /// Tick and transmit of one cycle, and the frames handled in it.
    pub compute: Percentiles,
    /// Cycles that began a whole period or more late (their deadline was skipped).
    pub deadline_misses: u64,
    pub frames_sent_per_s: f64,
    pub frames_received_per_s: f64,
}

#[derive(Debug, Clone)]
pub struct TimingRecorder {
    period: Duration,
    jitter: Histogram,
    compute: Histogram,
    deadline_misses: u64,
    frames_sent: u64,
    frames_received: u64,
}

impl TimingRecorder {
    pub fn new(period: Duration) -> Self {
        Self {
            period,
            jitter: Histogram::new(),
            compute: Histogram::new(),
            deadline_misses: 0,
            frames_sent: 0,
            frames_received: 0,
        }
    }

    pub fn cycle(&mut self, lateness: Duration, compute: Duration) {
        self.jitter.add(lateness);
        self.compute.add(compute);
        if lateness >= self.period {
            self.deadline_misses += 1;
        }
    }

    pub fn sent(&mut self) {
        self.frames_sent += 1;
    }

    pub fn received(&mut self) {
        self.frames_received += 1;
    }

    pub fn figures(&self, elapsed: Duration) -> TimingFigures {
        let percentiles = Histogram::percentiles;
        let per_s = |n: u64| if elapsed > Duration::ZERO { n as f64 / elapsed.as_secs_f64() } else { 0.0 };
        TimingFigures {
            period_us: self.period.as_secs_f64() * 1e6,
            cycles: self.jitter.total,
            start_jitter: percentiles(&self.jitter),
            compute: percentiles(&self.compute),
            deadline_misses: self.deadline_misses,
            frames_sent_per_s: per_s(self.frames_sent),
            frames_received_per_s: per_s(self.frames_received),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_and_misses_come_from_what_was_recorded() {
        let mut recorder = TimingRecorder::new(Duration::from_millis(1));
        for us in 1..=1000 {
            recorder.cycle(Duration::from_micros(us), Duration::from_micros(10));
        }
        recorder.cycle(Duration::from_millis(3), Duration::from_micros(10));
        let figures = recorder.figures(Duration::from_secs(1));
        assert_eq!(figures.cycles, 1001);
        assert_eq!(figures.start_jitter.p50_us, 502.0);
        assert_eq!(figures.start_jitter.max_us, 3000.0);
        // 1000 µs itself is a whole period late, and so is 3 ms.
        assert_eq!(figures.deadline_misses, 2);
        assert_eq!(figures.compute.p99_us, 11.0);
    }
}
