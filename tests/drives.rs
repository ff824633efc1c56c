//! The controller against drives that are not the emulator's own: each drive profile, told to
//! the controller in `[network.drives]`, is identified, configured (PDOs remapped by CiA 301's
//! sequence, units converted) and tracked; a controller told the wrong thing is refused at
//! start-up where the drive can say so, and where it cannot, the run shows what that costs.

use std::path::Path;

use cmor_closed_loop_tests::run;
use cmor_controller::{CheckKind, ConfigurationFailure, StopReason};

/// The circle on `profile`'s drives, with `drives` as the controller's `[network.drives]`.
fn circle_on(profile: &str, drives: &str) -> String {
    format!(
        r#"
name = "circle-on-{profile}"
duration_s = 8.0
control_period_s = 0.01
seed = 3
[hardware]
drive_profile = "{profile}"
[plant]
model = "lagged"
time_constant_s = 0.02
accel_limit_rad_s2 = 50.0
[trajectory]
kind = "circle"
radius_m = 1.5
speed_m_s = 1.0
{drives}
"#
    )
}

const VENDOR_RPM: &str = r#"
[network.drives.identity]
vendor_id = 0
product_code = 0x04020030
revision = 0x00040002
[network.drives.units]
gear_ratio = 30.0
encoder_counts_per_rev = 4096
velocity = "motor_rpm"
position = "motor_increments"
acceleration = "motor_rpm_per_s"
[[network.drives.parameters]]
index = 0x2010
text = "CMo-R wheel axis"
"#;

const VENDOR_INCREMENTS: &str = r#"
[network.drives.identity]
product_code = 0x04020020
[network.drives.units]
gear_ratio = 20.0
encoder_counts_per_rev = 4096
velocity = "motor_increments_per_s"
position = "motor_increments"
acceleration = "motor_increments_per_s2"
"#;

#[test]
fn every_drive_profile_described_as_it_is_is_configured_and_tracked() {
    for (profile, drives) in [("cmor", ""), ("vendor-rpm", VENDOR_RPM), ("vendor-increments", VENDOR_INCREMENTS)] {
        let outcome = run(&circle_on(profile, drives));
        let m = &outcome.metrics;
        assert_eq!(m.stop_reason, None, "{profile}");
        let started = m.tracking_started_s.unwrap_or_else(|| panic!("{profile}: never tracked"));
        assert!(started < 0.5, "{profile}: tracking from {started} s");
        assert!(m.max_position_error_m < 0.02, "{profile}: {} m", m.max_position_error_m);
    }
}

#[test]
fn a_vendor_drive_described_as_the_cmor_drive_is_refused_by_its_identity() {
    let outcome = run(&circle_on("vendor-rpm", ""));
    let reason = outcome.metrics.stop_reason.expect("start-up is refused");
    assert!(
        matches!(
            reason,
            StopReason::ConfigurationFailed(ConfigurationFailure::Mismatch {
                node: 1,
                index: 0x1018,
                sub: 2,
                check: CheckKind::Identity,
                expected: 0x0402_0001,
                found: 0x0402_0030,
            })
        ),
        "{reason:?}"
    );
    assert!(reason.to_string().contains("product code"), "{reason}");
    assert_eq!(outcome.metrics.tracking_started_s, None);
}

#[test]
fn a_wrong_gear_is_caught_by_the_drives_factor_group() {
    let outcome = run(&circle_on("vendor-rpm", &VENDOR_RPM.replace("gear_ratio = 30.0", "gear_ratio = 20.0")));
    let reason = outcome.metrics.stop_reason.expect("start-up is refused");
    assert!(
        matches!(
            reason,
            StopReason::ConfigurationFailed(ConfigurationFailure::Mismatch {
                index: 0x6091,
                check: CheckKind::Units,
                expected: 20,
                found: 30,
                ..
            })
        ),
        "{reason:?}"
    );
}

/// A drive without CiA 402's factor group cannot say what it counts in, and its velocity
/// feedback comes back in the same wrong units the command went out in: the controller's
/// own checks see nothing. What is left is the pose source disagreeing with the odometry. A law
/// on the pose estimator (`shifted`) feels it as tracking error, five times the correctly
/// described run's (and slip would mask it). The default law's per-side slip filter takes it
/// for slip, alike on both sides and by the gears' ratio (p ≈ 20/30, a wheel turning less than
/// the ground passes: no tyre does that), and tracks on.
#[test]
fn a_wrong_gear_on_a_drive_without_a_factor_group_shows_only_as_tracking_error_or_as_slip() {
    let wrong_gear = VENDOR_INCREMENTS.replace("gear_ratio = 20.0", "gear_ratio = 30.0");
    let shifted = |drives: &str| run(&(circle_on("vendor-increments", drives) + "[controller]\nlaw = \"shifted\"\n"));
    let (right, wrong) = (shifted(VENDOR_INCREMENTS), shifted(&wrong_gear));
    assert_eq!(wrong.metrics.stop_reason, None);
    let (good, bad) = (right.metrics.max_position_error_m, wrong.metrics.max_position_error_m);
    assert!(bad > 5.0 * good && bad > 0.05, "described right {good} m, wrong {bad} m");

    let (right, wrong) =
        (run(&circle_on("vendor-increments", VENDOR_INCREMENTS)), run(&circle_on("vendor-increments", &wrong_gear)));
    assert_eq!(wrong.law, "compensated");
    assert_eq!(wrong.metrics.stop_reason, None);
    let (good, bad) = (right.metrics.final_p_hat, wrong.metrics.final_p_hat);
    assert!((good - 1.0).abs() < 0.02 && (bad - 20.0 / 30.0).abs() < 0.02, "p described right {good}, wrong {bad}");
}

