//! A scenario over real SocketCAN buses with the two programs: the harness writes the run's
//! `controller.toml`, `emulator.toml` and resolved `scenario.toml` (the fault gateway's, and a
//! record of the run), starts `drive-emulator` and then
//! `controller --telemetry` as child processes, taps both buses with sockets of its own, and
//! measures and records as every runner does. At the end (the scenario's duration, a
//! divergence, or SIGINT/SIGTERM) it sends SIGTERM to the controller (which commands quick
//! stop and exits) and then to the emulator, and reads their timing figures.
//!
//! The controller's telemetry lines carry `CLOCK_MONOTONIC` times, the machine's one clock, and
//! the taps take each frame's kernel receive stamp (`SO_TIMESTAMPNS`, on the wall clock) onto
//! the same run clock, so reference and truth are lined up as in the in-process real-time
//! runner. A frame's sender is told by its identifier (the controller sends NMT, SYNC, RPDOs,
//! SDO requests and its own heartbeat; the nodes the rest).

use cmor_drive_emulator::EmulatorFile;
use std::ffi::OsStr;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, SystemTime};

use cmor_bus::BusKind;
use cmor_bus::{Received, SocketCanError, SocketCanPort};
use cmor_controller::ControllerFile;
use cmor_controller::Telemetry;
use cmor_protocol::Frame;
use cmor_protocol::cia301::FunctionCode;
use cmor_protocol::cia301::NodeId;
use cmor_realtime::{TimingFigures, monotonic_now};
use cmor_recorder::messages::LogLevel;

use crate::observer::{Observed, Observer};
use crate::recording::RunRecorder;
use crate::run::{RealTimeFigures, RunOptions, RunOutcome};
use cmor_bus::{BusFaultCounts, FrameSource, TappedFrame};
use cmor_scenario::LoopProgram;
use cmor_scenario::ScenarioVariant;

/// The buses of a bench.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Buses {
    /// The robot bus (e.g. vcan0).
    pub robot: String,
    /// The test bus (e.g. vcan1).
    pub test: String,
    /// The drive emulator's side of the `fault-gateway`, for scenarios with robot-bus faults;
    /// the controller stays on `robot`.
    pub emulator_side: Option<String>,
}

/// Why a run over SocketCAN could not be done. (Each variant's fields are what its message says.)
#[derive(Debug, thiserror::Error)]
#[allow(missing_docs)]
pub enum ProcessRunError {
    #[error(transparent)]
    Bus(#[from] SocketCanError),
    #[error(transparent)]
    Setup(#[from] crate::run::RunError),
    #[error("{scenario}: {source}")]
    Scenario { scenario: String, source: cmor_config_file::ConfigError },
    #[error(
        "the scenario has robot-bus faults: give the emulator's side of the fault gateway with --emulator-bus \
         (e.g. vcan2); the controller stays on --bus"
    )]
    NoGatewayBus,
    #[error("{program} is not next to the harness ({path}); build it: cargo build --release --workspace")]
    MissingProgram { program: &'static str, path: PathBuf },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{program} exited with {status} before the run ended; its stderr:\n{stderr}")]
    ProgramFailed { program: &'static str, status: String, stderr: String },
    #[error(
        "harness run --ethercat creates a network namespace and a veth pair and opens raw sockets in it: it needs \
         root, or the capabilities CAP_SYS_ADMIN, CAP_NET_ADMIN and CAP_NET_RAW (this process lacks {missing})"
    )]
    NeedsPrivileges { missing: String },
    #[error("setting up the EtherCAT link: `{command}` failed: {stderr}")]
    Namespace { command: String, stderr: String },
}

/// Time the emulator gets to open its sockets before the controller starts talking.
pub(crate) const EMULATOR_HEAD_START: Duration = Duration::from_millis(200);
/// How long a program may take to exit after SIGTERM.
const EXIT_GRACE: Duration = Duration::from_secs(5);

pub(crate) fn sibling(program: &'static str) -> Result<PathBuf, ProcessRunError> {
    let harness =
        std::env::current_exe().map_err(|source| ProcessRunError::Io { path: PathBuf::from(program), source })?;
    let path = harness.with_file_name(program);
    if path.is_file() { Ok(path) } else { Err(ProcessRunError::MissingProgram { program, path }) }
}

