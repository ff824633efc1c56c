//! Recording a run: every frame of both buses and the decoded signals into one MCAP file (and
//! each bus into a candump log where asked), written on a thread of their own so that the loop waits for
//! neither JSON nor zstd.
//!
//! The loop hands over its frames, cycles and log lines in batches; the writer thread decodes
//! the robot bus as the controller sees it (drive status, magnet forces) and writes the topics
//! of [`cmor_recorder::topics`]. A run over EtherCAT hands over its link's frames instead, kept
//! on `/ethercat/frames` and in a pcapng file, and its decoded process data.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, mpsc};
use std::thread::JoinHandle;
use std::time::Duration;

use cmor_bus::BusKind;
use cmor_controller::Phase;
use cmor_controller::wrap_angle;
use cmor_protocol::Frame;
use cmor_protocol::network::RobotNetwork;
use cmor_protocol::robot::RobotMessage;
use cmor_recorder::candump::CandumpLog;
use cmor_recorder::mcap_file::{DEFAULT_CHUNK_BYTES, RecordingSummary};
use cmor_recorder::messages::{
    AdhesionMargin, CanFrame, Cia402State, ControllerState, CycleTiming, DriveStates, EthercatDirection, EthercatFrame,
    FrameSource, LogLevel, MagnetForces, Phase as PhaseMessage, Slip, SupervisorState, TrackingError, Wheel, Wheels,
    log_line, planar_pose,
};
use cmor_recorder::pcapng::PcapngWriter;
use cmor_recorder::topics::Topic;
use cmor_recorder::{ChunkCompression, McapRecording, RecordError, RecordingMetadata};

use crate::live::LiveView;
use crate::log_capture::{CapturedEvent, RunCapture, start_capture, stop_capture, take_captured};
use crate::run::Sample;
use crate::scene::Scene;
use cmor_bus::TappedFrame;
use cmor_scenario::ScenarioVariant;

/// File names inside a run's folder.
pub const MCAP_FILE: &str = "recording.mcap";
/// The robot bus's candump log.
pub const ROBOT_CANDUMP_FILE: &str = "robot.candump.log";
/// The test bus's candump log.
pub const TEST_CANDUMP_FILE: &str = "test.candump.log";
/// The EtherCAT link's frames of a run over EtherCAT, for Wireshark (its EtherCAT dissector).
pub const ETHERCAT_PCAPNG_FILE: &str = "ethercat.pcapng";
/// The interface names the candump logs carry: where the buses are on a vcan bench.
pub const ROBOT_INTERFACE: &str = "vcan0";
/// (See `ROBOT_INTERFACE`.)
pub const TEST_INTERFACE: &str = "vcan1";

/// Cycles per batch handed to the writer thread.
const BATCH_CYCLES: usize = 64;
/// Cycles per batch while a live view watches: what it sees lags the loop by a batch.
const LIVE_BATCH_CYCLES: usize = 5;
/// Batches in flight before the loop waits for the writer.
const BATCHES_IN_FLIGHT: usize = 64;

/// What the loop hands to the recorder that is not a frame or a cycle.
#[derive(Debug, Clone)]
enum Note {
    /// An EtherCAT frame, as sent (`request`) or as it came back.
    EthercatFrame {
        at: Duration,
        request: bool,
        bytes: Vec<u8>,
    },
    /// What a cycle's EtherCAT inputs said, decoded.
    EthercatInputs {
        at: Duration,
        inputs: cmor_controller::EthercatInputs,
    },
    Log {
        at: Duration,
        level: LogLevel,
        message: String,
    },
    /// A `tracing` event from the cores or the harness, at the cycle it happened in.
    Traced {
        at: Duration,
        event: CapturedEvent,
    },
}

/// Where a cycle or a note falls among the batch's frames.
#[derive(Debug, Clone, Copy)]
enum Mark {
    Cycle,
    Note,
}

/// A batch of events, kept by kind so that frames (twenty a cycle) are copied in bulk and
/// nothing is allocated per cycle; `marks` keeps the order they came in.
#[derive(Debug, Default)]
struct Batch {
    frames: Vec<TappedFrame>,
    cycles: Vec<CycleRecord>,
    notes: Vec<Note>,
    /// Each cycle and note in order, with the number of frames that came before it.
    marks: Vec<(usize, Mark)>,
}