#[test]
fn drives_and_sensors_on_other_node_ids_are_configured_and_tracked() {
    let nodes =
        "[network.nodes]\ndrives = [5, 6, 7, 8]\nforce_sensors = [0x31, 0x32, 0x33, 0x34]\npose_source = 0x40\n";
    let outcome = run(&circle_on("cmor", nodes));
    assert_eq!(outcome.metrics.stop_reason, None);
    assert!(outcome.metrics.tracking_started_s.is_some());
    assert!(outcome.metrics.max_position_error_m < 0.02, "{}", outcome.metrics.max_position_error_m);
}

#[test]
fn a_node_id_given_two_roles_is_refused_with_its_key() {
    let toml = circle_on("cmor", "[network.nodes]\npose_source = 2\n");
    let error = cmor_scenario::parse(&toml, Path::new("two-roles.toml"))
        .map(|variants| cmor_harness::lockstep::run(&variants[0], Default::default()).map(|_| ()));
    let message = match error {
        Err(error) => error.to_string(),
        Ok(Err(error)) => format!("{error:#}"),
        Ok(Ok(())) => panic!("a node id with two roles ran"),
    };
    assert!(message.contains("network.nodes") && message.contains("node 0x02"), "{message}");
}

#[test]
fn every_drive_scenario_passes_its_assertions() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/drives");
    let mut ran = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        for variant in cmor_scenario::load(&path).unwrap() {
            let outcome = cmor_harness::lockstep::run(&variant, Default::default()).unwrap();
            assert!(outcome.passed, "{}: {:?}", variant.name, outcome.verdicts);
            ran += 1;
        }
    }
    assert!(ran >= 2, "{ran} drive scenarios");
}

/// The DCFs of a run on vendor drives, loaded by python-canopen: the node id commissioned, and
/// every value start-up wrote as the entry's `ParameterValue`.
#[test]
fn the_dcf_of_every_configured_node_loads_in_python_canopen_with_what_start_up_wrote() {
    let has_canopen =
        std::process::Command::new("python3").args(["-c", "import canopen"]).status().is_ok_and(|s| s.success());
    if !has_canopen {
        assert!(std::env::var_os("CMOR_REQUIRE_TOOLS").is_none(), "python3 with canopen is required but missing");
        eprintln!("skipped: python3 -m pip install canopen (.ci/run installs it)");
        return;
    }
    let variant = cmor_closed_loop_tests::variant(&circle_on("vendor-rpm", VENDOR_RPM));
    let outcome = cmor_harness::lockstep::run(&variant, Default::default()).unwrap();
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("dcf-vendor-rpm");
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(cmor_harness::dcf_record::write_dcfs(&dir, &variant, &outcome.configured).unwrap(), 9);
    // The last value written to each object of drive 1 is what its DCF must say.
    let mut expected = std::collections::BTreeMap::new();
    for (node, address, value) in &outcome.configured {
        if node.get() == 1 {
            let value = match value {
                cmor_protocol::dcf::ParameterValue::Number(n) => serde_json::json!(n),
                cmor_protocol::dcf::ParameterValue::Text(text) => serde_json::json!(text),
            };
            expected.insert((address.index, address.sub), value);
        }
    }
    assert!(expected.len() > 20, "{expected:?}");
    let script = r#"
import json, sys, canopen
od = canopen.import_od(sys.argv[1])
out = {"node_id": od.node_id, "values": []}
for obj in od.values():
    entries = [obj] if isinstance(obj, canopen.objectdictionary.ODVariable) else list(obj.values())
    for v in entries:
        if v.value is not None:
            out["values"].append([v.index, v.subindex, v.value])
print(json.dumps(out))
"#;
    let dcf = dir.join("dcf/node-0x01.dcf");
    let output = std::process::Command::new("python3").args(["-c", script, dcf.to_str().unwrap()]).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let loaded: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(loaded["node_id"], 1);
    let values: std::collections::BTreeMap<(u16, u8), serde_json::Value> = loaded["values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| {
            let value = v[2].as_i64().map_or_else(|| v[2].clone(), |n| serde_json::json!(n as u32));
            ((v[0].as_u64().unwrap() as u16, v[1].as_u64().unwrap() as u8), value)
        })
        .collect();
    assert_eq!(values, expected);
}

