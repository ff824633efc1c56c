//! The controller's configuration: the nominal robot model, its limits, the law and its gains,
//! the control period and the CANopen settings. No scenario knowledge: a robot could load it.

use std::time::Duration;

use cmor_config_file::ConfigError;
use serde::{Deserialize, Serialize};

use crate::trajectory::TrajectoryConfig;

/// The controller's model of the robot (paper tables 2 and 3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotModel {
    /// Wheel radius r.
    pub wheel_radius_m: f64,
    /// Half the distance between the left and right wheels.
    pub half_track_m: f64,
    /// Offset b of the instantaneous centre of rotation ahead of the axle centre (eq. 8).
    pub icr_offset_m: f64,
}

impl Default for RobotModel {
    fn default() -> Self {
        Self { wheel_radius_m: 0.10, half_track_m: 0.22, icr_offset_m: 0.0107 }
    }
}

/// What the robot and its drives can do (paper table 5; wheel limits of the drives).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotLimits {
    /// Fastest forward speed.
    pub max_speed_m_s: f64,
    /// Tightest turn radius.
    pub min_turn_radius_m: f64,
    /// Fastest wheel speed a drive is commanded.
    pub max_wheel_speed_rad_s: f64,
    /// Largest wheel set-point change per second.
    pub max_wheel_accel_rad_s2: f64,
}

impl Default for RobotLimits {
    fn default() -> Self {
        Self { max_speed_m_s: 2.0, min_turn_radius_m: 0.5, max_wheel_speed_rad_s: 30.0, max_wheel_accel_rad_s2: 50.0 }
    }
}

/// The tracking laws, by name.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    Serialize,
    Deserialize,
    strum::IntoStaticStr,
    strum::EnumString,
    strum::VariantArray,
)]
#[serde(rename_all = "kebab-case")]
#[strum(serialize_all = "kebab-case")]
pub enum LawKind {
    /// Eq. 18 with the eq. 29 slip update and a guard near its singular set.
    Paper,
    /// Eq. 18 with p̂ ≡ 1: the paper's "without slip consideration".
    PaperFixedSlip,
    /// Kanayama's law on the ICR-shifted point with its slip update: no singular set.
    Shifted,
    /// The kinematic PID baseline.
    Pid,
    /// The shifted-point law on the per-side slip filter: each side's slip compensated through
    /// eq. 9/22, the lateral creep by a crab angle and an integral of the lateral error.
    Compensated,
}

impl LawKind {
    /// Every law, in the order tables list them.
    pub const ALL: &'static [Self] = <Self as strum::VariantArray>::VARIANTS;

    /// The name a file and the command line give it (`paper-fixed-slip`).
    pub fn name(self) -> &'static str {
        self.into()
    }

    /// Whether the law acts on the per-side slip filter (its pose, slips and drift) rather than
    /// on the pose estimator and p̂.
    pub fn uses_slip_filter(self) -> bool {
        matches!(self, Self::Compensated)
    }

    /// Whether the law adapts p̂ (the others hold it at `p_initial`).
    pub fn estimates_slip(self) -> bool {
        matches!(self, Self::Paper | Self::Shifted)
    }
}

impl std::fmt::Display for LawKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Gains of eq. 18 / eq. 29. Defaults are the paper's table 3.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PaperGains {
    /// 1/s.
    pub k1: f64,
    /// 1/m².
    pub k2: f64,
    /// 1/s.
    pub k3: f64,
    /// Slip adaptation gain β of eq. 29.
    pub beta: f64,
    /// Half-width of the guard band about the singular set `sinθe = k2·b·Ye`.
    pub guard_eps: f64,
}

impl Default for PaperGains {
    fn default() -> Self {
        Self { k1: 9.0, k2: 150.0, k3: 0.5, beta: 961.9516, guard_eps: 0.002 }
    }
}