/// Who sent a robot-bus frame, by its identifier (`controller`: the controller's node id).
fn robot_source(frame: &Frame, controller: NodeId) -> FrameSource {
    match FunctionCode::of(frame.id()) {
        Ok(FunctionCode::Nmt | FunctionCode::Sync | FunctionCode::Rpdo(..) | FunctionCode::SdoRequest(_)) => {
            FrameSource::Controller
        }
        Ok(FunctionCode::Heartbeat(node)) if node == controller => FrameSource::Controller,
        _ => FrameSource::Emulator,
    }
}

/// A frame's time on the run's clock: the kernel's receive stamp where it gave one (it is on
/// the wall clock, so it is taken relative to the wall-clock start), else when the tap read it.
fn run_time(kernel: Option<SystemTime>, start: Duration, wall_start: SystemTime) -> Duration {
    kernel.and_then(|at| at.duration_since(wall_start).ok()).unwrap_or_else(|| monotonic_now().saturating_sub(start))
}

fn tap(
    port: SocketCanPort,
    bus: BusKind,
    controller: NodeId,
    start: (Duration, SystemTime),
    stop: Arc<AtomicBool>,
    events: mpsc::Sender<Observed>,
) {
    let stamped = match port.enable_receive_timestamps() {
        Ok(()) => true,
        Err(error) => {
            tracing::warn!(%error, "frames are timed when read, not when received");
            false
        }
    };
    std::thread::spawn(move || {
        while !stop.load(Ordering::Relaxed) {
            let received = if stamped {
                port.receive_stamped(Duration::from_millis(20)).map(|r| r.map(|(frame, at)| (frame, Some(at))))
            } else {
                port.receive(Duration::from_millis(20)).map(|r| r.map(|frame| (frame, None)))
            };
            match received {
                Ok(Some((Received::Data(frame), kernel_at))) => {
                    let source =
                        if bus == BusKind::Robot { robot_source(&frame, controller) } else { FrameSource::Emulator };
                    let at = run_time(kernel_at, start.0, start.1);
                    if events.send(Observed::Frame(TappedFrame { bus, source, at, frame })).is_err() {
                        return;
                    }
                }
                Ok(_) => {}
                Err(error) => {
                    tracing::error!(%error, "tap stopped");
                    return;
                }
            }
        }
    });
}

pub(crate) fn write(path: &Path, text: &str) -> Result<(), ProcessRunError> {
    crate::files::write_whole(path, text).map_err(|source| ProcessRunError::Io { path: path.to_path_buf(), source })
}

/// The tail of a program's stderr kept for error messages, and how much of it.
const STDERR_KEPT_BYTES: usize = 16 * 1024;

/// How long a program left behind on an error path gets after SIGTERM before SIGKILL.
const DROP_GRACE: Duration = Duration::from_secs(2);

/// A child program, owned: its stderr is read as it is written (a full pipe would stall it)
/// and its tail kept; whichever way the run ends, it is stopped (SIGTERM, then SIGKILL after a
/// grace period) and reaped, and its readers joined.
pub(crate) struct Program {
    name: &'static str,
    child: Child,
    stderr: Arc<std::sync::Mutex<Vec<u8>>>,
    /// The threads reading its stdout and stderr; they end when it exits.
    readers: Vec<std::thread::JoinHandle<()>>,
    status: Option<std::process::ExitStatus>,
}

impl Drop for Program {
    fn drop(&mut self) {
        if self.status.is_none() {
            let _ = self.stop(DROP_GRACE);
        }
    }
}

impl Program {
    fn io_error(&self, source: std::io::Error) -> ProcessRunError {
        ProcessRunError::Io { path: PathBuf::from(self.name), source }
    }

    /// SIGTERM, up to `grace` for it to exit, then SIGKILL; reaped either way, its readers
    /// joined (its pipes close when it exits).
    fn stop(&mut self, grace: Duration) -> Result<std::process::ExitStatus, ProcessRunError> {
        if let Some(status) = self.status {
            return Ok(status);
        }
        let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        let deadline = std::time::Instant::now() + grace;
        let status = loop {
            match self.child.try_wait() {
                Ok(Some(status)) => break status,
                Ok(None) if std::time::Instant::now() < deadline => std::thread::sleep(Duration::from_millis(10)),
                _ => {
                    let _ = self.child.kill();
                    break self.child.wait().map_err(|e| self.io_error(e))?;
                }
            }
        };
        self.reaped(status);
        Ok(status)
    }

