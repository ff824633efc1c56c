//! The object dictionaries of this robot's sensor nodes (CiA 301 §7.4): the force-sensor node of
//! each wheel, the pose source and the gyro. What the emulated nodes serve by SDO and what
//! `docs/cmor-force-sensor.eds`, `docs/cmor-pose-source.eds` and `docs/cmor-gyro.eds` describe (CiA 306). The
//! manufacturer objects and the PDO parameters come from the PDO layouts the codecs use.

use crate::cia301::heartbeat::PRODUCER_TIME_INDEX;
use crate::dictionary::{Access, DataType, DefaultValue, Object, fixed_pdo_objects, identity, mapped_objects, var};
use crate::robot::{
    FORCE_SENSOR_STATUS_INDEX, FORCE_TPDO1, GYRO_INDEX, GYRO_TPDO1, MAGNET_FORCE_INDEX, POSE_INDEX, POSE_TPDO1,
    POSE_TPDO2,
};

/// CiA 404 (measuring devices) in the low word: the profile closest to a force sensor.
pub const FORCE_SENSOR_DEVICE_TYPE: u32 = 0x0000_0194;
/// The force-sensor node's product code (0x1018:2).
pub const FORCE_SENSOR_PRODUCT_CODE: u32 = 0x0404_0001;
/// No CiA profile describes a localisation source: device type 0 ("no standard profile").
pub const POSE_SOURCE_DEVICE_TYPE: u32 = 0x0000_0000;
/// The pose source's product code (0x1018:2).
pub const POSE_SOURCE_PRODUCT_CODE: u32 = 0x0000_0001;
/// No CiA profile describes a yaw-rate gyro either (CiA 410 is for inclinometers).
pub const GYRO_DEVICE_TYPE: u32 = 0x0000_0000;
/// The gyro's product code (0x1018:2).
pub const GYRO_PRODUCT_CODE: u32 = 0x0000_0002;
/// Their revision number (0x1018:3).
pub const REVISION: u32 = 0x0001_0000;

/// Transmission type 254: event-driven, manufacturer-specific (CiA 301 §7.5.2.35). The pose
/// source sends a fix when its localisation has one, not on SYNC.
pub const EVENT_DRIVEN: u32 = 254;

/// The force sensors' TPDO1 transmission type in the generated EDS: every 10th SYNC, their
/// default 100 Hz at the default 1 ms SYNC period. A node serves its configured type.
pub const DEFAULT_FORCE_SYNCS_PER_SAMPLE: u32 = 10;

/// Device type, error register, producer heartbeat time, identity: what every sensor node has.
fn communication(device_type: u32, product_code: u32) -> Vec<Object> {
    use DefaultValue::{Live, Value};
    vec![
        var(0x1000, "Device type", DataType::U32, Access::Const, false, Value(device_type)),
        var(0x1001, "Error register", DataType::U8, Access::Ro, false, Live),
        var(PRODUCER_TIME_INDEX, "Producer heartbeat time", DataType::U16, Access::Rw, false, Value(0)),
        identity(product_code, REVISION),
    ]
}

/// A wheel's force-sensor node; TPDO1 goes every `syncs_per_sample`-th SYNC (1..=240).
pub fn force_sensor_objects(syncs_per_sample: u32) -> Vec<Object> {
    let mut objects = communication(FORCE_SENSOR_DEVICE_TYPE, FORCE_SENSOR_PRODUCT_CODE);
    objects.extend(fixed_pdo_objects(0x1800, 0x180, syncs_per_sample.clamp(1, 240), &FORCE_TPDO1));
    objects.extend(mapped_objects(
        &[FORCE_TPDO1],
        &[(MAGNET_FORCE_INDEX, "Magnet group forces"), (FORCE_SENSOR_STATUS_INDEX, "Force sensor status")],
    ));
    objects.sort_by_key(|o| o.index);
    objects
}

/// The pose source: TPDO1 (x, y) and TPDO2 (heading, age, sequence), sent per fix.
pub fn pose_source_objects() -> Vec<Object> {
    let mut objects = communication(POSE_SOURCE_DEVICE_TYPE, POSE_SOURCE_PRODUCT_CODE);
    objects.extend(fixed_pdo_objects(0x1800, 0x180, EVENT_DRIVEN, &POSE_TPDO1));
    objects.extend(fixed_pdo_objects(0x1801, 0x280, EVENT_DRIVEN, &POSE_TPDO2));
    objects.extend(mapped_objects(&[POSE_TPDO1, POSE_TPDO2], &[(POSE_INDEX, "Pose fix")]));
    objects.sort_by_key(|o| o.index);
    objects
}

/// Transmission type 1: synchronous, every SYNC. The gyro samples as the drives' encoders do.
pub const EVERY_SYNC: u32 = 1;

/// The gyro: TPDO1 (yaw rate, integrated yaw angle), sent on every SYNC.
pub fn gyro_objects() -> Vec<Object> {
    let mut objects = communication(GYRO_DEVICE_TYPE, GYRO_PRODUCT_CODE);
    objects.extend(fixed_pdo_objects(0x1800, 0x180, EVERY_SYNC, &GYRO_TPDO1));
    objects.extend(mapped_objects(&[GYRO_TPDO1], &[(GYRO_INDEX, "Yaw")]));
    objects.sort_by_key(|o| o.index);
    objects
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dictionary::find;

    #[test]
    fn every_mapped_object_is_a_mappable_entry_of_matching_width() {
        for (objects, layouts) in [
            (force_sensor_objects(DEFAULT_FORCE_SYNCS_PER_SAMPLE), vec![FORCE_TPDO1]),
            (pose_source_objects(), vec![POSE_TPDO1, POSE_TPDO2]),
            (gyro_objects(), vec![GYRO_TPDO1]),
        ] {
            for layout in layouts {
                for mapped in layout.objects {
                    let entry = find(&objects, mapped.address.index, mapped.address.sub)
                        .unwrap_or_else(|| panic!("{} maps {:?}, not in the dictionary", layout.name, mapped.address));
                    assert!(entry.pdo_mappable, "{}", entry.name);
                    assert_eq!(u32::from(entry.data_type.bytes()) * 8, u32::from(mapped.bits), "{}", entry.name);
                    assert_eq!(entry.unit, mapped.unit);
                }
            }
        }
    }

    #[test]
    fn records_count_their_sub_indices_and_variables_stay_variables() {
        let force = force_sensor_objects(4);
        let forces = force.iter().find(|o| o.index == MAGNET_FORCE_INDEX).unwrap();
        assert_eq!(forces.entries[0].default, DefaultValue::Value(3));
        assert!(force.iter().find(|o| o.index == FORCE_SENSOR_STATUS_INDEX).unwrap().is_variable());
        assert_eq!(find(&force, 0x1800, 2).unwrap().default, DefaultValue::Value(4));
        let pose = pose_source_objects();
        assert_eq!(find(&pose, POSE_INDEX, 0).unwrap().default, DefaultValue::Value(5));
        assert_eq!(find(&pose, 0x1A01, 1).unwrap().default, DefaultValue::Value(0x2200_0320));
        assert_eq!(find(&pose, 0x1801, 1).unwrap().default, DefaultValue::NodeIdPlus(0x280));
    }
}
