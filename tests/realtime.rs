//! The same scenario in real time and in lockstep: the cores do not change, so what they do
//! must agree, to within what real timing (deadline phase, thread wake-ups) moves.

use cmor_closed_loop_tests::{LAGGED, circle, variant};
use cmor_harness::lockstep;
use cmor_harness::realtime_run::run_realtime;
use cmor_harness::run::RunOptions;

#[test]
fn real_time_run_tracks_as_the_lockstep_run_does() {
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
