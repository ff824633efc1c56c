//! Per-side slip and lateral creep, estimated on line: an extended Kalman filter on
//! `(x, y, θ, η_R, η_L, s, k_τ, c_x, c_y, b_g)` from the wheel encoders, the drives' torques,
//! the gyro (its bias `b_g` a state) and the pose fixes.
//!
//! The control core feeds it the same encoder samples and fixes as the pose estimator (the
//! fixes the estimator's checks let through), and its estimate goes out in the telemetry (and
//! so into the recording, beside the truth). The `compensated` law tracks on its pose and
//! compensates its slips and creep; the other laws leave it as an observer.
//!
//! Each side's wheel-to-ground speed ratio (eq. 9 with the two parameters the paper folds into
//! one) is `η_i = 1/p_i = η0_i + k_τ·τ_i`, with `τ_i` minus the side's torque along its motion
//! ([`SideIncrements`]): a tyre slips in proportion to the force it transmits (the LuGre
//! tyre's `F/N ≈ (σ0/κ)·slip` at small slip), so climbing, braking and the skid-steer turn's
//! scrub show in the torque at once, and the filter learns the offsets `η0_i` and the tyre's
//! `k_τ`. The lateral slip per metre travelled is `s + c·n(θ)` (`n` the heading's left normal):
//! `s` fixed to the body (the turn's scrub), `c = (c_x, c_y)` fixed to the plane (the weight's
//! pull across the heading, which turns with the heading). Per encoder step:
//!
//! - distance `Δs = r/2 (η_R Δφ_R + η_L Δφ_L)`, turn `Δθ = r/(2d) (η_R Δφ_R − η_L Δφ_L)`,
//! - lateral displacement `Δl = (s + c·n(θ))·|Δs| − b Δθ` (creep beyond the ICR offset's `−b·ω`),
//! - position advanced along the chord at the mid-step heading `θ + Δθ/2`.
//!
//! The slip states are random walks (the plane's `k_τ`, `c` slowly). They are observable while
//! the robot moves and turns: a fix fixes `Δs`, `Δθ` and `Δl`, and `Δs ± d Δθ` isolates each
//! side; torque that varies separates `k_τ` from `η0`, and heading that varies `c` from `s`.
//!
//! The gyro, where the robot has one, measures each step's turn: its integrated angle over the
//! step is `Δθ + b_g·Δt` plus its angle random walk. It is the same `Δθ` the wheels predict, so
//! it observes `η_R Δφ_R − η_L Δφ_L` (the sides' difference) every step, where the fixes give
//! the sum and the turn only at their rate and through their noise; the bias follows from the
//! fixes' heading. A step's gyro reading beyond its gate (a spike) is left out; a gyro whose
//! bias has jumped turns the heading away from the fixes, and their reopening of the slips
//! reopens its bias too. A frozen gyro is the control core's to tell (it repeats its rate).
//!
//! A fix measured in the past (the localisation's latency) is applied where it belongs. The
//! filter keeps the last second of its steps, goes back to the step at the fix's time, updates
//! there, and replays the encoder increments since. A fix whose Mahalanobis distance exceeds
//! the gate is rejected, as the pose estimator rejects outliers. But a slip that changes at
//! once (one side reaches paint) also makes the fixes disagree, fix after fix: after
//! [`REOPEN_AFTER_REJECTIONS`] rejections in a row the slip states' variance is raised by a part
//! of where it started ([`REOPEN_FRACTION`]) and the fix is taken. So a lone outlier is refused
//! and a new surface is learnt. A localisation that jumps and stays is taken too: telling the
//! two apart is the supervisor's job, as it is for the pose estimator.

use std::collections::VecDeque;
use std::time::Duration;

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// The filter's state and covariance.
type StateVector<T> = SVector<T, STATES>;
type StateMatrix<T> = SMatrix<T, STATES, STATES>;

use crate::config::RobotModel;
use crate::pose::wrap_angle;
use crate::pose::{BodyTwist, Pose};

/// State indices.
const X: usize = 0;
const Y: usize = 1;
const THETA: usize = 2;
const ETA_R: usize = 3;
const ETA_L: usize = 4;
const LATERAL: usize = 5;
const TORQUE_SLIP: usize = 6;
const ACROSS_X: usize = 7;
const ACROSS_Y: usize = 8;
const GYRO_BIAS: usize = 9;
const STATES: usize = 10;
/// The slip states, reopened together when the surface changes.
const SLIP_STATES: [usize; 6] = [ETA_R, ETA_L, LATERAL, TORQUE_SLIP, ACROSS_X, ACROSS_Y];

/// How far back a fix can be applied.
const HISTORY: Duration = Duration::from_secs(1);
/// Over how long the fixes' consistency is averaged.
const CONSISTENCY_TIME: Duration = Duration::from_millis(500);
/// The time constant of the torque the estimate's `p` is taken at. A law that sets the wheels
/// by `p` at the torque of the instant closes a loop through the drives' velocity loops
/// (more set-point, more torque, more `p`, more set-point): it rang on the wall's circle.
const COMPENSATION_TORQUE_TIME: Duration = Duration::from_millis(200);
/// How much of each slip state's starting variance a reopening adds back.
const REOPEN_FRACTION: f64 = 0.1;
/// Fixes rejected in a row after which the slip states are reopened and the next is taken.
const REOPEN_AFTER_REJECTIONS: u32 = 3;
/// The slip states' starting variances (1σ): `η` within ±0.3 (slip ratios of about ±30 %), the
/// creep within ±0.1 m per metre, the slip per unit of rated torque within ±0.5, the heading
/// field within ±0.1.
const ETA_VARIANCE: f64 = 0.09;
const LATERAL_VARIANCE: f64 = 0.01;
const TORQUE_SLIP_VARIANCE: f64 = 0.25;
const ACROSS_VARIANCE: f64 = 0.01;
/// Each slip state's starting variance, in the order of [`SLIP_STATES`].
const SLIP_VARIANCES: [f64; 6] =
    [ETA_VARIANCE, ETA_VARIANCE, LATERAL_VARIANCE, TORQUE_SLIP_VARIANCE, ACROSS_VARIANCE, ACROSS_VARIANCE];
/// The gyro step's gate: χ² of one degree of freedom, one good step in a thousand refused.
const GYRO_GATE_CHI2: f64 = 10.83;
/// What the gyro's bias's variance gets when the fixes reopen the slips: (0.1 rad/s)², room
/// for a bias that has jumped by a few degrees per second.
const GYRO_REOPEN_VARIANCE: f64 = 0.01;

