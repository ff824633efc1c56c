//! A scenario over EtherCAT with the two programs, as on the robot: `drive-emulator --ethercat`
//! and `controller --ethercat` at the two ends of a veth pair in a network namespace of their
//! own, which the harness creates and deletes (`harness run FILE --ethercat`).
//!
//! The harness writes the run's `controller.toml`, `emulator.toml` and resolved
//! `scenario.toml`, creates the namespace `cmor-hil-PID` with the veth pair `ec0` (the
//! MainDevice's end) – `ec1` (the segment's), starts the emulator with `--truth` and
//! `--capture`, then the controller with `--telemetry`, and measures as every runner does: the
//! controller's cycles from its telemetry lines, the ground truth from the emulator's truth
//! lines (EtherCAT has no test bus; both carry CLOCK_MONOTONIC times, the machine's one clock),
//! all on one clock from the start: the segment's time 0 is the run's, so its faults fall when
//! the scenario says, and the bring-up is part of the run's duration.
//! When the run is recorded, the link is captured at the segment's socket — every request as it
//! arrived, every answer as it left — and goes into the recording (`/ethercat/frames`,
//! `ethercat.pcapng`) after the run. At the end (the scenario's duration or SIGINT/SIGTERM) the
//! controller gets SIGTERM (it quick-stops the drives and waits for them to stand still), then
//! the emulator; their summaries give the working counters and the loop's timing. Whatever
//! happens, both programs are stopped and the namespace is deleted.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};
use std::time::Duration;

use cmor_controller::ControllerFile;
use cmor_drive_emulator::EmulatorFile;
use cmor_realtime::{TimingFigures, monotonic_now};
use cmor_recorder::messages::LogLevel;
use cmor_scenario::ScenarioVariant;

use crate::metrics::{EthercatLink, EthercatMetrics};
use crate::observer::{Observed, Observer};
use crate::process_run::{
    ProcessRunError, StopOnDrop, read_stdout, sibling, spawn_command, terminate, toml_text, write,
};
use crate::recording::RunRecorder;
use crate::run::{RunOptions, RunOutcome};

/// The MainDevice's end of the veth pair, and the segment's.
const MAIN_DEVICE_END: &str = "ec0";
const SEGMENT_END: &str = "ec1";
/// The link as the segment's socket saw it.
pub const LINK_CAPTURE_FILE: &str = "link.pcapng";
/// Time the emulator gets to open its raw socket before the controller's first frame.
const EMULATOR_HEAD_START: Duration = Duration::from_millis(300);

/// Capability bits (linux/capability.h) the namespace and the raw sockets need.
const CAP_NET_ADMIN: u32 = 12;
const CAP_NET_RAW: u32 = 13;
const CAP_SYS_ADMIN: u32 = 21;

/// The capabilities among `CAP_SYS_ADMIN`, `CAP_NET_ADMIN`, `CAP_NET_RAW` this process lacks,
/// from its effective set in `/proc/self/status`.
fn missing_capabilities() -> Vec<&'static str> {
    let effective = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|status| {
            let line = status.lines().find(|l| l.starts_with("CapEff:"))?.to_owned();
            u64::from_str_radix(line.trim_start_matches("CapEff:").trim(), 16).ok()
        })
        .unwrap_or(0);
    missing_from(effective)
}

/// The three a capability set `effective` (a bit per capability) lacks.
fn missing_from(effective: u64) -> Vec<&'static str> {
    [(CAP_SYS_ADMIN, "CAP_SYS_ADMIN"), (CAP_NET_ADMIN, "CAP_NET_ADMIN"), (CAP_NET_RAW, "CAP_NET_RAW")]
        .into_iter()
        .filter(|(bit, _)| effective & (1 << bit) == 0)
        .map(|(_, name)| name)
        .collect()
}

/// A network namespace with the veth pair in it, deleted on drop.
struct LinkNamespace {
    name: String,
}

fn ip(args: &[&str]) -> Result<(), ProcessRunError> {
    let command = format!("ip {}", args.join(" "));
    let output = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| ProcessRunError::Namespace { command: command.clone(), stderr: e.to_string() })?;
    if output.status.success() {
        Ok(())
    } else {
        Err(ProcessRunError::Namespace { command, stderr: String::from_utf8_lossy(&output.stderr).trim().to_owned() })
    }
}

impl LinkNamespace {
    fn create() -> Result<Self, ProcessRunError> {
        let missing = missing_capabilities();
        if !missing.is_empty() {
            return Err(ProcessRunError::NeedsPrivileges { missing: missing.join(", ") });
        }
        let name = format!("cmor-hil-{}", std::process::id());
        ip(&["netns", "add", &name])?;
        // From here on the namespace goes when this does, whatever fails next.
        let namespace = Self { name };
        // No IP on a fieldbus: without this, IPv6 autoconfiguration's router solicitations and
        // listener reports appear on the link a few seconds after it comes up, and bring-ups
        // that ran into them failed with ethercrab's PDU and EEPROM timeouts.
        for family in ["all", "default"] {
            let key = format!("net.ipv6.conf.{family}.disable_ipv6=1");
            ip(&["netns", "exec", &namespace.name, "sysctl", "-q", "-w", &key])?;
        }
        ip(&["-n", &namespace.name, "link", "add", MAIN_DEVICE_END, "type", "veth", "peer", "name", SEGMENT_END])?;
        for link in ["lo", MAIN_DEVICE_END, SEGMENT_END] {
            ip(&["-n", &namespace.name, "link", "set", link, "up"])?;
        }
        Ok(namespace)
    }