impl Batch {
    fn with_capacity() -> Self {
        Self {
            frames: Vec::with_capacity(BATCH_CYCLES * 32),
            cycles: Vec::with_capacity(BATCH_CYCLES),
            notes: Vec::new(),
            marks: Vec::with_capacity(BATCH_CYCLES * 2),
        }
    }

    fn is_empty(&self) -> bool {
        self.frames.is_empty() && self.marks.is_empty()
    }

    fn clear(&mut self) {
        self.frames.clear();
        self.cycles.clear();
        self.notes.clear();
        self.marks.clear();
    }

    fn mark(&mut self, mark: Mark) {
        self.marks.push((self.frames.len(), mark));
    }

    /// Hand every event to `writer`, in the order it came, and empty the batch.
    fn drain_into(&mut self, writer: &mut Writer) -> Result<(), RecordError> {
        let (mut frames, mut cycles, mut notes) = (0, 0, 0);
        for &(frames_before, mark) in &self.marks {
            for tapped in &self.frames[frames..frames_before] {
                writer.frame(tapped)?;
            }
            frames = frames_before;
            match mark {
                Mark::Cycle => {
                    let record = &self.cycles[cycles];
                    writer.cycle(&record.sample, record.compute, record.robot_frames, record.test_frames)?;
                    cycles += 1;
                }
                Mark::Note => {
                    writer.note(&self.notes[notes])?;
                    notes += 1;
                }
            }
        }
        for tapped in &self.frames[frames..] {
            writer.frame(tapped)?;
        }
        self.clear();
        Ok(())
    }
}

/// One cycle's signals.
#[derive(Debug, Clone)]
pub struct CycleRecord {
    /// The cycle's telemetry and truth.
    pub sample: Sample,
    /// Its wall-clock compute time.
    pub compute: Duration,
    /// Robot-bus frames in it.
    pub robot_frames: u32,
    /// Test-bus frames in it.
    pub test_frames: u32,
}

/// Options of a recording.
#[derive(Debug, Clone)]
pub struct RecordingOptions {
    /// Bytes of messages per MCAP chunk.
    pub chunk_bytes: usize,
    /// Close the open chunk when it has been open this long (wall time), full or not: what
    /// a killed run can lose. Real-time and process runs set it; a lockstep run's chunks close
    /// by size alone, so its file does not depend on the machine's speed.
    pub max_chunk_age: Option<Duration>,
    /// The robot bus's node ids and drive units, to decode its frames into topics.
    pub network: RobotNetwork,
    /// How the MCAP's chunks are compressed.
    pub compression: ChunkCompression,
    /// Also write each bus as a candump log (the MCAP holds every frame already; `harness
    /// export RUN candump` writes the logs from it).
    pub candump: bool,
    /// The plane's tilt from the horizontal, for the 3-D scene (0 on a kinematic plant).
    pub plane_tilt_rad: f64,
    /// Publish every message to this live view as it is written.
    pub live: Option<Arc<LiveView>>,
    /// Hold the loop to this many run seconds per wall-clock second (a lockstep run watched
    /// live); as fast as it runs when `None`.
    pub pace: Option<f64>,
}

impl Default for RecordingOptions {
    fn default() -> Self {
        Self {
            chunk_bytes: DEFAULT_CHUNK_BYTES,
            compression: ChunkCompression::default(),
            max_chunk_age: None,
            network: RobotNetwork::default(),
            candump: false,
            plane_tilt_rad: 0.0,
            live: None,
            pace: None,
        }
    }
}

impl RecordingOptions {
    /// For runs on the wall clock: a chunk at least every second.
    pub fn real_time() -> Self {
        Self { max_chunk_age: Some(Duration::from_secs(1)), ..Self::default() }
    }
}

/// A recording in progress.
#[derive(Debug)]
pub struct RunRecorder {
    batch: Batch,
    sender: Option<mpsc::SyncSender<Batch>>,
    /// Emptied batches coming back from the writer, to be filled again without allocating.
    recycled: mpsc::Receiver<Batch>,
    writer: Option<JoinHandle<Result<RecordingSummary, RecordError>>>,
    mcap_path: PathBuf,
    /// This run's queue of captured `tracing` events.
    capture: RunCapture,
    batch_cycles: usize,
    /// With a pace: when the run started on the wall clock, and the pace.
    paced: Option<(std::time::Instant, f64)>,
}

