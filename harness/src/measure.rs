//! What every runner measures of a run, cycle by cycle, whatever carried its frames: tracking
//! errors after the settling time, command peaks, divergence; and the outcome at the end.

use std::time::Duration;

use cmor_controller::Pose;
use cmor_controller::SupervisorState;
use cmor_controller::{ControllerCounters, Phase, Telemetry};
use cmor_recorder::messages::LogLevel;

use crate::metrics::{Metrics, MetricsAccumulator, SupervisorEvent};
use crate::recording::RunRecorder;
use crate::run::{RunOutcome, Sample, Truth};
use crate::verdict::Verdict;
use cmor_scenario::ScenarioVariant;

/// What every runner measures of a run, cycle by cycle: errors against the reference, the
/// supervisor's reaction, the peaks; then the metrics.
#[derive(Debug, Clone)]
pub struct RunMeasure {
    settle_s: f64,
    divergence_m: f64,
    accumulator: MetricsAccumulator,
    tracking_started_s: Option<f64>,
    peak_wheel_command_rad_s: f64,
    peak_yaw_rate_command_rad_s: f64,
    diverged: bool,
    last_at: Duration,
    min_holding_margin: Option<f64>,
    min_normal_load_n: Option<f64>,
    reaction: ReactionMeasure,
}

/// The supervisor's reaction to the fault timeline, from the telemetry's supervisor state.
#[derive(Debug, Clone, Default)]
struct ReactionMeasure {
    fault_start_s: Option<f64>,
    state: SupervisorState,
    events: Vec<SupervisorEvent>,
    detected_at_s: Option<f64>,
    reaction: Option<SupervisorState>,
    /// Whether the supervisor has stopped the robot; the path travelled since, until it came
    /// to rest; where it came to rest, and the most it slid downhill from there.
    stopped: bool,
    last_pose: Option<Pose>,
    stop_distance_m: f64,
    rest_at: Option<Pose>,
    slide_m: f64,
    /// After the first fault: when the robot last moved, and whether it moves now.
    last_moving_s: Option<f64>,
    moving: bool,
}

/// Below this true speed a stopped robot is at rest.
const AT_REST_M_S: f64 = 0.001;

impl ReactionMeasure {
    fn cycle(&mut self, now_s: f64, telemetry: &Telemetry, truth: &Truth) {
        if self.fault_start_s.is_some_and(|start| now_s >= start) {
            self.moving = truth.speed_m_s.hypot(truth.lateral_speed_m_s.unwrap_or(0.0)) >= AT_REST_M_S;
            if self.moving || self.last_moving_s.is_none() {
                self.last_moving_s = Some(now_s);
            }
        }
        let state = telemetry.supervisor;
        if state != self.state {
            let cause = match telemetry.phase {
                Phase::SafeStop { reason } => reason.to_string(),
                _ if state == SupervisorState::Degraded => "pose stale".into(),
                _ => String::new(),
            };
            self.events.push(SupervisorEvent { at_s: now_s, state, cause });
            self.state = state;
            let reacting = matches!(state, SupervisorState::Degraded | SupervisorState::SafeStop);
            if reacting && self.detected_at_s.is_none() && self.fault_start_s.is_some_and(|start| now_s >= start) {
                self.detected_at_s = Some(now_s);
                self.reaction = Some(state);
            }
            if state == SupervisorState::SafeStop {
                self.stopped = true;
            }
        }
        if !self.stopped {
            return;
        }
        let pose = truth.pose;
        match self.rest_at {
            None => {
                if let Some(last) = self.last_pose {
                    self.stop_distance_m += (pose.x_m - last.x_m).hypot(pose.y_m - last.y_m);
                }
                self.last_pose = Some(pose);
                if truth.speed_m_s.hypot(truth.lateral_speed_m_s.unwrap_or(0.0)) < AT_REST_M_S {
                    self.rest_at = Some(pose);
                }
            }
            // Downhill is −y in the plane's frame.
            Some(rest) => self.slide_m = self.slide_m.max(rest.y_m - pose.y_m),
        }
    }

    fn finish(&self, metrics: &mut Metrics) {
        metrics.fault_start_s = self.fault_start_s;
        metrics.detection_s = self.fault_start_s.zip(self.detected_at_s).map(|(start, at)| at - start);
        metrics.reaction = self.reaction;
        metrics.stop_distance_m = self.stopped.then_some(self.stop_distance_m);
        metrics.slide_after_stop_m = self.rest_at.map(|_| self.slide_m);
        metrics.supervisor_events = self.events.clone();
        metrics.at_rest_after_fault_s = match (self.fault_start_s, self.last_moving_s, self.moving) {
            (Some(start), Some(last), false) => Some(last - start),
            _ => None,
        };
    }
}

/// What the end of a run knows besides the cycles: the controller's counters and state, and
/// the traffic.
#[derive(Debug, Clone)]
pub struct RunEnd {
    /// The controller's counters.
    pub counters: ControllerCounters,
    /// The controller's phase at the end.
    pub phase: Phase,
    /// The slip estimate at the end.
    pub final_p_hat: f64,
    /// The truth at the end.
    pub truth: Truth,
    /// Frames the robot bus carried.
    pub robot_bus_frames: u64,
    /// Frames the test bus carried.
    pub test_bus_frames: u64,
    /// Frames the emulator could not decode.
    pub emulator_decode_errors: u64,
    /// Ended by a signal.
    pub interrupted: bool,
}

