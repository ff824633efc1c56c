//! What the robot bus's traffic would cost a real CAN bus at the scenario's bitrate.
//!
//! Lockstep carries every frame within its cycle, as vcan does; this replays each cycle's
//! robot-bus frames through [`BitTiming`] — a delivery round at a time, each round's frames
//! queued when the round before it has crossed, in arbitration order — and carries what does
//! not fit in the period over into the next cycle as a backlog. The run reports the load, the
//! cycles whose traffic overran the period, SYNC → last TPDO latency and the highest control
//! rate this PDO map fits at this bitrate. The cores still see every frame in its cycle: the
//! figures say what a real bus would have delayed.

use std::time::Duration;

use cmor_bus::bit_timing::BitTiming;
use cmor_protocol::Frame;
use cmor_protocol::cia301::FunctionCode;
use serde::{Deserialize, Serialize};

/// The robot bus a scenario assumes.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct BusConfig {
    /// CANopen's bitrates run from 10 kbit/s to 1 Mbit/s.
    pub bitrate_bps: u32,
}

impl Default for BusConfig {
    fn default() -> Self {
        Self { bitrate_bps: 1_000_000 }
    }
}

impl BusConfig {
    pub fn validate(&self) -> Result<(), (String, String)> {
        if !(10_000..=1_000_000).contains(&self.bitrate_bps) {
            return Err((
                "bus.bitrate_bps".into(),
                format!("{} is outside 10 000 – 1 000 000 bit/s", self.bitrate_bps),
            ));
        }
        Ok(())
    }
}

/// The run's bus figures.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BusLoadMetrics {
    pub bitrate_bps: u32,
    /// Bus time the robot bus's frames need, over the time simulated.
    pub load_percent: f64,
    /// The busiest cycle's bus time over the period.
    pub peak_cycle_load_percent: f64,
    /// Tracking cycles whose traffic (with the backlog before them) did not fit in the period.
    /// Start-up's SDO burst may overrun a few cycles once; that is in `peak_cycle_load_percent`.
    pub overrun_cycles: u64,
    /// Longest backlog carried into a cycle.
    pub max_backlog_ms: f64,
    /// From the end of SYNC to the end of the cycle's last TPDO, worst case.
    pub max_sync_to_last_tpdo_us: f64,
    /// 1 / (the 99th percentile of the tracking cycles' bus time): the highest control rate at
    /// which 99 % of cycles' traffic would fit its period. Heartbeats, force and pose frames
    /// fall on some cycles only, which the remaining 1 % holds.
    pub max_control_rate_hz: f64,
    /// The tracking cycles' bus time: median and 99th percentile.
    pub cycle_bus_time_p50_us: f64,
    pub cycle_bus_time_p99_us: f64,
}

/// Bins of the cycle bus-time histogram.
const HISTOGRAM_BIN: Duration = Duration::from_micros(5);
const HISTOGRAM_BINS: usize = 4000;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Sync,
    Tpdo,
    Other,
}

/// A frame queued in a round: what arbitration and the figures need of it.
#[derive(Debug, Clone, Copy)]
struct Queued {
    /// Lower wins arbitration (extended identifiers after standard ones).
    priority: u32,
    time: Duration,
    kind: Kind,
}

#[derive(Debug, Clone)]
pub struct BusLoad {
    timing: BitTiming,
    period: Duration,
    round: Vec<Queued>,
    /// Bus time used in this cycle so far, from the cycle's start (backlog included).
    cycle_used: Duration,
    backlog: Duration,
    sync_done: Option<Duration>,
    last_tpdo_done: Option<Duration>,
    busy_total: Duration,
    cycles: u64,
    peak_cycle_busy: Duration,
    /// Tracking cycles' bus time, in [`HISTOGRAM_BIN`]s (the last bin holds the rest).
    tracking_histogram: Vec<u64>,
    cycle_busy: Duration,
    metrics: BusLoadMetrics,
}

impl BusLoad {
    pub fn new(config: BusConfig, period: Duration) -> Self {
        Self {
            timing: BitTiming { bitrate_bps: config.bitrate_bps },
            period,
            round: Vec::with_capacity(32),
            cycle_used: Duration::ZERO,
            backlog: Duration::ZERO,
            sync_done: None,
            last_tpdo_done: None,
            busy_total: Duration::ZERO,
            cycles: 0,
            peak_cycle_busy: Duration::ZERO,
            tracking_histogram: vec![0; HISTOGRAM_BINS],
            cycle_busy: Duration::ZERO,
            metrics: BusLoadMetrics { bitrate_bps: config.bitrate_bps, ..BusLoadMetrics::default() },
        }
    }

    /// A robot-bus frame queued in the current delivery round.
    pub fn frame(&mut self, frame: Frame) {
        let kind = match FunctionCode::of(frame.id()) {
            Ok(FunctionCode::Sync) => Kind::Sync,
            Ok(FunctionCode::Tpdo(..)) => Kind::Tpdo,
            _ => Kind::Other,
        };
        let priority = frame.id().raw() | if frame.id().is_extended() { 1 << 31 } else { 0 };
        self.round.push(Queued { priority, time: self.timing.frame_time(&frame), kind });
    }

