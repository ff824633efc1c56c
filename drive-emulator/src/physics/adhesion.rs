//! Magnetic adhesion: each wheel module carries three permanent-magnet groups (paper §2.2,
//! Halbach arrays inside the wheel) pulling it onto the steel. A group's pull falls with the
//! air gap between magnet and steel (paint, weld seams, surface curvature); we use the
//! exponential fall-off that fits measured Halbach-array pull curves over a few millimetres,
//! `F = F0 · strength · exp(−(gap − gap0)/λ)`.

use cmor_config_file::ConfigError;
use cmor_protocol::robot::MAGNET_GROUPS;
use serde::{Deserialize, Serialize};

use super::schedule::{Change, Schedule, WheelSet};

/// A time change of the magnets of some wheels: their air gap, or their strength (a group
/// failing, a module's magnets demagnetised).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct AdhesionChange {
    /// From when.
    pub at_s: f64,
    /// The wheels whose magnets change.
    #[serde(default)]
    pub wheels: WheelSet,
    /// New air gap of every group of those wheels.
    pub gap_m: Option<f64>,
    /// New strength factor (1 = nominal, 0 = no pull) of those wheels' groups.
    pub strength: Option<f64>,
    /// Only this group (0, 1 or 2) for a strength change; all groups when absent.
    pub group: Option<usize>,
    /// How long the change takes (0: a step).
    #[serde(default)]
    pub ramp_s: f64,
}

/// The magnets: three groups per wheel, their pull falling off with the air gap.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdhesionConfig {
    /// One group's pull at the nominal gap.
    pub group_force_n: f64,
    /// The air gap at which a group pulls `group_force_n`.
    pub nominal_gap_m: f64,
    /// λ: the gap growth that divides the pull by e.
    pub decay_length_m: f64,
    /// Air gap per wheel (front-left, front-right, rear-right, rear-left); nominal if absent.
    pub gap_m: Option<[f64; 4]>,
    /// Gap and strength changes over time.
    pub changes: Vec<AdhesionChange>,
}

impl Default for AdhesionConfig {
    fn default() -> Self {
        Self { group_force_n: 400.0, nominal_gap_m: 0.005, decay_length_m: 0.003, gap_m: None, changes: Vec::new() }
    }
}

/// The magnets of the four wheel modules over time.
#[derive(Debug, Clone, PartialEq)]
pub struct Magnets {
    group_force_n: f64,
    nominal_gap_m: f64,
    decay_length_m: f64,
    gap: Schedule,
    /// One schedule per group.
    strength: [Schedule; MAGNET_GROUPS],
}

