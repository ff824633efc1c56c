//! The controller core: the CANopen master, the pose estimator and the tracking law in one
//! sans-IO state machine. `tick(now)` runs one control cycle and queues its frames (RPDOs,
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
use cmor_protocol::cia301::sync::{SyncCounter, SyncFrame};
use cmor_protocol::cia301::{FunctionCode, NodeId};
use cmor_protocol::cia402::{Command, Controlword, State, objects};
use cmor_protocol::network::{RobotNetwork, Role};
use cmor_protocol::robot::{DriveCommand, MAGNET_GROUPS, PoseXy, RobotMessage, Side, Wheel};
use cmor_protocol::{DecodeError, Frame};
use serde::Serialize;

use crate::config::ControllerConfig;
use crate::estimator::{FixOutcome, PoseEstimator};
use crate::laws::{Law, LawInput};
use crate::master::{ConfigurationClient, DriveView};
use crate::pose::{BodyTwist, Pose, TrackingError};
use crate::stop_reason::ReportedState;
pub use crate::stop_reason::StopReason;
use crate::supervisor::{Decision, ForeignFramePolicy, ForeignService, Observation, Supervisor, SupervisorState};
use crate::trajectory::{ReferenceGenerator, ReferenceState};
use crate::wheel_command::{Saturation, WheelSetpoints};
use cmor_config_file::ConfigError;

/// Where the controller is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
#[serde(tag = "phase", rename_all = "snake_case")]
pub enum Phase {
    /// Writing each node's configuration by SDO (nodes pre-operational).
    Configuring,
    /// NMT started; enabling the drives and waiting for the first pose fix.
    Enabling,
    /// Following the reference.
    Tracking,
    /// Quick stop commanded to every drive.
    SafeStop {
        /// Why.
        reason: StopReason,
    },
}

/// The controller's internal state after a cycle, for recording and metrics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct Telemetry {
    /// Run time of the cycle.
    pub at_s: f64,
    /// Where start-up and tracking are.
    pub phase: Phase,
    /// Trajectory time; `None` before tracking starts.
    pub trajectory_time_s: Option<f64>,
    /// The reference at this cycle.
    pub reference: ReferenceState,
    /// The estimated pose; `None` before the first fix.
    pub estimate: Option<Pose>,
    /// The error the law acted on.
    pub law_error: TrackingError,
    /// The slip estimate p̂.
    pub p_hat: f64,
    /// The body velocity the law asked for.
    pub command: BodyTwist,
    /// What the drives were sent.
    pub setpoints: WheelSetpoints,
    /// Which limit cut the set-points.
    pub saturation: Saturation,
    /// The paper law's singular-set guard acted.
    pub guarded: bool,
    /// The safety supervisor's state.
    pub supervisor: SupervisorState,
}

/// Counters over the whole run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct ControllerCounters {
    /// Cycles run.
    pub cycles: u64,
    /// Of which tracking.
    pub tracking_cycles: u64,
    /// Tracking cycles the singular-set guard acted.
    pub guard_cycles: u64,
    /// Tracking cycles a wheel limit cut the set-points.
    pub saturated_cycles: u64,
    /// Frames that did not decode.
    pub decode_errors: u64,
    /// Pose fixes received.
    pub pose_fixes: u64,
    /// Pose halves (xy or heading) that never found their other half.
    pub pose_fixes_unpaired: u64,
    /// Fixes beyond the estimator's innovation gate.
    pub pose_fixes_rejected: u64,
    /// EMCY frames received.
    pub emergencies: u64,
    /// NMT, SYNC, RPDO and SDO requests of another master.
    pub foreign_frames: u64,
}

