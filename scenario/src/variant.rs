//! Scenario files and the runs they expand to: a `[sweep]` table expands one file into the
//! cartesian product of the values it lists, `[monte_carlo]` into seeded random variations of
//! each. Every error names the file, and where it can the line and the key.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use cmor_config_file::text::line_of_key;
use cmor_noise::NoiseSource;

use crate::scenario::Scenario;

/// Noise stream of the Monte-Carlo draws.
const MONTE_CARLO_STREAM: u64 = 0x4D43;

/// One run to do: a scenario with its sweep values applied.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioVariant {
    /// The scenario's name, with the sweep values when there are any.
    pub name: String,
    /// The file it came from.
    pub source: PathBuf,
    /// The scenario, with its sweep values and Monte-Carlo draws applied.
    pub scenario: Scenario,
}

/// The most runs one scenario file may expand to (sweep combinations × Monte-Carlo runs).
pub const MAX_VARIANTS: usize = 100_000;
/// The longest scenario name: it names the run's folder.
pub const MAX_NAME_CHARS: usize = 100;

/// Why a scenario file cannot be run, with the file and, where known, line and key (the
/// variants' fields are what their messages say).
#[derive(Debug, thiserror::Error)]
#[allow(missing_docs)]
pub enum ScenarioError {
    /// Its text could not be read.
    #[error(transparent)]
    File(#[from] cmor_config_file::text::TextFileError),
    /// Not TOML, or not a scenario's keys and types.
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    /// A value it may not have.
    #[error("{path}:{}: {key}: {reason}", line.map_or_else(|| "?".to_string(), |l| l.to_string()))]
    Invalid { path: PathBuf, line: Option<usize>, key: String, reason: String },
    /// A variant index beyond the expansion.
    #[error("{path}: variant {index} asked for, the file has {count}")]
    NoSuchVariant { path: PathBuf, index: usize, count: usize },
    /// A signal arrived while its variants were expanded.
    #[error("{path}: interrupted while expanding its variants")]
    Interrupted { path: PathBuf },
}

/// One variant of a scenario file, by its index in the expansion (what a program is told).
pub fn load_variant(path: &Path, index: usize) -> Result<ScenarioVariant, ScenarioError> {
    let mut variants = load(path)?;
    let count = variants.len();
    if index >= count {
        return Err(ScenarioError::NoSuchVariant { path: path.to_path_buf(), index, count });
    }
    Ok(variants.swap_remove(index))
}

/// Read a scenario file and expand its sweep.
pub fn load(path: &Path) -> Result<Vec<ScenarioVariant>, ScenarioError> {
    load_until(path, &AtomicBool::new(false))
}

/// [`load`], given up (with [`ScenarioError::Interrupted`]) once `stop` is set.
pub fn load_until(path: &Path, stop: &AtomicBool) -> Result<Vec<ScenarioVariant>, ScenarioError> {
    let text = cmor_config_file::text::read(path)?;
    parse_until(&text, path, stop)
}

/// Parse scenario text; `path` is only used in messages.
pub fn parse(text: &str, path: &Path) -> Result<Vec<ScenarioVariant>, ScenarioError> {
    parse_until(text, path, &AtomicBool::new(false))
}

/// [`parse`], given up (with [`ScenarioError::Interrupted`]) once `stop` is set: a file may
/// expand to many runs.
pub fn parse_until(text: &str, path: &Path, stop: &AtomicBool) -> Result<Vec<ScenarioVariant>, ScenarioError> {
    let parse_error =
        |message: String| ScenarioError::Parse { path: path.to_path_buf(), message: with_key_line(text, message) };
    // Every number finite and within its unit's range, before anything is computed from it.
    cmor_config_file::numeric_ranges::check_numbers(text).map_err(|e| ScenarioError::Invalid {
        path: path.to_path_buf(),
        line: Some(e.line),
        key: e.key,
        reason: e.reason,
    })?;
    // Deserialising straight from the text keeps toml's line and column in the message.
    let base: Scenario = toml::from_str(text).map_err(|e| parse_error(e.to_string()))?;
    let invalid = |key: String, reason: String, sweep_key: Option<&str>| ScenarioError::Invalid {
        path: path.to_path_buf(),
        line: sweep_key.and_then(|k| line_of_key(text, &format!("sweep.\"{k}\""))).or_else(|| line_of_key(text, &key)),
        key,
        reason,
    };
    if base.name.chars().count() > MAX_NAME_CHARS || base.name.is_empty() || base.name.contains(['/', '\\', '\0']) {
        let reason =
            format!("must be 1–{MAX_NAME_CHARS} characters without `/`, `\\` or NUL: it names the run's folder");
        return Err(invalid("name".into(), reason, None));
    }
    if base.sweep.is_empty() && base.monte_carlo.is_none() {
        base.validate().map_err(|e| invalid(e.key, e.reason, None))?;
        return Ok(vec![ScenarioVariant { name: base.name.clone(), source: path.to_path_buf(), scenario: base }]);
    }
    let mut table: toml::Table = toml::from_str(text).map_err(|e| parse_error(e.to_string()))?;
    table.remove("sweep");
    table.remove("monte_carlo");
    let monte_carlo = match &base.monte_carlo {
        Some(mc) => {
            if mc.runs == 0 {
                return Err(invalid("monte_carlo.runs".into(), "must be ≥ 1".into(), None));
            }
            for (key, [low, high]) in &mc.ranges {
                if !(low <= high && low.is_finite() && high.is_finite()) {
                    let key = format!("monte_carlo.ranges.\"{key}\"");
                    return Err(invalid(key, format!("[{low}, {high}] is not a range low ≤ high"), None));
                }
            }
            Some(mc.clone())
        }
        None => None,
    };
    let mc_runs = monte_carlo.as_ref().map_or(1, |mc| mc.runs as usize);
    if let Some(mc) = &monte_carlo
        && mc.seed_from.unwrap_or(base.seed).checked_add(u64::from(mc.runs)).is_none_or(|last| last > i64::MAX as u64)
    {
        let reason = format!("seeds from it pass TOML's largest integer (2⁶³ − 1) in {} runs", mc.runs);
        return Err(invalid("monte_carlo.seed_from".into(), reason, None));
    }
    let mut axes = Vec::new();
    for (key, values) in &base.sweep {
        if key.is_empty() || key.split('.').any(str::is_empty) {
            return Err(invalid(format!("sweep.\"{key}\""), "is not a dotted key (`table.key`)".into(), Some(key)));
        }
        let toml::Value::Array(values) = values else {
            return Err(invalid(format!("sweep.{key}"), "must be an array of values".into(), Some(key)));
        };
        if values.is_empty() {
            return Err(invalid(format!("sweep.{key}"), "must list at least one value".into(), Some(key)));
        }
        axes.push((key.clone(), values.clone()));
    }
    let mut variants = Vec::new();
    let combinations = axes.iter().try_fold(mc_runs, |n, (_, v)| n.checked_mul(v.len())).unwrap_or(usize::MAX);
    if combinations > MAX_VARIANTS {
        let reason =
            format!("{combinations} runs (sweep × Monte-Carlo), more than the {MAX_VARIANTS} one file may have");
        let key = if axes.is_empty() { "monte_carlo.runs".to_string() } else { "sweep".to_string() };
        return Err(invalid(key, reason, None));
    }
    for index in 0..combinations {
        if stop.load(Ordering::Relaxed) {
            return Err(ScenarioError::Interrupted { path: path.to_path_buf() });
        }
        let mut variant_table = table.clone();
        let (combination, run) = (index / mc_runs, index % mc_runs);
        let mut rest = combination;
        let mut labels = Vec::new();
        if let Some(mc) = &monte_carlo {
            let seed = mc.seed_from.unwrap_or(base.seed) + run as u64;
            set_dotted(&mut variant_table, "seed", toml::Value::Integer(seed as i64))
                .map_err(|reason| invalid("monte_carlo.seed_from".into(), reason, None))?;
            let mut draws = NoiseSource::new(seed, MONTE_CARLO_STREAM);
            for (key, [low, high]) in &mc.ranges {
                let value = low + (high - low) * draws.uniform();
                set_dotted(&mut variant_table, key, toml::Value::Float(value))
                    .map_err(|reason| invalid(format!("monte_carlo.ranges.\"{key}\""), reason, None))?;
            }
            labels.push(format!("mc={run}"));
        }
        for (key, values) in &axes {
            let value = &values[rest % values.len()];
            rest /= values.len();
            set_dotted(&mut variant_table, key, value.clone())
                .map_err(|reason| invalid(format!("sweep.{key}"), reason, Some(key)))?;
            labels.push(format!("{}={}", key.rsplit('.').next().unwrap_or(key), value));
        }
        let scenario: Scenario = toml::Value::Table(variant_table).try_into().map_err(|e: toml::de::Error| {
            invalid(axes.iter().map(|(k, _)| k.as_str()).collect::<Vec<_>>().join(", "), e.to_string(), None)
        })?;
        scenario.validate().map_err(|e| {
            invalid(
                e.key.clone(),
                format!("{} (in variant {})", e.reason, labels.join(" ")),
                axes.first().map(|(k, _)| k.as_str()),
            )
        })?;
        variants.push(ScenarioVariant {
            name: format!("{}[{}]", base.name, labels.join(",")),
            source: path.to_path_buf(),
            scenario,
        });
    }
    Ok(variants)
}

/// toml reports an unknown key inside a flattened table (`[trajectory]`) at the table's header;
/// point at the key's own line as well.
fn with_key_line(text: &str, message: String) -> String {
    let message = message.trim_end().to_string();
    let quoted = |marker: &str| message.split(marker).nth(1).and_then(|rest| rest.split('`').next());
    let line = if let Some(key) = quoted("unknown field `") {
        text.lines().position(|line| line.trim_start().split(['=', ' ']).next() == Some(key)).map(|i| (key, i))
    } else if let Some(value) = quoted("unknown variant `") {
        // A misspelt name: the line that sets it as a string.
        let written = format!("\"{value}\"");
        text.lines().position(|line| line.split_once('=').is_some_and(|(_, v)| v.trim() == written)).map(|i| (value, i))
    } else if let Some(written) = wrongly_typed_value(&message) {
        // A flattened table (`[trajectory]`) loses the value's span: the line that sets it.
        text.lines().enumerate().find_map(|(i, line)| {
            let (key, value) = line.split_once('=')?;
            (value.split('#').next().unwrap_or("").trim() == written).then(|| (key.trim(), i))
        })
    } else {
        None
    };
    match line {
        Some((key, index)) if !message.contains(&format!("line {}", index + 1)) => {
            format!("{message}\n(`{key}` is set at line {})", index + 1)
        }
        _ => message,
    }
}

/// The value as written of serde's "invalid type" message: `"big"` of `invalid type: string
/// "big"`, `1.5` of ``invalid type: floating point `1.5` ``.
fn wrongly_typed_value(message: &str) -> Option<String> {
    let rest = message.split("invalid type: ").nth(1)?;
    if let Some(string) = rest.strip_prefix("string \"") {
        return string.split('"').next().map(|s| format!("\"{s}\""));
    }
    let (_, quoted) = rest.split_once('`')?;
    quoted.split('`').next().map(str::to_string)
}

/// Set `a.b.c` (tables, made as needed) or `a[2].c` (an element of an array of tables that
/// must exist) to `value`.
fn set_dotted(table: &mut toml::Table, dotted: &str, value: toml::Value) -> Result<(), String> {
    let mut parts: Vec<&str> = dotted.split('.').collect();
    let Some(last) = parts.pop() else {
        return Err("empty key".into());
    };
    let mut current = table;
    for part in parts {
        if let Some((name, index)) = part.strip_suffix(']').and_then(|p| p.split_once('[')) {
            let index: usize = index.parse().map_err(|_| format!("`{part}`: `{index}` is not an index"))?;
            let array = current
                .get_mut(name)
                .and_then(toml::Value::as_array_mut)
                .ok_or_else(|| format!("`{name}` is not an array of tables"))?;
            let length = array.len();
            current = array
                .get_mut(index)
                .ok_or_else(|| format!("`{name}` has {length} entries, no [{index}]"))?
                .as_table_mut()
                .ok_or_else(|| format!("`{part}` is not a table"))?;
            continue;
        }
        let entry = current.entry(part.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        current = entry.as_table_mut().ok_or_else(|| format!("`{part}` is not a table"))?;
    }
    current.insert(last.to_string(), value);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmor_controller::LawKind;
    use cmor_controller::RobotModel;
    use cmor_drive_emulator::PlantModel;

    const PHYSICAL: &str = r#"
name = "wall"
duration_s = 5.0
control_period_s = 0.001

[plant]
model = "physical"
tilt_deg = 90.0

[[plant.friction.changes]]
at_s = 3.0
mu_factor = 0.2
ramp_s = 2.0

[[plant.friction.changes]]
at_s = 4.0
wheels = "left"
mu_factor = 1.0

[trajectory]
kind = "line"
heading_deg = 0.0
speed_m_s = 0.5
length_m = 2.0
"#;

    #[test]
    fn an_overlapping_fault_change_is_rejected_with_its_line_and_key() {
        let error = parse(PHYSICAL, Path::new("wall.toml")).unwrap_err();
        let ScenarioError::Invalid { line, key, reason, .. } = &error else { panic!("{error}") };
        assert_eq!((line, key.as_str()), (&Some(16), "plant.friction.changes[1].at_s"), "{error}");
        assert!(reason.contains("before the previous change"), "{reason}");
    }

    #[test]
    fn a_misspelt_wheel_set_names_its_line() {
        let text = PHYSICAL.replace("\"left\"", "\"lefty\"");
        let error = parse(&text, Path::new("wall.toml")).unwrap_err().to_string();
        assert!(error.contains("unknown variant `lefty`") && error.contains("set at line 17"), "{error}");
    }

    #[test]
    fn monte_carlo_draws_seeds_and_values_in_range_reproducibly() {
        let text = PHYSICAL
            .replace("\n[[plant.friction.changes]]\nat_s = 4.0\nwheels = \"left\"\nmu_factor = 1.0\n", "\n")
            + "[[faults]]\nkind = \"pose_dropout\"\nstart_s = 1.0\n\n[sweep]\n\"plant.tilt_deg\" = [60.0, 90.0]\n\n\
               [monte_carlo]\nruns = 3\nseed_from = 100\nranges = { \"faults[0].start_s\" = [2.0, 4.0], \"plant.friction.mu\" = [0.4, 0.6] }\n";
        let variants = parse(&text, Path::new("mc.toml")).unwrap();
        assert_eq!(variants.len(), 6);
        let seeds: Vec<u64> = variants.iter().map(|v| v.scenario.seed).collect();
        assert_eq!(seeds, [100, 101, 102, 100, 101, 102]);
        for v in &variants {
            let start = v.scenario.faults[0].start_s();
            assert!((2.0..4.0).contains(&start), "{start}");
            let PlantModel::Physical(plant) = &v.scenario.plant else { panic!() };
            assert!((0.4..0.6).contains(&plant.friction.mu.unwrap()));
        }
        // Run k draws the same values on every plane, and other values than run k + 1.
        assert_eq!(variants[0].scenario.faults, variants[3].scenario.faults);
        assert_ne!(variants[0].scenario.faults, variants[1].scenario.faults);
        assert!(variants[4].name.contains("mc=1"), "{}", variants[4].name);
        assert_eq!(parse(&text, Path::new("mc.toml")).unwrap(), variants);
    }

    #[test]
    fn a_monte_carlo_key_into_a_missing_fault_is_rejected() {
        let text = PHYSICAL.to_string() + "[monte_carlo]\nruns = 2\nranges = { \"faults[3].start_s\" = [2.0, 4.0] }\n";
        let error = parse(&text, Path::new("mc.toml")).unwrap_err().to_string();
        assert!(error.contains("faults") && error.contains("no [3]") || error.contains("not an array"), "{error}");
    }

    #[test]
    fn a_slip_schedule_on_a_physical_plant_is_rejected() {
        let text = PHYSICAL.replace("[trajectory]", "[slip]\nright_ratio = 0.1\n\n[trajectory]");
        let error = parse(&text, Path::new("wall.toml")).unwrap_err().to_string();
        assert!(error.contains("slip") && error.contains("emerges"), "{error}");
    }

    const MINIMAL: &str = r#"
name = "circle"
duration_s = 5.0
control_period_s = 0.001

[trajectory]
kind = "circle"
radius_m = 1.5
speed_m_s = 1.0
"#;

    #[test]
    fn nan_infinity_and_out_of_range_numbers_are_refused_with_file_line_and_key() {
        for (replace, with, line, key) in [
            ("speed_m_s = 1.0", "speed_m_s = nan", 9, "trajectory.speed_m_s"),
            ("duration_s = 5.0", "duration_s = 1e308", 3, "duration_s"),
            ("radius_m = 1.5", "radius_m = inf", 8, "trajectory.radius_m"),
            (
                "[trajectory]",
                "[limits]\nmax_wheel_speed_rad_s = nan\n[pose_sensor]\nlatency_s = 1e308\n[trajectory]",
                7,
                "limits.max_wheel_speed_rad_s",
            ),
            ("[trajectory]", "[pose_sensor]\nrate_hz = 1e308\n[trajectory]", 7, "pose_sensor.rate_hz"),
            (
                "[trajectory]",
                "[[faults]]\nkind = \"process_crash\"\nstart_s = 1e308\nprogram = \"controller\"\n[trajectory]",
                8,
                "faults[0].start_s",
            ),
            ("[trajectory]", "[monte_carlo]\nruns = 4294967295\n[trajectory]", 7, "monte_carlo.runs"),
        ] {
            let text = MINIMAL.replace(replace, with);
            let error = parse(&text, Path::new("bad.toml")).unwrap_err();
            let ScenarioError::Invalid { line: Some(found), key: found_key, .. } = &error else { panic!("{error}") };
            assert_eq!((*found, found_key.as_str()), (line, key), "{error}");
            assert!(error.to_string().starts_with(&format!("bad.toml:{line}: {key}: ")), "{error}");
        }
    }

    #[test]
    fn a_gyro_fault_on_a_robot_without_a_gyro_is_refused_naming_the_fault() {
        let fault = "[[faults]]\nkind = \"gyro_stuck\"\nstart_s = 1.0\n[trajectory]";
        let error = parse(&MINIMAL.replace("[trajectory]", fault), Path::new("g.toml")).unwrap_err();
        assert!(error.to_string().contains("faults[0].kind: gyro_stuck needs a gyro on the robot"), "{error}");
        let with_gyro = MINIMAL.replace("[trajectory]", &format!("[network.nodes]\ngyro = 0x22\n{fault}"));
        assert!(parse(&with_gyro, Path::new("g.toml")).is_ok());
    }

    #[test]
    fn names_seeds_and_sweep_keys_that_cannot_work_are_refused_by_key() {
        let long = MINIMAL.replace("name = \"circle\"", &format!("name = \"{}\"", "x".repeat(300)));
        assert!(parse(&long, Path::new("a.toml")).unwrap_err().to_string().starts_with("a.toml:2: name: "));
        let slash = MINIMAL.replace("name = \"circle\"", "name = \"../up\"");
        assert!(parse(&slash, Path::new("a.toml")).unwrap_err().to_string().contains("name:"));
        let seed = format!("{MINIMAL}\n[monte_carlo]\nruns = 3\nseed_from = 9223372036854775806\n");
        let error = parse(&seed, Path::new("a.toml")).unwrap_err().to_string();
        assert!(error.contains(":13: monte_carlo.seed_from: ") && error.contains("largest integer"), "{error}");
        let empty = format!("{MINIMAL}\n[sweep]\n\"\" = [1.0]\n");
        let error = parse(&empty, Path::new("a.toml")).unwrap_err().to_string();
        assert!(error.starts_with("a.toml:12: sweep.\"\": "), "{error}");
        let huge = format!("{MINIMAL}\n[sweep]\nseed = [{}]\n[monte_carlo]\nruns = 100000\n", ["1"; 20].join(", "));
        let error = parse(&huge, Path::new("a.toml")).unwrap_err().to_string();
        assert!(error.contains("2000000 runs"), "{error}");
    }

    #[test]
    fn a_wrong_type_in_a_flattened_table_names_the_keys_line() {
        let text = MINIMAL.replace("radius_m = 1.5", "radius_m = \"big\"");
        let error = parse(&text, Path::new("typed.toml")).unwrap_err().to_string();
        assert!(error.contains("invalid type") && error.contains("(`radius_m` is set at line 8)"), "{error}");
        let text = MINIMAL.replace("speed_m_s = 1.0", "speed_m_s = true");
        let error = parse(&text, Path::new("typed.toml")).unwrap_err().to_string();
        assert!(error.contains("(`speed_m_s` is set at line 9)"), "{error}");
    }

    #[test]
    fn minimal_scenario_takes_the_papers_defaults() {
        let variants = parse(MINIMAL, Path::new("minimal.toml")).unwrap();
        assert_eq!(variants.len(), 1);
        let scenario = &variants[0].scenario;
        assert_eq!(scenario.robot, RobotModel::default());
        assert_eq!(scenario.controller.law, LawKind::Compensated);
    }

    #[test]
    fn unknown_key_names_file_line_and_key() {
        let text = MINIMAL.replace("speed_m_s = 1.0", "speed_m_s = 1.0\nspeed_mps = 2.0");
        let error = parse(&text, Path::new("bad.toml")).unwrap_err().to_string();
        assert!(error.starts_with("bad.toml:"), "{error}");
        assert!(error.contains("set at line 10"), "{error}");
        assert!(error.contains("speed_mps"), "{error}");
    }

    #[test]
    fn invalid_value_names_file_line_and_key() {
        let text = MINIMAL.replace("radius_m = 1.5", "radius_m = 0.2");
        let error = parse(&text, Path::new("tight.toml")).unwrap_err();
        let ScenarioError::Invalid { line, key, .. } = &error else { panic!("{error}") };
        assert_eq!((line, key.as_str()), (&Some(8), "trajectory.radius_m"));
        assert!(error.to_string().starts_with("tight.toml:8: trajectory.radius_m:"), "{error}");
    }

    #[test]
    fn sweep_expands_to_the_cartesian_product() {
        let text = format!(
            "{MINIMAL}\n[sweep]\n\"trajectory.radius_m\" = [0.5, 1.5, 3.0]\ncontrol_period_s = [0.001, 0.01]\n"
        );
        let variants = parse(&text, Path::new("sweep.toml")).unwrap();
        assert_eq!(variants.len(), 6);
        let periods: Vec<f64> = variants.iter().map(|v| v.scenario.control_period_s).collect();
        assert_eq!(periods.iter().filter(|p| **p == 0.01).count(), 3);
        assert!(variants.iter().all(|v| v.name.starts_with("circle[")));
    }

    #[test]
    fn sweep_value_that_breaks_a_limit_points_at_the_sweep() {
        let text = format!("{MINIMAL}\n[sweep]\n\"trajectory.radius_m\" = [1.5, 0.1]\n");
        let error = parse(&text, Path::new("sweep.toml")).unwrap_err().to_string();
        assert!(error.contains("trajectory.radius_m") && error.contains("radius_m=0.1"), "{error}");
    }
}
