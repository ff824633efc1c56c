//! The closed loop on the physical plant: the paper's planes (`scenarios/paper/`), table 6,
//! and what the plant puts on the test bus.

use std::path::{Path, PathBuf};

use cmor_closed_loop_tests::gyro_bias_estimates;
use cmor_controller::LawKind;
use cmor_harness::lockstep;
use cmor_harness::paper_table::{Table6, TableRun};
use cmor_harness::run::RunOptions;
use cmor_scenario::{self as scenario, ScenarioVariant};

fn paper_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper").join(name)
}

fn linear_variants() -> Vec<ScenarioVariant> {
    scenario::load(&paper_file("linear.toml")).unwrap()
}

fn tilt(variant: &ScenarioVariant) -> f64 {
    variant.scenario.plant.tilt_deg().expect("a physical plant")
}

/// The target is stated for table 6's cells (RMS over the four headings of a plane);
/// single runs are reported beside it, since the horizontal traverses of the steep planes,
/// where gravity pulls the tyres sideways, come closest to the limit.
#[test]
fn the_default_law_meets_the_10_mm_linear_target_on_every_plane_of_table_6() {
    let mut runs = Vec::new();
    let mut over_per_run = Vec::new();
    for variant in linear_variants() {
        let outcome = lockstep::run(&variant, RunOptions::default()).unwrap();
        assert!(!outcome.metrics.diverged && outcome.metrics.stop_reason.is_none(), "{}", outcome.scenario);
        for verdict in outcome.verdicts.iter().filter(|v| !v.passed) {
            over_per_run.push(format!("{}: {}", outcome.scenario, verdict.describe()));
        }
        runs.push(TableRun::new(tilt(&variant), &outcome));
    }
    println!("single runs over their 10 mm assertion:\n{}", over_per_run.join("\n"));
    let table = Table6::from_runs(&runs);
    let cells = &table.cells[cmor_controller::LawConfig::default().law.name()];
    assert_eq!(cells.keys().copied().collect::<Vec<_>>(), [0, 500, 600, 900]);
    for (plane, cell) in cells {
        assert_eq!(cell.runs, 4);
        assert!(cell.rmse_x_m <= 0.010 && cell.rmse_y_m <= 0.010, "plane {}°: {cell:?}", *plane as f64 / 10.0);
    }
}

#[test]
fn the_circle_on_every_plane_is_tracked_without_divergence_by_the_default_law() {
    for variant in scenario::load(&paper_file("circle.toml")).unwrap() {
        let outcome = lockstep::run(&variant, RunOptions::default()).unwrap();
        assert!(outcome.passed, "{}: {:?}", outcome.scenario, outcome.verdicts);
    }
}

#[test]
fn slip_estimation_beats_fixed_slip_on_every_plane_in_table_6() {
    let mut runs = Vec::new();
    for variant in linear_variants() {
        for law in [LawKind::PaperFixedSlip, LawKind::Shifted] {
            let with_law = ScenarioVariant { scenario: variant.scenario.with_law(law), ..variant.clone() };
            let outcome = lockstep::run(&with_law, RunOptions::default()).unwrap();
            runs.push(TableRun::new(tilt(&variant), &outcome));
        }
    }
    let table = Table6::from_runs(&runs);
    let without = &table.cells["paper-fixed-slip"];
    let with = &table.cells["shifted"];
    for (plane, cell) in with {
        let baseline = without[plane];
        assert!(
            cell.rmse_x_m < baseline.rmse_x_m && cell.rmse_y_m < baseline.rmse_y_m,
            "plane {}°: shifted {cell:?} against paper-fixed-slip {baseline:?}",
            *plane as f64 / 10.0
        );
    }
    let text = table.markdown();
    assert!(text.contains("| x HP | x 50° IP | x 60° IP | x VP |"), "{text}");
}

#[test]
fn the_physical_plant_reports_its_adhesion_and_emergent_slip_on_the_test_bus() {
    let mut variant =
        linear_variants().into_iter().find(|v| v.name.contains("tilt_deg=90.0,heading_deg=90.0")).unwrap();
    variant.scenario.duration_s = 4.0;
    let outcome = lockstep::run(&variant, RunOptions { keep_samples: true, ..RunOptions::default() }).unwrap();
    let last = outcome.samples.last().expect("samples kept").truth;
    let margin = last.holding_margin.expect("the physical plant sends its holding margin");
    assert!(margin > 0.0 && margin < 1.0, "a vertical wall needs some of the friction: {margin}");
    assert!(last.min_normal_load_n.is_some_and(|n| n > 0.0));
    // Climbing and descending a wall, the wheels slip: the truth is not the schedule's zero.
    let slipped = outcome.samples.iter().any(|s| s.truth.slip_ratio_right.abs() > 1e-3);
    assert!(slipped, "no emergent slip reported");
    assert!(outcome.metrics.min_holding_margin.is_some_and(|m| m <= margin));
}