/// Noise levels of the filter: `[controller.slip_filter]`. The fixes' noise is the
/// localisation's stated accuracy (the defaults: a lidar with AMCL, 5 mm and 5 mrad); a filter
/// that trusts its fixes more than they deserve fits their noise into the slips.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlipFilterNoise {
    /// One encoder increment's noise (rad), quantisation included.
    pub wheel_increment_rad: f64,
    /// Random walk of each `η` (1/√s).
    pub eta_per_sqrt_s: f64,
    /// Random walk of the lateral slip per metre travelled (1/√s).
    pub lateral_per_sqrt_s: f64,
    /// Random walk of the heading fields (1/√s): they are the plane's, and change only with it.
    pub field_per_sqrt_s: f64,
    /// A fix's position noise (m).
    pub fix_position_m: f64,
    /// A fix's heading noise (rad).
    pub fix_heading_rad: f64,
    /// Mahalanobis distance² beyond which a fix is rejected (χ², 3 degrees of freedom;
    /// 16.27 rejects one good fix in a thousand).
    pub gate_chi2: f64,
    /// The gyro's angle random walk (rad/√s): its rate noise density.
    pub gyro_angle_per_sqrt_s: f64,
    /// How far off the gyro's bias may be at the start (1σ, rad/s).
    pub gyro_bias_rad_s: f64,
    /// The random walk of the gyro's bias (rad/s per √s).
    pub gyro_bias_per_sqrt_s: f64,
}

impl Default for SlipFilterNoise {
    fn default() -> Self {
        Self {
            wheel_increment_rad: 2e-4,
            eta_per_sqrt_s: 0.05,
            lateral_per_sqrt_s: 0.01,
            field_per_sqrt_s: 0.001,
            fix_position_m: 0.005,
            fix_heading_rad: 0.005,
            gate_chi2: 16.27,
            // A MEMS yaw-rate gyro: 1°/√h of angle random walk, ±0.5°/s of bias, drifting
            // 0.006°/s per √s.
            gyro_angle_per_sqrt_s: 3e-4,
            gyro_bias_rad_s: 0.01,
            gyro_bias_per_sqrt_s: 1e-4,
        }
    }
}

impl SlipFilterNoise {
    /// Every level finite and positive; the error names the key under `[controller]`.
    pub fn validate(&self) -> Result<(), cmor_config_file::ConfigError> {
        for (key, value) in [
            ("slip_filter.wheel_increment_rad", self.wheel_increment_rad),
            ("slip_filter.eta_per_sqrt_s", self.eta_per_sqrt_s),
            ("slip_filter.lateral_per_sqrt_s", self.lateral_per_sqrt_s),
            ("slip_filter.field_per_sqrt_s", self.field_per_sqrt_s),
            ("slip_filter.fix_position_m", self.fix_position_m),
            ("slip_filter.fix_heading_rad", self.fix_heading_rad),
            ("slip_filter.gate_chi2", self.gate_chi2),
            ("slip_filter.gyro_angle_per_sqrt_s", self.gyro_angle_per_sqrt_s),
            ("slip_filter.gyro_bias_rad_s", self.gyro_bias_rad_s),
            ("slip_filter.gyro_bias_per_sqrt_s", self.gyro_bias_per_sqrt_s),
        ] {
            if !(value > 0.0 && value.is_finite()) {
                return Err(cmor_config_file::ConfigError::new(key, format!("{value} must be > 0")));
            }
        }
        Ok(())
    }
}

/// The estimate: pose, each side's slip parameter `p_i = 1/η_i`, the lateral slip velocity,
/// and their standard deviations.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SlipEstimate {
    /// The pose.
    pub pose: Pose,
    /// Right side's slip parameter.
    pub p_right: f64,
    /// Left side's slip parameter.
    pub p_left: f64,
    /// Lateral slip per metre travelled, to the body's left (the tangent of the slip angle).
    pub lateral_per_m: f64,
    /// How the lateral slip per metre changes with the heading (per radian): the weight's
    /// component across the heading turns with it.
    pub lateral_per_m_per_rad: f64,
    /// Lateral slip velocity, to the body's left, at the last encoder step's speed.
    pub lateral_m_s: f64,
    /// One standard deviation of `p_right`.
    pub p_right_sigma: f64,
    /// One standard deviation of `p_left`.
    pub p_left_sigma: f64,
    /// One standard deviation of `lateral_per_m`.
    pub lateral_per_m_sigma: f64,
    /// The recent fixes' mean Mahalanobis distance²: about 3 while the filter's model holds.
    pub recent_fix_distance2: f64,
    /// The gyro's bias as estimated; `None` on a robot whose gyro has not been read.
    pub gyro_bias_rad_s: Option<f64>,
}

/// How sure the filter must be before a law acts on its slips: fully below the first σ, not at
/// all above the second, in proportion between (per side's `p`, and the lateral slip per metre).
/// A wrong `p` feeds back through the wheels (see [`SlipEstimate::trusted`]); the lateral slip
/// only sets the crab and the drift term, so it is trusted sooner: fully from half its starting
/// σ (0.14 per metre, the body's part and the plane's together), not at all above it. Measured
/// (one run each), from [0.01, 0.03] to these: the paper's circle's largest error on 50°, 60°
/// and the wall 47.6 / 53.0 / 61.9 → 31.7 / 35.1 / 49.1 mm (the start's creep is steered
/// against from the first fixes), the Monte-Carlo p95 8.0 → 8.7 mm, table 6 ≤ 3.2 → ≤ 3.5 mm;
/// [0.1, 0.2]: 27.6 / 30.6 / 49.1, 9.0 and 3.8 mm.
const P_TRUSTED_SIGMA: [f64; 2] = [0.03, 0.1];
const LATERAL_TRUSTED_SIGMA: [f64; 2] = [0.07, 0.15];
/// The recent fixes' mean distance² up to which a law acts fully on the slips, and from which
/// not at all: a slip that swings faster than the filter follows (a wheel losing its grip, its
/// slip following its torque's sign) is better left to the law's feedback than compensated
/// with a wrong `p`.
const TRUSTED_DISTANCE2: [f64; 2] = [6.0, 16.0];

impl SlipEstimate {
    /// The estimate as a law should act on it: each value `x̂` becomes `x₀ + (x̂ − x₀)·w`,
    /// `x₀` the nominal (no slip), with the weight `w` 1 once the filter's σ is below the first
    /// of its trusted σs and 0 above the second. Early on (wide σ) a law sees no slip; once the
    /// filter is sure, exactly the filter's (a weight short of 1 there would bias the wheels).
    /// A law acting on raw early estimates feeds their errors back into the wheels, whose slip
    /// the filter then sees, and the two run away.
    pub fn trusted(&self) -> Self {
        let weight = |sigma: f64, [full, none]: [f64; 2]| ((none - sigma) / (none - full)).clamp(0.0, 1.0);
        let shrink = |value: f64, nominal: f64, weight: f64| {
            if value.is_finite() && weight.is_finite() { nominal + (value - nominal) * weight } else { nominal }
        };
        let consistent = weight(self.recent_fix_distance2, TRUSTED_DISTANCE2);
        let lateral_weight = weight(self.lateral_per_m_sigma, LATERAL_TRUSTED_SIGMA) * consistent;
        Self {
            p_right: shrink(self.p_right, 1.0, weight(self.p_right_sigma, P_TRUSTED_SIGMA) * consistent),
            p_left: shrink(self.p_left, 1.0, weight(self.p_left_sigma, P_TRUSTED_SIGMA) * consistent),
            lateral_per_m: shrink(self.lateral_per_m, 0.0, lateral_weight),
            lateral_per_m_per_rad: shrink(self.lateral_per_m_per_rad, 0.0, lateral_weight),
            lateral_m_s: shrink(self.lateral_m_s, 0.0, lateral_weight),
            ..*self
        }
    }
}

