//! The safety supervisor: what the controller does when something goes wrong on the wall.
//!
//! ```text
//!   Boot ──tracking starts──▶ Tracking ──pose stale > degrade_after──▶ Degraded
//!     │                          │  ▲                                     │
//!     │                          │  └────────── pose fixes again ─────────┘
//!     └──────────── any stop rule ──┴──────────────▶ SafeStop ◀── any stop rule, or pose
//!                                                               stale > stop_after
//! ```
//!
//! Rules, checked every control cycle while tracking (reaction time: the cycle after the
//! condition is seen, plus the drives' quick stop):
//!
//! | rule | condition | reaction |
//! |---|---|---|
//! | pose stale | no accepted pose fix for `pose_degrade_after_s` | Degraded: track on odometry |
//! | pose lost | no accepted pose fix for `pose_stop_after_s` | SafeStop |
//! | adhesion low | estimated holding margin `1 − m·g·sin α / (μ·(m·g·cos α + ΣF_magnets))` below `min_holding_margin` on `adhesion_samples` force readings in a row | SafeStop, before the robot slides |
//! | force sensor silent | no reading from a wheel's force sensor for `force_timeout_s` | SafeStop |
//! | force implausible | a group reads above `max_plausible_group_force_n` (out of range) | SafeStop |
//! | force sensor stuck | a wheel's three groups read the same, bit for bit, `max_identical_force_readings` readings in a row (off unless configured) | SafeStop |
//! | enable timeout | the drives not all enabled `enable_timeout_s` after NMT start | SafeStop |
//! | tracking error | estimated position error beyond `max_tracking_error_m` | SafeStop |
//! | slip estimate | p̂ beyond `max_p_hat` | SafeStop |
//! | drive fault, heartbeat loss, drive leaving operation | (the CANopen master's) | SafeStop, all drives quick-stopped |
//! | node not operational | a monitored node's heartbeat reports pre-operational, stopped or a boot-up while tracking | SafeStop |
//! | drive PDO missing | no TPDO1 (statusword) from a drive for `drive_pdo_timeout_s` (it is due at every SYNC) | SafeStop |
//! | drive not following | a drive's velocity actual differs from the set-point it was sent by more than `max_setpoint_deviation_rad_s` for `setpoint_deviation_time_s` | SafeStop |
//! | foreign master | an NMT command, SYNC, RPDO or SDO request the controller did not send (it is the only master on its bus, and a CAN socket does not hear its own frames) | per `foreign_masters`: warn, degrade or SafeStop (defaults: SafeStop for NMT, SYNC, RPDO and SDO writes to objects the controller configured; warn for other SDO) |
//!
//! The safe stop reaches a drive by every path its NMT state leaves open: the quick stop by
//! RPDO every cycle; a drive reported pre-operational or stopped is started again by NMT and,
//! where pre-operational, sent the quick-stop controlword by SDO (0x6040), every heartbeat
//! period until it is back. At start-up every drive is configured to quick stop on its own
//! when it loses its master (abort connection option 0x6007 = 3), for the paths the
//! controller has no part in.
//!
//! A fix is accepted when it lies within `max_pose_innovation_m` of the estimate (the
//! estimator's gate): jumps and a frozen localisation the robot drives away from are
//! rejected, and rejected for long enough they degrade and then stop the robot. The price of
//! the gate: after a real slide beyond it the fixes are rejected too, and the robot stops.
//!
//! SafeStop is final: a robot stopped on a wall is recovered by its operator, not by itself.
//! (Fault resets are bounded separately, during enabling: see `core::MAX_FAULT_RESETS`.)
//! The rules that need mission knowledge (the plane's tilt, the error and slip limits) are off
//! unless configured. Every transition is kept with its time and cause.

use cmor_config_file::ConfigError;
use std::time::Duration;

use cmor_protocol::cia301::NodeId;
use cmor_protocol::robot::{MAGNET_GROUPS, Wheel};
use serde::{Deserialize, Serialize};

use crate::stop_reason::StopReason;

/// Standard gravity.
const GRAVITY_M_S2: f64 = 9.80665;

