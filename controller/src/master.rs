//! The CANopen master's side of start-up and supervision: configuring each node by expedited
//! SDO while it is pre-operational, then driving each CiA 402 drive through its enable
//! sequence from the statusword it reports.

use std::collections::VecDeque;
use std::time::Duration;

use cmor_protocol::Frame;
use cmor_protocol::cia301::NodeId;
use cmor_protocol::cia301::heartbeat::{CONSUMER_TIME_INDEX, ConsumerEntry, PRODUCER_TIME_INDEX};
use cmor_protocol::cia301::sdo::{ObjectAddress, SdoRequest, SdoResponse};
use cmor_protocol::cia402::{
    AbortConnectionOption, Command, Controlword, ModeOfOperation, QuickStopOption, State, Statusword, objects,
};
use cmor_protocol::robot::{CONTROLLER_NODE, POSE_SOURCE_NODE, RobotMessage, Wheel};

use crate::config::NetworkConfig;

/// Why start-up could not complete: the node and object (`index`:`sub`) whose write failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[allow(missing_docs)]
pub enum ConfigurationFailure {
    /// The node answered with an SDO abort (CiA 301 table 22 code).
    Rejected { node: u8, index: u16, sub: u8, abort_code: u32 },
    /// The node did not answer within the SDO timeout.
    Timeout { node: u8, index: u16, sub: u8 },
}

impl std::fmt::Display for ConfigurationFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Self::Rejected { node, index, sub, abort_code } => {
                write!(
                    f,
                    "node 0x{node:02X} rejected SDO write to 0x{index:04X}:{sub:02X} with abort code 0x{abort_code:08X}"
                )
            }
            Self::Timeout { node, index, sub } => {
                write!(f, "node 0x{node:02X} did not answer SDO write to 0x{index:04X}:{sub:02X}")
            }
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct SdoWrite {
    address: ObjectAddress,
    value: u32,
    len: u8,
}

#[derive(Debug, Clone)]
struct NodePlan {
    node: NodeId,
    writes: Vec<SdoWrite>,
    next: usize,
    sent_at: Option<Duration>,
}

/// Quick-stop option configured into every drive: ramp down on the quick-stop deceleration and
/// stay in quick stop active, holding zero speed. Option 2 would end in switch on disabled, with
/// the motors unpowered: on a wall the robot must keep holding.
pub const QUICK_STOP_OPTION: QuickStopOption = QuickStopOption::RampThenStay { quick_ramp: true };

/// Abort connection option configured into every drive: a drive that loses its master (its
/// heartbeat expires, or NMT takes the drive out of operational) quick-stops by itself.
pub const ABORT_CONNECTION_OPTION: AbortConnectionOption = AbortConnectionOption::QuickStop;

/// Configures every node by SDO, one outstanding request per node, all nodes in parallel.
#[derive(Debug, Clone)]
pub struct ConfigurationClient {
    plans: Vec<NodePlan>,
    timeout: Duration,
}

impl ConfigurationClient {
    /// Start-up of the network `network` describes, from its first step.
    pub fn new(network: &NetworkConfig) -> Self {
        let write = |index, sub, value, len| SdoWrite { address: ObjectAddress { index, sub }, value, len };
        let heartbeat = write(PRODUCER_TIME_INDEX, 0, u32::from(network.heartbeat_period_ms), 2);
        let mut plans: Vec<NodePlan> = Wheel::ALL
            .iter()
            .map(|wheel| NodePlan {
                node: wheel.drive_node(),
                writes: vec![
                    write(objects::MODES_OF_OPERATION, 0, u32::from(ModeOfOperation::CSV_CODE as u8), 1),
                    write(objects::QUICK_STOP_OPTION_CODE, 0, u32::from(QUICK_STOP_OPTION.code() as u16), 2),
                    write(
                        objects::ABORT_CONNECTION_OPTION_CODE,
                        0,
                        u32::from(ABORT_CONNECTION_OPTION.code() as u16),
                        2,
                    ),
                    write(
                        objects::QUICK_STOP_DECELERATION,
                        0,
                        (network.quick_stop_decel_rad_s2 * 1000.0).round() as u32,
                        4,
                    ),
                    heartbeat,
                    write(
                        CONSUMER_TIME_INDEX,
                        1,
                        ConsumerEntry { producer: CONTROLLER_NODE, time_ms: network.heartbeat_timeout_ms }.to_u32(),
                        4,
                    ),
                ],
                next: 0,
                sent_at: None,
            })
            .collect();
        for node in Wheel::ALL.iter().map(|w| w.force_sensor_node()).chain([POSE_SOURCE_NODE]) {
            plans.push(NodePlan { node, writes: vec![heartbeat], next: 0, sent_at: None });
        }
        Self { plans, timeout: Duration::from_millis(u64::from(network.sdo_timeout_ms)) }
    }

