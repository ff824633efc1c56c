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

use cmor_protocol::cia301::NodeId;
use cmor_protocol::cia301::heartbeat::{ConsumerEntry, HeartbeatFrame, HeartbeatMonitor};
use cmor_protocol::cia301::nmt::{NmtCommand, NmtFrame, NmtState, NmtTarget};
use cmor_protocol::cia301::sync::{SyncCounter, SyncFrame};
use cmor_protocol::cia402::{Command, Controlword, State};
use cmor_protocol::robot::{
    CONTROLLER_NODE, DriveCommand, MAGNET_GROUPS, POSE_SOURCE_NODE, PoseXy, RobotMessage, Side, Wheel,
};
use cmor_protocol::{DecodeError, Frame};
use serde::Serialize;

use crate::config::{ControllerConfig, ControllerConfigError};
use crate::estimator::{FixOutcome, PoseEstimator};
use crate::laws::{Law, LawInput};
use crate::master::{ConfigurationClient, ConfigurationFailure, DriveView};
use crate::pose::{BodyTwist, Pose, TrackingError};
use crate::supervisor::{Decision, Observation, Supervisor, SupervisorState, Transition};
use crate::trajectory::{ReferenceGenerator, ReferenceState};
use crate::wheel_command::{Saturation, WheelSetpoints};

/// Why the controller stopped the robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StopReason {
    HeartbeatLost {
        node: u8,
    },
    /// A drive reported an emergency with this error code.
    DriveEmergency {
        node: u8,
        error_code: u16,
    },
    /// A drive left operation enabled while tracking.
    DriveLeftOperation {
        node: u8,
    },
    ConfigurationFailed(ConfigurationFailure),
    /// Enabling did not complete (a drive stayed faulted through its resets).
    EnableFailed {
        node: u8,
    },
    /// The program was asked to stop (SIGINT/SIGTERM).
    Requested,
    /// The supervisor: no pose fix for this long.
    PoseLost {
        age_ms: u32,
    },
    /// The supervisor: a wheel's force sensor stopped reporting.
    ForceSensorSilent {
        node: u8,
    },
    /// The supervisor: the force readings leave too little holding margin on the plane.
    AdhesionLow {
        margin_permille: i32,
    },
    TrackingErrorTooLarge {
        error_mm: u32,
    },
    SlipTooLarge {
        p_hat_permille: u32,
    },
    /// The supervisor: a force sensor reads beyond any magnet's pull.
    ForceImplausible {
        node: u8,
    },
    /// The supervisor: a force sensor repeated its reading exactly this many times in a row.
    ForceSensorStuck {
        node: u8,
        readings: u32,
    },
    /// The drives were not all enabled in time; `node` is the first that was not.
    EnableTimedOut {
        node: u8,
    },
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::HeartbeatLost { node } => write!(f, "heartbeat of node 0x{node:02X} lost"),
            Self::DriveEmergency { node, error_code } => {
                write!(f, "drive 0x{node:02X} emergency 0x{error_code:04X}")
            }
            Self::DriveLeftOperation { node } => {
                write!(f, "drive 0x{node:02X} left operation enabled")
            }
            Self::ConfigurationFailed(failure) => write!(f, "configuration failed: {failure}"),
            Self::EnableFailed { node } => write!(f, "drive 0x{node:02X} could not be enabled"),
            Self::Requested => write!(f, "stop requested"),
            Self::PoseLost { age_ms } => write!(f, "no pose fix for {age_ms} ms"),
            Self::ForceSensorSilent { node } => write!(f, "force sensor 0x{node:02X} silent"),
            Self::AdhesionLow { margin_permille } => {
                write!(f, "holding margin {:.3} below the limit", f64::from(*margin_permille) / 1e3)
            }
            Self::ForceImplausible { node } => write!(f, "force sensor 0x{node:02X} out of range"),
            Self::ForceSensorStuck { node, readings } => {
                write!(f, "force sensor 0x{node:02X} stuck: {readings} identical readings in a row")
            }
            Self::EnableTimedOut { node } => write!(f, "drive 0x{node:02X} not enabled in time"),
            Self::TrackingErrorTooLarge { error_mm } => write!(f, "tracking error {error_mm} mm beyond the limit"),
            Self::SlipTooLarge { p_hat_permille } => {
                write!(f, "slip estimate p̂ = {:.3} beyond the limit", f64::from(*p_hat_permille) / 1e3)
            }
        }
    }
}

