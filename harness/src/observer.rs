//! What every real-time runner measures and records, from what the cores report: frames as
//! they were sent or received (with their times on the run's clock) and each controller cycle's
//! telemetry with its time.
//!
//! The two cores keep their own deadlines, so the ground truth (sent by the emulator at its
//! ticks) and the reference (the controller's, at its ticks) are not taken at the same instant.
//! Before they are compared, the last true pose is carried forward to the controller's tick
//! along its heading at its speed: at 1 m/s on R = 1.5 m over a 10 ms gap that leaves
//! v²·dt²/(2R) ≈ 0.03 mm, where comparing stale truth would add up to v·dt = 10 mm.

use std::time::Duration;

use cmor_bus::BusKind;
use cmor_controller::{Controller, ControllerCounters, Phase, Telemetry};
use cmor_protocol::cia301::FunctionCode;
use cmor_protocol::test_bus::TestMessage;
use cmor_realtime::Histogram;
use cmor_recorder::messages::LogLevel;

use crate::measure::{RunEnd, RunMeasure, outcome};
use crate::recording::RunRecorder;
use crate::run::{RunOutcome, Sample, Truth};
use cmor_bus::{BusLoad, TappedFrame};
use cmor_scenario::ScenarioVariant;

/// What a real-time runner's cores (threads, or programs read from outside) tell the thread
/// that observes them.
#[derive(Debug)]
pub(crate) enum Observed {
    /// A frame on a bus, with its time on the run's clock.
    Frame(TappedFrame),
    /// A controller cycle's telemetry, with its time on the run's clock.
    Cycle(Box<Telemetry>, Duration),
}

/// One real-time run's measurements and recording so far.
#[derive(Debug)]
pub struct Observer {
    measure: RunMeasure,
    truth: Truth,
    truth_at: Duration,
    keep_samples: bool,
    samples: Vec<Sample>,
    robot_frames: u64,
    test_frames: u64,
    cycle_robot_frames: u32,
    cycle_test_frames: u32,
    /// What the cycles showed, for a controller in another process.
    last_telemetry: Option<Telemetry>,
    seen: ControllerCounters,
    /// The robot bus's traffic through the bit-timing model, a SYNC period at a time.
    bus_load: BusLoad,
    tracking: bool,
    /// The last SYNC's time and the last TPDO after it, and the latencies so far.
    sync_at: Option<Duration>,
    last_tpdo_at: Option<Duration>,
    sync_to_last_tpdo: Histogram,
    /// The drives' node ids, whose TPDOs answer SYNC.
    drive_nodes: [cmor_protocol::cia301::NodeId; 4],
}

impl Observer {
    pub(crate) fn new(variant: &ScenarioVariant, keep_samples: bool) -> Self {
        Self {
            measure: RunMeasure::new(variant),
            truth: Truth::default(),
            truth_at: Duration::ZERO,
            keep_samples,
            samples: Vec::new(),
            robot_frames: 0,
            test_frames: 0,
            cycle_robot_frames: 0,
            cycle_test_frames: 0,
            last_telemetry: None,
            seen: ControllerCounters::default(),
            bus_load: BusLoad::new(variant.scenario.bus, variant.scenario.control_period()),
            tracking: false,
            sync_at: None,
            last_tpdo_at: None,
            sync_to_last_tpdo: Histogram::new(),
            drive_nodes: variant.scenario.network.nodes.drives,
        }
    }

    fn latency(&mut self, tapped: &TappedFrame) {
        match FunctionCode::of(tapped.frame.id()) {
            Ok(FunctionCode::Sync) => {
                // A SYNC period's frames, as one delivery round, through the bit-timing model.
                self.bus_load.end_cycle(self.tracking);
                if let (Some(sync), Some(tpdo)) = (self.sync_at, self.last_tpdo_at) {
                    self.sync_to_last_tpdo.add(tpdo.saturating_sub(sync));
                }
                (self.sync_at, self.last_tpdo_at) = (Some(tapped.at), None);
            }
            // The drives' TPDOs answer SYNC; the sensors' go at their own rates.
            Ok(FunctionCode::Tpdo(_, node)) if self.sync_at.is_some() && self.drive_nodes.contains(&node) => {
                self.last_tpdo_at = Some(tapped.at)
            }
            _ => {}
        }
    }

    /// SYNC → last TPDO over the run.
    pub(crate) fn sync_to_last_tpdo(&self) -> cmor_realtime::Percentiles {
        self.sync_to_last_tpdo.percentiles()
    }

