//! What the robot bus's traffic would cost a real CAN bus at the scenario's bitrate: a layer
//! ([`Accounted`]) a medium is wrapped in, which sees every frame the medium carries.
//!
//! The instant bus carries every frame within its cycle, as vcan does; this replays each cycle's
//! robot-bus frames through [`BitTiming`] — a delivery round at a time, each round's frames
//! queued when the round before it has crossed, in arbitration order — and carries what does
//! not fit in the period over into the next cycle as a backlog. The run reports the load, the
//! cycles whose traffic overran the period, SYNC → last TPDO latency and the highest control
//! rate this PDO map fits at this bitrate. The cores still see every frame in its cycle: the
//! figures say what a real bus would have delayed.

use std::time::Duration;

use cmor_protocol::{CanId, Frame};
use serde::{Deserialize, Serialize};

use crate::FrameSource;
use crate::arbitrated::ArbitrationMetrics;
use crate::bit_timing::{BitTiming, arbitration_key};
use crate::bus_config::{BusConfig, BusModel};
use crate::medium::{Carried, Medium};

/// The run's bus figures.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BusLoadMetrics {
    /// How lockstep carried the frames: as a real bus would, or in no time (these figures
    /// then say what a real bus would have done).
    #[serde(default)]
    pub model: BusModel,
    /// The bitrate the figures are for.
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
    /// (See `cycle_bus_time_p50_us`.)
    pub cycle_bus_time_p99_us: f64,
    /// What the bus did to the frames when lockstep ran it arbitrated (`[bus] model`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arbitration: Option<ArbitrationMetrics>,
}

impl BusLoadMetrics {
    /// Tracking cycles whose traffic overran the period plus frames lost to full transmit
    /// queues: zero when the bus carried the run as a real one could.
    pub fn misfits(&self) -> u64 {
        self.overrun_cycles + self.arbitration.map_or(0, |a| a.frames_dropped)
    }
}

/// Bins of the cycle bus-time histogram. Hand-written rather than `hdrhistogram` (which the
/// timing figures use): the figures a run reports are these bins' upper edges, exact multiples of
/// 5 µs that every recorded result holds; an HDR histogram's three-digit values would change
/// them all.
const HISTOGRAM_BIN: Duration = Duration::from_micros(5);
const HISTOGRAM_BINS: usize = 4000;

/// A frame queued in a round: what arbitration and the figures need of it.
#[derive(Debug, Clone, Copy)]
struct Queued {
    /// [`arbitration_key`]: lower wins.
    priority: u32,
    time_ns: u64,
}

/// Runs on every frame of every cycle, so times are whole nanoseconds (the standard bitrates'
/// bits are) and each frame's time comes from a table by identifier format and length.
#[derive(Debug, Clone)]
pub struct BusLoad {
    /// Worst-case frame time by [standard, extended] and data length.
    frame_time_ns: [[u64; 9]; 2],
    period_ns: u64,
    round: Vec<Queued>,
    round_time_ns: u64,
    /// The lowest priority (highest key) of a SYNC and of a TPDO queued in this round.
    round_sync_key: Option<u32>,
    round_tpdo_key: Option<u32>,
    /// Bus time used in this cycle so far, from the cycle's start (backlog included).
    cycle_used_ns: u64,
    sync_done_ns: Option<u64>,
    last_tpdo_done_ns: Option<u64>,
    busy_total_ns: u64,
    cycles: u64,
    peak_cycle_busy_ns: u64,
    /// Tracking cycles' bus time, in [`HISTOGRAM_BIN`]s (the last bin holds the rest).
    tracking_histogram: Vec<u64>,
    cycle_busy_ns: u64,
    max_backlog_ns: u64,
    max_sync_to_last_tpdo_ns: u64,
    overrun_cycles: u64,
    /// Whether the last cycle was a tracking one.
    was_tracking: bool,
    bitrate_bps: u32,
    model: BusModel,
}

/// Whether an identifier is a SYNC or a TPDO of the predefined connection set (CiA 301 §7.3.5).
#[inline]
fn is_sync(id: CanId) -> bool {
    id == CanId::Standard(cmor_protocol::cia301::sync::SYNC_COB_ID)
}

#[inline]
fn is_tpdo(id: CanId) -> bool {
    match id {
        CanId::Standard(raw) => matches!(raw & 0x780, 0x180 | 0x280 | 0x380 | 0x480) && raw & 0x7F != 0,
        CanId::Extended(_) => false,
    }
}

fn nanos(duration: Duration) -> u64 {
    u64::try_from(duration.as_nanos()).unwrap_or(u64::MAX)
}

