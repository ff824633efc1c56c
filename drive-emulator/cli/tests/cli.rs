//! The `drive-emulator` program's command line: bad input gets a clear error naming what and
//! where, before any bus is opened.

use std::process::Command;

const DRIVE_EMULATOR: &str = env!("CARGO_BIN_EXE_drive-emulator");

fn run(args: &[&str]) -> (Option<i32>, String) {
    let output = Command::new(DRIVE_EMULATOR).args(args).output().unwrap();
    (output.status.code(), String::from_utf8_lossy(&output.stderr).into_owned())
}

fn config(name: &str, text: &str) -> std::path::PathBuf {
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_config_with_an_unknown_key_is_rejected_with_the_file_and_key() {
    let path = config("unknown-key.toml", "sync_period_s = 0.01\nspeed = 3\n");
    let (code, stderr) = run(&["--bus", "nonexistent0", "--config", path.to_str().unwrap()]);
    assert_ne!(code, Some(0));
    assert!(stderr.contains("unknown-key.toml") && stderr.contains("speed"), "{stderr}");
}

#[test]
fn a_number_out_of_its_range_is_rejected_with_its_line_and_key() {
    let path = config("nan-rate.toml", "sync_period_s = 0.01\n[pose_sensor]\nrate_hz = nan\n");
    let (code, stderr) = run(&["--bus", "nonexistent0", "--config", path.to_str().unwrap()]);
    assert_ne!(code, Some(0));
    assert!(stderr.contains("nan-rate.toml:3") && stderr.contains("pose_sensor.rate_hz"), "{stderr}");
}

#[test]
fn a_missing_config_file_is_named() {
    let (code, stderr) = run(&["--config", "/nonexistent/emulator.toml"]);
    assert_ne!(code, Some(0));
    assert!(stderr.contains("/nonexistent/emulator.toml"), "{stderr}");
}

#[test]
fn the_scenario_option_is_gone_the_program_reads_only_its_own_file() {
    let (code, stderr) = run(&["--scenario", "scenarios/paper-circle.toml"]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("--config"), "{stderr}");
}
