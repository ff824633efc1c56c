//! The lockstep runner: controller and emulator cores on one thread, on a virtual clock paced
//! by the SYNC period, with every frame carried by a medium of `cmor-bus` through the same
//! encode/decode as on a real bus. Same scenario and seed, same results, to the byte.
//!
//! One cycle at `t = k·T`: the controller ticks (RPDOs, then SYNC); the emulator advances its
//! plant to `t`; the robot bus advances to `t`; then, batch by batch, the cores' frames go onto
//! the buses and the buses deliver them, until a batch delivers nothing — the emulator
//! answering the SYNC with its TPDOs and the ground truth, the controller taking them in for
//! tick k+1.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use cmor_bus::{BusFaultCounts, BusKind, BusLoadMetrics, CanBus, FrameSource, InstantBus, Medium, TappedFrame};
use cmor_controller::pose::Pose;
use cmor_controller::{Controller, Phase, Telemetry};
use cmor_drive_emulator::Emulator;
use cmor_drive_emulator::slip::slip_parameter;
use cmor_protocol::test_bus::TestMessage;
use serde::Serialize;

use cmor_recorder::topics::LogLevel;

use crate::measure::{RunEnd, RunMeasure, outcome};
use crate::metrics::Metrics;
use crate::recording::RunRecorder;
use crate::verdict::Verdict;
use cmor_scenario::LoopProgram;
use cmor_scenario::ScenarioVariant;

/// Frames exchanged within one cycle are delivered in rounds until the buses are idle; a
/// cycle needing more rounds than this is a protocol loop, not traffic.
const MAX_ROUNDS_PER_CYCLE: usize = 64;
/// An arbitrated bus carries at most ~25 frames in 1 ms at 1 Mbit/s; far more in one cycle is
/// a protocol loop (a long period at a high bitrate is covered with room to spare).
const MAX_ARBITRATED_FRAMES_PER_CYCLE: usize = 1 << 20;

#[derive(Debug, Clone, Copy, Default)]
pub struct LockstepOptions {
    /// Keep one [`Sample`] per cycle in the outcome (for tests and plots).
    pub keep_samples: bool,
    /// Set from elsewhere (a signal handler) to end the run early; the outcome says so.
    pub stop: Option<&'static AtomicBool>,
}

/// The ground truth as decoded from the test bus.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Truth {
    pub pose: Pose,
    pub speed_m_s: f64,
    pub slip_ratio_right: f64,
    pub slip_ratio_left: f64,
    /// The physical plant's: see [`TestMessage::TrueAdhesion`] and [`TestMessage::TrueMotion`].
    pub holding_margin: Option<f64>,
    pub min_normal_load_n: Option<f64>,
    pub lateral_speed_m_s: Option<f64>,
    pub yaw_rate_rad_s: Option<f64>,
}

impl Truth {
    pub(crate) fn apply(&mut self, message: TestMessage) {
        match message {
            TestMessage::TruePoseXy { x_m, y_m } => (self.pose.x_m, self.pose.y_m) = (x_m, y_m),
            TestMessage::TrueHeadingSpeed { heading_rad, speed_m_s } => {
                (self.pose.heading_rad, self.speed_m_s) = (heading_rad, speed_m_s)
            }
            TestMessage::TrueSlip { right_ratio, left_ratio } => {
                (self.slip_ratio_right, self.slip_ratio_left) = (right_ratio, left_ratio)
            }
            TestMessage::TrueAdhesion { holding_margin, min_normal_load_n } => {
                (self.holding_margin, self.min_normal_load_n) = (Some(holding_margin), Some(min_normal_load_n))
            }
            TestMessage::TrueMotion { lateral_speed_m_s, yaw_rate_rad_s } => {
                (self.lateral_speed_m_s, self.yaw_rate_rad_s) = (Some(lateral_speed_m_s), Some(yaw_rate_rad_s))
            }
            TestMessage::SetSlip { .. } => {}
        }
    }

    /// Mean true slip parameter of the two sides.
    pub fn mean_p(&self) -> f64 {
        0.5 * (slip_parameter(self.slip_ratio_right) + slip_parameter(self.slip_ratio_left))
    }
}

