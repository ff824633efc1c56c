//! The controller on CANopen: the master of the robot's bus over the fieldbus-independent
//! core (`core.rs`), one sans-IO state machine. `tick(now)` runs one control cycle and queues its frames (RPDOs,
//! then SYNC); `handle(frame, now)` takes what the network sent; `poll_transmit()` yields
//! frames to put on the bus.
//!
//! Cycle timing: the TPDOs answering the SYNC of cycle k arrive during cycle k; tick k+1 uses
//! them, carries the estimate forward from that SYNC to now with the measured wheel speeds,
//! computes the command, and sends it before its own SYNC, at which the drives apply it.

use std::collections::VecDeque;
use std::time::Duration;

use cmor_protocol::cia301::heartbeat::{ConsumerEntry, HeartbeatFrame, HeartbeatMonitor};
use cmor_protocol::cia301::nmt::{NmtCommand, NmtFrame, NmtState, NmtTarget};
use cmor_protocol::cia301::sdo::{ObjectAddress, SdoRequest};
use cmor_protocol::cia301::sdo_block::BlockSegment;
use cmor_protocol::cia301::sync::{SyncCounter, SyncFrame};
use cmor_protocol::cia301::{FunctionCode, NodeId};
use cmor_protocol::cia402::{Command, Controlword, objects};
use cmor_protocol::eds_names::ObjectNames;
use cmor_protocol::network::{RobotNetwork, Role};
use cmor_protocol::robot::{DriveCommand, PoseXy, RobotMessage, Wheel};
use cmor_protocol::{DecodeError, Frame};

use crate::config::ControllerConfig;
use crate::core::{ControlCore, ControllerCounters, DeviceIds, DriveOutput, Phase, Telemetry};
use crate::master::{ConfigurationClient, ConfigurationFailure};
use crate::pose::Pose;
use crate::stop_reason::ReportedState;
pub use crate::stop_reason::StopReason;
use crate::supervisor::{ForeignFramePolicy, ForeignService};
use cmor_config_file::ConfigError;

/// The controller on CANopen: the master of the robot's bus beneath the fieldbus-independent
/// core (estimator, law, supervisor), driven by `tick(now)`, `handle(frame, now)` and
/// `poll_transmit()`.
#[derive(Debug)]
pub struct Controller {
    core: ControlCore,
    /// The wire: node ids by role, the drives' units.
    network: RobotNetwork,
    heartbeat_period: Duration,
    out: VecDeque<Frame>,
    configuration: ConfigurationClient,
    monitors: Vec<HeartbeatMonitor>,
    next_heartbeat_at: Duration,
    sync_counter: Option<SyncCounter>,
    last_sync_at: Option<Duration>,
    pending_xy: Option<PoseXy>,
    /// Per drive: the last state its heartbeat reported (boot-ups included).
    reported_states: [Option<NmtState>; 4],
    /// Per drive, in safe stop: when it may be sent NMT start and the SDO quick stop again.
    next_recovery_at: [Duration; 4],
    /// The foreign services seen so far, a bit each (each is logged once).
    foreign_services_seen: u8,
    /// Each node's entry names from its EDS, where the controller was given one.
    object_names: std::collections::BTreeMap<NodeId, ObjectNames>,
}

impl Controller {
    /// A controller for `config`, before start-up; the error names the key that cannot be used.
    pub fn new(config: ControllerConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        let network = config.robot_network()?;
        let timeout_ms = config.network.heartbeat_timeout_ms;
        let monitors = monitored_nodes(&network)
            .into_iter()
            .map(|producer| HeartbeatMonitor::new(ConsumerEntry { producer, time_ms: timeout_ms }))
            .collect();
        let ids = DeviceIds { drives: network.ids().drives, force_sensors: network.ids().force_sensors };
        Ok(Self {
            core: ControlCore::new(config.clone(), ids, network.drive_units().position_counts_per_rad),
            heartbeat_period: Duration::from_millis(u64::from(config.network.heartbeat_period_ms)),
            out: VecDeque::new(),
            configuration: ConfigurationClient::new(&config.network, &network),
            network,
            monitors,
            next_heartbeat_at: Duration::ZERO,
            sync_counter: SyncCounter::new(config.network.sync_counter_overflow),
            last_sync_at: None,
            pending_xy: None,
            reported_states: [None; 4],
            next_recovery_at: [Duration::ZERO; 4],
            foreign_services_seen: 0,
            object_names: std::collections::BTreeMap::new(),
        })
    }

