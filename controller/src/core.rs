//! The fieldbus-independent controller: the pose estimator, the law, the reference and the
//! safety supervisor behind one cyclic interface. The fieldbus adapter beneath it (the CANopen
//! master, `controller.rs`) hands it what the drives, the force sensors and the pose source
//! reported — each drive's statusword, velocity and position, the magnets' forces, pose fixes
//! — and takes each drive's controlword and target velocity once per cycle. The start-up of the
//! bus (configuration, bring-up) and the bus's own faults (a lost heartbeat, an emergency,
//! another master) stay in the adapter, which tells the core when the bus is up and when it
//! must stop; everything here is the same code whichever bus carries it.
//!
//! A cycle: [`ControlCore::begin_cycle`] (the estimate takes the wheel positions sampled at
//! the bus's last sampling instant and the pose fixes received), the adapter's own checks,
//! then [`ControlCore::run_cycle`] (enabling, tracking or stopping: the drive commands, in the
//! order to send them, and the cycle's telemetry).

use std::time::Duration;

use cmor_protocol::cia301::NodeId;
use cmor_protocol::cia402::{Command, Controlword, State, Statusword};
use cmor_protocol::robot::{MAGNET_GROUPS, Side, Wheel};
use serde::Serialize;

use crate::config::ControllerConfig;
use crate::estimator::{FixOutcome, PoseEstimator};
use crate::laws::{Law, LawInput};
use crate::pose::{BodyTwist, Pose, TrackingError};
use crate::slip_filter::{SideIncrements, SlipEstimate, SlipFilter};
use crate::stop_reason::StopReason;
use crate::supervisor::{Decision, Observation, Supervisor, SupervisorState};
use crate::trajectory::{ReferenceGenerator, ReferenceState};
use crate::wheel_command::{Saturation, WheelSetpoints};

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
    /// The slip estimate p̂ (for a law on the slip filter, the side that slips most).
    pub p_hat: f64,
    /// The per-side slip filter's estimate (the `compensated` law acts on it); `None` before the first fix.
    pub slip: Option<SlipEstimate>,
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
    /// Gyro samples left out as frozen: the same rate as the samples before
    /// (20 and more in a row).
    pub gyro_samples_frozen: u64,
}

/// How often a faulted drive is reset during enabling before start-up gives up.
pub const MAX_FAULT_RESETS: u32 = 3;

/// What the controller knows of one drive, from its feedback.
#[derive(Debug, Clone, Copy, Default)]
pub struct DriveView {
    /// The last statusword.
    pub statusword: Option<Statusword>,
    /// The last velocity actual.
    pub velocity_rad_s: f64,
    /// The last position actual (the drive's counts, wraps).
    pub position_counts: Option<i32>,
    /// The last torque actual (per mille of rated torque, 0x6077).
    pub torque_permille: i16,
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

/// One drive's command of a cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveOutput {
    /// Which drive.
    pub wheel: Wheel,
    /// Its controlword.
    pub controlword: Controlword,
    /// Its target velocity at the wheel.
    pub target_velocity_rad_s: f64,
}

/// Who is who on the bus, for the stop reasons that name a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceIds {
    /// Each drive's node id, in wheel order.
    pub drives: [NodeId; 4],
    /// Each force sensor's node id, in wheel order.
    pub force_sensors: [NodeId; 4],
}