/// One cycle of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sample {
    pub controller: Telemetry,
    pub truth: Truth,
}

/// Timing of a real-time run's two cores.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RealTimeFigures {
    pub controller: cmor_realtime::TimingFigures,
    pub emulator: cmor_realtime::TimingFigures,
    /// From each SYNC on the bus to the last drive TPDO answering it, as the harness saw them.
    pub sync_to_last_tpdo: cmor_realtime::Percentiles,
    /// In the emulator: from a drive command's arrival to its application at SYNC.
    pub rpdo_to_applied: cmor_realtime::Percentiles,
}

/// The emulator's latency figures as percentiles (bin edges of 10 µs).
pub fn latency_percentiles(stats: &cmor_drive_emulator::LatencyStats) -> cmor_realtime::Percentiles {
    let us = |q: f64| stats.quantile(q).map_or(f64::NAN, |d| d.as_secs_f64() * 1e6);
    cmor_realtime::Percentiles {
        p50_us: us(0.5),
        p99_us: us(0.99),
        p999_us: us(0.999),
        max_us: stats.max.as_secs_f64() * 1e6,
    }
}

/// A finished run.
#[derive(Debug, Clone, Serialize)]
pub struct RunOutcome {
    pub scenario: String,
    pub source: String,
    pub law: String,
    pub seed: u64,
    pub control_period_s: f64,
    pub duration_s: f64,
    /// Simulated time actually run (shorter when the run diverged).
    pub simulated_s: f64,
    pub metrics: Metrics,
    pub verdicts: Vec<Verdict>,
    pub passed: bool,
    /// Stopped early by a signal: neither passed nor failed on its merits.
    pub interrupted: bool,
    /// Real-time runs: each core's timing figures.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub timing: Option<RealTimeFigures>,
    #[serde(skip)]
    pub samples: Vec<Sample>,
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{scenario}: controller configuration")]
    Controller { scenario: String, source: cmor_config_file::ConfigError },
    #[error("{scenario}: emulator configuration")]
    Emulator { scenario: String, source: cmor_drive_emulator::EmulatorConfigError },
    #[error("{scenario}: {source}")]
    Scenario { scenario: String, source: cmor_scenario::ConfigError },
    #[error("{scenario}: cycle at {at:?} did not settle within {MAX_ROUNDS_PER_CYCLE} delivery rounds")]
    CycleDidNotSettle { scenario: String, at: Duration },
    #[error(
        "{scenario}: faults[{index}] ({kind}) is a bus event, which only the lockstep runner applies, \
         or the fault-gateway program between two SocketCAN buses (harness run --bus … --emulator-bus …)"
    )]
    BusFaultNeedsLockstep { scenario: String, index: usize, kind: &'static str },
    #[error(
        "{scenario}: faults[{index}] (process_crash) runs in lockstep; over SocketCAN only the drive \
         emulator's crash runs (the harness measures by the controller's telemetry), not in --realtime"
    )]
    ProcessCrashNeedsLockstep { scenario: String, index: usize },
    #[error(
        "{scenario}: bus.arbitration is the lockstep runner's model of a real bus; a real-time run's \
         bus (in-process, vcan, or a real CAN interface, which arbitrates by itself) carries frames as it does"
    )]
    ArbitrationNeedsLockstep { scenario: String },
}

/// Refuse a scenario asking for the lockstep runner's arbitrated bus in a runner with a bus of
/// its own.
pub fn refuse_arbitration(variant: &ScenarioVariant) -> Result<(), RunError> {
    if variant.scenario.bus.arbitration {
        return Err(RunError::ArbitrationNeedsLockstep { scenario: variant.name.clone() });
    }
    Ok(())
}

/// Refuse a scenario with `process_crash` events in a runner that does not apply them.
pub fn refuse_process_crashes(variant: &ScenarioVariant) -> Result<(), RunError> {
    match variant.scenario.faults.iter().enumerate().find(|(_, f)| f.crashed_program().is_some()) {
        Some((index, _)) => Err(RunError::ProcessCrashNeedsLockstep { scenario: variant.name.clone(), index }),
        None => Ok(()),
    }
}

