//! Helpers shared by the closed-loop tests: scenarios written inline, run in lockstep.

use std::path::{Path, PathBuf};

use cmor_harness::lockstep;
use cmor_harness::run::{RunOptions, RunOutcome};
use cmor_scenario::{self as scenario, ScenarioVariant};

/// The one variant of an inline scenario (no sweep).
pub fn variant(toml: &str) -> ScenarioVariant {
    let mut variants = scenario::parse(toml, Path::new("inline.toml")).expect("inline scenario parses");
    assert_eq!(variants.len(), 1, "inline scenarios have no sweep");
    variants.remove(0)
}

pub fn run(toml: &str) -> RunOutcome {
    lockstep::run(&variant(toml), RunOptions::default()).expect("lockstep run")
}

/// A circle scenario on the given plant and law, with extra TOML appended.
pub fn circle(law: &str, plant: &str, period_s: f64, extra: &str) -> String {
    format!(
        r#"
name = "circle-{law}"
duration_s = 20.0
control_period_s = {period_s}
seed = 11
{plant}
[slip]
right_ratio = 0.2
left_ratio = 0.2
[trajectory]
kind = "circle"
radius_m = 1.5
speed_m_s = 1.0
[controller]
law = "{law}"
{extra}
"#
    )
}

pub const IDEAL: &str = "";
/// The robot bus set aside: every frame within its cycle, as vcan carries it. For studies of
/// the laws and of the controller's logic at periods a CAN bus cannot carry (1 ms), which belong
/// on EtherCAT; the runs are flagged and fail their `bus_fits` verdict where the bus overruns.
pub const INSTANT: &str = "[bus]\nbitrate_bps = 1000000\nmodel = \"instant\"\n";
pub const LAGGED: &str = "[plant]\nmodel = \"lagged\"\ntime_constant_s = 0.02\naccel_limit_rad_s2 = 50.0\n";

/// A workspace binary next to this test binary's folder (`target/<profile>/`).
pub fn workspace_binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let profile_dir = exe.parent().and_then(Path::parent).unwrap();
    let binary = profile_dir.join(name);
    assert!(binary.is_file(), "{} is not built", binary.display());
    binary
}

/// The slip filter's estimates of the gyro's bias (rad/s) in a run kept with its samples, from
/// `from_s` of the controller's time on.
pub fn gyro_bias_estimates(outcome: &RunOutcome, from_s: f64) -> Vec<f64> {
    outcome
        .samples
        .iter()
        .filter(|s| s.controller.at_s >= from_s)
        .filter_map(|s| s.controller.slip.and_then(|slip| slip.gyro_bias_rad_s))
        .collect()
}
