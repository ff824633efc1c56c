//! The physical plant against physics one can check by hand: it stays put, holds, slides at
//! the analytic rate, slips more with tilt and with turning, and rolls like the kinematic
//! model when friction and adhesion are plentiful.

use cmor_drive_emulator::FrictionConfig;
use cmor_drive_emulator::GRAVITY_M_S2;
use cmor_drive_emulator::{KinematicPlant, PlanePose, PlantGeometry, WheelDynamics};
use cmor_drive_emulator::{PhysicalPlant, PhysicalPlantConfig};
use cmor_protocol::robot::{Side, Wheel};

const DT_S: f64 = 0.001;

fn plant(config: PhysicalPlantConfig, heading_rad: f64) -> PhysicalPlant {
    PhysicalPlant::new(config, PlanePose { x_m: 0.0, y_m: 0.0, heading_rad }).unwrap()
}

fn tilted(tilt_deg: f64) -> PhysicalPlantConfig {
    PhysicalPlantConfig { tilt_deg, ..PhysicalPlantConfig::default() }
}

/// Run for `seconds` with the demand held; returns the time the plant reached.
fn run(plant: &mut PhysicalPlant, demand_rad_s: [f64; 4], from_s: f64, seconds: f64) -> f64 {
    let steps = (seconds / DT_S).round() as u64;
    for k in 0..steps {
        plant.step(demand_rad_s, from_s + k as f64 * DT_S, DT_S);
    }
    from_s + seconds
}

fn distance_m(a: PlanePose, b: PlanePose) -> f64 {
    (a.x_m - b.x_m).hypot(a.y_m - b.y_m)
}

#[test]
fn a_stopped_robot_on_a_horizontal_plane_stays_put() {
    let mut plant = plant(tilted(0.0), 0.3);
    let start = plant.pose();
    run(&mut plant, [0.0; 4], 0.0, 10.0);
    assert!(distance_m(plant.pose(), start) < 1e-9, "{:?}", plant.pose());
    assert!((plant.pose().heading_rad - 0.3).abs() < 1e-9);
}

#[test]
fn a_stopped_robot_on_a_vertical_plane_with_ample_adhesion_holds_at_any_heading() {
    for heading_deg in [0.0, 90.0, -90.0, 45.0] {
        let mut plant = plant(tilted(90.0), f64::to_radians(heading_deg));
        assert!(plant.adhesion().holding_margin > 0.5, "{:?}", plant.adhesion());
        // The bristles and the drives' integrators take up the load in the first second.
        let t = run(&mut plant, [0.0; 4], 0.0, 1.0);
        let settled = plant.pose();
        run(&mut plant, [0.0; 4], t, 9.0);
        let creep_m = distance_m(plant.pose(), settled);
        assert!(creep_m < 1e-5, "heading {heading_deg}°: crept {creep_m} m in 9 s");
        assert!(settled.y_m > -0.005, "heading {heading_deg}°: sagged to {:?}", settled);
    }
}

/// Measured downhill acceleration between 0.5 s and 1.5 s of sliding with the wheels held.
fn sliding_acceleration_m_s2(config: PhysicalPlantConfig) -> f64 {
    // Heading along the plane's horizontal: gravity pulls across the wheels, so neither the
    // motors nor rolling can resist it, only friction.
    let mut plant = plant(config, 0.0);
    let t = run(&mut plant, [0.0; 4], 0.0, 0.5);
    let v0 = plant.lateral_speed_m_s();
    run(&mut plant, [0.0; 4], t, 1.0);
    -(plant.lateral_speed_m_s() - v0)
}

