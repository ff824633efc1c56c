//! A scenario in real time in one process: the controller and the emulator on threads of their
//! own, each driven at absolute deadlines by [`cmor_realtime::run`], over in-process broadcast
//! buses; the harness thread measures and records as the lockstep runner does. The cores are
//! the same; only the clock and the carrier differ. (Over SocketCAN, as two programs, see the
//! `controller` and `drive-emulator` binaries.)

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use cmor_bus::Received;
use cmor_bus::{BusKind, FrameSource, FrameTransport, TappedFrame, ThreadBus, TransportError};
use cmor_controller::Controller;
use cmor_drive_emulator::EmulatorCore;
use cmor_protocol::Frame;
use cmor_realtime::{AbsoluteClock, BusPort, PeriodicCore, TimingFigures};
use cmor_recorder::messages::LogLevel;

use crate::observer::{Observed, Observer};
use crate::recording::RunRecorder;
use crate::run::{RealTimeFigures, RunError, RunOptions, RunOutcome, cores};
use cmor_scenario::ScenarioVariant;

/// Why a real-time run could not be done. (Each variant's fields are what its message says.)
#[derive(Debug, thiserror::Error)]
#[allow(missing_docs)]
pub enum RealTimeError {
    #[error(transparent)]
    Setup(#[from] RunError),
    #[error("{scenario}: {core}: {source}")]
    Bus { scenario: String, core: &'static str, source: TransportError },
    #[error("{scenario}: the {core} thread panicked")]
    Panicked { scenario: String, core: &'static str },
    #[error("{scenario}: {source}")]
    Socketcand { scenario: String, source: cmor_can_hub::HubError },
}

/// A port that reports every frame it sends, with its source and the run's time.
struct Tapped {
    inner: Arc<dyn FrameTransport>,
    bus: BusKind,
    source: FrameSource,
    clock: AbsoluteClock,
    events: mpsc::Sender<Observed>,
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
        let _ = self.events.send(Observed::Frame(tapped));
        self.inner.send(frame)
    }

    fn receive(&self, timeout: Duration) -> Result<Option<Received>, TransportError> {
        self.inner.receive(timeout)
    }
}

struct ControllerCore {
    controller: Controller,
    clock: AbsoluteClock,
    events: mpsc::Sender<Observed>,
}

impl PeriodicCore for ControllerCore {
    fn tick(&mut self, now: Duration) {
        self.controller.tick(now);
        let _ = self.events.send(Observed::Cycle(Box::new(*self.controller.telemetry()), self.clock.now()));
    }
    fn handle(&mut self, _bus: usize, frame: &Frame, now: Duration) {
        let _ = self.controller.handle(frame, now);
    }
    fn poll_transmit(&mut self) -> Option<(usize, Frame)> {
        self.controller.poll_transmit().map(|frame| (0, frame))
    }
}

fn tapped(
    inner: Arc<dyn FrameTransport>,
    bus: BusKind,
    source: FrameSource,
    clock: AbsoluteClock,
    events: &mpsc::Sender<Observed>,
) -> BusPort {
    BusPort { port: Arc::new(Tapped { inner, bus, source, clock, events: events.clone() }) }
}

/// Run one scenario variant in real time (its duration in wall-clock time).
pub fn run_realtime(
    variant: &ScenarioVariant,
    options: RunOptions,
    recorder: Option<&mut RunRecorder>,
) -> Result<RunOutcome, RealTimeError> {
    run_realtime_with(variant, options, recorder, None)
}

/// [`run_realtime`], with a socketcand endpoint on the robot bus at `socketcand` where given:
/// what its clients send is tapped as injected frames.
pub fn run_realtime_with(
    variant: &ScenarioVariant,
    options: RunOptions,
    mut recorder: Option<&mut RunRecorder>,
    socketcand: Option<std::net::SocketAddr>,
) -> Result<RunOutcome, RealTimeError> {
    let scenario = &variant.scenario;
    let name = variant.name.clone();
    if scenario.bus.kind == cmor_bus::Fieldbus::Ethercat && socketcand.is_none() {
        return Ok(crate::ethercat_run::run_realtime(variant, options, recorder)?);
    }
    crate::run::refuse_ethercat(variant)?;
    crate::run::refuse_bus_faults(variant)?;
    crate::run::refuse_process_crashes(variant)?;
    let (controller, emulator) = cores(variant)?;
    let period = scenario.control_period();
    let duration = Duration::from_secs_f64(scenario.duration_s);
    let robot = ThreadBus::new("robot");
    let test = ThreadBus::new("test");
    // The harness's own port on the test bus, as on a bench: the emulator sends to someone.
    let _harness_test = test.attach();
    let clock = AbsoluteClock::start();
    let (events, incoming) = mpsc::channel::<Observed>();
    let controller_ports = [tapped(Arc::new(robot.attach()), BusKind::Robot, FrameSource::Controller, clock, &events)];
    let emulator_ports = [
        tapped(Arc::new(robot.attach()), BusKind::Robot, FrameSource::Emulator, clock, &events),
        tapped(Arc::new(test.attach()), BusKind::Test, FrameSource::Emulator, clock, &events),
    ];
    // Dropped when both cores have ended (its port's sender with it), which disconnects its
    // clients and lets the event loop end.
    let mut hub = match socketcand {
        Some(address) => {
            let port = tapped(Arc::new(robot.attach()), BusKind::Robot, FrameSource::Injected, clock, &events);
            let hub = cmor_can_hub::Hub::start(port.port, "robot", address)
                .map_err(|source| RealTimeError::Socketcand { scenario: name.clone(), source })?;
            tracing::warn!(address = %hub.address(), "socketcand endpoint on the robot bus: `< open robot >`");
            Some(hub)
        }
        None => None,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let emulator_stop = Arc::clone(&stop);
    // The cores' events go into this run's recording.
    let capture = crate::log_capture::current_run();
    let emulator_thread = std::thread::Builder::new()
        .name("emulator".into())
        .spawn(move || {
            crate::log_capture::enter(capture);
            let mut core = EmulatorCore::new(emulator);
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
            crate::log_capture::enter(capture);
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
    // Ends when both cores' threads have ended and dropped their senders (and the socketcand
    // endpoint, which outlives neither, its own).
    loop {
        let event = match incoming.recv_timeout(Duration::from_millis(100)) {
            Ok(event) => event,
            Err(mpsc::RecvTimeoutError::Timeout) => {
                if emulator_thread.is_finished() && controller_thread.is_finished() {
                    drop(hub.take());
                }
                continue;
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        };
        if options.stop.is_some_and(|s| s.load(Ordering::Relaxed)) && !interrupted {
            interrupted = true;
            stop.store(true, Ordering::Relaxed);
        }
        match event {
            Observed::Frame(tapped) => observer.frame(tapped, recorder.as_deref_mut()),
            Observed::Cycle(telemetry, at) => {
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
        rpdo_to_applied: emulator.stats().rpdo_to_applied.percentiles(),
    });
    Ok(result)
}
