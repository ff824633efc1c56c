//! Plant parameters that change over time, per wheel: friction factors, magnet strength, air
//! gap. Each change goes from `at_s`, over `ramp_s` (0 = a step), to its value, on a set of
//! wheels — the plant faults a scenario's timeline injects.

use cmor_protocol::robot::{Side, Wheel};
use serde::{Deserialize, Serialize};

/// The wheels a change acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WheelSet {
    /// Every wheel.
    #[default]
    All,
    /// Both right wheels.
    Right,
    /// Both left wheels.
    Left,
    /// Both front wheels.
    Front,
    /// Both rear wheels.
    Rear,
    /// The front-left wheel.
    FrontLeft,
    /// The front-right wheel.
    FrontRight,
    /// The rear-right wheel.
    RearRight,
    /// The rear-left wheel.
    RearLeft,
}

impl WheelSet {
    /// The set of one wheel.
    pub fn of(wheel: Wheel) -> Self {
        match wheel {
            Wheel::FrontLeft => Self::FrontLeft,
            Wheel::FrontRight => Self::FrontRight,
            Wheel::RearRight => Self::RearRight,
            Wheel::RearLeft => Self::RearLeft,
        }
    }

    /// Whether `wheel` is one of them.
    pub fn includes(self, wheel: Wheel) -> bool {
        let front = matches!(wheel, Wheel::FrontLeft | Wheel::FrontRight);
        match self {
            Self::All => true,
            Self::Right => wheel.side() == Side::Right,
            Self::Left => wheel.side() == Side::Left,
            Self::Front => front,
            Self::Rear => !front,
            Self::FrontLeft => wheel == Wheel::FrontLeft,
            Self::FrontRight => wheel == Wheel::FrontRight,
            Self::RearRight => wheel == Wheel::RearRight,
            Self::RearLeft => wheel == Wheel::RearLeft,
        }
    }
}

/// One change of a per-wheel parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Change {
    /// From when.
    pub at_s: f64,
    /// The wheels it acts on.
    pub wheels: WheelSet,
    /// The new value.
    pub value: f64,
    /// How long the change takes (0: a step).
    pub ramp_s: f64,
}

/// A parameter's initial per-wheel values and its changes, in time order.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    initial: [f64; 4],
    changes: Vec<Change>,
}

/// What is wrong with a change: its index in the file's list and the field.
#[derive(Debug, Clone, PartialEq)]
pub struct ScheduleError {
    /// The change's index.
    pub index: usize,
    /// Its field at fault.
    pub field: &'static str,
    /// What is wrong.
    pub reason: String,
}

impl Schedule {
    /// `changes` pairs each change with its index in the scenario's list, for errors.
    /// Rejects negative times and ramps, and a change that starts before an earlier change
    /// of the same wheel has finished its ramp.
    pub fn new(initial: [f64; 4], changes: Vec<(usize, Change)>) -> Result<Self, ScheduleError> {
        let mut busy_until_s = [f64::NEG_INFINITY; 4];
        for (index, change) in &changes {
            let index = *index;
            if !(change.at_s >= 0.0 && change.at_s.is_finite()) {
                return Err(ScheduleError {
                    index,
                    field: "at_s",
                    reason: format!("{} is not a time ≥ 0", change.at_s),
                });
            }
            if !(change.ramp_s >= 0.0 && change.ramp_s.is_finite()) {
                return Err(ScheduleError {
                    index,
                    field: "ramp_s",
                    reason: format!("{} is not a duration ≥ 0", change.ramp_s),
                });
            }
            for wheel in Wheel::ALL.into_iter().filter(|w| change.wheels.includes(*w)) {
                let busy = &mut busy_until_s[wheel.index()];
                if change.at_s < *busy {
                    return Err(ScheduleError {
                        index,
                        field: "at_s",
                        reason: format!(
                            "starts at {} s, before the previous change of the {wheel:?} wheel ends at {busy} s",
                            change.at_s
                        ),
                    });
                }
                *busy = change.at_s + change.ramp_s;
            }
        }
        Ok(Self { initial, changes: changes.into_iter().map(|(_, c)| c).collect() })
    }

    /// Every wheel's value at `t_s`.
    pub fn values(&self, t_s: f64) -> [f64; 4] {
        let mut values = self.initial;
        for change in &self.changes {
            if t_s < change.at_s {
                continue;
            }
            let done = if change.ramp_s > 0.0 { ((t_s - change.at_s) / change.ramp_s).min(1.0) } else { 1.0 };
            for wheel in Wheel::ALL.into_iter().filter(|w| change.wheels.includes(*w)) {
                let value = &mut values[wheel.index()];
                *value = if done >= 1.0 { change.value } else { *value + (change.value - *value) * done };
            }
        }
        values
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn change(at_s: f64, wheels: WheelSet, value: f64, ramp_s: f64) -> Change {
        Change { at_s, wheels, value, ramp_s }
    }

    #[test]
    fn a_side_drop_and_its_ramped_recovery_touch_only_that_side() {
        let schedule = Schedule::new(
            [1.0; 4],
            vec![(0, change(5.0, WheelSet::Right, 0.2, 0.0)), (1, change(7.0, WheelSet::Right, 1.0, 1.0))],
        )
        .unwrap();
        assert_eq!(schedule.values(4.9), [1.0; 4]);
        assert_eq!(schedule.values(6.0), [1.0, 0.2, 0.2, 1.0]);
        let recovering = schedule.values(7.5);
        assert!((recovering[1] - 0.6).abs() < 1e-12 && recovering[0] == 1.0, "{recovering:?}");
        assert_eq!(schedule.values(9.0), [1.0; 4]);
    }

    #[test]
    fn a_change_inside_an_earlier_ramp_of_the_same_wheel_is_rejected() {
        let error = Schedule::new(
            [1.0; 4],
            vec![(0, change(5.0, WheelSet::All, 0.2, 2.0)), (1, change(6.0, WheelSet::FrontLeft, 1.0, 0.0))],
        )
        .unwrap_err();
        assert_eq!((error.index, error.field), (1, "at_s"));
    }

    #[test]
    fn changes_of_other_wheels_may_overlap() {
        let schedule = Schedule::new(
            [1.0; 4],
            vec![(0, change(5.0, WheelSet::Left, 0.2, 2.0)), (1, change(6.0, WheelSet::Right, 0.5, 0.0))],
        );
        assert!(schedule.is_ok());
    }
}