/// The controller core: the CANopen master, the estimator, the law and the supervisor, driven
/// by `tick(now)`, `handle(frame, now)` and `poll_transmit()`.
#[derive(Debug)]
pub struct Controller {
    config: ControllerConfig,
    /// The wire: node ids by role, the drives' units.
    network: RobotNetwork,
    phase: Phase,
    out: VecDeque<Frame>,
    configuration: ConfigurationClient,
    drives: [DriveView; 4],
    monitors: Vec<HeartbeatMonitor>,
    next_heartbeat_at: Duration,
    sync_counter: Option<SyncCounter>,
    last_sync_at: Option<Duration>,
    estimator: PoseEstimator,
    pending_xy: Option<PoseXy>,
    pending_fixes: Vec<(Pose, Duration)>,
    law: Law,
    reference: ReferenceGenerator,
    tracking_started_at: Option<Duration>,
    p_hat: f64,
    setpoints: WheelSetpoints,
    magnet_forces_n: [[f64; MAGNET_GROUPS]; 4],
    counters: ControllerCounters,
    telemetry: Telemetry,
    supervisor: Supervisor,
    /// The time of the latest `tick` or `handle`, for the supervisor's log.
    now: Duration,
    enabling_since: Option<Duration>,
    /// Per drive: when its last TPDO1 arrived.
    status_seen_at: [Option<Duration>; 4],
    /// Per drive: since when its velocity actual is away from its set-point.
    deviating_since: [Option<Duration>; 4],
    /// Per drive: the last state its heartbeat reported (boot-ups included).
    reported_states: [Option<NmtState>; 4],
    /// Per drive, in safe stop: when it may be sent NMT start and the SDO quick stop again.
    next_recovery_at: [Duration; 4],
    /// The foreign services seen so far, a bit each (each is logged once).
    foreign_services_seen: u8,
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
        let reference = ReferenceGenerator::new(config.trajectory, config.model.icr_offset_m);
        let p_hat = if config.law.law.estimates_slip() { config.law.p_initial } else { 1.0 };
        Ok(Self {
            phase: Phase::Configuring,
            out: VecDeque::new(),
            configuration: ConfigurationClient::new(&config.network, &network),
            network,
            drives: [DriveView::default(); 4],
            monitors,
            next_heartbeat_at: Duration::ZERO,
            sync_counter: SyncCounter::new(config.network.sync_counter_overflow),
            last_sync_at: None,
            estimator: PoseEstimator::new(config.model).with_innovation_gate(config.supervisor.max_pose_innovation_m),
            pending_xy: None,
            pending_fixes: Vec::new(),
            law: Law::new(&config.law, &config.model),
            telemetry: Telemetry {
                at_s: 0.0,
                phase: Phase::Configuring,
                trajectory_time_s: None,
                reference: reference.state(),
                estimate: None,
                law_error: TrackingError::default(),
                p_hat,
                command: BodyTwist::default(),
                setpoints: WheelSetpoints::default(),
                saturation: Saturation::default(),
                guarded: false,
                supervisor: SupervisorState::Boot,
            },
            supervisor: Supervisor::new(config.supervisor),
            now: Duration::ZERO,
            enabling_since: None,
            status_seen_at: [None; 4],
            deviating_since: [None; 4],
            reported_states: [None; 4],
            next_recovery_at: [Duration::ZERO; 4],
            foreign_services_seen: 0,
            reference,
            tracking_started_at: None,
            p_hat,
            setpoints: WheelSetpoints::default(),
            magnet_forces_n: [[0.0; MAGNET_GROUPS]; 4],
            counters: ControllerCounters::default(),
            config,
        })
    }

    /// Where start-up and tracking are.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The last cycle's state.
    pub fn telemetry(&self) -> &Telemetry {
        &self.telemetry
    }

    /// The run's counters so far.
    pub fn counters(&self) -> ControllerCounters {
        self.counters
    }

    /// What start-up wrote to each node and the node confirmed, in order: node, object, value.
    pub fn configuration_written(&self) -> &[(NodeId, ObjectAddress, u32)] {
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
        self.safe_stop(StopReason::Requested);
    }

    fn safe_stop(&mut self, reason: StopReason) {
        if !matches!(self.phase, Phase::SafeStop { .. }) {
            tracing::warn!(%reason, "safe stop");
            self.phase = Phase::SafeStop { reason };
            self.supervisor.stopped(&reason);
        }
    }

    /// One control cycle at `now`.
    pub fn tick(&mut self, now: Duration) {
        self.now = now;
        self.counters.cycles += 1;
        self.update_estimate();
        if self.phase != Phase::Configuring {
            let lost = self.monitors.iter_mut().find_map(|m| m.poll_expiry(now).then(|| m.producer()));
            if let Some(node) = lost {
                self.safe_stop(StopReason::HeartbeatLost { node: node.get() });
            }
        }
        let mut command = BodyTwist::default();
        let mut saturation = Saturation::default();
        let mut guarded = false;
        let mut law_error = TrackingError::default();
        match self.phase {
            Phase::Configuring => match self.configuration.poll(now, &mut self.out) {
                Err(failure) => self.safe_stop(StopReason::ConfigurationFailed(failure)),
                Ok(()) if self.configuration.is_done() => {
                    self.out
                        .push_back(NmtFrame { command: NmtCommand::StartRemoteNode, target: NmtTarget::All }.encode());
                    self.phase = Phase::Enabling;
                    self.enabling_since = Some(now);
                }
                Ok(()) => {}
            },
            Phase::Enabling => {
                let enabling_s = now.saturating_sub(self.enabling_since.unwrap_or(now)).as_secs_f64();
                let not_enabled =
                    Wheel::ALL.into_iter().find(|w| self.drives[w.index()].state() != Some(State::OperationEnabled));
                if let Some(wheel) = Wheel::ALL.into_iter().find(|w| self.drive_gave_up(*w)) {
                    self.safe_stop(StopReason::EnableFailed { node: self.network.drive(wheel).get() });
                } else if let (true, Some(wheel)) =
                    (enabling_s > self.supervisor.config().enable_timeout_s, not_enabled)
                {
                    self.safe_stop(StopReason::EnableTimedOut { node: self.network.drive(wheel).get() });
                } else if self.ready_to_track() {
                    self.phase = Phase::Tracking;
                    self.tracking_started_at = Some(now);
                    self.supervisor.tracking_started(now);
                    tracing::info!(at = ?now, "tracking started");
                } else {
                    for wheel in Wheel::ALL {
                        let word = self.drives[wheel.index()].enabling_controlword();
                        self.send_drive_command(wheel, word, 0.0);
                    }
                }
            }
            Phase::Tracking | Phase::SafeStop { .. } => {}
        }
        if self.phase == Phase::Tracking
            && let Some(wheel) =
                Wheel::ALL.into_iter().find(|w| self.drives[w.index()].state() != Some(State::OperationEnabled))
        {
            self.safe_stop(StopReason::DriveLeftOperation { node: self.network.drive(wheel).get() });
        }
        if self.phase == Phase::Tracking {
            self.check_drive_feedback(now);
        }
        if self.phase == Phase::Tracking {
            let output = self.track(now);
            command = output.0;
            saturation = output.1;
            guarded = output.2;
            law_error = output.3;
            let position_error_m = self.estimator.pose().map(|estimate| {
                let reference = self.reference.state().pose;
                let (dx, dy) = (reference.x_m - estimate.x_m, reference.y_m - estimate.y_m);
                (dx * dx + dy * dy).sqrt()
            });
            let seen = Observation {
                now,
                magnet_forces_n: &self.magnet_forces_n,
                position_error_m,
                p_hat: self.p_hat,
                force_sensor_nodes: self.network.ids().force_sensors,
            };
            if let Decision::Stop(reason) = self.supervisor.check(&seen) {
                self.safe_stop(reason);
            }
        }
        if let Phase::SafeStop { .. } = self.phase {
            self.setpoints = WheelSetpoints::default();
            if self.last_sync_at.is_some() {
                for wheel in Wheel::ALL {
                    self.send_drive_command(wheel, Controlword::for_command(Command::QuickStop), 0.0);
                }
                self.reach_drives_off_operational(now);
            }
        }
        if self.phase != Phase::Configuring
            && !matches!(self.phase, Phase::SafeStop { reason: StopReason::ConfigurationFailed(_) })
        {
            let counter = self.sync_counter.as_mut().map(SyncCounter::advance);
            self.out.push_back(SyncFrame { counter }.encode());
            self.last_sync_at = Some(now);
        }
        if now >= self.next_heartbeat_at {
            let state = if self.phase == Phase::Configuring { NmtState::PreOperational } else { NmtState::Operational };
            self.out.push_back(HeartbeatFrame { node: self.network.controller(), state }.encode());
            self.next_heartbeat_at = now + Duration::from_millis(u64::from(self.config.network.heartbeat_period_ms));
        }
        self.telemetry = Telemetry {
            at_s: now.as_secs_f64(),
            phase: self.phase,
            trajectory_time_s: self.tracking_started_at.map(|start| now.saturating_sub(start).as_secs_f64()),
            reference: self.reference.state(),
            estimate: self.estimator.pose(),
            law_error,
            p_hat: self.p_hat,
            command,
            setpoints: self.setpoints,
            saturation,
            guarded,
            supervisor: self.supervisor.state(),
        };
    }

    /// The drives' TPDO1 is fresh and their speeds follow the set-points they were sent.
    fn check_drive_feedback(&mut self, now: Duration) {
        let config = *self.supervisor.config();
        let start = self.tracking_started_at.unwrap_or(now);
        for wheel in Wheel::ALL {
            let i = wheel.index();
            let node = self.network.drive(wheel).get();
            let missing = now.saturating_sub(self.status_seen_at[i].unwrap_or(start).max(start));
            if missing.as_secs_f64() > config.drive_pdo_timeout_s {
                let missing_ms = u32::try_from(missing.as_millis()).unwrap_or(u32::MAX);
                return self.safe_stop(StopReason::DrivePdoMissing { node, missing_ms });
            }
            // The set-point sent last cycle is the one the drive applied at the last SYNC.
            let commanded = match wheel.side() {
                Side::Right => self.setpoints.right_rad_s,
                Side::Left => self.setpoints.left_rad_s,
            };
            let deviation = self.drives[i].velocity_rad_s - commanded;
            if !(deviation.abs() <= config.max_setpoint_deviation_rad_s) {
                let since = *self.deviating_since[i].get_or_insert(now);
                if now.saturating_sub(since).as_secs_f64() > config.setpoint_deviation_time_s {
                    let deviation_milli_rad_s = (deviation * 1e3).clamp(-1e9, 1e9) as i32;
                    return self.safe_stop(StopReason::DriveNotFollowing { node, deviation_milli_rad_s });
                }
            } else {
                self.deviating_since[i] = None;
            }
        }
    }

    /// In safe stop: a drive its heartbeat reports pre-operational or stopped ignores RPDOs.
    /// Start it again by NMT and, where SDO works (pre-operational), write the quick-stop
    /// controlword; once per heartbeat period until it reports operational.
    fn reach_drives_off_operational(&mut self, now: Duration) {
        let period = Duration::from_millis(u64::from(self.config.network.heartbeat_period_ms));
        for wheel in Wheel::ALL {
            let i = wheel.index();
            let Some(state) = self.reported_states[i].and_then(ReportedState::of) else { continue };
            if now < self.next_recovery_at[i] {
                continue;
            }
            self.next_recovery_at[i] = now + period;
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
        self.counters.foreign_frames += 1;
        let policy = self.supervisor.config().foreign_masters.for_service(service);
        // The first of each service is logged; a storm of them is counted.
        let bit = 1 << service as u8;
        if self.foreign_services_seen & bit == 0 {
            self.foreign_services_seen |= bit;
            tracing::warn!(service = service.name(), cob_id, ?policy, "frame of another master");
        }
        match policy {
            ForeignFramePolicy::Warn => {}
            ForeignFramePolicy::Degrade => self
                .supervisor
                .degrade_for_good(format!("another master on the bus: {} (0x{cob_id:03X})", service.name())),
            ForeignFramePolicy::SafeStop => self.safe_stop(StopReason::ForeignMaster { service, cob_id }),
        }
    }

    fn drive_gave_up(&self, wheel: Wheel) -> bool {
        let view = &self.drives[wheel.index()];
        view.state() == Some(State::Fault) && view.fault_resets >= crate::master::MAX_FAULT_RESETS
    }

    fn ready_to_track(&self) -> bool {
        self.estimator.pose().is_some()
            && self.drives.iter().all(|d| d.state() == Some(State::OperationEnabled) && d.position_counts.is_some())
    }

    /// The tracking step: reference, estimate, law, slip estimate, wheel set-points.
    fn track(&mut self, now: Duration) -> (BodyTwist, Saturation, bool, TrackingError) {
        let dt_s = self.config.period.as_secs_f64();
        let start = self.tracking_started_at.unwrap_or(now);
        let reference = self.reference.advance_to(now.saturating_sub(start).as_secs_f64());
        let measured = self.measured_twist();
        let Some(estimate) = self.estimator.predicted(measured, now) else {
            return (BodyTwist::default(), Saturation::default(), false, TrackingError::default());
        };
        let output = self.law.compute(&LawInput { estimate, reference, dt_s });
        let wanted = WheelSetpoints::from_body(output.command, self.p_hat, &self.config.model);
        let (setpoints, saturation) = wanted.limited(self.setpoints, &self.config.limits, dt_s);
        self.setpoints = setpoints;
        // Freeze adaptation while a limit shapes the command: the error then says nothing
        // about slip, and integrating it would wind p̂ up to its bound.
        if self.config.law.law.estimates_slip() && !saturation.any() && output.p_hat_rate_per_s.is_finite() {
            self.p_hat = (self.p_hat + output.p_hat_rate_per_s * dt_s).clamp(1.0, self.config.law.p_max);
        }
        self.counters.tracking_cycles += 1;
        self.counters.guard_cycles += u64::from(output.guarded);
        self.counters.saturated_cycles += u64::from(saturation.any());
        for wheel in Wheel::ALL {
            let target = match wheel.side() {
                Side::Right => setpoints.right_rad_s,
                Side::Left => setpoints.left_rad_s,
            };
            self.send_drive_command(wheel, Controlword::for_command(Command::EnableOperation), target);
        }
        (output.command, saturation, output.guarded, output.error)
    }

    /// Body twist from the drives' velocity actual (eq. 9 with p̂).
    fn measured_twist(&self) -> BodyTwist {
        let speed = |wheel: Wheel| self.drives[wheel.index()].velocity_rad_s;
        let measured = WheelSetpoints {
            right_rad_s: 0.5 * (speed(Wheel::FrontRight) + speed(Wheel::RearRight)),
            left_rad_s: 0.5 * (speed(Wheel::FrontLeft) + speed(Wheel::RearLeft)),
        };
        measured.body_twist(self.p_hat, &self.config.model)
    }

    fn update_estimate(&mut self) {
        if let (Some(sampled_at), true) = (self.last_sync_at, self.drives.iter().all(|d| d.position_fresh)) {
            let positions = std::array::from_fn(|i| self.drives[i].position_counts.unwrap_or_default());
            let counts_per_rad = self.network.drive_units().position_counts_per_rad;
            self.estimator.on_wheel_positions(positions, counts_per_rad, sampled_at, self.p_hat);
            for drive in &mut self.drives {
                drive.position_fresh = false;
            }
        }
        for (fix, measured_at) in self.pending_fixes.drain(..) {
            match self.estimator.on_fix(fix, measured_at) {
                FixOutcome::Applied => self.supervisor.on_pose_fix(self.now),
                FixOutcome::Rejected { .. } | FixOutcome::Frozen => self.counters.pose_fixes_rejected += 1,
                FixOutcome::TooOld => {}
            }
        }
    }

    fn send_drive_command(&mut self, wheel: Wheel, controlword: Controlword, target_velocity_rad_s: f64) {
        let command = RobotMessage::DriveCommand(DriveCommand { wheel, controlword, target_velocity_rad_s });
        self.out.push_back(self.network.encode(&command));
    }

    /// Take one received frame. Undecodable frames are counted and returned as errors;
    /// frames the controller has no use for are ignored.
    pub fn handle(&mut self, frame: &Frame, now: Duration) -> Result<(), DecodeError> {
        self.now = now;
        let message = match self.network.decode(frame) {
            Ok(message) => message,
            Err(error) => {
                self.counters.decode_errors += 1;
                // A malformed frame of a master's service is still another master's.
                if let Some(service) = master_service(&self.network, frame) {
                    self.on_foreign_frame(service, frame.id().raw() as u16);
                }
                return Err(error);
            }
        };
        match message {
            RobotMessage::Heartbeat(heartbeat) => {
                // A boot-up is not a heartbeat: monitoring starts with the first real one.
                if heartbeat.state != NmtState::Initialising {
                    for monitor in &mut self.monitors {
                        monitor.record(heartbeat, now);
                    }
                } else if self.phase == Phase::Configuring {
                    self.configuration.on_boot_up(heartbeat.node);
                }
                if let Some(wheel) = self.network.wheel_of_drive(heartbeat.node) {
                    self.reported_states[wheel.index()] = Some(heartbeat.state);
                }
                let monitored = self.monitors.iter().any(|m| m.producer() == heartbeat.node);
                if let (true, Phase::Tracking, Some(state)) =
                    (monitored, self.phase, ReportedState::of(heartbeat.state))
                {
                    self.safe_stop(StopReason::NodeNotOperational { node: heartbeat.node.get(), state });
                }
            }
            RobotMessage::SdoResponse { server, response } => {
                if self.phase == Phase::Configuring
                    && let Err(failure) = self.configuration.on_response(server, response, now, &mut self.out)
                {
                    self.safe_stop(StopReason::ConfigurationFailed(failure));
                }
            }
            RobotMessage::DriveStatus(status) => {
                self.status_seen_at[status.wheel.index()] = Some(now);
                let view = &mut self.drives[status.wheel.index()];
                view.statusword = Some(status.statusword);
                view.velocity_rad_s = status.velocity_actual_rad_s;
            }
            RobotMessage::DrivePosition(position) => {
                let view = &mut self.drives[position.wheel.index()];
                view.position_counts = Some(position.position_counts);
                view.position_fresh = true;
            }
            RobotMessage::MagnetForces(forces) => {
                self.magnet_forces_n[forces.wheel.index()] = forces.group_forces_n;
                self.supervisor.on_forces(forces.wheel, forces.group_forces_n, now);
            }
            RobotMessage::PoseXy(xy) => self.pending_xy = Some(xy),
            RobotMessage::PoseHeading(heading) => match self.pending_xy.take() {
                Some(xy) => {
                    let measured_at = now.saturating_sub(Duration::from_secs_f64(heading.age_s));
                    self.pending_fixes.push((Pose::new(xy.x_m, xy.y_m, heading.heading_rad), measured_at));
                    self.counters.pose_fixes += 1;
                }
                None => self.counters.pose_fixes_unpaired += 1,
            },
            RobotMessage::Emcy(emcy) => {
                self.counters.emergencies += 1;
                let from_drive = self.network.wheel_of_drive(emcy.node).is_some();
                if from_drive && emcy.error_code != 0 {
                    match self.phase {
                        Phase::Tracking => self.safe_stop(StopReason::DriveEmergency {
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
    use cmor_protocol::cia402::Statusword;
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