/// What became of a fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SlipFixOutcome {
    /// Taken into the estimate.
    Applied,
    /// Taken after three fixes in a row were rejected, with the slip
    /// states' uncertainty reopened: the slip has changed (or the localisation has jumped).
    Reopened,
    /// The first fix: the filter starts from it.
    Started,
    /// Older than the filter's history.
    TooOld,
    /// Beyond the gate, by this Mahalanobis distance².
    Rejected {
        /// `νᵀ S⁻¹ ν` of the fix.
        distance2: f64,
    },
}

/// One encoder step's measurements: each side's mean wheel rotation over it, the mean
/// torque actual its drives reported at its end (0x6077, as a fraction of rated torque), and
/// the gyro's integrated angle over it, where there is a gyro.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SideIncrements {
    /// The right wheels' mean rotation (rad).
    pub right_rad: f64,
    /// The left wheels' mean rotation (rad).
    pub left_rad: f64,
    /// The right drives' mean torque, per unit of rated torque.
    pub right_torque: f64,
    /// The left drives' mean torque, per unit of rated torque.
    pub left_torque: f64,
    /// The gyro's angle over the step (rad), bias included; `None` without a gyro reading
    /// for the step.
    pub gyro_rad: Option<f64>,
}

impl SideIncrements {
    /// Each side's torque as the slip model takes it: minus the torque along the wheels'
    /// motion. A wheel driving the robot (either way) turns faster than the ground passes, so
    /// its `η` falls with the torque it transmits, and braking raises it: the model is
    /// `η_i = η0_i + k_τ · slip_torque_i` with `k_τ` (a tyre's inverse slip stiffness) a state.
    fn slip_torques(&self) -> [f64; 2] {
        let driving = |torque: f64, rad: f64| if rad < 0.0 { -torque } else { torque };
        [-driving(self.right_torque, self.right_rad), -driving(self.left_torque, self.left_rad)]
    }
}

/// What the gyro's step measurement needs of the state before the step.
#[derive(Debug, Clone, Copy)]
struct GyroStep {
    /// The heading before the step.
    previous_heading: f64,
    /// Its variance.
    previous_heading_variance: f64,
    /// The predicted state's covariance with it.
    with_previous_heading: StateVector<f64>,
}

/// One encoder step as the filter took it, kept to replay after a late fix.
#[derive(Debug, Clone, Copy)]
struct Step {
    /// The step's end.
    at: Duration,
    dt_s: f64,
    increments: SideIncrements,
    /// The estimate after the step.
    state: StateVector<f64>,
    covariance: StateMatrix<f64>,
}

/// The filter.
#[derive(Debug, Clone)]
pub struct SlipFilter {
    model: RobotModel,
    noise: SlipFilterNoise,
    state: StateVector<f64>,
    covariance: StateMatrix<f64>,
    /// Time of the estimate; `None` before the first fix.
    at: Option<Duration>,
    /// The last encoder sample's time, before the first fix too.
    last_increment_at: Option<Duration>,
    /// The last second of steps; before the first fix, their increments alone (the fix that
    /// starts the filter was measured in the past, and the motion since is replayed onto it).
    steps: VecDeque<Step>,
    rejected_in_a_row: u32,
    /// Each side's slip torque, low-passed over [`COMPENSATION_TORQUE_TIME`]: the estimate's
    /// `p` is taken at it (see [`SlipFilter::estimate`]).
    smoothed_slip_torques: [f64; 2],
    /// The fixes' recent mean Mahalanobis distance² (see [`SlipFilter::track_consistency`]).
    recent_distance2: f64,
    /// When the last fix was measured.
    last_fix_at: Option<Duration>,
    /// Whether a gyro reading has reached the filter: only then is its bias state an estimate.
    has_gyro: bool,
}

impl SlipFilter {
    /// A filter for a robot of this geometry; it starts at the first fix, with no slip
    /// (`η = 1`, `v_lat = 0`) and a wide uncertainty about it.
    pub fn new(model: RobotModel, noise: SlipFilterNoise) -> Self {
        Self {
            model,
            noise,
            state: StateVector::zeros(),
            covariance: StateMatrix::zeros(),
            at: None,
            last_increment_at: None,
            steps: VecDeque::new(),
            rejected_in_a_row: 0,
            smoothed_slip_torques: [0.0; 2],
            recent_distance2: 3.0,
            last_fix_at: None,
            has_gyro: false,
        }
    }

    /// The estimate, once a first fix has arrived: the slips at the current heading.
    pub fn estimate(&self) -> Option<SlipEstimate> {
        self.at?;
        let s = &self.state;
        let [(eta_r, eta_r_sigma), (eta_l, eta_l_sigma), (lateral_per_m, lateral_sigma)] = self.at_heading();
        let speed_m_s = self.last_twist().speed_m_s.abs();
        // p = 1/η; σ_p ≈ σ_η / η².
        Some(SlipEstimate {
            pose: Pose::new(s[X], s[Y], s[THETA]),
            p_right: 1.0 / eta_r,
            p_left: 1.0 / eta_l,
            lateral_per_m,
            lateral_per_m_per_rad: -s[ACROSS_X] * s[THETA].cos() - s[ACROSS_Y] * s[THETA].sin(),
            lateral_m_s: lateral_per_m * speed_m_s,
            p_right_sigma: eta_r_sigma / (eta_r * eta_r),
            p_left_sigma: eta_l_sigma / (eta_l * eta_l),
            lateral_per_m_sigma: lateral_sigma,
            recent_fix_distance2: self.recent_distance2,
            gyro_bias_rad_s: self.has_gyro.then_some(s[GYRO_BIAS]),
        })
    }

    /// `η_R`, `η_L` and the lateral slip per metre at the current heading, each with its σ
    /// (`√(J P Jᵀ)` of its gradient `J`, the heading's uncertainty included).
    fn at_heading(&self) -> [(f64, f64); 3] {
        let s = &self.state;
        let (sin_t, cos_t) = s[THETA].sin_cos();
        let across_dtheta = -s[ACROSS_X] * cos_t - s[ACROSS_Y] * sin_t;
        let [torque_right, torque_left] = self.smoothed_slip_torques;
        let with_sigma = |terms: [(usize, f64); 4]| {
            let mut gradient = StateVector::<f64>::zeros();
            let mut value = 0.0;
            for (index, weight) in terms {
                gradient[index] += weight;
                if index != THETA {
                    value += weight * s[index];
                }
            }
            let variance = gradient.dot(&(self.covariance * gradient));
            (value, variance.max(0.0).sqrt())
        };
        [
            with_sigma([(ETA_R, 1.0), (TORQUE_SLIP, torque_right), (THETA, 0.0), (THETA, 0.0)]),
            with_sigma([(ETA_L, 1.0), (TORQUE_SLIP, torque_left), (THETA, 0.0), (THETA, 0.0)]),
            with_sigma([(LATERAL, 1.0), (ACROSS_X, -sin_t), (ACROSS_Y, cos_t), (THETA, across_dtheta)]),
        ]
    }

