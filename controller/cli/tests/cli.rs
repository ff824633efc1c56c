//! The `controller` program's command line: bad input gets a clear error naming what and where.

use std::process::Command;

const CONTROLLER: &str = env!("CARGO_BIN_EXE_controller");

fn run(args: &[&str]) -> (Option<i32>, String) {
    let output = Command::new(CONTROLLER).args(args).output().unwrap();
    (output.status.code(), String::from_utf8_lossy(&output.stderr).into_owned())
}

fn config(name: &str, text: &str) -> std::path::PathBuf {
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_config_with_an_unknown_key_is_rejected_with_the_file_and_key() {
    let path = config(
        "unknown-key.toml",
        "control_period_s = 0.01\nspeed = 3\n[trajectory]\nkind = \"circle\"\nradius_m = 1.5\nspeed_m_s = 1.0\n",
    );
    let (code, stderr) = run(&["--config", path.to_str().unwrap()]);
    assert_ne!(code, Some(0));
    assert!(stderr.contains("unknown-key.toml") && stderr.contains("speed"), "{stderr}");
}

#[test]
fn an_invalid_period_is_rejected_with_its_key() {
    let path = config(
        "bad-period.toml",
        "control_period_s = 0.5\n[trajectory]\nkind = \"circle\"\nradius_m = 1.5\nspeed_m_s = 1.0\n",
    );
    let (code, stderr) = run(&["--config", path.to_str().unwrap()]);
    assert_ne!(code, Some(0));
    assert!(stderr.contains("control_period_s"), "{stderr}");
}

#[test]
fn nan_infinity_and_out_of_range_numbers_are_rejected_with_file_line_and_key() {
    for (name, line, key, value) in [
        ("nan-limit.toml", 3, "limits.max_wheel_speed_rad_s", "nan"),
        ("inf-timeout.toml", 3, "supervisor.force_timeout_s", "inf"),
        ("huge-decel.toml", 3, "network.quick_stop_decel_rad_s2", "1e300"),
        ("negative-radius.toml", 3, "robot.wheel_radius_m", "-0.1"),
    ] {
        let (table, leaf) = key.split_once('.').unwrap();
        let text = format!(
            "control_period_s = 0.01\n[{table}]\n{leaf} = {value}\n[trajectory]\nkind = \"circle\"\nradius_m = 1.5\nspeed_m_s = 1.0\n"
        );
        let path = config(name, &text);
        let (code, stderr) = run(&["--config", path.to_str().unwrap()]);
        assert_eq!(code, Some(1), "{stderr}");
        assert!(stderr.contains(&format!("{name}:{line}: {key}: ")), "{name}: {stderr}");
    }
}

#[test]
fn a_config_that_is_not_a_regular_file_is_refused_without_reading_it() {
    let (code, stderr) = run(&["--config", "/dev/zero"]);
    assert_eq!(code, Some(1));
    assert!(stderr.contains("/dev/zero: not a regular file (a character device)"), "{stderr}");
}

/// On this project's machines (no CAN in the kernel) the message says so; on a machine with CAN
/// but no such interface it says how to create one. Either way it names the interface.
#[test]
fn a_bus_that_cannot_be_opened_is_named_with_what_to_do() {
    let path = config(
        "good.toml",
        "control_period_s = 0.01\n[trajectory]\nkind = \"circle\"\nradius_m = 1.5\nspeed_m_s = 1.0\n",
    );
    let (code, stderr) = run(&["--bus", "cmor-absent0", "--config", path.to_str().unwrap()]);
    assert_ne!(code, Some(0));
    assert!(stderr.contains("cmor-absent0:"), "{stderr}");
    assert!(stderr.contains("no CAN support") || stderr.contains("create-vcan.sh"), "{stderr}");
}

#[test]
fn an_ethercat_interface_that_does_not_exist_is_refused_naming_it() {
    let path = config(
        "ethercat-no-interface.toml",
        "control_period_s = 0.001\n[trajectory]\nkind = \"circle\"\nradius_m = 1.5\nspeed_m_s = 1.0\n",
    );
    let (code, stderr) = run(&["--ethercat", "nosuch0", "--config", path.to_str().unwrap()]);
    assert_ne!(code, Some(0));
    assert!(stderr.contains("opening a raw socket on nosuch0"), "{stderr}");
}

#[test]
fn ethercat_and_a_can_bus_together_are_refused() {
    let path = config(
        "ethercat-and-bus.toml",
        "control_period_s = 0.001\n[trajectory]\nkind = \"circle\"\nradius_m = 1.5\nspeed_m_s = 1.0\n",
    );
    let (code, stderr) = run(&["--ethercat", "ec0", "--bus", "vcan0", "--config", path.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("--ethercat") && stderr.contains("--bus"), "{stderr}");
}
