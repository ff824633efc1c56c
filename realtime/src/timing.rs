//! Timing figures of a real-time run: cycle start jitter (how late each tick began against its
//! absolute deadline), compute time per cycle, deadline misses, frames per second.

use std::time::Duration;

use serde::{Deserialize, Serialize};

/// Durations are recorded in nanoseconds, from 1 ns to an hour (longer ones as an hour, and in
/// `max`), to three significant digits.
const LONGEST_NS: u64 = 3_600_000_000_000;
const SIGNIFICANT_DIGITS: u8 = 3;

/// Durations, for percentiles without keeping every value.
#[derive(Debug, Clone)]
pub struct Histogram {
    counts: hdrhistogram::Histogram<u64>,
    max: Duration,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    /// An empty histogram.
    pub fn new() -> Self {
        let counts = hdrhistogram::Histogram::new_with_bounds(1, LONGEST_NS, SIGNIFICANT_DIGITS)
            .expect("constant bounds: 1 ns to an hour, 3 digits");
        Self { counts, max: Duration::ZERO }
    }

    /// Count one duration.
    pub fn add(&mut self, value: Duration) {
        let ns = u64::try_from(value.as_nanos()).unwrap_or(u64::MAX);
        self.counts.saturating_record(ns.max(1));
        self.max = self.max.max(value);
    }

    /// How many were counted.
    pub fn count(&self) -> u64 {
        self.counts.len()
    }

    /// The `fraction` quantile (the highest value equivalent to it at three digits); `None`
    /// before any value.
    pub fn quantile(&self, fraction: f64) -> Option<Duration> {
        (!self.counts.is_empty()).then(|| Duration::from_nanos(self.counts.value_at_quantile(fraction)))
    }

    /// p50, p99, p99.9 and max.
    pub fn percentiles(&self) -> Percentiles {
        let us = |fraction: f64| self.quantile(fraction).map_or(f64::NAN, |d| d.as_secs_f64() * 1e6);
        Percentiles { p50_us: us(0.5), p99_us: us(0.99), p999_us: us(0.999), max_us: self.max.as_secs_f64() * 1e6 }
    }
}

/// p50, p99, p99.9 and max of one quantity, in µs.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Percentiles {
    /// Median.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Largest.
    pub max_us: f64,
}

/// A core's timing over a real-time run.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TimingFigures {
    /// The period it ran at.
    pub period_us: f64,
    /// Ticks run.
    pub cycles: u64,
    /// Tick start minus its deadline.
    pub start_jitter: Percentiles,
    /// Tick and transmit of one cycle, and the frames handled in it.
    pub compute: Percentiles,
    /// Cycles that began a whole period or more late (their deadline was skipped).
    pub deadline_misses: u64,
    /// Frames the core sent, per second of run time.
    pub frames_sent_per_s: f64,
    /// Frames the core received, per second of run time.
    pub frames_received_per_s: f64,
}

/// Gathers a core's [`TimingFigures`] as it runs.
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
    /// Nothing recorded yet, for a core ticking every `period`.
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

    /// One cycle: how late its tick began, and how long the tick and its frames took.
    pub fn cycle(&mut self, lateness: Duration, compute: Duration) {
        self.jitter.add(lateness);
        self.compute.add(compute);
        if lateness >= self.period {
            self.deadline_misses += 1;
        }
    }

    /// One frame sent.
    pub fn sent(&mut self) {
        self.frames_sent += 1;
    }

    /// One frame received.
    pub fn received(&mut self) {
        self.frames_received += 1;
    }

    /// The figures so far, over `elapsed` of run time.
    pub fn figures(&self, elapsed: Duration) -> TimingFigures {
        let percentiles = Histogram::percentiles;
        let per_s = |n: u64| if elapsed > Duration::ZERO { n as f64 / elapsed.as_secs_f64() } else { 0.0 };
        TimingFigures {
            period_us: self.period.as_secs_f64() * 1e6,
            cycles: self.jitter.count(),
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
        // The 501st of 1001 values, and every compute time, each to three digits.
        let within = |value: f64, expected: f64| (value / expected - 1.0).abs() <= 1e-3;
        assert!(within(figures.start_jitter.p50_us, 501.0), "{:?}", figures.start_jitter);
        assert_eq!(figures.start_jitter.max_us, 3000.0);
        // 1000 µs itself is a whole period late, and so is 3 ms.
        assert_eq!(figures.deadline_misses, 2);
        assert!(within(figures.compute.p99_us, 10.0), "{:?}", figures.compute);
    }
}