    /// Whether start-up writes this object of this node.
    pub fn configures(&self, node: NodeId, address: ObjectAddress) -> bool {
        self.plans.iter().any(|plan| plan.node == node && plan.writes.iter().any(|w| w.address == address))
    }

    /// Whether every node is configured.
    pub fn is_done(&self) -> bool {
        self.plans.iter().all(|plan| plan.next >= plan.writes.len())
    }

    /// Send what is due; fail on a timed-out request.
    pub fn poll(&mut self, now: Duration, out: &mut VecDeque<Frame>) -> Result<(), ConfigurationFailure> {
        for plan in &mut self.plans {
            let Some(write) = plan.writes.get(plan.next) else {
                continue;
            };
            match plan.sent_at {
                None => {
                    let request = SdoRequest::Download { address: write.address, value: write.value, len: write.len };
                    out.push_back(RobotMessage::SdoRequest { server: plan.node, request }.encode());
                    plan.sent_at = Some(now);
                }
                Some(sent) if now > sent + self.timeout => {
                    return Err(ConfigurationFailure::Timeout {
                        node: plan.node.get(),
                        index: write.address.index,
                        sub: write.address.sub,
                    });
                }
                Some(_) => {}
            }
        }
        Ok(())
    }

    /// A response from `server`; the next write of that node is sent at once.
    pub fn on_response(
        &mut self,
        server: NodeId,
        response: SdoResponse,
        now: Duration,
        out: &mut VecDeque<Frame>,
    ) -> Result<(), ConfigurationFailure> {
        let Some(plan) = self.plans.iter_mut().find(|plan| plan.node == server) else {
            return Ok(());
        };
        let Some(write) = plan.writes.get(plan.next) else {
            return Ok(());
        };
        if response.address() != write.address || plan.sent_at.is_none() {
            return Ok(());
        }
        match response {
            SdoResponse::DownloadDone { .. } => {
                plan.next += 1;
                plan.sent_at = None;
                self.poll(now, out)
            }
            SdoResponse::Abort { code, .. } => Err(ConfigurationFailure::Rejected {
                node: server.get(),
                index: write.address.index,
                sub: write.address.sub,
                abort_code: code,
            }),
            SdoResponse::Uploaded { .. } => Ok(()),
        }
    }
}

/// How often a faulted drive is reset during enabling before start-up gives up.
pub const MAX_FAULT_RESETS: u32 = 3;

/// What the master knows of one drive, from its TPDOs.
#[derive(Debug, Clone, Copy, Default)]
pub struct DriveView {
    /// The last statusword.
    pub statusword: Option<Statusword>,
    /// The last velocity actual.
    pub velocity_rad_s: f64,
    /// The last position actual (µrad, wraps).
    pub position_urad: Option<i32>,
    /// Set when a new position arrived since the odometry last used one.
    pub position_fresh: bool,
    /// Fault resets tried during enabling.
    pub fault_resets: u32,
    last_controlword: Controlword,
}

impl DriveView {
    /// The CiA 402 state its statusword says; `None` before one arrived.
    pub fn state(&self) -> Option<State> {
        self.statusword.and_then(Statusword::state)
    }

