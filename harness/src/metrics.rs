//! What a run measured: tracking errors of the true pose against the reference (eq. 11 with
//! the true heading, and world x/y), the slip estimate against the true slip, the guard and
//! saturation counts, the command peaks, and bus traffic.

use cmor_controller::StopReason;
use cmor_controller::SupervisorState;
use cmor_controller::{Pose, TrackingError};
use serde::{Deserialize, Serialize};

use cmor_bus::BusLoadMetrics;

/// What a run measured (`result.json`'s `metrics`).
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct Metrics {
    /// When the controller started tracking (after start-up), run time.
    pub tracking_started_s: Option<f64>,
    /// Tracking time covered by the error statistics (after `settle_s`).
    pub measured_s: f64,
    /// Cycles measured.
    pub samples: u64,
    /// RMSE of the longitudinal error (eq. 11, robot frame).
    pub rmse_xe_m: f64,
    /// RMSE of the lateral error (eq. 11, robot frame).
    pub rmse_ye_m: f64,
    /// RMSE of the heading error.
    pub rmse_heading_rad: f64,
    /// RMSE of the true x against the reference's (world frame).
    pub rmse_x_m: f64,
    /// RMSE of the true y against the reference's (world frame).
    pub rmse_y_m: f64,
    /// Largest distance of the true position from the reference's.
    pub max_position_error_m: f64,
    /// That distance at the end.
    pub final_position_error_m: f64,
    /// Largest heading error (beyond π/2 the robot has turned round: a heading flip).
    pub max_heading_error_rad: f64,
    /// The heading error at the end.
    pub final_heading_error_rad: f64,
    /// The slip estimate at the end.
    pub final_p_hat: f64,
    /// The true slip parameter p = 1/(1 − s) at the end, mean of the two sides.
    pub final_true_p: f64,
    /// |p̂ − p| / p at the end.
    pub final_slip_error: f64,
    /// Tracking cycles the paper law's singular-set guard acted.
    pub guard_cycles: u64,
    /// Guarded cycles / tracking cycles.
    pub guard_fraction: f64,
    /// Tracking cycles a wheel limit cut the set-points.
    pub saturated_cycles: u64,
    /// Largest |wheel set-point| sent to a drive.
    pub peak_wheel_command_rad_s: f64,
    /// Largest |ω| a law asked for, before the wheel limits.
    pub peak_yaw_rate_command_rad_s: f64,
    /// Stopped for diverging (`[metrics] divergence_m`).
    pub diverged: bool,
    /// Physical plant: the least holding margin (`1 − needed/available` friction) and the
    /// least wheel normal load seen in the run (0 = a wheel lifted off).
    pub min_holding_margin: Option<f64>,
    /// (See `min_holding_margin`.)
    pub min_normal_load_n: Option<f64>,
    /// The fault timeline's first event, and the supervisor's first reaction after it: how
    /// long it took (detection latency), which state it went to, and, after a safe stop, the
    /// path the robot travelled until at rest (true speed < 1 mm/s) and the most it slid
    /// downhill from there.
    pub fault_start_s: Option<f64>,
    /// (See `fault_start_s`.)
    pub detection_s: Option<f64>,
    /// (See `fault_start_s`.)
    pub reaction: Option<SupervisorState>,
    /// (See `fault_start_s`.)
    pub stop_distance_m: Option<f64>,
    /// (See `fault_start_s`.)
    pub slide_after_stop_m: Option<f64>,
    /// From the first fault until the robot was at rest for good (true speed < 1 mm/s to the
    /// end of the run), whoever stopped it; none when it still moves at the end.
    pub at_rest_after_fault_s: Option<f64>,
    /// Every change of the supervisor's state, with its cause.
    pub supervisor_events: Vec<SupervisorEvent>,
    /// What the timeline's bus events did to the robot bus's traffic (lockstep).
    pub bus_faults: Option<cmor_bus::BusFaultCounts>,
    /// Pose fixes the controller's estimator rejected (beyond its gate, or frozen).
    pub pose_fixes_rejected: u64,
    /// Frames of another master the controller saw (NMT, SYNC, RPDO, SDO requests).
    #[serde(default)]
    pub foreign_frames: u64,
    /// Gyro samples the controller left out as frozen (the same rate many samples in a row).
    #[serde(default)]
    pub gyro_samples_frozen: u64,
    /// Written as the sentence a person reads (`heartbeat of node 0x01 lost`).
    #[serde(serialize_with = "as_sentence")]
    pub stop_reason: Option<StopReason>,
    /// Frames the robot bus carried.
    pub robot_bus_frames: u64,
    /// Frames the test bus carried.
    pub test_bus_frames: u64,
    /// Frames the two cores could not decode.
    pub decode_errors: u64,
    /// What the robot bus's traffic would cost a real bus at the scenario's bitrate.
    pub bus: BusLoadMetrics,
    /// The EtherCAT cycle, on a run over EtherCAT (`[bus] kind = "ethercat"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ethercat: Option<EthercatMetrics>,
}