    /// `program` (next to the harness) with `args`, to be run inside the namespace.
    fn command(&self, program: &'static str, args: &[&OsStr]) -> Result<(Command, PathBuf), ProcessRunError> {
        let path = sibling(program)?;
        let mut command = Command::new("ip");
        command.args(["netns", "exec", &self.name]).arg(&path).args(args);
        Ok((command, path))
    }
}

impl Drop for LinkNamespace {
    fn drop(&mut self) {
        if let Err(error) = ip(&["netns", "delete", &self.name]) {
            tracing::error!(%error, namespace = self.name, "the network namespace is left behind");
        }
    }
}

/// A figure of a program's summary, or what is wrong with it.
fn figure<T: serde::de::DeserializeOwned>(
    summary: &serde_json::Value,
    pointer: &str,
    program: &'static str,
) -> Result<T, ProcessRunError> {
    serde_json::from_value(summary.pointer(pointer).cloned().unwrap_or_default()).map_err(|e| {
        ProcessRunError::ProgramFailed {
            program,
            status: format!("its summary's {pointer} does not parse: {e}"),
            stderr: String::new(),
        }
    })
}

/// Runs one EtherCAT scenario variant with the two programs over veth; files go into `run_dir`.
pub fn run_over_veth(
    variant: &ScenarioVariant,
    options: RunOptions,
    run_dir: &Path,
    mut recorder: Option<&mut RunRecorder>,
) -> Result<RunOutcome, ProcessRunError> {
    let scenario = &variant.scenario;
    if scenario.bus.kind != cmor_bus::Fieldbus::Ethercat {
        return Err(crate::run::RunError::NeedsEthercat { scenario: variant.name.clone() }.into());
    }
    let emulator_config = crate::ethercat_run::emulator_of(variant)?;
    let controller_toml = run_dir.join("controller.toml");
    let emulator_toml = run_dir.join("emulator.toml");
    let scenario_toml = run_dir.join("scenario.toml");
    let capture = run_dir.join(LINK_CAPTURE_FILE);
    write(
        &controller_toml,
        &toml_text(&ControllerFile::from_config(&scenario.controller_config()), &controller_toml)?,
    )?;
    write(&emulator_toml, &toml_text(&EmulatorFile::from_config(&emulator_config), &emulator_toml)?)?;
    let mut resolved = scenario.clone();
    resolved.sweep.clear();
    write(&scenario_toml, &toml_text(&resolved, &scenario_toml)?)?;

    let namespace = LinkNamespace::create()?;
    let start = monotonic_now();
    let time_zero = start.as_nanos().to_string();
    let (events, incoming) = mpsc::channel::<Observed>();
    let mut emulator_args = vec![
        OsStr::new("--ethercat"),
        OsStr::new(SEGMENT_END),
        OsStr::new("--config"),
        emulator_toml.as_os_str(),
        OsStr::new("--truth"),
        // The segment's faults on the run's clock.
        OsStr::new("--time-zero-monotonic-ns"),
        OsStr::new(&time_zero),
    ];
    // The link's capture goes into the recording, when there is one.
    if recorder.is_some() {
        emulator_args.extend([OsStr::new("--capture"), capture.as_os_str()]);
    }
    let (command, path) = namespace.command("drive-emulator", &emulator_args)?;
    let mut emulator = spawn_command("drive-emulator", command, path)?;
    let emulator_lines = read_stdout(&mut emulator, start, Some(events.clone()));
    std::thread::sleep(EMULATOR_HEAD_START);
    let controller_args = [
        OsStr::new("--ethercat"),
        OsStr::new(MAIN_DEVICE_END),
        OsStr::new("--config"),
        controller_toml.as_os_str(),
        OsStr::new("--telemetry"),
    ];
    let (command, path) = namespace.command("controller", &controller_args)?;
    // On an error from here on, the programs already started are stopped and reaped as they
    // drop, before the namespace is deleted.
    let mut controller = spawn_command("controller", command, path)?;
    let controller_lines = read_stdout(&mut controller, start, Some(events.clone()));
    drop(events);
    let stop_observing = Arc::new(AtomicBool::new(false));
    let _stop = StopOnDrop(Arc::clone(&stop_observing));
    if let Some(recorder) = recorder.as_deref_mut() {
        let text = format!(
            "run {} ({}) started over EtherCAT: veth {MAIN_DEVICE_END}–{SEGMENT_END} in namespace {}",
            variant.name,
            scenario.controller.law.name(),
            namespace.name
        );
        recorder.log(Duration::ZERO, LogLevel::Info, text);
    }

    let mut observer = Observer::new(variant, options.keep_samples);
    // One clock for the scenario's times, its faults' and the segment's, from the start: the
    // bring-up (about 2 s in release builds) is part of the run's duration, as over SocketCAN.
    let end_at = EMULATOR_HEAD_START + Duration::from_secs_f64(scenario.duration_s);
    let mut cycling = false;
    let mut interrupted = false;
    loop {
        let now = monotonic_now().saturating_sub(start);
        if now >= end_at {
            if !cycling {
                return Err(
                    controller.failed(format!("no control cycle in the run's {end_at:?}: the bring-up took longer"))
                );
            }
            break;
        }
        if options.stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            interrupted = true;
            break;
        }
        if let Some(status) = controller.exited() {
            return Err(controller.failed(status.to_string()));
        }
        if let Some(status) = emulator.exited() {
            return Err(emulator.failed(status.to_string()));
        }
        match incoming.recv_timeout(Duration::from_millis(50).min(end_at - now)) {
            Ok(Observed::Frame(tapped)) => observer.frame(tapped, recorder.as_deref_mut()),
            Ok(Observed::Cycle(telemetry, at)) => {
                cycling = true;
                if observer.cycle(&telemetry, at, recorder.as_deref_mut()).is_err() {
                    break;
                }
            }
            Err(_) => {}
        }
    }
    // The controller first: it quick-stops the drives over the link and waits for them.
    let controller_summary = terminate(controller, controller_lines, "timing");
    let emulator_summary = terminate(emulator, emulator_lines, "ethercat");
    stop_observing.store(true, Ordering::Relaxed);
    for event in incoming.try_iter() {
        match event {
            Observed::Frame(tapped) => observer.frame(tapped, recorder.as_deref_mut()),
            Observed::Cycle(telemetry, _) => observer.cycle_after_end(&telemetry, recorder.as_deref_mut()),
        }
    }
    let (controller_summary, emulator_summary) = (controller_summary?, emulator_summary?);
    drop(namespace);
    if let Some(recorder) = recorder.as_deref_mut() {
        record_link(&capture, recorder)?;
        // The recording's `ethercat.pcapng` holds the same frames.
        let _ = std::fs::remove_file(&capture);
    }
    let timing: TimingFigures = figure(&controller_summary, "/timing", "controller")?;
    let cycles_complete: u64 = figure(&controller_summary, "/ethercat/good_cycles", "controller")?;
    let cycles_short_wkc: u64 = figure(&controller_summary, "/ethercat/short_wkc_cycles", "controller")?;
    let cycles_lost: u64 = figure(&controller_summary, "/ethercat/lost_cycles", "controller")?;
    let frames: u64 = figure(&emulator_summary, "/ethercat/frames", "drive-emulator")?;
    let cycle_frame_bytes: usize = figure(&emulator_summary, "/ethercat/largest_frame_bytes", "drive-emulator")?;
    let round_trip_us: f64 = figure(&emulator_summary, "/ethercat/frame_time_on_the_wire_us/max", "drive-emulator")?;
    let end = observer.end_observed(interrupted);
    let mut result = observer.outcome(variant, &end, recorder);
    result.metrics.robot_bus_frames = frames;
    result.metrics.ethercat = Some(EthercatMetrics {
        link: EthercatLink::Veth,
        cycles_complete,
        cycles_short_wkc,
        cycles_lost,
        frames,
        cycle_frame_bytes,
        cycle_frame_round_trip_us: round_trip_us,
        real_time: Some(timing),
        sync0: emulator_summary.get("sync0").and_then(|v| serde_json::from_value(v.clone()).ok()),
    });
    Ok(result)
}