    /// The body twist over the last encoder step, with the estimated slips.
    fn last_twist(&self) -> BodyTwist {
        let Some(step) = self.steps.back().filter(|step| step.dt_s > 0.0) else { return BodyTwist::default() };
        let [(eta_r, _), (eta_l, _), _] = self.at_heading();
        let RobotModel { wheel_radius_m: r, half_track_m: d, .. } = self.model;
        let (right, left) =
            (eta_r * step.increments.right_rad / step.dt_s, eta_l * step.increments.left_rad / step.dt_s);
        BodyTwist { speed_m_s: 0.5 * r * (right + left), yaw_rate_rad_s: 0.5 * r / d * (right - left) }
    }

    /// The pose carried from the last encoder sample to `now` at the last step's wheel rates
    /// (the cycle runs after the sample that its SYNC took).
    pub fn pose_at(&self, now: Duration) -> Option<Pose> {
        let at = self.at?;
        let s = &self.state;
        let pose = Pose::new(s[X], s[Y], s[THETA]);
        let twist = self.last_twist();
        let ahead_s = now.saturating_sub(at).as_secs_f64();
        // The creep beyond the ICR offset moves the body sideways besides.
        let moved = pose.advanced(twist, self.model.icr_offset_m, ahead_s);
        let (sin_t, cos_t) = moved.heading_rad.sin_cos();
        let [_, _, (lateral_per_m, _)] = self.at_heading();
        let creep_m = lateral_per_m * twist.speed_m_s.abs() * ahead_s;
        Some(Pose::new(moved.x_m - creep_m * sin_t, moved.y_m + creep_m * cos_t, moved.heading_rad))
    }

    /// Each side's mean wheel rotation since the last call (rad), over the interval ending at
    /// `at` (the SYNC that sampled the encoders).
    pub fn on_wheel_increments(&mut self, increments: SideIncrements, at: Duration) {
        let SideIncrements { right_rad, left_rad, right_torque, left_torque, gyro_rad } = increments;
        let finite = [right_rad, left_rad, right_torque, left_torque, gyro_rad.unwrap_or_default()]
            .iter()
            .all(|v| v.is_finite());
        if !finite || self.last_increment_at.is_some_and(|last| at <= last) {
            return;
        }
        self.has_gyro |= gyro_rad.is_some();
        let Some(last) = self.last_increment_at.replace(at) else { return };
        let dt_s = (at - last).as_secs_f64();
        let (state, covariance) = match self.at {
            Some(_) => self.stepped(&self.state, &self.covariance, dt_s, &increments),
            None => (StateVector::zeros(), StateMatrix::zeros()),
        };
        if self.at.is_some() {
            self.state = state;
            self.covariance = covariance;
            self.at = Some(at);
        }
        let keep = (-dt_s / COMPENSATION_TORQUE_TIME.as_secs_f64()).exp();
        for (smoothed, torque) in self.smoothed_slip_torques.iter_mut().zip(increments.slip_torques()) {
            *smoothed = keep * *smoothed + (1.0 - keep) * torque;
        }
        self.steps.push_back(Step { at, dt_s, increments, state, covariance });
        while self.steps.front().is_some_and(|step| step.at + HISTORY < at) {
            self.steps.pop_front();
        }
    }

    /// A pose fix measured at `measured_at`.
    pub fn on_fix(&mut self, fix: Pose, measured_at: Duration) -> SlipFixOutcome {
        if !(fix.x_m.is_finite() && fix.y_m.is_finite() && fix.heading_rad.is_finite()) {
            return SlipFixOutcome::Rejected { distance2: f64::INFINITY };
        }
        let Some(now) = self.at else {
            self.start(fix, measured_at);
            return SlipFixOutcome::Started;
        };
        // The step the fix belongs after: the last one that ended by its time.
        let (mut state, mut covariance, replay_from) = if measured_at >= now {
            (self.state, self.covariance, self.steps.len())
        } else {
            match self.steps.iter().rposition(|step| step.at <= measured_at) {
                Some(index) => (self.steps[index].state, self.steps[index].covariance, index + 1),
                None => return SlipFixOutcome::TooOld,
            }
        };
        let mut outcome = SlipFixOutcome::Applied;
        let gated = self.corrected(&state, &covariance, fix, true);
        let distance2 = match gated {
            Ok((_, _, distance2)) | Err(distance2) => distance2,
        };
        self.track_consistency(distance2, measured_at);
        let corrected = match gated {
            Ok(corrected) => corrected,
            Err(distance2) if self.rejected_in_a_row + 1 < REOPEN_AFTER_REJECTIONS => {
                self.rejected_in_a_row += 1;
                return SlipFixOutcome::Rejected { distance2 };
            }
            Err(_) => {
                // The model has been wrong fix after fix: what it was sure of, it is less so.
                // Not reset to the start: on a wall the slips swing with the heading faster
                // than the walks allow, and a full reset throws away what the filter knows
                // and jolts the law acting on it.
                for (index, variance) in SLIP_STATES.into_iter().zip(SLIP_VARIANCES) {
                    covariance[(index, index)] += REOPEN_FRACTION * variance;
                }
                // A gyro whose bias has jumped turns the heading away from the fixes as a slip
                // difference would: its bias is reopened with the slips, wide enough to learn a
                // jump of a few degrees per second.
                covariance[(GYRO_BIAS, GYRO_BIAS)] += GYRO_REOPEN_VARIANCE;
                outcome = SlipFixOutcome::Reopened;
                match self.corrected(&state, &covariance, fix, false) {
                    Ok(corrected) => corrected,
                    Err(distance2) => return SlipFixOutcome::Rejected { distance2 },
                }
            }
        };
        self.rejected_in_a_row = 0;
        (state, covariance, _) = corrected;
        self.replay(replay_from, state, covariance);
        outcome
    }

    /// Fold a fix's Mahalanobis distance² into the recent mean, over
    /// [`CONSISTENCY_TIME`] of fixes. A filter whose model holds has a mean of 3 (the χ² of
    /// three degrees of freedom); much more, and its slips are not to be acted on.
    fn track_consistency(&mut self, distance2: f64, measured_at: Duration) {
        let distance2 =
            if distance2.is_finite() { distance2.min(4.0 * self.noise.gate_chi2) } else { 4.0 * self.noise.gate_chi2 };
        let since_s = self.last_fix_at.map_or(f64::INFINITY, |last| measured_at.saturating_sub(last).as_secs_f64());
        self.last_fix_at = Some(measured_at);
        let keep = (-since_s / CONSISTENCY_TIME.as_secs_f64()).exp();
        self.recent_distance2 = keep * self.recent_distance2 + (1.0 - keep) * distance2;
    }

    /// Take `state` and `covariance` as the estimate before step `from`, and the encoder steps
    /// from there on again, onto it.
    fn replay(&mut self, from: usize, mut state: StateVector<f64>, mut covariance: StateMatrix<f64>) {
        for index in from..self.steps.len() {
            let step = self.steps[index];
            (state, covariance) = self.stepped(&state, &covariance, step.dt_s, &step.increments);
            self.steps[index].state = state;
            self.steps[index].covariance = covariance;
        }
        self.state = state;
        self.covariance = covariance;
    }

