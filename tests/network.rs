//! The CANopen network in closed loop: start-up, heartbeats, and what a silent node causes.

use std::time::Duration;

use cmor_closed_loop_tests::{INSTANT, LAGGED, circle, run, variant};
use cmor_controller::{Phase, StopReason};
use cmor_harness::lockstep::{Lockstep, Silence};
use cmor_protocol::cia301::nmt::NmtState;
use cmor_protocol::cia402::State;
use cmor_protocol::robot::Wheel;
use cmor_protocol::{CanId, Frame};

const PERIOD: Duration = Duration::from_millis(1);

/// The controller's network logic cycle by cycle at 1 ms, on the instant bus (a CAN bus cannot
/// carry 1 ms: see the bus tests below).
fn lockstep() -> Lockstep {
    Lockstep::new(&variant(&circle("shifted", LAGGED, 0.001, INSTANT))).unwrap()
}

/// Steps until `done` or `limit` cycles; returns the cycle it became true at.
fn step_until(lockstep: &mut Lockstep, from: u32, limit: u32, done: impl Fn(&Lockstep) -> bool) -> Option<u32> {
    for k in from..from + limit {
        lockstep.step(PERIOD * k).unwrap();
        if done(lockstep) {
            return Some(k);
        }
    }
    None
}

#[test]
fn start_up_configures_starts_and_enables_every_drive_then_tracks() {
    let mut lockstep = lockstep();
    let tracking_at = step_until(&mut lockstep, 0, 100, |l| l.controller.phase() == Phase::Tracking).expect("tracking");
    assert!(tracking_at < 10, "start-up took {tracking_at} cycles");
    for wheel in Wheel::ALL {
        let drive = lockstep.emulator.drive(wheel);
        assert_eq!(drive.nmt_state(), NmtState::Operational);
        assert_eq!(drive.state(), State::OperationEnabled);
    }
}

#[test]
fn controller_stops_safely_when_the_drives_fall_silent() {
    let mut lockstep = lockstep();
    let silent_from =
        step_until(&mut lockstep, 0, 2000, |l| l.controller.telemetry().trajectory_time_s >= Some(1.0)).unwrap();
    lockstep.silence(Silence::Emulator);
    let stopped_at =
        step_until(&mut lockstep, silent_from + 1, 1000, |l| matches!(l.controller.phase(), Phase::SafeStop { .. }))
            .expect("safe stop");
    // The drives' TPDO1, due every SYNC, is missed first: 50 ms, well before the heartbeat's
    // consumer time (150 ms after the last heartbeat) runs out.
    let Phase::SafeStop { reason: StopReason::DrivePdoMissing { .. } } = lockstep.controller.phase() else {
        panic!("{:?}", lockstep.controller.phase())
    };
    let reaction_ms = stopped_at - silent_from;
    assert!((50..=52).contains(&reaction_ms), "reaction {reaction_ms} ms");
}

#[test]
fn drives_quick_stop_the_wheels_when_the_controller_falls_silent() {
    let mut lockstep = lockstep();
    let silent_from =
        step_until(&mut lockstep, 0, 2000, |l| l.controller.telemetry().trajectory_time_s >= Some(1.0)).unwrap();
    let peak_wheel_rad_s =
        Wheel::ALL.iter().map(|w| lockstep.emulator.plant().wheel(*w).speed_rad_s.abs()).fold(0.0, f64::max);
    lockstep.silence(Silence::Controller);
    // Configured at start-up: abort connection option 3, quick stop.
    let detected_at = step_until(&mut lockstep, silent_from + 1, 1000, |l| {
        Wheel::ALL.iter().all(|w| l.emulator.drive(*w).state() == State::QuickStopActive)
    })
    .expect("every drive detects the loss");
    // Consumer time 150 ms after the last heartbeat, which was sent at most 50 ms before.
    let detection_ms = detected_at - silent_from;
    assert!((100..=151).contains(&detection_ms), "detection {detection_ms} ms");
    let stopped_at = step_until(&mut lockstep, detected_at + 1, 2000, |l| {
        Wheel::ALL.iter().all(|w| l.emulator.plant().wheel(*w).speed_rad_s.abs() < 0.01)
    })
    .expect("every wheel stops");
    // The wheels follow the 100 rad/s² quick-stop ramp at most at the plant's 50 rad/s², plus
    // the 20 ms lag's tail down to standstill (0.01 rad/s).
    let ramp_ms = (stopped_at - detected_at) as f64;
    let bound_ms = peak_wheel_rad_s / 50.0 * 1000.0 + 20.0 * (peak_wheel_rad_s / 0.01f64).ln() + 5.0;
    assert!(
        ramp_ms >= peak_wheel_rad_s / 100.0 * 1000.0 && ramp_ms <= bound_ms,
        "ramp {ramp_ms} ms, bound {bound_ms:.0} ms"
    );
    for wheel in Wheel::ALL {
        assert!(lockstep.emulator.plant().wheel(wheel).speed_rad_s.abs() < 0.01);
    }
}