/// `[supervisor]`: the safety supervisor's rules and their thresholds.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// No pose fix for this long: track on odometry alone (degraded).
    pub pose_degrade_after_s: f64,
    /// No pose fix for this long: safe stop.
    pub pose_stop_after_s: f64,
    /// The plane the robot is on, as the mission knows it; the adhesion rule is off without it.
    pub plane_tilt_deg: Option<f64>,
    /// Robot plus payload.
    pub robot_mass_kg: f64,
    /// The friction coefficient the mission plans with (a lower bound of the surface's).
    pub assumed_mu: f64,
    /// Holding margin below which the adhesion rule stops the robot.
    pub min_holding_margin: f64,
    /// Consecutive low readings (of every wheel's sensor) before the adhesion rule fires.
    pub adhesion_samples: u32,
    /// A node that still sends heartbeats but no readings (a silent node is caught sooner by
    /// its heartbeat's 150 ms consumer time).
    pub force_timeout_s: f64,
    /// A reading above this is a sensor fault, not adhesion.
    pub max_plausible_group_force_n: f64,
    /// The drives are to be enabled within this of start-up.
    pub enable_timeout_s: f64,
    /// A position error beyond this stops the robot; none: no such rule.
    pub max_tracking_error_m: Option<f64>,
    /// A slip estimate beyond this stops the robot; none: no such rule.
    pub max_p_hat: Option<f64>,
    /// The estimator's gate on pose fixes; none accepts every fix.
    pub max_pose_innovation_m: Option<f64>,
    /// Readings in a row, each the same as the one before in all three groups bit for bit,
    /// after which a wheel's force sensor counts as stuck: a live sensor's noise moves at
    /// least one group. Off unless configured, because a noiseless sensor on a robot that
    /// stands still reads the same too.
    pub max_identical_force_readings: Option<u32>,
    /// A drive's TPDO1 is due at every SYNC: this long without one is a fault.
    pub drive_pdo_timeout_s: f64,
    /// A drive whose velocity actual is this far from its set-point …
    pub max_setpoint_deviation_rad_s: f64,
    /// … for this long does not follow it.
    pub setpoint_deviation_time_s: f64,
    /// What frames of another master on the bus lead to.
    pub foreign_masters: ForeignMasterPolicy,
}

/// What the supervisor does when it sees a frame of a service only the controller may use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ForeignFramePolicy {
    /// Log it and count it.
    Warn,
    /// Track on, but degraded for the rest of the run.
    Degrade,
    /// Stop the robot.
    SafeStop,
}

/// `[supervisor.foreign_masters]`: the policy for each service of another master.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ForeignMasterPolicy {
    /// An NMT command.
    pub nmt: ForeignFramePolicy,
    /// A SYNC.
    pub sync: ForeignFramePolicy,
    /// A drive command (RPDO) the controller did not send.
    pub rpdo: ForeignFramePolicy,
    /// An SDO request to one of the controller's nodes …
    pub sdo: ForeignFramePolicy,
    /// … that writes an object the controller configured (heartbeat, abort connection, …).
    pub sdo_configured_object: ForeignFramePolicy,
}

impl Default for ForeignMasterPolicy {
    fn default() -> Self {
        use ForeignFramePolicy::{SafeStop, Warn};
        Self { nmt: SafeStop, sync: SafeStop, rpdo: SafeStop, sdo: Warn, sdo_configured_object: SafeStop }
    }
}

/// The services another master may be caught using.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ForeignService {
    /// NMT commands.
    Nmt,
    /// SYNC.
    Sync,
    /// Drive commands (RPDOs).
    Rpdo,
    /// SDO requests to the controller's nodes.
    Sdo,
    /// SDO writes to objects the controller configured.
    SdoConfiguredObject,
}

impl ForeignService {
    /// How a log line names it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Nmt => "NMT command",
            Self::Sync => "SYNC",
            Self::Rpdo => "RPDO",
            Self::Sdo => "SDO request",
            Self::SdoConfiguredObject => "SDO write to a configured object",
        }
    }
}

