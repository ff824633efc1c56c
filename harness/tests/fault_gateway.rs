//! The `fault-gateway` program's arguments, on a machine without CAN: what it refuses before it
//! opens a bus.

use std::path::Path;
use std::process::Command;

const GATEWAY: &str = env!("CARGO_BIN_EXE_fault-gateway");

/// A run's start that is not in the last minute of CLOCK_MONOTONIC (stale, or in the future)
/// would fire the whole fault timeline at once, or never: refused by name, before the buses.
#[test]
fn a_run_start_outside_the_last_minute_is_refused_before_any_bus_is_opened() {
    let scenario = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/faults/frame-loss.toml");
    for started_at_ns in ["1", &u64::MAX.to_string()] {
        let output = Command::new(GATEWAY)
            .args(["--controller-bus", "no-such-bus", "--emulator-bus", "no-such-bus"])
            .args(["--started-at-monotonic-ns", started_at_ns, "--scenario", scenario.to_str().unwrap()])
            .env_remove("RUST_BACKTRACE")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains(&format!("--started-at-monotonic-ns {started_at_ns}: not within the last 60s")),
            "{stderr}"
        );
        assert!(!stderr.contains("no-such-bus"), "{stderr}");
    }
}
