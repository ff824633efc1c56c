//! The timeline's plant events as the plant's own timelines: friction and adhesion changes and
//! payload changes of the physical plant, slip changes of the kinematic one.

use cmor_drive_emulator::AdhesionChange;
use cmor_drive_emulator::FrictionChange;
use cmor_drive_emulator::PayloadChange;
use cmor_drive_emulator::PlantModel;
use cmor_drive_emulator::WheelSet;
use cmor_drive_emulator::{SlipChange, SlipSchedule, SlipSide};
use cmor_protocol::robot::{Side, Wheel};

use crate::fault::{Fault, validate};
use cmor_config_file::ConfigError;

/// Put the timeline's plant events into `plant` and `slip`; the other events are left to the
/// emulator, the bus and the runner. A plant event the plant cannot take is an error.
pub fn apply_to_plant(faults: &[Fault], plant: &mut PlantModel, slip: &mut SlipSchedule) -> Result<(), ConfigError> {
    validate(faults)?;
    for (index, fault) in faults.iter().enumerate() {
        if !fault.is_plant() {
            continue;
        }
        let wrong_plant = |needs: &str| {
            ConfigError::new(
                format!("faults[{index}].kind"),
                format!("{} needs a {needs} plant ([plant] model)", fault.name()),
            )
        };
        let (start_s, end_s, ramp_s) = (fault.start_s(), fault.end_s(), fault.ramp_s());
        match (*fault, &mut *plant) {
            (Fault::TractionLoss { wheels, mu_factor, .. }, PlantModel::Physical(config)) => {
                let changes = &mut config.friction.changes;
                let at = |at_s, mu_factor| FrictionChange { at_s, wheels, mu_factor, ramp_s };
                changes.push(at(start_s, mu_factor));
                changes.extend(end_s.map(|end| at(end, 1.0)));
            }
            (Fault::AdhesionLoss { wheels, strength, group, .. }, PlantModel::Physical(config)) => {
                let changes = &mut config.adhesion.changes;
                let at = |at_s, strength| AdhesionChange {
                    at_s,
                    wheels,
                    gap_m: None,
                    strength: Some(strength),
                    group,
                    ramp_s,
                };
                changes.push(at(start_s, strength));
                changes.extend(end_s.map(|end| at(end, 1.0)));
            }
            (Fault::AirGap { wheels, gap_m, .. }, PlantModel::Physical(config)) => {
                let initial = config.adhesion.gap_m.unwrap_or([config.adhesion.nominal_gap_m; 4]);
                let changes = &mut config.adhesion.changes;
                let at = |at_s, wheels, gap_m| AdhesionChange {
                    at_s,
                    wheels,
                    gap_m: Some(gap_m),
                    strength: None,
                    group: None,
                    ramp_s,
                };
                changes.push(at(start_s, wheels, gap_m));
                if let Some(end) = end_s {
                    for wheel in Wheel::ALL.into_iter().filter(|w| wheels.includes(*w)) {
                        changes.push(at(end, WheelSet::of(wheel), initial[wheel.index()]));
                    }
                }
            }
            (Fault::PayloadChange { payload_kg, .. }, PlantModel::Physical(config)) => {
                let before = config.body.payload_kg;
                let at = |at_s, payload_kg| PayloadChange { at_s, payload_kg, ramp_s };
                config.payload_changes.push(at(start_s, payload_kg));
                config.payload_changes.extend(end_s.map(|end| at(end, before)));
            }
            (Fault::SlipSurge { side, ratio, .. }, PlantModel::Ideal | PlantModel::Lagged { .. }) => {
                let before = |s: Side| slip.ratio(s, start_s);
                let restore: Vec<SlipChange> = match (end_s, side) {
                    (None, _) => Vec::new(),
                    (Some(end), SlipSide::Both) if before(Side::Right) == before(Side::Left) => {
                        vec![SlipChange { at_s: end, side, ratio: before(Side::Right), ramp_s }]
                    }
                    (Some(end), _) => [(Side::Right, SlipSide::Right), (Side::Left, SlipSide::Left)]
                        .into_iter()
                        .filter(|(_, s)| side == SlipSide::Both || side == *s)
                        .map(|(s, slip_side)| SlipChange { at_s: end, side: slip_side, ratio: before(s), ramp_s })
                        .collect(),
                };
                slip.changes.push(SlipChange { at_s: start_s, side, ratio, ramp_s });
                slip.changes.extend(restore);
            }
            (Fault::SlipSurge { .. }, PlantModel::Physical(_)) => return Err(wrong_plant("kinematic")),
            _ => return Err(wrong_plant("physical")),
        }
    }
    // The plant's timelines take their changes in time order.
    if let PlantModel::Physical(config) = plant {
        config.friction.changes.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        config.adhesion.changes.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        config.payload_changes.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    }
    slip.changes.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_traction_loss_becomes_the_physical_plants_friction_changes_and_is_refused_by_the_kinematic_one() {
        let loss = Fault::TractionLoss {
            start_s: 5.0,
            end_s: Some(7.0),
            ramp_s: None,
            wheels: WheelSet::Right,
            mu_factor: 0.2,
        };
        let freeze = Fault::PoseFreeze { start_s: 1.0, end_s: None };
        let mut plant = PlantModel::Physical(Box::default());
        let mut slip = SlipSchedule::default();
        apply_to_plant(&[loss, freeze], &mut plant, &mut slip).unwrap();
        let PlantModel::Physical(config) = &plant else { unreachable!() };
        let changes: Vec<(f64, f64)> = config.friction.changes.iter().map(|c| (c.at_s, c.mu_factor)).collect();
        assert_eq!(changes, [(5.0, 0.2), (7.0, 1.0)]);
        let error = apply_to_plant(&[loss], &mut PlantModel::Ideal, &mut slip).unwrap_err();
        assert_eq!(error.key, "faults[0].kind");
        assert!(error.reason.contains("physical"), "{error}");
    }
}