/// Refuse a scenario with bus events in a runner that cannot apply them.
pub fn refuse_bus_faults(variant: &ScenarioVariant) -> Result<(), RunError> {
    match variant.scenario.faults.iter().enumerate().find(|(_, f)| f.is_bus()) {
        Some((index, fault)) => {
            Err(RunError::BusFaultNeedsLockstep { scenario: variant.name.clone(), index, kind: fault.name() })
        }
        None => Ok(()),
    }
}

/// The two cores a scenario describes, as every runner starts them.
pub fn cores(variant: &ScenarioVariant) -> Result<(Controller, Emulator), RunError> {
    let scenario = &variant.scenario;
    let name = || variant.name.clone();
    let controller = Controller::new(scenario.controller_config())
        .map_err(|source| RunError::Controller { scenario: name(), source })?;
    let config = scenario.emulator_config().map_err(|source| RunError::Scenario { scenario: name(), source })?;
    let emulator = Emulator::new(config).map_err(|source| RunError::Emulator { scenario: name(), source })?;
    Ok((controller, emulator))
}

/// Which side of the robot bus goes silent: the stand-in, in lockstep, for a process killed
/// mid-run (its frames stop; the other side's keep flowing).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Silence {
    Controller,
    Emulator,
}

/// The two cores, their buses and the ground truth, stepped one control cycle at a time.
#[derive(Debug)]
pub struct Lockstep {
    pub controller: Controller,
    pub emulator: Emulator,
    /// The robot bus: its medium, the timeline's bus events and the load accounting.
    robot_bus: CanBus,
    /// Harness ↔ emulator: always instant, never faulted.
    test_bus: InstantBus,
    truth: Truth,
    silenced: Option<Silence>,
    /// Frames that crossed either bus since they were last moved out ([`Lockstep::tapped_mut`]),
    /// when tapping.
    tapped: Option<Vec<TappedFrame>>,
    /// `process_crash` events: from when which side falls silent.
    crashes: Vec<(Duration, Silence)>,
    period: Duration,
}

impl Lockstep {
    pub fn new(variant: &ScenarioVariant) -> Result<Self, RunError> {
        let scenario = &variant.scenario;
        let (controller, emulator) = cores(variant)?;
        let period = scenario.control_period();
        Ok(Self {
            controller,
            emulator,
            robot_bus: CanBus::new(scenario.bus, period, &scenario.bus_faults(), scenario.seed),
            test_bus: InstantBus::new(),
            truth: Truth::default(),
            silenced: None,
            tapped: None,
            crashes: scenario
                .crashes()
                .into_iter()
                .map(|(start_s, program)| {
                    let side = match program {
                        LoopProgram::Controller => Silence::Controller,
                        LoopProgram::DriveEmulator => Silence::Emulator,
                    };
                    (Duration::from_secs_f64(start_s), side)
                })
                .collect(),
            period,
        })
    }

    pub fn truth(&self) -> Truth {
        self.truth
    }

    /// From now on, frames sent by this side are lost.
    pub fn silence(&mut self, side: Silence) {
        self.silenced = Some(side);
    }

    pub fn robot_bus_frames(&self) -> u64 {
        self.robot_bus.frames_carried()
    }

    pub fn test_bus_frames(&self) -> u64 {
        self.test_bus.frames_carried()
    }

    /// From now on, keep every frame that crosses a bus until moved out ([`Lockstep::tapped_mut`]).
    pub fn tap(&mut self) {
        self.tapped.get_or_insert_with(Vec::new);
    }

    /// The frames tapped since they were last moved out (`Vec::append`, in one copy), in the
    /// order they crossed the buses.
    pub fn tapped_mut(&mut self) -> &mut Vec<TappedFrame> {
        self.tapped.get_or_insert_with(Vec::new)
    }

    /// What the robot bus's traffic so far would cost a real bus (see [`cmor_bus::BusLoad`]).
    pub fn bus_load(&self) -> BusLoadMetrics {
        self.robot_bus.load()
    }