#[test]
fn with_too_little_adhesion_it_slides_at_the_analytic_rate() {
    for tilt_deg in [60.0, 90.0] {
        let mut config = tilted(tilt_deg);
        config.adhesion.group_force_n = 50.0;
        let mass_kg = config.body.total_mass_kg();
        let magnets_n = 4.0 * 3.0 * 50.0;
        let mu = config.friction.base_mu();
        let alpha = f64::to_radians(tilt_deg);
        let expected = GRAVITY_M_S2 * (alpha.sin() - mu * alpha.cos()) - mu * magnets_n / mass_kg;
        assert!(expected > 1.0, "the case must slide: {expected}");
        let measured = sliding_acceleration_m_s2(config);
        assert!(
            (measured - expected).abs() < 0.01 * expected,
            "{tilt_deg}°: slides at {measured} m/s², analytic {expected} m/s²"
        );
    }
}

/// Mean slip ratio of both sides while driving at a steady 0.3 m/s.
fn steady_slip(config: PhysicalPlantConfig, heading_rad: f64, right_rad_s: f64, left_rad_s: f64) -> (f64, f64) {
    let mut plant = plant(config, heading_rad);
    let demand = [left_rad_s, right_rad_s, right_rad_s, left_rad_s];
    let mut t = run(&mut plant, demand, 0.0, 2.0);
    let (mut right, mut left, mut n) = (0.0, 0.0, 0.0);
    for _ in 0..1000 {
        t = run(&mut plant, demand, t, DT_S);
        right += plant.slip_ratio(Side::Right);
        left += plant.slip_ratio(Side::Left);
        n += 1.0;
    }
    (right / n, left / n)
}

#[test]
fn climbing_slip_grows_with_tilt() {
    let slips: Vec<f64> = [0.0, 50.0, 60.0, 90.0]
        .into_iter()
        .map(|tilt| {
            let (right, left) = steady_slip(tilted(tilt), std::f64::consts::FRAC_PI_2, 3.0, 3.0);
            0.5 * (right + left)
        })
        .collect();
    println!("climbing slip at 0/50/60/90°: {slips:?}");
    assert!(slips.windows(2).all(|pair| pair[1] > pair[0]), "slip by tilt 0/50/60/90°: {slips:?}");
    assert!(slips[3] > 5.0 * slips[0].abs().max(1e-4), "{slips:?}");
}

#[test]
fn skid_steering_slip_grows_with_turning_rate() {
    let scrub: Vec<f64> = [0.0, 0.5, 1.0, 2.0]
        .into_iter()
        .map(|differential_rad_s| {
            let (right, left) = steady_slip(tilted(0.0), 0.0, 3.0 + differential_rad_s, 3.0 - differential_rad_s);
            right.abs() + left.abs()
        })
        .collect();
    println!("|s_R| + |s_L| at wheel differentials 0/0.5/1/2 rad/s: {scrub:?}");
    assert!(scrub.windows(2).all(|pair| pair[1] > pair[0]), "slip by wheel differential: {scrub:?}");
}

/// Run the physical plant with plentiful friction and adhesion and, beside it, the kinematic
/// plant without slip or ICR offset turned by the physical wheels' actual speeds; returns the
/// largest distance between them and the distance travelled.
fn against_kinematic(tilt_deg: f64, group_force_n: f64, right_rad_s: f64, left_rad_s: f64, seconds: f64) -> (f64, f64) {
    let mut config = tilted(tilt_deg);
    config.friction = FrictionConfig { mu: Some(3.0), ..FrictionConfig::default() };
    config.adhesion.group_force_n = group_force_n;
    let mut physical = plant(config, 0.7);
    let geometry = PlantGeometry { wheel_radius_m: 0.10, half_track_m: 0.22, icr_offset_m: 0.0 };
    let mut kinematic = KinematicPlant::new(geometry, WheelDynamics::Ideal, physical.pose());
    let demand = [left_rad_s, right_rad_s, right_rad_s, left_rad_s];
    let (mut worst, mut travelled) = (0.0_f64, 0.0);
    let mut previous = physical.pose();
    for k in 0..(seconds / DT_S) as u64 {
        physical.step(demand, k as f64 * DT_S, DT_S);
        let actual = Wheel::ALL.map(|w| physical.wheel(w).speed_rad_s);
        kinematic.step(actual, 1.0, 1.0, DT_S);
        worst = worst.max(distance_m(physical.pose(), kinematic.pose()));
        travelled += distance_m(physical.pose(), previous);
        previous = physical.pose();
    }
    (worst, travelled)
}