#[test]
fn a_physical_plant_run_is_identical_for_the_same_seed_and_differs_for_another() {
    let mut variant = scenario::load(&paper_file("circle.toml")).unwrap().pop().unwrap();
    variant.scenario.duration_s = 3.0;
    let first = lockstep::run(&variant, RunOptions::default()).unwrap();
    let again = lockstep::run(&variant, RunOptions::default()).unwrap();
    assert_eq!(first.metrics, again.metrics);
    variant.scenario.seed += 1;
    let other = lockstep::run(&variant, RunOptions::default()).unwrap();
    assert_ne!(first.metrics.rmse_y_m, other.metrics.rmse_y_m, "the pose noise's seed must matter");
}

/// The controller's per-side slip filter (`cmor_controller::SlipFilter`, from the encoders, the
/// drives' torques and the pose fixes) against the physical plant's true slips on the test bus,
/// on the circle (a turn: the outer side slips forward, the inner one skids) on every plane, with
/// the default law driving and the filter observing. Means from 4 s to 12 s: each side's p
/// within 0.03 of the truth, and the lateral slip within 1 cm/s of the truth's beyond the
/// model's ICR offset (`v_lat + b·ω`: the filter models `−b·ω` itself). Measured: p within
/// 0.002 on either side, the lateral slip within 1.4 mm/s.
#[test]
fn the_per_side_slip_filter_follows_the_plants_true_slips_on_the_circle() {
    let icr_offset_m = cmor_controller::RobotModel::default().icr_offset_m;
    for mut variant in scenario::load(&paper_file("circle.toml")).unwrap() {
        variant.scenario.duration_s = variant.scenario.duration_s.min(12.0);
        let outcome = lockstep::run(&variant, RunOptions { keep_samples: true, ..RunOptions::default() }).unwrap();
        let settled: Vec<_> = outcome.samples.iter().filter(|s| s.controller.at_s >= 4.0).collect();
        assert!(settled.len() > 1000, "{}: {} samples", variant.name, settled.len());
        let mean = |values: Vec<f64>| values.iter().sum::<f64>() / values.len() as f64;
        let estimates: Vec<cmor_controller::SlipEstimate> =
            settled.iter().map(|s| s.controller.slip.expect("an estimate after the first fix")).collect();
        let p = |ratio: f64| 1.0 / (1.0 - ratio);
        let (p_right, p_left) =
            (mean(estimates.iter().map(|e| e.p_right).collect()), mean(estimates.iter().map(|e| e.p_left).collect()));
        let true_right = mean(settled.iter().map(|s| p(s.truth.slip_ratio_right)).collect());
        let true_left = mean(settled.iter().map(|s| p(s.truth.slip_ratio_left)).collect());
        let lateral = mean(estimates.iter().map(|e| e.lateral_m_s).collect());
        let true_lateral = mean(
            settled
                .iter()
                .map(|s| s.truth.lateral_speed_m_s.unwrap() + icr_offset_m * s.truth.yaw_rate_rad_s.unwrap())
                .collect(),
        );
        let said = format!(
            "{}: p_R {p_right:.4} (true {true_right:.4}), p_L {p_left:.4} (true {true_left:.4}), \
             lateral {lateral:.4} m/s (true beyond −bω {true_lateral:.4})",
            variant.name
        );
        println!("{said}");
        assert!((p_right - true_right).abs() < 0.03 && (p_left - true_left).abs() < 0.03, "{said}");
        assert!((lateral - true_lateral).abs() < 0.01, "{said}");
        // The two sides are told apart: opposite sides of 1, as the truth has them.
        assert!(p_right > 1.0 && p_left < 1.0, "{said}");
    }
}

fn with_law(variant: &ScenarioVariant, law: LawKind) -> ScenarioVariant {
    ScenarioVariant { scenario: variant.scenario.with_law(law), ..variant.clone() }
}

