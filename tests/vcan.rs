//! The vcan test set: SocketCAN on a real kernel CAN stack, checked with can-utils.
//!
//! The tests that need vcan0 are `#[ignore]`d on the host; `vcan_test_set_runs_on_real_vcan`
//! runs them all, in this same binary, through `vcan-setup/vcan-vm.sh`: directly where the
//! host has vcan, inside a User-mode Linux guest where its kernel has no CAN. So
//! `cargo test --workspace` covers them on any machine that can boot the guest.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use std::path::PathBuf;
use std::process::Child;
use std::time::Instant;

use cmor_bus::{Received, SocketCanPort};
use cmor_closed_loop_tests::workspace_binary;
use cmor_protocol::cia301::FunctionCode;
use cmor_protocol::cia402::{Command as DriveCommandKind, State};
use cmor_protocol::robot::RobotMessage;
use cmor_protocol::test_bus::TestMessage;
use cmor_protocol::{CanId, Frame};
use cmor_recorder::candump::parse_line;

/// The tests the guest runs: every `#[ignore]`d one of this file, counted from its source.
fn vcan_tests() -> usize {
    include_str!("vcan.rs").matches(concat!("#[ignore = ", "\"needs vcan")).count()
}
const RECEIVE_TIMEOUT: Duration = Duration::from_secs(2);

fn frame(id: u16, data: &[u8]) -> Frame {
    Frame::new(CanId::standard(id).unwrap(), data).unwrap()
}

fn receive_data(port: &SocketCanPort) -> Frame {
    match port.receive(RECEIVE_TIMEOUT).unwrap() {
        Some(Received::Data(frame)) => frame,
        other => panic!("expected a data frame on {}, got {other:?}", port.interface()),
    }
}

#[test]
fn vcan_test_set_runs_on_real_vcan() {
    if std::env::var_os("CMOR_IN_VCAN_VM").is_some() {
        return; // inside the guest, the ignored tests are the ones run
    }
    let host_has_vcan = Path::new("/sys/module/vcan").exists();
    if !host_has_vcan && !Path::new("/usr/bin/linux.uml").exists() {
        assert!(
            std::env::var_os("CMOR_REQUIRE_TOOLS").is_none(),
            "no vcan on this host and no user-mode-linux to boot a guest with it"
        );
        eprintln!("skipped: no vcan here and no user-mode-linux (apt install user-mode-linux; .ci/run does)");
        return;
    }
    let runner = Path::new(env!("CARGO_MANIFEST_DIR")).join("../vcan-setup/vcan-vm.sh");
    let this_binary = std::env::current_exe().unwrap();
    // target/<profile>/deps/<this>: the tests write under target/.
    let target_dir = this_binary.ancestors().nth(3).unwrap();
    let output = Command::new(runner)
        .env("CMOR_VM_WRITABLE", target_dir)
        .arg(&this_binary)
        .args(["--ignored", "--test-threads=1", "--nocapture"])
        .stdin(Stdio::null())
        .output()
        .expect("vcan-setup/vcan-vm.sh runs");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    println!("{stdout}");
    eprintln!("{stderr}");
    assert!(output.status.success(), "the vcan test set failed (exit {:?})", output.status.code());
    let expected = vcan_tests();
    assert!(expected >= 20, "{expected} vcan tests found in the source");
    assert!(stdout.contains(&format!("test result: ok. {expected} passed")), "not every vcan test ran: {stdout}");
}