    pub(crate) fn frame(&mut self, tapped: TappedFrame, recorder: Option<&mut RunRecorder>) {
        match tapped.bus {
            BusKind::Robot => {
                self.robot_frames += 1;
                self.cycle_robot_frames += 1;
                self.latency(&tapped);
                self.bus_load.frame(tapped.frame);
            }
            BusKind::Test => {
                self.test_frames += 1;
                self.cycle_test_frames += 1;
                if let Ok(message) = TestMessage::decode(&tapped.frame) {
                    if matches!(message, TestMessage::TruePoseXy { .. }) {
                        self.truth_at = tapped.at;
                    }
                    self.truth.apply(message);
                }
            }
        }
        if let Some(recorder) = recorder {
            recorder.frames([tapped]);
        }
    }

    /// One controller cycle at `at`; `Err(distance)` when the run diverged.
    pub(crate) fn cycle(
        &mut self,
        telemetry: &Telemetry,
        at: Duration,
        recorder: Option<&mut RunRecorder>,
    ) -> Result<(), f64> {
        let truth = carried_forward(&self.truth, at.saturating_sub(self.truth_at));
        let sample = Sample { controller: *telemetry, truth };
        self.last_telemetry = Some(*telemetry);
        self.tracking = telemetry.phase == Phase::Tracking;
        self.seen.cycles += 1;
        if telemetry.phase == Phase::Tracking {
            self.seen.tracking_cycles += 1;
            self.seen.guard_cycles += u64::from(telemetry.guarded);
            self.seen.saturated_cycles += u64::from(telemetry.saturation.speed || telemetry.saturation.accel);
        }
        let diverged = self.measure.cycle(at, telemetry, &truth);
        if let Some(recorder) = recorder {
            recorder.cycle(sample, Duration::ZERO, self.cycle_robot_frames, self.cycle_test_frames);
            if let Err(error_m) = diverged {
                recorder.log(at, LogLevel::Error, format!("diverged: {error_m:.3} m from the reference"));
            }
        }
        (self.cycle_robot_frames, self.cycle_test_frames) = (0, 0);
        if self.keep_samples {
            self.samples.push(sample);
        }
        diverged
    }

    pub(crate) fn end(&self, controller: &Controller, emulator_decode_errors: u64, interrupted: bool) -> RunEnd {
        RunEnd {
            counters: controller.counters(),
            phase: controller.phase(),
            final_p_hat: controller.telemetry().p_hat,
            truth: self.truth,
            robot_bus_frames: self.robot_frames,
            test_bus_frames: self.test_frames,
            emulator_decode_errors,
            interrupted,
        }
    }

    /// A cycle seen after the harness asked the programs to stop: recorded, not measured (its
    /// safe stop is the harness's doing, not the run's).
    pub(crate) fn cycle_after_end(&mut self, telemetry: &Telemetry, recorder: Option<&mut RunRecorder>) {
        if let Some(recorder) = recorder {
            let sample = Sample { controller: *telemetry, truth: self.truth };
            recorder.cycle(sample, Duration::ZERO, self.cycle_robot_frames, self.cycle_test_frames);
        }
        (self.cycle_robot_frames, self.cycle_test_frames) = (0, 0);
    }

    /// The end as the cycles showed it, for a controller in another process: its decode
    /// errors and pose-fix counts are not seen (0).
    pub(crate) fn end_observed(&self, interrupted: bool) -> RunEnd {
        let last = self.last_telemetry;
        RunEnd {
            counters: self.seen,
            phase: last.map_or(Phase::Configuring, |t| t.phase),
            final_p_hat: last.map_or(f64::NAN, |t| t.p_hat),
            truth: self.truth,
            robot_bus_frames: self.robot_frames,
            test_bus_frames: self.test_frames,
            emulator_decode_errors: 0,
            interrupted,
        }
    }

    pub(crate) fn outcome(
        self,
        variant: &ScenarioVariant,
        end: &RunEnd,
        recorder: Option<&mut RunRecorder>,
    ) -> RunOutcome {
        let simulated = self.measure.last_at();
        let bus = self.bus_load.metrics();
        let mut metrics = self.measure.metrics(variant.scenario.control_period_s, end);
        metrics.bus = bus;
        outcome(variant, metrics, simulated, end.interrupted, self.samples, recorder)
    }
}

/// The true pose `gap` later, moving straight on at the true speed.
fn carried_forward(truth: &Truth, gap: Duration) -> Truth {
    let distance_m = truth.speed_m_s * gap.as_secs_f64();
    let (sin, cos) = truth.pose.heading_rad.sin_cos();
    let mut ahead = *truth;
    ahead.pose.x_m += distance_m * cos;
    ahead.pose.y_m += distance_m * sin;
    ahead
}
