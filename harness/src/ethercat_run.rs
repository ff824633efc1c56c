//! The runners over EtherCAT: the controller as ethercrab's MainDevice
//! ([`cmor_controller::EthercatController`]) and the robot's segment in process
//! ([`cmor_drive_emulator::EthercatHardware`]). ethercrab's own PDU loop runs unchanged; its
//! frames are handed to the segment as bytes and the answers handed back.
//!
//! In **lockstep** ([`run_recorded`]) the frames pass at the cycle's virtual time, so the result
//! depends on the scenario and its seed only. In **real time** ([`run_realtime`]) the segment
//! answers on a thread of its own at wall-clock time, as the hardware would, while the control
//! loop runs on absolute deadlines and its timing is measured. Each cycle: the plant advances
//! to the cycle's time, then the controller's cycle (one LRW). The ground truth comes from the
//! plant, as the test bus carries it on CAN, and the run is measured and judged by the same code
//! as the CAN runners'.

use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Duration;

use cmor_controller::CyclePhase;
use cmor_controller::{EthercatController, EthercatCounters};
use cmor_drive_emulator::{EmulatorConfig, EthercatHardware};
use cmor_realtime::{AbsoluteClock, TimingRecorder};
use cmor_scenario::ScenarioVariant;
use ethercrab::{MainDevice, MainDeviceConfig, PduRx, PduStorage, PduTx, RetryBehaviour, Timeouts};

use cmor_protocol::drive_profile::DriveProfile;
use cmor_recorder::messages::LogLevel;
use std::time::Instant;

use crate::measure::{RunEnd, RunMeasure, outcome};
use crate::metrics::{EthercatLink, EthercatMetrics, Sync0Metrics};
use crate::recording::RunRecorder;
use crate::run::{RunError, RunOptions, RunOutcome, Sample, Truth};

/// Frames in flight at once, and the largest (a full Ethernet frame's payload and more).
type Storage = PduStorage<16, { PduStorage::element_size(1100) }>;

/// A run over EtherCAT: the outcome, and the link's own figures.
#[derive(Debug)]
pub struct EthercatRun {
    /// As every runner's.
    pub outcome: RunOutcome,
    /// Cycles with a complete, short or no working counter.
    pub link: EthercatCounters,
    /// Frames the segment passed (bring-up and cycles).
    pub frames: u64,
}

/// Runs `variant` over EtherCAT in lockstep, the emulated hardware as the scenario describes
/// it, handing every cycle to `recorder` when there is one (the caller finishes it).
pub fn run_recorded(
    variant: &ScenarioVariant,
    options: RunOptions,
    recorder: Option<&mut RunRecorder>,
) -> Result<RunOutcome, RunError> {
    Ok(run_inner(variant, emulator_of(variant)?, options, recorder, Pace::Lockstep)?.outcome)
}

/// Runs `variant` over EtherCAT in real time (its duration in wall-clock time): the segment on
/// a thread of its own, the control loop on absolute deadlines; the loop's timing goes into the
/// EtherCAT metrics.
pub fn run_realtime(
    variant: &ScenarioVariant,
    options: RunOptions,
    recorder: Option<&mut RunRecorder>,
) -> Result<RunOutcome, RunError> {
    Ok(run_inner(variant, emulator_of(variant)?, options, recorder, Pace::RealTime)?.outcome)
}

/// The emulated hardware of a scenario over EtherCAT.
pub(crate) fn emulator_of(variant: &ScenarioVariant) -> Result<EmulatorConfig, RunError> {
    refuse_what_ethercat_does_not_carry(variant)?;
    variant.scenario.emulator_config().map_err(|source| RunError::Scenario { scenario: variant.name.clone(), source })
}

/// CAN's faults and the CAN-only drive profiles, refused by name.
fn refuse_what_ethercat_does_not_carry(variant: &ScenarioVariant) -> Result<(), RunError> {
    let scenario = &variant.scenario;
    if let Some((index, fault)) = scenario.faults.iter().enumerate().next() {
        return Err(RunError::FaultNeedsCan { scenario: variant.name.clone(), index, kind: fault.name() });
    }
    if scenario.hardware.drive_profile != DriveProfile::Cmor {
        let profile = scenario.hardware.drive_profile.to_string();
        return Err(RunError::DriveProfileNeedsCan { scenario: variant.name.clone(), profile });
    }
    Ok(())
}

/// How a run's time passes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pace {
    /// Virtual time, a cycle after the other as fast as they compute.
    Lockstep,
    /// Wall-clock time, on absolute deadlines.
    RealTime,
}