/// Gains of the shifted-point law, chosen for the drives' bandwidth: lateral mode
/// `s² + k3·s + k2·v_d²` critically damped at 1 m/s (ω_n = 3 rad/s), slip loop
/// `s² + k1·s + β·v_d²/p` near critical at 1 m/s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShiftedGains {
    /// Gain of the slip estimate's loop.
    pub k1: f64,
    /// Lateral-error gain.
    pub k2: f64,
    /// Heading-error gain.
    pub k3: f64,
    /// Adaptation gain of p̂.
    pub beta: f64,
}

impl Default for ShiftedGains {
    fn default() -> Self {
        Self { k1: 3.0, k2: 9.0, k3: 6.0, beta: 10.0 }
    }
}

/// How the compensated law's gains are chosen: from closed-loop poles, not by hand per scenario.
///
/// Near the path the lateral error, the heading error and the drift estimate's error obey
/// `s³ + k3·s² + (k2·v² + γ)·s + γ·k3` (derivation in `laws/compensated.rs`). The gains put its
/// poles at `−a` and at `ω_n` with damping `ζ` for the trajectory's cruise speed `V`:
/// `k3 = a + 2ζω_n`, `γ = a·ω_n²/k3`, `k2 = (ω_n² + 2ζω_n·a − γ)/V²`, and the longitudinal
/// error decays at `k1 = ω_long`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CompensatedGains {
    /// ω_n of the lateral mode (rad/s). Bounded by the drives' and the localisation's
    /// bandwidth: ω_n·τ of the pose latency τ should stay small once the filter has
    /// compensated it, and ω_n well under the drives' velocity loop.
    pub lateral_bandwidth_rad_s: f64,
    /// ζ of the lateral mode.
    pub lateral_damping: f64,
    /// The integral pole `a` as a fraction of ω_n.
    pub integral_pole_ratio: f64,
    /// k1 (1/s).
    pub longitudinal_rate_per_s: f64,
    /// `v_ε`: below about this speed the crab angle fades out and the drift integral holds (at
    /// standstill a drift cannot be steered against). It sets how fast the crab turns over at
    /// a reversal, `√(2/e)·λ·a/v_ε` for a creep λ per metre at acceleration `a`: the
    /// compensated law's module documentation derives the default, 0.3 m/s.
    pub crab_speed_floor_m_s: f64,
    /// Bound of the drift integral's magnitude (anti-windup).
    pub max_drift_integral_m_s: f64,
}

impl Default for CompensatedGains {
    fn default() -> Self {
        Self {
            lateral_bandwidth_rad_s: 2.0,
            lateral_damping: 1.0,
            integral_pole_ratio: 0.5,
            longitudinal_rate_per_s: 6.0,
            crab_speed_floor_m_s: 0.3,
            max_drift_integral_m_s: 0.05,
        }
    }
}

/// Gains of the PID baseline (paper table 2; `K_p^l` is illegible there beyond "5").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PidGains {
    /// Proportional gain of the speed loop.
    pub kp_linear: f64,
    /// Integral gain of the speed loop.
    pub ki_linear: f64,
    /// Derivative gain of the speed loop.
    pub kd_linear: f64,
    /// Proportional gain of the heading loop.
    pub kp_angular: f64,
    /// Integral gain of the heading loop.
    pub ki_angular: f64,
    /// Derivative gain of the heading loop.
    pub kd_angular: f64,
    /// Weight `c` of the lateral error in the angular loop's error `θe + c·sign(v_d)·Ye`.
    pub lateral_weight_rad_per_m: f64,
    /// Multiply the lateral term by `sign(v_d)` (the fix for reverse driving). `false` gives
    /// the fixed `+c` form, which diverges in reverse; it is kept to show that.
    pub lateral_sign_follows_direction: bool,
    /// Anti-windup bound on each integral (error × seconds).
    pub integral_limit: f64,
}

impl Default for PidGains {
    fn default() -> Self {
        Self {
            kp_linear: 5.0,
            ki_linear: 10.0,
            kd_linear: 0.01,
            kp_angular: 50.0,
            ki_angular: 10.0,
            kd_angular: 0.01,
            lateral_weight_rad_per_m: 1.0,
            lateral_sign_follows_direction: true,
            integral_limit: 0.2,
        }
    }
}