/// Issue 17's target for the per-side compensated law: table 6's cells at most 5 mm RMSE in x
/// and y on every plane (about half the paper's experiment), and every single traverse within
/// its file's 10 mm. Measured: cells 3.0–3.1 mm in x, 3.2–3.5 mm in y; `shifted` has 9.4 mm
/// in y on the wall and two traverses over 10 mm.
#[test]
fn the_compensated_law_meets_5_mm_on_every_plane_of_table_6_and_10_mm_on_every_traverse() {
    let mut runs = Vec::new();
    for variant in linear_variants() {
        let outcome = lockstep::run(&with_law(&variant, LawKind::Compensated), RunOptions::default()).unwrap();
        assert!(outcome.passed, "{}: {:?}", outcome.scenario, outcome.verdicts);
        runs.push(TableRun::new(tilt(&variant), &outcome));
    }
    let table = Table6::from_runs(&runs);
    for (plane, cell) in &table.cells["compensated"] {
        assert_eq!(cell.runs, 4);
        assert!(cell.rmse_x_m <= 0.005 && cell.rmse_y_m <= 0.005, "plane {}°: {cell:?}", *plane as f64 / 10.0);
    }
}

/// The paper's circle (R = 1.5 m at 1 m/s) on the horizontal plane within issue 17's 15 mm
/// (measured 12.4 mm; `shifted` 95 mm), and on every plane without divergence or a safe stop.
/// The tilted planes miss 15 mm (measured 32–49 mm, 21–49 mm after the first 3 s): there the
/// slips swing with the heading and the drives reach their current limit climbing (README).
#[test]
fn the_compensated_law_holds_the_circle_within_15_mm_on_the_horizontal_plane_and_tracks_it_on_every_plane() {
    for variant in scenario::load(&paper_file("circle.toml")).unwrap() {
        let outcome = lockstep::run(&with_law(&variant, LawKind::Compensated), RunOptions::default()).unwrap();
        let m = &outcome.metrics;
        println!("{}: max {:.1} mm, RMSE y {:.1} mm", outcome.scenario, m.max_position_error_m * 1e3, m.rmse_y_m * 1e3);
        assert!(outcome.passed && !m.diverged && m.stop_reason.is_none(), "{}: {m:?}", outcome.scenario);
        if tilt(&variant) == 0.0 {
            assert!(m.max_position_error_m <= 0.015, "{}: {m:?}", outcome.scenario);
        }
    }
}

/// Issue 17's Monte-Carlo campaign (`scenarios/paper/monte-carlo.toml`: μ 0.3–0.8, payload 0–70
/// kg, magnets 70–100 %, pose noise 2–10 mm on every plane, 100 robots): the compensated law
/// never diverges, never turns round (heading error beyond π/2), never safe-stops, and its 95th
/// percentile of RMSE y is within the 10 mm (measured 8.7 mm, median 5.2 mm; 19.3 mm
/// before the crab's fade was widened to 0.3 m/s).
#[test]
fn the_compensated_law_never_diverges_or_turns_round_and_meets_10_mm_at_p95_in_the_monte_carlo_campaign() {
    let mut rmse_y_m = Vec::new();
    for variant in scenario::load(&paper_file("monte-carlo.toml")).unwrap() {
        let outcome = lockstep::run(&variant, RunOptions::default()).unwrap();
        let m = &outcome.metrics;
        assert_eq!(outcome.law, "compensated");
        assert!(!m.diverged && m.stop_reason.is_none(), "{}: {m:?}", outcome.scenario);
        assert!(m.max_heading_error_rad < std::f64::consts::FRAC_PI_2, "{}: {m:?}", outcome.scenario);
        rmse_y_m.push(m.rmse_y_m);
    }
    assert_eq!(rmse_y_m.len(), 100);
    rmse_y_m.sort_by(f64::total_cmp);
    println!("RMSE y: median {:.1} mm, 95th percentile {:.1} mm", rmse_y_m[49] * 1e3, rmse_y_m[94] * 1e3);
    assert!(rmse_y_m[94] <= 0.010, "95th percentile of RMSE y {:.1} mm", rmse_y_m[94] * 1e3);
}