impl BusLoad {
    /// Accounting for a bus as `config` describes it, at a control period of `period`.
    pub fn new(config: BusConfig, period: Duration) -> Self {
        let timing = BitTiming { bitrate_bps: config.bitrate_bps };
        let time_ns = |id: CanId, len: usize| {
            let frame = Frame::new(id, &[0; 8][..len]).expect("at most 8 bytes");
            nanos(timing.frame_time(&frame))
        };
        Self {
            frame_time_ns: [
                std::array::from_fn(|len| time_ns(CanId::Standard(0), len)),
                std::array::from_fn(|len| time_ns(CanId::Extended(0), len)),
            ],
            period_ns: nanos(period),
            round: Vec::with_capacity(32),
            round_time_ns: 0,
            round_sync_key: None,
            round_tpdo_key: None,
            cycle_used_ns: 0,
            sync_done_ns: None,
            last_tpdo_done_ns: None,
            busy_total_ns: 0,
            cycles: 0,
            peak_cycle_busy_ns: 0,
            tracking_histogram: vec![0; HISTOGRAM_BINS],
            cycle_busy_ns: 0,
            max_backlog_ns: 0,
            max_sync_to_last_tpdo_ns: 0,
            overrun_cycles: 0,
            was_tracking: false,
            bitrate_bps: config.bitrate_bps,
            model: config.model,
        }
    }

    /// A robot-bus frame queued in the current delivery round.
    #[inline]
    pub fn frame(&mut self, frame: Frame) {
        let id = frame.id();
        let priority = arbitration_key(id);
        let time_ns = self.frame_time_ns[usize::from(id.is_extended())][usize::from(frame.dlc())];
        if is_sync(id) {
            self.round_sync_key = self.round_sync_key.max(Some(priority));
        } else if is_tpdo(id) {
            self.round_tpdo_key = self.round_tpdo_key.max(Some(priority));
        }
        self.round_time_ns += time_ns;
        self.round.push(Queued { priority, time_ns });
    }

    /// The round's frames cross the bus, highest priority first, after the rounds before it.
    /// Only the SYNC's and the last TPDO's end times depend on the order: each ends after every
    /// frame of higher priority in its round, so one pass finds them without sorting.
    #[inline]
    pub fn end_round(&mut self) {
        if self.round.is_empty() {
            return;
        }
        let sync_key = self.round_sync_key.take();
        let tpdo_key = self.round_tpdo_key.take();
        if sync_key.is_some() || tpdo_key.is_some() {
            let (mut before_sync_ns, mut before_tpdo_ns) = (0, 0);
            for queued in &self.round {
                if Some(queued.priority) <= sync_key {
                    before_sync_ns += queued.time_ns;
                }
                if Some(queued.priority) <= tpdo_key {
                    before_tpdo_ns += queued.time_ns;
                }
            }
            if sync_key.is_some() {
                self.sync_done_ns = Some(self.cycle_used_ns + before_sync_ns);
            }
            if tpdo_key.is_some() {
                self.last_tpdo_done_ns = Some(self.cycle_used_ns + before_tpdo_ns);
            }
        }
        self.cycle_used_ns += self.round_time_ns;
        self.cycle_busy_ns += self.round_time_ns;
        self.round_time_ns = 0;
        self.round.clear();
    }

    /// Close the cycle; `tracking` cycles count for the rate that fits.
    pub fn end_cycle(&mut self, tracking: bool) {
        self.end_round();
        if tracking && !self.was_tracking {
            // The start-up's SDO burst crossed the medium in no time on the instant bus, so the
            // controller got to tracking before a real bus would have carried it: a real bus
            // delays the start of tracking (the arbitrated model shows by how much), it does
            // not overrun the first tracking cycles. The backlog stays in `max_backlog_ms`.
            self.cycle_used_ns = self.cycle_busy_ns;
        }
        self.was_tracking = tracking;
        self.cycles += 1;
        self.busy_total_ns += self.cycle_busy_ns;
        self.peak_cycle_busy_ns = self.peak_cycle_busy_ns.max(self.cycle_busy_ns);
        if tracking {
            let bin = (self.cycle_busy_ns / nanos(HISTOGRAM_BIN)) as usize;
            self.tracking_histogram[bin.min(HISTOGRAM_BINS - 1)] += 1;
        }
        if tracking && self.cycle_used_ns > self.period_ns {
            self.overrun_cycles += 1;
        }
        if let (Some(sync), Some(tpdo)) = (self.sync_done_ns, self.last_tpdo_done_ns)
            && tpdo > sync
        {
            self.max_sync_to_last_tpdo_ns = self.max_sync_to_last_tpdo_ns.max(tpdo - sync);
        }
        let backlog_ns = self.cycle_used_ns.saturating_sub(self.period_ns);
        self.max_backlog_ns = self.max_backlog_ns.max(backlog_ns);
        self.cycle_used_ns = backlog_ns;
        self.cycle_busy_ns = 0;
        self.sync_done_ns = None;
        self.last_tpdo_done_ns = None;
    }