/// Start-up reads each drive's name (0x1008) and writes its label (0x2010, a
/// `[[network.drives.parameters]]` text) by segmented transfer, and by block transfer when
/// `long_sdo_transfer = "block"`, from and to the emulated drive as it would a real one
/// (the emulator's server is checked against python-canopen's block client in tests/vcan.rs).
#[test]
fn start_up_moves_long_values_by_segmented_and_by_block_transfer() {
    use cmor_controller::Phase;
    use cmor_protocol::cia301::sdo::ObjectAddress;
    use cmor_protocol::cia301::sdo_server::SdoServer;
    use cmor_protocol::dcf::ParameterValue;
    use cmor_protocol::robot::Wheel;
    use std::time::Duration;
    let label = ObjectAddress { index: 0x2010, sub: 0 };
    for protocol in ["segmented", "block"] {
        let drives = format!("[network]\nlong_sdo_transfer = \"{protocol}\"\n{VENDOR_RPM}");
        let variant = cmor_closed_loop_tests::variant(&circle_on("vendor-rpm", &drives));
        let mut lockstep = cmor_harness::lockstep::Lockstep::new(&variant).unwrap();
        lockstep.tap();
        let period = Duration::from_millis(10);
        for k in 0..100 {
            lockstep.step(period * k).unwrap();
            if lockstep.controller.phase() == Phase::Tracking {
                break;
            }
        }
        assert_eq!(lockstep.controller.phase(), Phase::Tracking, "{protocol}");
        // On the wire, drive 1's SDO: block upload initiates (0xA4, CRC) and block download
        // ends (0xC1 | unused << 2) only in the block run; segmented downloads' initiates (0x21)
        // only in the other.
        let requests: Vec<u8> =
            lockstep.tapped_mut().iter().filter(|t| t.frame.id().raw() == 0x601).map(|t| t.frame.data()[0]).collect();
        let block = requests.contains(&0xA4) && requests.iter().any(|&c| c & 0xE3 == 0xC1);
        assert_eq!(block, protocol == "block", "{protocol}: {requests:02X?}");
        assert_eq!(requests.contains(&0x21), protocol == "segmented", "{protocol}");
        let mut names: Vec<(u8, &str)> =
            lockstep.controller.device_names().iter().map(|(node, name)| (node.get(), name.as_str())).collect();
        names.sort();
        let expected = cmor_protocol::drive_profile::DriveProfile::VendorRpm.facts().device_name;
        assert!(expected.len() > 7, "longer than one segment");
        assert_eq!(names, [(1, expected), (2, expected), (3, expected), (4, expected)], "{protocol}");
        for wheel in Wheel::ALL {
            assert_eq!(
                lockstep.emulator.drive(wheel).read_long(label).as_deref(),
                Some(&b"CMo-R wheel axis"[..]),
                "{protocol}: the drive holds the label"
            );
        }
        let text = ParameterValue::Text("CMo-R wheel axis".into());
        let labelled = lockstep.controller.configuration_written().iter().filter(|(_, a, v)| *a == label && *v == text);
        assert_eq!(labelled.count(), 4, "{protocol}: in the record the DCF is made from");
    }
}

/// A parameter the drive refuses (a text for 0x1008, which is constant) ends start-up; the
/// message names the object as the drive's EDS does, which CiA 301's generic names do not.
#[test]
fn a_refused_parameter_stops_start_up_naming_the_object_as_the_eds_does() {
    use cmor_controller::Phase;
    use std::time::Duration;
    let drives = format!("{VENDOR_RPM}[[network.drives.parameters]]\nindex = 0x1008\ntext = \"my own name\"\n");
    let variant = cmor_closed_loop_tests::variant(&circle_on("vendor-rpm", &drives));
    let mut lockstep = cmor_harness::lockstep::Lockstep::new(&variant).unwrap();
    let period = Duration::from_millis(10);
    for k in 0..100 {
        lockstep.step(period * k).unwrap();
    }
    let Phase::SafeStop { reason } = lockstep.controller.phase() else { panic!("start-up went on") };
    assert!(matches!(
        reason,
        StopReason::ConfigurationFailed(ConfigurationFailure::Rejected { index: 0x1008, abort_code: 0x0601_0002, .. })
    ));
    let message = lockstep.controller.describe_stop(reason);
    assert!(message.contains("0x1008:00 (Manufacturer device name)"), "{message}");
    assert!(message.contains("attempt to write a read-only object"), "{message}");
    assert!(reason.to_string().contains("0x1008:00 (object)"), "without the EDS: {reason}");
}