impl ForeignMasterPolicy {
    /// The policy for `service`.
    pub fn for_service(&self, service: ForeignService) -> ForeignFramePolicy {
        match service {
            ForeignService::Nmt => self.nmt,
            ForeignService::Sync => self.sync,
            ForeignService::Rpdo => self.rpdo,
            ForeignService::Sdo => self.sdo,
            ForeignService::SdoConfiguredObject => self.sdo_configured_object,
        }
    }
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            pose_degrade_after_s: 0.5,
            pose_stop_after_s: 2.0,
            plane_tilt_deg: None,
            robot_mass_kg: 70.0,
            assumed_mu: 0.5,
            min_holding_margin: 0.2,
            adhesion_samples: 3,
            force_timeout_s: 0.3,
            max_plausible_group_force_n: 3000.0,
            enable_timeout_s: 5.0,
            max_tracking_error_m: None,
            max_p_hat: None,
            max_pose_innovation_m: Some(0.2),
            max_identical_force_readings: None,
            drive_pdo_timeout_s: 0.05,
            max_setpoint_deviation_rad_s: 3.0,
            setpoint_deviation_time_s: 0.3,
            foreign_masters: ForeignMasterPolicy::default(),
        }
    }
}

impl SupervisorConfig {
    pub(crate) fn validate(&self) -> Result<(), ConfigError> {
        let key = |k: &str| format!("supervisor.{k}");
        let positive = [
            ("pose_degrade_after_s", self.pose_degrade_after_s),
            ("pose_stop_after_s", self.pose_stop_after_s),
            ("robot_mass_kg", self.robot_mass_kg),
            ("assumed_mu", self.assumed_mu),
            ("force_timeout_s", self.force_timeout_s),
            ("max_plausible_group_force_n", self.max_plausible_group_force_n),
            ("enable_timeout_s", self.enable_timeout_s),
            ("drive_pdo_timeout_s", self.drive_pdo_timeout_s),
            ("max_setpoint_deviation_rad_s", self.max_setpoint_deviation_rad_s),
            ("setpoint_deviation_time_s", self.setpoint_deviation_time_s),
        ];
        for (name, value) in positive {
            if !(value > 0.0 && value.is_finite()) {
                return Err(ConfigError::new(key(name), format!("{value} must be > 0")));
            }
        }
        if self.pose_stop_after_s < self.pose_degrade_after_s {
            return Err(ConfigError::new(key("pose_stop_after_s"), "must not be shorter than pose_degrade_after_s"));
        }
        if let Some(tilt) = self.plane_tilt_deg
            && !(0.0..=180.0).contains(&tilt)
        {
            return Err(ConfigError::new(key("plane_tilt_deg"), format!("{tilt} is outside 0..=180")));
        }
        if !(self.min_holding_margin < 1.0 && self.min_holding_margin.is_finite()) {
            return Err(ConfigError::new(
                key("min_holding_margin"),
                format!("{} must be < 1", self.min_holding_margin),
            ));
        }
        if self.adhesion_samples == 0 {
            return Err(ConfigError::new(key("adhesion_samples"), "must be ≥ 1"));
        }
        if self.max_identical_force_readings == Some(0) {
            return Err(ConfigError::new(key("max_identical_force_readings"), "must be ≥ 1"));
        }
        for (name, limit) in [
            ("max_tracking_error_m", self.max_tracking_error_m),
            ("max_p_hat", self.max_p_hat),
            ("max_pose_innovation_m", self.max_pose_innovation_m),
        ] {
            if let Some(limit) = limit
                && !(limit > 0.0 && limit.is_finite())
            {
                return Err(ConfigError::new(key(name), format!("{limit} must be > 0")));
            }
        }
        Ok(())
    }

    /// The holding margin the force readings promise on the configured plane.
    pub fn estimated_holding_margin(&self, magnet_forces_n: &[[f64; MAGNET_GROUPS]; 4]) -> Option<f64> {
        let tilt = self.plane_tilt_deg?.to_radians();
        let weight_n = self.robot_mass_kg * GRAVITY_M_S2;
        let pull_n: f64 = magnet_forces_n.iter().flatten().sum();
        let available_n = self.assumed_mu * (weight_n * tilt.cos() + pull_n).max(0.0);
        let needed_n = weight_n * tilt.sin().abs();
        Some(if available_n > 0.0 { 1.0 - needed_n / available_n } else { f64::NEG_INFINITY })
    }
}

