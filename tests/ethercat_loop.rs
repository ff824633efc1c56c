//! The loop closed over EtherCAT, in lockstep: the controller as ethercrab's MainDevice
//! (bring-up, CoE configuration of the drives, the CiA 402 enable sequence through the process
//! image) on the robot's emulated segment, against the plant's ground truth; the same
//! scenarios on CAN for comparison; the segment's faults and the safe stop they cause.

use cmor_closed_loop_tests::{IDEAL, circle, gyro_bias_estimates, run, variant};
use cmor_controller::{Phase, StopReason};
use cmor_drive_emulator::EmulatorConfig;
use cmor_ethercat::al::AlStatusCode;
use cmor_ethercat::segment_fault::{SegmentFault, SegmentFaultKind};
use cmor_harness::ethercat_run::{self, EthercatRun};
use cmor_harness::run::RunOptions;

fn over_ethercat(toml: &str, faults: Vec<SegmentFault>) -> EthercatRun {
    let variant = variant(toml);
    let mut emulator: EmulatorConfig = variant.scenario.emulator_config().unwrap();
    emulator.segment_faults = faults;
    ethercat_run::run_on(&variant, emulator, RunOptions { keep_samples: true, ..RunOptions::default() })
        .expect("an EtherCAT run")
}

#[test]
fn the_paper_circle_at_1_ms_is_tracked_over_ethercat_with_every_working_counter_complete() {
    let run = over_ethercat(&circle("paper", IDEAL, 0.001, ""), Vec::new());
    let metrics = &run.outcome.metrics;
    eprintln!(
        "EtherCAT 1 ms: tracking from {:?} s, RMS x/y {:.4}/{:.4} m, max {:.4} m, {:?}, {} frames",
        metrics.tracking_started_s,
        metrics.rmse_x_m,
        metrics.rmse_y_m,
        metrics.max_position_error_m,
        run.link,
        run.frames
    );
    assert_eq!(metrics.stop_reason, None);
    assert!(metrics.tracking_started_s.is_some_and(|t| t < 0.5), "{:?}", metrics.tracking_started_s);
    assert_eq!(run.link.short_wkc_cycles + run.link.lost_cycles, 0, "{:?}", run.link);
    assert_eq!(run.link.good_cycles, 20_000, "one LRW a cycle for 20 s at 1 ms");
    assert!(metrics.max_position_error_m < 0.05, "max error {} m", metrics.max_position_error_m);
    assert!(run.outcome.passed, "{:?}", run.outcome.verdicts);
}

#[test]
fn the_same_circle_on_can_and_on_ethercat_at_5_ms_tracks_within_one_percent() {
    // The same timing on both buses: set-points computed on the feedback of the last SYNC /
    // LRW take effect at this SYNC / as this LRW passes (drives in free run, no SYNC0).
    let free_run = "[network.ethercat]\ndc_sync0 = false\n";
    let scenario = circle("paper", IDEAL, 0.005, "");
    let can = run(&scenario).metrics;
    let ethercat = over_ethercat(&circle("paper", IDEAL, 0.005, free_run), Vec::new()).outcome.metrics;
    let ratio = |e: f64, c: f64| e / c;
    eprintln!(
        "5 ms, CAN (arbitrated) vs EtherCAT: RMS x {:.5} / {:.5} m ({:.3}), RMS y {:.5} / {:.5} m ({:.3}), max {:.5} / {:.5} m, tracking from {:?} / {:?} s",
        can.rmse_x_m,
        ethercat.rmse_x_m,
        ratio(ethercat.rmse_x_m, can.rmse_x_m),
        can.rmse_y_m,
        ethercat.rmse_y_m,
        ratio(ethercat.rmse_y_m, can.rmse_y_m),
        can.max_position_error_m,
        ethercat.max_position_error_m,
        can.tracking_started_s,
        ethercat.tracking_started_s,
    );
    assert_eq!((can.stop_reason, ethercat.stop_reason), (None, None));
    let can_rms = can.rmse_x_m.hypot(can.rmse_y_m);
    let ethercat_rms = ethercat.rmse_x_m.hypot(ethercat.rmse_y_m);
    // Shared laws, estimator and supervisor, and the same timing; the buses differ in when
    // the feedback arrives within the cycle, in the start-up, and in the sensors' noise draws
    // (the EtherCAT sensors measure at every frame).
    assert!((ethercat_rms / can_rms - 1.0).abs() < 0.01, "RMS {ethercat_rms} m on EtherCAT, {can_rms} m on CAN");
}