    /// Name the nodes' objects as their EDS files do (in messages: a rejected SDO names the
    /// object as the vendor's file does).
    pub fn set_object_names(&mut self, names: std::collections::BTreeMap<NodeId, ObjectNames>) {
        self.object_names = names;
    }

    /// Why the robot stopped, in words; a configuration failure names the object as the
    /// node's EDS does, where it was given ([`set_object_names`](Self::set_object_names)).
    pub fn describe_stop(&self, reason: StopReason) -> String {
        match reason {
            StopReason::ConfigurationFailed(failure) => {
                let (node, _) = failure.node_and_object();
                let names = NodeId::new(node).and_then(|node| self.object_names.get(&node));
                format!("configuration failed: {}", failure.describe(names))
            }
            other => other.to_string(),
        }
    }

    /// Start-up failed: the robot stops, and the log says why in the EDS's words.
    fn configuration_failed(&mut self, failure: ConfigurationFailure) {
        let reason = StopReason::ConfigurationFailed(failure);
        tracing::error!("{}", self.describe_stop(reason));
        self.core.safe_stop(reason);
    }

    /// Where start-up and tracking are.
    pub fn phase(&self) -> Phase {
        self.core.phase()
    }

    /// The last cycle's state.
    pub fn telemetry(&self) -> &Telemetry {
        self.core.telemetry()
    }

    /// The run's counters so far.
    pub fn counters(&self) -> ControllerCounters {
        self.core.counters()
    }

    /// What start-up wrote to each node and the node confirmed, in order: node, object, value.
    pub fn configuration_written(&self) -> &[(NodeId, ObjectAddress, cmor_protocol::dcf::ParameterValue)] {
        self.configuration.written()
    }

    /// Each drive's name as it gave it at start-up (0x1008), where it has one.
    pub fn device_names(&self) -> &[(NodeId, String)] {
        self.configuration.device_names()
    }

    /// The wire: node ids by role, the drives' units.
    pub fn network(&self) -> &RobotNetwork {
        &self.network
    }

    /// The next frame to send.
    pub fn poll_transmit(&mut self) -> Option<Frame> {
        self.out.pop_front()
    }

    /// Stop as on any fault: quick stop commanded to every drive from the next tick on.
    pub fn request_stop(&mut self) {
        self.core.safe_stop(StopReason::Requested);
    }

    /// One control cycle at `now`: the core's cycle between the master's own work (heartbeat
    /// consumers, start-up, then the drive RPDOs, SYNC and the master's heartbeat).
    pub fn tick(&mut self, now: Duration) {
        // The positions the drives sent answer the last SYNC: they were sampled then.
        self.core.begin_cycle(now, self.last_sync_at);
        if self.core.phase() != Phase::Configuring {
            let lost = self.monitors.iter_mut().find_map(|m| m.poll_expiry(now).then(|| m.producer()));
            if let Some(node) = lost {
                self.core.safe_stop(StopReason::HeartbeatLost { node: node.get() });
            }
        }
        if self.core.phase() == Phase::Configuring {
            match self.configuration.poll(now, &mut self.out) {
                Err(failure) => self.configuration_failed(failure),
                Ok(()) if self.configuration.is_done() => {
                    self.out
                        .push_back(NmtFrame { command: NmtCommand::StartRemoteNode, target: NmtTarget::All }.encode());
                    self.core.start_enabling(now);
                }
                Ok(()) => {}
            }
        }
        // Before the first SYNC no drive is operational: a stop has nothing to command yet.
        for output in self.core.run_cycle(now, self.last_sync_at.is_some()) {
            let DriveOutput { wheel, controlword, target_velocity_rad_s } = output;
            let command = RobotMessage::DriveCommand(DriveCommand { wheel, controlword, target_velocity_rad_s });
            self.out.push_back(self.network.encode(&command));
        }
        let phase = self.core.phase();
        if matches!(phase, Phase::SafeStop { .. }) && self.last_sync_at.is_some() {
            self.reach_drives_off_operational(now);
        }
        if phase != Phase::Configuring
            && !matches!(phase, Phase::SafeStop { reason: StopReason::ConfigurationFailed(_) })
        {
            let counter = self.sync_counter.as_mut().map(SyncCounter::advance);
            self.out.push_back(SyncFrame { counter }.encode());
            self.last_sync_at = Some(now);
        }
        if now >= self.next_heartbeat_at {
            let state = if phase == Phase::Configuring { NmtState::PreOperational } else { NmtState::Operational };
            self.out.push_back(HeartbeatFrame { node: self.network.controller(), state }.encode());
            self.next_heartbeat_at = now + self.heartbeat_period;
        }
    }