#[test]
fn with_ever_more_adhesion_a_straight_run_approaches_the_kinematic_plant() {
    // On a 60° wall, 4 s at 0.5 m/s, heading 40° off the horizontal: the tyres' creep under
    // gravity's pull is proportional to force over load, so ten times the magnets' pull brings
    // the run ten times closer to the slip-free kinematic model.
    let (strong, travelled) = against_kinematic(60.0, 3000.0, 5.0, 5.0, 4.0);
    let (stronger, _) = against_kinematic(60.0, 30_000.0, 5.0, 5.0, 4.0);
    assert!(travelled > 1.8, "{travelled}");
    assert!(strong < 0.002 * travelled, "{strong} m apart after {travelled} m");
    assert!(stronger < 0.15 * strong, "{stronger} m apart with 10× the pull, {strong} m with 1×");
}

#[test]
fn with_plentiful_friction_and_adhesion_a_gentle_turn_stays_near_the_kinematic_plant() {
    // A skid-steered robot cannot turn without scrubbing its wheels sideways, so turns slip
    // even on a perfect grip (with saturating friction the scrub does not shrink with μ); on a
    // 3 m radius the two stay within 2 % of the distance run.
    let (right, left) = (5.0 * (1.0 + 0.22 / 3.0), 5.0 * (1.0 - 0.22 / 3.0));
    let (worst, travelled) = against_kinematic(0.0, 3000.0, right, left, 4.0);
    assert!(worst < 0.02 * travelled, "{worst} m apart after {travelled} m");
}

#[test]
fn state_stays_finite_under_violent_and_non_finite_commands() {
    let mut config = tilted(90.0);
    config.friction.bristle_stiffness_per_m = 5000.0;
    config.adhesion.group_force_n = 2000.0;
    let mut plant = plant(config, 0.0);
    let mut t = 0.0;
    for k in 0..4000u32 {
        let sign = if (k / 250) % 2 == 0 { 1.0 } else { -1.0 };
        let demand = [1e6 * sign, -1e6 * sign, f64::NAN, f64::INFINITY];
        t = run(&mut plant, demand, t, DT_S);
    }
    let pose = plant.pose();
    assert!(pose.x_m.is_finite() && pose.y_m.is_finite() && pose.heading_rad.is_finite(), "{pose:?}");
    for wheel in Wheel::ALL {
        let state = plant.wheel(wheel);
        // Faster than the supply lets the motor turn means the integration went unstable.
        assert!(state.speed_rad_s.abs() < 30.0, "{wheel:?}: {state:?}");
    }
}

#[test]
fn a_payload_picked_up_on_the_wall_takes_holding_margin_as_the_weight_grows() {
    use cmor_drive_emulator::PayloadChange;
    let mut config = tilted(90.0);
    config.payload_changes = vec![PayloadChange { at_s: 1.0, payload_kg: 70.0, ramp_s: 0.5 }];
    let mu = config.friction.base_mu();
    let pull_n = 12.0 * config.adhesion.group_force_n;
    let mut plant = plant(config, 0.0);
    let t = run(&mut plant, [0.0; 4], 0.0, 1.0);
    let light = plant.adhesion().holding_margin;
    run(&mut plant, [0.0; 4], t, 1.0);
    let heavy = plant.adhesion().holding_margin;
    assert!((plant.mass_kg() - 140.0).abs() < 1e-9);
    let expected = |mass_kg: f64| 1.0 - mass_kg * GRAVITY_M_S2 / (mu * pull_n);
    assert!((light - expected(70.0)).abs() < 1e-6 && (heavy - expected(140.0)).abs() < 1e-6, "{light} → {heavy}");
}