/// With the drives DC-synchronous (the default: SYNC0 250 µs after the LRW) a set-point takes
/// effect one period and 250 µs after its feedback, against one period on CAN: the default law
/// does not feel it (within 1 %); the paper's law on the ideal plant does, and its figure is
/// printed, not hidden (+10 % RMS at 5 ms in one run).
#[test]
fn with_sync0_the_default_law_tracks_the_circle_as_on_can_within_one_percent() {
    let scenario = circle("shifted", IDEAL, 0.005, "");
    let can = run(&scenario).metrics;
    let ethercat = over_ethercat(&scenario, Vec::new()).outcome;
    let sync0 = ethercat.metrics.ethercat.as_ref().and_then(|e| e.sync0).expect("the drives ran SYNC0");
    let ethercat = ethercat.metrics;
    let paper = circle("paper", IDEAL, 0.005, "");
    let (paper_can, paper_ethercat) = (run(&paper).metrics, over_ethercat(&paper, Vec::new()).outcome.metrics);
    let rms = |m: &cmor_harness::metrics::Metrics| m.rmse_x_m.hypot(m.rmse_y_m);
    eprintln!(
        "5 ms with SYNC0: shifted RMS {:.5} m EtherCAT / {:.5} m CAN ({:.3}); paper RMS {:.5} / {:.5} m ({:.3}); outputs applied {:.0} µs after their LRW (p50), {} SYNC0s without new outputs",
        rms(&ethercat),
        rms(&can),
        rms(&ethercat) / rms(&can),
        rms(&paper_ethercat),
        rms(&paper_can),
        rms(&paper_ethercat) / rms(&paper_can),
        sync0.margin_p50_us,
        sync0.without_new_outputs,
    );
    assert_eq!((can.stop_reason, ethercat.stop_reason), (None, None));
    assert!(
        (rms(&ethercat) / rms(&can) - 1.0).abs() < 0.01,
        "{} m on EtherCAT, {} m on CAN",
        rms(&ethercat),
        rms(&can)
    );
    assert!((sync0.margin_p50_us - 250.0).abs() < 1.0, "SYNC0 {} µs after the LRW", sync0.margin_p50_us);
    assert_eq!(sync0.without_new_outputs, 0, "every SYNC0 found the cycle's outputs");
}

#[test]
fn a_cable_break_behind_the_second_drive_stops_the_robot_by_the_working_counter_and_the_watchdogs() {
    let break_at_s = 5.0;
    let fault = SegmentFault { start_s: break_at_s, end_s: None, kind: SegmentFaultKind::CableBreak { after: 1 } };
    let run = over_ethercat(&circle("paper", IDEAL, 0.001, ""), vec![fault]);
    let metrics = &run.outcome.metrics;
    let Some(StopReason::WorkingCounterShort { expected: 17, received, cycles: 3 }) = metrics.stop_reason else {
        panic!("{:?}", metrics.stop_reason)
    };
    // Before the break: drives 0 and 1 read and written (3 each), nothing behind.
    assert_eq!(received, 6);
    // The robot's true speed: drives 0 and 1 quick-stopped by the controller, 2 and 3 by their
    // watchdogs (100 ms) and abort connection option.
    let samples = &run.outcome.samples;
    let stopped_at = samples.iter().find(|s| matches!(s.controller.phase, Phase::SafeStop { .. })).unwrap();
    let at_rest = samples
        .iter()
        .filter(|s| s.controller.at_s >= break_at_s)
        .find(|s| s.truth.speed_m_s.abs() < 0.001)
        .expect("the robot comes to rest");
    let detect_ms = (stopped_at.controller.at_s - break_at_s) * 1e3;
    let rest_ms = (at_rest.controller.at_s - break_at_s) * 1e3;
    eprintln!(
        "cable break behind drive 1: safe stop after {detect_ms:.0} ms, true speed < 1 mm/s after {rest_ms:.0} ms"
    );
    assert!(detect_ms <= 4.0, "detected after {detect_ms} ms");
    assert!(rest_ms <= 500.0, "at rest after {rest_ms} ms");
    let last = samples.last().unwrap();
    assert!(last.truth.speed_m_s.abs() < 0.001, "and stays there: {} m/s", last.truth.speed_m_s);
}

#[test]
fn a_sub_device_refusing_op_stops_start_up_naming_it_and_its_al_status_code() {
    let refuse = SegmentFaultKind::RefuseOp { position: 5, code: AlStatusCode::InvalidOutputConfiguration };
    let run = over_ethercat(
        &circle("paper", IDEAL, 0.001, ""),
        vec![SegmentFault { start_s: 0.0, end_s: None, kind: refuse }],
    );
    let reason = run.outcome.metrics.stop_reason.expect("a stop");
    assert_eq!(reason, StopReason::SubDeviceRefusedOp { node: 6, state: 0x04, al_status_code: 0x001D });
    assert_eq!(reason.to_string(), "EtherCAT SubDevice 5 did not reach OP (AL state 0x04, AL status code 0x001D)");
    assert!(run.outcome.metrics.tracking_started_s.is_none());
}

#[test]
fn a_run_over_ethercat_is_the_same_to_the_byte_for_the_same_scenario_and_seed() {
    let loss = SegmentFault { start_s: 1.0, end_s: None, kind: SegmentFaultKind::FrameLoss { probability: 0.02 } };
    let scenario = circle("paper", IDEAL, 0.001, "").replace("duration_s = 20.0", "duration_s = 4.0");
    let run = || over_ethercat(&scenario, vec![loss]);
    let (first, second) = (run(), run());
    assert!(first.link.lost_cycles > 0, "frames were lost: {:?}", first.link);
    let bytes = |run: &EthercatRun| serde_json::to_string(&run.outcome).unwrap();
    assert_eq!(bytes(&first), bytes(&second));
}