/// The supervisor's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, strum::IntoStaticStr)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum SupervisorState {
    /// Before tracking.
    #[default]
    Boot,
    /// Tracking with pose fixes.
    Tracking,
    /// Tracking on odometry alone: the pose source is stale.
    Degraded,
    /// Stopped, for good.
    SafeStop,
}

impl SupervisorState {
    /// The name a run's metrics give it (`safe_stop`).
    pub fn name(self) -> &'static str {
        self.into()
    }
}

/// What the supervisor wants of the controller this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// Go on.
    Continue,
    /// Stop, for this reason.
    Stop(StopReason),
}

/// What a cycle shows the supervisor.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// The cycle's time.
    pub now: Duration,
    /// Each wheel's three magnet-group forces.
    pub magnet_forces_n: &'a [[f64; MAGNET_GROUPS]; 4],
    /// The estimate's distance from the reference, while tracking.
    pub position_error_m: Option<f64>,
    /// The slip estimate.
    pub p_hat: f64,
    /// The force sensors' node ids, in wheel order, to name one in a stop.
    pub force_sensor_nodes: [NodeId; 4],
}

/// The safety supervisor: what the cycle shows, against its rules, decides tracking on,
/// degraded or a safe stop.
#[derive(Debug, Clone)]
pub struct Supervisor {
    config: SupervisorConfig,
    state: SupervisorState,
    last_fix_at: Option<Duration>,
    force_seen_at: [Option<Duration>; 4],
    /// Consecutive force readings with a low margin.
    low_margin_readings: u32,
    /// Each wheel's last reading, and how many readings in a row have repeated it exactly.
    last_forces_n: [Option<[f64; MAGNET_GROUPS]>; 4],
    identical_readings: [u32; 4],
    fresh_forces: bool,
    /// Why the run is degraded for good (a foreign master under the `degrade` policy).
    degraded_for_good: Option<String>,
}

impl Supervisor {
    /// A supervisor with `config`'s rules, in boot.
    pub fn new(config: SupervisorConfig) -> Self {
        Self {
            config,
            state: SupervisorState::Boot,
            last_fix_at: None,
            force_seen_at: [None; 4],
            low_margin_readings: 0,
            last_forces_n: [None; 4],
            identical_readings: [0; 4],
            fresh_forces: false,
            degraded_for_good: None,
        }
    }

    /// Where it is.
    pub fn state(&self) -> SupervisorState {
        self.state
    }

    /// A pose fix arrived at `now`.
    pub fn on_pose_fix(&mut self, now: Duration) {
        self.last_fix_at = Some(now);
    }

    /// A force sensor's reading of its magnet groups arrived.
    pub fn on_forces(&mut self, wheel: Wheel, group_forces_n: [f64; MAGNET_GROUPS], now: Duration) {
        let i = wheel.index();
        self.force_seen_at[i] = Some(now);
        // Compared as bits: the wire's 0.1 N counts come back as the same f64 each time.
        let same = self.last_forces_n[i].is_some_and(|last| last.map(f64::to_bits) == group_forces_n.map(f64::to_bits));
        self.identical_readings[i] = if same { self.identical_readings[i] + 1 } else { 0 };
        self.last_forces_n[i] = Some(group_forces_n);
        self.fresh_forces = true;
    }

    fn enter(&mut self, to: SupervisorState, cause: String) {
        if self.state != to {
            if to == SupervisorState::Tracking {
                tracing::info!(from = self.state.name(), to = to.name(), %cause, "supervisor");
            } else {
                tracing::warn!(from = self.state.name(), to = to.name(), %cause, "supervisor");
            }
            self.state = to;
        }
    }

    /// Its rules.
    pub fn config(&self) -> &SupervisorConfig {
        &self.config
    }

    /// Tracking began at `now`.
    pub fn tracking_started(&mut self, now: Duration) {
        // Staleness counts from the start of tracking, not from boot.
        self.force_seen_at = self.force_seen_at.map(|seen| seen.or(Some(now)));
        self.last_fix_at = self.last_fix_at.or(Some(now));
        self.enter(SupervisorState::Tracking, "tracking started".into());
    }

