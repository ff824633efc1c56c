//! Fault injection and the supervisor's reactions: every file in `scenarios/faults/` meets
//! its own assertions (reaction, detection time, stop distance, slide), and each fault changes
//! what it should and nothing else.

use cmor_controller::StopReason;
use cmor_controller::SupervisorState;
use std::path::{Path, PathBuf};

use cmor_controller::ForeignFramePolicy;
use cmor_harness::lockstep;
use cmor_harness::run::{RunOptions, RunOutcome};
use cmor_scenario::Fault;
use cmor_scenario::{self as scenario, ScenarioVariant};

fn faults_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/faults")
}

fn load(name: &str) -> ScenarioVariant {
    scenario::load(&faults_dir().join(name)).unwrap().remove(0)
}

fn run(variant: &ScenarioVariant) -> RunOutcome {
    lockstep::run(variant, RunOptions::default()).unwrap()
}

#[test]
fn every_fault_scenario_meets_its_reaction_assertions() {
    let mut files: Vec<_> = std::fs::read_dir(faults_dir()).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    assert!(files.len() >= 18, "{files:?}");
    let mut failures = Vec::new();
    for file in &files {
        for variant in scenario::load(file).unwrap() {
            assert!(!variant.scenario.faults.is_empty(), "{}: no [[faults]]", file.display());
            let a = &variant.scenario.assertions;
            assert!(a.reaction.is_some() || a.max_rest_s.is_some(), "{}: no reaction asserted", file.display());
            let outcome = run(&variant);
            for verdict in outcome.verdicts.iter().filter(|v| !v.passed) {
                failures.push(format!("{}: {}", outcome.scenario, verdict.describe()));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The same scenario without its faults.
fn without_faults(variant: &ScenarioVariant) -> ScenarioVariant {
    let mut clean = variant.clone();
    clean.scenario.faults.clear();
    clean
}

#[test]
fn without_the_fault_the_same_run_neither_degrades_nor_stops() {
    for name in [
        "drive-fault.toml",
        "pose-dropout.toml",
        "force-offset.toml",
        "adhesion-loss.toml",
        "force-stuck-detected.toml",
    ] {
        let outcome = run(&without_faults(&load(name)));
        assert!(
            outcome.metrics.supervisor_events.iter().all(|e| e.state == SupervisorState::Tracking),
            "{name}: {:?}",
            outcome.metrics
        );
        assert_eq!(outcome.metrics.stop_reason, None, "{name}");
    }
}

#[test]
fn every_fault_changes_nothing_before_it_starts_and_something_after() {
    let keep = || RunOptions { keep_samples: true, ..RunOptions::default() };
    let mut files: Vec<_> = std::fs::read_dir(faults_dir()).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    for file in files {
        let variant = scenario::load(&file).unwrap().remove(0);
        let start_s = variant.scenario.faults.iter().map(|f| f.start_s()).fold(f64::INFINITY, f64::min);
        if start_s == 0.0 {
            continue; // a fault from power-on has no "before"
        }
        let faulty = lockstep::run(&variant, keep()).unwrap();
        let clean = lockstep::run(&without_faults(&variant), keep()).unwrap();
        // One sample per cycle from 0 s (a crashed controller's telemetry keeps its last time).
        let cycles_before = (start_s / variant.scenario.control_period_s).round() as usize;
        let before = |o: &RunOutcome| -> Vec<_> {
            o.samples.iter().take(cycles_before).map(|s| (s.truth.pose, s.controller.setpoints)).collect()
        };
        let (a, b) = (before(&faulty), before(&clean));
        let first = a.iter().zip(&b).position(|(x, y)| x != y);
        assert!(
            a == b,
            "{}: differs before its fault at {start_s} s, first at sample {first:?}: {:?} vs {:?}",
            file.display(),
            first.map(|i| a[i]),
            first.map(|i| b[i])
        );
        // Two faults change nothing of the motion, by design of what they hit: the babbler's
        // frames are rejected by both cores and the shuttle has no arbitration for them to delay
        // anything (it shows in the counts and bus load); a force sensor stuck at a plausible
        // reading changes only readings that nothing but the supervisor reads, and without its
        // stuck-reading rule it cannot tell them from steady ones.
        // Foreign SDO requests under the default policy (warn) are logged and counted only.
        let stuck_unseen = variant.scenario.supervisor.max_identical_force_readings.is_none();
        let warned_only = variant.scenario.supervisor.foreign_masters.sdo == ForeignFramePolicy::Warn
            && faulty.metrics.stop_reason.is_none()
            && faulty.metrics.foreign_frames > 0;
        if warned_only
            || variant.scenario.faults.iter().any(|f| {
                matches!(f, Fault::BabblingIdiot { .. }) || (matches!(f, Fault::ForceStuck { .. }) && stuck_unseen)
            })
        {
            continue;
        }
        let after =
            |o: &RunOutcome| -> Vec<_> { o.samples.iter().map(|s| (s.truth.pose, s.controller.setpoints)).collect() };
        assert!(after(&faulty) != after(&clean), "{}: its fault changed nothing", file.display());
    }
}

#[test]
fn the_drive_fault_is_detected_the_cycle_its_emcy_arrives_and_every_drive_stops() {
    let variant = load("drive-fault.toml");
    let period_s = variant.scenario.control_period_s;
    let outcome = run(&variant);
    let m = &outcome.metrics;
    // The EMCY crosses the bus within the cycle of the fault; the next cycle stops.
    assert!(m.detection_s.is_some_and(|d| d <= period_s + 1e-9), "{m:?}");
    assert!(
        matches!(m.stop_reason, Some(StopReason::DriveEmergency { error_code: 0x2310, .. })),
        "{:?}",
        m.stop_reason
    );
    assert_eq!(m.reaction, Some(SupervisorState::SafeStop));
}

#[test]
fn a_lost_pose_degrades_at_half_a_second_and_stops_two_seconds_after_the_last_fix() {
    let outcome = run(&load("pose-lost.toml"));
    let events = &outcome.metrics.supervisor_events;
    let at = |state: SupervisorState| events.iter().find(|e| e.state == state).map(|e| e.at_s).unwrap();
    let start_s = 5.0;
    // The last fix before 5 s is up to one 15 Hz period (67 ms) earlier, delivered 50 ms late.
    assert!((start_s + 0.5 - 0.12..=start_s + 0.5 + 0.01).contains(&at(SupervisorState::Degraded)), "{events:?}");
    assert!((at(SupervisorState::SafeStop) - at(SupervisorState::Degraded) - 1.5).abs() < 0.01, "{events:?}");
}

#[test]
fn bad_fault_definitions_are_rejected_with_file_line_and_reason() {
    let text = std::fs::read_to_string(faults_dir().join("traction-loss.toml")).unwrap();
    let path = Path::new("traction-loss.toml");
    let ends_early = text.replace("end_s = 7.0", "end_s = 4.0");
    let error = scenario::parse(&ends_early, path).unwrap_err().to_string();
    assert!(error.contains("faults[0].end_s") && error.contains("not after its start"), "{error}");
    assert!(error.starts_with("traction-loss.toml:"), "{error}");
    let unknown_target = text.replace("wheels = \"right\"", "wheels = \"middle\"");
    let error = scenario::parse(&unknown_target, path).unwrap_err().to_string();
    assert!(error.contains("unknown variant `middle`") && error.contains("line"), "{error}");
    let doubled = format!(
        "{text}\n[[faults]]\nkind = \"traction_loss\"\nstart_s = 6.0\nwheels = \"front_right\"\nmu_factor = 0.5\n"
    );
    let error = scenario::parse(&doubled, path).unwrap_err().to_string();
    assert!(error.contains("faults[1].start_s") && error.contains("overlaps faults[0]"), "{error}");
    let wrong_plant = text.replace("model = \"physical\"", "model = \"ideal\"").replacen("tilt_deg = 90.0\n", "", 1);
    let error = scenario::parse(&wrong_plant, path).unwrap_err().to_string();
    assert!(error.contains("needs a physical plant"), "{error}");
}

#[test]
fn bus_faults_act_on_the_traffic_as_counted_and_only_while_active() {
    let loss = run(&load("frame-loss.toml"));
    let counts = loss.metrics.bus_faults.expect("bus faults counted");
    // 5 % of the frames of the 3 s the event lasts, at the clean run's frame rate.
    let clean = run(&without_faults(&load("frame-loss.toml")));
    let frames_per_s = clean.metrics.robot_bus_frames as f64 / clean.simulated_s;
    let expected = 0.05 * 3.0 * frames_per_s;
    assert!((counts.lost as f64 - expected).abs() < 0.15 * expected, "{counts:?}, expected about {expected:.0}");
    assert_eq!(counts.corrupted + counts.delayed + counts.duplicated + counts.babbled, 0);
    let corruption = run(&load("frame-corruption.toml")).metrics.bus_faults.unwrap();
    assert!(corruption.corrupted > 0 && corruption.lost == 0, "{corruption:?}");
    let babble = run(&load("babbling-idiot.toml"));
    assert_eq!(babble.metrics.bus_faults.unwrap().babbled, 20 * 2000);
    // Both cores saw the flood as frames they cannot decode.
    assert!(babble.metrics.decode_errors >= 2 * 20 * 2000, "{}", babble.metrics.decode_errors);
    assert_eq!(clean.metrics.bus_faults, None);
}

#[test]
fn a_real_time_run_refuses_bus_faults_it_cannot_apply() {
    let mut variant = load("frame-loss.toml");
    variant.scenario.duration_s = 0.5;
    let error = cmor_harness::realtime_run::run_realtime(&variant, RunOptions::default(), None).unwrap_err();
    assert!(error.to_string().contains("only the lockstep runner applies, or the fault-gateway"), "{error}");
}

/// The pose estimator's gate, for the laws that track on the estimator (`shifted` here). The
/// default law's slip filter has a χ² gate of its own besides, and the estimator's gate adds
/// less there (measured 18 mm with it against 22 mm without).
#[test]
fn the_innovation_gate_is_what_keeps_a_pose_jump_out() {
    let mut gated = load("pose-jump.toml");
    gated.scenario = gated.scenario.with_law(cmor_controller::LawKind::Shifted);
    let with_gate = run(&gated);
    assert!(with_gate.metrics.pose_fixes_rejected >= 3, "{}", with_gate.metrics.pose_fixes_rejected);
    let mut open = gated.clone();
    open.scenario.supervisor.max_pose_innovation_m = None;
    let without = run(&open);
    assert_eq!(without.metrics.pose_fixes_rejected, 0);
    // The jump's 0.3 s of 40 cm fixes pull the robot off; the gate keeps most of that out.
    let (gated_m, open_m) = (with_gate.metrics.max_position_error_m, without.metrics.max_position_error_m);
    assert!(open_m > 1.5 * gated_m, "error {open_m} m without the gate, {gated_m} m with it");
}

#[test]
fn a_stuck_force_sensor_is_caught_by_its_repeated_readings_when_the_rule_is_on() {
    let outcome = run(&load("force-stuck-detected.toml"));
    let m = &outcome.metrics;
    let rear_right =
        cmor_protocol::network::RobotNetwork::default().force_sensor(cmor_protocol::robot::Wheel::RearRight).get();
    assert!(
        matches!(m.stop_reason, Some(StopReason::ForceSensorStuck { node, .. }) if node == rear_right),
        "{:?}",
        m.stop_reason
    );
    // Ten repeats of a 100 Hz reading: 0.09–0.11 s after the fault.
    assert!(m.detection_s.is_some_and(|d| (0.08..=0.12).contains(&d)), "{m:?}");
    let unseen = run(&load("force-stuck.toml"));
    assert_eq!(unseen.metrics.stop_reason, None, "the rule is off by default");
}

#[test]
fn a_frozen_localisation_is_caught_by_its_repeated_fixes() {
    let outcome = run(&load("pose-freeze.toml"));
    assert!(outcome.metrics.pose_fixes_rejected > 10, "{}", outcome.metrics.pose_fixes_rejected);
    assert!(
        matches!(outcome.metrics.stop_reason, Some(StopReason::PoseLost { .. })),
        "{:?}",
        outcome.metrics.stop_reason
    );
}

/// Seconds from the first fault until the robot's true speed stayed below 1 mm/s, and why it
/// stopped.
fn time_to_rest(outcome: &RunOutcome) -> (f64, String) {
    let m = &outcome.metrics;
    let rest = m.at_rest_after_fault_s.unwrap_or_else(|| panic!("{}: never at rest: {m:?}", outcome.scenario));
    (rest, m.stop_reason.map(|reason| reason.to_string()).unwrap_or_default())
}

/// The same attack with every foreign-master rule at `warn`: what else sees it.
fn with_foreign_masters_tolerated(variant: &ScenarioVariant) -> ScenarioVariant {
    let mut tolerant = variant.clone();
    let policy = &mut tolerant.scenario.supervisor.foreign_masters;
    policy.nmt = ForeignFramePolicy::Warn;
    policy.sync = ForeignFramePolicy::Warn;
    policy.rpdo = ForeignFramePolicy::Warn;
    policy.sdo_configured_object = ForeignFramePolicy::Warn;
    tolerant
}

#[test]
fn a_rogue_pre_operational_brings_the_true_speed_to_zero_and_names_the_other_master() {
    let variant = load("rogue-nmt-pre-operational.toml");
    let period_s = variant.scenario.control_period_s;
    let outcome = run(&variant);
    let (rest_s, reason) = time_to_rest(&outcome);
    assert!(rest_s < 0.5, "at rest {rest_s} s after the attack");
    assert!(reason.contains("another master on the bus: NMT command (0x000)"), "{reason}");
    assert!(outcome.metrics.detection_s.is_some_and(|d| d <= period_s + 1e-9), "{:?}", outcome.metrics.detection_s);
}

#[test]
fn pre_operational_drives_are_caught_by_their_heartbeat_even_when_foreign_masters_are_tolerated() {
    let outcome = run(&with_foreign_masters_tolerated(&load("rogue-nmt-pre-operational.toml")));
    let (rest_s, reason) = time_to_rest(&outcome);
    // The next heartbeat (50 ms period) reports pre-operational.
    assert!(reason.contains("pre-operational"), "{reason}");
    assert!(rest_s < 0.5, "at rest {rest_s} s after the attack");
    assert!(outcome.metrics.foreign_frames >= 1);
}

#[test]
fn one_drive_stopped_by_nmt_is_caught_by_its_heartbeat_or_its_missing_pdos() {
    let outcome = run(&with_foreign_masters_tolerated(&load("rogue-nmt-stop-drive.toml")));
    let (rest_s, reason) = time_to_rest(&outcome);
    assert!(reason.contains("node 0x01 stopped") || reason.contains("no TPDO1 from drive 0x01"), "{reason}");
    assert!(rest_s < 0.5, "at rest {rest_s} s after the attack");
    let (default_rest_s, default_reason) = time_to_rest(&run(&load("rogue-nmt-stop-drive.toml")));
    assert!(default_reason.contains("NMT command"), "{default_reason}");
    assert!(default_rest_s < 0.5);
}

#[test]
fn a_foreign_write_to_a_configured_object_stops_the_robot_and_other_sdo_is_only_counted() {
    let (rest_s, reason) = time_to_rest(&run(&load("sdo-heartbeat-consumer-write.toml")));
    assert!(reason.contains("SDO write to a configured object (0x601)"), "{reason}");
    assert!(rest_s < 0.5);
    let garbage = load("sdo-garbage.toml");
    let cycles_in_a_second = (1.0 / garbage.scenario.control_period_s).round() as u64;
    let garbage = run(&garbage);
    assert_eq!(garbage.metrics.stop_reason, None);
    assert_eq!(garbage.metrics.foreign_frames, cycles_in_a_second, "one a cycle for 1 s");
}

#[test]
fn a_drive_that_does_not_follow_its_set_point_is_stopped_before_the_tracking_error_grows() {
    // A stuck encoder: the drive reports standing still while it is told to turn.
    let outcome =
        lockstep::run(&load("encoder-stuck.toml"), RunOptions { keep_samples: true, ..RunOptions::default() }).unwrap();
    let reason = outcome.metrics.stop_reason;
    let front_left =
        cmor_protocol::network::RobotNetwork::default().drive(cmor_protocol::robot::Wheel::FrontLeft).get();
    assert!(matches!(reason, Some(StopReason::DriveNotFollowing { node, .. }) if node == front_left), "{reason:?}");
    let detection_s = outcome.metrics.detection_s.unwrap();
    // The drive reports 0, so the deviation is the left set-point: the rule stops the robot 0.3 s
    // after it first passes the 3 rad/s bound (the wheel may turn slower when the encoder sticks).
    let fault_s = outcome.metrics.fault_start_s.unwrap();
    let beyond_s = outcome
        .samples
        .iter()
        .find(|s| s.controller.at_s >= fault_s && s.controller.setpoints.left_rad_s.abs() > 3.0)
        .expect("the set-point passes the bound")
        .controller
        .at_s;
    let after_bound_s = fault_s + detection_s - beyond_s;
    assert!((0.29..0.32).contains(&after_bound_s), "{after_bound_s} s after the bound (detection {detection_s} s)");
}