    /// In safe stop: a drive its heartbeat reports pre-operational or stopped ignores RPDOs.
    /// Start it again by NMT and, where SDO works (pre-operational), write the quick-stop
    /// controlword; once per heartbeat period until it reports operational.
    fn reach_drives_off_operational(&mut self, now: Duration) {
        for wheel in Wheel::ALL {
            let i = wheel.index();
            let Some(state) = self.reported_states[i].and_then(ReportedState::of) else { continue };
            if now < self.next_recovery_at[i] {
                continue;
            }
            self.next_recovery_at[i] = now + self.heartbeat_period;
            let node = self.network.drive(wheel);
            tracing::warn!(node = node.get(), state = state.name(), "safe stop: restarting the drive to stop it");
            self.out
                .push_back(NmtFrame { command: NmtCommand::StartRemoteNode, target: NmtTarget::Node(node) }.encode());
            if state == ReportedState::PreOperational {
                let request = SdoRequest::Download {
                    address: ObjectAddress { index: objects::CONTROLWORD, sub: 0 },
                    value: u32::from(Controlword::for_command(Command::QuickStop).0),
                    len: 2,
                };
                self.out.push_back(request.encode(node));
            }
        }
    }

    /// A frame of a service only this controller may use on its bus.
    fn on_foreign_frame(&mut self, service: ForeignService, cob_id: u16) {
        self.core.counters_mut().foreign_frames += 1;
        let policy = self.core.supervisor_config().foreign_masters.for_service(service);
        // The first of each service is logged; a storm of them is counted.
        let bit = 1 << service as u8;
        if self.foreign_services_seen & bit == 0 {
            self.foreign_services_seen |= bit;
            tracing::warn!(service = service.name(), cob_id, ?policy, "frame of another master");
        }
        match policy {
            ForeignFramePolicy::Warn => {}
            ForeignFramePolicy::Degrade => {
                self.core.degrade_for_good(format!("another master on the bus: {} (0x{cob_id:03X})", service.name()))
            }
            ForeignFramePolicy::SafeStop => self.core.safe_stop(StopReason::ForeignMaster { service, cob_id }),
        }
    }

