//! Lockstep speed: simulated seconds per wall-clock second at a 1 ms control period on the
//! kinematic plant (ideal and lagged), no samples kept. Prints the median of several runs and
//! the ratio to real time. Run with `cargo bench -p cmor-harness --bench lockstep_speed`.

use std::path::Path;
use std::time::Instant;

use cmor_harness::lockstep::{self, LockstepOptions};
use cmor_harness::scenario;

const RUNS: usize = 7;
const SIMULATED_S: f64 = 60.0;

fn scenario_text(plant: &str) -> String {
    format!(
        r#"
name = "bench"
duration_s = {SIMULATED_S}
control_period_s = 0.001
seed = 1
{plant}
[slip]
right_ratio = 0.1
left_ratio = 0.1
[trajectory]
kind = "circle"
radius_m = 1.5
speed_m_s = 1.0
"#
    )
}

fn main() {
    let cases = [
        ("ideal kinematic plant", String::new()),
        (
            "lagged kinematic plant",
            "[plant]\nmodel = \"lagged\"\ntime_constant_s = 0.02\naccel_limit_rad_s2 = 50.0\n".to_string(),
        ),
    ];
    println!("lockstep speed, 1 ms control period, {SIMULATED_S} s simulated per run, median of {RUNS} runs");
    for (label, plant) in cases {
        let variants = scenario::parse(&scenario_text(&plant), Path::new("bench.toml")).expect("bench scenario parses");
        let variant = &variants[0];
        let mut wall_s: Vec<f64> = (0..RUNS)
            .map(|_| {
                let start = Instant::now();
                let outcome = lockstep::run(variant, LockstepOptions::default()).expect("bench run");
                assert!(outcome.passed, "the bench scenario must track");
                start.elapsed().as_secs_f64()
            })
            .collect();
        wall_s.sort_by(f64::total_cmp);
        let median_s = wall_s[RUNS / 2];
        let cycles = SIMULATED_S / 0.001;
        println!(
            "  {label:<24} median {:.3} s wall → {:.0}× real time ({:.2} µs per cycle; min {:.3} s, max {:.3} s)",
            median_s,
            SIMULATED_S / median_s,
            median_s / cycles * 1e6,
            wall_s[0],
            wall_s[RUNS - 1]
        );
    }
}