    /// SIGKILL (a crash), reaped at once.
    fn kill(&mut self) -> Result<std::process::ExitStatus, ProcessRunError> {
        let _ = self.child.kill();
        let status = self.child.wait().map_err(|e| self.io_error(e))?;
        self.reaped(status);
        Ok(status)
    }

    /// It exited by itself: reaped, readers joined; `None` while it runs.
    pub(crate) fn exited(&mut self) -> Option<std::process::ExitStatus> {
        let status = self.child.try_wait().ok().flatten()?;
        self.reaped(status);
        Some(status)
    }

    fn reaped(&mut self, status: std::process::ExitStatus) {
        self.status = Some(status);
        for reader in self.readers.drain(..) {
            let _ = reader.join();
        }
    }

    fn stderr_tail(&self) -> String {
        let kept = self.stderr.lock().map(|bytes| bytes.clone()).unwrap_or_default();
        String::from_utf8_lossy(&kept).into_owned()
    }

    pub(crate) fn failed(&self, status: String) -> ProcessRunError {
        ProcessRunError::ProgramFailed { program: self.name, status, stderr: self.stderr_tail() }
    }
}

fn spawn(program: &'static str, args: &[&OsStr]) -> Result<Program, ProcessRunError> {
    let path = sibling(program)?;
    let mut command = Command::new(&path);
    command.args(args);
    spawn_command(program, command, path)
}

/// Starts `command` (which runs `program`, at `path`) with its stdout piped and its stderr kept.
pub(crate) fn spawn_command(
    program: &'static str,
    mut command: Command,
    path: PathBuf,
) -> Result<Program, ProcessRunError> {
    let mut child = command
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|source| ProcessRunError::Io { path, source })?;
    let stderr = Arc::new(std::sync::Mutex::new(Vec::new()));
    let mut readers = Vec::new();
    if let Some(mut pipe) = child.stderr.take() {
        let kept = Arc::clone(&stderr);
        readers.push(std::thread::spawn(move || {
            let mut buffer = [0u8; 4096];
            while let Ok(n) = std::io::Read::read(&mut pipe, &mut buffer) {
                if n == 0 {
                    break;
                }
                if let Ok(mut kept) = kept.lock() {
                    kept.extend_from_slice(&buffer[..n]);
                    let excess = kept.len().saturating_sub(STDERR_KEPT_BYTES);
                    kept.drain(..excess);
                }
            }
        }));
    }
    Ok(Program { name: program, child, stderr, readers, status: None })
}

/// SIGTERM (SIGKILL if it does not exit in time), then the program's last stdout line that
/// has `key` (its figures).
pub(crate) fn terminate(
    mut program: Program,
    lines: mpsc::Receiver<String>,
    key: &str,
) -> Result<serde_json::Value, ProcessRunError> {
    // Its readers are joined: every line it wrote is in `lines`.
    let status = program.stop(EXIT_GRACE)?;
    let last = lines
        .try_iter()
        .filter_map(|line| serde_json::from_str::<serde_json::Value>(&line).ok())
        .find(|v| v.get(key).is_some());
    match (status.success(), last) {
        (true, Some(last)) => Ok(last),
        _ => Err(program.failed(status.to_string())),
    }
}

/// Lines of a child's stdout, on a channel; telemetry lines become cycle events, and truth
/// lines (`drive-emulator --ethercat --truth`: the test bus's frames as text) test-bus frames.
pub(crate) fn read_stdout(
    program: &mut Program,
    start: Duration,
    events: Option<mpsc::Sender<Observed>>,
) -> mpsc::Receiver<String> {
    let (lines_out, lines) = mpsc::channel();
    if let Some(stdout) = program.child.stdout.take() {
        program.readers.push(std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if let Some(events) = &events
                    && let Ok(value) = serde_json::from_str::<serde_json::Value>(&line)
                    && let (Some(at), Some(telemetry)) = (value["at_monotonic_ns"].as_u64(), value.get("telemetry"))
                    && let Ok(telemetry) = serde_json::from_value::<Telemetry>(telemetry.clone())
                {
                    let at = Duration::from_nanos(at).saturating_sub(start);
                    let _ = events.send(Observed::Cycle(Box::new(telemetry), at));
                    continue;
                }
                if let Some(events) = &events
                    && let Ok(value) = serde_json::from_str::<serde_json::Value>(&line)
                    && let (Some(at), Some(truth)) = (value["at_monotonic_ns"].as_u64(), value["truth"].as_array())
                {
                    let at = Duration::from_nanos(at).saturating_sub(start);
                    for frame in truth.iter().filter_map(|f| f.as_str()?.parse::<Frame>().ok()) {
                        let tapped = TappedFrame { bus: BusKind::Test, source: FrameSource::Emulator, at, frame };
                        let _ = events.send(Observed::Frame(tapped));
                    }
                    continue;
                }
                let _ = lines_out.send(line);
            }
        }));
    }
    lines
}