/// Runs `variant` over EtherCAT in lockstep on the emulated hardware `emulator` (for its
/// segment faults, which scenarios do not yet carry).
pub fn run_on(
    variant: &ScenarioVariant,
    emulator: EmulatorConfig,
    options: RunOptions,
) -> Result<EthercatRun, RunError> {
    run_inner(variant, emulator, options, None, Pace::Lockstep)
}

fn run_inner(
    variant: &ScenarioVariant,
    emulator: EmulatorConfig,
    options: RunOptions,
    mut recorder: Option<&mut RunRecorder>,
    pace: Pace,
) -> Result<EthercatRun, RunError> {
    let scenario = &variant.scenario;
    let name = || variant.name.clone();
    let mut controller = EthercatController::new(scenario.controller_config())
        .map_err(|source| RunError::Controller { scenario: name(), source })?;
    let hardware = EthercatHardware::new(emulator).map_err(|source| RunError::Emulator { scenario: name(), source })?;
    let hardware = Arc::new(Mutex::new(hardware));
    let clock_ns = Arc::new(AtomicU64::new(0));
    let passed = Arc::new(Mutex::new(Passed::default()));
    // The link's frames, for a recording: as sent and as they came back.
    let captured: Option<Captured> = recorder.is_some().then(Default::default);
    let storage = Box::new(Storage::new());
    let (tx, rx, pdu_loop) = storage.try_split().expect("a new storage splits");
    let runtime = tokio::runtime::Builder::new_current_thread().enable_time().build().expect("a tokio runtime");
    let period = scenario.control_period();
    let cycles = (scenario.duration_s / scenario.control_period_s).round() as u64;
    let wall = AbsoluteClock::start();
    let link = InProcessLink {
        tx,
        rx,
        hardware: Arc::clone(&hardware),
        clock: match pace {
            Pace::Lockstep => LinkClock::Virtual(Arc::clone(&clock_ns)),
            Pace::RealTime => LinkClock::Wall(wall),
        },
        passed: Arc::clone(&passed),
        captured: captured.clone(),
        lost: None,
    };
    let hand_over = |recorder: &mut Option<&mut RunRecorder>, at: Duration| {
        if let (Some(recorder), Some(captured)) = (recorder.as_deref_mut(), &captured) {
            for (request, bytes) in captured.lock().expect("the link does not panic").drain(..) {
                recorder.ethercat_frame(at, request, &bytes);
            }
        }
    };
    let run = async {
        // ethercrab's PDU timeouts run on wall time, its frames on the virtual clock. Every
        // answer is there by the run's next poll (see below), so a frame not answered then is
        // lost, and waiting ethercrab's 30 ms of wall time for it would only slow a run down.
        // But ethercrab starts a frame's timer when it queues the frame, and a thread that
        // waits for a core between that and the link's next poll finds it expired before the
        // frame was ever sent: a retry sends it then. A retry of a frame the segment lost is
        // lost again without a pass (the link drops it), so retries change no outcome.
        // Its other timeouts (EEPROM, mailbox, state changes) wrap loops of such frames and
        // expire on wall time alone: long ones, so that a busy machine does not fail a
        // bring-up whose every frame was answered at once.
        let patient = Duration::from_secs(5);
        let timeouts = Timeouts {
            pdu: Duration::from_millis(2),
            eeprom: patient,
            mailbox_echo: patient,
            mailbox_response: patient,
            state_transition: patient,
            ..Timeouts::default()
        };
        let config = MainDeviceConfig { retry_behaviour: RetryBehaviour::Count(2), ..MainDeviceConfig::default() };
        // In real time the frames pass at wall-clock time and ethercrab's own timeouts are the
        // ones that hold, as on the robot.
        let (timeouts, config) = match pace {
            Pace::Lockstep => (timeouts, config),
            Pace::RealTime => (Timeouts::default(), MainDeviceConfig::default()),
        };
        let main_device = MainDevice::new(pdu_loop, timeouts, config);
        let clock = &*clock_ns;
        if let Some(recorder) = recorder.as_deref_mut() {
            let started = format!("run {} ({}) over EtherCAT started", variant.name, scenario.controller.law.name());
            recorder.log(Duration::ZERO, LogLevel::Info, started);
        }
        let group = controller
            .bring_up(&main_device, || match pace {
                Pace::Lockstep => clock.load(Ordering::Relaxed),
                Pace::RealTime => u64::try_from(wall.now().as_nanos()).unwrap_or(u64::MAX),
            })
            .await
            .map_err(|source| RunError::Ethercat { scenario: name(), source });
        hand_over(&mut recorder, Duration::ZERO);
        let group = group?;
        let mut measure = RunMeasure::new(variant);
        let mut samples = Vec::new();
        let mut truth = Truth::default();
        let mut interrupted = false;
        let mut cycle_frame_bytes = 0;
        // Real time: the cycles' deadlines start after the bring-up, on the wall clock.
        let first = match pace {
            Pace::Lockstep => Duration::ZERO,
            Pace::RealTime => wall.now(),
        };
        let mut timing = TimingRecorder::new(period);
        // The cycles keep the drives' SYNC0 where the controller wants it after each LRW, by
        // the distributed clock (the loop's clock and the segment's DC time differ by an
        // offset): in lockstep the whole error is taken out at once (it is exact and
        // constant), in real time a quarter of it each cycle, so that one late frame does not
        // move the loop.
        let mut phase = CyclePhase::default();
        for k in 1..=cycles {
            if options.stop.is_some_and(|stop| stop.load(Ordering::Relaxed)) {
                interrupted = true;
                break;
            }
            let now = phase.shifted(first + period * k as u32);
            if pace == Pace::RealTime {
                wall.sleep_until(now);
            }
            let woke = wall.now();
            let started = recorder.is_some().then(Instant::now);
            clock_ns.store(u64::try_from(now.as_nanos()).unwrap_or(u64::MAX), Ordering::Relaxed);
            hardware.lock().expect("the link does not panic").advance(now);
            *passed.lock().expect("the link does not panic") = Passed::default();
            controller.cycle(&main_device, &group, now).await;
            // A cycle that woke late says how late the loop was, not where the clocks are.
            let on_time = pace == Pace::Lockstep || woke.saturating_sub(now) < period / 4;
            if let Some(error_ns) = controller.sync0_phase_error_ns().filter(|_| on_time) {
                phase.correct(error_ns, if pace == Pace::Lockstep { 1 } else { 4 }, period);
            }
            if pace == Pace::RealTime {
                timing.sent();
                timing.cycle(woke.saturating_sub(now), wall.now().saturating_sub(woke));
            }
            let this_cycle = *passed.lock().expect("the link does not panic");
            cycle_frame_bytes = cycle_frame_bytes.max(this_cycle.longest_bytes);
            for message in hardware.lock().expect("the link does not panic").truth_messages() {
                truth.apply(message);
            }
            let telemetry = *controller.telemetry();
            hand_over(&mut recorder, now);
            if let Some(recorder) = recorder.as_deref_mut() {
                recorder.ethercat_inputs(now, *controller.last_inputs());
                let compute = started.map(|s| s.elapsed()).unwrap_or_default();
                recorder.cycle(Sample { controller: telemetry, truth }, compute, this_cycle.frames, 0);
            }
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
        let end = RunEnd {
            counters: controller.counters(),
            phase: controller.phase(),
            final_p_hat: controller.telemetry().p_hat,
            truth,
            robot_bus_frames: 0,
            test_bus_frames: 0,
            emulator_decode_errors: 0,
            interrupted,
        };
        let simulated = measure.last_at();
        let mut metrics = measure.metrics(scenario.control_period_s, &end);
        let hardware = hardware.lock().expect("the link does not panic");
        let link = controller.link_counters();
        let frames = hardware.segment().frames();
        metrics.robot_bus_frames = frames;
        metrics.ethercat = Some(EthercatMetrics {
            link: EthercatLink::InProcess,
            cycles_complete: link.good_cycles,
            cycles_short_wkc: link.short_wkc_cycles,
            cycles_lost: link.lost_cycles,
            frames,
            cycle_frame_bytes,
            cycle_frame_round_trip_us: hardware.segment().round_trip_ns(cycle_frame_bytes) as f64 / 1e3,
            real_time: (pace == Pace::RealTime).then(|| timing.figures(wall.now().saturating_sub(first))),
            sync0: Sync0Metrics::of(&hardware.segment().sync0_stats()),
        });
        let outcome = outcome(variant, metrics, simulated, interrupted, samples, recorder);
        Ok(EthercatRun { outcome, link, frames })
    };
    match pace {
        // The link and the run in one task: the run's frames wake it, the link answers them.
        // The link is polled first, so a frame sent in one poll is answered before the run
        // looks at it again: an answer is never late, however long the thread waits for a
        // core, and a PDU timeout means a lost frame only.
        Pace::Lockstep => runtime.block_on(async {
            tokio::pin!(run);
            tokio::select! {
                biased;
                () = link => unreachable!("the link never ends"),
                result = &mut run => result,
            }
        }),
        // The segment on a thread of its own, answering as frames come, until the run is over.
        Pace::RealTime => {
            let over = AtomicBool::new(false);
            std::thread::scope(|scope| {
                let segment = std::thread::Builder::new()
                    .name("ethercat-segment".into())
                    .spawn_scoped(scope, || {
                        let runtime = tokio::runtime::Builder::new_current_thread()
                            .enable_time()
                            .build()
                            .expect("a tokio runtime");
                        runtime.block_on(async {
                            let ended = async {
                                while !over.load(Ordering::Relaxed) {
                                    tokio::time::sleep(Duration::from_millis(10)).await;
                                }
                            };
                            tokio::select! {
                                () = link => unreachable!("the link never ends"),
                                () = ended => {}
                            }
                        });
                    })
                    .map_err(|_| RunError::NoThread { scenario: name(), what: "EtherCAT segment" })?;
                let result = runtime.block_on(run);
                over.store(true, Ordering::Relaxed);
                let _ = segment.join();
                result
            })
        }
    }
}

/// Frames the link passed, for a recording: `true` as sent, `false` as they came back.
type Captured = Arc<Mutex<Vec<(bool, Vec<u8>)>>>;

/// What passed the segment during a cycle.
#[derive(Debug, Clone, Copy, Default)]
struct Passed {
    frames: u32,
    longest_bytes: usize,
}

/// When a frame passes the segment.
#[derive(Debug, Clone)]
enum LinkClock {
    /// The cycle's virtual time (lockstep).
    Virtual(Arc<AtomicU64>),
    /// The wall clock, as it arrives (real time).
    Wall(AbsoluteClock),
}

impl LinkClock {
    fn now(&self) -> Duration {
        match self {
            Self::Virtual(ns) => Duration::from_nanos(ns.load(Ordering::Relaxed)),
            Self::Wall(clock) => clock.now(),
        }
    }
}

/// ethercrab's frames handed to the segment at its clock's time, and its answers handed back.
struct InProcessLink<'storage> {
    tx: PduTx<'storage>,
    rx: PduRx<'storage>,
    hardware: Arc<Mutex<EthercatHardware>>,
    clock: LinkClock,
    passed: Arc<Mutex<Passed>>,
    captured: Option<Captured>,
    /// The last frame the segment lost, and when: its retries are lost with it.
    lost: Option<(Duration, Vec<u8>)>,
}

