//! The DCF of every node a run configured, into the run's folder (`dcf/node-0xNN.dcf`): the
//! emulated hardware's EDS (its drive profile's, the sensors') with the values the controller's
//! start-up wrote — the record of what each device was told, as CANopen tools load it.

use std::collections::BTreeMap;
use std::path::Path;

use cmor_protocol::cia301::NodeId;
use cmor_protocol::cia301::sdo::ObjectAddress;
use cmor_protocol::dcf::ParameterValue;
use cmor_protocol::eds::{drive_eds, force_sensor_eds, gyro_eds, pose_source_eds};
use cmor_protocol::network::Role;
use cmor_scenario::ScenarioVariant;

/// The folder under a run's where the DCFs go.
pub const DCF_DIR: &str = "dcf";

/// The EDS of the emulated node of `role` on `scenario`'s robot (the file a bench would be
/// given with the device), and the node's name; `None` for the controller.
pub fn eds_of(scenario: &cmor_scenario::Scenario, role: Role) -> Option<(String, String)> {
    Some(match role {
        Role::Drive(wheel) => (drive_eds(scenario.hardware.drive_profile), format!("drive_{}", wheel.name())),
        Role::ForceSensor(wheel) => (force_sensor_eds(), format!("force_sensor_{}", wheel.name())),
        Role::PoseSource => (pose_source_eds(), "pose_source".to_string()),
        Role::Gyro => (gyro_eds(), "gyro".to_string()),
        Role::Controller => return None,
    })
}

/// Every node's entry names from its EDS ([`eds_of`]), for the controller's messages.
pub fn object_names(
    scenario: &cmor_scenario::Scenario,
    network: &cmor_protocol::network::RobotNetwork,
) -> BTreeMap<NodeId, cmor_protocol::eds_names::ObjectNames> {
    network
        .ids()
        .all()
        .filter_map(|(node, role)| {
            eds_of(scenario, role).map(|(eds, _)| (node, cmor_protocol::eds_names::ObjectNames::from_eds(&eds)))
        })
        .collect()
}

/// Write one DCF per configured node; returns how many. A value the EDS has no section for is
/// an error naming the node and object.
pub fn write_dcfs(
    run_dir: &Path,
    variant: &ScenarioVariant,
    configured: &[(NodeId, ObjectAddress, ParameterValue)],
) -> anyhow::Result<usize> {
    if configured.is_empty() {
        return Ok(0);
    }
    let scenario = &variant.scenario;
    let network = scenario.controller_config().robot_network()?;
    let bitrate_kbps = scenario.bus.bitrate_bps / 1000;
    let mut per_node: BTreeMap<NodeId, Vec<(ObjectAddress, ParameterValue)>> = BTreeMap::new();
    for (node, address, value) in configured {
        per_node.entry(*node).or_default().push((*address, value.clone()));
    }
    let dir = run_dir.join(DCF_DIR);
    std::fs::create_dir_all(&dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    let mut written = 0;
    for (node, values) in per_node {
        let Some((eds, name)) = network.role(node).and_then(|role| eds_of(scenario, role)) else { continue };
        let text = cmor_protocol::dcf::dcf(&eds, node, &name, bitrate_kbps, &values)
            .map_err(|e| anyhow::anyhow!("node {node}: {e}"))?;
        let path = dir.join(format!("node-0x{:02X}.dcf", node.get()));
        std::fs::write(&path, text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        written += 1;
    }
    Ok(written)
}
