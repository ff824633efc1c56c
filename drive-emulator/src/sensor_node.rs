//! The CANopen side of a sensor node (force sensor, pose source, gyro): NMT slave, boot-up,
//! heartbeat producer configured through 0x1017, and the SDO server for its object dictionary
//! ([`cmor_protocol::sensor_dictionary`]): constants from the table, the mapped process values
//! as the node last sent them in its TPDOs.

use std::collections::VecDeque;
use std::time::Duration;

use cmor_protocol::Frame;
use cmor_protocol::cia301::NodeId;
use cmor_protocol::cia301::heartbeat::{HeartbeatFrame, PRODUCER_TIME_INDEX};
use cmor_protocol::cia301::nmt::{NmtCommand, NmtState};
use cmor_protocol::cia301::pdo::PdoLayout;
use cmor_protocol::cia301::sdo::{ObjectAddress, SdoRequest, SdoResponse, abort};
use cmor_protocol::cia301::sdo_server::{SdoServer, SdoTransfer};
use cmor_protocol::dictionary::{Access, DefaultValue, Entry, Object};
use cmor_protocol::robot::{FORCE_TPDO1, GYRO_TPDO1, POSE_TPDO1, POSE_TPDO2};
use cmor_protocol::sensor_dictionary::{force_sensor_objects, gyro_objects, pose_source_objects};

/// The most TPDOs a sensor node sends.
const MAX_TPDOS: usize = 2;

#[derive(Debug, Clone)]
pub struct SensorNode {
    node: NodeId,
    nmt: NmtState,
    producer_time_ms: u16,
    next_heartbeat: Duration,
    boot_sent: bool,
    entries: Vec<Entry>,
    tpdo_layouts: &'static [PdoLayout],
    /// Each TPDO as last sent: where SDO reads of the mapped process values come from.
    last_tpdos: [Option<Frame>; MAX_TPDOS],
    /// The SDO transfer in progress (a sensor node has no long values, but numbers may come
    /// by segmented or block download).
    sdo: SdoTransfer,
}

static FORCE_TPDOS: [PdoLayout; 1] = [FORCE_TPDO1];
static POSE_TPDOS: [PdoLayout; 2] = [POSE_TPDO1, POSE_TPDO2];
static GYRO_TPDOS: [PdoLayout; 1] = [GYRO_TPDO1];

impl SensorNode {
    /// A wheel's force-sensor node, sending its TPDO every `syncs_per_sample`-th SYNC.
    pub fn force_sensor(node: NodeId, syncs_per_sample: u32) -> Self {
        Self::new(node, force_sensor_objects(syncs_per_sample), &FORCE_TPDOS)
    }

    pub fn pose_source(node: NodeId) -> Self {
        Self::new(node, pose_source_objects(), &POSE_TPDOS)
    }

    /// The yaw-rate gyro's node, sending its TPDO every SYNC.
    pub fn gyro(node: NodeId) -> Self {
        Self::new(node, gyro_objects(), &GYRO_TPDOS)
    }

    fn new(node: NodeId, objects: Vec<Object>, tpdo_layouts: &'static [PdoLayout]) -> Self {
        Self {
            node,
            nmt: NmtState::Initialising,
            producer_time_ms: 0,
            next_heartbeat: Duration::ZERO,
            boot_sent: false,
            entries: objects.into_iter().flat_map(|o| o.entries).collect(),
            tpdo_layouts,
            last_tpdos: [None; MAX_TPDOS],
            sdo: SdoTransfer::default(),
        }
    }

    /// Queue TPDO `number` (1-based), remembering it for SDO reads of what it maps.
    pub fn send_tpdo(&mut self, number: usize, frame: Frame, out: &mut VecDeque<Frame>) {
        if let Some(slot) = number.checked_sub(1).and_then(|i| self.last_tpdos.get_mut(i)) {
            *slot = Some(frame);
        }
        out.push_back(frame);
    }

    pub fn node(&self) -> NodeId {
        self.node
    }

    pub fn is_operational(&self) -> bool {
        self.nmt.pdo_allowed()
    }

