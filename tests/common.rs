//! Helpers shared by the closed-loop tests: scenarios written inline, run in lockstep.

use std::path::Path;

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
pub const LAGGED: &str = "[plant]\nmodel = \"lagged\"\ntime_constant_s = 0.02\naccel_limit_rad_s2 = 50.0\n";
