//! The emulator core: every emulated node of the robot bus and the plant behind them, driven
//! by `tick(now)`, `handle(bus, frame, now)` and `poll_transmit()`. It never reads a clock or
//! touches a socket; lockstep and real-time drivers wrap the same core.

use std::collections::VecDeque;
use std::time::Duration;

use cmor_bus::BusKind;
use cmor_config_file::ConfigError;
use cmor_ethercat::segment_fault::{SegmentFault, SegmentFaults};
use cmor_protocol::cia301::sdo::SdoResponse;
use cmor_protocol::cia301::sdo_block::BlockSegment;
use cmor_protocol::cia301::sdo_server::SdoServer;
use cmor_protocol::cia301::{FunctionCode, NodeId};
use cmor_protocol::drive_profile::DriveProfile;
use cmor_protocol::network::{NodeIds, RobotNetwork};
use cmor_protocol::robot::{GyroSample, MagnetForces, PoseHeading, PoseXy, RobotMessage, Side, Wheel};
use cmor_protocol::test_bus::TestMessage;
use cmor_protocol::{DecodeError, Frame};

use crate::drive::{DriveSettings, EmulatedDrive};
use crate::ethercat_hardware::EthercatSettings;
use crate::force_sensor::{ForceSensor, ForceSensorConfig};
use crate::gyro::{Gyro, GyroConfig};
use crate::injection::{ActiveFaults, NodeFault};
use crate::plant::{PlanePose, PlantGeometry};
use crate::plant_model::{Plant, PlantModel};
use crate::pose_sensor::{PoseSensor, PoseSensorConfig};
use crate::sensor_node::SensorNode;
use crate::slip::{SlipSchedule, SlipScheduleError, slip_parameter};
use cmor_noise::NoiseSource;

/// A frame the emulator wants sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outgoing {
    /// The bus it goes on.
    pub bus: BusKind,
    /// The frame.
    pub frame: Frame,
}

/// Everything the emulated hardware is: the plant, the sensors, the drives' settings, the
/// faults to inject, the start pose, the network's SYNC period and the seed.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// The kinematic plant's geometry (the physical plant has its own body).
    pub geometry: PlantGeometry,
    /// The plant behind the drives.
    pub plant: PlantModel,
    /// The kinematic plants' slip schedule.
    pub slip: SlipSchedule,
    /// The pose source.
    pub pose_sensor: PoseSensorConfig,
    /// The magnet force sensors.
    pub force_sensor: ForceSensorConfig,
    /// The yaw-rate gyro, emulated where [`nodes`](Self::nodes) has one.
    pub gyro: GyroConfig,
    /// Where the robot starts.
    pub initial_pose: PlanePose,
    /// The drives' own settings.
    pub drive: DriveSettings,
    /// What kind of drive each wheel has.
    pub drive_profile: DriveProfile,
    /// The node id of every emulated node (the controller's too, whose heartbeat the drives
    /// consume).
    pub nodes: NodeIds,
    /// The SYNC period the network runs at, for SYNC-counted transmission types.
    pub sync_period: Duration,
    /// Seeds every noise stream.
    pub seed: u64,
    /// Longest plant integration step; ticks further apart are sub-stepped.
    pub max_substep: Duration,
    /// The sensor and device faults to inject (the plant's are in its own configuration).
    pub faults: Vec<NodeFault>,
    /// The faults on the EtherCAT segment (with `--ethercat`; CANopen ignores them).
    pub segment_faults: Vec<SegmentFault>,
    /// How the EtherCAT segment is built (with `--ethercat`).
    pub ethercat: EthercatSettings,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            geometry: PlantGeometry::default(),
            plant: PlantModel::Ideal,
            slip: SlipSchedule::default(),
            pose_sensor: PoseSensorConfig::default(),
            force_sensor: ForceSensorConfig::default(),
            gyro: GyroConfig::default(),
            initial_pose: PlanePose::default(),
            drive: DriveSettings::default(),
            drive_profile: DriveProfile::Cmor,
            nodes: NodeIds::CMOR,
            sync_period: Duration::from_millis(1),
            seed: 0,
            max_substep: Duration::from_millis(1),
            faults: Vec::new(),
            segment_faults: Vec::new(),
            ethercat: EthercatSettings::default(),
        }
    }
}