    /// `muted`: the node has gone silent (a fault): no heartbeat, and the emulator sends no PDO.
    pub fn tick(&mut self, now: Duration, muted: bool, out: &mut VecDeque<Frame>) {
        if !self.boot_sent {
            out.push_back(HeartbeatFrame { node: self.node, state: NmtState::Initialising }.encode());
            self.boot_sent = true;
            self.nmt = NmtState::PreOperational;
        }
        if self.producer_time_ms > 0 && now >= self.next_heartbeat && !muted {
            out.push_back(HeartbeatFrame { node: self.node, state: self.nmt }.encode());
            self.next_heartbeat = now + Duration::from_millis(u64::from(self.producer_time_ms));
        }
    }

    pub fn on_nmt(&mut self, command: NmtCommand) {
        self.nmt = self.nmt.after(command);
        if self.nmt == NmtState::Initialising {
            self.boot_sent = false;
            self.producer_time_ms = 0;
        }
    }

    pub fn on_sdo(&mut self, request: SdoRequest) -> Vec<SdoResponse> {
        self.serve(request)
    }

    fn entry(&self, address: ObjectAddress) -> Result<Entry, u32> {
        let mut object = self.entries.iter().filter(|e| e.index == address.index).peekable();
        if object.peek().is_none() {
            return Err(abort::OBJECT_DOES_NOT_EXIST);
        }
        object.find(|e| e.sub == address.sub).copied().ok_or(abort::SUB_INDEX_DOES_NOT_EXIST)
    }

    /// A mapped object's value as the node last sent it; `None` before its first TPDO.
    fn last_sent(&self, address: ObjectAddress) -> Option<u32> {
        self.tpdo_layouts.iter().zip(&self.last_tpdos).find_map(|(layout, frame)| {
            let position = layout.objects.iter().position(|o| o.address == address)?;
            let values = layout.unpack(frame.as_ref()?).ok()?;
            Some(values[position] as u32)
        })
    }
}

impl SdoServer for SensorNode {
    fn write(&mut self, address: ObjectAddress, value: u32, len: u8) -> Result<(), u32> {
        let entry = self.entry(address)?;
        if !matches!(entry.access, Access::Rw | Access::Rww) {
            return Err(abort::READ_ONLY);
        }
        if len != entry.data_type.bytes() {
            return Err(abort::LENGTH_MISMATCH);
        }
        // The one writable object of a sensor node.
        debug_assert_eq!((address.index, address.sub), (PRODUCER_TIME_INDEX, 0));
        self.producer_time_ms = value as u16;
        Ok(())
    }

    fn read(&self, address: ObjectAddress) -> Result<(u32, u8), u32> {
        let entry = self.entry(address)?;
        let len = entry.data_type.bytes();
        let value = match ((address.index, address.sub), entry.default) {
            ((PRODUCER_TIME_INDEX, 0), _) => u32::from(self.producer_time_ms),
            // CiA 301 §7.5.2.2: no error is reported by the sensor nodes' error register.
            ((0x1001, 0), _) => 0,
            (_, DefaultValue::Live) => self.last_sent(address).unwrap_or(0),
            (_, default) => default.for_node(self.node.get()).unwrap_or(0),
        };
        // Signed values travel as their two's complement in `len` bytes.
        let mask = if len >= 4 { u32::MAX } else { (1u32 << (8 * u32::from(len))) - 1 };
        Ok((value & mask, len))
    }

    fn transfer(&mut self) -> &mut SdoTransfer {
        &mut self.sdo
    }
}

#[cfg(test)]
mod tests {
    use cmor_protocol::robot::{MagnetForces, RobotMessage, Wheel};
    use cmor_protocol::sensor_dictionary::{FORCE_SENSOR_DEVICE_TYPE, force_sensor_objects};

    use super::*;

    fn upload(node: &mut SensorNode, index: u16, sub: u8) -> SdoResponse {
        node.on_sdo(SdoRequest::Upload { address: ObjectAddress { index, sub } }).pop().unwrap()
    }

