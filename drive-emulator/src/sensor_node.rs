//! The CANopen side of a sensor node (force sensor, pose source): NMT slave, boot-up,
//! heartbeat producer configured through 0x1017, and the SDO server for that object.

use std::collections::VecDeque;
use std::time::Duration;

use cmor_protocol::Frame;
use cmor_protocol::cia301::NodeId;
use cmor_protocol::cia301::heartbeat::{HeartbeatFrame, PRODUCER_TIME_INDEX};
use cmor_protocol::cia301::nmt::{NmtCommand, NmtState};
use cmor_protocol::cia301::sdo::{SdoRequest, SdoResponse, abort};
use cmor_protocol::robot::RobotMessage;

/// Device type (0x1000) reported by the sensor nodes: generic I/O (CiA 401 class).
const DEVICE_TYPE: u32 = 0x0000_0191;

#[derive(Debug, Clone)]
pub struct SensorNode {
    node: NodeId,
    nmt: NmtState,
    producer_time_ms: u16,
    next_heartbeat: Duration,
    boot_sent: bool,
}

impl SensorNode {
    pub fn new(node: NodeId) -> Self {
        Self {
            node,
            nmt: NmtState::Initialising,
            producer_time_ms: 0,
            next_heartbeat: Duration::ZERO,
            boot_sent: false,
        }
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
            out.push_back(
                RobotMessage::Heartbeat(HeartbeatFrame { node: self.node, state: NmtState::Initialising }).encode(),
            );
            self.boot_sent = true;
            self.nmt = NmtState::PreOperational;
        }
        if self.producer_time_ms > 0 && now >= self.next_heartbeat && !muted {
            out.push_back(RobotMessage::Heartbeat(HeartbeatFrame { node: self.node, state: self.nmt }).encode());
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

    pub fn on_sdo(&mut self, request: SdoRequest) -> SdoResponse {
        match request {
            SdoRequest::Download { address, value, len } => {
                if (address.index, address.sub) != (PRODUCER_TIME_INDEX, 0) {
                    SdoResponse::Abort { address, code: abort::OBJECT_DOES_NOT_EXIST }
                } else if len != 2 {
                    SdoResponse::Abort { address, code: abort::LENGTH_MISMATCH }
                } else {
                    self.producer_time_ms = value as u16;
                    SdoResponse::DownloadDone { address }
                }
            }
            SdoRequest::Upload { address } => match (address.index, address.sub) {
                (0x1000, 0) => SdoResponse::Uploaded { address, value: DEVICE_TYPE, len: 4 },
                (PRODUCER_TIME_INDEX, 0) => {
                    SdoResponse::Uploaded { address, value: u32::from(self.producer_time_ms), len: 2 }
                }
                _ => SdoResponse::Abort { address, code: abort::OBJECT_DOES_NOT_EXIST },
            },
            SdoRequest::Abort { address, .. } => SdoResponse::Abort { address, code: abort::COMMAND_SPECIFIER_INVALID },
        }
    }
}
