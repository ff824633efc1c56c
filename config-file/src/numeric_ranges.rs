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
//! | `*_hz` | 10⁻³ … 10⁴ |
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

/// A number out of its range: the dotted key (`faults[0].start_s`), its line, and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {reason}")]
pub struct RangeError {
    /// The value's dotted key.
    pub key: String,
    /// 1-based line of the value in the text.
    pub line: usize,
    /// What is wrong with it, and the range it must lie in.
    pub reason: String,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Range {
    min: f64,
    max: f64,
    /// What the range is, for the message.
    what: &'static str,
}

const fn range(min: f64, max: f64, what: &'static str) -> Range {
    Range { min, max, what }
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
        // At least one event in 1000 s: a period converts to a `Duration`.
        ("_hz", range(1e-3, 1e4, "a rate")),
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

fn in_range(name: &str, value: f64) -> Result<(), String> {
    let r = range_for(name);
    if value.is_finite() && value >= r.min && value <= r.max {
        return Ok(());
    }
    Err(format!("{} is not {} in [{}, {}]", compact(value), r.what, compact(r.min), compact(r.max)))
}

/// A number as a reader takes it in: 1e308, not three hundred digits.
fn compact(value: f64) -> String {
    if value != 0.0 && value.is_finite() && !(1e-3..1e7).contains(&value.abs()) {
        format!("{value:e}")
    } else {
        value.to_string()
    }
}

/// The 1-based line and column of a byte offset.
pub fn line_and_column(text: &str, offset: usize) -> (usize, usize) {
    let before = text.get(..offset.min(text.len())).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// Check every number of a TOML text (tables, arrays of tables, arrays of numbers). The lists
/// of `[sweep]` and the pairs of `[monte_carlo.ranges]` are keyed by a dotted key
/// (`"trajectory.radius_m"`): their numbers are checked against that key's unit. Text that
/// does not parse passes: the deserializer reports it.
pub fn check_numbers(text: &str) -> Result<(), RangeError> {
    let Ok(document) = toml::de::DeTable::parse(text) else { return Ok(()) };
    // The first bad number in the file is the one reported.
    let mut first: Option<(usize, RangeError)> = None;
    let mut fail = |key: String, span: std::ops::Range<usize>, reason: String| {
        if first.as_ref().is_none_or(|(at, _)| span.start < *at) {
            let line = line_and_column(text, span.start).0;
            first = Some((span.start, RangeError { key, line, reason }));
        }
    };
    let mut pending: Vec<(String, String, &toml::Spanned<toml::de::DeValue<'_>>)> = Vec::new();
    for (name, value) in document.get_ref().iter() {
        let name = name.get_ref().to_string();
        pending.push((name.clone(), name, value));
    }
    while let Some((key, name, value)) = pending.pop() {
        match value.get_ref() {
            toml::de::DeValue::Float(number) => {
                let parsed = number.as_str().replace('_', "").parse::<f64>().unwrap_or(f64::NAN);
                if let Err(reason) = in_range(&name, parsed) {
                    fail(key, value.span(), reason);
                }
            }
            toml::de::DeValue::Integer(number) => {
                if matches!(name.as_str(), "seed" | "seed_from" | "id" | "node" | "error_code") {
                    continue;
                }
                let digits = number.as_str().replace('_', "");
                let parsed = i128::from_str_radix(&digits, number.radix()).map_or(f64::INFINITY, |n| n as f64);
                if let Err(reason) = in_range(&name, parsed) {
                    fail(key, value.span(), reason);
                }
            }
            toml::de::DeValue::Table(table) => {
                let dotted_keys = key == "sweep" || key == "monte_carlo.ranges";
                for (inner, item) in table.iter() {
                    let inner = inner.get_ref().to_string();
                    // `"plant.friction.changes[0].at_s"`: the unit is the last segment's.
                    let inner_name = if dotted_keys {
                        inner.rsplit('.').next().unwrap_or(&inner).split('[').next().unwrap_or("").to_string()
                    } else {
                        inner.clone()
                    };
                    let inner_key = if dotted_keys { format!("{key}.\"{inner}\"") } else { format!("{key}.{inner}") };
                    pending.push((inner_key, inner_name, item));
                }
            }
            toml::de::DeValue::Array(items) => {
                for (i, item) in items.iter().enumerate() {
                    pending.push((format!("{key}[{i}]"), name.clone(), item));
                }
            }
            toml::de::DeValue::String(_) | toml::de::DeValue::Boolean(_) | toml::de::DeValue::Datetime(_) => {}
        }
    }
    first.map_or(Ok(()), |(_, error)| Err(error))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_and_infinity_are_refused_wherever_they_stand() {
        for text in [
            "[limits]\nmax_wheel_speed_rad_s = nan",
            "[pose_sensor]\nlatency_s = inf",
            "[[faults]]\nkind = \"x\"\nstart_s = -inf",
            "[controller.paper]\nk1 = nan",
        ] {
            let error = check_numbers(text).unwrap_err();
            assert!(error.reason.contains("is not"), "{text}: {error}");
        }
        let error = check_numbers("[limits]\nmax_wheel_speed_rad_s = nan").unwrap_err();
        assert_eq!((error.key.as_str(), error.line), ("limits.max_wheel_speed_rad_s", 2));
        let error = check_numbers("[[faults]]\nstart_s = 1.0\n[[faults]]\nstart_s = nan").unwrap_err();
        assert_eq!((error.key.as_str(), error.line), ("faults[1].start_s", 4));
    }

    #[test]
    fn units_bound_durations_rates_and_masses() {
        for bad in [
            "[pose_sensor]\nlatency_s = 1e308",
            "[pose_sensor]\nrate_hz = 1e308",
            "[pose_sensor]\nrate_hz = 1e-300",
            "[pose_sensor]\nrate_hz = 0.0",
            "[plant.body]\nmass_kg = 1e12",
            "[plant.body]\nmass_kg = -70.0",
            "duration_s = -1.0",
            "[monte_carlo]\nruns = 4294967295",
            "[monte_carlo]\nruns = 0x7fff_ffff_ffff",
            "[limits]\nmax_speed_m_s = -1.0",
            "[pose_sensor]\nposition_noise_m = -0.1",
        ] {
            assert!(check_numbers(bad).is_err(), "{bad}");
        }
        assert!(check_numbers("[start_offset]\nx_m = -0.1\nheading_rad = -0.5").is_ok(), "offsets may be negative");
        let error = check_numbers("[plant]\ntilt_deg = 200.0").unwrap_err();
        assert_eq!(error.to_string(), "plant.tilt_deg: 200 is not a tilt in [0, 180]");
    }

    #[test]
    fn swept_and_drawn_values_are_checked_against_their_keys_unit() {
        let error = check_numbers("[sweep]\n\"plant.tilt_deg\" = [90.0, 181.0]").unwrap_err();
        assert_eq!((error.key.as_str(), error.line), ("sweep.\"plant.tilt_deg\"[1]", 2));
        let error =
            check_numbers("[monte_carlo]\nruns = 2\nranges = { \"faults[0].start_s\" = [-1.0, 4.0] }").unwrap_err();
        assert_eq!(error.key, "monte_carlo.ranges.\"faults[0].start_s\"[0]");
    }

    #[test]
    fn the_longest_unit_suffix_decides() {
        assert_eq!(range_for("max_wheel_accel_rad_s2").what, "an acceleration");
        assert_eq!(range_for("speed_m_s").what, "a speed");
        assert_eq!(range_for("bristle_damping_s_per_m").what, "a damping");
        assert_eq!(range_for("duration_s").what, "a time");
        assert_eq!(range_for("k1").what, "a number");
    }

    #[test]
    fn lines_and_columns_count_characters() {
        assert_eq!(line_and_column("a\nbé = x", 6), (2, 4));
    }
}