    /// Start from a fix measured at `measured_at`, with the motion since replayed onto it.
    fn start(&mut self, fix: Pose, measured_at: Duration) {
        let (position, heading) = (self.noise.fix_position_m, self.noise.fix_heading_rad);
        let mut state = StateVector::zeros();
        (state[X], state[Y], state[THETA], state[ETA_R], state[ETA_L]) = (fix.x_m, fix.y_m, fix.heading_rad, 1.0, 1.0);
        let mut covariance = StateMatrix::zeros();
        for (index, variance) in [(X, position * position), (Y, position * position), (THETA, heading * heading)]
            .into_iter()
            .chain(SLIP_STATES.into_iter().zip(SLIP_VARIANCES))
            .chain([(GYRO_BIAS, self.noise.gyro_bias_rad_s.powi(2))])
        {
            covariance[(index, index)] = variance;
        }
        self.steps.retain(|step| step.at > measured_at);
        self.replay(0, state, covariance);
        self.at = Some(self.steps.back().map_or(measured_at, |step| step.at));
        self.rejected_in_a_row = 0;
    }

    /// One encoder step: predicted, then corrected by the step's gyro angle where there is one.
    fn stepped(
        &self,
        state: &StateVector<f64>,
        covariance: &StateMatrix<f64>,
        dt_s: f64,
        increments: &SideIncrements,
    ) -> (StateVector<f64>, StateMatrix<f64>) {
        let (next, next_covariance, with_previous_heading) = self.predicted(state, covariance, dt_s, increments);
        match increments.gyro_rad {
            Some(gyro_rad) => {
                let step = GyroStep {
                    previous_heading: state[THETA],
                    with_previous_heading,
                    previous_heading_variance: covariance[(THETA, THETA)],
                };
                self.gyro_corrected(next, next_covariance, dt_s, gyro_rad, step)
            }
            None => (next, next_covariance),
        }
    }

    /// The state and covariance corrected by the gyro's angle over the step just predicted:
    /// `z = θ_k − θ_{k−1} + b_g·Δt + v`, the turn the heading took over the step (a
    /// measurement of the state and of the state one step back, whose covariance with the
    /// state is `F·P_{k−1}·e_θ`). So the gyro sees the step's motion noise too, where a
    /// measurement of the wheels' predicted turn alone would take the encoders' noise for
    /// the slips' (and find a slip of 0 that fits a noisy turn best).
    fn gyro_corrected(
        &self,
        state: StateVector<f64>,
        covariance: StateMatrix<f64>,
        dt_s: f64,
        gyro_rad: f64,
        step: GyroStep,
    ) -> (StateVector<f64>, StateMatrix<f64>) {
        let measurement = self.noise.gyro_angle_per_sqrt_s.powi(2) * dt_s;
        let predicted_rad = state[THETA] - step.previous_heading + state[GYRO_BIAS] * dt_s;
        // Cov(x_k, z): P (e_θ + Δt e_b) − F P_{k−1} e_θ; Var(z) adds θ_{k−1}'s own variance.
        let along = covariance.column(THETA) + covariance.column(GYRO_BIAS) * dt_s;
        let spread = along - step.with_previous_heading;
        let innovation_variance = spread[THETA] + dt_s * spread[GYRO_BIAS]
            - step.with_previous_heading[THETA]
            - dt_s * step.with_previous_heading[GYRO_BIAS]
            + step.previous_heading_variance
            + measurement;
        let innovation = gyro_rad - predicted_rad;
        if !(innovation_variance > 0.0 && innovation * innovation <= GYRO_GATE_CHI2 * innovation_variance) {
            return (state, covariance);
        }
        let gain = spread / innovation_variance;
        let corrected = state + gain * innovation;
        // P − K S Kᵀ: a rank-one update, at 1 kHz cheaper than the Joseph form's products.
        let corrected_covariance = covariance - gain * gain.transpose() * innovation_variance;
        (corrected, 0.5 * (corrected_covariance + corrected_covariance.transpose()))
    }