    /// Take one received frame. Undecodable frames are counted and returned as errors;
    /// frames the controller has no use for are ignored.
    pub fn handle(&mut self, frame: &Frame, now: Duration) -> Result<(), DecodeError> {
        if let Some(server) = self.block_upload_from(frame) {
            // A block upload's segment has no command specifier: only the transfer reads it.
            let segment = BlockSegment::decode(frame)?;
            if let Err(failure) = self.configuration.on_block_segment(server, segment, now, &mut self.out) {
                self.configuration_failed(failure);
            }
            return Ok(());
        }
        let message = match self.network.decode(frame) {
            Ok(message) => message,
            Err(error) => {
                self.core.counters_mut().decode_errors += 1;
                // A malformed frame of a master's service is still another master's.
                if let Some(service) = master_service(&self.network, frame) {
                    self.on_foreign_frame(service, frame.id().raw() as u16);
                }
                return Err(error);
            }
        };
        match message {
            RobotMessage::Heartbeat(heartbeat) => {
                let phase = self.core.phase();
                // A boot-up is not a heartbeat: monitoring starts with the first real one.
                if heartbeat.state != NmtState::Initialising {
                    for monitor in &mut self.monitors {
                        monitor.record(heartbeat, now);
                    }
                } else if phase == Phase::Configuring {
                    self.configuration.on_boot_up(heartbeat.node);
                }
                if let Some(wheel) = self.network.wheel_of_drive(heartbeat.node) {
                    self.reported_states[wheel.index()] = Some(heartbeat.state);
                }
                let monitored = self.monitors.iter().any(|m| m.producer() == heartbeat.node);
                if let (true, Phase::Tracking, Some(state)) = (monitored, phase, ReportedState::of(heartbeat.state)) {
                    self.core.safe_stop(StopReason::NodeNotOperational { node: heartbeat.node.get(), state });
                }
            }
            RobotMessage::SdoResponse { server, response } => {
                if self.core.phase() == Phase::Configuring
                    && let Err(failure) = self.configuration.on_response(server, response, now, &mut self.out)
                {
                    self.configuration_failed(failure);
                }
            }
            RobotMessage::DriveStatus(status) => {
                self.core.on_drive_status(status.wheel, status.statusword, status.velocity_actual_rad_s, now)
            }
            RobotMessage::DrivePosition(position) => {
                self.core.on_drive_position(position.wheel, position.position_counts, position.torque_actual_permille)
            }
            RobotMessage::MagnetForces(forces) => self.core.on_forces(forces.wheel, forces.group_forces_n, now),
            RobotMessage::GyroSample(sample) => {
                self.core.on_gyro_sample(sample.yaw_rate_rad_s, sample.yaw_angle_counts)
            }
            RobotMessage::PoseXy(xy) => self.pending_xy = Some(xy),
            RobotMessage::PoseHeading(heading) => match self.pending_xy.take() {
                Some(xy) => {
                    let measured_at = now.saturating_sub(Duration::from_secs_f64(heading.age_s));
                    self.core.on_pose_fix(Pose::new(xy.x_m, xy.y_m, heading.heading_rad), measured_at);
                }
                None => self.core.counters_mut().pose_fixes_unpaired += 1,
            },
            RobotMessage::Emcy(emcy) => {
                self.core.counters_mut().emergencies += 1;
                let from_drive = self.network.wheel_of_drive(emcy.node).is_some();
                if from_drive && emcy.error_code != 0 {
                    match self.core.phase() {
                        Phase::Tracking => self.core.safe_stop(StopReason::DriveEmergency {
                            node: emcy.node.get(),
                            error_code: emcy.error_code,
                        }),
                        // While enabling the drive's fault shows in its statusword, and the
                        // enable sequence resets it (a bounded number of times).
                        Phase::Configuring | Phase::Enabling => tracing::warn!(
                            node = emcy.node.get(),
                            error_code = format_args!("0x{:04X}", emcy.error_code),
                            "emergency during start-up"
                        ),
                        Phase::SafeStop { .. } => {}
                    }
                }
            }
            // The controller is the only master on its bus, and a CAN socket does not hear its
            // own frames: these are another's.
            RobotMessage::Nmt(_) => self.on_foreign_frame(ForeignService::Nmt, frame.id().raw() as u16),
            RobotMessage::Sync(_) => self.on_foreign_frame(ForeignService::Sync, frame.id().raw() as u16),
            RobotMessage::DriveCommand(_) => self.on_foreign_frame(ForeignService::Rpdo, frame.id().raw() as u16),
            RobotMessage::SdoRequest { server, request } => {
                let service = match request {
                    SdoRequest::Download { address, .. } if self.configuration.configures(server, address) => {
                        ForeignService::SdoConfiguredObject
                    }
                    _ => ForeignService::Sdo,
                };
                self.on_foreign_frame(service, frame.id().raw() as u16);
            }
        }
        Ok(())
    }
}

