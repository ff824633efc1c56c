//! Every law in closed loop through the real CANopen traffic of the lockstep runner. The laws
//! are studied at the paper's 1 ms on the instant bus (a CAN bus cannot carry 1 ms: see
//! tests/network.rs), the 10 ms runs on the default, arbitrated one.

use cmor_closed_loop_tests::{IDEAL, INSTANT, LAGGED, circle, run};

#[test]
fn shifted_law_drives_the_slip_estimate_to_the_true_slip_on_the_ideal_plant() {
    let outcome = run(&circle("shifted", IDEAL, 0.001, INSTANT));
    let m = &outcome.metrics;
    assert!((m.final_true_p - 1.25).abs() < 1e-6, "true p {}", m.final_true_p);
    assert!(m.final_slip_error < 1e-3, "p̂ {} vs p {}", m.final_p_hat, m.final_true_p);
    assert!(m.final_position_error_m < 1e-3, "{m:?}");
}

#[test]
fn paper_law_drives_the_slip_estimate_to_the_true_slip_on_the_ideal_plant() {
    let outcome = run(&circle("paper", IDEAL, 0.001, INSTANT));
    let m = &outcome.metrics;
    assert!(!m.diverged, "{m:?}");
    assert!(m.final_slip_error < 0.01, "p̂ {} vs p {}", m.final_p_hat, m.final_true_p);
}

#[test]
fn paper_law_with_a_wide_guard_band_does_not_track_the_circle() {
    let outcome = run(&circle("paper", IDEAL, 0.001, &format!("[controller.paper]\nguard_eps = 0.02\n{INSTANT}"))
        .replace("duration_s = 20.0", "duration_s = 40.0"));
    let m = &outcome.metrics;
    // It ends far off the reference's heading or beyond the divergence bound. Which of the two
    // depends on micro-radians (measured): with guard_eps 0.0199 or 0.0201 it settles driving
    // the circle backwards (heading error ≈ π, close to the circle: position error alone would
    // hide it), with 0.02 and 0.02001 it diverges, with 0.0202 it ends 1.5 rad off; moving each
    // pose fix by under 1 µrad (the heading going on the wire wrapped) moved 0.02 from the first
    // outcome to the second. What holds whatever the µrad is that it does not track.
    assert!(m.diverged || m.final_heading_error_rad.abs() > 1.0, "{m:?}");
    assert!(m.guard_fraction > 0.1, "the wide band keeps the guard on: {m:?}");
}

#[test]
fn paper_law_without_slip_estimate_keeps_p_hat_at_one() {
    let outcome = run(&circle("paper-fixed-slip", IDEAL, 0.001, INSTANT));
    assert_eq!(outcome.metrics.final_p_hat, 1.0);
}

#[test]
fn shifted_law_stays_clear_of_every_limit_on_the_lagged_plant_at_10_ms() {
    let outcome = run(&circle("shifted", LAGGED, 0.01, ""));
    let m = &outcome.metrics;
    assert_eq!(m.guard_cycles, 0);
    assert_eq!(m.saturated_cycles, 0, "the command never needed clipping");
    assert!(m.peak_yaw_rate_command_rad_s < 1.0, "peak |ω| {}", m.peak_yaw_rate_command_rad_s);
    assert!(m.rmse_heading_rad < 0.01 && m.final_position_error_m < 1e-3, "{m:?}");
}

#[test]
fn paper_gains_on_the_paper_law_fail_on_the_lagged_plant_and_the_metrics_show_how() {
    let outcome = run(&circle("paper", LAGGED, 0.001, INSTANT));
    let m = &outcome.metrics;
    // Near the singular set the guard takes over, the command saturates the wheels, and the
    // heading error grows: the run is not a tracking run any more.
    assert!(m.guard_cycles > 100, "{m:?}");
    assert!(m.saturated_cycles > 1000, "{m:?}");
    assert!(m.diverged || m.rmse_heading_rad > 0.5, "{m:?}");
    // It stays within the 2 m divergence bound (its built-in verdicts pass), but it does
    // not track: its position error is an order of magnitude beyond the shifted law's.
    assert!(m.max_position_error_m > 0.1, "{m:?}");
}

