//! The physical plant alone: wall time per 1 ms of simulated time, on each of the paper's
//! planes, driving a turn so every contact works. Prints medians of several runs and the
//! plant's own integration step. Run with `cargo bench -p cmor-drive-emulator --bench plant_speed`.

use std::time::Instant;

use cmor_drive_emulator::PlanePose;
use cmor_drive_emulator::{PhysicalPlant, PhysicalPlantConfig};

const RUNS: usize = 7;
const SIMULATED_S: f64 = 60.0;
const DT_S: f64 = 0.001;

fn run_once(tilt_deg: f64) -> f64 {
    let config = PhysicalPlantConfig { tilt_deg, ..PhysicalPlantConfig::default() };
    let mut plant = PhysicalPlant::new(config, PlanePose::default()).expect("default plant");
    let steps = (SIMULATED_S / DT_S) as u64;
    let start = Instant::now();
    for k in 0..steps {
        let t = k as f64 * DT_S;
        // A slow weave: both sides forward, the difference swinging.
        let turn = 1.5 * (0.5 * t).sin();
        plant.step([5.0 - turn, 5.0 + turn, 5.0 + turn, 5.0 - turn], t, DT_S);
    }
    let elapsed = start.elapsed().as_secs_f64();
    assert!(plant.pose().x_m.is_finite());
    elapsed
}

fn main() {
    println!("physical plant alone, 1 ms steps, {SIMULATED_S} s simulated per run, median of {RUNS} runs");
    for tilt_deg in [0.0, 50.0, 60.0, 90.0] {
        let mut runs: Vec<f64> = (0..RUNS).map(|_| run_once(tilt_deg)).collect();
        runs.sort_by(f64::total_cmp);
        let median = runs[RUNS / 2];
        let step_s = PhysicalPlant::new(
            PhysicalPlantConfig { tilt_deg, ..PhysicalPlantConfig::default() },
            PlanePose::default(),
        )
        .expect("default plant")
        .step_s();
        println!(
            "  tilt {tilt_deg:>4}°: {:.0}× real time ({:.2} µs per 1 ms step, integration step {:.0} µs; min {:.3} s, max {:.3} s)",
            SIMULATED_S / median,
            median / (SIMULATED_S / DT_S) * 1e6,
            step_s * 1e6,
            runs[0],
            runs[RUNS - 1]
        );
    }
}
