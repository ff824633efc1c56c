//! What a run leaves behind, checked with the tools users open it with: the official Python
//! `mcap` reader, the Foxglove app's (`@mcap/core` under node), can-utils' `log2asc`, headless
//! Chromium. CI installs them (`.ci/run`) and
//! sets `CMOR_REQUIRE_TOOLS=1`, so a missing tool fails there instead of skipping.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use cmor_recorder::candump::read_log;
use cmor_recorder::messages::{
    CanFrame as CanFrameMessage, ControllerState as ControllerStateMessage, EthercatDirection, Log as LogMessage,
    SupervisorState, planar,
};
use cmor_recorder::read_recording;
use cmor_recorder::topics::Topic;

const HARNESS: &str = env!("CARGO_BIN_EXE_harness");

fn scenario_text(name: &str, duration_s: f64, extra_assert: &str) -> String {
    format!(
        r#"
name = "{name}"
duration_s = {duration_s}
control_period_s = 0.005
seed = 7

[plant]
model = "lagged"
time_constant_s = 0.02
accel_limit_rad_s2 = 50.0

[slip]
right_ratio = 0.1
left_ratio = 0.1

[trajectory]
kind = "circle"
radius_m = 1.5
speed_m_s = 1.0

[assert]
max_position_error_m = 0.03
{extra_assert}
"#
    )
}

/// A fresh folder with one scenario file in it.
fn workspace(test: &str, duration_s: f64, extra_assert: &str) -> (PathBuf, PathBuf) {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("recording-tests").join(test);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join(format!("{test}.toml"));
    std::fs::write(&file, scenario_text(test, duration_s, extra_assert)).unwrap();
    (dir, file)
}

fn harness(args: &[&str]) -> Output {
    Command::new(HARNESS).args(args).output().expect("harness runs")
}

fn run_dir(out: &Path, name: &str) -> PathBuf {
    out.join(format!("{name}.compensated"))
}

/// A recorded `harness run` of the default scenario for `duration_s`, with `extra` arguments:
/// the test's folder and the run's.
fn recorded_run(test: &str, duration_s: f64, extra: &[&str]) -> (PathBuf, PathBuf) {
    let (dir, file) = workspace(test, duration_s, "");
    let out = dir.join("runs");
    let output = harness(&[&["run", file.to_str().unwrap(), "--out", out.to_str().unwrap()], extra].concat());
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    (dir, run_dir(&out, test))
}

/// Whether `program` can be run; where CI requires the tools, a missing one is a failure.
fn have_tool(program: &str, probe: &[&str]) -> bool {
    let found = Command::new(program).args(probe).stdout(Stdio::null()).stderr(Stdio::null()).status().is_ok();
    if !found {
        assert!(
            std::env::var_os("CMOR_REQUIRE_TOOLS").is_none(),
            "{program} is required (CMOR_REQUIRE_TOOLS) but missing"
        );
        eprintln!("skipped: {program} is not installed (.ci/run installs it)");
    }
    found
}

fn python_reads(path: &Path) -> Option<serde_json::Value> {
    let has_mcap = Command::new("python3").args(["-c", "import mcap"]).status().is_ok_and(|s| s.success());
    if !has_mcap {
        assert!(std::env::var_os("CMOR_REQUIRE_TOOLS").is_none(), "python3 with `mcap` is required but missing");
        eprintln!("skipped: python3 -m pip install mcap (.ci/run installs it)");
        return None;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/mcap_check.py");
    let output = Command::new("python3").arg(script).arg(path).output().expect("python3 runs");
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    Some(serde_json::from_slice(&output.stdout).expect("the checker prints JSON"))
}

/// What the Foxglove app's own MCAP reader makes of `path` (`tests/node/mcap_read.js`:
/// `@mcap/core`'s indexed reader, or with `--stream` its streaming one; CRCs checked, every
/// message decoded with protobufjs from its schema), as JSON; `None` where node or the
/// packages are missing (skipped unless CMOR_REQUIRE_TOOLS).
fn foxglove_reads(path: &Path, mode: &[&str]) -> Option<serde_json::Value> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/node");
    let installed = dir.join("node_modules/@mcap/core").is_dir();
    let node = Command::new("node").arg("--version").output().is_ok_and(|o| o.status.success());
    if !(installed && node) {
        assert!(
            std::env::var_os("CMOR_REQUIRE_TOOLS").is_none(),
            "node and tests/node's packages are required (CMOR_REQUIRE_TOOLS) but missing"
        );
        eprintln!("skipped: node, and `npm ci` in tests/node (.ci/run does both)");
        return None;
    }
    let output = Command::new("node").arg(dir.join("mcap_read.js")).arg(path).args(mode).output().expect("node runs");
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    Some(serde_json::from_slice(&output.stdout).expect("the reader prints JSON"))
}