impl Future for InProcessLink<'_> {
    type Output = ();

    fn poll(mut self: Pin<&mut Self>, context: &mut Context<'_>) -> Poll<()> {
        self.tx.replace_waker(context.waker());
        while let Some(frame) = self.tx.next_sendable_frame() {
            let now = self.clock.now();
            let mut answer = None;
            let mut lost = None;
            let last_lost = self.lost.take();
            let hardware = Arc::clone(&self.hardware);
            let passed = Arc::clone(&self.passed);
            let captured = self.captured.clone();
            // A frame the segment cannot parse is answered by nobody, as on the wire: ethercrab
            // times it out.
            let _ = frame.send_blocking(|bytes| {
                if last_lost.as_ref().is_some_and(|(at, frame)| *at == now && frame == bytes) {
                    lost = last_lost.clone();
                    return Ok(bytes.len());
                }
                let mut buffer = bytes.to_vec();
                let mut passed = passed.lock().expect("the runner does not panic");
                passed.frames += 1;
                passed.longest_bytes = passed.longest_bytes.max(bytes.len());
                let passage = hardware.lock().expect("the runner does not panic").process(&mut buffer, now);
                answer = matches!(passage, Ok(cmor_ethercat::Passage::Returned)).then_some(buffer);
                if answer.is_none() {
                    lost = Some((now, bytes.to_vec()));
                }
                if let Some(captured) = &captured {
                    let mut captured = captured.lock().expect("the runner does not panic");
                    captured.push((true, bytes.to_vec()));
                    if let Some(answer) = &answer {
                        captured.push((false, answer.clone()));
                    }
                }
                Ok(bytes.len())
            });
            self.lost = lost;
            if let Some(answer) = answer {
                // An answer ethercrab no longer waits for (timed out) is dropped, as a late one on
                // the wire is.
                let _ = self.rx.receive_frame(&answer);
            }
        }
        Poll::Pending
    }
}