impl Controller {
    /// The server whose block upload `frame` is a segment of, if it is one (an abort, command
    /// byte 0x80, is never a segment: sequence number 0 does not exist).
    fn block_upload_from(&self, frame: &Frame) -> Option<NodeId> {
        let Ok(FunctionCode::SdoResponse(server)) = FunctionCode::of(frame.id()) else { return None };
        let abort = frame.data().first() == Some(&0x80);
        (self.core.phase() == Phase::Configuring && !abort && self.configuration.takes_block_segments(server))
            .then_some(server)
    }
}

/// The service of a frame only a master sends to this robot's nodes (NMT, SYNC, an RPDO or an
/// SDO request to one of them), by its identifier alone.
fn master_service(network: &RobotNetwork, frame: &Frame) -> Option<ForeignService> {
    let ours = |node: NodeId| network.role(node).is_some_and(|role| role != Role::Controller);
    match FunctionCode::of(frame.id()).ok()? {
        FunctionCode::Nmt => Some(ForeignService::Nmt),
        FunctionCode::Sync => Some(ForeignService::Sync),
        FunctionCode::Rpdo(_, node) if ours(node) => Some(ForeignService::Rpdo),
        FunctionCode::SdoRequest(node) if ours(node) => Some(ForeignService::Sdo),
        _ => None,
    }
}

/// The node ids the controller monitors by heartbeat: every node but itself.
pub fn monitored_nodes(network: &RobotNetwork) -> Vec<NodeId> {
    network.ids().all().filter(|(_, role)| *role != Role::Controller).map(|(node, _)| node).collect()
}

#[cfg(test)]
mod tests {
    //! The controller against a scripted network: every node answers as a well-behaved one
    //! would, and the tests then break one thing.

    use super::*;
    use crate::config_file::ControllerFile;
    use crate::supervisor::ForeignFramePolicy;
    use cmor_protocol::cia301::sdo::SdoResponse;
    use cmor_protocol::cia402::{State, Statusword};
    use cmor_protocol::robot::{DrivePosition, DriveStatus, MagnetForces, PoseHeading};

    const PERIOD: Duration = Duration::from_millis(10);

    struct Network {
        controller: Controller,
        wire: RobotNetwork,
        now: Duration,
        /// Every frame the controller sent, with when.
        sent: Vec<(Duration, RobotMessage)>,
        drive_nmt: NmtState,
        /// What the controller wrote, by node and object, for its read-backs.
        written: std::collections::HashMap<(NodeId, ObjectAddress), u32>,
    }

    impl Network {
        fn new(tolerate_foreign_nmt: bool) -> Self {
            let text = "control_period_s = 0.01\n[trajectory]\nkind = \"circle\"\nradius_m = 1.5\nspeed_m_s = 1.0\n";
            let mut file: ControllerFile = toml::from_str(text).unwrap();
            if tolerate_foreign_nmt {
                file.supervisor.foreign_masters.nmt = ForeignFramePolicy::Warn;
            }
            let controller = Controller::new(file.config().unwrap()).unwrap();
            Self {
                controller,
                wire: RobotNetwork::default(),
                now: Duration::ZERO,
                sent: Vec::new(),
                drive_nmt: NmtState::PreOperational,
                written: Default::default(),
            }
        }

        fn deliver(&mut self, message: RobotMessage) {
            let now = self.now;
            let frame = self.wire.encode(&message);
            self.controller.handle(&frame, now).unwrap();
        }

        /// What a CMo-R node holds at `address`: what was written, else its dictionary's value.
        fn read(&self, node: NodeId, address: ObjectAddress) -> u32 {
            if let Some(value) = self.written.get(&(node, address)) {
                return *value;
            }
            if address.index == objects::MODES_OF_OPERATION_DISPLAY {
                return u32::from(cmor_protocol::cia402::ModeOfOperation::CSV_CODE as u8);
            }
            let objects = match self.wire.role(node) {
                Some(Role::Drive(_)) => cmor_protocol::drive_dictionary::drive_objects(Default::default()),
                Some(Role::ForceSensor(_)) => cmor_protocol::sensor_dictionary::force_sensor_objects(1),
                Some(Role::Gyro) => cmor_protocol::sensor_dictionary::gyro_objects(),
                _ => cmor_protocol::sensor_dictionary::pose_source_objects(),
            };
            cmor_protocol::dictionary::find(&objects, address.index, address.sub)
                .and_then(|entry| entry.default.for_node(node.get()))
                .unwrap_or(0)
        }