/// The MCAP metadata of a run: the scenario as written and as resolved, the project version,
/// the seed and the law.
pub fn run_metadata(variant: &ScenarioVariant, mode: &str) -> RecordingMetadata {
    let scenario = &variant.scenario;
    let mut metadata = RecordingMetadata::new();
    let resolved = toml::to_string(scenario).unwrap_or_else(|error| format!("# not serialisable: {error}"));
    metadata.insert(
        "scenario".into(),
        BTreeMap::from([
            ("name".into(), variant.name.clone()),
            ("source".into(), variant.source.display().to_string()),
            ("text".into(), cmor_config_file::text::read(&variant.source).unwrap_or_default()),
            ("resolved_toml".into(), resolved),
        ]),
    );
    metadata.insert(
        "run".into(),
        BTreeMap::from([
            ("project".into(), "cmor-hil".into()),
            ("version".into(), env!("CARGO_PKG_VERSION").into()),
            ("mode".into(), mode.into()),
            ("seed".into(), scenario.seed.to_string()),
            ("law".into(), scenario.controller.law.name().into()),
            ("control_period_s".into(), scenario.control_period_s.to_string()),
            ("duration_s".into(), scenario.duration_s.to_string()),
        ]),
    );
    metadata
}

impl RunRecorder {
    /// Start recording into `dir` (created if needed).
    pub fn start(dir: &Path, metadata: RecordingMetadata, options: &RecordingOptions) -> Result<Self, RecordError> {
        std::fs::create_dir_all(dir).map_err(|source| RecordError::Io { path: dir.to_path_buf(), source })?;
        let mcap_path = dir.join(MCAP_FILE);
        let mut mcap = McapRecording::create(&mcap_path, &metadata, options.chunk_bytes, options.compression)?;
        if let Some(live) = &options.live {
            let live = Arc::clone(live);
            mcap.set_tap(Box::new(move |topic, at, encoded| live.publish(topic, at, encoded)));
        }
        let robot_log = BusLog::new(options.candump.then(|| dir.join(ROBOT_CANDUMP_FILE)), ROBOT_INTERFACE);
        let test_log = BusLog::new(options.candump.then(|| dir.join(TEST_CANDUMP_FILE)), TEST_INTERFACE);
        let (sender, receiver) = mpsc::sync_channel::<Batch>(BATCHES_IN_FLIGHT);
        let (recycle, recycled) = mpsc::channel::<Batch>();
        let max_chunk_age = options.max_chunk_age;
        let network = options.network.clone();
        let scene = Scene::new(options.plane_tilt_rad);
        let pcapng_path = dir.join(ETHERCAT_PCAPNG_FILE);
        let writer = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                let mut writer = Writer::new(mcap, robot_log, test_log, network, pcapng_path, scene);
                let mut chunk_opened = std::time::Instant::now();
                for mut batch in receiver {
                    batch.drain_into(&mut writer)?;
                    let _ = recycle.send(batch);
                    // A batch is a few tens of ms of the run: what a crash may lose of the logs.
                    writer.flush_logs()?;
                    if max_chunk_age.is_some_and(|age| chunk_opened.elapsed() >= age) {
                        writer.mcap.flush()?;
                        chunk_opened = std::time::Instant::now();
                    }
                }
                writer.finish()
            })
            .map_err(|source| RecordError::Io { path: mcap_path.clone(), source })?;
        let capture = start_capture();
        Ok(Self {
            batch: Batch::with_capacity(),
            sender: Some(sender),
            recycled,
            writer: Some(writer),
            mcap_path,
            capture,
            batch_cycles: if options.live.is_some() { LIVE_BATCH_CYCLES } else { BATCH_CYCLES },
            paced: options.pace.filter(|pace| *pace > 0.0).map(|pace| (std::time::Instant::now(), pace)),
        })
    }

    /// Frames, in bus order.
    pub fn frames(&mut self, frames: impl IntoIterator<Item = TappedFrame>) {
        self.batch.frames.extend(frames);
    }

    /// Every frame of `frames`, moved in one copy (the lockstep runner's tap).
    pub fn frames_from(&mut self, frames: &mut Vec<TappedFrame>) {
        self.batch.frames.append(frames);
    }

    /// One cycle's signals.
    pub fn cycle(&mut self, sample: Sample, compute: Duration, robot_frames: u32, test_frames: u32) {
        let captured = take_captured(self.capture);
        if !captured.is_empty() {
            let at = Duration::from_secs_f64(sample.controller.at_s.max(0.0));
            for event in captured {
                self.batch.notes.push(Note::Traced { at, event });
                self.batch.mark(Mark::Note);
            }
        }
        let at_s = sample.controller.at_s;
        self.batch.cycles.push(CycleRecord { sample, compute, robot_frames, test_frames });
        self.batch.mark(Mark::Cycle);
        if self.batch.cycles.len() >= self.batch_cycles {
            self.send_batch();
        }
        if let Some((started, pace)) = self.paced
            && at_s.is_finite()
            && at_s > 0.0
        {
            let due = started + Duration::from_secs_f64(at_s / pace);
            if let Some(wait) = due.checked_duration_since(std::time::Instant::now()) {
                std::thread::sleep(wait);
            }
        }
    }

    /// An EtherCAT frame at run time `at`: as the MainDevice sent it (`request`) or as it came
    /// back. On `/ethercat/frames` and in `ethercat.pcapng`.
    pub fn ethercat_frame(&mut self, at: Duration, request: bool, bytes: &[u8]) {
        self.batch.notes.push(Note::EthercatFrame { at, request, bytes: bytes.to_vec() });
        self.batch.mark(Mark::Note);
    }

    /// What a cycle's EtherCAT inputs brought the controller, decoded: the drive states, the
    /// wheel speeds and the magnet forces, as a CAN run's are decoded from its frames.
    pub fn ethercat_inputs(&mut self, at: Duration, inputs: cmor_controller::EthercatInputs) {
        self.batch.notes.push(Note::EthercatInputs { at, inputs });
        self.batch.mark(Mark::Note);
    }

    /// A log line at run time `at`.
    pub fn log(&mut self, at: Duration, level: LogLevel, message: impl Into<String>) {
        self.batch.notes.push(Note::Log { at, level, message: message.into() });
        self.batch.mark(Mark::Note);
    }

    fn send_batch(&mut self) {
        if self.batch.is_empty() {
            return;
        }
        let empty = self.recycled.try_recv().unwrap_or_else(|_| Batch::with_capacity());
        let batch = std::mem::replace(&mut self.batch, empty);
        if let Some(sender) = &self.sender {
            // A writer that stopped has an error waiting for `finish`.
            if sender.send(batch).is_err() {
                self.sender = None;
            }
        }
    }

    /// Hand over what is left, close the files and return what was written.
    pub fn finish(mut self) -> Result<RecordingSummary, RecordError> {
        stop_capture(self.capture);
        self.send_batch();
        self.sender = None;
        match self.writer.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) | None => Err(RecordError::Io {
                path: self.mcap_path.clone(),
                source: std::io::Error::other("the recorder thread panicked"),
            }),
        }
    }
}