/// The fieldbus-independent controller (see the module's documentation).
#[derive(Debug)]
pub struct ControlCore {
    config: ControllerConfig,
    ids: DeviceIds,
    /// The drives' position counts per radian at the wheel.
    counts_per_rad: f64,
    phase: Phase,
    drives: [DriveView; 4],
    estimator: PoseEstimator,
    /// Per-side slip and creep, from the same encoders and fixes as the estimator.
    slip_filter: SlipFilter,
    /// The wheel positions the slip filter last had.
    slip_positions: Option<[i32; 4]>,
    /// The gyro's integrated angle as last received, and whether it came since the last step.
    gyro_angle_counts: Option<i32>,
    gyro_fresh: bool,
    /// The gyro's angle at the slip filter's last step (`None`: no reading then).
    slip_gyro_angle: Option<i32>,
    /// The gyro's last rate and how many samples in a row have read exactly it.
    gyro_last_rate: Option<f64>,
    gyro_same_rate_samples: u32,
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
    /// The time of the latest cycle or input, for the supervisor's log.
    now: Duration,
    enabling_since: Option<Duration>,
    /// Per drive: when its last status arrived.
    status_seen_at: [Option<Duration>; 4],
    /// Per drive: since when its velocity actual is away from its set-point.
    deviating_since: [Option<Duration>; 4],
    /// The bus came up during this cycle: enabling starts with the next.
    bus_up_this_cycle: bool,
}

/// The least per-side slip parameter the compensated law applies.
const MIN_SIDE_SLIP: f64 = 0.5;

/// Samples in a row with exactly the same rate after which the gyro is taken to be frozen (or
/// saturated at its range) and its turn is left out until the rate changes: a live gyro's
/// noise (mrad/s against a count of 1 µrad/s) never repeats a reading twice in a row but by
/// chance, and 20 times never.
pub const GYRO_FROZEN_AFTER_SAMPLES: u32 = 20;

/// The finest encoders' resolution from which the slip filter takes the gyro: 10 µrad per
/// count. The gyro's turn is compared with the wheels' predicted turn step by step; coarser
/// counts (a 4096-line encoder's 1.5 mrad against a 1 kHz step's few mrad) put their
/// quantisation into that prediction and not into the gyro's, and the filter takes it for a
/// slip (measured in the filter's tests: both sides' η driven to zero).
const GYRO_NEEDS_COUNTS_PER_RAD: f64 = 1e5;

