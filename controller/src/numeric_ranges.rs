//! The range every number of a configuration file must lie in, read off its key: this
//! project's keys carry their unit (`_s`, `_m`, `_rad_s`, `_hz`, `_kg` …), so one table by unit
//! bounds every key, present and future, and a few keys without a unit are named. NaN and ±∞
//! are never accepted (TOML writes them `nan` and `inf`), and no duration, rate or count is
//! unbounded: a value that passes here converts to a `Duration` or an integer without panicking
//! or saturating, and a run it configures ends.
//!
//! | key | range |
//! |---|---|
//! | `*_s` (durations, times), `*_s_per_m` | 0 … 10⁶ |
//! | `*_hz` | > 0 … 10⁴ |
//! | `*_m` (lengths, positions) | −10⁴ … 10⁴ |
//! | `*_m_s`, `*_rad_s` (speeds) | −10⁴ … 10⁴ |
//! | `*_m_s2`, `*_rad_s2` (accelerations) | −10⁶ … 10⁶ |
//! | `*_deg` | −3600 … 3600; `tilt_deg`, `plane_tilt_deg` 0 … 180 |
//! | `*_rad` | −10³ … 10³ |
//! | `*_kg`, `*_kg_m2` | 0 … 10⁴ |
//! | `*_n` (forces) | −10⁶ … 10⁶ |
//! | `*_a`, `*_v`, `*_ohm`, `*_nm_a`, `*_nm_s_rad`, `*_nm_rad`, `*_per_m` | 0 … 10⁷ |
//! | `*_us`, `*_percent` | 0 … 10⁹ |
//! | `max_*`, `min_*` limits, `*noise*`, `*sigma*` | ≥ 0 as well (`min_holding_margin`: −10 … 1) |
//! | `mu`, `assumed_mu`, `mu_factor`, `rolling_resistance` | 0 … 100 |
//! | `strength`, `rate` (per frame), `guard_eps`, `jump_probability` | 0 … 1 |
//! | `ratio`, `right_ratio`, `left_ratio` (slip ratios) | 0 … 0.95 |
//! | `p_max`, `p_initial` | 1 … 100 |
//! | `runs` | 1 … 100 000 |
//! | `frames_per_cycle` | 1 … 1000 |
//! | any other number | finite, −10⁹ … 10⁹ |
//!
//! The tighter rules of each setting (a radius the robot can turn, a period the bus carries)
//! are checked where the setting is used; this is the floor under them.

