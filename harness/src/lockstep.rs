//! The lockstep runner: controller and emulator cores on one thread, on a virtual clock paced
//! by the SYNC period, with every frame carried by a medium of `cmor-bus` through the same
//! encode/decode as on a real bus. Same scenario and seed, same results, to the byte.
//!
//! One cycle at `t = k·T`: the controller ticks (RPDOs, then SYNC); the emulator advances its
//! plant to `t`; the robot bus advances to `t`; then, batch by batch, the cores' frames go onto
//! the buses and the buses deliver them, until a batch delivers nothing — the emulator
//! answering the SYNC with its TPDOs and the ground truth, the controller taking them in for
//! tick k+1.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use cmor_bus::{BusFaultCounts, BusKind, BusLoadMetrics, CanBus, FrameSource, InstantBus, Medium, TappedFrame};
use cmor_controller::{Controller, Phase};
use cmor_drive_emulator::Emulator;
use cmor_protocol::test_bus::TestMessage;
use cmor_recorder::messages::LogLevel;
use cmor_scenario::{LoopProgram, ScenarioVariant};

use crate::measure::{RunEnd, RunMeasure, outcome};
use crate::recording::RunRecorder;
use crate::run::{MAX_ROUNDS_PER_CYCLE, RunError, RunOptions, RunOutcome, Sample, Truth, cores};
/// An arbitrated bus carries at most ~25 frames in 1 ms at 1 Mbit/s; far more in one cycle is
/// a protocol loop (a long period at a high bitrate is covered with room to spare).
const MAX_ARBITRATED_FRAMES_PER_CYCLE: usize = 1 << 20;

/// Which side of the robot bus goes silent: the stand-in, in lockstep, for a process killed
/// mid-run (its frames stop; the other side's keep flowing).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Silence {
    /// The controller's frames stop.
    Controller,
    /// The emulator's frames stop.
    Emulator,
}

/// The two cores, their buses and the ground truth, stepped one control cycle at a time.
#[derive(Debug)]
pub struct Lockstep {
    /// The controller core.
    pub controller: Controller,
    /// The emulator core.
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
    /// The cores and buses `variant` describes, before the first cycle.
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

    /// The ground truth as of the last cycle.
    pub fn truth(&self) -> Truth {
        self.truth
    }

    /// From now on, frames sent by this side are lost.
    pub fn silence(&mut self, side: Silence) {
        self.silenced = Some(side);
    }

    /// Frames the robot bus has carried.
    pub fn robot_bus_frames(&self) -> u64 {
        self.robot_bus.frames_carried()
    }

    /// Frames the test bus has carried.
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
pub fn run(variant: &ScenarioVariant, options: RunOptions) -> Result<RunOutcome, RunError> {
    run_recorded(variant, options, None)
}

/// Run one scenario variant, handing every frame and cycle to `recorder` when there is one.
/// The recorder is told of phase changes, the end and the verdicts; the caller finishes it.
pub fn run_recorded(
    variant: &ScenarioVariant,
    options: RunOptions,
    mut recorder: Option<&mut RunRecorder>,
) -> Result<RunOutcome, RunError> {
    let scenario = &variant.scenario;
    if scenario.bus.kind == cmor_bus::Fieldbus::Ethercat {
        return crate::ethercat_run::run_recorded(variant, options, recorder);
    }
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
    let mut outcome = outcome(variant, metrics, simulated, interrupted, samples, recorder);
    outcome.configured = lockstep.controller.configuration_written().to_vec();
    Ok(outcome)
}