    #[test]
    fn every_object_of_the_dictionary_is_served_with_its_width_and_constant_value() {
        let mut nodes = [
            (SensorNode::force_sensor(NodeId::from_const(0x14), 7), force_sensor_objects(7)),
            (SensorNode::pose_source(NodeId::from_const(0x21)), pose_source_objects()),
            (SensorNode::gyro(NodeId::from_const(0x22)), gyro_objects()),
        ];
        for (node, objects) in &mut nodes {
            let id = node.node().get();
            for entry in objects.iter().flat_map(|o| &o.entries) {
                let what = format!("node {id} {:04X}sub{} {}", entry.index, entry.sub, entry.name);
                match upload(node, entry.index, entry.sub) {
                    SdoResponse::Uploaded { value, len, .. } => {
                        assert_eq!(len, entry.data_type.bytes(), "{what}");
                        if entry.access == Access::Const {
                            assert_eq!(Some(value), entry.default.for_node(id), "{what}");
                        }
                    }
                    other => panic!("{what}: {other:?}"),
                }
                let address = ObjectAddress { index: entry.index, sub: entry.sub };
                let written = node
                    .on_sdo(SdoRequest::Download { address, value: 0, len: entry.data_type.bytes() })
                    .pop()
                    .unwrap();
                if matches!(entry.access, Access::Const | Access::Ro) {
                    assert!(
                        matches!(written, SdoResponse::Abort { code: abort::READ_ONLY, .. }),
                        "{what}: {written:?}"
                    );
                } else {
                    assert_eq!(written, SdoResponse::DownloadDone { address }, "{what}");
                }
            }
        }
        let (force, _) = &mut nodes[0];
        assert!(matches!(upload(force, 0x1000, 0), SdoResponse::Uploaded { value: FORCE_SENSOR_DEVICE_TYPE, .. }));
        assert!(matches!(upload(force, 0x1800, 2), SdoResponse::Uploaded { value: 7, .. }));
        assert!(matches!(upload(force, 0x1A00, 9), SdoResponse::Abort { code: abort::SUB_INDEX_DOES_NOT_EXIST, .. }));
        assert!(matches!(upload(force, 0x6041, 0), SdoResponse::Abort { code: abort::OBJECT_DOES_NOT_EXIST, .. }));
    }

    #[test]
    fn mapped_process_values_read_as_last_sent() {
        let wheel = Wheel::FrontRight;
        let network = cmor_protocol::network::RobotNetwork::default();
        let mut node = SensorNode::force_sensor(network.force_sensor(wheel), 10);
        assert!(matches!(upload(&mut node, 0x2100, 2), SdoResponse::Uploaded { value: 0, len: 2, .. }));
        let frame = network.encode(&RobotMessage::MagnetForces(MagnetForces {
            wheel,
            group_forces_n: [400.0, 401.5, 0.0],
            status: 3,
        }));
        let mut out = VecDeque::new();
        node.send_tpdo(1, frame, &mut out);
        assert_eq!(out.pop_front(), Some(frame));
        assert!(matches!(upload(&mut node, 0x2100, 1), SdoResponse::Uploaded { value: 4000, len: 2, .. }));
        assert!(matches!(upload(&mut node, 0x2100, 2), SdoResponse::Uploaded { value: 4015, len: 2, .. }));
        assert!(matches!(upload(&mut node, 0x2101, 0), SdoResponse::Uploaded { value: 3, len: 1, .. }));
    }

    #[test]
    fn a_negative_pose_reads_as_its_twos_complement() {
        let network = cmor_protocol::network::RobotNetwork::default();
        let mut node = SensorNode::pose_source(network.pose_source());
        let xy = network.encode(&RobotMessage::PoseXy(cmor_protocol::robot::PoseXy { x_m: -0.000_002, y_m: 1.0 }));
        node.send_tpdo(1, xy, &mut VecDeque::new());
        assert!(matches!(upload(&mut node, 0x2200, 1), SdoResponse::Uploaded { value: 0xFFFF_FFFE, len: 4, .. }));
        assert!(matches!(upload(&mut node, 0x2200, 2), SdoResponse::Uploaded { value: 1_000_000, len: 4, .. }));
    }
}