    /// The round's frames cross the bus, highest priority first, after the rounds before it.
    /// Only the SYNC's and the last TPDO's end times depend on the order: each ends after every
    /// frame of higher priority in its round, so two passes find them without sorting.
    pub fn end_round(&mut self) {
        if self.round.is_empty() {
            return;
        }
        let round_time: Duration = self.round.iter().map(|q| q.time).sum();
        let latest = |kind: Kind| self.round.iter().filter(|q| q.kind == kind).map(|q| q.priority).max();
        let done_after =
            |limit: u32| -> Duration { self.round.iter().filter(|q| q.priority <= limit).map(|q| q.time).sum() };
        if let Some(limit) = latest(Kind::Sync) {
            self.sync_done = Some(self.cycle_used + done_after(limit));
        }
        if let Some(limit) = latest(Kind::Tpdo) {
            self.last_tpdo_done = Some(self.cycle_used + done_after(limit));
        }
        self.cycle_used += round_time;
        self.cycle_busy += round_time;
        self.round.clear();
    }

    /// Close the cycle; `tracking` cycles count for the rate that fits.
    pub fn end_cycle(&mut self, tracking: bool) {
        self.end_round();
        self.cycles += 1;
        self.busy_total += self.cycle_busy;
        self.peak_cycle_busy = self.peak_cycle_busy.max(self.cycle_busy);
        if tracking {
            let bin = (self.cycle_busy.as_nanos() / HISTOGRAM_BIN.as_nanos()) as usize;
            self.tracking_histogram[bin.min(HISTOGRAM_BINS - 1)] += 1;
        }
        if tracking && self.cycle_used > self.period {
            self.metrics.overrun_cycles += 1;
        }
        if let (Some(sync), Some(tpdo)) = (self.sync_done, self.last_tpdo_done)
            && tpdo > sync
        {
            let latency_us = (tpdo - sync).as_secs_f64() * 1e6;
            self.metrics.max_sync_to_last_tpdo_us = self.metrics.max_sync_to_last_tpdo_us.max(latency_us);
        }
        self.backlog = self.cycle_used.saturating_sub(self.period);
        self.metrics.max_backlog_ms = self.metrics.max_backlog_ms.max(self.backlog.as_secs_f64() * 1e3);
        self.cycle_used = self.backlog;
        self.cycle_busy = Duration::ZERO;
        self.sync_done = None;
        self.last_tpdo_done = None;
    }

    pub fn metrics(&self) -> BusLoadMetrics {
        let period_s = self.period.as_secs_f64();
        let simulated_s = self.cycles as f64 * period_s;
        let p50 = self.tracking_percentile(0.50);
        let p99 = self.tracking_percentile(0.99);
        BusLoadMetrics {
            load_percent: if simulated_s > 0.0 { 100.0 * self.busy_total.as_secs_f64() / simulated_s } else { 0.0 },
            peak_cycle_load_percent: 100.0 * self.peak_cycle_busy.as_secs_f64() / period_s,
            max_control_rate_hz: p99.map_or(f64::NAN, |p99| 1.0 / p99.as_secs_f64()),
            cycle_bus_time_p50_us: p50.map_or(f64::NAN, |d| d.as_secs_f64() * 1e6),
            cycle_bus_time_p99_us: p99.map_or(f64::NAN, |d| d.as_secs_f64() * 1e6),
            ..self.metrics
        }
    }

    /// The upper edge of the histogram bin holding the `fraction` quantile; `None` before any
    /// tracking cycle.
    fn tracking_percentile(&self, fraction: f64) -> Option<Duration> {
        let total: u64 = self.tracking_histogram.iter().sum();
        if total == 0 {
            return None;
        }
        let wanted = (fraction * total as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (bin, count) in self.tracking_histogram.iter().enumerate() {
            seen += count;
            if seen >= wanted {
                return Some(HISTOGRAM_BIN * (bin as u32 + 1));
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use cmor_protocol::CanId;

    use super::*;

    fn frame(id: u16, len: usize) -> Frame {
        Frame::new(CanId::standard(id).unwrap(), &vec![0; len]).unwrap()
    }

    /// SYNC, then four RPDOs and eight 6-byte TPDOs: 55 + 12 × 115 = 1435 µs at 1 Mbit/s.
    fn cycle(load: &mut BusLoad) {
        load.frame(frame(0x080, 0));
        for node in 1..=4 {
            load.frame(frame(0x200 + node, 6));
        }
        load.end_round();
        for node in 1..=4 {
            load.frame(frame(0x180 + node, 6));
            load.frame(frame(0x280 + node, 6));
        }
        load.end_cycle(true);
    }

    #[test]
    fn a_1_khz_cycle_of_this_pdo_map_overruns_a_1_mbit_bus() {
        let mut load = BusLoad::new(BusConfig::default(), Duration::from_millis(1));
        for _ in 0..10 {
            cycle(&mut load);
        }
        let metrics = load.metrics();
        assert!((metrics.load_percent - 143.5).abs() < 1e-6, "{metrics:?}");
        assert_eq!(metrics.overrun_cycles, 10);
        // The backlog grows by 0.435 ms a cycle.
        assert!((metrics.max_backlog_ms - 4.35).abs() < 1e-6, "{metrics:?}");
        // 1435 µs falls in the 1435–1440 µs bin.
        assert!((metrics.max_control_rate_hz - 1e6 / 1440.0).abs() < 1e-6, "{metrics:?}");
        assert_eq!(metrics.cycle_bus_time_p50_us, 1440.0);
    }

    #[test]
    fn the_same_traffic_fits_at_500_hz_with_its_tpdo_latency() {
        let mut load = BusLoad::new(BusConfig::default(), Duration::from_millis(2));
        for _ in 0..10 {
            cycle(&mut load);
        }
        let metrics = load.metrics();
        assert_eq!(metrics.overrun_cycles, 0);
        assert_eq!(metrics.max_backlog_ms, 0.0);
        // SYNC ends at 55 µs; the last of the eight TPDOs at 1435 µs.
        assert!((metrics.max_sync_to_last_tpdo_us - 1380.0).abs() < 1e-6, "{metrics:?}");
    }
}