#[test]
fn run_records_every_topic_with_its_schema_for_the_official_python_reader() {
    // The physical plant, so that its adhesion truth is recorded too.
    let (dir, file) = workspace("every-topic", 2.0, "");
    let physical = std::fs::read_to_string(&file)
        .unwrap()
        .replace(
            "model = \"lagged\"\ntime_constant_s = 0.02\naccel_limit_rad_s2 = 50.0\n\n[slip]\nright_ratio = 0.1\nleft_ratio = 0.1\n",
            "model = \"physical\"\ntilt_deg = 60.0\n",
        )
        .replace("kind = \"circle\"\nradius_m = 1.5\nspeed_m_s = 1.0", "kind = \"line\"\nheading_deg = 45.0\nspeed_m_s = 0.5\nlength_m = 2.0");
    assert!(physical.contains("physical") && physical.contains("length_m"), "{physical}");
    std::fs::write(&file, physical).unwrap();
    let out = dir.join("runs");
    let output = harness(&["run", file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let run = run_dir(&out, "every-topic");
    for name in ["recording.mcap", "result.json", "report.html"] {
        assert!(run.join(name).is_file(), "{name} missing in {}", run.display());
    }
    // candump logs only on request (`--candump`, or `harness export`): the MCAP has every frame.
    assert!(!run.join("robot.candump.log").exists() && !run.join("test.candump.log").exists());
    let recording = read_recording(&run.join("recording.mcap")).unwrap();
    assert_eq!(recording.truncated, None);
    // A run over CAN has no EtherCAT link (the EtherCAT test below records that topic).
    let topics = || Topic::ALL.into_iter().filter(|t| *t != Topic::EthercatFrames);
    for topic in topics() {
        assert!(recording.count(topic) > 0, "{} is empty", topic.name());
    }
    assert_eq!(recording.count(Topic::EthercatFrames), 0);
    assert!(!run.join(cmor_harness::recording::ETHERCAT_PCAPNG_FILE).exists());
    assert_eq!(recording.metadata_entry("run", "seed").unwrap(), "7");
    assert_eq!(recording.metadata_entry("run", "law").unwrap(), "compensated");
    assert!(recording.metadata_entry("scenario", "text").unwrap().contains("name = \"every-topic\""));
    // The cores' own `tracing` events land on /log too, with their source.
    let logs = recording.decode::<LogMessage>(Topic::Log).unwrap();
    assert!(
        logs.iter().any(|(_, log)| log.message.starts_with("tracking started") && log.name == "cmor_controller::core"),
        "{logs:?}"
    );
    let Some(found) = python_reads(&run.join("recording.mcap")) else { return };
    assert_eq!(found["complete"], true, "{found}");
    for topic in topics() {
        let entry = &found["topics"][topic.name()];
        assert_eq!(entry[0], topic.schema_name(), "{}", topic.name());
        assert_eq!(entry[1].as_u64().unwrap() as usize, recording.count(topic), "{}", topic.name());
    }
    assert_eq!(found["metadata"]["run"]["project"], "cmor-hil");
    assert!(found["metadata"]["scenario"]["resolved_toml"].as_str().unwrap().contains("tilt_deg = 60.0"));
    // And as the Foxglove app reads it: through the message indexes, every message decoded.
    let Some(foxglove) = foxglove_reads(&run.join("recording.mcap"), &[]) else { return };
    assert_eq!(foxglove["decodeErrors"], serde_json::json!([]), "{foxglove}");
    for topic in topics() {
        let entry = &foxglove["topics"][topic.name()];
        assert_eq!(entry["schema"], topic.schema_name(), "{}", topic.name());
        assert_eq!(entry["encoding"], "protobuf", "{}", topic.name());
        assert_eq!(entry["count"].as_u64().unwrap() as usize, recording.count(topic), "{}", topic.name());
    }
}

/// `--compression zstd`: the smaller file, the same messages, opened by the official readers.
#[test]
fn zstd_and_lz4_recordings_hold_the_same_messages_for_the_official_readers() {
    let (_, lz4) = recorded_run("lz4-chunks", 3.0, &[]);
    let (_, zstd) = recorded_run("zstd-chunks", 3.0, &["--compression", "zstd"]);
    let mut sizes = Vec::new();
    for (run, compression) in [(&lz4, "lz4"), (&zstd, "zstd")] {
        let bytes = std::fs::read(run.join("recording.mcap")).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert!(summary.chunk_indexes.iter().all(|c| c.compression == compression), "{compression}");
        sizes.push(bytes.len());
        if let Some(found) = python_reads(&run.join("recording.mcap")) {
            assert_eq!(found["complete"], true, "{compression}: {found}");
        }
        if let Some(found) = foxglove_reads(&run.join("recording.mcap"), &[]) {
            assert_eq!(found["compressions"], serde_json::json!([compression]), "{found}");
            assert_eq!(found["decodeErrors"], serde_json::json!([]), "{found}");
        }
    }
    // The same run (but for its name in the log and its wall-clock compute times).
    let (lz4, zstd) =
        (read_recording(&lz4.join("recording.mcap")).unwrap(), read_recording(&zstd.join("recording.mcap")).unwrap());
    for topic in Topic::ALL.into_iter().filter(|t| !matches!(t, Topic::Log | Topic::Timing)) {
        let same = lz4.messages.get(topic.name()) == zstd.messages.get(topic.name());
        assert!(same, "{}: {} and {} messages", topic.name(), lz4.count(topic), zstd.count(topic));
    }
    assert!(lz4.count(Topic::RobotBus) > 1000);
    assert!(sizes[1] < sizes[0], "zstd {} bytes, lz4 {}", sizes[1], sizes[0]);
}

#[test]
fn a_run_over_ethercat_records_its_frames_for_wireshark_and_its_process_data_as_signals() {
    let (dir, file) = workspace("over-ethercat", 2.0, "");
    let ethercat = std::fs::read_to_string(&file)
        .unwrap()
        .replace("control_period_s = 0.005", "control_period_s = 0.001")
        .replace(
            "model = \"lagged\"\ntime_constant_s = 0.02\naccel_limit_rad_s2 = 50.0\n\n[slip]\nright_ratio = 0.1\nleft_ratio = 0.1\n",
            "model = \"physical\"\ntilt_deg = 60.0\n\n[bus]\nkind = \"ethercat\"\n",
        )
        .replace("kind = \"circle\"\nradius_m = 1.5\nspeed_m_s = 1.0", "kind = \"line\"\nheading_deg = 45.0\nspeed_m_s = 0.5\nlength_m = 2.0");
    assert!(ethercat.contains("ethercat") && ethercat.contains("0.001"), "{ethercat}");
    std::fs::write(&file, ethercat).unwrap();
    let out = dir.join("runs");
    let output = harness(&["run", file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("robot bus (EtherCAT, in process): cycle frame 286 bytes"), "{stdout}");
    let run = run_dir(&out, "over-ethercat");
    let recording = read_recording(&run.join("recording.mcap")).unwrap();
    // Every signal a CAN run has, the drive states, wheel speeds and forces decoded from the
    // process data; the frames on their own channel, none on the CAN topics.
    for topic in Topic::ALL.into_iter().filter(|t| !matches!(t, Topic::RobotBus | Topic::TestBus)) {
        assert!(recording.count(topic) > 0, "{} is empty", topic.name());
    }
    let frames = recording.decode::<cmor_recorder::messages::EthercatFrame>(Topic::EthercatFrames).unwrap();
    let answers = frames.iter().filter(|(_, f)| f.direction() == EthercatDirection::Answer).count();
    assert_eq!(frames.len(), 2 * answers, "every request came back");
    if let Some(found) = python_reads(&run.join("recording.mcap")) {
        let entry = &found["topics"]["/ethercat/frames"];
        assert_eq!(entry[0], "cmor.EthercatFrame");
        assert_eq!(entry[1].as_u64().unwrap() as usize, frames.len());
    }
    // Wireshark's EtherCAT dissector reads the link's capture: the cyclic LRW of the process
    // image (the frame's second datagram, after the FRMW that reads the DC time) comes back from the SubDevices (source MAC locally administered) with a working
    // counter of 17 (3 per drive, 1 per sensor) on each of the 2000 cycles.
    // `harness export RUN pcapng` puts the same frames on the capture's `ethercat` interface.
    let output = harness(&["export", run.to_str().unwrap(), "pcapng"]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    if !have_tool("tshark", &["--version"]) {
        return;
    }
    let lrw_answers = |pcapng: &Path, filter: &str| {
        let output = Command::new("tshark")
            .args(["-r", pcapng.to_str().unwrap()])
            .args(["-Y", &format!("ecat.sub2.cmd == 0x0c && eth.src == 12:10:10:10:10:10{filter}")])
            .args(["-T", "fields", "-e", "ecat.sub2.cnt"])
            .output()
            .expect("tshark runs");
        assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
        String::from_utf8_lossy(&output.stdout).lines().map(str::to_string).collect::<Vec<String>>()
    };
    let lines = lrw_answers(&run.join(cmor_harness::recording::ETHERCAT_PCAPNG_FILE), "");
    assert_eq!(lines.len(), 2000, "LRW answers tshark decoded");
    assert!(lines.iter().all(|line| line == "17"), "{:?}", lines.iter().find(|l| *l != "17"));
    let exported = lrw_answers(&run.join("capture.pcapng"), " && frame.interface_name == \"ethercat\"");
    assert_eq!(exported, lines);
}

/// The run's recording while it is written, once it holds at least `bytes`.
fn wait_for_recording(path: &Path, bytes: u64, deadline: Duration) {
    let start = Instant::now();
    while std::fs::metadata(path).map_or(0, |m| m.len()) < bytes {
        assert!(start.elapsed() < deadline, "{} did not grow to {bytes} bytes", path.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A 10-minute run in a child process, once its recording holds `bytes`; and its folder.
fn start_long_run(name: &str, bytes: u64) -> (std::process::Child, PathBuf) {
    let (dir, file) = workspace(name, 600.0, "");
    let out = dir.join("runs");
    let child = Command::new(HARNESS)
        .args(["run", file.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let run = run_dir(&out, name);
    wait_for_recording(&run.join("recording.mcap"), bytes, Duration::from_secs(120));
    (child, run)
}

#[test]
fn recording_of_a_killed_writer_is_readable_up_to_its_last_chunk() {
    let (mut child, run) = start_long_run("killed", 1_000_000);
    let mcap = run.join("recording.mcap");
    child.kill().unwrap(); // SIGKILL: no handler runs, nothing is finished
    child.wait().unwrap();
    let recording = read_recording(&mcap).unwrap();
    assert!(recording.truncated.is_some(), "a killed writer cannot have written its footer");
    let frames = recording.decode::<CanFrameMessage>(Topic::RobotBus).unwrap();
    assert!(frames.len() > 10_000, "only {} frames survived", frames.len());
    assert!(frames.windows(2).all(|w| w[0].0 <= w[1].0), "frames out of time order");
    let poses = recording.count(Topic::TruePose);
    assert!(poses > 500, "{poses} poses survived");
    let Some(found) = python_reads(&mcap) else { return };
    assert_eq!(found["complete"], false);
    let python_frames = found["topics"]["/can/robot"][1].as_u64().unwrap() as usize;
    assert!(python_frames > 10_000 && python_frames <= frames.len() + 1, "python read {python_frames} frames");
    // The Foxglove app's reader streams a file without a summary as far as it goes.
    let Some(foxglove) = foxglove_reads(&mcap, &["--stream"]) else { return };
    assert_eq!(foxglove["complete"], false, "{foxglove}");
    assert_eq!(foxglove["decodeErrors"], serde_json::json!([]), "{foxglove}");
    let foxglove_frames = foxglove["topics"]["/can/robot"]["count"].as_u64().unwrap() as usize;
    assert_eq!(foxglove_frames, frames.len(), "the Foxglove reader against ours");
}

#[test]
fn sigterm_ends_the_run_with_a_finished_recording() {
    if !have_tool("kill", &["-l"]) {
        return;
    }
    let (mut child, run) = start_long_run("sigterm", 300_000);
    let status = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(status.success());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "an interrupted run exits 130");
    let recording = read_recording(&run.join("recording.mcap")).unwrap();
    assert_eq!(recording.truncated, None, "the handler finishes the file");
    let logs = recording.decode::<LogMessage>(Topic::Log).unwrap();
    assert!(logs.iter().any(|(_, log)| log.message.contains("interrupted")), "{logs:?}");
    let result: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("result.json")).unwrap()).unwrap();
    assert_eq!(result["interrupted"], true);
    assert_eq!(result["passed"], false);
    assert!(result["simulated_s"].as_f64().unwrap() < 600.0);
}

#[test]
fn failing_assertion_exits_1_with_a_finished_recording_and_report() {
    let (dir, file) = workspace("failing", 1.0, "max_rmse_y_m = 1e-12");
    let out = dir.join("runs");
    let output = harness(&["run", file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(output.status.code(), Some(1));
    let run = run_dir(&out, "failing");
    let recording = read_recording(&run.join("recording.mcap")).unwrap();
    assert_eq!(recording.truncated, None);
    let logs = recording.decode::<LogMessage>(Topic::Log).unwrap();
    assert!(
        logs.iter().any(|(_, log)| log.message.contains("max_rmse_y_m") && log.message.contains("FAIL")),
        "{logs:?}"
    );
    let report = std::fs::read_to_string(run.join("report.html")).unwrap();
    assert!(report.contains(">FAIL<"));
}

#[test]
fn replay_of_a_lockstep_run_is_identical_and_another_law_diverges() {
    let (_, run) = recorded_run("replayed", 2.0, &[]);
    let same = harness(&["replay", run.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&same.stdout);
    assert!(same.status.success(), "{text}");
    assert!(text.contains("identical"), "{text}");
    let other = harness(&["replay", run.to_str().unwrap(), "--law", "pid"]);
    let text = String::from_utf8_lossy(&other.stdout);
    assert_eq!(other.status.code(), Some(1), "{text}");
    assert!(text.contains("DIVERGED at frame"), "{text}");
}

#[test]
fn candump_log_holds_every_robot_frame_and_log2asc_converts_it() {
    let (dir, run) = recorded_run("candump", 1.0, &["--candump"]);
    let log = read_log(&run.join("robot.candump.log")).unwrap();
    let recorded =
        read_recording(&run.join("recording.mcap")).unwrap().decode::<CanFrameMessage>(Topic::RobotBus).unwrap();
    assert_eq!(log.len(), recorded.len());
    for ((at, interface, frame), (recorded_at, message)) in log.iter().zip(&recorded) {
        assert_eq!(interface, "vcan0");
        assert_eq!(at.as_micros(), recorded_at.as_micros());
        assert_eq!((frame.id().raw(), frame.data()), (message.id, message.data.as_slice()));
    }
    // The logs written from the MCAP afterwards are the ones written during the run.
    let exported = dir.join("exported");
    let output = harness(&["export", run.to_str().unwrap(), "candump", "--out", exported.to_str().unwrap()]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    for name in ["robot.candump.log", "test.candump.log"] {
        assert_eq!(std::fs::read(exported.join(name)).unwrap(), std::fs::read(run.join(name)).unwrap(), "{name}");
    }
    if !have_tool("log2asc", &["-h"]) {
        return;
    }
    let asc = dir.join("robot.asc");
    let status = Command::new("log2asc")
        .args(["-I", run.join("robot.candump.log").to_str().unwrap(), "-O", asc.to_str().unwrap(), "vcan0"])
        .status()
        .unwrap();
    assert!(status.success());
    let asc = std::fs::read_to_string(asc).unwrap();
    // One ASC line per frame: `<time> <channel> <id> Rx d <dlc> <bytes>`.
    let frame_lines = asc.lines().filter(|line| line.contains(" Rx ")).count();
    assert_eq!(frame_lines, log.len(), "log2asc converted {frame_lines} of {} frames", log.len());
}

/// `harness export RUN pcapng`, read by tshark (Wireshark's SocketCAN dissector): every frame
/// of both buses, on its interface, with its identifier and bytes, in time order.
#[test]
fn an_exported_pcapng_is_read_by_tshark_frame_for_frame() {
    let (_, run) = recorded_run("pcapng-export", 1.0, &[]);
    let output = harness(&["export", run.to_str().unwrap(), "pcapng"]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let recording = read_recording(&run.join("recording.mcap")).unwrap();
    let robot = recording.decode::<CanFrameMessage>(Topic::RobotBus).unwrap();
    let test = recording.decode::<CanFrameMessage>(Topic::TestBus).unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains(&format!("capture.pcapng: {} frames", robot.len() + test.len())), "{stdout}");
    if !have_tool("tshark", &["--version"]) {
        return;
    }
    let fields = Command::new("tshark")
        .args(["-r", run.join("capture.pcapng").to_str().unwrap(), "-T", "fields"])
        .args([
            "-e",
            "frame.interface_name",
            "-e",
            "frame.time_relative",
            "-e",
            "can.id",
            "-e",
            "can.len",
            "-e",
            "data.data",
        ])
        .output()
        .unwrap();
    assert!(fields.status.success(), "{}", String::from_utf8_lossy(&fields.stderr));
    let lines: Vec<Vec<String>> = String::from_utf8_lossy(&fields.stdout)
        .lines()
        .map(|line| line.split('\t').map(str::to_string).collect())
        .collect();
    assert_eq!(lines.len(), robot.len() + test.len());
    let on = |interface: &str| lines.iter().filter(|l| l[0] == interface).cloned().collect::<Vec<_>>();
    for (interface, frames) in [("vcan0", &robot), ("vcan1", &test)] {
        let seen = on(interface);
        assert_eq!(seen.len(), frames.len(), "{interface}");
        for (line, (_, frame)) in seen.iter().zip(frames.iter()) {
            // tshark prints the identifier in decimal (or in hex with its prefix).
            let id = match line[2].strip_prefix("0x") {
                Some(hex) => u32::from_str_radix(hex, 16).unwrap(),
                None => line[2].parse().unwrap(),
            };
            assert_eq!(id, frame.id, "{interface}: {line:?}");
            assert_eq!(line[3].parse::<u32>().unwrap(), frame.dlc, "{line:?}");
            // tshark hands the payload to the data dissector unless it knows the protocol.
            let hex: String = frame.data.iter().map(|b| format!("{b:02x}")).collect();
            assert!(line[4].is_empty() || line[4] == hex, "{line:?} against {hex}");
        }
    }
    let times: Vec<f64> = lines.iter().map(|l| l[1].parse().unwrap()).collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]), "in time order");
}

/// `harness export RUN csv`, read by python's csv module: one row per cycle, named columns,
/// the true pose as recorded.
#[test]
fn an_exported_csv_has_a_row_per_cycle_with_the_recorded_truth() {
    let (dir, run) = recorded_run("csv-export", 1.0, &[]);
    let csv_dir = dir.join("csv");
    let output = harness(&["export", run.to_str().unwrap(), "csv", "--out", csv_dir.to_str().unwrap()]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let recording = read_recording(&run.join("recording.mcap")).unwrap();
    let truth = recording.decode::<cmor_recorder::messages::PoseInFrame>(Topic::TruePose).unwrap();
    let cycles = recording.count(Topic::Timing);
    if !have_tool("python3", &["--version"]) {
        return;
    }
    let script = r#"
import csv, json, sys
with open(sys.argv[1], newline="") as f:
    rows = list(csv.DictReader(f))
print(json.dumps({"columns": list(rows[0].keys()), "rows": len(rows),
                  "last": {k: rows[-1][k] for k in ("time_s", "true_x_m", "true_y_m", "phase", "supervisor")}}))
"#;
    let read =
        Command::new("python3").args(["-c", script, csv_dir.join("signals.csv").to_str().unwrap()]).output().unwrap();
    assert!(read.status.success(), "{}", String::from_utf8_lossy(&read.stderr));
    let found: serde_json::Value = serde_json::from_slice(&read.stdout).unwrap();
    assert_eq!(found["rows"], cycles, "{found}");
    let columns: Vec<&str> = found["columns"].as_array().unwrap().iter().map(|c| c.as_str().unwrap()).collect();
    for column in ["time_s", "reference_x_m", "estimate_y_m", "true_heading_rad", "p_hat", "actual_rear_left_rad_s"] {
        assert!(columns.contains(&column), "{column} in {columns:?}");
    }
    let (last_at, last_truth) = truth.last().unwrap();
    let last = &found["last"];
    assert!((last["time_s"].as_str().unwrap().parse::<f64>().unwrap() - last_at.as_secs_f64()).abs() < 1e-9, "{last}");
    let (true_x_m, true_y_m, _) = planar(last_truth);
    assert_eq!(last["true_x_m"].as_str().unwrap().parse::<f64>().unwrap(), true_x_m);
    assert_eq!(last["true_y_m"].as_str().unwrap().parse::<f64>().unwrap(), true_y_m);
    assert_eq!(last["supervisor"], "tracking", "{last}");
}

/// A robot with a yaw-rate gyro: the exported CSV carries the slip filter's estimate of its
/// bias (the emulated gyro's is 3.5 mrad/s) and the per-side slips, read by python's csv
/// module; without a gyro that column is empty.
#[test]
fn an_exported_csv_carries_the_slip_filters_gyro_bias_and_per_side_slips() {
    let test = "csv-gyro";
    let (dir, file) = workspace(test, 8.0, "");
    std::fs::write(&file, format!("{}\n[network.nodes]\ngyro = 0x22\n", scenario_text(test, 8.0, ""))).unwrap();
    let out = dir.join("runs");
    let output = harness(&["run", file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let (_, plain) = recorded_run("csv-no-gyro", 1.0, &[]);
    if !have_tool("python3", &["--version"]) {
        return;
    }
    let script = r#"
import csv, json, sys
def column(path, name, after_s):
    with open(path, newline="") as f:
        return [float(r[name]) for r in csv.DictReader(f) if float(r["time_s"]) >= after_s and r[name] != ""]
bias = column(sys.argv[1], "gyro_bias_hat_rad_s", 4.0)
print(json.dumps({"bias_mean": sum(bias) / len(bias) if bias else None, "bias_rows": len(bias),
                  "p_hat_right_rows": len(column(sys.argv[1], "p_hat_right", 4.0)),
                  "true_slip_ratio_left": column(sys.argv[1], "true_slip_ratio_left", 4.0)[-1],
                  "plain_bias_rows": len(column(sys.argv[2], "gyro_bias_hat_rad_s", 0.0))}))
"#;
    let mut csvs = Vec::new();
    for run in [run_dir(&out, test), plain] {
        let csv_dir = run.join("csv");
        let export = harness(&["export", run.to_str().unwrap(), "csv", "--out", csv_dir.to_str().unwrap()]);
        assert!(export.status.success(), "{}", String::from_utf8_lossy(&export.stderr));
        csvs.push(csv_dir.join("signals.csv").to_str().unwrap().to_string());
    }
    let read = Command::new("python3").args(["-c", script, &csvs[0], &csvs[1]]).output().unwrap();
    assert!(read.status.success(), "{}", String::from_utf8_lossy(&read.stderr));
    let found: serde_json::Value = serde_json::from_slice(&read.stdout).unwrap();
    // 4 s of a 5 ms loop.
    assert!(found["bias_rows"].as_u64().unwrap() >= 790, "{found}");
    assert!((found["bias_mean"].as_f64().unwrap() - 3.5e-3).abs() < 1e-3, "{found}");
    assert_eq!(found["p_hat_right_rows"], found["bias_rows"], "{found}");
    assert!((found["true_slip_ratio_left"].as_f64().unwrap() - 0.1).abs() < 1e-9, "{found}");
    assert_eq!(found["plain_bias_rows"], 0, "{found}");
}

#[test]
fn report_renders_its_plots_and_tables_in_headless_chromium() {
    let (dir, run) = recorded_run("rendered", 2.0, &[]);
    if !have_tool("chromium", &["--version"]) {
        return;
    }
    // A probe page next to the report loads it in a frame and writes what was laid out.
    let probe = run.join("probe.html");
    std::fs::write(
        &probe,
        r#"<!DOCTYPE html><html><body><iframe id="r" src="report.html" width="1600" height="1200"></iframe><pre id="probe">pending</pre>
<script>
document.getElementById('r').onload = function () {
  var d = this.contentDocument;
  var svgs = Array.from(d.querySelectorAll('figure.plot svg'));
  var drawn = svgs.filter(function (s) { var b = s.getBoundingClientRect(); return b.width > 300 && b.height > 150 && s.querySelectorAll('polyline, path, rect').length > 3; });
  var rows = d.querySelectorAll('#metrics tr').length;
  var verdicts = d.querySelectorAll('#verdicts tr').length;
  document.getElementById('probe').textContent = 'plots=' + svgs.length + ' drawn=' + drawn.length + ' metric_rows=' + rows + ' verdict_rows=' + verdicts + ' verdict=' + d.getElementById('verdict').textContent;
};
</script></body></html>"#,
    )
    .unwrap();
    let profile = dir.join("chromium-profile");
    let output = Command::new("chromium")
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--allow-file-access-from-files",
            "--virtual-time-budget=10000",
            &format!("--user-data-dir={}", profile.display()),
            "--dump-dom",
            &format!("file://{}", probe.display()),
        ])
        .output()
        .unwrap();
    let dom = String::from_utf8_lossy(&output.stdout);
    let probe_line =
        dom.lines().find(|line| line.contains("plots=")).unwrap_or_else(|| panic!("no probe output in {dom}"));
    assert!(probe_line.contains("plots=7 drawn=7"), "{probe_line}");
    assert!(probe_line.contains("verdict=PASS"), "{probe_line}");
    let rows: usize =
        probe_line.split("metric_rows=").nth(1).and_then(|s| s.split(' ').next()).unwrap().parse().unwrap();
    assert!(rows > 20, "{probe_line}");
}

#[test]
fn compare_writes_one_page_overlaying_the_laws() {
    let (dir, file) = workspace("compared", 1.0, "");
    let out = dir.join("runs");
    let output =
        harness(&["compare", file.to_str().unwrap(), "--controllers", "shifted,pid", "--out", out.to_str().unwrap()]);
    let page = out.join("compared.compare.html");
    assert!(page.is_file(), "{}", String::from_utf8_lossy(&output.stdout));
    let html = std::fs::read_to_string(page).unwrap();
    assert_eq!(html.matches("<svg").count(), 4);
    assert!(html.contains("<th>shifted</th><th>pid</th>"));
}

#[test]
fn report_of_a_folder_without_a_recording_names_the_file() {
    let (dir, _) = workspace("no-recording", 1.0, "");
    let output = harness(&["report", dir.to_str().unwrap()]);
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("recording.mcap"), "{stderr}");
}

#[test]
fn a_faulty_run_records_the_supervisors_transitions_and_finishes_its_file() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/faults/drive-fault.toml");
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("recording-tests/faulty");
    let _ = std::fs::remove_dir_all(&out);
    let output = harness(&["run", file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let recording = read_recording(&out.join("fault-drive-fault.compensated/recording.mcap")).unwrap();
    assert_eq!(recording.truncated, None);
    let states = recording.decode::<ControllerStateMessage>(Topic::ControllerState).unwrap();
    let first_stop =
        states.iter().find(|(_, s)| s.supervisor() == SupervisorState::SafeStop).map(|(at, _)| at.as_secs_f64());
    assert!(first_stop.is_some_and(|at| (5.0..5.01).contains(&at)), "{first_stop:?}");
    assert_eq!(states.last().unwrap().1.supervisor(), SupervisorState::SafeStop);
    let logs = recording.decode::<LogMessage>(Topic::Log).unwrap();
    let transition =
        logs.iter().find(|(_, log)| log.name == "cmor_controller::supervisor" && log.message.contains("safe_stop"));
    assert!(transition.is_some_and(|(_, log)| log.message.contains("emergency 0x2310")), "{logs:?}");
}

#[test]
fn a_killed_run_is_reported_from_its_recording_alone_with_a_cut_short_banner() {
    let (mut child, run) = start_long_run("killed-report", 1_000_000);
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!run.join("result.json").exists(), "a killed run writes no result");
    let output = harness(&["report", run.to_str().unwrap()]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let page = std::fs::read_to_string(run.join("report.html")).unwrap();
    assert!(page.contains("id=\"cut-short\"") && page.contains("Cut short at t = "), "no banner");
    assert!(page.contains("killed-report — law compensated"), "title from the recording's metadata");
    assert!(page.contains("plot-trajectory"));
}

#[test]
fn replay_tells_identical_diverged_and_incomplete_apart_by_exit_code() {
    // Long enough for several 1 MiB chunks: damage in the last leaves the first ones whole.
    let (dir, run) = recorded_run("replay-verdicts", 8.0, &[]);
    let mcap = run.join("recording.mcap");
    let whole = std::fs::read(&mcap).unwrap();
    // Cut at two thirds: identical as far as it goes, and says how far.
    let cut = dir.join("cut");
    std::fs::create_dir_all(&cut).unwrap();
    std::fs::write(cut.join("recording.mcap"), &whole[..whole.len() * 2 / 3]).unwrap();
    let output = harness(&["replay", cut.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&output.stdout);
    assert_eq!(output.status.code(), Some(3), "{text}");
    assert!(text.contains("INCOMPLETE recording: ") && text.contains("% of the run compared"), "{text}");
    // A corrupt chunk in the middle: skipped, named, and the replay stops comparing before it.
    let damaged = dir.join("damaged");
    std::fs::create_dir_all(&damaged).unwrap();
    let mut bytes = whole.clone();
    let chunks = mcap::Summary::read(&whole).unwrap().unwrap().chunk_indexes;
    assert!(chunks.len() >= 3, "{} chunks", chunks.len());
    let last = chunks.last().unwrap();
    let middle = (last.chunk_start_offset + last.chunk_length / 2) as usize;
    for byte in &mut bytes[middle..middle + 16] {
        *byte ^= 0x5A;
    }
    std::fs::write(damaged.join("recording.mcap"), &bytes).unwrap();
    let output = harness(&["replay", damaged.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&output.stdout);
    assert_eq!(output.status.code(), Some(3), "{text}");
    assert!(text.contains("damaged at offset") && text.contains("INCOMPLETE"), "{text}");
    // With another law it diverges inside the part that is whole: exit 1.
    let output = harness(&["replay", damaged.to_str().unwrap(), "--law", "pid"]);
    assert_eq!(output.status.code(), Some(1), "{}", String::from_utf8_lossy(&output.stdout));
}

#[test]
fn a_killed_real_time_run_keeps_all_but_its_last_second() {
    let (dir, file) = workspace("killed-realtime", 600.0, "");
    let out = dir.join("runs");
    let mut child = Command::new(HARNESS)
        .args(["run", file.to_str().unwrap(), "--realtime", "--out", out.to_str().unwrap()])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(3500));
    child.kill().unwrap();
    child.wait().unwrap();
    let recording = read_recording(&run_dir(&out, "killed-realtime").join("recording.mcap")).unwrap();
    assert!(recording.truncated.is_some());
    // The run's clock starts with the loop, after start-up: of ~3 s at least ~1 s is kept.
    let last_s = recording.messages.values().filter_map(|m| m.last()).map(|(t, _)| t.as_secs_f64()).fold(0.0, f64::max);
    assert!(last_s >= 1.0, "the recording holds {last_s} s");
}

/// SIGTERM while a file of 100 000 Monte-Carlo variants is being expanded: the command ends
/// at the next variant with exit 130 (an expansion that ignored it would take minutes).
#[test]
fn a_signal_during_variant_expansion_ends_the_command() {
    if !have_tool("kill", &["-l"]) {
        return;
    }
    let (dir, _) = workspace("expansion", 1.0, "");
    let file = dir.join("many.toml");
    let text = scenario_text("many", 1.0, "")
        + "\n[monte_carlo]\nruns = 100000\nranges = { \"slip.right_ratio\" = [0.0, 0.2] }\n";
    std::fs::write(&file, text).unwrap();
    let mut child = Command::new(HARNESS)
        .args(["run", file.to_str().unwrap(), "--out", dir.join("runs").to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let signalled = Instant::now();
    assert!(Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap().success());
    let deadline = Instant::now() + Duration::from_secs(20);
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        assert!(Instant::now() < deadline, "still running 20 s after SIGTERM");
        std::thread::sleep(Duration::from_millis(5));
    };
    println!("ended {:.0} ms after SIGTERM", signalled.elapsed().as_secs_f64() * 1e3);
    assert_eq!(status.code(), Some(130));
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    assert!(stderr.contains("interrupted"), "{stderr}");
}

#[test]
fn the_same_run_named_twice_is_refused_before_anything_is_overwritten() {
    let (dir, file) = workspace("twice", 0.2, "");
    let out = dir.join("runs");
    let output = harness(&["run", file.to_str().unwrap(), file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("both name a run `twice`"), "{stderr}");
    assert!(!out.exists(), "nothing was run");
}

#[test]
fn replay_of_a_file_that_is_not_a_run_says_so_once() {
    let (_, file) = workspace("not-a-run", 0.2, "");
    let output = harness(&["replay", file.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2));
    assert!(stderr.contains("is a file, not a run's folder"), "{stderr}");
    let output = harness(&["replay", "/nonexistent/run"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(stderr.matches("No such file or directory").count(), 1, "{stderr}");
}