    #[inline(always)]
    fn record(&mut self, bus: BusKind, source: FrameSource, at: Duration, frame: cmor_protocol::Frame) {
        if let Some(tapped) = &mut self.tapped {
            tapped.push(TappedFrame { bus, source, at, frame });
        }
    }

    /// Put a frame on the robot bus as if another node had sent it (can-utils' `cansend`);
    /// both cores receive it at once, past the bus's medium. Returns what each made of it:
    /// (emulator, controller).
    pub fn inject_robot_frame(
        &mut self,
        frame: cmor_protocol::Frame,
        now: Duration,
    ) -> (Result<(), cmor_protocol::DecodeError>, Result<(), cmor_protocol::DecodeError>) {
        self.record(BusKind::Robot, FrameSource::Injected, now, frame);
        (self.emulator.handle(BusKind::Robot, &frame, now), self.controller.handle(&frame, now))
    }

    /// What the bus faults did so far; `None` without bus events.
    pub fn bus_fault_counts(&self) -> Option<BusFaultCounts> {
        self.robot_bus.fault_counts()
    }

    fn flush_controller(&mut self, now: Duration) {
        while let Some(frame) = self.controller.poll_transmit() {
            if self.silenced != Some(Silence::Controller) {
                self.robot_bus.send(FrameSource::Controller, frame, now);
            }
        }
    }

    fn flush_emulator(&mut self, now: Duration) {
        while let Some(outgoing) = self.emulator.poll_transmit() {
            match outgoing.bus {
                BusKind::Robot if self.silenced == Some(Silence::Emulator) => {}
                BusKind::Robot => self.robot_bus.send(FrameSource::Emulator, outgoing.frame, now),
                BusKind::Test => self.test_bus.send(FrameSource::Emulator, outgoing.frame, now),
            }
        }
    }

    /// One control cycle at `now`.
    pub fn step(&mut self, now: Duration) -> Result<(), RunError> {
        // A crashed program's frames stop, as if it were killed. A crashed controller's core
        // stops too (nothing of it may react any more); a crashed emulator's core runs on
        // unheard, because it also hosts the plant, whose physics does not stop.
        if let Some(&(_, side)) = self.crashes.iter().find(|(at, _)| now >= *at) {
            self.silenced = Some(side);
        }
        let controller_alive = !self.crashes.iter().any(|(at, side)| now >= *at && *side == Silence::Controller);
        if controller_alive {
            self.controller.tick(now);
        }
        self.flush_controller(now);
        self.emulator.tick(now);
        self.robot_bus.advance_to(now);
        // What does not cross before the next tick waits for it (on the arbitrated bus).
        let until = now + self.period;
        // A batch is a delivery round on the instant bus, a frame on the arbitrated one; far
        // more in one cycle than the medium can carry is a protocol loop, not traffic.
        let max_batches =
            if self.robot_bus.is_arbitrated() { MAX_ARBITRATED_FRAMES_PER_CYCLE } else { MAX_ROUNDS_PER_CYCLE };
        let mut at = now;
        let mut batches = 0;
        loop {
            self.flush_emulator(at);
            self.flush_controller(at);
            let mut delivered = false;
            while let Some(carried) = self.robot_bus.deliver(until) {
                delivered = true;
                at = carried.at;
                self.record(BusKind::Robot, carried.source, at, carried.frame);
                // Every node but the sender hears it; undecodable frames are counted by the
                // receiving core and the bus goes on.
                if carried.source != FrameSource::Emulator {
                    let _ = self.emulator.handle(BusKind::Robot, &carried.frame, at);
                }
                if carried.source != FrameSource::Controller && controller_alive {
                    let _ = self.controller.handle(&carried.frame, at);
                }
            }
            delivered |= self.deliver_test_bus(at);
            if !delivered {
                self.robot_bus.end_cycle(self.controller.phase() == Phase::Tracking);
                return Ok(());
            }
            batches += 1;
            if batches > max_batches {
                return Err(RunError::CycleDidNotSettle { scenario: String::new(), at: now });
            }
        }
    }