impl RunMeasure {
    /// Nothing measured yet, for `variant`.
    pub fn new(variant: &ScenarioVariant) -> Self {
        let metrics = variant.scenario.metrics;
        Self {
            settle_s: metrics.settle_s,
            divergence_m: metrics.divergence_m,
            accumulator: MetricsAccumulator::new(),
            tracking_started_s: None,
            peak_wheel_command_rad_s: 0.0,
            peak_yaw_rate_command_rad_s: 0.0,
            diverged: false,
            min_holding_margin: None,
            min_normal_load_n: None,
            reaction: ReactionMeasure { fault_start_s: variant.scenario.first_fault_s(), ..ReactionMeasure::default() },
            last_at: Duration::ZERO,
        }
    }

    /// One cycle. `Err(distance)` when the true pose has left the reference by more than the
    /// divergence limit: the run should end there.
    pub fn cycle(&mut self, now: Duration, telemetry: &Telemetry, truth: &Truth) -> Result<(), f64> {
        self.last_at = now;
        // Adhesion matters from the first cycle on the wall, tracking or not.
        let least = |kept: Option<f64>, value: Option<f64>| match (kept, value) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        self.min_holding_margin = least(self.min_holding_margin, truth.holding_margin);
        self.min_normal_load_n = least(self.min_normal_load_n, truth.min_normal_load_n);
        self.reaction.cycle(now.as_secs_f64(), telemetry, truth);
        if telemetry.phase != Phase::Tracking {
            return Ok(());
        }
        let started = *self.tracking_started_s.get_or_insert(now.as_secs_f64());
        self.peak_wheel_command_rad_s = self
            .peak_wheel_command_rad_s
            .max(telemetry.setpoints.right_rad_s.abs())
            .max(telemetry.setpoints.left_rad_s.abs());
        let yaw = telemetry.command.yaw_rate_rad_s.abs();
        self.peak_yaw_rate_command_rad_s =
            if yaw.is_finite() { self.peak_yaw_rate_command_rad_s.max(yaw) } else { f64::INFINITY };
        if now.as_secs_f64() - started >= self.settle_s {
            self.accumulator.add(&truth.pose, &telemetry.reference.pose);
        }
        let reference = telemetry.reference.pose;
        let error_m = (reference.x_m - truth.pose.x_m).hypot(reference.y_m - truth.pose.y_m);
        if !(error_m <= self.divergence_m) {
            self.diverged = true;
            return Err(error_m);
        }
        Ok(())
    }

    /// The last cycle's time.
    pub fn last_at(&self) -> Duration {
        self.last_at
    }

    /// The metrics, before the runner adds what only it knows (bus load, timing).
    pub fn metrics(mut self, control_period_s: f64, end: &RunEnd) -> Metrics {
        let metrics = self.accumulator.metrics_mut();
        metrics.tracking_started_s = self.tracking_started_s;
        metrics.measured_s = metrics.samples as f64 * control_period_s;
        metrics.final_p_hat = end.final_p_hat;
        metrics.final_true_p = end.truth.mean_p();
        metrics.final_slip_error = (end.final_p_hat - metrics.final_true_p).abs() / metrics.final_true_p;
        metrics.guard_cycles = end.counters.guard_cycles;
        metrics.guard_fraction = end.counters.guard_cycles as f64 / end.counters.tracking_cycles.max(1) as f64;
        metrics.saturated_cycles = end.counters.saturated_cycles;
        metrics.pose_fixes_rejected = end.counters.pose_fixes_rejected;
        metrics.foreign_frames = end.counters.foreign_frames;
        metrics.gyro_samples_frozen = end.counters.gyro_samples_frozen;
        metrics.peak_wheel_command_rad_s = self.peak_wheel_command_rad_s;
        metrics.peak_yaw_rate_command_rad_s = self.peak_yaw_rate_command_rad_s;
        metrics.diverged = self.diverged;
        metrics.min_holding_margin = self.min_holding_margin;
        metrics.min_normal_load_n = self.min_normal_load_n;
        self.reaction.finish(metrics);
        metrics.stop_reason = match end.phase {
            Phase::SafeStop { reason } => Some(reason),
            _ => None,
        };
        metrics.robot_bus_frames = end.robot_bus_frames;
        metrics.test_bus_frames = end.test_bus_frames;
        metrics.decode_errors = end.counters.decode_errors + end.emulator_decode_errors;
        self.accumulator.finish()
    }
}

/// The verdicts on `metrics`, told to the recorder, and the outcome.
pub fn outcome(
    variant: &ScenarioVariant,
    metrics: Metrics,
    simulated: Duration,
    interrupted: bool,
    samples: Vec<Sample>,
    recorder: Option<&mut RunRecorder>,
) -> RunOutcome {
    let scenario = &variant.scenario;
    let verdicts = crate::verdict::verdicts(&scenario.assertions, &metrics);
    if let Some(recorder) = recorder {
        if interrupted {
            recorder.log(simulated, LogLevel::Warning, "interrupted by a signal");
        }
        for verdict in &verdicts {
            let level = match (verdict.passed, verdict.judged) {
                (true, _) => LogLevel::Info,
                (false, true) => LogLevel::Error,
                (false, false) => LogLevel::Warning,
            };
            recorder.log(simulated, level, format!("assertion {}", verdict.describe()));
        }
    }
    RunOutcome {
        scenario: variant.name.clone(),
        source: variant.source.display().to_string(),
        law: scenario.controller.law.name().to_string(),
        seed: scenario.seed,
        control_period_s: scenario.control_period_s,
        duration_s: scenario.duration_s,
        simulated_s: simulated.as_secs_f64(),
        passed: !interrupted && !verdicts.iter().any(Verdict::failed),
        interrupted,
        metrics,
        verdicts,
        samples,
        timing: None,
        configured: Vec::new(),
    }
}
