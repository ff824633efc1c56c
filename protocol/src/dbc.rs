//! The robot bus as a DBC file, generated from the one PDO map in [`crate::robot`], so that
//! cantools, SavvyCAN and other CAN tools decode a recording or a live bus as this code does.
//!
//! Every PDO of every node becomes a message with one signal per mapped object, little endian
//! (`@1`), its count's unit turned into a factor of an SI unit ("1 urad" → 1e-6 rad); SYNC,
//! the heartbeats and the EMCY frames are there too. `docs/cmor-robot.dbc` is this output,
//! checked in; a test fails when the two differ (`CMOR_BLESS=1 cargo test -p cmor-protocol`
//! rewrites it).

use std::fmt::Write as _;

use crate::cia301::pdo::{MappedObject, PdoLayout};
use crate::cia301::{FunctionCode, NodeId};
use crate::cia402::objects;
use crate::network::RobotNetwork;
use crate::robot::{DRIVE_RPDO1, DRIVE_TPDO1, DRIVE_TPDO2, FORCE_TPDO1, GYRO_TPDO1, POSE_TPDO1, POSE_TPDO2, Wheel};
use crate::units::DriveUnits;

const CONTROLLER: &str = "CONTROLLER";
const POSE: &str = "POSE_SOURCE";
const GYRO: &str = "GYRO";

fn drive_name(wheel: Wheel) -> String {
    format!("DRIVE_{}", wheel.name().to_uppercase())
}

fn force_name(wheel: Wheel) -> String {
    format!("FORCE_{}", wheel.name().to_uppercase())
}

/// A count's unit ("0.001 rad/s", "1 urad", "0.1 % rated") as a DBC factor and unit.
fn factor_and_unit(unit: &str) -> (f64, String) {
    let Some((count, unit)) = unit.split_once(' ') else {
        return (1.0, String::new());
    };
    let count: f64 = count.parse().unwrap_or(1.0);
    let unit = unit.split_whitespace().next().unwrap_or_default();
    match unit {
        "urad" => (count * 1e-6, "rad".into()),
        "urad/s" => (count * 1e-6, "rad/s".into()),
        "um" => (count * 1e-6, "m".into()),
        "ms" => (count * 1e-3, "s".into()),
        other => (count, other.to_string()),
    }
}

/// A plain decimal (DBC tools want no exponents), to nine places: the factors here are whole
/// multiples of 1e-6, and more places would only show binary rounding.
fn number(value: f64) -> String {
    let text = format!("{value:.9}");
    let text = text.trim_end_matches('0').trim_end_matches('.');
    if text == "-0" { "0".to_string() } else { text.to_string() }
}

/// The factor and unit of a mapped object: a drive's velocity and position objects count in
/// the drive's units, the rest as their layout says.
fn object_factor(object: &MappedObject, drive_units: Option<&DriveUnits>) -> (f64, String) {
    match (drive_units, object.address.index) {
        (Some(units), objects::TARGET_VELOCITY | objects::VELOCITY_ACTUAL) => {
            (1.0 / units.velocity_counts_per_rad_s, "rad/s".into())
        }
        (Some(units), objects::POSITION_ACTUAL) => (1.0 / units.position_counts_per_rad, "rad".into()),
        _ => factor_and_unit(object.unit),
    }
}

fn signal(out: &mut String, object: &MappedObject, start_bit: u32, receiver: &str, drive_units: Option<&DriveUnits>) {
    let (factor, unit) = object_factor(object, drive_units);
    let bits = u32::from(object.bits);
    let (min_raw, max_raw) = if object.signed {
        (-(1i64 << (bits - 1)) as f64, ((1i64 << (bits - 1)) - 1) as f64)
    } else {
        (0.0, ((1i64 << bits) - 1) as f64)
    };
    let _ = writeln!(
        out,
        " SG_ {} : {start_bit}|{bits}@1{} ({},0) [{}|{}] \"{unit}\" {receiver}",
        object.name,
        if object.signed { "-" } else { "+" },
        number(factor),
        number(min_raw * factor),
        number(max_raw * factor),
    );
}

struct Pdo<'a> {
    code: FunctionCode,
    name: &'a str,
    layout: &'a PdoLayout,
    sender: &'a str,
    receiver: &'a str,
    drive_units: Option<&'a DriveUnits>,
}

fn pdo_message(out: &mut String, pdo: Pdo<'_>) {
    let Pdo { code, name, layout, sender, receiver, drive_units } = pdo;
    let _ = writeln!(out, "BO_ {} {name}: {} {sender}", code.cob_id(), layout.len_bytes());
    let mut start_bit = 0;
    for object in layout.objects {
        signal(out, object, start_bit, receiver, drive_units);
        start_bit += u32::from(object.bits);
    }
    out.push('\n');
}

fn heartbeat(out: &mut String, node: NodeId, sender: &str) {
    let _ = writeln!(out, "BO_ {} {sender}_HEARTBEAT: 1 {sender}", FunctionCode::Heartbeat(node).cob_id());
    let _ = writeln!(out, " SG_ nmt_state : 0|8@1+ (1,0) [0|127] \"\" Vector__XXX\n");
}