impl Magnets {
    /// The magnets `config` describes; the error names the change that cannot be followed.
    pub fn new(config: &AdhesionConfig) -> Result<Self, ConfigError> {
        for (key, value) in [
            ("group_force_n", config.group_force_n),
            ("nominal_gap_m", config.nominal_gap_m),
            ("decay_length_m", config.decay_length_m),
        ] {
            let ok = if key == "group_force_n" { value >= 0.0 } else { value > 0.0 };
            if !(ok && value.is_finite()) {
                return Err(ConfigError::new(format!("adhesion.{key}"), format!("{value} is out of range")));
            }
        }
        let initial_gap = config.gap_m.unwrap_or([config.nominal_gap_m; 4]);
        if let Some(bad) = initial_gap.iter().find(|g| !(**g >= 0.0 && g.is_finite())) {
            return Err(ConfigError::new("adhesion.gap_m", format!("{bad} is not a gap ≥ 0")));
        }
        let mut gap_changes = Vec::new();
        let mut strength_changes: [Vec<(usize, Change)>; MAGNET_GROUPS] = Default::default();
        for (i, change) in config.changes.iter().enumerate() {
            let key = |field: &str| format!("adhesion.changes[{i}].{field}");
            let at = |value| Change { at_s: change.at_s, wheels: change.wheels, value, ramp_s: change.ramp_s };
            match (change.gap_m, change.strength) {
                (Some(_), Some(_)) | (None, None) => {
                    return Err(ConfigError::new(key("gap_m"), "a change sets exactly one of gap_m and strength"));
                }
                (Some(gap_m), None) => {
                    if change.group.is_some() {
                        return Err(ConfigError::new(key("group"), "a gap change acts on the whole module"));
                    }
                    if !(gap_m >= 0.0 && gap_m.is_finite()) {
                        return Err(ConfigError::new(key("gap_m"), format!("{gap_m} is not a gap ≥ 0")));
                    }
                    gap_changes.push((i, at(gap_m)));
                }
                (None, Some(strength)) => {
                    if !(0.0..=1.0).contains(&strength) {
                        return Err(ConfigError::new(key("strength"), format!("{strength} is outside 0..=1")));
                    }
                    match change.group {
                        Some(group) if group >= MAGNET_GROUPS => {
                            return Err(ConfigError::new(
                                key("group"),
                                format!("{group} is not a group (0..{MAGNET_GROUPS})"),
                            ));
                        }
                        Some(group) => strength_changes[group].push((i, at(strength))),
                        None => strength_changes.iter_mut().for_each(|list| list.push((i, at(strength)))),
                    }
                }
            }
        }
        let schedule_error = |e: super::schedule::ScheduleError| {
            ConfigError::new(format!("adhesion.changes[{}].{}", e.index, e.field), e.reason)
        };
        let gap = Schedule::new(initial_gap, gap_changes).map_err(schedule_error)?;
        let mut strength = Vec::with_capacity(MAGNET_GROUPS);
        for changes in strength_changes {
            strength.push(Schedule::new([1.0; 4], changes).map_err(schedule_error)?);
        }
        Ok(Self {
            group_force_n: config.group_force_n,
            nominal_gap_m: config.nominal_gap_m,
            decay_length_m: config.decay_length_m,
            gap,
            strength: strength.try_into().expect("one schedule per group"),
        })
    }

    /// Each wheel's group pulls at `t_s`.
    pub fn group_forces_n(&self, t_s: f64) -> [[f64; MAGNET_GROUPS]; 4] {
        let gaps = self.gap.values(t_s);
        let strengths = self.strength.each_ref().map(|s| s.values(t_s));
        std::array::from_fn(|wheel| {
            let at_gap = self.group_force_n * (-(gaps[wheel] - self.nominal_gap_m) / self.decay_length_m).exp();
            std::array::from_fn(|group| at_gap * strengths[group][wheel])
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pull_falls_by_e_per_decay_length_of_extra_gap() {
        let config = AdhesionConfig { gap_m: Some([0.005, 0.008, 0.005, 0.005]), ..AdhesionConfig::default() };
        let forces = Magnets::new(&config).unwrap().group_forces_n(0.0);
        assert!((forces[0][0] - 400.0).abs() < 1e-9);
        assert!((forces[1][2] - 400.0 / std::f64::consts::E).abs() < 1e-9);
    }

    #[test]
    fn one_group_failing_leaves_the_others_pulling() {
        let config = AdhesionConfig {
            changes: vec![AdhesionChange {
                at_s: 1.0,
                wheels: WheelSet::RearLeft,
                gap_m: None,
                strength: Some(0.1),
                group: Some(2),
                ramp_s: 0.0,
            }],
            ..AdhesionConfig::default()
        };
        let magnets = Magnets::new(&config).unwrap();
        assert_eq!(magnets.group_forces_n(0.5)[3], [400.0; 3]);
        let after = magnets.group_forces_n(1.5);
        assert!((after[3][2] - 40.0).abs() < 1e-9 && after[3][0] == 400.0 && after[0][2] == 400.0);
    }

    #[test]
    fn a_change_setting_both_gap_and_strength_is_rejected_with_its_key() {
        let config = AdhesionConfig {
            changes: vec![AdhesionChange {
                at_s: 1.0,
                wheels: WheelSet::All,
                gap_m: Some(0.01),
                strength: Some(0.5),
                group: None,
                ramp_s: 0.0,
            }],
            ..AdhesionConfig::default()
        };
        assert_eq!(Magnets::new(&config).unwrap_err().key, "adhesion.changes[0].gap_m");
    }
}