/// `[controller]`: which law runs, every law's gains, and the slip estimate's bounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LawConfig {
    /// The law that runs.
    pub law: LawKind,
    /// Gains of `paper` and `paper-fixed-slip`.
    pub paper: PaperGains,
    /// Gains of `shifted`.
    pub shifted: ShiftedGains,
    /// Gains of `pid`.
    pub pid: PidGains,
    /// How the gains of `compensated` are chosen.
    pub compensated: CompensatedGains,
    /// `[controller.slip_filter]`: the per-side slip filter's noise levels.
    pub slip_filter: crate::slip_filter::SlipFilterNoise,
    /// Upper bound of the slip estimate's projection (p̂ ∈ [1, p_max]).
    pub p_max: f64,
    /// p̂ at start.
    pub p_initial: f64,
}

impl Default for LawConfig {
    fn default() -> Self {
        Self {
            law: LawKind::Compensated,
            paper: PaperGains::default(),
            shifted: ShiftedGains::default(),
            pid: PidGains::default(),
            compensated: CompensatedGains::default(),
            slip_filter: crate::slip_filter::SlipFilterNoise::default(),
            p_max: 3.0,
            p_initial: 1.0,
        }
    }
}

/// The network the controller masters: its nodes, its drives, its timing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkConfig {
    /// `[network.nodes]`: the node id of every role.
    pub nodes: cmor_protocol::network::NodeIds,
    /// `[network.drives]`: who the drives are and what they count in.
    pub drives: crate::drive_description::DriveDescription,
    /// Heartbeat producer time configured into every node, and the controller's own.
    pub heartbeat_period_ms: u16,
    /// Consumer time: a node is lost after this long without a heartbeat.
    pub heartbeat_timeout_ms: u16,
    /// Quick-stop deceleration configured into the drives (0x6085).
    pub quick_stop_decel_rad_s2: f64,
    /// How long an SDO may go unanswered during configuration before it is sent again.
    pub sdo_timeout_ms: u16,
    /// How often an unanswered SDO is sent again before start-up gives up.
    pub sdo_retries: u8,
    /// How long start-up waits for every node's boot-up after resetting their communication.
    pub boot_timeout_ms: u16,
    /// Whether SYNC carries a counter (overflow value 0x1019); 0 = no counter.
    pub sync_counter_overflow: u8,
    /// How values longer than four bytes go (the drives' names read, texts written).
    pub long_sdo_transfer: crate::sdo_client::LongSdoTransfer,
    /// `[network.ethercat]`: the EtherCAT cycle's timing.
    pub ethercat: EthercatTiming,
}

/// `[network.ethercat]`: when the drives act on what the cycle's LRW brought them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EthercatTiming {
    /// The drives apply their outputs at a distributed-clock SYNC0 event, all at the same
    /// instant (DC-synchronous, as the paper's Beckhoff controller runs them); `false`: each as
    /// the LRW passes it (free run).
    pub dc_sync0: bool,
    /// How long after the cycle's LRW leaves the controller the drives' SYNC0 fires: room for
    /// the frame's way along the segment and the loop's jitter. The loop keeps this phase by
    /// the distributed clock; a set-point takes effect one period plus this after the feedback
    /// it was computed from (CAN: one period).
    pub sync0_after_frame_us: u32,
}

impl Default for EthercatTiming {
    fn default() -> Self {
        Self { dc_sync0: true, sync0_after_frame_us: 250 }
    }
}

impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            nodes: cmor_protocol::network::NodeIds::CMOR,
            drives: crate::drive_description::DriveDescription::default(),
            heartbeat_period_ms: 50,
            heartbeat_timeout_ms: 150,
            quick_stop_decel_rad_s2: 100.0,
            sdo_timeout_ms: 100,
            sdo_retries: 2,
            boot_timeout_ms: 1000,
            sync_counter_overflow: 0,
            long_sdo_transfer: crate::sdo_client::LongSdoTransfer::Segmented,
            ethercat: EthercatTiming::default(),
        }
    }
}