    /// The harness takes in the ground truth; the emulator, the plant commands. Whether the
    /// test bus carried anything.
    #[inline(always)]
    fn deliver_test_bus(&mut self, now: Duration) -> bool {
        let mut delivered = false;
        while let Some(carried) = self.test_bus.deliver(now) {
            delivered = true;
            self.record(BusKind::Test, carried.source, carried.at, carried.frame);
            if carried.source == FrameSource::Emulator {
                if let Ok(message) = TestMessage::decode(&carried.frame) {
                    self.truth.apply(message);
                }
            } else {
                let _ = self.emulator.handle(BusKind::Test, &carried.frame, now);
            }
        }
        delivered
    }
}

/// Run one scenario variant to its end (or its divergence).
pub fn run(variant: &ScenarioVariant, options: LockstepOptions) -> Result<RunOutcome, RunError> {
    run_recorded(variant, options, None)
}

/// Run one scenario variant, handing every frame and cycle to `recorder` when there is one.
/// The recorder is told of phase changes, the end and the verdicts; the caller finishes it.
pub fn run_recorded(
    variant: &ScenarioVariant,
    options: LockstepOptions,
    mut recorder: Option<&mut RunRecorder>,
) -> Result<RunOutcome, RunError> {
    let scenario = &variant.scenario;
    let mut lockstep = Lockstep::new(variant)?;
    if recorder.is_some() {
        lockstep.tap();
    }
    let period = scenario.control_period();
    let cycles = (scenario.duration_s / scenario.control_period_s).round() as u64;
    let mut measure = RunMeasure::new(variant);
    let mut samples = Vec::with_capacity(if options.keep_samples { cycles as usize + 1 } else { 0 });
    let mut interrupted = false;
    if let Some(recorder) = recorder.as_deref_mut() {
        recorder.log(
            Duration::ZERO,
            LogLevel::Info,
            format!("run {} ({}) started", variant.name, scenario.controller.law.name()),
        );
    }

    for k in 0..=cycles {
        if options.stop.is_some_and(|stop| stop.load(Ordering::Relaxed)) {
            interrupted = true;
            break;
        }
        let now = period * k as u32;
        let started = recorder.is_some().then(Instant::now);
        let step = lockstep.step(now).map_err(|error| match error {
            RunError::CycleDidNotSettle { at, .. } => {
                RunError::CycleDidNotSettle { scenario: variant.name.clone(), at }
            }
            other => other,
        });
        let telemetry = *lockstep.controller.telemetry();
        let truth = lockstep.truth();
        if let Some(recorder) = recorder.as_deref_mut() {
            let compute = started.map(|s| s.elapsed()).unwrap_or_default();
            let tapped = lockstep.tapped_mut();
            let test_frames = tapped.iter().filter(|frame| frame.bus == BusKind::Test).count() as u32;
            let robot_frames = tapped.len() as u32 - test_frames;
            recorder.frames_from(tapped);
            recorder.cycle(Sample { controller: telemetry, truth }, compute, robot_frames, test_frames);
            if let Err(error) = &step {
                recorder.log(now, LogLevel::Error, error.to_string());
            }
        }
        step?;
        if options.keep_samples {
            samples.push(Sample { controller: telemetry, truth });
        }
        if let Err(error_m) = measure.cycle(now, &telemetry, &truth) {
            if let Some(recorder) = recorder.as_deref_mut() {
                recorder.log(now, LogLevel::Error, format!("diverged: {error_m:.3} m from the reference"));
            }
            break;
        }
    }

    let controller = &lockstep.controller;
    let end = RunEnd {
        counters: controller.counters(),
        phase: controller.phase(),
        final_p_hat: controller.telemetry().p_hat,
        truth: lockstep.truth(),
        robot_bus_frames: lockstep.robot_bus_frames(),
        test_bus_frames: lockstep.test_bus_frames(),
        emulator_decode_errors: lockstep.emulator.stats().decode_errors,
        interrupted,
    };
    let simulated = measure.last_at();
    let mut metrics = measure.metrics(scenario.control_period_s, &end);
    metrics.bus = lockstep.bus_load();
    metrics.bus_faults = lockstep.bus_fault_counts();
    Ok(outcome(variant, metrics, simulated, interrupted, samples, recorder))
}