#[test]
fn every_shipped_ethercat_scenario_passes_its_assertions() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/ethercat");
    let mut files = Vec::new();
    for dir in [dir.clone(), dir.join("faults")] {
        files.extend(
            std::fs::read_dir(&dir)
                .unwrap()
                .map(|e| e.unwrap().path())
                .filter(|p| p.extension().is_some_and(|e| e == "toml")),
        );
    }
    files.sort();
    let mut failures = Vec::new();
    let mut runs = 0;
    for file in &files {
        for variant in cmor_scenario::load(file).unwrap() {
            assert_eq!(variant.scenario.bus.kind, cmor_bus::Fieldbus::Ethercat, "{}", file.display());
            // The lockstep runner takes the scenario's fieldbus.
            let outcome = cmor_harness::lockstep::run(&variant, RunOptions::default()).unwrap();
            let ethercat = outcome.metrics.ethercat.expect("an EtherCAT run says so");
            eprintln!(
                "{}: {} complete, {} short, {} lost; reaction {:?} after {:?} s; stop {:?}",
                outcome.scenario,
                ethercat.cycles_complete,
                ethercat.cycles_short_wkc,
                ethercat.cycles_lost,
                outcome.metrics.reaction,
                outcome.metrics.detection_s,
                outcome.metrics.stop_reason.map(|r| r.to_string())
            );
            runs += 1;
            for verdict in outcome.verdicts.iter().filter(|v| !v.passed) {
                failures.push(format!(
                    "{}: {} = {:?} (limit {:?})",
                    outcome.scenario, verdict.name, verdict.value, verdict.limit
                ));
            }
        }
    }
    assert!(runs >= 24, "{runs} runs");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn a_can_fault_in_a_run_over_ethercat_is_refused_naming_it() {
    let scenario = circle(
        "paper",
        IDEAL,
        0.001,
        "[[faults]]\nkind = \"drive_heartbeat_stop\"\nstart_s = 5.0\nwheels = \"rear_right\"\n",
    )
    .replace("[slip]", "[bus]\nkind = \"ethercat\"\n\n[slip]");
    let error = cmor_harness::lockstep::run(&variant(&scenario), RunOptions::default()).unwrap_err();
    assert!(error.to_string().contains("faults[0] (drive_heartbeat_stop) is a CAN fault"), "{error}");
}

#[test]
fn a_segment_fault_in_a_scenario_on_can_is_refused_naming_its_key() {
    let scenario = circle("paper", IDEAL, 0.005, "")
        + "[[segment_faults]]\nstart_s = 1.0\nwhat = { kind = \"cable_break\", after = 1 }\n";
    let error = cmor_scenario::parse(&scenario, std::path::Path::new("inline.toml")).unwrap_err();
    assert!(error.to_string().contains("segment_faults"), "{error}");
}

/// The robot with its gyro over EtherCAT (`scenarios/paper/circle-gyro.toml`'s wall, its bus
/// EtherCAT): a tenth SubDevice whose integrated angle the controller reads from the process
/// image each cycle; every working counter complete (18), the slip filter finds the gyro's
/// bias, and the wall's circle is tracked tighter in RMSE y than without the gyro.
#[test]
fn the_gyro_over_ethercat_reaches_the_slip_filter_and_tightens_the_walls_circle() {
    let file = |name: &str| std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper").join(name);
    let on_the_wall = |name: &str| {
        let mut variant = cmor_scenario::load(&file(name)).unwrap().pop().unwrap();
        assert_eq!(variant.scenario.plant.tilt_deg(), Some(90.0));
        variant.scenario.bus.kind = cmor_bus::Fieldbus::Ethercat;
        variant.scenario.duration_s = 12.0;
        variant
    };
    let ethercat = |variant: cmor_scenario::ScenarioVariant| {
        let emulator = variant.scenario.emulator_config().unwrap();
        ethercat_run::run_on(&variant, emulator, RunOptions { keep_samples: true, ..RunOptions::default() }).unwrap()
    };
    let (without, with) = (ethercat(on_the_wall("circle.toml")), ethercat(on_the_wall("circle-gyro.toml")));
    let biases = gyro_bias_estimates(&with.outcome, 6.0);
    let bias = biases.iter().sum::<f64>() / biases.len() as f64;
    let (with_y, without_y) = (with.outcome.metrics.rmse_y_m, without.outcome.metrics.rmse_y_m);
    eprintln!(
        "EtherCAT with the gyro: bias {:.2} mrad/s, RMSE y {:.1} mm (without {:.1}), {:?}",
        bias * 1e3,
        with_y * 1e3,
        without_y * 1e3,
        with.link
    );
    assert_eq!(with.outcome.metrics.stop_reason, None);
    assert_eq!(with.link.short_wkc_cycles + with.link.lost_cycles, 0, "{:?}", with.link);
    assert!(biases.len() > 1000 && (bias - 3.5e-3).abs() < 3e-4, "{bias}");
    assert!(with_y < without_y, "{with_y} against {without_y}");
}
