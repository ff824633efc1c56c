//! The generated DBC, read by cantools (`pip install cantools`), decodes our frames to the same
//! values as our own decoder. CI installs cantools and sets CMOR_REQUIRE_TOOLS=1.

use std::io::Write as _;
use std::process::{Command, Stdio};

use cmor_protocol::cia402::{Controlword, Statusword};
use cmor_protocol::robot::{
    DriveCommand, DrivePosition, DriveStatus, GyroSample, MagnetForces, PoseHeading, PoseXy, RobotMessage, Wheel,
};

const DBC: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/cmor-robot.dbc");

const DECODE: &str = r#"
import json, sys, cantools
db = cantools.database.load_file(sys.argv[1])
for line in sys.stdin:
    frame_id, data = line.split()
    message = db.get_message_by_frame_id(int(frame_id, 16))
    print(json.dumps({"name": message.name, "signals": message.decode(bytes.fromhex(data), decode_choices=False)}))
"#;

/// Whether cantools is there; without it the test is skipped, unless CI requires the tools.
fn has_cantools() -> bool {
    let has_cantools = Command::new("python3").args(["-c", "import cantools"]).status().is_ok_and(|s| s.success());
    if !has_cantools {
        assert!(std::env::var_os("CMOR_REQUIRE_TOOLS").is_none(), "python3 with cantools is required but missing");
        eprintln!("skipped: python3 -m pip install cantools (.ci/run installs it)");
    }
    has_cantools
}

#[test]
fn cantools_decodes_our_frames_as_we_do() {
    if !has_cantools() {
        return;
    }
    let network = cmor_protocol::network::RobotNetwork::default();
    let messages = [
        (
            RobotMessage::DriveCommand(DriveCommand {
                wheel: Wheel::RearRight,
                controlword: Controlword(0x000F),
                target_velocity_rad_s: -12.345,
            }),
            vec![("controlword", 15.0), ("target_velocity", -12.345)],
        ),
        (
            RobotMessage::DriveStatus(DriveStatus {
                wheel: Wheel::FrontLeft,
                statusword: Statusword(0x0637),
                velocity_actual_rad_s: 9.876,
            }),
            vec![("statusword", f64::from(0x0637)), ("velocity_actual", 9.876)],
        ),
        (
            RobotMessage::DrivePosition(DrivePosition {
                wheel: Wheel::FrontRight,
                position_counts: -1_234_567,
                torque_actual_permille: -250,
            }),
            vec![("position_actual", -1.234567), ("torque_actual", -25.0)],
        ),
        (
            RobotMessage::MagnetForces(MagnetForces {
                wheel: Wheel::RearLeft,
                group_forces_n: [1200.0, 1180.5, 0.0],
                status: 1,
            }),
            vec![
                ("magnet_group_1_force", 1200.0),
                ("magnet_group_2_force", 1180.5),
                ("magnet_group_3_force", 0.0),
                ("status", 1.0),
            ],
        ),
        (RobotMessage::PoseXy(PoseXy { x_m: 1.5, y_m: -0.25 }), vec![("x", 1.5), ("y", -0.25)]),
        (
            RobotMessage::PoseHeading(PoseHeading { heading_rad: 3.0, age_s: 0.05, sequence: 7 }),
            vec![("heading", 3.0), ("age", 0.05), ("sequence", 7.0)],
        ),
    ];
    let input: String = messages
        .iter()
        .map(|(message, _)| {
            let frame = network.encode(message);
            let hex: String = frame.data().iter().map(|b| format!("{b:02x}")).collect();
            format!("{:x} {hex}\n", frame.id().raw())
        })
        .collect();
    let mut python = Command::new("python3")
        .args(["-c", DECODE, DBC])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    python.stdin.take().unwrap().write_all(input.as_bytes()).unwrap();
    let output = python.wait_with_output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let decoded: Vec<serde_json::Value> =
        String::from_utf8(output.stdout).unwrap().lines().map(|line| serde_json::from_str(line).unwrap()).collect();
    assert_eq!(decoded.len(), messages.len());
    for ((_, expected), decoded) in messages.iter().zip(&decoded) {
        for (signal, value) in expected {
            let got = decoded["signals"][signal].as_f64().unwrap_or_else(|| panic!("{signal} missing in {decoded}"));
            assert!(
                (got - value).abs() <= 1e-9 * value.abs().max(1.0),
                "{}.{signal}: cantools {got}, ours {value}",
                decoded["name"]
            );
        }
    }
}

#[test]
fn cantools_decodes_the_gyro_of_a_robot_that_carries_one() {
    if !has_cantools() {
        return;
    }
    use cmor_protocol::network::{NodeIds, RobotNetwork};
    let ids = NodeIds { gyro: Some(NodeIds::DEFAULT_GYRO), ..NodeIds::CMOR };
    let network = RobotNetwork::new(ids, cmor_protocol::units::DriveUnits::CMOR).unwrap();
    let dbc = std::env::temp_dir().join(format!("cmor-gyro-{}.dbc", std::process::id()));
    std::fs::write(&dbc, cmor_protocol::dbc::robot_dbc(&network)).unwrap();
    let sample = RobotMessage::GyroSample(GyroSample { yaw_rate_rad_s: -0.654321, yaw_angle_counts: -2_000_000 });
    let frame = network.encode(&sample);
    let hex: String = frame.data().iter().map(|b| format!("{b:02x}")).collect();
    let mut python = Command::new("python3")
        .args(["-c", DECODE, dbc.to_str().unwrap()])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    python.stdin.take().unwrap().write_all(format!("{:x} {hex}\n", frame.id().raw()).as_bytes()).unwrap();
    let output = python.wait_with_output().unwrap();
    let _ = std::fs::remove_file(&dbc);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let decoded: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(decoded["name"], "GYRO_TPDO1", "{decoded}");
    assert!((decoded["signals"]["yaw_rate"].as_f64().unwrap() + 0.654321).abs() < 1e-9, "{decoded}");
    assert!((decoded["signals"]["yaw_angle"].as_f64().unwrap() + 2.0).abs() < 1e-9, "{decoded}");
}
