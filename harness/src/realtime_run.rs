//! A scenario in real time in one process: the controller and the emulator on threads of their
//! own, each driven at absolute deadlines by [`cmor_realtime::run`], over in-process broadcast
//! buses; the harness thread measures and records as the lockstep runner does. The cores are
//! the same; only the clock and the carrier differ. (Over SocketCAN, as two programs, see the
//! `controller` and `drive-emulator` binaries.)
//!
//! The two cores keep their own deadlines, so the ground truth (sent by the emulator at its
//! ticks) and the reference (the controller's, at its ticks) are not taken at the same instant.
//! Before they are compared, the last true pose is carried forward to the controller's tick
//! along its heading at its speed: at 1 m/s on R = 1.5 m over a 10 ms gap that leaves
//! v²·dt²/(2R) ≈ 0.03 mm, where comparing stale truth would add up to v·dt = 10 mm.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Mutex, mpsc};
use std::time::Duration;

use cmor_bus::Received;
use cmor_controller::{Controller, ControllerCounters, Phase, Telemetry};
use cmor_drive_emulator::{BusKind, Emulator};
use cmor_protocol::Frame;
use cmor_protocol::cia301::FunctionCode;
use cmor_protocol::robot::Wheel;
use cmor_protocol::test_bus::TestMessage;
use cmor_realtime::{
    AbsoluteClock, BusPort, FrameTransport, Histogram, PeriodicCore, ThreadBus, TimingFigures, TransportError,
};
use cmor_recorder::topics::LogLevel;

use crate::bus_load::BusLoad;
use crate::lockstep::{
    FrameSource, LockstepOptions, RealTimeFigures, RunError, RunOutcome, Sample, TappedFrame, Truth, cores,
    latency_percentiles,
};
use crate::measure::{RunEnd, RunMeasure, outcome};
use crate::recording::RunRecorder;
use crate::scenario::ScenarioVariant;

#[derive(Debug, thiserror::Error)]
pub enum RealTimeError {
    #[error(transparent)]
    Setup(#[from] RunError),
    #[error("{scenario}: {core}: {source}")]
    Bus { scenario: String, core: &'static str, source: TransportError },
    #[error("{scenario}: the {core} thread panicked")]
    Panicked { scenario: String, core: &'static str },
}

/// What the cores' threads tell the harness thread.
enum Event {
    Frame(TappedFrame),
    Cycle(Box<Telemetry>, Duration),
}

/// A port that reports every frame it sends, with its source and the run's time.
struct Tapped {
    inner: Arc<dyn FrameTransport>,
    bus: BusKind,
    source: FrameSource,
    clock: AbsoluteClock,
    events: Mutex<mpsc::Sender<Event>>,
}

impl std::fmt::Debug for Tapped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tapped").field("bus", &self.bus).field("source", &self.source).finish_non_exhaustive()
    }
}

impl FrameTransport for Tapped {
    fn name(&self) -> &str {
        self.inner.name()
    }

    /// The frame is reported before it is sent, so that a reply can never be reported ahead
    /// of what it replies to.
    fn send(&self, frame: &Frame) -> Result<(), TransportError> {
        let tapped = TappedFrame { bus: self.bus, source: self.source, at: self.clock.now(), frame: *frame };
        if let Ok(events) = self.events.lock() {
            let _ = events.send(Event::Frame(tapped));
        }
        self.inner.send(frame)
    }

    fn receive(&self, timeout: Duration) -> Result<Option<Received>, TransportError> {
        self.inner.receive(timeout)
    }
}

struct ControllerCore {
    controller: Controller,
    clock: AbsoluteClock,
    events: mpsc::Sender<Event>,
}

impl PeriodicCore for ControllerCore {
    fn tick(&mut self, now: Duration) {
        self.controller.tick(now);
        let _ = self.events.send(Event::Cycle(Box::new(*self.controller.telemetry()), self.clock.now()));
    }
    fn handle(&mut self, _bus: usize, frame: &Frame, now: Duration) {
        let _ = self.controller.handle(frame, now);
    }
    fn poll_transmit(&mut self) -> Option<(usize, Frame)> {
        self.controller.poll_transmit().map(|frame| (0, frame))
    }
}

/// The emulator as a real-time core: bus 0 is the robot bus, bus 1 the test bus.
#[derive(Debug)]
pub struct EmulatorCore(pub Emulator);

impl PeriodicCore for EmulatorCore {
    fn tick(&mut self, now: Duration) {
        self.0.tick(now);
    }

    fn handle(&mut self, bus: usize, frame: &Frame, now: Duration) {
        let kind = if bus == 1 { BusKind::Test } else { BusKind::Robot };
        if let Err(error) = self.0.handle(kind, frame, now) {
            tracing::warn!(%error, "frame rejected");
        }
    }