/// What the emulator cannot be built from, with the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EmulatorConfigError {
    /// The slip schedule.
    #[error("slip.{0}")]
    Slip(#[from] SlipScheduleError),
    /// The pose source's configuration.
    #[error("pose_sensor.{}: {}", .0.key, .0.reason)]
    PoseSensor(cmor_config_file::ConfigError),
    /// The gyro's configuration.
    #[error("gyro.{}: {}", .0.key, .0.reason)]
    Gyro(cmor_config_file::ConfigError),
    /// The force sensors' configuration.
    #[error("force_sensor.rate_hz: {reason}")]
    ForceSensor {
        /// What is wrong.
        reason: String,
    },
    /// The plant's configuration.
    #[error("plant.{}: {}", .0.key, .0.reason)]
    Plant(cmor_config_file::ConfigError),
    /// A slip schedule given to a physical plant, whose slip emerges.
    #[error("slip: {0}")]
    SlipWithPhysicalPlant(&'static str),
    /// Node ids that cannot make one network.
    #[error("network: {0}")]
    Network(#[from] cmor_protocol::NetworkError),
    /// The EtherCAT segment's settings.
    #[error("ethercat.{}: {}", .0.key, .0.reason)]
    Ethercat(cmor_config_file::ConfigError),
    /// A fault that cannot apply to the EtherCAT segment.
    #[error("{0}")]
    SegmentFault(#[from] cmor_ethercat::segment_fault::SegmentFaultError),
}

/// Counters of what the emulator received that it could not use.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EmulatorStats {
    /// Frames received on either bus.
    pub frames_received: u64,
    /// Of which did not decode.
    pub decode_errors: u64,
    /// From a drive command (RPDO) arriving to its target being applied at the next SYNC
    /// (synchronous RPDO, CiA 301 §7.2.2.1): what the drive side adds to the loop's delay.
    pub rpdo_to_applied: LatencyStats,
}

/// Latencies, with their count, sum and maximum, in nanoseconds to three significant digits.
#[derive(Debug, Clone, PartialEq)]
pub struct LatencyStats {
    /// Latencies counted.
    pub count: u64,
    /// Their sum.
    pub total: Duration,
    /// The longest.
    pub max: Duration,
    recorded: hdrhistogram::Histogram<u64>,
}

impl Default for LatencyStats {
    fn default() -> Self {
        let recorded = hdrhistogram::Histogram::new_with_bounds(1, Self::LONGEST_NS, 3)
            .expect("constant bounds: 1 ns to an hour, 3 digits");
        Self { count: 0, total: Duration::ZERO, max: Duration::ZERO, recorded }
    }
}

impl LatencyStats {
    /// Longer latencies are recorded as this (and kept in `max`).
    const LONGEST_NS: u64 = 3_600_000_000_000;

    fn add(&mut self, latency: Duration) {
        self.count += 1;
        self.total += latency;
        self.max = self.max.max(latency);
        self.recorded.saturating_record(u64::try_from(latency.as_nanos()).unwrap_or(u64::MAX).max(1));
    }

    /// The `fraction` quantile (the highest value equivalent to it at three digits); `None`
    /// before any sample.
    pub fn quantile(&self, fraction: f64) -> Option<Duration> {
        (self.count > 0).then(|| Duration::from_nanos(self.recorded.value_at_quantile(fraction)))
    }
}

/// Noise stream ids, one per sensor, so each sensor's noise is independent of the others.
pub(crate) const POSE_NOISE_STREAM: u64 = 1;
pub(crate) const FORCE_NOISE_STREAM: u64 = 0x10;
pub(crate) const GYRO_NOISE_STREAM: u64 = 0x20;

/// The emulator core: every node of the robot bus and the plant behind them.
#[derive(Debug)]
pub struct Emulator {
    config: EmulatorConfig,
    network: RobotNetwork,
    plant: Plant,
    drives: [EmulatedDrive; 4],
    force_nodes: [SensorNode; 4],
    force_sensors: [ForceSensor; 4],
    pose_node: SensorNode,
    pose_sensor: PoseSensor,
    pose_sequence: u8,
    /// The gyro's node and the gyro, where the robot has one.
    gyro: Option<(SensorNode, Gyro)>,
    syncs_per_force_sample: u32,
    syncs_seen: u64,
    /// Slip set over the test bus, overriding the schedule per side (right, left).
    slip_override: [Option<f64>; 2],
    last_tick: Option<Duration>,
    robot_out: VecDeque<Frame>,
    test_out: VecDeque<Frame>,
    stats: EmulatorStats,
    /// When each drive's latest unapplied command arrived.
    command_arrived_at: [Option<Duration>; 4],
    active_faults: ActiveFaults,
    last_sync_at: Option<Duration>,
    last_truth_at: Option<Duration>,
    /// Whether each drive's injected fault has been raised (once per event).
    drive_fault_raised: [bool; 4],
}

impl Emulator {
    /// The hardware `config` describes, powered on; the error names the key.
    pub fn new(config: EmulatorConfig) -> Result<Self, EmulatorConfigError> {
        use crate::slip::SlipSchedule;
        config.slip.validate()?;
        config.pose_sensor.validate().map_err(EmulatorConfigError::PoseSensor)?;
        config.gyro.validate().map_err(EmulatorConfigError::Gyro)?;
        // Checked here too, so that a file's loader names a bad one even for a CANopen run.
        let sub_devices = cmor_ethercat::robot::ROBOT_SUB_DEVICES + usize::from(config.nodes.gyro.is_some());
        SegmentFaults::new(config.segment_faults.clone(), sub_devices, config.seed)?;
        config.ethercat.validate().map_err(EmulatorConfigError::Ethercat)?;
        let g = config.geometry;
        for (key, value) in [("wheel_radius_m", g.wheel_radius_m), ("half_track_m", g.half_track_m)] {
            if !(value > 0.0 && value.is_finite()) {
                return Err(EmulatorConfigError::Plant(ConfigError::new(key, format!("{value} must be > 0"))));
            }
        }
        if config.plant.is_physical() && config.slip != SlipSchedule::default() {
            return Err(EmulatorConfigError::SlipWithPhysicalPlant(
                "a physical plant's slip emerges from friction and adhesion; change plant.friction or \
                 plant.adhesion instead of setting slip",
            ));
        }
        let force = config.force_sensor;
        if !(force.rate_hz > 0.0
            && force.rate_hz.is_finite()
            && force.nominal_group_force_n >= 0.0
            && force.noise_n >= 0.0)
        {
            return Err(EmulatorConfigError::ForceSensor {
                reason: format!("rate_hz ({}) must be > 0, forces and noise ≥ 0", force.rate_hz),
            });
        }
        let plant =
            Plant::new(&config.plant, config.geometry, config.initial_pose).map_err(EmulatorConfigError::Plant)?;
        let units = config.drive_profile.facts().units.drive_units().expect("every profile's units are valid");
        let network = RobotNetwork::new(config.nodes, units)?;
        let force_sensors = std::array::from_fn(|i| {
            ForceSensor::new(config.force_sensor, NoiseSource::new(config.seed, FORCE_NOISE_STREAM + i as u64))
        });
        Ok(Self {
            plant,
            drives: Wheel::ALL
                .map(|wheel| EmulatedDrive::new(network.drive(wheel), config.drive_profile, config.drive)),
            force_nodes: Wheel::ALL.map(|wheel| {
                SensorNode::force_sensor(
                    network.force_sensor(wheel),
                    config.force_sensor.syncs_per_sample(config.sync_period.as_secs_f64()),
                )
            }),
            force_sensors,
            pose_node: SensorNode::pose_source(network.pose_source()),
            gyro: network.gyro().map(|node| {
                (SensorNode::gyro(node), Gyro::new(config.gyro, NoiseSource::new(config.seed, GYRO_NOISE_STREAM)))
            }),
            network,
            pose_sensor: PoseSensor::new(config.pose_sensor, NoiseSource::new(config.seed, POSE_NOISE_STREAM)),
            pose_sequence: 0,
            syncs_per_force_sample: config.force_sensor.syncs_per_sample(config.sync_period.as_secs_f64()),
            syncs_seen: 0,
            slip_override: [None; 2],
            last_tick: None,
            robot_out: VecDeque::new(),
            test_out: VecDeque::new(),
            stats: EmulatorStats::default(),
            command_arrived_at: [None; 4],
            active_faults: ActiveFaults::default(),
            last_sync_at: None,
            last_truth_at: None,
            drive_fault_raised: [false; 4],
            config,
        })
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The drive of `wheel`.
    pub fn drive(&self, wheel: Wheel) -> &EmulatedDrive {
        &self.drives[wheel.index()]
    }

    /// What it received and could not use, and its latency figures.
    pub fn stats(&self) -> &EmulatorStats {
        &self.stats
    }

    /// The true slip ratio of a side at time `t_s`: the physical plant's, else the test bus's
    /// override, else the schedule.
    pub fn slip_ratio(&self, side: Side, t_s: f64) -> f64 {
        if let Some(emergent) = self.plant.emergent_slip_ratio(side) {
            return emergent;
        }
        let slot = match side {
            Side::Right => 0,
            Side::Left => 1,
        };
        self.slip_override[slot].unwrap_or_else(|| self.config.slip.ratio(side, t_s))
    }

    /// Advance the plant to `now` and run every node's time-driven behaviour.
    pub fn tick(&mut self, now: Duration) {
        let last = self.last_tick.unwrap_or(now);
        let dt = now.saturating_sub(last);
        self.last_tick = Some(now);
        if !dt.is_zero() {
            let substeps = dt.as_nanos().div_ceil(self.config.max_substep.as_nanos().max(1)).max(1) as u32;
            let h_s = dt.as_secs_f64() / f64::from(substeps);
            for k in 0..substeps {
                let mid_s = last.as_secs_f64() + (f64::from(k) + 0.5) * h_s;
                let demand = self.drives.each_ref().map(EmulatedDrive::demand_rad_s);
                let is_kinematic = matches!(self.plant, Plant::Kinematic(_));
                let p_right = if is_kinematic { slip_parameter(self.slip_ratio(Side::Right, mid_s)) } else { 1.0 };
                let p_left = if is_kinematic { slip_parameter(self.slip_ratio(Side::Left, mid_s)) } else { 1.0 };
                self.plant.step(demand, p_right, p_left, mid_s - 0.5 * h_s, h_s);
                for (drive, wheel) in self.drives.iter_mut().zip(Wheel::ALL) {
                    // Stop ramps advance at plant resolution so their deceleration is exact.
                    if drive.state().is_stopping() {
                        let actual = self.plant.wheel(wheel).speed_rad_s;
                        drive.tick(
                            last + dt.mul_f64((f64::from(k) + 1.0) / f64::from(substeps)),
                            h_s,
                            actual,
                            &mut self.robot_out,
                        );
                    }
                }
            }
        }
        for (drive, wheel) in self.drives.iter_mut().zip(Wheel::ALL) {
            let ramp_dt_s = if drive.state().is_stopping() { 0.0 } else { dt.as_secs_f64() };
            drive.tick(now, ramp_dt_s, self.plant.wheel(wheel).speed_rad_s, &mut self.robot_out);
        }
        if !self.config.faults.is_empty() {
            self.apply_faults(now);
        }
        let period = self.config.sync_period;
        let sync_stopped = self.last_sync_at.is_some_and(|at| now.saturating_sub(at) > 2 * period);
        if sync_stopped && self.last_truth_at.is_none_or(|at| now.saturating_sub(at) >= period) {
            self.send_truth();
        }
        for (node, faults) in self.force_nodes.iter_mut().zip(&self.active_faults.wheels) {
            node.tick(now, faults.force_node_silent, &mut self.robot_out);
        }
        self.pose_node.tick(now, false, &mut self.robot_out);
        if let Some((node, _)) = &mut self.gyro {
            node.tick(now, false, &mut self.robot_out);
        }
        self.pose_sensor.sample(now, self.plant.pose(), &self.active_faults.pose);
        while let Some(fix) = self.pose_sensor.deliver(now) {
            if !self.pose_node.is_operational() {
                continue;
            }
            let xy = self.network.encode(&RobotMessage::PoseXy(PoseXy { x_m: fix.pose.x_m, y_m: fix.pose.y_m }));
            self.pose_node.send_tpdo(1, xy, &mut self.robot_out);
            let heading = self.network.encode(&RobotMessage::PoseHeading(PoseHeading {
                heading_rad: fix.pose.heading_rad,
                age_s: now.saturating_sub(fix.measured_at).as_secs_f64(),
                sequence: self.pose_sequence,
            }));
            self.pose_node.send_tpdo(2, heading, &mut self.robot_out);
            self.pose_sequence = self.pose_sequence.wrapping_add(1);
        }
    }

    fn apply_faults(&mut self, now: Duration) {
        self.active_faults = ActiveFaults::at(&self.config.faults, now.as_secs_f64());
        for (i, wheel) in Wheel::ALL.into_iter().enumerate() {
            let faults = self.active_faults.wheels[i];
            let reading = self.plant.reading(wheel, self.config.drive.rated_accel_rad_s2);
            self.drives[i].set_faults(&faults, reading.angle_rad);
            match faults.drive_fault {
                Some(code) if !self.drive_fault_raised[i] => {
                    self.drive_fault_raised[i] = true;
                    self.drives[i].raise_fault(code, reading.speed_rad_s, &mut self.robot_out);
                }
                Some(_) => {}
                None => self.drive_fault_raised[i] = false,
            }
        }
    }

    /// Take one received frame. Frames for nodes the emulator does not host are ignored;
    /// frames that cannot be decoded are counted and returned as errors.
    pub fn handle(&mut self, bus: BusKind, frame: &Frame, now: Duration) -> Result<(), DecodeError> {
        self.stats.frames_received += 1;
        let result = match bus {
            BusKind::Robot => match self.drives.iter().position(|drive| drive.is_rpdo(frame)) {
                // A drive's RPDO, as that drive has it mapped.
                Some(i) => {
                    // The latest command is the one SYNC applies.
                    self.command_arrived_at[i] = Some(now);
                    let actual = self.plant.wheel(Wheel::ALL[i]).speed_rad_s;
                    self.drives[i].on_rpdo(frame, actual, &mut self.robot_out)
                }
                None => match self.block_download_to(frame) {
                    // A block download's segment has no command specifier: only its server reads it.
                    Some(server) => BlockSegment::decode(frame).map(|segment| self.on_block_segment(server, segment)),
                    None => self.network.decode(frame).map(|message| self.handle_robot(message, now)),
                },
            },
            BusKind::Test => TestMessage::decode(frame).map(|message| self.handle_test(message)),
        };
        if result.is_err() {
            self.stats.decode_errors += 1;
        }
        result
    }

    /// The SDO server of the node `server`, if the emulator hosts it.
    fn sdo_server(&mut self, server: NodeId) -> Option<&mut dyn SdoServer> {
        if let Some(i) = self.drives.iter().position(|drive| drive.node() == server) {
            return Some(&mut self.drives[i]);
        }
        self.sensor_nodes().find(|node| node.node() == server).map(|node| node as &mut dyn SdoServer)
    }

    /// The node a frame is an SDO block download segment to, if its server takes segments (a
    /// client's abort, command byte 0x80, is never one: sequence number 0 does not exist).
    fn block_download_to(&mut self, frame: &Frame) -> Option<NodeId> {
        let Ok(FunctionCode::SdoRequest(server)) = FunctionCode::of(frame.id()) else { return None };
        let abort = frame.data().first() == Some(&0x80);
        (!abort && self.sdo_server(server).is_some_and(|node| node.in_block_download())).then_some(server)
    }

    fn on_block_segment(&mut self, server: NodeId, segment: BlockSegment) {
        if let Some(ack) = self.sdo_server(server).and_then(|node| node.serve_block_segment(segment)) {
            self.robot_out.push_back(ack.encode(server));
        }
    }

    fn handle_robot(&mut self, message: RobotMessage, now: Duration) {
        match message {
            RobotMessage::Nmt(nmt) => {
                for (drive, wheel) in self.drives.iter_mut().zip(Wheel::ALL) {
                    if nmt.target.includes(drive.node()) {
                        drive.on_nmt(nmt.command, self.plant.wheel(wheel).speed_rad_s, &mut self.robot_out);
                    }
                }
                for node in self.sensor_nodes() {
                    if nmt.target.includes(node.node()) {
                        node.on_nmt(nmt.command);
                    }
                }
            }
            RobotMessage::Sync(_) => {
                for (drive, arrived) in self.drives.iter().zip(&mut self.command_arrived_at) {
                    if let Some(at) = arrived.take()
                        && drive.state() == cmor_protocol::cia402::State::OperationEnabled
                    {
                        self.stats.rpdo_to_applied.add(now.saturating_sub(at));
                    }
                }
                self.last_sync_at = Some(now);
                self.on_sync()
            }
            RobotMessage::Heartbeat(heartbeat) => {
                for drive in &mut self.drives {
                    drive.on_heartbeat(heartbeat, now);
                }
            }
            RobotMessage::SdoRequest { server, request } => {
                let responses: Vec<SdoResponse> =
                    if let Some(i) = self.drives.iter().position(|drive| drive.node() == server) {
                        let actual = self.plant.wheel(Wheel::ALL[i]).speed_rad_s;
                        let drive = &mut self.drives[i];
                        if drive.nmt_state().sdo_allowed() {
                            drive.on_sdo(request, actual, &mut self.robot_out)
                        } else {
                            Vec::new()
                        }
                    } else {
                        self.sensor_nodes()
                            .find(|node| node.node() == server)
                            .map(|node| node.on_sdo(request))
                            .unwrap_or_default()
                    };
                for response in responses {
                    self.robot_out.push_back(response.encode(server));
                }
            }
            // Other nodes' transmissions (and an RPDO a drive has no longer mapped there):
            // nothing an emulated node consumes.
            RobotMessage::DriveCommand(_)
            | RobotMessage::Emcy(_)
            | RobotMessage::SdoResponse { .. }
            | RobotMessage::DriveStatus(_)
            | RobotMessage::DrivePosition(_)
            | RobotMessage::MagnetForces(_)
            | RobotMessage::PoseXy(_)
            | RobotMessage::PoseHeading(_)
            | RobotMessage::GyroSample(_) => {}
        }
    }

    /// Every sensor node: the force sensors, the pose source, the gyro.
    fn sensor_nodes(&mut self) -> impl Iterator<Item = &mut SensorNode> {
        self.force_nodes
            .iter_mut()
            .chain(std::iter::once(&mut self.pose_node))
            .chain(self.gyro.as_mut().map(|(node, _)| node))
    }

    fn on_sync(&mut self) {
        let rated_accel_rad_s2 = self.config.drive.rated_accel_rad_s2;
        for (drive, wheel) in self.drives.iter_mut().zip(Wheel::ALL) {
            drive.on_sync(self.plant.reading(wheel, rated_accel_rad_s2), &mut self.robot_out);
        }
        let force_due = self.syncs_seen.is_multiple_of(u64::from(self.syncs_per_force_sample));
        self.syncs_seen += 1;
        for ((node, sensor), wheel) in self.force_nodes.iter_mut().zip(&mut self.force_sensors).zip(Wheel::ALL) {
            let faults = &self.active_faults.wheels[wheel.index()];
            if force_due && node.is_operational() && !faults.force_node_silent {
                let group_forces_n = sensor.measure(self.plant.magnet_forces_n(wheel), faults);
                let frame =
                    self.network.encode(&RobotMessage::MagnetForces(MagnetForces { wheel, group_forces_n, status: 0 }));
                node.send_tpdo(1, frame, &mut self.robot_out);
            }
        }
        if let Some((node, gyro)) = &mut self.gyro {
            // Sampled at SYNC, as the encoders are; sent only once started, as every PDO.
            let now = self.last_tick.unwrap_or_default();
            let reading = gyro.sample(now, self.plant.pose().heading_rad, &self.active_faults.gyro);
            if node.is_operational() {
                let frame = self.network.encode(&RobotMessage::GyroSample(GyroSample {
                    yaw_rate_rad_s: reading.rate_rad_s,
                    yaw_angle_counts: reading.angle_counts,
                }));
                node.send_tpdo(1, frame, &mut self.robot_out);
            }
        }
        self.send_truth();
    }

    /// The ground truth on the test bus: every SYNC, and on the emulator's own clock at the
    /// SYNC period once SYNC has stopped (the controller gone), so that a run still sees the plant.
    fn send_truth(&mut self) {
        self.last_truth_at = self.last_tick;
        let t_s = self.last_tick.unwrap_or_default().as_secs_f64();
        for truth in self.plant.truth_messages(|side| self.slip_ratio(side, t_s)) {
            self.test_out.push_back(truth.encode());
        }
    }

    fn handle_test(&mut self, message: TestMessage) {
        if let TestMessage::SetSlip { target, ratio } = message {
            for (slot, side) in [Side::Right, Side::Left].into_iter().enumerate() {
                if target.includes(side) {
                    self.slip_override[slot] = Some(ratio);
                }
            }
        }
    }

    /// The next frame to send, robot bus first.
    pub fn poll_transmit(&mut self) -> Option<Outgoing> {
        if let Some(frame) = self.robot_out.pop_front() {
            return Some(Outgoing { bus: BusKind::Robot, frame });
        }
        self.test_out.pop_front().map(|frame| Outgoing { bus: BusKind::Test, frame })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_quantiles_are_what_was_added_to_three_digits() {
        let mut stats = LatencyStats::default();
        assert_eq!(stats.quantile(0.5), None);
        for us in [3, 4, 5, 25, 200] {
            stats.add(Duration::from_micros(us));
        }
        assert_eq!(stats.count, 5);
        // The 3rd, 4th and 5th of five values, each to 0.1 %.
        for (fraction, us) in [(0.6, 5.0), (0.8, 25.0), (1.0, 200.0)] {
            let quantile_us = stats.quantile(fraction).unwrap().as_secs_f64() * 1e6;
            assert!((quantile_us / us - 1.0).abs() <= 1e-3, "{fraction}: {quantile_us} µs, not {us}");
        }
        assert_eq!(stats.max, Duration::from_micros(200));
    }
}