/// What the EtherCAT segment did, cycle by cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct EthercatMetrics {
    /// Where the segment was.
    #[serde(default)]
    pub link: EthercatLink,
    /// Cycles whose LRW came back with every SubDevice's working counter.
    pub cycles_complete: u64,
    /// Cycles whose LRW came back short.
    pub cycles_short_wkc: u64,
    /// Cycles whose LRW did not come back.
    pub cycles_lost: u64,
    /// Frames the segment passed, bring-up included.
    pub frames: u64,
    /// The longest cyclic frame (the LRW of the process image and the state checks).
    pub cycle_frame_bytes: usize,
    /// Its round trip on the wire: 100 Mbit/s out, every SubDevice's forwarding out and back.
    pub cycle_frame_round_trip_us: f64,
    /// In real time: the control loop's timing (start jitter against its deadlines, the cycle
    /// with its LRW round trip through the segment's thread).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub real_time: Option<cmor_realtime::TimingFigures>,
    /// How the drives' outputs met their SYNC0 events (the drives apply them there).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sync0: Option<Sync0Metrics>,
}

/// The drives' SYNC0 events over a run, all drives together.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Sync0Metrics {
    /// SYNC0 events in OP that applied new outputs.
    pub applied: u64,
    /// SYNC0 events in OP, after the first outputs, that found none new (a missed cycle: the
    /// drive kept its old set-point).
    pub without_new_outputs: u64,
    /// Outputs replaced by the next LRW's before a SYNC0 applied them.
    pub overwritten: u64,
    /// From the outputs' arrival to the SYNC0 that applied them: median and longest (µs, to
    /// 10 µs).
    pub margin_p50_us: f64,
    /// (See `margin_p50_us`.)
    pub margin_max_us: f64,
}

impl Sync0Metrics {
    /// From the segment's figures; `None` when no SYNC0 applied anything.
    pub fn of(stats: &cmor_ethercat::sync0_stats::Sync0Stats) -> Option<Self> {
        let p50 = stats.margin_quantile_ns(0.5)?;
        Some(Self {
            applied: stats.applied,
            without_new_outputs: stats.without_new_outputs,
            overwritten: stats.overwritten,
            margin_p50_us: p50 as f64 / 1e3,
            margin_max_us: stats.max_margin_ns as f64 / 1e3,
        })
    }
}

/// Where a run's EtherCAT segment was.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EthercatLink {
    /// In the harness's process, frames handed over in memory.
    #[default]
    InProcess,
    /// `drive-emulator --ethercat` at the far end of a veth pair, raw Ethernet.
    Veth,
}

impl EthercatLink {
    /// In a sentence.
    pub fn describe(self) -> &'static str {
        match self {
            Self::InProcess => "in process",
            Self::Veth => "two programs over veth",
        }
    }
}

impl EthercatMetrics {
    /// Cycles that did not bring every SubDevice's data.
    pub fn misfits(&self) -> u64 {
        self.cycles_short_wkc + self.cycles_lost
    }
}

/// One change of the supervisor's state.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct SupervisorEvent {
    /// When.
    pub at_s: f64,
    /// The state it went to.
    pub state: SupervisorState,
    /// Why, as a sentence.
    pub cause: String,
}

fn as_sentence<S: serde::Serializer>(reason: &Option<StopReason>, serializer: S) -> Result<S::Ok, S::Error> {
    match reason {
        Some(reason) => serializer.collect_str(reason),
        None => serializer.serialize_none(),
    }
}

/// Streams per-cycle errors into [`Metrics`] without storing them.
#[derive(Debug, Clone, Default)]
pub struct MetricsAccumulator {
    metrics: Metrics,
    sum_sq: [f64; 5],
}

impl MetricsAccumulator {
    /// Nothing measured yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// One tracking cycle past the settling time.
    pub fn add(&mut self, truth: &Pose, reference: &Pose) {
        let error = TrackingError::between(truth, reference);
        let (dx, dy) = (reference.x_m - truth.x_m, reference.y_m - truth.y_m);
        for (sum, value) in
            self.sum_sq.iter_mut().zip([error.longitudinal_m, error.lateral_m, error.heading_rad, dx, dy])
        {
            *sum += value * value;
        }
        let m = &mut self.metrics;
        m.samples += 1;
        let position_error = dx.hypot(dy);
        m.max_position_error_m = m.max_position_error_m.max(position_error);
        m.final_position_error_m = position_error;
        m.final_heading_error_rad = error.heading_rad;
        m.max_heading_error_rad = m.max_heading_error_rad.max(error.heading_rad.abs());
    }

    /// The metrics the accumulator does not compute, to fill in.
    pub fn metrics_mut(&mut self) -> &mut Metrics {
        &mut self.metrics
    }

    /// The metrics, with the RMSEs of what was added.
    pub fn finish(mut self) -> Metrics {
        let n = self.metrics.samples.max(1) as f64;
        let [xe, ye, heading, x, y] = self.sum_sq.map(|s| (s / n).sqrt());
        let m = &mut self.metrics;
        (m.rmse_xe_m, m.rmse_ye_m, m.rmse_heading_rad, m.rmse_x_m, m.rmse_y_m) = (xe, ye, heading, x, y);
        self.metrics
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_lateral_offset_gives_that_rmse_and_zero_longitudinal() {
        let mut accumulator = MetricsAccumulator::new();
        for k in 0..10 {
            let reference = Pose::new(k as f64 * 0.01, 0.0, 0.0);
            let truth = Pose::new(k as f64 * 0.01, -0.02, 0.0);
            accumulator.add(&truth, &reference);
        }
        let metrics = accumulator.finish();
        assert!((metrics.rmse_ye_m - 0.02).abs() < 1e-12 && metrics.rmse_xe_m.abs() < 1e-12);
        assert!((metrics.rmse_y_m - 0.02).abs() < 1e-12 && (metrics.max_position_error_m - 0.02).abs() < 1e-12);
    }
}