    /// The state and covariance after one encoder step, and the new state's covariance with
    /// the old heading (`F·P·e_θ`, what the gyro's step measurement needs).
    fn predicted(
        &self,
        state: &StateVector<f64>,
        covariance: &StateMatrix<f64>,
        dt_s: f64,
        increments: &SideIncrements,
    ) -> (StateVector<f64>, StateMatrix<f64>, StateVector<f64>) {
        let RobotModel { wheel_radius_m: r, half_track_m: d, icr_offset_m: b } = self.model;
        let SideIncrements { right_rad, left_rad, .. } = *increments;
        let theta = state[THETA];
        let (sin_t, cos_t) = theta.sin_cos();
        // Each side's slip follows the force its wheels transmit; the creep, the weight's
        // component across the heading.
        let [torque_right, torque_left] = increments.slip_torques();
        let eta_r = state[ETA_R] + state[TORQUE_SLIP] * torque_right;
        let eta_l = state[ETA_L] + state[TORQUE_SLIP] * torque_left;
        let across = -state[ACROSS_X] * sin_t + state[ACROSS_Y] * cos_t;
        let across_dtheta = -state[ACROSS_X] * cos_t - state[ACROSS_Y] * sin_t;
        let lateral_per_m = state[LATERAL] + across;
        let ds = 0.5 * r * (eta_r * right_rad + eta_l * left_rad);
        let dtheta = 0.5 * r / d * (eta_r * right_rad - eta_l * left_rad);
        let lateral = lateral_per_m * ds.abs() - b * dtheta;
        let (sin_m, cos_m) = (theta + 0.5 * dtheta).sin_cos();
        let mut next = *state;
        next[X] += ds * cos_m - lateral * sin_m;
        next[Y] += ds * sin_m + lateral * cos_m;
        next[THETA] += dtheta;

        // ∂(x, y, θ)/∂(Δs, Δθ, Δl) at the mid-step heading, then the chain to the states and to
        // the wheel increments.
        let dx_dtheta = -0.5 * (ds * sin_m + lateral * cos_m);
        let dy_dtheta = 0.5 * (ds * cos_m - lateral * sin_m);
        let motion = |dds: f64, ddtheta: f64, ddl: f64| -> [f64; 3] {
            [cos_m * dds + dx_dtheta * ddtheta - sin_m * ddl, sin_m * dds + dy_dtheta * ddtheta + cos_m * ddl, ddtheta]
        };
        let ds_sign = if ds < 0.0 { -1.0 } else { 1.0 };
        // Δl through Δs and Δθ, and directly through the lateral slip per metre.
        let chained = |dds: f64, ddtheta: f64, dlateral_per_m: f64| {
            motion(dds, ddtheta, lateral_per_m * ds_sign * dds - b * ddtheta + ds.abs() * dlateral_per_m)
        };
        // (∂Δs, ∂Δθ) per unit of each side's η.
        let (ds_right, dtheta_right) = (0.5 * r * right_rad, 0.5 * r / d * right_rad);
        let (ds_left, dtheta_left) = (0.5 * r * left_rad, -0.5 * r / d * left_rad);
        // The Jacobian is the identity but for rows x, y, θ in columns θ … across_y: that 3×7
        // block (`coupling`) is all the propagation multiplies (the dense products cost a third
        // of a lockstep cycle).
        let columns: [(usize, [f64; 3]); 7] = [
            (THETA, {
                let [jx, jy, jt] = chained(0.0, 0.0, across_dtheta);
                [jx - ds * sin_m - lateral * cos_m, jy + ds * cos_m - lateral * sin_m, jt]
            }),
            (ETA_R, chained(ds_right, dtheta_right, 0.0)),
            (ETA_L, chained(ds_left, dtheta_left, 0.0)),
            (LATERAL, chained(0.0, 0.0, 1.0)),
            (
                TORQUE_SLIP,
                chained(
                    ds_right * torque_right + ds_left * torque_left,
                    dtheta_right * torque_right + dtheta_left * torque_left,
                    0.0,
                ),
            ),
            (ACROSS_X, chained(0.0, 0.0, -sin_t)),
            (ACROSS_Y, chained(0.0, 0.0, cos_t)),
        ];
        let mut coupling = SMatrix::<f64, 3, 7>::zeros();
        for (column, [jx, jy, jt]) in columns {
            coupling[(0, column - THETA)] = jx;
            coupling[(1, column - THETA)] = jy;
            coupling[(2, column - THETA)] = jt;
        }

        // The increments' noise enters through ∂f/∂(Δφ_R, Δφ_L), which is zero below θ; the
        // slips walk.
        let mut inputs = SMatrix::<f64, 3, 2>::zeros();
        for (column, eta, sign) in [(0, eta_r, 1.0), (1, eta_l, -1.0)] {
            let [jx, jy, jt] = chained(0.5 * r * eta, sign * 0.5 * r / d * eta, 0.0);
            inputs[(0, column)] = jx;
            inputs[(1, column)] = jy;
            inputs[(2, column)] = jt;
        }
        let increment_variance = self.noise.wheel_increment_rad.powi(2);

        // F P Fᵀ with F = I + [coupling in rows 0..3, columns 2..9]: first F P, then (F P) Fᵀ.
        let mut propagated = *covariance;
        let rows = coupling * covariance.fixed_rows::<7>(THETA);
        let mut top = propagated.fixed_rows_mut::<3>(X);
        top += rows;
        let with_previous_heading = propagated.column(THETA).into_owned();
        let columns = propagated.fixed_columns::<7>(THETA) * coupling.transpose();
        let mut left = propagated.fixed_columns_mut::<3>(X);
        left += columns;
        let mut pose_block = propagated.fixed_view_mut::<3, 3>(X, X);
        pose_block += inputs * inputs.transpose() * increment_variance;
        let walk = |per_sqrt_s: f64| per_sqrt_s * per_sqrt_s * dt_s;
        propagated[(ETA_R, ETA_R)] += walk(self.noise.eta_per_sqrt_s);
        propagated[(ETA_L, ETA_L)] += walk(self.noise.eta_per_sqrt_s);
        propagated[(LATERAL, LATERAL)] += walk(self.noise.lateral_per_sqrt_s);
        for field in [TORQUE_SLIP, ACROSS_X, ACROSS_Y] {
            propagated[(field, field)] += walk(self.noise.field_per_sqrt_s);
        }
        propagated[(GYRO_BIAS, GYRO_BIAS)] += walk(self.noise.gyro_bias_per_sqrt_s);
        let covariance = propagated;
        (next, 0.5 * (covariance + covariance.transpose()), with_previous_heading)
    }