        /// One cycle: the controller ticks, every node answers what it was sent, then reports.
        fn cycle(&mut self) {
            self.now += PERIOD;
            self.controller.tick(self.now);
            let mut replies = Vec::new();
            while let Some(frame) = self.controller.poll_transmit() {
                let message = self.wire.decode(&frame).unwrap();
                match message {
                    RobotMessage::SdoRequest { server, request: SdoRequest::Download { address, value, .. } } => {
                        self.written.insert((server, address), value);
                        replies.push(RobotMessage::SdoResponse {
                            server,
                            response: SdoResponse::DownloadDone { address },
                        });
                    }
                    RobotMessage::SdoRequest { server, request: SdoRequest::Upload { address } } => {
                        let value = self.read(server, address);
                        let response = SdoResponse::Uploaded { address, value, len: 4 };
                        replies.push(RobotMessage::SdoResponse { server, response });
                    }
                    RobotMessage::Nmt(NmtFrame { command: NmtCommand::ResetCommunication, .. }) => {
                        for node in monitored_nodes(&self.wire) {
                            replies
                                .push(RobotMessage::Heartbeat(HeartbeatFrame { node, state: NmtState::Initialising }));
                        }
                    }
                    RobotMessage::Nmt(NmtFrame { command: NmtCommand::StartRemoteNode, .. }) => {
                        self.drive_nmt = NmtState::Operational;
                    }
                    _ => {}
                }
                self.sent.push((self.now, message));
            }
            for reply in replies {
                self.deliver(reply);
            }
            if self.drive_nmt != NmtState::Operational {
                return;
            }
            for node in monitored_nodes(&self.wire) {
                let state =
                    if self.wire.wheel_of_drive(node).is_some() { self.drive_nmt } else { NmtState::Operational };
                self.deliver(RobotMessage::Heartbeat(HeartbeatFrame { node, state }));
            }
            for wheel in Wheel::ALL {
                let statusword = Statusword::new(State::OperationEnabled, 0);
                self.deliver(RobotMessage::DriveStatus(DriveStatus { wheel, statusword, velocity_actual_rad_s: 0.0 }));
                let position = DrivePosition { wheel, position_counts: 0, torque_actual_permille: 0 };
                self.deliver(RobotMessage::DrivePosition(position));
                let forces = MagnetForces { wheel, group_forces_n: [400.0, 400.1, 400.2], status: 0 };
                self.deliver(RobotMessage::MagnetForces(forces));
            }
            self.deliver(RobotMessage::PoseXy(PoseXy { x_m: 1.5, y_m: 0.0 }));
            let heading = PoseHeading { heading_rad: std::f64::consts::FRAC_PI_2, age_s: 0.0, sequence: 0 };
            self.deliver(RobotMessage::PoseHeading(heading));
        }

        fn until_tracking(&mut self) {
            for _ in 0..100 {
                self.cycle();
                if self.controller.phase() == Phase::Tracking {
                    return;
                }
            }
            panic!("not tracking: {:?}", self.controller.phase());
        }

        fn sent_since(&self, since: Duration) -> impl Iterator<Item = &RobotMessage> {
            self.sent.iter().filter(move |(at, _)| *at > since).map(|(_, m)| m)
        }
    }

    #[test]
    fn start_up_configures_every_drive_to_quick_stop_when_it_loses_its_master() {
        let mut network = Network::new(false);
        network.until_tracking();
        for wheel in Wheel::ALL {
            let configured = network.sent.iter().any(|(_, m)| {
                matches!(m, RobotMessage::SdoRequest { server, request: SdoRequest::Download { address, value: 3, len: 2 } }
                    if *server == network.wire.drive(wheel) && address.index == objects::ABORT_CONNECTION_OPTION_CODE)
            });
            assert!(configured, "{wheel:?}");
        }
    }