/// Stops the taps however the run ends.
pub(crate) struct StopOnDrop(pub(crate) Arc<AtomicBool>);

impl Drop for StopOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

pub(crate) fn toml_text<T: serde::Serialize>(value: &T, path: &Path) -> Result<String, ProcessRunError> {
    toml::to_string(value)
        .map_err(|e| ProcessRunError::Io { path: path.to_path_buf(), source: std::io::Error::other(e) })
}

/// Run one scenario variant over `buses` with the two programs; files go into `run_dir`.
pub fn run_on_buses(
    variant: &ScenarioVariant,
    options: RunOptions,
    buses: &Buses,
    run_dir: &Path,
    mut recorder: Option<&mut RunRecorder>,
) -> Result<RunOutcome, ProcessRunError> {
    let scenario = &variant.scenario;
    crate::run::refuse_ethercat(variant)?;
    // A crashed emulator is killed outright at its time; a crashed controller would take the
    // telemetry the harness measures by with it, so that case stays with the lockstep runner.
    let mut emulator_crash_at = None;
    for (start_s, program) in scenario.crashes() {
        match program {
            LoopProgram::DriveEmulator => emulator_crash_at = Some(Duration::from_secs_f64(start_s)),
            LoopProgram::Controller => crate::run::refuse_process_crashes(variant)?,
        }
    }
    let mut emulator_crashed = false;
    let with_gateway = scenario.faults.iter().any(|f| f.is_bus());
    let emulator_bus = match (&buses.emulator_side, with_gateway) {
        (Some(side), true) => side.clone(),
        (None, true) => return Err(ProcessRunError::NoGatewayBus),
        (_, false) => buses.robot.clone(),
    };
    let controller_toml = run_dir.join("controller.toml");
    let emulator_toml = run_dir.join("emulator.toml");
    let scenario_toml = run_dir.join("scenario.toml");
    let controller_file = ControllerFile::from_config(&scenario.controller_config());
    write(&controller_toml, &toml_text(&controller_file, &controller_toml)?)?;
    let emulator_config = scenario
        .emulator_config()
        .map_err(|source| ProcessRunError::Scenario { scenario: variant.name.clone(), source })?;
    write(&emulator_toml, &toml_text(&EmulatorFile::from_config(&emulator_config), &emulator_toml)?)?;
    let mut resolved = scenario.clone();
    resolved.sweep.clear();
    write(&scenario_toml, &toml_text(&resolved, &scenario_toml)?)?;

    let start = monotonic_now();
    let wall_start = SystemTime::now();
    let stop_taps = Arc::new(AtomicBool::new(false));
    let _taps_stop = StopOnDrop(Arc::clone(&stop_taps));
    let (events, incoming) = mpsc::channel::<Observed>();
    let starts = (start, wall_start);
    let controller = scenario.network.nodes.controller;
    let robot = SocketCanPort::open(&buses.robot)?;
    tap(robot, BusKind::Robot, controller, starts, Arc::clone(&stop_taps), events.clone());
    let test = SocketCanPort::open(&buses.test)?;
    tap(test, BusKind::Test, controller, starts, Arc::clone(&stop_taps), events.clone());

    let scenario_arg = scenario_toml.as_os_str();
    // The gateway first, so that it forwards before the emulator speaks; its faults count from
    // the run's start (this clock), from which their detection is measured.
    let gateway = if with_gateway {
        let started_at_ns = start.as_nanos().to_string();
        let args = [
            OsStr::new("--started-at-monotonic-ns"),
            OsStr::new(&started_at_ns),
            OsStr::new("--controller-bus"),
            OsStr::new(&buses.robot),
            OsStr::new("--emulator-bus"),
            OsStr::new(&emulator_bus),
            OsStr::new("--scenario"),
            scenario_arg,
        ];
        let mut program = spawn("fault-gateway", &args)?;
        let lines = read_stdout(&mut program, start, None);
        Some((program, lines))
    } else {
        None
    };
    let emulator_args = [
        OsStr::new("--bus"),
        OsStr::new(&emulator_bus),
        OsStr::new("--test-bus"),
        OsStr::new(&buses.test),
        OsStr::new("--config"),
        emulator_toml.as_os_str(),
    ];
    let mut emulator = spawn("drive-emulator", &emulator_args)?;
    let emulator_lines = read_stdout(&mut emulator, start, None);
    std::thread::sleep(EMULATOR_HEAD_START);
    let controller_args = [
        OsStr::new("--bus"),
        OsStr::new(&buses.robot),
        OsStr::new("--config"),
        controller_toml.as_os_str(),
        OsStr::new("--telemetry"),
    ];
    // On an error from here on, the programs already started are stopped and reaped as they drop.
    let mut controller = spawn("controller", &controller_args)?;
    let controller_lines = read_stdout(&mut controller, start, Some(events.clone()));
    drop(events);
    if let Some(recorder) = recorder.as_deref_mut() {
        recorder.log(
            Duration::ZERO,
            LogLevel::Info,
            format!(
                "run {} ({}) started on {} / {} with the two programs",
                variant.name,
                scenario.controller.law.name(),
                buses.robot,
                buses.test
            ),
        );
    }

    let mut observer = Observer::new(variant, options.keep_samples);
    let end_at = EMULATOR_HEAD_START + Duration::from_secs_f64(scenario.duration_s);
    let mut interrupted = false;
    loop {
        let now = monotonic_now().saturating_sub(start);
        if now >= end_at {
            break;
        }
        if options.stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            interrupted = true;
            break;
        }
        if let Some(at) = emulator_crash_at
            && !emulator_crashed
            && now >= at
        {
            emulator.kill()?;
            emulator_crashed = true;
            if let Some(recorder) = recorder.as_deref_mut() {
                recorder.log(now, LogLevel::Warning, "process_crash: drive-emulator killed (SIGKILL)");
            }
        }
        if let Some(status) = controller.exited() {
            return Err(controller.failed(status.to_string()));
        }
        match incoming.recv_timeout(Duration::from_millis(50).min(end_at - now)) {
            Ok(Observed::Frame(tapped)) => observer.frame(tapped, recorder.as_deref_mut()),
            Ok(Observed::Cycle(telemetry, at)) => {
                if observer.cycle(&telemetry, at, recorder.as_deref_mut()).is_err() {
                    break;
                }
            }
            Err(_) => {}
        }
    }
    let controller_timing = terminate(controller, controller_lines, "timing");
    let emulator_timing = if emulator_crashed {
        // Killed (and reaped then): no figures to read.
        Ok(serde_json::Value::Null)
    } else {
        terminate(emulator, emulator_lines, "timing")
    };
    let gateway_counts = gateway.map(|(program, lines)| terminate(program, lines, "bus_faults")).transpose();
    stop_taps.store(true, Ordering::Relaxed);
    // What was still in flight when the programs stopped.
    for event in incoming.try_iter() {
        match event {
            Observed::Frame(tapped) => observer.frame(tapped, recorder.as_deref_mut()),
            Observed::Cycle(telemetry, _) => observer.cycle_after_end(&telemetry, recorder.as_deref_mut()),
        }
    }
    let (controller_last, emulator_last) = (controller_timing?, emulator_timing?);
    let figures = |last: &serde_json::Value, program: &'static str| {
        serde_json::from_value::<TimingFigures>(last["timing"].clone()).map_err(|e| ProcessRunError::ProgramFailed {
            program,
            status: format!("its timing line does not parse: {e}"),
            stderr: String::new(),
        })
    };
    let controller_timing = figures(&controller_last, "controller")?;
    let emulator_timing =
        if emulator_crashed { TimingFigures::default() } else { figures(&emulator_last, "drive-emulator")? };
    let rpdo_to_applied = serde_json::from_value(emulator_last["rpdo_to_applied"].clone()).unwrap_or_default();
    let end = observer.end_observed(interrupted);
    let sync_to_last_tpdo = observer.sync_to_last_tpdo();
    let mut result = observer.outcome(variant, &end, recorder);
    result.metrics.bus_faults = gateway_counts?.map(|last| {
        let direction =
            |name: &str| serde_json::from_value::<BusFaultCounts>(last["bus_faults"][name].clone()).unwrap_or_default();
        direction("to_emulator").plus(&direction("to_controller"))
    });
    result.timing = Some(RealTimeFigures {
        controller: controller_timing,
        emulator: emulator_timing,
        sync_to_last_tpdo,
        rpdo_to_applied,
    });
    Ok(result)
}