    /// The state and covariance corrected by a fix; the fix's Mahalanobis distance² if the gate
    /// (where `gated`) rejects it.
    fn corrected(
        &self,
        state: &StateVector<f64>,
        covariance: &StateMatrix<f64>,
        fix: Pose,
        gated: bool,
    ) -> Result<(StateVector<f64>, StateMatrix<f64>, f64), f64> {
        let mut observe = SMatrix::<f64, 3, STATES>::zeros();
        for (row, column) in [(0, X), (1, Y), (2, THETA)] {
            observe[(row, column)] = 1.0;
        }
        let innovation =
            Vector3::new(fix.x_m - state[X], fix.y_m - state[Y], wrap_angle(fix.heading_rad - state[THETA]));
        let (position, heading) = (self.noise.fix_position_m, self.noise.fix_heading_rad);
        let measurement =
            Matrix3::from_diagonal(&Vector3::new(position * position, position * position, heading * heading));
        let innovation_covariance = observe * covariance * observe.transpose() + measurement;
        let Some(inverse) = innovation_covariance.try_inverse() else { return Err(f64::INFINITY) };
        let distance2 = (innovation.transpose() * inverse * innovation)[(0, 0)];
        if gated && !(distance2 <= self.noise.gate_chi2) {
            return Err(distance2);
        }
        let gain = covariance * observe.transpose() * inverse;
        let corrected = state + gain * innovation;
        // Joseph form: stays symmetric and positive with a 10-state, 1 kHz filter in f64.
        let keep = StateMatrix::identity() - gain * observe;
        let corrected_covariance = keep * covariance * keep.transpose() + gain * measurement * gain.transpose();
        Ok((corrected, corrected_covariance, distance2))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What the simulated robot's sides truly do.
    #[derive(Debug, Clone, Copy)]
    struct TrueSlip {
        p_right: f64,
        p_left: f64,
        lateral_per_m: f64,
        /// The drives' torques (per unit of rated), as they report them.
        torques: [f64; 2],
    }

    /// A deterministic Gaussian source (SplitMix64 and Box–Muller) for the simulated sensors.
    struct Gaussian(u64);

    impl Gaussian {
        fn uniform(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }

        fn sample(&mut self, sigma: f64) -> f64 {
            let (u1, u2) = (self.uniform().max(1e-300), self.uniform());
            sigma * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        }
    }

    /// A robot driving with these true per-side slips and creep (per metre), given the time and
    /// the heading, its encoders at 1 kHz and its fixes at 20 Hz with 30 ms of latency, both
    /// noisy; the filter's estimate every second.
    fn drive(
        true_slip: impl Fn(f64, f64) -> TrueSlip,
        wheel_rad_s: impl Fn(f64) -> (f64, f64),
        seconds: u64,
    ) -> (Vec<SlipEstimate>, Vec<(Duration, SlipFixOutcome)>) {
        drive_with_gyro(true_slip, wheel_rad_s, seconds, None, false, 1000)
    }

    /// [`drive`], with a gyro of this bias (rad/s) and the default's angle random walk where
    /// `gyro_bias_rad_s` is given, and an estimate every `every_ms`. With `ground_noise` the noise is
    /// the ground's (each step the wheels move the robot by a little more or less than they
    /// turn) and the encoders are exact, as on the plant with its 1 µrad encoders: an
    /// encoder's noise is in the turn the filter predicts and not in the one the gyro sees,
    /// and taken for a slip (why the core gives the gyro only to fine encoders).
    fn drive_with_gyro(
        true_slip: impl Fn(f64, f64) -> TrueSlip,
        wheel_rad_s: impl Fn(f64) -> (f64, f64),
        seconds: u64,
        gyro_bias_rad_s: Option<f64>,
        ground_noise: bool,
        every_ms: u64,
    ) -> (Vec<SlipEstimate>, Vec<(Duration, SlipFixOutcome)>) {
        let model = RobotModel::default();
        // The simulated fixes' 2 mm and 2 mrad, stated to the filter, and slips that hold (or
        // step): a slow walk (the default's faster walk is for a wall's swinging slips).
        let stated = SlipFilterNoise {
            fix_position_m: 0.002,
            fix_heading_rad: 0.002,
            eta_per_sqrt_s: 0.005,
            ..SlipFilterNoise::default()
        };
        let mut filter = SlipFilter::new(model, stated);
        let mut noise = Gaussian(7);
        let (r, d, b) = (model.wheel_radius_m, model.half_track_m, model.icr_offset_m);
        let mut truth = (0.3, -0.2, 0.4);
        let mut poses: VecDeque<(Duration, Pose)> = VecDeque::new();
        let mut estimates = Vec::new();
        let mut refused = Vec::new();
        let step = Duration::from_millis(1);
        let latency = Duration::from_millis(30);
        for ms in 0..=seconds * 1000 {
            let at = Duration::from_millis(ms);
            if ms > 0 {
                let (right, left) = wheel_rad_s(at.as_secs_f64());
                let TrueSlip { p_right: p_r, p_left: p_l, lateral_per_m, torques } =
                    true_slip(at.as_secs_f64(), truth.2);
                let (eta_r, eta_l) = (1.0 / p_r, 1.0 / p_l);
                let (right_rad, left_rad) = (right * step.as_secs_f64(), left * step.as_secs_f64());
                let (ground_right, ground_left) = if ground_noise {
                    (right_rad + noise.sample(2e-4), left_rad + noise.sample(2e-4))
                } else {
                    (right_rad, left_rad)
                };
                let ds = 0.5 * r * (eta_r * ground_right + eta_l * ground_left);
                let dtheta = 0.5 * r / d * (eta_r * ground_right - eta_l * ground_left);
                let lateral = lateral_per_m * ds.abs() - b * dtheta;
                let (sin_m, cos_m) = (truth.2 + 0.5 * dtheta).sin_cos();
                truth =
                    (truth.0 + ds * cos_m - lateral * sin_m, truth.1 + ds * sin_m + lateral * cos_m, truth.2 + dtheta);
                let measured =
                    |rad: f64, noise: &mut Gaussian| if ground_noise { rad } else { rad + noise.sample(2e-4) };
                let angle_walk = stated.gyro_angle_per_sqrt_s * step.as_secs_f64().sqrt();
                let increments = SideIncrements {
                    right_rad: measured(right_rad, &mut noise),
                    left_rad: measured(left_rad, &mut noise),
                    right_torque: torques[0],
                    left_torque: torques[1],
                    gyro_rad: gyro_bias_rad_s.map(|bias| dtheta + bias * step.as_secs_f64() + noise.sample(angle_walk)),
                };
                filter.on_wheel_increments(increments, at);
            }
            poses.push_back((at, Pose::new(truth.0, truth.1, truth.2)));
            if ms % 50 == 0 && at >= latency {
                let measured_at = at - latency;
                let (_, pose) = *poses.iter().find(|(t, _)| *t == measured_at).unwrap();
                let fix = Pose::new(
                    pose.x_m + noise.sample(0.002),
                    pose.y_m + noise.sample(0.002),
                    pose.heading_rad + noise.sample(0.002),
                );
                match filter.on_fix(fix, measured_at) {
                    SlipFixOutcome::Applied | SlipFixOutcome::Started => {}
                    other => refused.push((measured_at, other)),
                }
            }
            while poses.front().is_some_and(|(t, _)| *t + Duration::from_secs(1) < at) {
                poses.pop_front();
            }
            if ms % every_ms == 0 && ms > 0 {
                estimates.push(filter.estimate().unwrap());
            }
        }
        (estimates, refused)
    }

    #[test]
    fn opposite_side_slips_and_creep_converge_on_a_turn_within_3_sigma() {
        // Turning left at 0.8 m/s on a 1.5 m radius: the outer side slips forward (p > 1), the
        // inner one skids (p < 1); the robot creeps 2 cm/s to its right.
        let (p_right, p_left, lateral) = (1.10, 0.92, -0.02);
        let speed_m_s = 0.5 * RobotModel::default().wheel_radius_m * (9.0 / p_right + 7.0 / p_left);
        let lateral_per_m = lateral / speed_m_s;
        let slip = TrueSlip { p_right, p_left, lateral_per_m, torques: [0.2, 0.1] };
        let (estimates, refused) = drive(|_, _| slip, |_| (9.0, 7.0), 10);
        assert_eq!(refused, []);
        let last = estimates.last().unwrap();
        // Within 1 % of p and 5 mm/s after 5 s, and within 3σ of what the filter says.
        for estimate in &estimates[4..] {
            assert!((estimate.p_right - p_right).abs() < 0.01, "{estimate:?}");
            assert!((estimate.p_left - p_left).abs() < 0.01, "{estimate:?}");
            assert!((estimate.lateral_m_s - lateral).abs() < 0.005, "{estimate:?}");
        }
        assert!((last.p_right - p_right).abs() < 3.0 * last.p_right_sigma, "{last:?}");
        assert!((last.p_left - p_left).abs() < 3.0 * last.p_left_sigma, "{last:?}");
        assert!((last.lateral_per_m - lateral_per_m).abs() < 3.0 * last.lateral_per_m_sigma, "{last:?}");
    }

    #[test]
    fn a_gyro_narrows_the_sides_slips_and_finds_its_own_bias() {
        // The turn of the first test, the ground's noise in the motion, with and without a
        // gyro 0.3°/s off.
        let (p_right, p_left) = (1.10, 0.92);
        let slip = TrueSlip { p_right, p_left, lateral_per_m: -0.02, torques: [0.2, 0.1] };
        let run = |gyro: Option<f64>| {
            let (estimates, refused) = drive_with_gyro(|_, _| slip, |_| (9.0, 7.0), 10, gyro, true, 1000);
            assert_eq!(refused, [], "{gyro:?}");
            *estimates.last().unwrap()
        };
        let bias = 0.3_f64.to_radians();
        let (without, with) = (run(None), run(Some(bias)));
        assert!((with.gyro_bias_rad_s.unwrap() - bias).abs() < 5e-4, "{with:?}");
        assert_eq!(without.gyro_bias_rad_s, None, "no gyro, no bias estimate");
        for (estimate, truth) in [(with.p_right, p_right), (with.p_left, p_left)] {
            assert!((estimate - truth).abs() < 0.01, "{with:?}");
        }
        // The sides' difference is what the gyro sees: both σ narrower.
        assert!(with.p_right_sigma < 0.95 * without.p_right_sigma, "{with:?}\n{without:?}");
        assert!(with.p_left_sigma < 0.95 * without.p_left_sigma, "{with:?}\n{without:?}");
    }

    #[test]
    fn a_gyro_reading_far_off_the_turn_is_left_out() {
        let mut filter = SlipFilter::new(RobotModel::default(), SlipFilterNoise::default());
        filter.on_fix(Pose::new(0.0, 0.0, 0.0), Duration::ZERO);
        let straight =
            SideIncrements { right_rad: 0.008, left_rad: 0.008, gyro_rad: Some(0.0), ..SideIncrements::default() };
        for ms in 1..=100 {
            filter.on_wheel_increments(straight, Duration::from_millis(ms));
        }
        let before = filter.estimate().unwrap();
        // A gyro that reads a turn of 50 mrad in a millisecond on a straight line (a spike):
        // the step is predicted and the reading refused.
        filter.on_wheel_increments(SideIncrements { gyro_rad: Some(0.05), ..straight }, Duration::from_millis(101));
        let after = filter.estimate().unwrap();
        assert!((after.pose.heading_rad - before.pose.heading_rad).abs() < 1e-6, "{after:?}");
        assert!((after.p_right - before.p_right).abs() < 1e-6, "{after:?}");
        // NaN from the gyro is no step at all.
        let nan = SideIncrements { gyro_rad: Some(f64::NAN), ..straight };
        filter.on_wheel_increments(nan, Duration::from_millis(102));
        assert_eq!(filter.estimate().unwrap(), after);
    }

    #[test]
    fn slips_that_follow_the_torque_and_the_heading_on_a_wall_are_followed_around_the_circle() {
        // A circle on a vertical wall (downhill −y): both sides' drives give more torque going
        // uphill (the traction then carries the weight), and slip with it; the robot creeps
        // down the wall, across its heading. The slips change all the way round.
        let truth = |heading: f64| {
            let (uphill_along, downhill_across) = (heading.sin(), heading.cos());
            let torques = [0.25 + 0.2 * uphill_along, 0.05 + 0.2 * uphill_along];
            // η = η0 − k_τ·torque, with k_τ = 0.4 per rated torque.
            let p_right = 1.0 / (0.97 - 0.4 * torques[0]);
            let p_left = 1.0 / (1.07 - 0.4 * torques[1]);
            TrueSlip { p_right, p_left, lateral_per_m: -0.06 * downhill_across, torques }
        };
        let (estimates, refused) = drive(|_, heading| truth(heading), |_| (9.0, 7.0), 30);
        let truth = |heading: f64| {
            let slip = truth(heading);
            (slip.p_right, slip.p_left, slip.lateral_per_m)
        };
        assert_eq!(refused, []);
        // After two laps (a lap takes about 12 s) the filter has the plane's fields.
        let mut worst: (f64, f64) = (0.0, 0.0);
        for estimate in &estimates[24..] {
            let (p_r, p_l, lateral_per_m) = truth(estimate.pose.heading_rad);
            worst.0 = worst.0.max((estimate.p_right - p_r).abs()).max((estimate.p_left - p_l).abs());
            worst.1 = worst.1.max((estimate.lateral_per_m - lateral_per_m).abs());
        }
        assert!(worst.0 < 0.01 && worst.1 < 0.005, "{worst:?}");
    }

    #[test]
    fn a_slip_that_changes_mid_run_is_followed() {
        // Equal slip on a straight line; at 5 s the right side reaches paint and its p jumps.
        let slips = |t: f64, _| {
            let p_right = if t < 5.0 { 1.05 } else { 1.25 };
            TrueSlip { p_right, p_left: 1.05, lateral_per_m: 0.0, torques: [0.1; 2] }
        };
        let (estimates, refused) = drive(slips, |_| (8.0, 8.0), 10);
        // Fixes are refused only in the second after the jump, until the slip states reopen.
        let after_jump = Duration::from_secs(5)..Duration::from_secs(6);
        assert!(refused.iter().all(|(at, _)| after_jump.contains(at)), "{refused:?}");
        assert!(refused.iter().any(|(_, outcome)| *outcome == SlipFixOutcome::Reopened), "{refused:?}");
        let before = estimates[3];
        assert!((before.p_right - 1.05).abs() < 0.01 && (before.p_left - 1.05).abs() < 0.01, "{before:?}");
        // Three seconds after the jump it has been followed.
        let after = estimates[7];
        assert!((after.p_right - 1.25).abs() < 0.015 && (after.p_left - 1.05).abs() < 0.015, "{after:?}");
    }

    #[test]
    fn the_covariance_propagation_is_the_motions_jacobian_by_finite_differences() {
        let filter = SlipFilter::new(RobotModel::default(), SlipFilterNoise::default());
        let mut state = StateVector::zeros();
        for (index, value) in [0.3, -0.2, 0.7, 0.95, 1.08, 0.02, 0.3, -0.04, 0.05, 0.004].into_iter().enumerate() {
            state[index] = value;
        }
        let increments =
            SideIncrements { right_rad: 0.011, left_rad: 0.007, right_torque: 0.4, left_torque: -0.2, gyro_rad: None };
        let step = |state: &StateVector<f64>| filter.predicted(state, &StateMatrix::zeros(), 0.001, &increments).0;
        let mut jacobian = StateMatrix::zeros();
        for column in 0..STATES {
            let h = 1e-6;
            let (mut ahead, mut behind) = (state, state);
            ahead[column] += h;
            behind[column] -= h;
            jacobian.set_column(column, &((step(&ahead) - step(&behind)) / (2.0 * h)));
        }
        // With P = I the propagated covariance less the process noise is F Fᵀ.
        let propagated = filter.predicted(&state, &StateMatrix::identity(), 0.001, &increments).1;
        let noise_only = filter.predicted(&state, &StateMatrix::zeros(), 0.001, &increments).1;
        let difference = (propagated - noise_only - jacobian * jacobian.transpose()).abs().max();
        assert!(difference < 1e-9, "{difference:e}");
    }

    #[test]
    fn an_outlying_fix_is_rejected_and_leaves_the_estimate_alone() {
        let mut filter = SlipFilter::new(RobotModel::default(), SlipFilterNoise::default());
        assert_eq!(filter.on_fix(Pose::new(0.0, 0.0, 0.0), Duration::ZERO), SlipFixOutcome::Started);
        for ms in 1..=100 {
            let increments = SideIncrements { right_rad: 0.008, left_rad: 0.008, ..SideIncrements::default() };
            filter.on_wheel_increments(increments, Duration::from_millis(ms));
        }
        let before = filter.estimate().unwrap();
        let outcome = filter.on_fix(Pose::new(0.5, 0.3, 0.0), Duration::from_millis(100));
        assert!(matches!(outcome, SlipFixOutcome::Rejected { distance2 } if distance2 > 100.0), "{outcome:?}");
        // The state is untouched; the fixes' consistency has noted the outlier.
        let after = filter.estimate().unwrap();
        assert!(after.recent_fix_distance2 > before.recent_fix_distance2, "{after:?}");
        assert_eq!(SlipEstimate { recent_fix_distance2: before.recent_fix_distance2, ..after }, before);
        let nan = filter.on_fix(Pose::new(f64::NAN, 0.0, 0.0), Duration::from_millis(100));
        assert!(matches!(nan, SlipFixOutcome::Rejected { .. }));
        let old = filter.on_fix(Pose::new(0.0, 0.0, 0.0), Duration::ZERO);
        assert_eq!(old, SlipFixOutcome::TooOld);
    }
}