/// Everything the controller needs to run a mission.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    /// The robot's geometry as the controller knows it.
    pub model: RobotModel,
    /// What the robot and its drives can do.
    pub limits: RobotLimits,
    /// The law and its gains.
    pub law: LawConfig,
    /// Node timing on the bus.
    pub network: NetworkConfig,
    /// Control period = SYNC period.
    pub period: Duration,
    /// The mission.
    pub trajectory: TrajectoryConfig,
    /// The safety supervisor's rules.
    pub supervisor: crate::supervisor::SupervisorConfig,
}

impl ControllerConfig {
    /// The wire of the network: its node ids and its drives' units.
    pub fn robot_network(&self) -> Result<cmor_protocol::network::RobotNetwork, ConfigError> {
        let units = self
            .network
            .drives
            .units
            .drive_units()
            .map_err(|reason| ConfigError::new("network.drives.units", reason))?;
        cmor_protocol::network::RobotNetwork::new(self.network.nodes, units)
            .map_err(|e| ConfigError::new("network.nodes", e.to_string()))
    }

    /// Every value within what the robot and the law can do; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let err = |key: &str, reason: String| ConfigError { key: key.to_string(), reason };
        self.supervisor.validate()?;
        if self.period.is_zero() || self.period > Duration::from_millis(100) {
            return Err(err("control_period_s", format!("{:?} is outside (0, 100 ms]", self.period)));
        }
        let m = self.model;
        for (key, value) in [("robot.wheel_radius_m", m.wheel_radius_m), ("robot.half_track_m", m.half_track_m)] {
            if !(value > 0.0 && value.is_finite()) {
                return Err(err(key, format!("{value} must be > 0")));
            }
        }
        if !(self.law.p_max >= 1.0 && self.law.p_initial >= 1.0 && self.law.p_initial <= self.law.p_max) {
            return Err(err(
                "controller.p_initial",
                format!("need 1 ≤ p_initial ({}) ≤ p_max ({})", self.law.p_initial, self.law.p_max),
            ));
        }
        let g = self.law.compensated;
        for (key, value) in [
            ("controller.compensated.lateral_bandwidth_rad_s", g.lateral_bandwidth_rad_s),
            ("controller.compensated.lateral_damping", g.lateral_damping),
            ("controller.compensated.integral_pole_ratio", g.integral_pole_ratio),
            ("controller.compensated.longitudinal_rate_per_s", g.longitudinal_rate_per_s),
            ("controller.compensated.crab_speed_floor_m_s", g.crab_speed_floor_m_s),
            ("controller.compensated.max_drift_integral_m_s", g.max_drift_integral_m_s),
        ] {
            if !(value > 0.0 && value.is_finite()) {
                return Err(err(key, format!("{value} must be > 0")));
            }
        }
        self.law.slip_filter.validate().map_err(|e| err(&format!("controller.{}", e.key), e.reason))?;
        let n = &self.network;
        if n.heartbeat_period_ms == 0 || n.heartbeat_timeout_ms <= n.heartbeat_period_ms {
            return Err(err("network.heartbeat_timeout_ms", "must exceed a non-zero heartbeat_period_ms".into()));
        }
        let after = Duration::from_micros(u64::from(n.ethercat.sync0_after_frame_us));
        if n.ethercat.dc_sync0 && (after.is_zero() || after * 2 > self.period) {
            return Err(err(
                "network.ethercat.sync0_after_frame_us",
                format!("{after:?} must be more than 0 and at most half the period ({:?})", self.period),
            ));
        }
        if n.sdo_timeout_ms == 0 {
            return Err(err("network.sdo_timeout_ms", "must be > 0".into()));
        }
        n.drives.validate()?;
        self.robot_network()?;
        self.trajectory.validate(&self.limits, &self.model).map_err(|e| err(&format!("trajectory.{}", e.key), e.reason))
    }
}