    /// The figures so far.
    pub fn metrics(&self) -> BusLoadMetrics {
        let seconds = |ns: u64| Duration::from_nanos(ns).as_secs_f64();
        let period_s = seconds(self.period_ns);
        let simulated_s = self.cycles as f64 * period_s;
        let p50 = self.tracking_percentile(0.50);
        let p99 = self.tracking_percentile(0.99);
        BusLoadMetrics {
            model: self.model,
            bitrate_bps: self.bitrate_bps,
            load_percent: if simulated_s > 0.0 { 100.0 * seconds(self.busy_total_ns) / simulated_s } else { 0.0 },
            peak_cycle_load_percent: 100.0 * seconds(self.peak_cycle_busy_ns) / period_s,
            overrun_cycles: self.overrun_cycles,
            max_backlog_ms: seconds(self.max_backlog_ns) * 1e3,
            max_sync_to_last_tpdo_us: seconds(self.max_sync_to_last_tpdo_ns) * 1e6,
            max_control_rate_hz: p99.map_or(f64::NAN, |p99| 1.0 / p99.as_secs_f64()),
            cycle_bus_time_p50_us: p50.map_or(f64::NAN, |d| d.as_secs_f64() * 1e6),
            cycle_bus_time_p99_us: p99.map_or(f64::NAN, |d| d.as_secs_f64() * 1e6),
            arbitration: None,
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

/// A medium whose carried frames are accounted for: each frame as it crosses, a delivery round
/// as it ends (on a medium that delivers in rounds; an arbitrated bus's cycle is one round),
/// and the cycle.
#[derive(Debug)]
pub struct Accounted<M> {
    inner: M,
    load: BusLoad,
}

impl<M: Medium> Accounted<M> {
    /// `inner`, accounted for as a bus as `config` describes it at a control period of `period`.
    pub fn new(inner: M, config: BusConfig, period: Duration) -> Self {
        Self { inner, load: BusLoad::new(config, period) }
    }

    /// The medium accounted for.
    pub fn inner(&self) -> &M {
        &self.inner
    }

    /// The figures so far (without the arbitrated bus's own: see [`BusLoadMetrics::arbitration`]).
    pub fn metrics(&self) -> BusLoadMetrics {
        self.load.metrics()
    }
}

impl<M: Medium> Medium for Accounted<M> {
    #[inline(always)]
    fn send(&mut self, source: FrameSource, frame: Frame, at: Duration) {
        self.inner.send(source, frame, at);
    }

    fn advance_to(&mut self, now: Duration) {
        self.inner.advance_to(now);
    }

    #[inline(always)]
    fn deliver(&mut self, until: Duration) -> Option<Carried> {
        let carried = self.inner.deliver(until);
        match carried {
            Some(carried) => self.load.frame(carried.frame),
            None if self.inner.delivers_in_rounds() => self.load.end_round(),
            None => {}
        }
        carried
    }

    fn delivers_in_rounds(&self) -> bool {
        self.inner.delivers_in_rounds()
    }

    fn end_cycle(&mut self, tracking: bool) {
        self.inner.end_cycle(tracking);
        self.load.end_cycle(tracking);
    }

    fn frames_carried(&self) -> u64 {
        self.inner.frames_carried()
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

    #[test]
    fn a_start_up_burst_shows_as_backlog_not_as_tracking_overruns() {
        let mut load = BusLoad::new(BusConfig::default(), Duration::from_millis(2));
        // 100 SDO pairs (8-byte frames, 135 µs each) in one start-up cycle: 27 ms of bus time.
        for node in 0..100 {
            load.frame(frame(0x601 + node % 4, 8));
            load.frame(frame(0x581 + node % 4, 8));
        }
        load.end_cycle(false);
        for _ in 0..10 {
            cycle(&mut load);
        }
        let metrics = load.metrics();
        assert_eq!(metrics.overrun_cycles, 0, "{metrics:?}");
        assert!(metrics.max_backlog_ms > 20.0, "{metrics:?}");
    }
}