impl Drop for RunRecorder {
    /// A recorder dropped on an error path still closes its files.
    fn drop(&mut self) {
        stop_capture(self.capture);
        if self.writer.is_some() {
            self.send_batch();
            self.sender = None;
            if let Some(writer) = self.writer.take() {
                let _ = writer.join();
            }
        }
    }
}

/// A bus's candump log where one was asked for (`path`), created with the bus's first frame:
/// a run over EtherCAT, whose robot bus carries no CAN frames, leaves no empty log behind.
struct BusLog {
    path: Option<PathBuf>,
    interface: &'static str,
    log: Option<CandumpLog>,
}

impl BusLog {
    fn new(path: Option<PathBuf>, interface: &'static str) -> Self {
        Self { path, interface, log: None }
    }

    fn write(&mut self, at: Duration, frame: &Frame) -> Result<(), RecordError> {
        let Some(path) = &self.path else {
            return Ok(());
        };
        let log = match &mut self.log {
            Some(log) => log,
            None => self.log.insert(CandumpLog::create(path, self.interface)?),
        };
        log.write(at, frame)
    }

    fn flush(&mut self) -> Result<(), RecordError> {
        self.log.as_mut().map_or(Ok(()), CandumpLog::flush)
    }
}

/// The writer thread's state.
struct Writer {
    network: RobotNetwork,
    mcap: McapRecording,
    robot_log: BusLog,
    test_log: BusLog,
    statuswords: [u16; 4],
    states_recorded: Option<[u16; 4]>,
    actual_rad_s: [f64; 4],
    torque_permille: [i16; 4],
    last_phase: Option<PhaseMessage>,
    /// The frame message, filled again for every frame (its `data` keeps its allocation).
    frame: CanFrame,
    /// Opened with a run's first EtherCAT frame: a CAN run leaves none.
    pcapng: Option<PcapngWriter<std::io::BufWriter<std::fs::File>>>,
    pcapng_path: PathBuf,
    scene: Scene,
}