impl ControlCore {
    /// A core for `config` (already validated), with the bus's `ids` and the drives' position
    /// counts per radian, before the bus is up.
    pub fn new(config: ControllerConfig, ids: DeviceIds, counts_per_rad: f64) -> Self {
        let reference = ReferenceGenerator::new(config.trajectory, config.model.icr_offset_m, config.period);
        let p_hat = if config.law.law.estimates_slip() { config.law.p_initial } else { 1.0 };
        Self {
            ids,
            counts_per_rad,
            phase: Phase::Configuring,
            drives: [DriveView::default(); 4],
            estimator: PoseEstimator::new(config.model).with_innovation_gate(config.supervisor.max_pose_innovation_m),
            slip_filter: SlipFilter::new(config.model, config.law.slip_filter),
            slip_positions: None,
            gyro_angle_counts: None,
            gyro_fresh: false,
            slip_gyro_angle: None,
            gyro_last_rate: None,
            gyro_same_rate_samples: 0,
            pending_fixes: Vec::new(),
            law: Law::new(&config.law, &config.model, config.trajectory.speed_m_s()),
            telemetry: Telemetry {
                at_s: 0.0,
                phase: Phase::Configuring,
                trajectory_time_s: None,
                reference: reference.state(),
                estimate: None,
                law_error: TrackingError::default(),
                p_hat,
                slip: None,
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
            bus_up_this_cycle: false,
            reference,
            tracking_started_at: None,
            p_hat,
            setpoints: WheelSetpoints::default(),
            magnet_forces_n: [[0.0; MAGNET_GROUPS]; 4],
            counters: ControllerCounters::default(),
            config,
        }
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

    /// The counters, for the adapter's own (frames, fixes, emergencies).
    pub fn counters_mut(&mut self) -> &mut ControllerCounters {
        &mut self.counters
    }

    /// The supervisor's rules.
    pub fn supervisor_config(&self) -> &crate::supervisor::SupervisorConfig {
        self.supervisor.config()
    }

    /// Stops: a quick stop commanded to every drive from now on, for `reason`.
    pub fn safe_stop(&mut self, reason: StopReason) {
        if !matches!(self.phase, Phase::SafeStop { .. }) {
            tracing::warn!(%reason, "safe stop");
            self.phase = Phase::SafeStop { reason };
            self.supervisor.stopped(&reason);
        }
    }

    /// The bus is up as of `now`: enabling the drives starts with the next cycle (the nodes
    /// are only now told to start).
    pub fn start_enabling(&mut self, now: Duration) {
        self.phase = Phase::Enabling;
        self.enabling_since = Some(now);
        self.bus_up_this_cycle = true;
    }

    /// Tracking goes on degraded for the rest of the run, for `cause`.
    pub fn degrade_for_good(&mut self, cause: String) {
        self.supervisor.degrade_for_good(cause);
    }

    /// A drive's status: its statusword and velocity actual, received at `now`.
    pub fn on_drive_status(&mut self, wheel: Wheel, statusword: Statusword, velocity_rad_s: f64, now: Duration) {
        self.now = now;
        self.status_seen_at[wheel.index()] = Some(now);
        let view = &mut self.drives[wheel.index()];
        view.statusword = Some(statusword);
        view.velocity_rad_s = velocity_rad_s;
    }

    /// A drive's position actual and torque actual, as sampled at the bus's sampling instant.
    pub fn on_drive_position(&mut self, wheel: Wheel, position_counts: i32, torque_permille: i16) {
        let view = &mut self.drives[wheel.index()];
        view.position_counts = Some(position_counts);
        view.torque_permille = torque_permille;
        view.position_fresh = true;
    }

    /// A wheel's magnet-group forces, received at `now`.
    pub fn on_forces(&mut self, wheel: Wheel, group_forces_n: [f64; MAGNET_GROUPS], now: Duration) {
        self.now = now;
        self.magnet_forces_n[wheel.index()] = group_forces_n;
        self.supervisor.on_forces(wheel, group_forces_n, now);
    }

    /// The gyro's sample: its rate and its integrated yaw angle (µrad counts, wrapping), as
    /// sampled at the bus's sampling instant with the drives' positions.
    pub fn on_gyro_sample(&mut self, yaw_rate_rad_s: f64, angle_counts: i32) {
        self.gyro_angle_counts = Some(angle_counts);
        self.gyro_fresh = true;
        let same = self.gyro_last_rate.replace(yaw_rate_rad_s) == Some(yaw_rate_rad_s);
        self.gyro_same_rate_samples = if same { self.gyro_same_rate_samples.saturating_add(1) } else { 0 };
        if self.gyro_same_rate_samples == GYRO_FROZEN_AFTER_SAMPLES {
            tracing::warn!(yaw_rate_rad_s, "the gyro's rate is frozen: its turn is left out until it changes");
        }
        if self.gyro_frozen() {
            self.counters.gyro_samples_frozen += 1;
        }
    }

    /// Whether the gyro has read the same rate too often in a row to be believed.
    fn gyro_frozen(&self) -> bool {
        self.gyro_same_rate_samples >= GYRO_FROZEN_AFTER_SAMPLES
    }

    /// A pose fix, measured at `measured_at`; the estimate takes it at the next cycle.
    pub fn on_pose_fix(&mut self, fix: Pose, measured_at: Duration) {
        self.pending_fixes.push((fix, measured_at));
        self.counters.pose_fixes += 1;
    }

    /// The cycle's start at `now`: the estimate takes the wheel positions sampled at
    /// `positions_sampled_at` (when every drive's is new) and the fixes received.
    pub fn begin_cycle(&mut self, now: Duration, positions_sampled_at: Option<Duration>) {
        self.now = now;
        self.counters.cycles += 1;
        if let (Some(sampled_at), true) = (positions_sampled_at, self.drives.iter().all(|d| d.position_fresh)) {
            let positions = std::array::from_fn(|i| self.drives[i].position_counts.unwrap_or_default());
            self.estimator.on_wheel_positions(positions, self.counts_per_rad, sampled_at, self.side_slips());
            if let Some(previous) = self.slip_positions.replace(positions) {
                let delta_rad: [f64; 4] =
                    std::array::from_fn(|i| f64::from(positions[i].wrapping_sub(previous[i])) / self.counts_per_rad);
                // Wheel::ALL order: front-left, front-right, rear-right, rear-left.
                let torque = |i: usize| f64::from(self.drives[i].torque_permille) / 1000.0;
                let increments = SideIncrements {
                    right_rad: 0.5 * (delta_rad[1] + delta_rad[2]),
                    left_rad: 0.5 * (delta_rad[0] + delta_rad[3]),
                    right_torque: 0.5 * (torque(1) + torque(2)),
                    left_torque: 0.5 * (torque(0) + torque(3)),
                    gyro_rad: self.gyro_step_rad(),
                };
                self.slip_filter.on_wheel_increments(increments, sampled_at);
            }
            for drive in &mut self.drives {
                drive.position_fresh = false;
            }
            self.slip_gyro_angle = self.gyro_angle_counts.filter(|_| self.gyro_fresh);
            self.gyro_fresh = false;
        }
        for (fix, measured_at) in self.pending_fixes.drain(..) {
            match self.estimator.on_fix(fix, measured_at) {
                FixOutcome::Applied => {
                    // The slip filter takes what the estimator's checks let through: a frozen
                    // localisation or a jump beyond its gate is not a fix for either.
                    self.slip_filter.on_fix(fix, measured_at);
                    self.supervisor.on_pose_fix(self.now)
                }
                FixOutcome::Rejected { .. } | FixOutcome::Frozen => self.counters.pose_fixes_rejected += 1,
                FixOutcome::TooOld => {}
            }
        }
    }

    /// The gyro's turn over this encoder step: from its angle at the last step to the one just
    /// received, where both came with their step's positions and the encoders are fine enough.
    fn gyro_step_rad(&self) -> Option<f64> {
        let (Some(previous), Some(now), true) = (self.slip_gyro_angle, self.gyro_angle_counts, self.gyro_fresh) else {
            return None;
        };
        (self.counts_per_rad >= GYRO_NEEDS_COUNTS_PER_RAD && !self.gyro_frozen())
            .then(|| f64::from(now.wrapping_sub(previous)) / cmor_protocol::robot::GYRO_ANGLE_COUNTS_PER_RAD)
    }

    /// The cycle's work at `now`: enabling, tracking or stopping. The drive commands to send,
    /// in order; a stop's quick-stop commands only where the bus can carry them yet
    /// (`stop_commands_reach`). Sets the cycle's telemetry.
    pub fn run_cycle(&mut self, now: Duration, stop_commands_reach: bool) -> Vec<DriveOutput> {
        let mut outputs = Vec::new();
        let mut command = BodyTwist::default();
        let mut saturation = Saturation::default();
        let mut guarded = false;
        let mut law_error = TrackingError::default();
        if self.phase == Phase::Enabling && !std::mem::take(&mut self.bus_up_this_cycle) {
            self.enable(now, &mut outputs);
        }
        if self.phase == Phase::Tracking
            && let Some(wheel) =
                Wheel::ALL.into_iter().find(|w| self.drives[w.index()].state() != Some(State::OperationEnabled))
        {
            self.safe_stop(StopReason::DriveLeftOperation { node: self.ids.drives[wheel.index()].get() });
        }
        if self.phase == Phase::Tracking {
            self.check_drive_feedback(now);
        }
        if self.phase == Phase::Tracking {
            let output = self.track(now, &mut outputs);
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
                p_hat: self.slip_seen(),
                force_sensor_nodes: self.ids.force_sensors,
            };
            if let Decision::Stop(reason) = self.supervisor.check(&seen) {
                self.safe_stop(reason);
            }
        }
        if let Phase::SafeStop { .. } = self.phase {
            self.setpoints = WheelSetpoints::default();
            if stop_commands_reach {
                for wheel in Wheel::ALL {
                    let controlword = Controlword::for_command(Command::QuickStop);
                    outputs.push(DriveOutput { wheel, controlword, target_velocity_rad_s: 0.0 });
                }
            }
        }
        self.telemetry = Telemetry {
            at_s: now.as_secs_f64(),
            phase: self.phase,
            trajectory_time_s: self.tracking_started_at.map(|start| now.saturating_sub(start).as_secs_f64()),
            reference: self.reference.state(),
            estimate: self.estimator.pose(),
            law_error,
            p_hat: self.slip_seen(),
            slip: self.slip_filter.estimate(),
            command,
            setpoints: self.setpoints,
            saturation,
            guarded,
            supervisor: self.supervisor.state(),
        };
        outputs
    }

    /// Enabling: each drive one step towards operation enabled, until all are and a pose fix
    /// came; a drive that faults too often or takes too long stops the run.
    fn enable(&mut self, now: Duration, outputs: &mut Vec<DriveOutput>) {
        let enabling_s = now.saturating_sub(self.enabling_since.unwrap_or(now)).as_secs_f64();
        let not_enabled =
            Wheel::ALL.into_iter().find(|w| self.drives[w.index()].state() != Some(State::OperationEnabled));
        if let Some(wheel) = Wheel::ALL.into_iter().find(|w| self.drive_gave_up(*w)) {
            self.safe_stop(StopReason::EnableFailed { node: self.ids.drives[wheel.index()].get() });
        } else if let (true, Some(wheel)) = (enabling_s > self.supervisor.config().enable_timeout_s, not_enabled) {
            self.safe_stop(StopReason::EnableTimedOut { node: self.ids.drives[wheel.index()].get() });
        } else if self.ready_to_track() {
            self.phase = Phase::Tracking;
            self.tracking_started_at = Some(now);
            self.supervisor.tracking_started(now);
            tracing::info!(at = ?now, "tracking started");
        } else {
            for wheel in Wheel::ALL {
                let controlword = self.drives[wheel.index()].enabling_controlword();
                outputs.push(DriveOutput { wheel, controlword, target_velocity_rad_s: 0.0 });
            }
        }
    }

    /// The drives' status is fresh and their speeds follow the set-points they were sent.
    fn check_drive_feedback(&mut self, now: Duration) {
        let config = *self.supervisor.config();
        let start = self.tracking_started_at.unwrap_or(now);
        for wheel in Wheel::ALL {
            let i = wheel.index();
            let node = self.ids.drives[i].get();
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

    fn drive_gave_up(&self, wheel: Wheel) -> bool {
        let view = &self.drives[wheel.index()];
        view.state() == Some(State::Fault) && view.fault_resets >= MAX_FAULT_RESETS
    }

    fn ready_to_track(&self) -> bool {
        self.estimator.pose().is_some()
            && self.drives.iter().all(|d| d.state() == Some(State::OperationEnabled) && d.position_counts.is_some())
    }

    /// The tracking step: reference, estimate, law, slip estimate, wheel set-points.
    fn track(&mut self, now: Duration, outputs: &mut Vec<DriveOutput>) -> (BodyTwist, Saturation, bool, TrackingError) {
        let dt_s = self.config.period.as_secs_f64();
        let start = self.tracking_started_at.unwrap_or(now);
        let reference = self.reference.advance_to(now.saturating_sub(start).as_secs_f64());
        let slip = self.slip_filter.estimate().map(|slip| slip.trusted());
        let on_slip_filter = self.config.law.law.uses_slip_filter();
        let estimate = if on_slip_filter {
            self.slip_filter.pose_at(now)
        } else {
            self.estimator.predicted(self.measured_twist(), now)
        };
        let Some(estimate) = estimate else {
            return (BodyTwist::default(), Saturation::default(), false, TrackingError::default());
        };
        let output = self.law.compute(&LawInput { estimate, reference, dt_s, slip });
        let [p_right, p_left] = self.side_slips();
        let wanted = WheelSetpoints::from_body_per_side(output.command, p_right, p_left, &self.config.model);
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
            let controlword = Controlword::for_command(Command::EnableOperation);
            outputs.push(DriveOutput { wheel, controlword, target_velocity_rad_s: target });
        }
        (output.command, saturation, output.guarded, output.error)
    }

    /// The slip parameter the law acts on, for the supervisor's limit and the telemetry: p̂,
    /// or for a law on the slip filter the side that slips most (the mean of the two sides
    /// would hide a side spinning).
    fn slip_seen(&self) -> f64 {
        if !self.config.law.law.uses_slip_filter() {
            return self.p_hat;
        }
        // The filter's own estimate, not what the law trusts of it: a surge makes the filter
        // unsure, and the law's caution must not hide it from the supervisor.
        self.slip_filter.estimate().map_or(1.0, |slip| {
            if slip.p_right.is_finite() && slip.p_left.is_finite() { slip.p_right.max(slip.p_left) } else { 1.0 }
        })
    }

    /// Body twist from the drives' velocity actual (eq. 9 with each side's slip).
    fn measured_twist(&self) -> BodyTwist {
        let speed = |wheel: Wheel| self.drives[wheel.index()].velocity_rad_s;
        let measured = WheelSetpoints {
            right_rad_s: 0.5 * (speed(Wheel::FrontRight) + speed(Wheel::RearRight)),
            left_rad_s: 0.5 * (speed(Wheel::FrontLeft) + speed(Wheel::RearLeft)),
        };
        let [right, left] = self.side_slips();
        let measured =
            WheelSetpoints { right_rad_s: measured.right_rad_s / right, left_rad_s: measured.left_rad_s / left };
        measured.body_twist(1.0, &self.config.model)
    }

    /// Each side's slip parameter, for the set-points (eq. 22) and the pose estimator's odometry:
    /// p̂ on both sides, or for a law on the slip filter the sides' slips as the law trusts
    /// them, within the range a drive can be trusted to have (a wheel that turns less than half
    /// as fast as the ground passes is not rolling). The supervisor's tracking error is the
    /// estimator's: with p = 1 it would drift by the whole slip between fixes.
    fn side_slips(&self) -> [f64; 2] {
        if !self.config.law.law.uses_slip_filter() {
            return [self.p_hat; 2];
        }
        let Some(slip) = self.slip_filter.estimate().map(|slip| slip.trusted()) else { return [1.0; 2] };
        let p = |p_i: f64| if p_i.is_finite() { p_i.clamp(MIN_SIDE_SLIP, self.config.law.p_max) } else { 1.0 };
        [p(slip.p_right), p(slip.p_left)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::master::QUICK_STOP_OPTION;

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

    #[test]
    fn a_gyro_repeating_its_rate_twenty_times_is_left_out_until_its_rate_changes() {
        let text = "control_period_s = 0.001\n[trajectory]\nkind = \"circle\"\nradius_m = 1.5\nspeed_m_s = 1.0\n";
        let config = crate::config_file::ControllerFile::from_text(text, std::path::Path::new("c.toml")).unwrap();
        let ids = DeviceIds { drives: [NodeId::from_const(1); 4], force_sensors: [NodeId::from_const(0x11); 4] };
        let mut core = ControlCore::new(config, ids, 1e6);
        let step = |core: &mut ControlCore, rate: f64, angle: i32| {
            core.on_gyro_sample(rate, angle);
            let turn = core.gyro_step_rad();
            core.slip_gyro_angle = core.gyro_angle_counts;
            core.gyro_fresh = false;
            turn
        };
        step(&mut core, 0.5, 0);
        for k in 1..20 {
            assert_eq!(step(&mut core, 0.5, 500 * k), Some(5e-4), "repeat {k}");
        }
        // The 20th repeat of exactly 0.5 rad/s: frozen.
        assert_eq!(step(&mut core, 0.5, 10_000), None);
        assert_eq!(core.counters().gyro_samples_frozen, 1);
        assert_eq!(step(&mut core, 0.500_001, 10_500), Some(5e-4), "a new rate is believed again");
    }
}