    /// Degraded from now to the end of the run, whatever the pose does.
    pub fn degrade_for_good(&mut self, cause: String) {
        if matches!(self.state, SupervisorState::Tracking | SupervisorState::Degraded) {
            self.degraded_for_good.get_or_insert_with(|| cause.clone());
            if self.state == SupervisorState::Degraded {
                // Already degraded (a stale pose): the cause is kept in the log.
                tracing::warn!(%cause, "supervisor: degraded for the rest of the run");
            }
            self.enter(SupervisorState::Degraded, cause);
        }
    }

    /// The controller stopped (by a rule here or by the CANopen master's).
    pub fn stopped(&mut self, reason: &StopReason) {
        self.enter(SupervisorState::SafeStop, reason.to_string());
    }

    /// Check every rule; called once per cycle while tracking.
    pub fn check(&mut self, seen: &Observation<'_>) -> Decision {
        if !matches!(self.state, SupervisorState::Tracking | SupervisorState::Degraded) {
            return Decision::Continue;
        }
        let c = self.config;
        let now = seen.now;
        let since = |at: Option<Duration>| now.saturating_sub(at.unwrap_or(now)).as_secs_f64();
        let pose_age_s = since(self.last_fix_at);
        if pose_age_s > c.pose_stop_after_s {
            return Decision::Stop(StopReason::PoseLost { age_ms: (pose_age_s * 1e3) as u32 });
        }
        if pose_age_s > c.pose_degrade_after_s {
            self.enter(SupervisorState::Degraded, format!("no pose fix for {:.0} ms", pose_age_s * 1e3));
        } else if self.state == SupervisorState::Degraded && self.degraded_for_good.is_none() {
            self.enter(SupervisorState::Tracking, "pose fixes again".into());
        }
        if let Some(wheel) = Wheel::ALL.into_iter().find(|w| since(self.force_seen_at[w.index()]) > c.force_timeout_s) {
            return Decision::Stop(StopReason::ForceSensorSilent {
                node: seen.force_sensor_nodes[wheel.index()].get(),
            });
        }
        let implausible = seen
            .magnet_forces_n
            .iter()
            .position(|groups| groups.iter().any(|f| !(*f <= c.max_plausible_group_force_n)));
        if let Some(i) = implausible {
            return Decision::Stop(StopReason::ForceImplausible { node: seen.force_sensor_nodes[i].get() });
        }
        if let Some(limit) = c.max_identical_force_readings
            && let Some(i) = self.identical_readings.iter().position(|n| *n >= limit)
        {
            let node = seen.force_sensor_nodes[i].get();
            return Decision::Stop(StopReason::ForceSensorStuck { node, readings: self.identical_readings[i] });
        }
        if std::mem::take(&mut self.fresh_forces)
            && let Some(margin) = c.estimated_holding_margin(seen.magnet_forces_n)
        {
            self.low_margin_readings = if margin < c.min_holding_margin { self.low_margin_readings + 1 } else { 0 };
            if self.low_margin_readings >= c.adhesion_samples {
                return Decision::Stop(StopReason::AdhesionLow { margin_permille: (margin * 1e3).max(-1e6) as i32 });
            }
        }
        if let (Some(limit), Some(error)) = (c.max_tracking_error_m, seen.position_error_m)
            && error > limit
        {
            return Decision::Stop(StopReason::TrackingErrorTooLarge { error_mm: (error * 1e3) as u32 });
        }
        if let Some(limit) = c.max_p_hat
            && seen.p_hat > limit
        {
            return Decision::Stop(StopReason::SlipTooLarge { p_hat_permille: (seen.p_hat * 1e3) as u32 });
        }
        Decision::Continue
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SENSORS: [NodeId; 4] = cmor_protocol::network::NodeIds::CMOR.force_sensors;

    const MS: fn(u64) -> Duration = Duration::from_millis;

    fn started(config: SupervisorConfig) -> Supervisor {
        let mut supervisor = Supervisor::new(config);
        supervisor.tracking_started(MS(0));
        supervisor
    }

    fn observe(supervisor: &mut Supervisor, at_ms: u64, forces_n: f64) -> Decision {
        let forces = [[forces_n; MAGNET_GROUPS]; 4];
        supervisor.check(&Observation {
            now: MS(at_ms),
            magnet_forces_n: &forces,
            position_error_m: Some(0.0),
            p_hat: 1.0,
            force_sensor_nodes: SENSORS,
        })
    }

    /// Readings that change every time, as a noisy live sensor's do.
    fn live_reading(at_ms: u64) -> [f64; MAGNET_GROUPS] {
        [400.0 + (at_ms % 7) as f64 * 0.1, 400.0, 400.0]
    }

    fn feed(supervisor: &mut Supervisor, at_ms: u64) {
        supervisor.on_pose_fix(MS(at_ms));
        for wheel in Wheel::ALL {
            supervisor.on_forces(wheel, live_reading(at_ms), MS(at_ms));
        }
    }

    #[test]
    fn a_stale_pose_degrades_then_recovers_then_stops_when_it_stays_away() {
        let mut supervisor = started(SupervisorConfig::default());
        // Each change of state, as the controller's telemetry shows it.
        let mut states = vec![(supervisor.state(), 0)];
        let mut note = |supervisor: &Supervisor, ms: u64| {
            if states.last().map(|(state, _)| *state) != Some(supervisor.state()) {
                states.push((supervisor.state(), ms));
            }
        };
        for ms in (0..=400).step_by(10) {
            feed(&mut supervisor, ms);
            assert_eq!(observe(&mut supervisor, ms, 400.0), Decision::Continue);
            note(&supervisor, ms);
        }
        // Forces keep coming, fixes stop after 400 ms.
        let mut stop = None;
        for ms in (410..=3100).step_by(10) {
            for wheel in Wheel::ALL {
                supervisor.on_forces(wheel, live_reading(ms), MS(ms));
            }
            if ms == 1000 {
                assert_eq!(supervisor.state(), SupervisorState::Degraded);
                supervisor.on_pose_fix(MS(ms));
            }
            let decision = observe(&mut supervisor, ms, 400.0);
            note(&supervisor, ms);
            if let Decision::Stop(reason) = decision {
                stop = Some((ms, reason));
                break;
            }
        }
        assert_eq!(
            states,
            [
                (SupervisorState::Tracking, 0),
                (SupervisorState::Degraded, 910),
                (SupervisorState::Tracking, 1000),
                (SupervisorState::Degraded, 1510),
            ]
        );
        // 2 s without a fix after the one at 1000 ms.
        assert_eq!(stop.map(|(ms, _)| ms), Some(3010));
        assert!(matches!(stop, Some((_, StopReason::PoseLost { .. }))));
    }

    #[test]
    fn weak_magnets_on_a_wall_stop_the_robot_after_the_configured_readings() {
        let config = SupervisorConfig { plane_tilt_deg: Some(90.0), ..SupervisorConfig::default() };
        // 70 kg on a wall at μ 0.5: 12 groups of 400 N → margin 0.71; of 120 N → 0.05.
        let strong = config.estimated_holding_margin(&[[400.0; 3]; 4]).unwrap();
        assert!((strong - (1.0 - 686.5 / 2400.0)).abs() < 1e-3, "{strong}");
        let mut supervisor = started(config);
        let mut decisions = Vec::new();
        for (i, ms) in (10..=50).step_by(10).enumerate() {
            feed(&mut supervisor, ms);
            decisions.push(observe(&mut supervisor, ms, if i == 0 { 400.0 } else { 120.0 }));
        }
        assert_eq!(&decisions[..3], &[Decision::Continue; 3]);
        assert!(
            matches!(decisions[3], Decision::Stop(StopReason::AdhesionLow { margin_permille: 46..=48 })),
            "{decisions:?}"
        );
    }

    #[test]
    fn the_adhesion_rule_is_off_without_the_planes_tilt() {
        let mut supervisor = started(SupervisorConfig::default());
        for ms in (10..=100).step_by(10) {
            feed(&mut supervisor, ms);
            assert_eq!(observe(&mut supervisor, ms, 0.0), Decision::Continue);
        }
    }

    #[test]
    fn a_silent_force_sensor_stops_the_robot_after_its_timeout() {
        let mut supervisor = started(SupervisorConfig::default());
        let mut stop = None;
        for ms in (10..=500).step_by(10) {
            supervisor.on_pose_fix(MS(ms));
            for wheel in [Wheel::FrontLeft, Wheel::FrontRight, Wheel::RearRight] {
                supervisor.on_forces(wheel, live_reading(ms), MS(ms));
            }
            if let Decision::Stop(reason) = observe(&mut supervisor, ms, 400.0) {
                stop = Some((ms, reason));
                break;
            }
        }
        let rear_left = SENSORS[Wheel::RearLeft.index()].get();
        assert_eq!(stop, Some((310, StopReason::ForceSensorSilent { node: rear_left })));
    }

    #[test]
    fn tracking_error_and_slip_limits_stop_when_configured() {
        let config = SupervisorConfig { max_tracking_error_m: Some(0.1), max_p_hat: Some(2.0), ..Default::default() };
        let mut supervisor = started(config);
        feed(&mut supervisor, 10);
        let forces = [[400.0; MAGNET_GROUPS]; 4];
        let seen = |error, p_hat| Observation {
            now: MS(10),
            magnet_forces_n: &forces,
            position_error_m: Some(error),
            p_hat,
            force_sensor_nodes: SENSORS,
        };
        assert_eq!(supervisor.check(&seen(0.05, 1.5)), Decision::Continue);
        assert!(matches!(
            supervisor.check(&seen(0.15, 1.5)),
            Decision::Stop(StopReason::TrackingErrorTooLarge { error_mm: 150 })
        ));
        assert!(matches!(supervisor.check(&seen(0.05, 2.5)), Decision::Stop(StopReason::SlipTooLarge { .. })));
    }

    #[test]
    fn an_out_of_range_force_reading_is_a_sensor_fault() {
        let mut supervisor = started(SupervisorConfig::default());
        feed(&mut supervisor, 10);
        let rear_right = SENSORS[Wheel::RearRight.index()].get();
        let mut forces = [[400.0; MAGNET_GROUPS]; 4];
        forces[Wheel::RearRight.index()][1] = 6553.5;
        let seen = Observation {
            now: MS(10),
            magnet_forces_n: &forces,
            position_error_m: None,
            p_hat: 1.0,
            force_sensor_nodes: SENSORS,
        };
        assert_eq!(supervisor.check(&seen), Decision::Stop(StopReason::ForceImplausible { node: rear_right }));
    }

    #[test]
    fn a_force_sensor_repeating_its_reading_exactly_is_stuck_when_the_rule_is_on() {
        let config = SupervisorConfig { max_identical_force_readings: Some(5), ..SupervisorConfig::default() };
        let mut supervisor = started(config);
        let mut stop = None;
        for ms in (10..=200).step_by(10) {
            supervisor.on_pose_fix(MS(ms));
            for wheel in Wheel::ALL {
                // The rear-left sensor sticks from 50 ms: its reading at 50 ms, again and again.
                let reading = if wheel == Wheel::RearLeft { live_reading(ms.min(50)) } else { live_reading(ms) };
                supervisor.on_forces(wheel, reading, MS(ms));
            }
            if let Decision::Stop(reason) = observe(&mut supervisor, ms, 400.0) {
                stop = Some((ms, reason));
                break;
            }
        }
        let node = SENSORS[Wheel::RearLeft.index()].get();
        // Readings at 60…100 ms repeat the one at 50 ms: the fifth repeat stops the robot.
        assert_eq!(stop, Some((100, StopReason::ForceSensorStuck { node, readings: 5 })));
    }

    #[test]
    fn repeated_readings_are_no_fault_without_the_rule() {
        let mut supervisor = started(SupervisorConfig::default());
        for ms in (10..=500).step_by(10) {
            supervisor.on_pose_fix(MS(ms));
            for wheel in Wheel::ALL {
                supervisor.on_forces(wheel, [400.0; MAGNET_GROUPS], MS(ms));
            }
            assert_eq!(observe(&mut supervisor, ms, 400.0), Decision::Continue);
        }
        let zero = SupervisorConfig { max_identical_force_readings: Some(0), ..Default::default() };
        assert_eq!(zero.validate().unwrap_err().key, "supervisor.max_identical_force_readings");
    }

    #[test]
    fn bad_limits_are_rejected_with_their_key() {
        let config = SupervisorConfig { pose_stop_after_s: 0.1, ..Default::default() };
        assert_eq!(config.validate().unwrap_err().key, "supervisor.pose_stop_after_s");
    }
}