#[test]
#[ignore = "needs vcan0"]
fn frames_cross_vcan_between_two_sockets() {
    let sender = SocketCanPort::open("vcan0").unwrap();
    let receiver = SocketCanPort::open("vcan0").unwrap();
    let frames = [
        frame(0x080, &[]),
        frame(0x181, &[0x37, 0x06, 0x10, 0x27, 0x00, 0x00]),
        Frame::new(CanId::extended(0x1ABC_DE01).unwrap(), &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
    ];
    for sent in &frames {
        sender.send(sent).unwrap();
        assert_eq!(&receive_data(&receiver), sent);
    }
    // The sender does not see its own frames unless asked to.
    assert_eq!(sender.receive(Duration::from_millis(50)).unwrap(), None);
}

#[test]
#[ignore = "needs vcan0"]
fn kernel_filters_pass_only_matching_ids() {
    let sender = SocketCanPort::open("vcan0").unwrap();
    let receiver = SocketCanPort::open("vcan0").unwrap();
    // TPDO1 of every node: 0x181–0x1FF.
    receiver.set_filters(&[(0x180, 0x780)]).unwrap();
    sender.send(&frame(0x201, &[0; 6])).unwrap();
    sender.send(&frame(0x182, &[1; 6])).unwrap();
    assert_eq!(receive_data(&receiver), frame(0x182, &[1; 6]));
    assert_eq!(receiver.receive(Duration::from_millis(50)).unwrap(), None);
}

/// Waits until `candump` has bound its socket (it shows in the kernel's receive list).
fn wait_for_listener(before: usize) {
    for _ in 0..200 {
        let lines = std::fs::read_to_string("/proc/net/can/rcvlist_all").map_or(0, |t| t.lines().count());
        if lines > before {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    panic!("candump did not bind to vcan0");
}

#[test]
#[ignore = "needs vcan0 and can-utils"]
fn candump_sees_our_frames_as_we_sent_them() {
    let before = std::fs::read_to_string("/proc/net/can/rcvlist_all").map_or(0, |t| t.lines().count());
    let candump = Command::new("candump").args(["-L", "-n", "3", "vcan0"]).stdout(Stdio::piped()).spawn().unwrap();
    wait_for_listener(before);
    let sender = SocketCanPort::open("vcan0").unwrap();
    let frames = [frame(0x701, &[0x05]), frame(0x201, &[0x0F, 0x00, 0x10, 0x27, 0, 0]), frame(0x080, &[])];
    for sent in &frames {
        sender.send(sent).unwrap();
    }
    let output = candump.wait_with_output().unwrap();
    let text = String::from_utf8(output.stdout).unwrap();
    let seen: Vec<Frame> = text.lines().map(|line| parse_line(line).unwrap().2).collect();
    assert_eq!(seen, frames, "{text}");
    assert!(text.lines().all(|line| line.contains(" vcan0 ")), "{text}");
}

#[test]
#[ignore = "needs vcan0 and can-utils"]
fn cansend_frames_are_decoded_or_rejected_with_the_reason() {
    let receiver = SocketCanPort::open("vcan0").unwrap();
    let cansend = |spec: &str| {
        let status = Command::new("cansend").args(["vcan0", spec]).status().unwrap();
        assert!(status.success(), "cansend vcan0 {spec}");
        receive_data(&receiver)
    };
    // Drive 1's TPDO1: statusword 0x0637 (operation enabled), velocity 10.000 rad/s.
    match cmor_protocol::network::RobotNetwork::default()
        .decode(&cansend("181#3706102700 00".replace(' ', "").as_str()))
    {
        Ok(RobotMessage::DriveStatus(status)) => assert!((status.velocity_actual_rad_s - 10.0).abs() < 1e-9),
        other => panic!("{other:?}"),
    }
    let too_short = cmor_protocol::network::RobotNetwork::default().decode(&cansend("181#37")).unwrap_err().to_string();
    assert!(too_short.contains("expected 6 data bytes"), "{too_short}");
    let extended =
        cmor_protocol::network::RobotNetwork::default().decode(&cansend("12345678#00")).unwrap_err().to_string();
    assert!(extended.contains("extended"), "{extended}");
}

#[test]
#[ignore = "needs vcan0"]
fn received_frames_carry_the_kernels_receive_time() {
    let sender = SocketCanPort::open("vcan0").unwrap();
    let receiver = SocketCanPort::open("vcan0").unwrap();
    receiver.enable_receive_timestamps().unwrap();
    let before = std::time::SystemTime::now();
    sender.send(&frame(0x181, &[1, 2, 3, 4, 5, 6])).unwrap();
    let (received, at) = receiver.receive_stamped(RECEIVE_TIMEOUT).unwrap().expect("a frame");
    let after = std::time::SystemTime::now();
    assert_eq!(received, Received::Data(frame(0x181, &[1, 2, 3, 4, 5, 6])));
    assert!(before <= at && at <= after, "{before:?} ≤ {at:?} ≤ {after:?}");
    assert_eq!(receiver.receive_stamped(Duration::from_millis(50)).unwrap(), None);
}

#[test]
#[ignore = "needs vcan0"]
fn receive_gives_up_after_its_timeout() {
    let receiver = SocketCanPort::open("vcan0").unwrap();
    receiver.set_filters(&[(0x7FF, 0x7FF)]).unwrap();
    let start = std::time::Instant::now();
    assert_eq!(receiver.receive(Duration::from_millis(100)).unwrap(), None);
    assert!(start.elapsed() >= Duration::from_millis(90));
}

// --- the two programs on vcan ----------------------------------------------------------------

/// The controller's heartbeat consumer time and its control period in these tests.
const HEARTBEAT_TIMEOUT: Duration = Duration::from_millis(150);
const PERIOD_S: f64 = 0.01;

/// `harness run SCENARIO --bus vcan0 --test-bus vcan1 --out OUT EXTRA…`, its stdout printed.
fn harness_over_vcan(scenario: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let output = Command::new(workspace_binary("harness"))
        .args(["run", scenario.to_str().unwrap(), "--bus", "vcan0", "--test-bus", "vcan1"])
        .args(["--out", out.to_str().unwrap()])
        .args(extra)
        .output()
        .unwrap();
    println!("{}", String::from_utf8_lossy(&output.stdout));
    output
}

/// A successful run's result.json.
fn run_result(output: &std::process::Output, run: &Path) -> serde_json::Value {
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    serde_json::from_str(&std::fs::read_to_string(run.join("result.json")).unwrap()).unwrap()
}

fn test_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("vcan-tests").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The mission of every guest run. The guest (one UML CPU at a 100 Hz tick, running the two
/// programs, the harness and the fault gateway) delays a drive's TPDO1 by up to ~65 ms (one run
/// through the gateway: SYNC → last drive TPDO p99 43 ms, max 65 ms), beyond the supervisor's
/// default 50 ms rule, which is a real bus's: once it stopped a healthy run before its fault.
/// Here the rule waits 200 ms; a silent drive is still caught (its heartbeat by 150 ms).
const MISSION: &str = r#"
[trajectory]
kind = "circle"
radius_m = 1.5
speed_m_s = 1.0

[supervisor]
drive_pdo_timeout_s = 0.2
"#;

/// The emulator and then the controller, started on vcan0/vcan1 from files in `dir`: each
/// program's own file, as a bench gives them (the emulator's from a scenario, as the harness
/// writes it).
fn start_programs(dir: &Path) -> (Child, Child) {
    let scenario = format!(
        "name = \"rt\"\nduration_s = 600.0\ncontrol_period_s = {PERIOD_S}\nseed = 5\n[slip]\nright_ratio = 0.1\nleft_ratio = 0.1\n{MISSION}"
    );
    let variant = cmor_scenario::parse(&scenario, Path::new("rt.toml")).unwrap().remove(0);
    let emulator_file = cmor_drive_emulator::EmulatorFile::from_config(&variant.scenario.emulator_config().unwrap());
    let emulator_config = dir.join("emulator.toml");
    std::fs::write(&emulator_config, toml::to_string(&emulator_file).unwrap()).unwrap();
    let config = dir.join("controller.toml");
    std::fs::write(&config, format!("control_period_s = {PERIOD_S}\n{MISSION}")).unwrap();
    let emulator = Command::new(workspace_binary("drive-emulator"))
        .args(["--bus", "vcan0", "--test-bus", "vcan1", "--config", emulator_config.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let controller = Command::new(workspace_binary("controller"))
        .args(["--bus", "vcan0", "--config", config.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    (emulator, controller)
}

/// Watches vcan0 until `done` says so or `limit` passes; returns when it was done.
fn watch(port: &SocketCanPort, limit: Duration, mut done: impl FnMut(&Frame) -> bool) -> Option<Instant> {
    let start = Instant::now();
    while start.elapsed() < limit {
        if let Some(Received::Data(frame)) = port.receive(Duration::from_millis(20)).unwrap()
            && done(&frame)
        {
            return Some(Instant::now());
        }
    }
    None
}

/// Until all four drives report operation enabled and a drive command asks for motion.
fn wait_until_tracking(robot: &SocketCanPort) {
    let mut enabled = [false; 4];
    let mut moving = false;
    // Generous: the first programs a fresh guest starts are read in through its host file system.
    let tracking = watch(robot, Duration::from_secs(30), |frame| {
        match cmor_protocol::network::RobotNetwork::default().decode(frame) {
            Ok(RobotMessage::DriveStatus(status)) => {
                enabled[status.wheel.index()] = status.statusword.state() == Some(State::OperationEnabled)
            }
            Ok(RobotMessage::DriveCommand(command)) => moving |= command.target_velocity_rad_s.abs() > 0.5,
            _ => {}
        }
        enabled.iter().all(|e| *e) && moving
    });
    assert!(tracking.is_some(), "the controller never drove the enabled drives: enabled {enabled:?}, moving {moving}");
}

fn kill_9(child: &mut Child) -> Instant {
    child.kill().unwrap();
    let at = Instant::now();
    child.wait().unwrap();
    at
}

#[test]
#[ignore = "needs vcan0 and vcan1"]
fn controller_and_emulator_close_the_loop_as_two_processes() {
    let robot = SocketCanPort::open("vcan0").unwrap();
    let test = SocketCanPort::open("vcan1").unwrap();
    let (emulator, controller) = start_programs(&test_dir("closed-loop"));
    wait_until_tracking(&robot);
    // The robot moves: the true pose on the test bus leaves the start.
    let mut start = None;
    let moved = (0..400).any(|_| match test.receive(Duration::from_millis(20)).unwrap() {
        Some(Received::Data(frame)) => match TestMessage::decode(&frame) {
            Ok(TestMessage::TruePoseXy { x_m, y_m }) => {
                let (x0, y0) = *start.get_or_insert((x_m, y_m));
                (x_m - x0).hypot(y_m - y0) > 0.2
            }
            _ => false,
        },
        _ => false,
    });
    assert!(moved, "the true pose did not move 0.2 m");
    // A frame from outside (can-utils) that the controller cannot take: logged with the reason.
    assert!(Command::new("cansend").args(["vcan0", "181#37"]).status().unwrap().success());
    std::thread::sleep(Duration::from_millis(100));
    // SIGTERM: the controller commands quick stop, then exits 0 with its timing figures.
    let status = Command::new("kill").args(["-TERM", &controller.id().to_string()]).status().unwrap();
    assert!(status.success());
    let quick_stop = watch(
        &robot,
        Duration::from_secs(2),
        |frame| matches!(cmor_protocol::network::RobotNetwork::default().decode(frame), Ok(RobotMessage::DriveCommand(c)) if c.controlword.command() == DriveCommandKind::QuickStop),
    );
    assert!(quick_stop.is_some(), "no quick stop after SIGTERM");
    let output = controller.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert!(stderr.contains("frame rejected") && stderr.contains("expected 6 data bytes"), "{stderr}");
    let figures: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert!(figures["timing"]["cycles"].as_u64().unwrap() > 50, "{figures}");
    println!("controller timing in the guest: {figures}");
    let status = Command::new("kill").args(["-TERM", &emulator.id().to_string()]).status().unwrap();
    assert!(status.success());
    let output = emulator.wait_with_output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    println!("emulator timing in the guest: {}", String::from_utf8_lossy(&output.stdout));
}

#[test]
#[ignore = "needs vcan0 and vcan1"]
fn killed_emulator_makes_the_controller_stop_within_its_heartbeat_timeout() {
    let robot = SocketCanPort::open("vcan0").unwrap();
    let (mut emulator, mut controller) = start_programs(&test_dir("kill-emulator"));
    wait_until_tracking(&robot);
    let killed_at = kill_9(&mut emulator);
    let stopped_at = watch(&robot, Duration::from_secs(2), |frame| {
        matches!(cmor_protocol::network::RobotNetwork::default().decode(frame), Ok(RobotMessage::DriveCommand(c)) if c.controlword.command() == DriveCommandKind::QuickStop)
    })
    .expect("the controller did not command a quick stop");
    let reaction = stopped_at - killed_at;
    println!("controller reaction to a killed emulator: {:.1} ms", reaction.as_secs_f64() * 1e3);
    // The last heartbeat came up to one heartbeat period before the kill; the consumer time
    // then runs out and the next cycle reacts. Two periods of margin for the guest's timer.
    assert!(reaction <= HEARTBEAT_TIMEOUT + Duration::from_secs_f64(3.0 * PERIOD_S), "{reaction:?}");
    kill_9(&mut controller);
}

#[test]
#[ignore = "needs vcan0 and vcan1"]
fn killed_controller_makes_the_drives_fault_within_their_heartbeat_timeout() {
    let robot = SocketCanPort::open("vcan0").unwrap();
    let (mut emulator, mut controller) = start_programs(&test_dir("kill-controller"));
    wait_until_tracking(&robot);
    let killed_at = kill_9(&mut controller);
    let mut faulted = [false; 4];
    let all_faulted_at = watch(&robot, Duration::from_secs(2), |frame| {
        if let (Ok(FunctionCode::Emcy(node)), Ok(RobotMessage::Emcy(emcy))) =
            (FunctionCode::of(frame.id()), cmor_protocol::network::RobotNetwork::default().decode(frame))
            && (1..=4).contains(&node.get())
            && emcy.error_code == 0x8130
        {
            faulted[usize::from(node.get() - 1)] = true;
        }
        faulted.iter().all(|f| *f)
    })
    .unwrap_or_else(|| panic!("not every drive reported heartbeat loss (EMCY 0x8130): {faulted:?}"));
    let reaction = all_faulted_at - killed_at;
    println!("drives' reaction to a killed controller: {:.1} ms", reaction.as_secs_f64() * 1e3);
    assert!(reaction <= HEARTBEAT_TIMEOUT + Duration::from_secs_f64(3.0 * PERIOD_S), "{reaction:?}");
    kill_9(&mut emulator);
}

/// `harness run --bus vcan0`: the harness starts both programs, taps both buses, measures,
/// records and stops them. The guest has one slow CPU (timer jitter of milliseconds), so the
/// position-error limit here is looser than the lockstep scenarios' (one run: 35 mm against
/// 21 mm in lockstep).
#[test]
#[ignore = "needs vcan0 and vcan1"]
fn harness_runs_a_scenario_over_vcan_with_both_programs() {
    let dir = test_dir("harness-over-vcan");
    let scenario = dir.join("circle.toml");
    std::fs::write(
        &scenario,
        format!(
            "name = \"circle-over-vcan\"\nduration_s = 3.0\ncontrol_period_s = {PERIOD_S}\nseed = 2\n[slip]\nright_ratio = 0.1\nleft_ratio = 0.1\n{MISSION}\n[assert]\nmax_position_error_m = 0.1\n"
        ),
    )
    .unwrap();
    let out = dir.join("runs");
    let run = out.join("circle-over-vcan.compensated");
    let result = run_result(&harness_over_vcan(&scenario, &out, &["--candump"]), &run);
    assert!(result["timing"]["controller"]["cycles"].as_u64().unwrap() > 200, "{}", result["timing"]);
    assert!(result["metrics"]["stop_reason"].is_null(), "{}", result["metrics"]["stop_reason"]);
    let recording = cmor_recorder::read_recording(&run.join("recording.mcap")).unwrap();
    assert_eq!(recording.truncated, None);
    let frames = recording.decode::<cmor_recorder::messages::CanFrame>(cmor_recorder::topics::Topic::RobotBus).unwrap();
    use cmor_recorder::messages::FrameSource;
    for source in [FrameSource::Controller, FrameSource::Emulator] {
        assert!(frames.iter().any(|(_, f)| f.source() == source), "no {source:?} frames recorded");
    }
    assert!(run.join("robot.candump.log").is_file() && run.join("report.html").is_file());
}

#[test]
#[ignore = "needs vcan0 and vcan2"]
fn the_fault_gateway_applies_the_timelines_bus_faults_between_two_vcan_buses() {
    let dir = test_dir("gateway");
    let scenario = dir.join("faults.toml");
    // Everything lost for the first second; then node 5 bus-off for good.
    std::fs::write(
        &scenario,
        format!(
            "name = \"gateway\"\nduration_s = 3.0\ncontrol_period_s = {PERIOD_S}\nseed = 9\n{MISSION}\n\
             [[faults]]\nkind = \"frame_loss\"\nstart_s = 0.0\nend_s = 1.0\nrate = 1.0\n\n\
             [[faults]]\nkind = \"bus_off\"\nstart_s = 1.0\nnode = 5\n"
        ),
    )
    .unwrap();
    let controller_side = SocketCanPort::open("vcan0").unwrap();
    let emulator_side = SocketCanPort::open("vcan2").unwrap();
    let gateway = Command::new(workspace_binary("fault-gateway"))
        .args(["--controller-bus", "vcan0", "--emulator-bus", "vcan2", "--duration-s", "2.5"])
        .args(["--scenario", scenario.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    std::thread::sleep(Duration::from_millis(200));
    let heartbeat = |node: u16| frame(0x700 + node, &[5]);
    let drain = |port: &SocketCanPort| {
        let mut frames = Vec::new();
        while let Some(Received::Data(frame)) = port.receive(Duration::from_millis(50)).unwrap() {
            frames.push(frame);
        }
        frames
    };
    for _ in 0..20 {
        controller_side.send(&heartbeat(0x10)).unwrap();
    }
    assert!(drain(&emulator_side).is_empty(), "frames crossed during total loss");
    while started.elapsed() < Duration::from_millis(1300) {
        std::thread::sleep(Duration::from_millis(20));
    }
    controller_side.send(&heartbeat(0x10)).unwrap();
    controller_side.send(&heartbeat(0x05)).unwrap();
    assert_eq!(drain(&emulator_side), [heartbeat(0x10)], "after the loss, all but the bus-off node's frames cross");
    emulator_side.send(&heartbeat(0x01)).unwrap();
    emulator_side.send(&heartbeat(0x05)).unwrap();
    assert_eq!(drain(&controller_side), [heartbeat(0x01)], "the way back carries the same faults");
    let output = gateway.wait_with_output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(summary["bus_faults"]["to_emulator"]["lost"], 21, "{summary}");
    assert_eq!(summary["bus_faults"]["to_controller"]["lost"], 1, "{summary}");
}

#[test]
#[ignore = "needs vcan0, vcan1 and vcan2"]
fn a_drive_going_bus_off_behind_the_gateway_stops_the_robot_in_a_harness_run() {
    let dir = test_dir("harness-gateway");
    let scenario = dir.join("bus-off.toml");
    std::fs::write(
        &scenario,
        format!(
            "name = \"bus-off-over-vcan\"\nduration_s = 4.0\ncontrol_period_s = 0.02\nseed = 3\n\
             [slip]\nright_ratio = 0.1\nleft_ratio = 0.1\n{MISSION}\n\
             [network]\nheartbeat_timeout_ms = 400\n\
             [[faults]]\nkind = \"bus_off\"\nstart_s = 2.0\nnode = 2\n\n\
             [assert]\nreaction = \"safe_stop\"\nmax_detection_s = 0.5\n"
        ),
    )
    .unwrap();
    let out = dir.join("runs");
    // Without the gateway's bus the harness says what is missing.
    let refused = harness_over_vcan(&scenario, &out, &["--no-record"]);
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("--emulator-bus"));
    // Four programs on the guest's one CPU (the gateway's two threads forwarding every frame)
    // stall a node's frames for ~150 ms at times: three runs in a row stopped before the fault
    // (a lost heartbeat, a late TPDO1, a drive "not following"). So this run carries half the
    // frames (a 20 ms period) and the consumer time waits 400 ms; the bus-off is still caught
    // by its drive's missing TPDO1 (200 ms, see `MISSION`), within the 0.5 s asserted.
    let output = harness_over_vcan(&scenario, &out, &["--no-record", "--emulator-bus", "vcan2"]);
    let result = run_result(&output, &out.join("bus-off-over-vcan.compensated"));
    let metrics = &result["metrics"];
    assert!(metrics["stop_reason"].as_str().is_some_and(|r| r.contains("0x02")), "{metrics}");
    assert!(metrics["bus_faults"]["lost"].as_u64().unwrap() > 0, "{metrics}");
    // The gateway counts its faults from the run's start (`--started-at-monotonic-ns`), so this
    // is measured from when the drive really went bus-off: its TPDO1 timeout, no less than
    // 200 ms after its last TPDO1 one period before (measured 0.196–0.205 s; 0.36–0.58 s while the
    // gateway counted from its own late spawn), and within the scenario's 0.5 s.
    let detection_s = metrics["detection_s"].as_f64().unwrap();
    println!("bus-off detected after {detection_s} s over vcan");
    assert!(detection_s >= 0.2 - 0.02, "{metrics}");
}

#[test]
#[ignore = "needs vcan0 and vcan1"]
fn a_scenarios_emulator_crash_kills_the_program_and_the_controller_stops_the_robot() {
    let dir = test_dir("harness-crash");
    let scenario = dir.join("crash.toml");
    std::fs::write(
        &scenario,
        format!(
            "name = \"crash-over-vcan\"\nduration_s = 4.0\ncontrol_period_s = {PERIOD_S}\nseed = 4\n\
             [slip]\nright_ratio = 0.1\nleft_ratio = 0.1\n{MISSION}\n\
             [[faults]]\nkind = \"process_crash\"\nstart_s = 2.0\nprogram = \"drive_emulator\"\n\n\
             [assert]\nreaction = \"safe_stop\"\nmax_detection_s = 0.5\n"
        ),
    )
    .unwrap();
    let out = dir.join("runs");
    let run = out.join("crash-over-vcan.compensated");
    let result = run_result(&harness_over_vcan(&scenario, &out, &[]), &run);
    assert!(
        // The drives' TPDO1 (due every SYNC) is missed 50 ms on; their heartbeats 150 ms on.
        result["metrics"]["stop_reason"].as_str().is_some_and(|r| r.contains("no TPDO1") || r.contains("heartbeat")),
        "{}",
        result["metrics"]
    );
    println!("emulator crash detected after {} s over vcan", result["metrics"]["detection_s"]);
    // The recording is finished and says what was done.
    let recording = cmor_recorder::read_recording(&run.join("recording.mcap")).unwrap();
    assert_eq!(recording.truncated, None);
    let logs = recording.decode::<cmor_recorder::messages::Log>(cmor_recorder::topics::Topic::Log).unwrap();
    assert!(logs.iter().any(|(_, l)| l.message.contains("drive-emulator killed")), "{logs:?}");
}

/// The robot's true speed, from the emulator's ground truth on the test bus.
fn true_speed_m_s(frame: &Frame, lateral: &mut f64) -> Option<f64> {
    match TestMessage::decode(frame) {
        Ok(TestMessage::TrueHeadingSpeed { speed_m_s, .. }) => Some(speed_m_s.hypot(*lateral)),
        Ok(TestMessage::TrueMotion { lateral_speed_m_s, .. }) => {
            *lateral = lateral_speed_m_s;
            None
        }
        _ => None,
    }
}

/// A test's program, killed and reaped if the test fails before it stops it: a program left
/// running would talk on the next test's bus.
struct KillOnDrop(Option<Child>);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        if let Some(mut child) = self.0.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Below this true speed the robot is at rest: it must stay there for `REST_HELD`.
const AT_REST_M_S: f64 = 0.001;
const REST_HELD: Duration = Duration::from_millis(500);
/// What an attack may take, over vcan in the one-CPU guest, from the attack to true rest.
const ATTACK_TO_REST: Duration = Duration::from_millis(1500);

/// Starts both programs, waits for the robot to move, runs `attack` (can-utils on vcan0),
/// and measures from it until the true speed is below 1 mm/s for good. Returns that time and
/// the controller's stderr (where it names the cause).
fn attack(name: &str, attack: &[&[&str]]) -> (Duration, String) {
    let robot = SocketCanPort::open("vcan0").unwrap();
    let test = SocketCanPort::open("vcan1").unwrap();
    let (emulator, controller) = start_programs(&test_dir(name));
    let (mut emulator, mut controller) = (KillOnDrop(Some(emulator)), KillOnDrop(Some(controller)));
    // Read as written: a program blocked on a full stderr pipe would freeze the plant.
    let drain = |child: &mut KillOnDrop| {
        let mut pipe = child.0.as_mut().and_then(|c| c.stderr.take()).unwrap();
        std::thread::spawn(move || {
            let mut text = String::new();
            let _ = std::io::Read::read_to_string(&mut pipe, &mut text);
            text
        })
    };
    let (emulator_stderr, controller_stderr) = (drain(&mut emulator), drain(&mut controller));
    wait_until_tracking(&robot);
    let mut lateral = 0.0;
    let moving =
        watch(&test, Duration::from_secs(5), |frame| true_speed_m_s(frame, &mut lateral).is_some_and(|v| v > 0.5));
    assert!(moving.is_some(), "{name}: the robot never drove at 0.5 m/s");
    let attacked_at = Instant::now();
    for command in attack {
        let status = Command::new(command[0]).args(&command[1..]).status().unwrap();
        assert!(status.success(), "{name}: {command:?}");
    }
    let mut rest_since: Option<Instant> = None;
    let mut last_speeds = std::collections::VecDeque::new();
    let held = watch(&test, Duration::from_secs(6), |frame| {
        let Some(speed) = true_speed_m_s(frame, &mut lateral) else { return false };
        last_speeds.push_back(speed);
        if last_speeds.len() > 5 {
            last_speeds.pop_front();
        }
        if speed >= AT_REST_M_S {
            rest_since = None;
            return false;
        }
        let since = *rest_since.get_or_insert_with(Instant::now);
        since.elapsed() >= REST_HELD
    });
    let stop = |mut child: KillOnDrop, stderr: std::thread::JoinHandle<String>| {
        let mut child = child.0.take().unwrap();
        let _ = Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
        child.wait().unwrap();
        stderr.join().unwrap()
    };
    let controller_stderr = stop(controller, controller_stderr);
    let emulator_stderr = stop(emulator, emulator_stderr);
    assert!(
        held.is_some(),
        "{name}: the true speed never stayed below 1 mm/s (last: {last_speeds:?} m/s)\ncontroller:\n{controller_stderr}\nemulator:\n{emulator_stderr}"
    );
    let to_rest = rest_since.unwrap() - attacked_at;
    println!("{name}: true speed below 1 mm/s {:.0} ms after the attack", to_rest.as_secs_f64() * 1e3);
    (to_rest, controller_stderr)
}

fn assert_stopped_for(name: &str, (to_rest, stderr): (Duration, String), cause: &str) {
    assert!(to_rest <= ATTACK_TO_REST, "{name}: at rest only {to_rest:?} after the attack");
    let ended = stderr.lines().find(|l| l.starts_with("controller: ended in")).unwrap_or_default();
    assert!(ended.contains("safe stop") && ended.contains(cause), "{name}: `{ended}`\n{stderr}");
}

#[test]
#[ignore = "needs vcan0, vcan1 and can-utils"]
fn a_rogue_nmt_pre_operational_stops_the_robot_and_is_named() {
    let outcome = attack("rogue-pre-operational", &[&["cansend", "vcan0", "000#8000"]]);
    assert_stopped_for("000#8000", outcome, "another master on the bus: NMT command (0x000)");
}

#[test]
#[ignore = "needs vcan0, vcan1 and can-utils"]
fn a_rogue_nmt_stop_of_one_drive_stops_the_robot_and_is_named() {
    let outcome = attack("rogue-stop", &[&["cansend", "vcan0", "000#0201"]]);
    assert_stopped_for("000#0201", outcome, "NMT command");
}

#[test]
#[ignore = "needs vcan0, vcan1 and can-utils"]
fn a_rogue_nmt_reset_of_every_node_stops_the_robot_and_is_named() {
    let outcome = attack("rogue-reset", &[&["cansend", "vcan0", "000#8100"]]);
    assert_stopped_for("000#8100", outcome, "NMT command");
}

#[test]
#[ignore = "needs vcan0, vcan1 and can-utils"]
fn a_sync_storm_stops_the_robot_and_is_named() {
    let outcome = attack("sync-storm", &[&["cangen", "vcan0", "-I", "080", "-L", "0", "-g", "1", "-n", "300"]]);
    assert_stopped_for("SYNC storm", outcome, "SYNC (0x080)");
}

#[test]
#[ignore = "needs vcan0, vcan1 and can-utils"]
fn a_random_flood_stops_the_robot() {
    // Random standard identifiers, lengths and data; whatever they hit, the robot stops.
    let outcome = attack("random-flood", &[&["cangen", "vcan0", "-g", "1", "-n", "500"]]);
    let (to_rest, stderr) = &outcome;
    assert!(*to_rest <= ATTACK_TO_REST + Duration::from_millis(500), "at rest {to_rest:?} after the flood");
    assert!(stderr.contains("controller: ended in safe stop"), "{stderr}");
}

#[test]
#[ignore = "needs vcan0, vcan1 and can-utils"]
fn a_forged_emcy_stops_the_robot_and_is_named() {
    let outcome = attack("forged-emcy", &[&["cansend", "vcan0", "081#1023010000000000"]]);
    assert_stopped_for("forged EMCY", outcome, "drive 0x01 emergency 0x2310");
}

#[test]
#[ignore = "needs vcan0, vcan1 and can-utils"]
fn sdo_garbage_and_a_write_to_the_heartbeat_consumer_stop_the_robot_and_are_named() {
    // Garbage to drive 0x01 (logged, counted), then 0x1016:1 = 0: it would leave the drive
    // blind to a controller crash, so it is a safe stop.
    let outcome = attack(
        "sdo-attack",
        &[&["cansend", "vcan0", "601#DEADBEEF01020304"], &["cansend", "vcan0", "601#2316100100000000"]],
    );
    let stderr = outcome.1.clone();
    assert!(stderr.contains("frame of another master") && stderr.contains("SDO request"), "{stderr}");
    assert_stopped_for("SDO write 0x1016:1", outcome, "SDO write to a configured object (0x601)");
}

/// The emulator program alone on vcan0/vcan1, configured by `config_text`.
fn start_emulator(dir: &Path, config_text: &str) -> Child {
    let config = dir.join("emulator.toml");
    std::fs::write(&config, config_text).unwrap();
    let emulator = Command::new(workspace_binary("drive-emulator"))
        .args(["--bus", "vcan0", "--test-bus", "vcan1", "--config", config.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    emulator
}

/// python-canopen, a third-party master, on the emulated yaw-rate gyro (`[network.nodes] gyro`,
/// `docs/cmor-gyro.eds`): boot-up, every EDS entry by SDO, the TPDO configuration read from the
/// node, its TPDO1 on the master's SYNC decoded by it; the robot at rest reads the bias.
#[test]
#[ignore = "needs vcan0 and vcan1"]
fn python_canopen_reads_the_gyro_node_by_sdo_and_its_tpdo_on_sync() {
    let dir = test_dir("python-gyro");
    let mut emulator = start_emulator(&dir, "sync_period_s = 0.01\n[network.nodes]\ngyro = 0x22\n");
    let eds = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/cmor-gyro.eds");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/canopen_gyro.py");
    let output = Command::new("python3").arg(&script).args(["vcan0", eds.to_str().unwrap(), "34"]).output().unwrap();
    kill_9(&mut emulator);
    let stdout = String::from_utf8_lossy(&output.stdout);
    println!("python-canopen on the gyro: {stdout}");
    assert!(output.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    let seen: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert!(seen["samples"].as_u64().unwrap() >= 100, "{seen}");
    // Every entry of docs/cmor-gyro.eds is readable.
    assert_eq!(seen["entries_read"], 17, "{seen}");
}

/// python-canopen, a third-party master, configures and drives one emulated vendor drive as an
/// integrator would: scan, every EDS entry by SDO (texts segmented), a refused mode, PDO remap
/// by `save()` taking effect, BaseNode402 to OPERATION ENABLED, velocity by RPDO and back by
/// TPDO, EMCY 0x8130 and quick stop when its heartbeat stops.
#[test]
#[ignore = "needs vcan0 and vcan1"]
fn python_canopen_masters_each_vendor_drive_through_scan_sdo_remap_cia402_and_emcy() {
    use cmor_protocol::drive_profile::DriveProfile;
    for profile in [DriveProfile::VendorRpm, DriveProfile::VendorIncrements] {
        let facts = profile.facts();
        let dir = test_dir(&format!("python-master-{}", facts.name));
        let config = format!("sync_period_s = 0.01\n[network]\ndrive_profile = \"{}\"\n", facts.name);
        let mut emulator = start_emulator(&dir, &config);
        let eds = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs").join(facts.eds_file);
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/canopen_master.py");
        // 2 rad/s at the wheel in the drive's own counts.
        let counts = facts.units.drive_units().unwrap().velocity_counts(2.0);
        let output = Command::new("python3")
            .arg(&script)
            .args(["vcan0", eds.to_str().unwrap(), "2", facts.device_name, &counts.to_string()])
            .output()
            .unwrap();
        kill_9(&mut emulator);
        let stdout = String::from_utf8_lossy(&output.stdout);
        println!("python-canopen master of a {} drive: {stdout}", facts.name);
        assert!(output.status.success(), "{}: {stdout}\n{}", facts.name, String::from_utf8_lossy(&output.stderr));
        let seen: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
        assert!(seen["entries_read"].as_u64().unwrap() > 40, "{seen}");
        assert_eq!(seen["mode_3_abort"], "0x6090030", "{seen}");
        assert_eq!(seen["device_name_by_block"], facts.device_name, "{seen}");
        assert_eq!(seen["name_write_abort"], "0x6010002", "read only: {seen}");
    }
}

/// The project's controller against python-canopen LocalNode slaves built from the vendor-rpm
/// drive's EDS (event-driven PDOs, TPDO1 the statusword alone at power-on) and the sensors'
/// EDS files, with a kinematic robot behind them: a third-party CANopen stack on the device
/// side. The controller resets them, checks identity and factor group, remaps the PDOs, enables
/// the drives and tracks the circle in the drives' rpm.
#[test]
#[ignore = "needs vcan0 and vcan1"]
fn the_controller_configures_and_drives_python_canopen_slaves_built_from_the_vendor_eds() {
    let dir = test_dir("localnode-robot");
    let docs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/localnode_robot.py");
    let mut robot = Command::new("python3")
        .arg(&script)
        .arg("vcan0")
        .args(["vendor-rpm-drive.eds", "cmor-force-sensor.eds", "cmor-pose-source.eds"].map(|f| docs.join(f)))
        .arg("16")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Python builds nine nodes from their EDS files first (seconds in the guest).
    let mut robot_out = std::io::BufReader::new(robot.stdout.take().unwrap());
    let mut ready = String::new();
    std::io::BufRead::read_line(&mut robot_out, &mut ready).unwrap();
    assert_eq!(ready.trim(), "ready");
    let config = dir.join("controller.toml");
    let description =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/drives/vendor-rpm.toml"))
            .unwrap();
    let drives = &description[description.find("\n[network.drives]").unwrap()..description.find("\n[plant]").unwrap()];
    // 20 ms, and 0.5 s for a drive's TPDO1: the nine Python slaves share the guest's one CPU
    // with the controller (a bench setting, as MISSION's own).
    let mission = MISSION.replace("drive_pdo_timeout_s = 0.2", "drive_pdo_timeout_s = 0.5");
    let eds = format!(
        "[eds]\ndrives = {:?}\nforce_sensors = {:?}\npose_source = {:?}\n",
        docs.join("vendor-rpm-drive.eds"),
        docs.join("cmor-force-sensor.eds"),
        docs.join("cmor-pose-source.eds")
    );
    // Long values by block transfer, which python-canopen's server does not have: its block
    // upload switches to a segmented one, its block download is refused and the controller
    // writes the label (0x2010, in vendor-rpm.toml's parameters) by segments instead.
    let network = "[network]\nlong_sdo_transfer = \"block\"\n";
    std::fs::write(&config, format!("control_period_s = 0.02\n{eds}{mission}\n{network}{drives}")).unwrap();
    let dcf_dir = dir.join("dcf");
    let controller = Command::new(workspace_binary("controller"))
        .args(["--bus", "vcan0", "--config", config.to_str().unwrap(), "--duration-s", "10"])
        .args(["--dcf-dir", dcf_dir.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let controller = controller.wait_with_output().unwrap();
    let robot = robot.wait_with_output().unwrap();
    let controller_log = String::from_utf8_lossy(&controller.stderr);
    let mut stdout = String::new();
    std::io::Read::read_to_string(&mut robot_out, &mut stdout).unwrap();
    println!("python-canopen slaves under the controller: {stdout}");
    eprintln!("{}", String::from_utf8_lossy(&robot.stderr));
    assert!(robot.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&robot.stderr));
    assert!(controller.status.success(), "{controller_log}");
    assert!(!controller_log.contains("configuration failed"), "{controller_log}");
    let seen: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(seen["tpdo1_configured"], serde_json::json!(["0x6041", "0x606c"]), "{seen}");
    // Tracked for seconds, a good part of the way round, on the circle.
    assert!(seen["tracked_s"].as_f64().unwrap() > 4.0, "{seen}\n{controller_log}");
    assert!(seen["travelled_rad"].as_f64().unwrap() > 2.0, "{seen}\n{controller_log}");
    assert!(seen["max_radial_error_m"].as_f64().unwrap() < 0.1, "{seen}");
    // `--duration-s` ended it with a quick stop.
    assert!(seen["states"].as_array().unwrap().iter().all(|s| s == "QUICK STOP ACTIVE"), "{seen}");
    // The record of what each node was told: its EDS with the values written.
    let drive_dcf = std::fs::read_to_string(dcf_dir.join("node-0x01.dcf")).unwrap();
    assert!(drive_dcf.contains("[DeviceComissioning]\nNodeID=0x01\nNodeName=drive_front_left"), "{drive_dcf}");
    assert!(drive_dcf.contains("ParameterValue=0x606C0020"), "TPDO1's new second entry");
    assert!(drive_dcf.contains("ParameterValue=CMo-R wheel axis"), "the label, a text");
    assert_eq!(seen["labels"], serde_json::json!(vec!["CMo-R wheel axis"; 4]), "{seen}");
    assert_eq!(std::fs::read_dir(&dcf_dir).unwrap().count(), 9);
}

/// python-can's socketcand client joins vcan0 through `can-hub` over TCP: its frame reaches a
/// SocketCAN socket on the bus, and a frame sent on the bus reaches it.
#[test]
#[ignore = "needs vcan0"]
fn python_cans_socketcand_client_joins_the_bus_through_can_hub() {
    let mut hub = Command::new(workspace_binary("can-hub"))
        .args(["--bus", "vcan0", "--listen", "127.0.0.1:29536", "--duration-s", "30"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let port = SocketCanPort::open("vcan0").unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/socketcand_client.py");
    let client = Command::new("python3")
        .arg(&script)
        .args(["127.0.0.1", "29536", "vcan0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let heard = watch(&port, Duration::from_secs(10), |frame| {
        frame.id() == CanId::Standard(0x123) && frame.data() == [1, 2, 3]
    });
    if heard.is_none() {
        kill_9(&mut hub);
        let client = client.wait_with_output().unwrap();
        let hub = hub.wait_with_output().unwrap();
        panic!(
            "the client's frame did not reach vcan0\nclient: {}{}\nhub: {}",
            String::from_utf8_lossy(&client.stdout),
            String::from_utf8_lossy(&client.stderr),
            String::from_utf8_lossy(&hub.stderr)
        );
    }
    port.send(&frame(0x321, &[0xCA, 0xFE])).unwrap();
    let output = client.wait_with_output().unwrap();
    kill_9(&mut hub);
    let stdout = String::from_utf8_lossy(&output.stdout);
    println!("python-can socketcand client through can-hub: {stdout}");
    assert!(output.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    let seen: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(seen, serde_json::json!({"id": 0x321, "data": [0xCA, 0xFE], "extended": false}));
}