/// Where the controller is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
#[serde(tag = "phase", rename_all = "snake_case")]
pub enum Phase {
    /// Writing each node's configuration by SDO (nodes pre-operational).
    Configuring,
    /// NMT started; enabling the drives and waiting for the first pose fix.
    Enabling,
    Tracking,
    /// Quick stop commanded to every drive.
    SafeStop {
        reason: StopReason,
    },
}

/// The controller's internal state after a cycle, for recording and metrics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct Telemetry {
    pub at_s: f64,
    pub phase: Phase,
    /// Trajectory time; `None` before tracking starts.
    pub trajectory_time_s: Option<f64>,
    pub reference: ReferenceState,
    pub estimate: Option<Pose>,
    /// The error the law acted on.
    pub law_error: TrackingError,
    pub p_hat: f64,
    pub command: BodyTwist,
    pub setpoints: WheelSetpoints,
    pub saturation: Saturation,
    pub guarded: bool,
    pub supervisor: SupervisorState,
}

/// Counters over the whole run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct ControllerCounters {
    pub cycles: u64,
    pub tracking_cycles: u64,
    pub guard_cycles: u64,
    pub saturated_cycles: u64,
    pub decode_errors: u64,
    pub pose_fixes: u64,
    pub pose_fixes_unpaired: u64,
    /// Fixes beyond the estimator's innovation gate.
    pub pose_fixes_rejected: u64,
    pub emergencies: u64,
}

#[derive(Debug)]
pub struct Controller {
    config: ControllerConfig,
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
}