/// A number out of its range: the dotted key (`faults[0].start_s`) and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {reason}")]
pub struct RangeError {
    pub key: String,
    pub reason: String,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Range {
    min: f64,
    max: f64,
    /// Whether `min` itself is out.
    min_exclusive: bool,
    /// What the range is, for the message.
    what: &'static str,
}

const fn range(min: f64, max: f64, what: &'static str) -> Range {
    Range { min, max, min_exclusive: false, what }
}

/// The range for a key, by its last segment.
fn range_for(name: &str) -> Range {
    let named = match name {
        "tilt_deg" | "plane_tilt_deg" => Some(range(0.0, 180.0, "a tilt")),
        "mu" | "assumed_mu" | "mu_factor" | "rolling_resistance" => Some(range(0.0, 100.0, "a friction coefficient")),
        "strength" | "rate" | "guard_eps" | "jump_probability" => Some(range(0.0, 1.0, "a fraction")),
        "ratio" | "right_ratio" | "left_ratio" => Some(range(0.0, 0.95, "a slip ratio")),
        "p_max" | "p_initial" => Some(range(1.0, 100.0, "a slip parameter")),
        "min_holding_margin" => Some(range(-10.0, 1.0, "a holding margin")),
        "runs" => Some(range(1.0, 100_000.0, "a number of runs")),
        "frames_per_cycle" => Some(range(1.0, 1000.0, "a number of frames")),
        _ => None,
    };
    if let Some(range) = named {
        return range;
    }
    let by_unit: &[(&str, Range)] = &[
        ("_s_per_m", range(0.0, 1e6, "a damping")),
        ("_nm_s_rad", range(0.0, 1e7, "a gain")),
        ("_nm_rad", range(0.0, 1e7, "a gain")),
        ("_nm_a", range(0.0, 1e7, "a torque constant")),
        ("_per_m", range(0.0, 1e7, "a stiffness")),
        ("_kg_m2", range(0.0, 1e4, "an inertia")),
        ("_m_s2", range(-1e6, 1e6, "an acceleration")),
        ("_rad_s2", range(-1e6, 1e6, "an acceleration")),
        ("_m_s", range(-1e4, 1e4, "a speed")),
        ("_rad_s", range(-1e4, 1e4, "a speed")),
        ("_hz", Range { min: 0.0, max: 1e4, min_exclusive: true, what: "a rate" }),
        ("_us", range(0.0, 1e9, "a time")),
        ("_s", range(0.0, 1e6, "a time")),
        ("_deg", range(-3600.0, 3600.0, "an angle")),
        ("_rad", range(-1e3, 1e3, "an angle")),
        ("_kg", range(0.0, 1e4, "a mass")),
        ("_percent", range(0.0, 1e9, "a percentage")),
        ("_ohm", range(0.0, 1e7, "a resistance")),
        ("_a", range(0.0, 1e7, "a current")),
        ("_v", range(0.0, 1e7, "a voltage")),
        ("_n", range(-1e6, 1e6, "a force")),
        ("_m", range(-1e4, 1e4, "a length")),
    ];
    let mut found =
        by_unit.iter().find(|(suffix, _)| name.ends_with(suffix)).map_or(range(-1e9, 1e9, "a number"), |(_, r)| *r);
    let non_negative =
        name.starts_with("max_") || name.starts_with("min_") || name.contains("noise") || name.contains("sigma");
    if non_negative && found.min < 0.0 {
        found.min = 0.0;
    }
    found
}

fn check(key: &str, name: &str, value: f64) -> Result<(), RangeError> {
    let r = range_for(name);
    let above_min = if r.min_exclusive { value > r.min } else { value >= r.min };
    if value.is_finite() && above_min && value <= r.max {
        return Ok(());
    }
    let open = if r.min_exclusive { "(" } else { "[" };
    Err(RangeError {
        key: key.to_string(),
        reason: format!("{value} is not {} in {open}{}, {}]", r.what, r.min, r.max),
    })
}

/// Check every number of a parsed file (tables, arrays of tables, arrays of numbers), skipping
/// the top-level tables in `skip` (a sweep's lists, checked once expanded).
pub fn check_numbers(table: &toml::Table, skip: &[&str]) -> Result<(), RangeError> {
    for (name, value) in table {
        if !skip.contains(&name.as_str()) {
            check_value(name, name, value)?;
        }
    }
    Ok(())
}

fn check_value(key: &str, name: &str, value: &toml::Value) -> Result<(), RangeError> {
    match value {
        toml::Value::Float(number) => check(key, name, *number),
        // Integers are range-checked by their type on parsing; the unit's bound applies too.
        toml::Value::Integer(number) => match name {
            "seed" | "seed_from" | "id" | "node" | "error_code" => Ok(()),
            _ => check(key, name, *number as f64),
        },
        toml::Value::Table(table) => {
            for (inner, value) in table {
                check_value(&format!("{key}.{inner}"), inner, value)?;
            }
            Ok(())
        }
        toml::Value::Array(items) => {
            for (i, item) in items.iter().enumerate() {
                check_value(&format!("{key}[{i}]"), name, item)?;
            }
            Ok(())
        }
        toml::Value::String(_) | toml::Value::Boolean(_) | toml::Value::Datetime(_) => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checked(text: &str) -> Result<(), RangeError> {
        check_numbers(&toml::from_str(text).unwrap(), &["sweep"])
    }

    #[test]
    fn nan_and_infinity_are_refused_wherever_they_stand() {
        for text in [
            "[limits]\nmax_wheel_speed_rad_s = nan",
            "[pose_sensor]\nlatency_s = inf",
            "[[faults]]\nkind = \"x\"\nstart_s = -inf",
            "[controller.paper]\nk1 = nan",
        ] {
            let error = checked(text).unwrap_err();
            assert!(error.reason.contains("is not"), "{text}: {error}");
        }
        assert_eq!(checked("[limits]\nmax_wheel_speed_rad_s = nan").unwrap_err().key, "limits.max_wheel_speed_rad_s");
        assert_eq!(
            checked("[[faults]]\nstart_s = 1.0\n[[faults]]\nstart_s = nan").unwrap_err().key,
            "faults[1].start_s"
        );
    }

    #[test]
    fn units_bound_durations_rates_and_masses() {
        assert!(checked("[pose_sensor]\nlatency_s = 1e308").is_err());
        assert!(checked("[pose_sensor]\nrate_hz = 1e308").is_err());
        assert!(checked("[pose_sensor]\nrate_hz = 0.0").is_err(), "a rate > 0");
        assert!(checked("[plant.body]\nmass_kg = 1e12").is_err());
        assert!(checked("[plant.body]\nmass_kg = -70.0").is_err());
        assert!(checked("duration_s = -1.0").is_err());
        assert!(checked("[monte_carlo]\nruns = 4294967295").is_err());
        assert!(checked("[limits]\nmax_speed_m_s = -1.0").is_err(), "a limit ≥ 0");
        assert!(checked("[pose_sensor]\nposition_noise_m = -0.1").is_err());
        assert!(checked("[start_offset]\nx_m = -0.1\nheading_rad = -0.5").is_ok(), "offsets may be negative");
        let error = checked("[plant]\ntilt_deg = 200.0").unwrap_err();
        assert_eq!(error.to_string(), "plant.tilt_deg: 200 is not a tilt in [0, 180]");
    }

    #[test]
    fn the_sweep_is_left_to_its_variants() {
        assert!(checked("[sweep]\n\"plant.tilt_deg\" = [nan]").is_ok());
    }

    #[test]
    fn the_longest_unit_suffix_decides() {
        assert_eq!(range_for("max_wheel_accel_rad_s2").what, "an acceleration");
        assert_eq!(range_for("speed_m_s").what, "a speed");
        assert_eq!(range_for("bristle_damping_s_per_m").what, "a damping");
        assert_eq!(range_for("duration_s").what, "a time");
        assert_eq!(range_for("k1").what, "a number");
    }
}