#[test]
fn malformed_and_unknown_frames_are_rejected_and_counted_without_harm() {
    let mut lockstep = lockstep();
    let at = step_until(&mut lockstep, 0, 100, |l| l.controller.phase() == Phase::Tracking).unwrap();
    let now = PERIOD * at;
    let bad = [
        Frame::new(CanId::Standard(0x181), &[0x27]).unwrap(), // drive TPDO1, too short
        Frame::new(CanId::Standard(0x1F0), &[0; 8]).unwrap(), // TPDO of node 0x70: no such node
        Frame::new(CanId::Extended(0x1234_5678), &[1, 2, 3]).unwrap(), // not CANopen here
        Frame::new(CanId::Standard(0x701), &[0x05, 0x00]).unwrap(), // heartbeat, too long
    ];
    for frame in bad {
        let (emulator, controller) = lockstep.inject_robot_frame(frame, now);
        assert!(emulator.is_err() && controller.is_err(), "{frame} accepted");
    }
    assert_eq!(lockstep.controller.counters().decode_errors, 4);
    assert_eq!(lockstep.emulator.stats().decode_errors, 4);
    step_until(&mut lockstep, at + 1, 500, |_| false);
    assert_eq!(lockstep.controller.phase(), Phase::Tracking);
}

/// vcan and the instant bus carry any load; the bus-load model says what a real 1 Mbit/s bus
/// would do with this PDO map: at 1 kHz the cycle's frames do not fit, at 200 Hz they do.
#[test]
fn one_khz_on_a_1_mbit_bus_shows_the_overload_and_the_rate_that_fits() {
    let fast = cmor_closed_loop_tests::run(&circle("shifted", LAGGED, 0.001, INSTANT));
    let bus = fast.metrics.bus;
    // The loop tracks on the instant bus, but the run fails: its bus would not have carried it.
    assert!(fast.metrics.stop_reason.is_none(), "{:?}", fast.metrics.stop_reason);
    // It is told it does not fit, but not judged on it: the scenario set the bus aside.
    let fits = fast.verdicts.iter().find(|v| v.name == "bus_fits").expect("a bus_fits verdict");
    assert!(!fits.passed && !fits.judged && fits.value == Some(bus.overrun_cycles as f64), "{fits:?}");
    assert!(fast.passed);
    assert!(bus.load_percent > 100.0, "{bus:?}");
    assert!(bus.overrun_cycles > 19_000, "{bus:?}");
    assert!(bus.max_backlog_ms > 1000.0, "the backlog grows without bound: {bus:?}");
    // SYNC + 4 RPDOs + 8 TPDOs alone are 1435 µs: no rate above ~700 Hz can fit.
    assert!(bus.max_control_rate_hz < 700.0 && bus.max_control_rate_hz > 200.0, "{bus:?}");
    let slow = cmor_closed_loop_tests::run(&circle("shifted", LAGGED, 0.005, INSTANT));
    assert_eq!(slow.metrics.bus.overrun_cycles, 0, "{:?}", slow.metrics.bus);
    assert!(slow.metrics.bus.load_percent < 100.0);
    // Half the bitrate, twice the bus time per cycle.
    let half = cmor_closed_loop_tests::run(&circle("shifted", LAGGED, 0.005, &INSTANT.replace("1000000", "500000")));
    let ratio = half.metrics.bus.cycle_bus_time_p50_us / slow.metrics.bus.cycle_bus_time_p50_us;
    assert!((ratio - 2.0).abs() < 0.02, "{ratio}");
}