impl Controller {
    pub fn new(config: ControllerConfig) -> Result<Self, ControllerConfigError> {
        config.validate()?;
        let timeout_ms = config.network.heartbeat_timeout_ms;
        let monitors = monitored_nodes()
            .into_iter()
            .map(|producer| HeartbeatMonitor::new(ConsumerEntry { producer, time_ms: timeout_ms }))
            .collect();
        let reference = ReferenceGenerator::new(config.trajectory, config.model.icr_offset_m);
        let p_hat = if config.law.law.estimates_slip() { config.law.p_initial } else { 1.0 };
        Ok(Self {
            phase: Phase::Configuring,
            out: VecDeque::new(),
            configuration: ConfigurationClient::new(&config.network),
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
            reference,
            tracking_started_at: None,
            p_hat,
            setpoints: WheelSetpoints::default(),
            magnet_forces_n: [[0.0; MAGNET_GROUPS]; 4],
            counters: ControllerCounters::default(),
            config,
        })
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    pub fn telemetry(&self) -> &Telemetry {
        &self.telemetry
    }

    pub fn counters(&self) -> ControllerCounters {
        self.counters
    }

    pub fn magnet_forces_n(&self, wheel: Wheel) -> [f64; MAGNET_GROUPS] {
        self.magnet_forces_n[wheel.index()]
    }

    pub fn poll_transmit(&mut self) -> Option<Frame> {
        self.out.pop_front()
    }

    /// Stop as on any fault: quick stop commanded to every drive from the next tick on.
    pub fn request_stop(&mut self) {
        self.safe_stop(StopReason::Requested);
    }

    /// The supervisor's changes of state so far.
    pub fn supervisor_transitions(&self) -> &[Transition] {
        self.supervisor.transitions()
    }

    fn safe_stop(&mut self, reason: StopReason) {
        if !matches!(self.phase, Phase::SafeStop { .. }) {
            tracing::warn!(%reason, "safe stop");
            self.phase = Phase::SafeStop { reason };
            self.supervisor.stopped(self.now, &reason);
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
                    self.out.push_back(
                        RobotMessage::Nmt(NmtFrame { command: NmtCommand::StartRemoteNode, target: NmtTarget::All })
                            .encode(),
                    );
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
                    self.safe_stop(StopReason::EnableFailed { node: wheel.drive_node().get() });
                } else if let (true, Some(wheel)) =
                    (enabling_s > self.supervisor.config().enable_timeout_s, not_enabled)
                {
                    self.safe_stop(StopReason::EnableTimedOut { node: wheel.drive_node().get() });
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
            self.safe_stop(StopReason::DriveLeftOperation { node: wheel.drive_node().get() });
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
            let seen = Observation { now, magnet_forces_n: &self.magnet_forces_n, position_error_m, p_hat: self.p_hat };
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
            }
        }
        if self.phase != Phase::Configuring
            && !matches!(self.phase, Phase::SafeStop { reason: StopReason::ConfigurationFailed(_) })
        {
            let counter = self.sync_counter.as_mut().map(SyncCounter::advance);
            self.out.push_back(RobotMessage::Sync(SyncFrame { counter }).encode());
            self.last_sync_at = Some(now);
        }
        if now >= self.next_heartbeat_at {
            let state = if self.phase == Phase::Configuring { NmtState::PreOperational } else { NmtState::Operational };
            self.out.push_back(RobotMessage::Heartbeat(HeartbeatFrame { node: CONTROLLER_NODE, state }).encode());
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

    fn drive_gave_up(&self, wheel: Wheel) -> bool {
        let view = &self.drives[wheel.index()];
        view.state() == Some(State::Fault) && view.fault_resets >= crate::master::MAX_FAULT_RESETS
    }

    fn ready_to_track(&self) -> bool {
        self.estimator.pose().is_some()
            && self.drives.iter().all(|d| d.state() == Some(State::OperationEnabled) && d.position_urad.is_some())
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
            let positions = std::array::from_fn(|i| self.drives[i].position_urad.unwrap_or_default());
            self.estimator.on_wheel_positions(positions, sampled_at, self.p_hat);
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
        self.out
            .push_back(RobotMessage::DriveCommand(DriveCommand { wheel, controlword, target_velocity_rad_s }).encode());
    }

    /// Take one received frame. Undecodable frames are counted and returned as errors;
    /// frames the controller has no use for are ignored.
    pub fn handle(&mut self, frame: &Frame, now: Duration) -> Result<(), DecodeError> {
        self.now = now;
        let message = RobotMessage::decode(frame).inspect_err(|_| self.counters.decode_errors += 1)?;
        match message {
            RobotMessage::Heartbeat(heartbeat) => {
                // A boot-up is not a heartbeat: monitoring starts with the first real one.
                if heartbeat.state != NmtState::Initialising {
                    for monitor in &mut self.monitors {
                        monitor.record(heartbeat, now);
                    }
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
                let view = &mut self.drives[status.wheel.index()];
                view.statusword = Some(status.statusword);
                view.velocity_rad_s = status.velocity_actual_rad_s;
            }
            RobotMessage::DrivePosition(position) => {
                let view = &mut self.drives[position.wheel.index()];
                view.position_urad = Some(position.position_actual_urad);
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
                let from_drive = Wheel::ALL.iter().any(|w| w.drive_node() == emcy.node);
                if from_drive && emcy.error_code != 0 && self.phase == Phase::Tracking {
                    self.safe_stop(StopReason::DriveEmergency { node: emcy.node.get(), error_code: emcy.error_code });
                }
            }
            RobotMessage::Nmt(_)
            | RobotMessage::Sync(_)
            | RobotMessage::SdoRequest { .. }
            | RobotMessage::DriveCommand(_) => {}
        }
        Ok(())
    }
}

/// The node ids the controller monitors by heartbeat.
pub fn monitored_nodes() -> Vec<NodeId> {
    Wheel::ALL.iter().flat_map(|w| [w.drive_node(), w.force_sensor_node()]).chain([POSE_SOURCE_NODE]).collect()
}
