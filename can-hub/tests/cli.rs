//! The `can-hub` program's command line: bad input gets a clear error naming what and where.

use std::process::Command;

const CAN_HUB: &str = env!("CARGO_BIN_EXE_can-hub");

fn run(args: &[&str]) -> (Option<i32>, String) {
    let output = Command::new(CAN_HUB).args(args).output().unwrap();
    (output.status.code(), String::from_utf8_lossy(&output.stderr).into_owned())
}

#[test]
fn a_bus_that_cannot_be_opened_is_named_with_what_to_do() {
    let (code, stderr) = run(&["--bus", "cmor-absent0", "--duration-s", "1"]);
    assert_ne!(code, Some(0));
    assert!(stderr.contains("cmor-absent0:"), "{stderr}");
    assert!(stderr.contains("no CAN support") || stderr.contains("create-vcan.sh"), "{stderr}");
}

#[test]
fn a_duration_that_is_not_a_positive_number_is_refused() {
    for bad in ["-1", "0", "NaN", "inf"] {
        let (code, stderr) = run(&[&format!("--duration-s={bad}")]);
        assert_ne!(code, Some(0), "{bad}");
        assert!(stderr.contains("--duration-s"), "{bad}: {stderr}");
    }
}

#[test]
fn an_address_that_is_not_one_is_refused_by_name() {
    let (code, stderr) = run(&["--listen", "localhost"]);
    assert_eq!(code, Some(2));
    assert!(stderr.contains("--listen"), "{stderr}");
}