#[test]
fn a_bitrate_outside_canopen_range_is_rejected_with_its_key() {
    let text = circle("shifted", LAGGED, 0.001, "[bus]\nbitrate_bps = 2000000");
    let error = cmor_scenario::parse(&text, std::path::Path::new("fast.toml")).unwrap_err().to_string();
    assert!(error.contains("fast.toml:") && error.contains("bus.bitrate_bps"), "{error}");
}

/// The default bus.
const ARBITRATED: &str = "";

#[test]
fn an_arbitrated_bus_that_has_room_tracks_like_the_instant_one_only_later() {
    let instant = run(&circle("shifted", LAGGED, 0.005, INSTANT));
    let arbitrated = run(&circle("shifted", LAGGED, 0.005, ARBITRATED));
    let (a, b) = (&instant.metrics, &arbitrated.metrics);
    assert!(instant.passed && arbitrated.passed, "{a:?}\n{b:?}");
    let bus = b.bus.arbitration.expect("arbitration figures");
    assert_eq!(bus.frames_dropped, 0, "{bus:?}");
    assert_eq!(bus.frames_carried, b.robot_bus_frames);
    // The drives' answers now arrive ~2 ms after the SYNC instead of at once: the tracking
    // differs, by little.
    assert_ne!(a.rmse_y_m, b.rmse_y_m);
    assert!((a.rmse_y_m - b.rmse_y_m).abs() < 0.002, "{} vs {}", a.rmse_y_m, b.rmse_y_m);
    assert!(bus.max_latency_us > 1000.0, "{bus:?}");
}

#[test]
fn this_pdo_map_at_1_khz_starves_an_arbitrated_1_mbit_bus_and_the_controller_stops() {
    let outcome = run(&circle("shifted", LAGGED, 0.001, ARBITRATED));
    let m = &outcome.metrics;
    let bus = m.bus.arbitration.expect("arbitration figures");
    // Over 150 % of the bus asked for: the lowest-priority frames (a drive's TPDOs behind the
    // others', heartbeats) wait until their consumer gives up, and transmit queues overflow.
    assert!(bus.frames_dropped > 1000, "{bus:?}");
    assert!(
        matches!(
            m.stop_reason,
            Some(
                cmor_controller::StopReason::HeartbeatLost { .. } | cmor_controller::StopReason::DrivePdoMissing { .. }
            )
        ),
        "{:?}",
        m.stop_reason
    );
    let fits = outcome.verdicts.iter().find(|v| v.name == "bus_fits").expect("a bus_fits verdict");
    assert!(fits.judged && !fits.passed, "{fits:?}");
    assert!(!outcome.passed);
}

#[test]
fn the_default_bus_is_arbitrated_and_its_run_says_so_and_that_it_fits() {
    let outcome = run(&circle("shifted", LAGGED, 0.005, ""));
    assert_eq!(outcome.metrics.bus.model, cmor_bus::BusModel::Arbitrated);
    assert!(outcome.metrics.bus.arbitration.is_some());
    let fits = outcome.verdicts.iter().find(|v| v.name == "bus_fits").expect("a bus_fits verdict");
    assert!(fits.passed && fits.value == Some(0.0), "{fits:?}");
    let line = cmor_harness::report::bus_line(&outcome.metrics.bus, outcome.control_period_s);
    assert!(line.contains("(arbitrated)") && line.contains("every cycle fits"), "{line}");
}

#[test]
fn an_instant_run_is_flagged_in_its_bus_line() {
    let outcome = run(&circle("shifted", LAGGED, 0.005, INSTANT));
    let line = cmor_harness::report::bus_line(&outcome.metrics.bus, outcome.control_period_s);
    assert!(line.contains("INSTANT model"), "{line}");
}

#[test]
fn a_run_that_floods_its_bus_on_purpose_passes_only_if_the_bus_overflowed() {
    let flooded = run(&circle("shifted", LAGGED, 0.001, "[assert]\nbus_fits = false\nends_in_safe_stop = true\n"));
    let verdict = flooded.verdicts.iter().find(|v| v.name == "bus_overloaded").expect("a bus_overloaded verdict");
    assert!(verdict.passed, "{verdict:?}");
    let quiet = run(&circle("shifted", LAGGED, 0.01, "[assert]\nbus_fits = false\n"));
    let verdict = quiet.verdicts.iter().find(|v| v.name == "bus_overloaded").expect("a bus_overloaded verdict");
    assert!(!verdict.passed && !quiet.passed, "{verdict:?}");
}