/// The circle with a yaw-rate gyro on the bus (`scenarios/paper/circle-gyro.toml`: a CANopen node
/// sampling on SYNC, 0.2°/s of bias drifting, 0.01°/s/√Hz of noise): the slip filter finds the
/// gyro's bias (mean from 8 s to 20 s within 0.3 mrad/s of the 3.5 mrad/s it starts at; its walk
/// moves it by about 0.08 mrad/s in 20 s), and the default law tracks no worse in RMSE y than
/// without the gyro, plane by plane. Measured: 2.8 / 6.6 / 8.0 / 11.7 mm against 3.1 / 8.4 /
/// 10.7 / 16.4 mm; max error 17.9 / 30.6 / 33.8 / 39.7 mm against 12.4 / 31.7 / 35.1 / 49.1 mm.
#[test]
fn a_gyro_on_the_bus_is_calibrated_by_the_slip_filter_and_tightens_the_circle_on_every_plane() {
    let without = scenario::load(&paper_file("circle.toml")).unwrap();
    let with = scenario::load(&paper_file("circle-gyro.toml")).unwrap();
    assert_eq!(with.len(), without.len());
    for (plain, gyro) in without.iter().zip(&with) {
        assert_eq!(tilt(plain), tilt(gyro));
        let plain_outcome = lockstep::run(plain, RunOptions::default()).unwrap();
        let outcome = lockstep::run(gyro, RunOptions { keep_samples: true, ..RunOptions::default() }).unwrap();
        assert!(outcome.passed && outcome.metrics.stop_reason.is_none(), "{}: {:?}", outcome.scenario, outcome.metrics);
        let biases = gyro_bias_estimates(&outcome, 8.0);
        let bias = biases.iter().sum::<f64>() / biases.len() as f64;
        let (with_y, without_y) = (outcome.metrics.rmse_y_m, plain_outcome.metrics.rmse_y_m);
        let said = format!(
            "{}: bias {:.2} mrad/s, RMSE y {:.1} mm (without the gyro {:.1}), max {:.1} mm (without {:.1})",
            outcome.scenario,
            bias * 1e3,
            with_y * 1e3,
            without_y * 1e3,
            outcome.metrics.max_position_error_m * 1e3,
            plain_outcome.metrics.max_position_error_m * 1e3
        );
        println!("{said}");
        assert!(biases.len() > 1000 && (bias - 3.5e-3).abs() < 3e-4, "{said}");
        assert!(with_y <= without_y, "{said}");
    }
}

fn faults_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/faults").join(name)
}

/// A gyro whose rate freezes at 6 s on the wall's circle (`scenarios/faults/gyro-stuck.toml`, 5 ms
/// on the arbitrated CAN bus): the controller tells it by the rate that no longer changes,
/// leaves its turn out, and the robot tracks as the same robot without a gyro does (RMSE y
/// within 10 %; measured 20.1 mm against 19.7). Taken, the frozen rate had driven the heading
/// and the slips: at 1 ms a drive stopped at its current limit after 785 mm.
#[test]
fn a_frozen_gyro_is_left_out_and_the_wall_circle_is_tracked_as_without_one() {
    let stuck = scenario::load(&faults_file("gyro-stuck.toml")).unwrap().pop().unwrap();
    let mut without = stuck.clone();
    without.scenario.faults.clear();
    without.scenario.network.nodes.gyro = None;
    let outcome = lockstep::run(&stuck, RunOptions::default()).unwrap();
    let plain = lockstep::run(&without, RunOptions::default()).unwrap();
    let m = &outcome.metrics;
    println!(
        "frozen gyro: {} samples left out, RMSE y {:.1} mm (no gyro {:.1})",
        m.gyro_samples_frozen,
        m.rmse_y_m * 1e3,
        plain.metrics.rmse_y_m * 1e3
    );
    assert!(outcome.passed && m.stop_reason.is_none(), "{m:?}");
    // Frozen from 6 s (20 samples to tell) to the end: about 2 800 samples at 200 Hz.
    assert!((2_750..=2_800).contains(&m.gyro_samples_frozen), "{}", m.gyro_samples_frozen);
    assert!(m.rmse_y_m <= 1.1 * plain.metrics.rmse_y_m, "{} against {}", m.rmse_y_m, plain.metrics.rmse_y_m);
}

/// A gyro whose bias jumps by 0.05 rad/s (2.9°/s) at 6 s on the wall's circle
/// (`scenarios/faults/gyro-bias-step.toml`, 5 ms on CAN): the fixes' heading stops agreeing, the
/// slip filter reopens the bias with the slips, and has the new bias within 5 mrad/s from 10 s
/// on (the truth: 3.4 + 50 mrad/s); the robot keeps tracking (measured: max 107 mm against 56 mm
/// without the jump, RMSE y 20.7 against 14.7 mm).
#[test]
fn a_gyro_bias_jump_is_learnt_from_the_fixes_and_the_robot_keeps_tracking() {
    let variant = scenario::load(&faults_file("gyro-bias-step.toml")).unwrap().pop().unwrap();
    let outcome = lockstep::run(&variant, RunOptions { keep_samples: true, ..RunOptions::default() }).unwrap();
    let m = &outcome.metrics;
    assert!(outcome.passed && m.stop_reason.is_none(), "{m:?}");
    let after = gyro_bias_estimates(&outcome, 10.0);
    let worst = after.iter().map(|b| (b - 0.0534).abs()).fold(0.0, f64::max);
    println!(
        "bias jump: worst bias error from 10 s {:.1} mrad/s, max error {:.1} mm",
        worst * 1e3,
        m.max_position_error_m * 1e3
    );
    // 10 s of 5 ms cycles.
    assert!(after.len() > 1_900 && worst < 5e-3, "{} samples, {worst}", after.len());
}