/// The link's frames as the segment's socket captured them, into the recording: times on the
/// run's clock (the emulator's time 0 is the run's), requests and
/// answers told apart by the source address's locally-administered bit, which every answer
/// has.
fn record_link(capture: &Path, recorder: &mut RunRecorder) -> Result<(), ProcessRunError> {
    let io = |source: std::io::Error| ProcessRunError::Io { path: capture.to_path_buf(), source };
    let bytes = std::fs::read(capture).map_err(io)?;
    let frames = cmor_recorder::pcapng::read(&bytes).map_err(|e| io(std::io::Error::other(e)))?;
    for (at_us, frame) in frames {
        let request = frame.get(6).is_some_and(|source| source & 0x02 == 0);
        recorder.ethercat_frame(Duration::from_micros(at_us), request, &frame);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_capabilities_a_set_lacks_are_named_from_its_bits() {
        // Root's full set (CapEff 000001ffffffffff), none; nobody's, all three.
        assert!(missing_from(0x0000_01ff_ffff_ffff).is_empty());
        assert_eq!(missing_from(0), ["CAP_SYS_ADMIN", "CAP_NET_ADMIN", "CAP_NET_RAW"]);
        // CAP_NET_RAW alone (bit 13), as a packet-capture binary has it.
        assert_eq!(missing_from(1 << 13), ["CAP_SYS_ADMIN", "CAP_NET_ADMIN"]);
    }
}