    #[test]
    fn drives_reported_pre_operational_are_restarted_and_sent_the_quick_stop_by_sdo() {
        let mut network = Network::new(true);
        network.until_tracking();
        // Another master's NMT enter pre-operational (tolerated here), then the drives say so.
        network
            .deliver(RobotMessage::Nmt(NmtFrame { command: NmtCommand::EnterPreOperational, target: NmtTarget::All }));
        assert_eq!(network.controller.phase(), Phase::Tracking, "tolerated");
        network.drive_nmt = NmtState::PreOperational;
        let attacked_at = network.now;
        for node in network.wire.ids().drives {
            network.deliver(RobotMessage::Heartbeat(HeartbeatFrame { node, state: NmtState::PreOperational }));
        }
        let Phase::SafeStop { reason } = network.controller.phase() else { panic!("{:?}", network.controller.phase()) };
        assert_eq!(reason, StopReason::NodeNotOperational { node: 1, state: ReportedState::PreOperational });
        network.cycle();
        let after: Vec<&RobotMessage> = network.sent_since(attacked_at).collect();
        for wheel in Wheel::ALL {
            let node = network.wire.drive(wheel);
            let start = NmtFrame { command: NmtCommand::StartRemoteNode, target: NmtTarget::Node(node) };
            assert!(after.contains(&&RobotMessage::Nmt(start)), "{wheel:?}: {after:?}");
            let quick_stop = u32::from(Controlword::for_command(Command::QuickStop).0);
            let by_sdo = after.iter().any(|m| {
                matches!(m, RobotMessage::SdoRequest { server, request: SdoRequest::Download { address, value, len: 2 } }
                    if *server == node && address.index == objects::CONTROLWORD && *value == quick_stop)
            });
            assert!(by_sdo, "{wheel:?}");
            let by_pdo = after.iter().any(|m| {
                matches!(m, RobotMessage::DriveCommand(c) if c.wheel == wheel && c.controlword.command() == Command::QuickStop)
            });
            assert!(by_pdo, "{wheel:?}");
        }
        // Once back in operational (the scripted drives obey NMT start), no more of it.
        let back_at = network.now;
        for _ in 0..10 {
            network.cycle();
        }
        assert!(!network.sent_since(back_at).any(|m| matches!(m, RobotMessage::Nmt(_))));
    }

    #[test]
    fn a_foreign_nmt_command_stops_at_once_and_a_malformed_one_counts_too() {
        let mut network = Network::new(false);
        network.until_tracking();
        let malformed = Frame::new(cmor_protocol::CanId::standard(0).unwrap(), &[0x80]).unwrap();
        assert!(network.controller.handle(&malformed, network.now).is_err());
        let Phase::SafeStop { reason } = network.controller.phase() else { panic!() };
        assert_eq!(reason, StopReason::ForeignMaster { service: ForeignService::Nmt, cob_id: 0 });
        assert_eq!(network.controller.counters().foreign_frames, 1);
    }

    #[test]
    fn a_drive_whose_tpdos_stop_is_a_fault_after_the_timeout() {
        let mut network = Network::new(false);
        network.until_tracking();
        // The nodes go quiet but for their heartbeats.
        let silent_from = network.now;
        let mut stop = None;
        for _ in 0..20 {
            network.now += PERIOD;
            network.controller.tick(network.now);
            while network.controller.poll_transmit().is_some() {}
            for node in monitored_nodes(&network.wire) {
                network.deliver(RobotMessage::Heartbeat(HeartbeatFrame { node, state: NmtState::Operational }));
            }
            if let Phase::SafeStop { reason } = network.controller.phase() {
                stop = Some((network.now - silent_from, reason));
                break;
            }
        }
        let (after, reason) = stop.expect("no stop");
        assert!(matches!(reason, StopReason::DrivePdoMissing { node: 1, missing_ms: 60 }), "{reason:?}");
        assert_eq!(after, Duration::from_millis(60), "the first cycle past 50 ms");
    }
}