    /// The controlword that moves the drive one step towards operation enabled (CiA 402
    /// transitions 2, 3, 4; 15 for a fault, as a rising edge of bit 7 after a low word).
    pub fn enabling_controlword(&mut self) -> Controlword {
        let word = match self.state() {
            Some(State::SwitchOnDisabled) | None => Controlword::for_command(Command::Shutdown),
            Some(State::ReadyToSwitchOn) => Controlword::for_command(Command::SwitchOn),
            Some(State::SwitchedOn | State::OperationEnabled) => Controlword::for_command(Command::EnableOperation),
            Some(State::Fault) if self.last_controlword.fault_reset() => {
                Controlword::for_command(Command::DisableVoltage)
            }
            Some(State::Fault) if self.fault_resets < MAX_FAULT_RESETS => {
                self.fault_resets += 1;
                Controlword::for_command(Command::FaultReset)
            }
            Some(State::Fault | State::FaultReactionActive | State::QuickStopActive | State::NotReadyToSwitchOn) => {
                Controlword::for_command(Command::DisableVoltage)
            }
        };
        self.last_controlword = word;
        word
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn configuration_writes_every_node_and_finishes_on_acknowledgements() {
        let mut client = ConfigurationClient::new(&NetworkConfig::default());
        let mut out = VecDeque::new();
        client.poll(Duration::ZERO, &mut out).unwrap();
        // One outstanding request for each of the 9 nodes.
        assert_eq!(out.len(), 9);
        let mut rounds = 0;
        while !client.is_done() {
            rounds += 1;
            let requests: Vec<Frame> = out.drain(..).collect();
            for frame in requests {
                let RobotMessage::SdoRequest { server, request: SdoRequest::Download { address, .. } } =
                    RobotMessage::decode(&frame).unwrap()
                else {
                    panic!("{frame}")
                };
                client.on_response(server, SdoResponse::DownloadDone { address }, Duration::ZERO, &mut out).unwrap();
            }
        }
        assert_eq!(rounds, 6, "six objects per drive");
    }

    #[test]
    fn an_abort_names_the_node_and_object() {
        let mut client = ConfigurationClient::new(&NetworkConfig::default());
        let mut out = VecDeque::new();
        client.poll(Duration::ZERO, &mut out).unwrap();
        let address = ObjectAddress { index: objects::MODES_OF_OPERATION, sub: 0 };
        let failure = client
            .on_response(
                Wheel::RearRight.drive_node(),
                SdoResponse::Abort { address, code: 0x0609_0030 },
                Duration::ZERO,
                &mut out,
            )
            .unwrap_err();
        assert_eq!(failure, ConfigurationFailure::Rejected { node: 3, index: 0x6060, sub: 0, abort_code: 0x0609_0030 });
        assert!(failure.to_string().contains("node 0x03"));
    }

    #[test]
    fn a_silent_node_times_out() {
        let mut client = ConfigurationClient::new(&NetworkConfig::default());
        let mut out = VecDeque::new();
        client.poll(Duration::ZERO, &mut out).unwrap();
        assert!(client.poll(Duration::from_millis(100), &mut out).is_ok());
        assert!(matches!(
            client.poll(Duration::from_millis(101), &mut out),
            Err(ConfigurationFailure::Timeout { node: 1, .. })
        ));
    }

    #[test]
    fn enabling_walks_the_state_machine_and_resets_faults_with_an_edge() {
        let mut view = DriveView::default();
        let mut state = State::SwitchOnDisabled;
        for _ in 0..3 {
            view.statusword = Some(Statusword::new(state, 0));
            let word = view.enabling_controlword();
            state = state.on_command(word.command(), QUICK_STOP_OPTION);
        }
        assert_eq!(state, State::OperationEnabled);
        view.statusword = Some(Statusword::new(State::Fault, 0));
        let words: Vec<u16> = (0..4).map(|_| view.enabling_controlword().0).collect();
        assert_eq!(words, [0x0080, 0x0000, 0x0080, 0x0000]);
    }
}