fn emcy(out: &mut String, node: NodeId, sender: &str) {
    let _ = writeln!(out, "BO_ {} {sender}_EMCY: 8 {sender}", FunctionCode::Emcy(node).cob_id());
    let _ = writeln!(out, " SG_ error_code : 0|16@1+ (1,0) [0|65535] \"\" {CONTROLLER}");
    let _ = writeln!(out, " SG_ error_register : 16|8@1+ (1,0) [0|255] \"\" {CONTROLLER}");
    let _ = writeln!(out, " SG_ manufacturer_error : 24|40@1+ (1,0) [0|1099511627775] \"\" {CONTROLLER}\n");
}

/// The DBC text of `network`'s bus: its node ids, its drives' units.
pub fn robot_dbc(network: &RobotNetwork) -> String {
    let mut out = String::new();
    out.push_str("VERSION \"cmor-hil robot bus (generated from protocol/src/robot.rs)\"\n\nNS_ :\n\nBS_:\n\n");
    let mut nodes = vec![CONTROLLER.to_string()];
    nodes.extend(Wheel::ALL.iter().map(|w| drive_name(*w)));
    nodes.extend(Wheel::ALL.iter().map(|w| force_name(*w)));
    nodes.push(POSE.to_string());
    if network.gyro().is_some() {
        nodes.push(GYRO.to_string());
    }
    let _ = writeln!(out, "BU_: {}\n", nodes.join(" "));
    let _ = writeln!(out, "BO_ {} SYNC: 0 {CONTROLLER}\n", FunctionCode::Sync.cob_id());
    let units = Some(network.drive_units());
    for wheel in Wheel::ALL {
        let (drive, node) = (drive_name(wheel), network.drive(wheel));
        for (code, pdo, layout, sender, receiver) in [
            (FunctionCode::Rpdo(1, node), "RPDO1", &DRIVE_RPDO1, CONTROLLER, drive.as_str()),
            (FunctionCode::Tpdo(1, node), "TPDO1", &DRIVE_TPDO1, drive.as_str(), CONTROLLER),
            (FunctionCode::Tpdo(2, node), "TPDO2", &DRIVE_TPDO2, drive.as_str(), CONTROLLER),
        ] {
            let name = format!("{drive}_{pdo}");
            pdo_message(&mut out, Pdo { code, name: &name, layout, sender, receiver, drive_units: units });
        }
        emcy(&mut out, node, &drive);
        heartbeat(&mut out, node, &drive);
    }
    for wheel in Wheel::ALL {
        let (force, node) = (force_name(wheel), network.force_sensor(wheel));
        let name = format!("{force}_TPDO1");
        let code = FunctionCode::Tpdo(1, node);
        pdo_message(
            &mut out,
            Pdo { code, name: &name, layout: &FORCE_TPDO1, sender: &force, receiver: CONTROLLER, drive_units: None },
        );
        heartbeat(&mut out, node, &force);
    }
    let pose = network.pose_source();
    for (number, layout) in [(1, &POSE_TPDO1), (2, &POSE_TPDO2)] {
        let name = format!("POSE_TPDO{number}");
        let code = FunctionCode::Tpdo(number, pose);
        pdo_message(&mut out, Pdo { code, name: &name, layout, sender: POSE, receiver: CONTROLLER, drive_units: None });
    }
    heartbeat(&mut out, pose, POSE);
    if let Some(gyro) = network.gyro() {
        let code = FunctionCode::Tpdo(1, gyro);
        pdo_message(
            &mut out,
            Pdo {
                code,
                name: "GYRO_TPDO1",
                layout: &GYRO_TPDO1,
                sender: GYRO,
                receiver: CONTROLLER,
                drive_units: None,
            },
        );
        heartbeat(&mut out, gyro, GYRO);
    }
    heartbeat(&mut out, network.controller(), CONTROLLER);
    out
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    const CHECKED_IN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/cmor-robot.dbc");

    #[test]
    fn checked_in_dbc_is_what_the_pdo_map_generates() {
        let generated = robot_dbc(&RobotNetwork::default());
        if std::env::var_os("CMOR_BLESS").is_some() {
            std::fs::write(CHECKED_IN, &generated).unwrap();
        }
        let checked_in = std::fs::read_to_string(Path::new(CHECKED_IN)).unwrap_or_default();
        assert!(checked_in == generated, "docs/cmor-robot.dbc is stale: CMOR_BLESS=1 cargo test -p cmor-protocol dbc");
    }

    #[test]
    fn units_become_si_factors() {
        assert_eq!(factor_and_unit("0.001 rad/s"), (0.001, "rad/s".into()));
        assert_eq!(factor_and_unit("1 urad"), (1e-6, "rad".into()));
        assert_eq!(factor_and_unit("1 urad/s"), (1e-6, "rad/s".into()));
        assert_eq!(factor_and_unit("0.1 ms"), (0.1 * 1e-3, "s".into()));
        assert_eq!(factor_and_unit(""), (1.0, String::new()));
    }

    #[test]
    fn every_pdo_of_every_node_is_a_message() {
        let network = RobotNetwork::default();
        let dbc = robot_dbc(&network);
        for wheel in Wheel::ALL {
            let node = network.drive(wheel);
            for (code, what) in [
                (FunctionCode::Rpdo(1, node), "RPDO1"),
                (FunctionCode::Tpdo(1, node), "TPDO1"),
                (FunctionCode::Tpdo(2, node), "TPDO2"),
            ] {
                assert!(dbc.contains(&format!("BO_ {} {}_{what}:", code.cob_id(), drive_name(wheel))), "{what}");
            }
        }
        assert!(dbc.contains(" SG_ velocity_actual : 16|32@1- (0.001,0)"));
    }
}
