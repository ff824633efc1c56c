//! The same scenario in real time and in lockstep: the cores do not change, so what they do
//! must agree, to within what real timing (deadline phase, thread wake-ups) moves.

use std::sync::Mutex;

use cmor_closed_loop_tests::{LAGGED, circle, variant};
use cmor_harness::lockstep;
use cmor_harness::realtime_run::run_realtime;
use cmor_harness::run::RunOptions;

/// One real-time run at a time: each measures its own timing, and two of them on a 2-core
/// machine (with python beside one) starve each other's threads (a drive PDO 72 ms late).
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

#[test]
fn real_time_run_tracks_as_the_lockstep_run_does() {
    let _alone = one_at_a_time();
    let scenario = variant(&circle("shifted", LAGGED, 0.01, "").replace("duration_s = 20.0", "duration_s = 3.0"));
    let lockstep = lockstep::run(&scenario, RunOptions::default()).unwrap();
    let real_time = run_realtime(&scenario, RunOptions::default(), None).unwrap();
    assert!(real_time.metrics.stop_reason.is_none(), "{:?}", real_time.metrics.stop_reason);
    assert!(!real_time.metrics.diverged);
    for (name, rt, ls) in [
        ("rmse_x_m", real_time.metrics.rmse_x_m, lockstep.metrics.rmse_x_m),
        ("rmse_y_m", real_time.metrics.rmse_y_m, lockstep.metrics.rmse_y_m),
        ("max_position_error_m", real_time.metrics.max_position_error_m, lockstep.metrics.max_position_error_m),
    ] {
        assert!((rt - ls).abs() <= (0.25 * ls).max(0.002), "{name}: real time {rt}, lockstep {ls}");
    }
    let timing = real_time.timing.expect("a real-time run reports its timing");
    let expected_cycles = 3.0 / 0.01;
    assert!((timing.controller.cycles as f64 - expected_cycles).abs() <= 0.05 * expected_cycles, "{timing:?}");
    assert!(timing.controller.frames_sent_per_s > 0.0 && timing.emulator.frames_sent_per_s > 0.0);
}

/// python-can's socketcand client joins a real-time run's in-process robot bus through the
/// run's socketcand endpoint (no SocketCAN needed): it hears SYNC and the drive commands at the
/// run's rate, and the frame it sends does not disturb the run.
#[test]
fn a_socketcand_client_watches_and_joins_the_in_process_bus_of_a_real_time_run() {
    let _alone = one_at_a_time();
    let has_python_can = std::process::Command::new("python3")
        .args(["-c", "import can.interfaces.socketcand"])
        .status()
        .is_ok_and(|s| s.success());
    if !has_python_can {
        assert!(std::env::var_os("CMOR_REQUIRE_TOOLS").is_none(), "python3 with python-can is required but missing");
        eprintln!("skipped: python3 -m pip install python-can (canopen brings it; .ci/run installs it)");
        return;
    }
    let address = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap();
    let scenario = variant(&circle("shifted", LAGGED, 0.01, "").replace("duration_s = 20.0", "duration_s = 4.0"));
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("python/socketcand_watch.py");
    // python-can retries its connection until the endpoint is up.
    let client = std::process::Command::new("python3")
        .arg(&script)
        .args(["127.0.0.1", &address.port().to_string(), "robot"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let outcome =
        cmor_harness::realtime_run::run_realtime_with(&scenario, RunOptions::default(), None, Some(address)).unwrap();
    let output = client.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    let seen: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    println!("socketcand client on the in-process bus: {seen}");
    // One second at 100 Hz: about 100 SYNCs and 400 drive commands (a loaded machine drops
    // some of the python side's reads; the endpoint tells it if it falls behind).
    assert!(seen["sync"].as_u64().unwrap() >= 50, "{seen}");
    assert!(seen["rpdo"].as_u64().unwrap() >= 200, "{seen}");
    assert!(outcome.metrics.stop_reason.is_none(), "{:?}", outcome.metrics.stop_reason);
}

/// The same over EtherCAT: the segment on a thread of its own answering at wall-clock time,
/// the controller's loop on absolute deadlines at the paper's 1 ms.
#[test]
fn real_time_run_over_ethercat_tracks_as_the_lockstep_run_does() {
    let _alone = one_at_a_time();
    let text = circle("shifted", LAGGED, 0.001, "")
        .replace("duration_s = 20.0", "duration_s = 3.0")
        .replace("[slip]", "[bus]\nkind = \"ethercat\"\n\n[slip]");
    let scenario = variant(&text);
    let lockstep = lockstep::run(&scenario, RunOptions::default()).unwrap();
    let real_time = run_realtime(&scenario, RunOptions::default(), None).unwrap();
    let ethercat = real_time.metrics.ethercat.expect("an EtherCAT run says so");
    let timing = ethercat.real_time.expect("a real-time run reports its loop's timing");
    println!("EtherCAT in real time at 1 kHz: {ethercat:?}");
    assert!(real_time.metrics.stop_reason.is_none(), "{:?}", real_time.metrics.stop_reason);
    for (name, rt, ls) in [
        ("rmse_x_m", real_time.metrics.rmse_x_m, lockstep.metrics.rmse_x_m),
        ("rmse_y_m", real_time.metrics.rmse_y_m, lockstep.metrics.rmse_y_m),
        ("max_position_error_m", real_time.metrics.max_position_error_m, lockstep.metrics.max_position_error_m),
    ] {
        assert!((rt - ls).abs() <= (0.25 * ls).max(0.002), "{name}: real time {rt}, lockstep {ls}");
    }
    assert_eq!(timing.cycles, 3000, "{timing:?}");
    assert!(real_time.metrics.tracking_started_s.is_some());
}