impl Writer {
    fn new(
        mcap: McapRecording,
        robot_log: BusLog,
        test_log: BusLog,
        network: RobotNetwork,
        pcapng_path: PathBuf,
        scene: Scene,
    ) -> Self {
        Self {
            network,
            mcap,
            robot_log,
            test_log,
            statuswords: [0; 4],
            states_recorded: None,
            actual_rad_s: [0.0; 4],
            torque_permille: [0; 4],
            last_phase: None,
            frame: CanFrame::default(),
            pcapng: None,
            pcapng_path,
            scene,
        }
    }

    fn note(&mut self, note: &Note) -> Result<(), RecordError> {
        match note {
            Note::EthercatFrame { at, request, bytes } => self.ethercat_frame(*at, *request, bytes),
            Note::EthercatInputs { at, inputs } => self.ethercat_inputs(*at, inputs),
            Note::Log { at, level, message } => self.log(*at, *level, message.clone()),
            Note::Traced { at, event } => self.mcap.write(
                Topic::Log,
                *at,
                &log_line(
                    *at,
                    event.level,
                    event.message.clone(),
                    event.target.clone(),
                    event.file.clone(),
                    event.line,
                ),
            ),
        }
    }

    fn ethercat_frame(&mut self, at: Duration, request: bool, bytes: &[u8]) -> Result<(), RecordError> {
        let direction = if request { EthercatDirection::Request } else { EthercatDirection::Answer };
        let message = EthercatFrame { direction: direction.into(), data: bytes.to_vec() };
        self.mcap.write(Topic::EthercatFrames, at, &message)?;
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| RecordError::Io { path, source }
        };
        if self.pcapng.is_none() {
            let file = std::fs::File::create(&self.pcapng_path).map_err(io(&self.pcapng_path))?;
            let writer = PcapngWriter::new(std::io::BufWriter::new(file)).map_err(io(&self.pcapng_path))?;
            self.pcapng = Some(writer);
        }
        let time_us = u64::try_from(at.as_micros()).unwrap_or(u64::MAX);
        match &mut self.pcapng {
            Some(pcapng) => pcapng.frame(time_us, bytes).map_err(io(&self.pcapng_path)),
            None => Ok(()),
        }
    }

    fn ethercat_inputs(&mut self, at: Duration, inputs: &cmor_controller::EthercatInputs) -> Result<(), RecordError> {
        self.statuswords = inputs.statuswords;
        self.actual_rad_s = inputs.velocity_rad_s;
        self.torque_permille = inputs.torque_permille;
        for wheel in cmor_protocol::robot::Wheel::ALL {
            let group_forces_n = inputs.group_forces_n[wheel.index()];
            let message = MagnetForces {
                wheel: Wheel::from(wheel).into(),
                group_forces_n: group_forces_n.to_vec(),
                total_n: group_forces_n.iter().sum(),
            };
            self.mcap.write(Topic::Adhesion, at, &message)?;
        }
        Ok(())
    }

    fn log(&mut self, at: Duration, level: LogLevel, message: String) -> Result<(), RecordError> {
        self.mcap.write(Topic::Log, at, &log_line(at, level, message, "harness".into(), String::new(), 0))
    }

    fn frame(&mut self, tapped: &TappedFrame) -> Result<(), RecordError> {
        let frame = &tapped.frame;
        let topic = match tapped.bus {
            BusKind::Robot => Topic::RobotBus,
            BusKind::Test => Topic::TestBus,
        };
        let message = &mut self.frame;
        message.source = match tapped.source {
            cmor_bus::FrameSource::Controller => FrameSource::Controller,
            cmor_bus::FrameSource::Emulator => FrameSource::Emulator,
            cmor_bus::FrameSource::Injected => FrameSource::Injected,
        }
        .into();
        message.id = frame.id().raw();
        message.is_extended = frame.id().is_extended();
        message.dlc = frame.data().len() as u32;
        message.data.clear();
        message.data.extend_from_slice(frame.data());
        self.mcap.write(topic, tapped.at, &self.frame)?;
        match tapped.bus {
            BusKind::Robot => {
                self.robot_log.write(tapped.at, frame)?;
                self.decode_robot_frame(tapped.at, frame)
            }
            BusKind::Test => self.test_log.write(tapped.at, frame),
        }
    }

    /// What the controller's side of the bus says about the drives and the magnets.
    fn decode_robot_frame(&mut self, at: Duration, frame: &Frame) -> Result<(), RecordError> {
        match self.network.decode(frame) {
            Ok(RobotMessage::DriveStatus(status)) => {
                self.statuswords[status.wheel.index()] = status.statusword.0;
                self.actual_rad_s[status.wheel.index()] = status.velocity_actual_rad_s;
                Ok(())
            }
            Ok(RobotMessage::DrivePosition(position)) => {
                self.torque_permille[position.wheel.index()] = position.torque_actual_permille;
                Ok(())
            }
            Ok(RobotMessage::MagnetForces(forces)) => {
                let message = MagnetForces {
                    wheel: Wheel::from(forces.wheel).into(),
                    group_forces_n: forces.group_forces_n.to_vec(),
                    total_n: forces.group_forces_n.iter().sum(),
                };
                self.mcap.write(Topic::Adhesion, at, &message)
            }
            _ => Ok(()),
        }
    }

    fn cycle(
        &mut self,
        sample: &Sample,
        compute: Duration,
        robot_frames: u32,
        test_frames: u32,
    ) -> Result<(), RecordError> {
        let telemetry = &sample.controller;
        let truth = &sample.truth;
        let at = Duration::from_secs_f64(telemetry.at_s);
        let reference = telemetry.reference.pose;
        self.mcap.write(
            Topic::ReferencePose,
            at,
            &planar_pose(at, reference.x_m, reference.y_m, reference.heading_rad),
        )?;
        if let Some(estimate) = telemetry.estimate {
            self.mcap.write(
                Topic::EstimatedPose,
                at,
                &planar_pose(at, estimate.x_m, estimate.y_m, estimate.heading_rad),
            )?;
        }
        self.mcap.write(
            Topic::TruePose,
            at,
            &planar_pose(at, truth.pose.x_m, truth.pose.y_m, truth.pose.heading_rad),
        )?;
        let scene = self.scene.true_pose(at, truth.pose.x_m, truth.pose.y_m, truth.pose.heading_rad);
        if let Some(transforms) = &scene.transforms {
            self.mcap.write(Topic::Transforms, at, transforms)?;
        }
        if let Some(update) = &scene.scene {
            self.mcap.write(Topic::Scene, at, update)?;
        }
        let (dx_m, dy_m) = (reference.x_m - truth.pose.x_m, reference.y_m - truth.pose.y_m);
        self.mcap.write(
            Topic::TrackingError,
            at,
            &TrackingError {
                law_x_e_m: telemetry.law_error.longitudinal_m,
                law_y_e_m: telemetry.law_error.lateral_m,
                law_theta_e_rad: telemetry.law_error.heading_rad,
                true_x_error_m: dx_m,
                true_y_error_m: dy_m,
                true_position_error_m: dx_m.hypot(dy_m),
                true_heading_error_rad: wrap_angle(reference.heading_rad - truth.pose.heading_rad),
            },
        )?;
        self.mcap.write(
            Topic::Slip,
            at,
            &Slip {
                p_hat: telemetry.p_hat,
                p_true: truth.mean_p(),
                true_slip_ratio_right: truth.slip_ratio_right,
                true_slip_ratio_left: truth.slip_ratio_left,
                p_hat_right: telemetry.slip.map_or(f64::NAN, |slip| slip.p_right),
                p_hat_left: telemetry.slip.map_or(f64::NAN, |slip| slip.p_left),
                lateral_hat_m_s: telemetry.slip.map_or(f64::NAN, |slip| slip.lateral_m_s),
                true_lateral_m_s: truth.lateral_speed_m_s.unwrap_or(f64::NAN),
                gyro_bias_hat_rad_s: telemetry.slip.and_then(|slip| slip.gyro_bias_rad_s).unwrap_or(f64::NAN),
            },
        )?;
        if let (Some(holding_margin), Some(min_normal_load_n)) = (truth.holding_margin, truth.min_normal_load_n) {
            self.mcap.write(
                Topic::AdhesionMargin,
                at,
                &AdhesionMargin {
                    holding_margin,
                    min_normal_load_n,
                    lateral_speed_m_s: truth.lateral_speed_m_s.unwrap_or(f64::NAN),
                    yaw_rate_rad_s: truth.yaw_rate_rad_s.unwrap_or(f64::NAN),
                },
            )?;
        }
        self.mcap.write(
            Topic::Wheels,
            at,
            &Wheels {
                commanded_right_rad_s: telemetry.setpoints.right_rad_s,
                commanded_left_rad_s: telemetry.setpoints.left_rad_s,
                actual_rad_s: self.actual_rad_s.to_vec(),
                torque_actual_permille: self.torque_permille.iter().map(|&t| i32::from(t)).collect(),
                speed_limited: telemetry.saturation.speed,
                acceleration_limited: telemetry.saturation.accel,
            },
        )?;
        if self.states_recorded != Some(self.statuswords) {
            self.states_recorded = Some(self.statuswords);
            let states = self
                .statuswords
                .iter()
                .map(|&word| Cia402State::from(cmor_protocol::cia402::Statusword(word).state()).into())
                .collect();
            self.mcap.write(
                Topic::DriveStates,
                at,
                &DriveStates { states, statuswords: self.statuswords.iter().map(|&word| u32::from(word)).collect() },
            )?;
        }
        let (phase, stop_reason) = match telemetry.phase {
            Phase::SafeStop { reason } => (PhaseMessage::SafeStop, Some(reason.to_string())),
            Phase::Configuring => (PhaseMessage::Configuring, None),
            Phase::Enabling => (PhaseMessage::Enabling, None),
            Phase::Tracking => (PhaseMessage::Tracking, None),
        };
        if self.last_phase != Some(phase) {
            let level = if stop_reason.is_some() { LogLevel::Warning } else { LogLevel::Info };
            let name = phase.label();
            let text = match &stop_reason {
                Some(reason) => format!("controller phase {name}: {reason}"),
                None => format!("controller phase {name}"),
            };
            self.log(at, level, text)?;
            self.last_phase = Some(phase);
        }
        let supervisor = match telemetry.supervisor {
            cmor_controller::SupervisorState::Boot => SupervisorState::Boot,
            cmor_controller::SupervisorState::Tracking => SupervisorState::Tracking,
            cmor_controller::SupervisorState::Degraded => SupervisorState::Degraded,
            cmor_controller::SupervisorState::SafeStop => SupervisorState::SafeStop,
        };
        self.mcap.write(
            Topic::ControllerState,
            at,
            &ControllerState {
                phase: phase.into(),
                stop_reason,
                trajectory_time_s: telemetry.trajectory_time_s,
                command_speed_m_s: telemetry.command.speed_m_s,
                command_yaw_rate_rad_s: telemetry.command.yaw_rate_rad_s,
                guarded: telemetry.guarded,
                supervisor: supervisor.into(),
            },
        )?;
        self.mcap.write(
            Topic::Timing,
            at,
            &CycleTiming { compute_us: compute.as_secs_f64() * 1e6, robot_frames, test_frames },
        )
    }

    fn flush_logs(&mut self) -> Result<(), RecordError> {
        self.robot_log.flush()?;
        self.test_log.flush()
    }

    fn finish(mut self) -> Result<RecordingSummary, RecordError> {
        self.flush_logs()?;
        if let Some(pcapng) = self.pcapng.take() {
            use std::io::Write as _;
            let path = self.pcapng_path.clone();
            pcapng.finish().and_then(|mut out| out.flush()).map_err(|source| RecordError::Io { path, source })?;
        }
        self.mcap.finish()
    }
}