    fn poll_transmit(&mut self) -> Option<(usize, Frame)> {
        self.0.poll_transmit().map(|out| (usize::from(out.bus == BusKind::Test), out.frame))
    }
}

fn tapped(
    inner: Arc<dyn FrameTransport>,
    bus: BusKind,
    source: FrameSource,
    clock: AbsoluteClock,
    events: &mpsc::Sender<Event>,
) -> BusPort {
    BusPort { port: Arc::new(Tapped { inner, bus, source, clock, events: Mutex::new(events.clone()) }) }
}

/// Measures and records a real-time run from what its cores report: frames as they were sent,
/// and each controller cycle's telemetry with its time.
#[derive(Debug)]
pub(crate) struct Observer {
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
            Ok(FunctionCode::Tpdo(_, node)) if self.sync_at.is_some() && Wheel::of_drive(node).is_some() => {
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

/// Run one scenario variant in real time (its duration in wall-clock time).
pub fn run_realtime(
    variant: &ScenarioVariant,
    options: LockstepOptions,
    mut recorder: Option<&mut RunRecorder>,
) -> Result<RunOutcome, RealTimeError> {
    let scenario = &variant.scenario;
    let name = variant.name.clone();
    let (controller, emulator) = cores(variant)?;
    let period = scenario.control_period();
    let duration = Duration::from_secs_f64(scenario.duration_s);
    let robot = ThreadBus::new("robot");
    let test = ThreadBus::new("test");
    // The harness's own port on the test bus, as on a bench: the emulator sends to someone.
    let _harness_test = test.attach();
    let clock = AbsoluteClock::start();
    let (events, incoming) = mpsc::channel::<Event>();
    let controller_ports = [tapped(Arc::new(robot.attach()), BusKind::Robot, FrameSource::Controller, clock, &events)];
    let emulator_ports = [
        tapped(Arc::new(robot.attach()), BusKind::Robot, FrameSource::Emulator, clock, &events),
        tapped(Arc::new(test.attach()), BusKind::Test, FrameSource::Emulator, clock, &events),
    ];
    let stop = Arc::new(AtomicBool::new(false));
    let emulator_stop = Arc::clone(&stop);
    let emulator_thread = std::thread::Builder::new()
        .name("emulator".into())
        .spawn(move || {
            let mut core = EmulatorCore(emulator);
            let figures =
                cmor_realtime::run(&mut core, &emulator_ports, period, &emulator_stop, Some(duration + period));
            (figures, core.0)
        })
        .map_err(|_| RealTimeError::Panicked { scenario: name.clone(), core: "emulator" })?;
    let controller_stop = Arc::clone(&stop);
    let controller_events = events.clone();
    let controller_thread = std::thread::Builder::new()
        .name("controller".into())
        .spawn(move || {
            let mut core = ControllerCore { controller, clock, events: controller_events };
            let figures = cmor_realtime::run(&mut core, &controller_ports, period, &controller_stop, Some(duration));
            (figures, core.controller)
        })
        .map_err(|_| RealTimeError::Panicked { scenario: name.clone(), core: "controller" })?;
    drop(events);

    if let Some(recorder) = recorder.as_deref_mut() {
        recorder.log(
            Duration::ZERO,
            LogLevel::Info,
            format!("run {name} ({}) started in real time", scenario.controller.law.name()),
        );
    }
    let mut observer = Observer::new(variant, options.keep_samples);
    let mut interrupted = false;
    // Ends when both cores' threads have ended and dropped their senders.
    for event in incoming {
        if options.stop.is_some_and(|s| s.load(Ordering::Relaxed)) && !interrupted {
            interrupted = true;
            stop.store(true, Ordering::Relaxed);
        }
        match event {
            Event::Frame(tapped) => observer.frame(tapped, recorder.as_deref_mut()),
            Event::Cycle(telemetry, at) => {
                if observer.cycle(&telemetry, at, recorder.as_deref_mut()).is_err() {
                    stop.store(true, Ordering::Relaxed);
                }
            }
        }
    }
    stop.store(true, Ordering::Relaxed);
    let join = |core: &'static str| RealTimeError::Panicked { scenario: name.clone(), core };
    let (controller_figures, controller) = controller_thread.join().map_err(|_| join("controller"))?;
    let (emulator_figures, emulator) = emulator_thread.join().map_err(|_| join("emulator"))?;
    let bus_error = |core: &'static str| {
        let scenario = name.clone();
        move |source| RealTimeError::Bus { scenario, core, source }
    };
    let controller_figures: TimingFigures = controller_figures.map_err(bus_error("controller"))?;
    let emulator_figures: TimingFigures = emulator_figures.map_err(bus_error("emulator"))?;
    let end = observer.end(&controller, emulator.stats().decode_errors, interrupted);
    let sync_to_last_tpdo = observer.sync_to_last_tpdo();
    let mut result = observer.outcome(variant, &end, recorder);
    result.timing = Some(RealTimeFigures {
        controller: controller_figures,
        emulator: emulator_figures,
        sync_to_last_tpdo,
        rpdo_to_applied: latency_percentiles(&emulator.stats().rpdo_to_applied),
    });
    Ok(result)
}
