//! Slip of each wheel pair over time: the first form of traction-loss injection.
//!
//! Slip ratio `s = (rφ̇ − v)/(rφ̇)` per side (paper eq. 2), with slip parameter `p = 1/(1 − s)`
//! (eq. 3). A schedule starts from a ratio per side and changes it at given times, as a step
//! or a linear ramp.

use cmor_protocol::robot::Side;
use serde::{Deserialize, Serialize};

/// The largest slip ratio a schedule may ask for: at 1 the wheels would not move the robot.
pub const MAX_SLIP_RATIO: f64 = 0.95;

/// Which side a change acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SlipSide {
    /// Both sides.
    Both,
    /// The right side.
    Right,
    /// The left side.
    Left,
}

impl SlipSide {
    fn includes(self, side: Side) -> bool {
        match self {
            Self::Both => true,
            Self::Right => side == Side::Right,
            Self::Left => side == Side::Left,
        }
    }
}

/// One change of a schedule: from `at_s`, over `ramp_s` (0 = a step), to `ratio`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SlipChange {
    /// From when.
    pub at_s: f64,
    /// Which side changes.
    #[serde(default = "SlipChange::both")]
    pub side: SlipSide,
    /// The new slip ratio.
    pub ratio: f64,
    /// How long the change takes (0: a step).
    #[serde(default)]
    pub ramp_s: f64,
}

impl SlipChange {
    fn both() -> SlipSide {
        SlipSide::Both
    }
}

/// Slip ratio per side over time.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields)]
pub struct SlipSchedule {
    /// The right side's slip ratio at the start.
    #[serde(default)]
    pub right_ratio: f64,
    /// The left side's slip ratio at the start.
    #[serde(default)]
    pub left_ratio: f64,
    /// Changes over time.
    #[serde(default)]
    pub changes: Vec<SlipChange>,
}

/// A schedule that cannot be followed, with the key that is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {reason}")]
pub struct SlipScheduleError {
    /// The key at fault.
    pub key: String,
    /// What is wrong.
    pub reason: String,
}

fn check_ratio(key: String, ratio: f64) -> Result<(), SlipScheduleError> {
    if (0.0..=MAX_SLIP_RATIO).contains(&ratio) {
        Ok(())
    } else {
        Err(SlipScheduleError { key, reason: format!("slip ratio {ratio} is outside 0..={MAX_SLIP_RATIO}") })
    }
}

impl SlipSchedule {
    /// A constant slip ratio on both sides.
    pub fn constant(ratio: f64) -> Self {
        Self { right_ratio: ratio, left_ratio: ratio, changes: Vec::new() }
    }

    /// Rejects ratios out of range, negative times, and changes out of time order or
    /// overlapping the ramp of an earlier change on the same side.
    pub fn validate(&self) -> Result<(), SlipScheduleError> {
        check_ratio("right_ratio".into(), self.right_ratio)?;
        check_ratio("left_ratio".into(), self.left_ratio)?;
        let mut busy_until_s = [f64::NEG_INFINITY; 2];
        for (i, change) in self.changes.iter().enumerate() {
            let key = |field: &str| format!("changes[{i}].{field}");
            check_ratio(key("ratio"), change.ratio)?;
            if !(change.at_s >= 0.0 && change.at_s.is_finite()) {
                return Err(SlipScheduleError {
                    key: key("at_s"),
                    reason: format!("{} is not a time ≥ 0", change.at_s),
                });
            }
            if !(change.ramp_s >= 0.0 && change.ramp_s.is_finite()) {
                return Err(SlipScheduleError {
                    key: key("ramp_s"),
                    reason: format!("{} is not a duration ≥ 0", change.ramp_s),
                });
            }
            for (slot, side) in [Side::Right, Side::Left].into_iter().enumerate() {
                if change.side.includes(side) {
                    if change.at_s < busy_until_s[slot] {
                        return Err(SlipScheduleError {
                            key: key("at_s"),
                            reason: format!(
                                "starts at {} s, before the previous change of the {side:?} side ends at {} s",
                                change.at_s, busy_until_s[slot]
                            ),
                        });
                    }
                    busy_until_s[slot] = change.at_s + change.ramp_s;
                }
            }
        }
        Ok(())
    }

    /// The slip ratio of `side` at time `t_s`.
    pub fn ratio(&self, side: Side, t_s: f64) -> f64 {
        let mut ratio = match side {
            Side::Right => self.right_ratio,
            Side::Left => self.left_ratio,
        };
        for change in self.changes.iter().filter(|c| c.side.includes(side)) {
            if t_s < change.at_s {
                break;
            }
            let done = if change.ramp_s > 0.0 { ((t_s - change.at_s) / change.ramp_s).min(1.0) } else { 1.0 };
            ratio += (change.ratio - ratio) * done;
        }
        ratio
    }
}

/// The slip parameter `p = 1/(1 − s)` of eq. 3.
pub fn slip_parameter(ratio: f64) -> f64 {
    1.0 / (1.0 - ratio)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn traction_loss() -> SlipSchedule {
        SlipSchedule {
            right_ratio: 0.1,
            left_ratio: 0.1,
            changes: vec![
                SlipChange { at_s: 5.0, side: SlipSide::Both, ratio: 0.5, ramp_s: 0.0 },
                SlipChange { at_s: 10.0, side: SlipSide::Right, ratio: 0.1, ramp_s: 2.0 },
            ],
        }
    }

    #[test]
    fn steps_and_ramps_apply_per_side() {
        let schedule = traction_loss();
        schedule.validate().unwrap();
        assert!((schedule.ratio(Side::Left, 4.999) - 0.1).abs() < 1e-12);
        assert!((schedule.ratio(Side::Left, 5.0) - 0.5).abs() < 1e-12);
        assert!((schedule.ratio(Side::Right, 11.0) - 0.3).abs() < 1e-12);
        assert!((schedule.ratio(Side::Right, 12.5) - 0.1).abs() < 1e-12);
        assert!((schedule.ratio(Side::Left, 12.5) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn overlapping_changes_on_one_side_are_rejected() {
        let mut schedule = traction_loss();
        schedule.changes[1] = SlipChange { at_s: 4.0, side: SlipSide::Left, ratio: 0.2, ramp_s: 0.0 };
        let error = schedule.validate().unwrap_err();
        assert_eq!(error.key, "changes[1].at_s");
    }

    #[test]
    fn ratio_of_one_is_rejected() {
        let error = SlipSchedule::constant(1.0).validate().unwrap_err();
        assert_eq!(error.key, "right_ratio");
    }

    #[test]
    fn slip_parameter_follows_eq_3() {
        assert!((slip_parameter(0.5) - 2.0).abs() < 1e-12);
        assert!((slip_parameter(0.0) - 1.0).abs() < 1e-12);
    }
}