const LINE: &str = r#"
name = "line"
duration_s = 24.0
control_period_s = 0.001
seed = 2
[bus]
bitrate_bps = 1000000
model = "instant"
[plant]
model = "lagged"
time_constant_s = 0.02
accel_limit_rad_s2 = 50.0
[trajectory]
kind = "line"
heading_deg = 30.0
speed_m_s = 0.5
length_m = 2.0
[start_offset]
y_m = 0.03
[controller]
law = "pid"
"#;

#[test]
fn pid_stays_stable_driving_in_reverse() {
    let outcome = run(LINE);
    let m = &outcome.metrics;
    assert!(!m.diverged, "{m:?}");
    assert!(m.final_position_error_m < 0.005 && m.rmse_heading_rad < 0.02, "{m:?}");
}

/// The line starting with its reverse leg, 3 cm off to the side.
fn reverse_first_line(extra: &str) -> String {
    format!("{}\n{extra}", LINE.replace("speed_m_s = 0.5", "speed_m_s = -0.5"))
}

#[test]
fn pid_removes_a_lateral_offset_while_reversing() {
    let m = run(&reverse_first_line("")).metrics;
    assert!(m.max_position_error_m <= 0.0301, "{m:?}");
    assert!(m.final_position_error_m < 0.005, "{m:?}");
}

#[test]
fn pid_with_a_fixed_lateral_sign_grows_a_lateral_offset_while_reversing() {
    let m = run(&reverse_first_line("[controller.pid]\nlateral_sign_follows_direction = false\n")).metrics;
    assert!(m.max_position_error_m > 0.1, "{m:?}");
}

#[test]
fn shifted_law_removes_a_lateral_offset_on_a_straight_line() {
    // With ω_d = 0 every lateral offset is an equilibrium of eq. 18; the shifted law removes it.
    let outcome = run(&LINE.replace("law = \"pid\"", "law = \"shifted\""));
    assert!(outcome.metrics.final_position_error_m < 0.002, "{:?}", outcome.metrics);
}

#[test]
fn same_scenario_and_seed_give_identical_result_bytes() {
    let scenario = circle(
        "shifted",
        LAGGED,
        0.001,
        &format!(
            "[pose_sensor]\nrate_hz = 15.0\nlatency_s = 0.05\nposition_noise_m = 0.005\nheading_noise_rad = 0.005\n{INSTANT}"
        ),
    );
    let first = serde_json::to_vec_pretty(&run(&scenario)).unwrap();
    let second = serde_json::to_vec_pretty(&run(&scenario)).unwrap();
    assert_eq!(first, second);
    let other_seed = serde_json::to_vec_pretty(&run(&scenario.replace("seed = 11", "seed = 12"))).unwrap();
    assert_ne!(first, other_seed, "the seed must reach the noise");
}

#[test]
fn the_arbitrated_bus_gives_identical_result_bytes_for_the_same_scenario_and_seed() {
    let scenario = circle("shifted", LAGGED, 0.005, "");
    let first = serde_json::to_vec_pretty(&run(&scenario)).unwrap();
    let second = serde_json::to_vec_pretty(&run(&scenario)).unwrap();
    assert_eq!(first, second);
}

#[test]
fn tracking_survives_a_slow_noisy_late_pose_source() {
    let scenario = circle(
        "shifted",
        LAGGED,
        0.001,
        &format!(
            "[pose_sensor]\nrate_hz = 15.0\nlatency_s = 0.05\nposition_noise_m = 0.005\nheading_noise_rad = 0.005\n{INSTANT}"
        ),
    );
    let m = run(&scenario).metrics;
    assert!(!m.diverged && m.rmse_heading_rad < 0.05, "{m:?}");
    assert!(m.rmse_x_m < 0.03 && m.rmse_y_m < 0.03, "{m:?}");
}
