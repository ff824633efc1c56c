//! Per-side slip and lateral creep, estimated on line: an extended Kalman filter on
//! `(x, y, θ, η_R, η_L, v_lat)` from the wheel encoders and the pose fixes.
//!
//! The control core feeds it the same encoder samples and fixes as the pose estimator, and its
//! estimate goes out in the telemetry (and so into the recording, beside the truth). No law
//! acts on it yet: that is issue 17's per-side law. A gyro (also issue 17) would add a yaw-rate
//! measurement.
//!
//! `η_i = 1/p_i` is each side's wheel-to-ground speed ratio (eq. 9 with the two parameters the
//! paper folds into one), and `v_lat` the body's lateral slip velocity to its left beyond the
//! ICR offset's `−b·ω` (downhill creep on a tilted plane). Skid-steer turning makes the two
//! sides slip with opposite signs, so `η_R` and `η_L` are separate states. Both enter the
//! motion linearly:
//!
//! - distance `Δs = r/2 (η_R Δφ_R + η_L Δφ_L)`, turn `Δθ = r/(2d) (η_R Δφ_R − η_L Δφ_L)`,
//! - lateral displacement `Δl = v_lat Δt − b Δθ`,
//! - position advanced along the chord at the mid-step heading `θ + Δθ/2`.
//!
//! `η_R`, `η_L` and `v_lat` are random walks. They are observable while both sides turn: a fix
//! fixes `Δs`, `Δθ` and `Δl`, and `Δs ± d Δθ` isolates each side.
//!
//! A fix measured in the past (the localisation's latency) is applied where it belongs. The
//! filter keeps the last second of its steps, goes back to the step at the fix's time, updates
//! there, and replays the encoder increments since. A fix whose Mahalanobis distance exceeds
//! the gate is rejected, as the pose estimator rejects outliers. But a slip that changes at
//! once (one side reaches paint) also makes the fixes disagree, fix after fix: after
//! [`REOPEN_AFTER_REJECTIONS`] rejections in a row the slip states' uncertainty is reopened to
//! where it started and the fix is taken. So a lone outlier is refused and a new surface is
//! learnt. A localisation that jumps and stays is taken too: telling the two apart is the
//! supervisor's job, as it is for the pose estimator.

use std::collections::VecDeque;
use std::time::Duration;

use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3, Vector6};

use crate::config::RobotModel;
use crate::pose::Pose;
use crate::pose::wrap_angle;

/// State indices.
const X: usize = 0;
const Y: usize = 1;
const THETA: usize = 2;
const ETA_R: usize = 3;
const ETA_L: usize = 4;
const V_LAT: usize = 5;

/// How far back a fix can be applied.
const HISTORY: Duration = Duration::from_secs(1);
/// Fixes rejected in a row after which the slip states are reopened and the next is taken.
const REOPEN_AFTER_REJECTIONS: u32 = 3;
/// The slip states' starting variances: `η` within ±0.3 (slip ratios of about ±30 %) and the
/// creep within ±0.1 m/s, at 1σ.
const ETA_VARIANCE: f64 = 0.09;
const LATERAL_VARIANCE: f64 = 0.01;

/// Noise levels of the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlipFilterNoise {
    /// One encoder increment's noise (rad), quantisation included.
    pub wheel_increment_rad: f64,
    /// Random walk of each `η` (1/√s).
    pub eta_per_sqrt_s: f64,
    /// Random walk of the lateral slip velocity (m/s per √s).
    pub lateral_m_s_per_sqrt_s: f64,
    /// A fix's position noise (m).
    pub fix_position_m: f64,
    /// A fix's heading noise (rad).
    pub fix_heading_rad: f64,
    /// Mahalanobis distance² beyond which a fix is rejected (χ², 3 degrees of freedom;
    /// 16.27 rejects one good fix in a thousand).
    pub gate_chi2: f64,
}

impl Default for SlipFilterNoise {
    fn default() -> Self {
        Self {
            wheel_increment_rad: 2e-4,
            eta_per_sqrt_s: 0.005,
            lateral_m_s_per_sqrt_s: 0.005,
            fix_position_m: 0.002,
            fix_heading_rad: 0.002,
            gate_chi2: 16.27,
        }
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
    /// Lateral slip velocity, to the body's left.
    pub lateral_m_s: f64,
    /// One standard deviation of `p_right`.
    pub p_right_sigma: f64,
    /// One standard deviation of `p_left`.
    pub p_left_sigma: f64,
    /// One standard deviation of `lateral_m_s`.
    pub lateral_sigma_m_s: f64,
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

/// One encoder step as the filter took it, kept to replay after a late fix.
#[derive(Debug, Clone, Copy)]
struct Step {
    /// The step's end.
    at: Duration,
    dt_s: f64,
    right_rad: f64,
    left_rad: f64,
    /// The estimate after the step.
    state: Vector6<f64>,
    covariance: Matrix6<f64>,
}

/// The filter.
#[derive(Debug, Clone)]
pub struct SlipFilter {
    model: RobotModel,
    noise: SlipFilterNoise,
    state: Vector6<f64>,
    covariance: Matrix6<f64>,
    /// Time of the estimate; `None` before the first fix.
    at: Option<Duration>,
    /// The last encoder sample's time, before the first fix too.
    last_increment_at: Option<Duration>,
    /// The last second of steps; before the first fix, their increments alone (the fix that
    /// starts the filter was measured in the past, and the motion since is replayed onto it).
    steps: VecDeque<Step>,
    rejected_in_a_row: u32,
}

impl SlipFilter {
    /// A filter for a robot of this geometry; it starts at the first fix, with no slip
    /// (`η = 1`, `v_lat = 0`) and a wide uncertainty about it.
    pub fn new(model: RobotModel, noise: SlipFilterNoise) -> Self {
        Self {
            model,
            noise,
            state: Vector6::zeros(),
            covariance: Matrix6::zeros(),
            at: None,
            last_increment_at: None,
            steps: VecDeque::new(),
            rejected_in_a_row: 0,
        }
    }

    /// The estimate, once a first fix has arrived.
    pub fn estimate(&self) -> Option<SlipEstimate> {
        self.at?;
        let s = &self.state;
        let sigma = |i: usize| self.covariance[(i, i)].max(0.0).sqrt();
        // p = 1/η; σ_p ≈ σ_η / η².
        Some(SlipEstimate {
            pose: Pose::new(s[X], s[Y], s[THETA]),
            p_right: 1.0 / s[ETA_R],
            p_left: 1.0 / s[ETA_L],
            lateral_m_s: s[V_LAT],
            p_right_sigma: sigma(ETA_R) / (s[ETA_R] * s[ETA_R]),
            p_left_sigma: sigma(ETA_L) / (s[ETA_L] * s[ETA_L]),
            lateral_sigma_m_s: sigma(V_LAT),
        })
    }

    /// Each side's mean wheel rotation since the last call (rad), over the interval ending at
    /// `at` (the SYNC that sampled the encoders).
    pub fn on_wheel_increments(&mut self, right_rad: f64, left_rad: f64, at: Duration) {
        if !(right_rad.is_finite() && left_rad.is_finite()) || self.last_increment_at.is_some_and(|last| at <= last) {
            return;
        }
        let Some(last) = self.last_increment_at.replace(at) else { return };
        let dt_s = (at - last).as_secs_f64();
        let (state, covariance) = match self.at {
            Some(_) => self.predicted(&self.state, &self.covariance, dt_s, right_rad, left_rad),
            None => (Vector6::zeros(), Matrix6::zeros()),
        };
        if self.at.is_some() {
            self.state = state;
            self.covariance = covariance;
            self.at = Some(at);
        }
        self.steps.push_back(Step { at, dt_s, right_rad, left_rad, state, covariance });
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
        let corrected = match self.corrected(&state, &covariance, fix, true) {
            Ok(corrected) => corrected,
            Err(distance2) if self.rejected_in_a_row + 1 < REOPEN_AFTER_REJECTIONS => {
                self.rejected_in_a_row += 1;
                return SlipFixOutcome::Rejected { distance2 };
            }
            Err(_) => {
                // The model has been wrong fix after fix: what it was sure of, it is no longer.
                for (index, variance) in [(ETA_R, ETA_VARIANCE), (ETA_L, ETA_VARIANCE), (V_LAT, LATERAL_VARIANCE)] {
                    for other in 0..6 {
                        covariance[(index, other)] = 0.0;
                        covariance[(other, index)] = 0.0;
                    }
                    covariance[(index, index)] = variance;
                }
                outcome = SlipFixOutcome::Reopened;
                match self.corrected(&state, &covariance, fix, false) {
                    Ok(corrected) => corrected,
                    Err(distance2) => return SlipFixOutcome::Rejected { distance2 },
                }
            }
        };
        self.rejected_in_a_row = 0;
        (state, covariance) = corrected;
        self.replay(replay_from, state, covariance);
        outcome
    }

    /// Take `state` and `covariance` as the estimate before step `from`, and the encoder steps
    /// from there on again, onto it.
    fn replay(&mut self, from: usize, mut state: Vector6<f64>, mut covariance: Matrix6<f64>) {
        for index in from..self.steps.len() {
            let step = self.steps[index];
            (state, covariance) = self.predicted(&state, &covariance, step.dt_s, step.right_rad, step.left_rad);
            self.steps[index].state = state;
            self.steps[index].covariance = covariance;
        }
        self.state = state;
        self.covariance = covariance;
    }

    /// Start from a fix measured at `measured_at`, with the motion since replayed onto it.
    fn start(&mut self, fix: Pose, measured_at: Duration) {
        let (position, heading) = (self.noise.fix_position_m, self.noise.fix_heading_rad);
        let state = Vector6::new(fix.x_m, fix.y_m, fix.heading_rad, 1.0, 1.0, 0.0);
        let covariance = Matrix6::from_diagonal(&Vector6::new(
            position * position,
            position * position,
            heading * heading,
            ETA_VARIANCE,
            ETA_VARIANCE,
            LATERAL_VARIANCE,
        ));
        self.steps.retain(|step| step.at > measured_at);
        self.replay(0, state, covariance);
        self.at = Some(self.steps.back().map_or(measured_at, |step| step.at));
        self.rejected_in_a_row = 0;
    }

    /// The state and covariance after one encoder step.
    fn predicted(
        &self,
        state: &Vector6<f64>,
        covariance: &Matrix6<f64>,
        dt_s: f64,
        right_rad: f64,
        left_rad: f64,
    ) -> (Vector6<f64>, Matrix6<f64>) {
        let RobotModel { wheel_radius_m: r, half_track_m: d, icr_offset_m: b } = self.model;
        let (theta, eta_r, eta_l, v_lat) = (state[THETA], state[ETA_R], state[ETA_L], state[V_LAT]);
        let ds = 0.5 * r * (eta_r * right_rad + eta_l * left_rad);
        let dtheta = 0.5 * r / d * (eta_r * right_rad - eta_l * left_rad);
        let lateral = v_lat * dt_s - b * dtheta;
        let (sin_m, cos_m) = (theta + 0.5 * dtheta).sin_cos();
        let mut next = *state;
        next[X] += ds * cos_m - lateral * sin_m;
        next[Y] += ds * sin_m + lateral * cos_m;
        next[THETA] += dtheta;

        // ∂(x, y, θ)/∂(Δs, Δθ, Δl) at the mid-step heading, then the chain to the states and to
        // the wheel increments.
        let dx_ds = cos_m;
        let dy_ds = sin_m;
        let dx_dtheta = -0.5 * (ds * sin_m + lateral * cos_m);
        let dy_dtheta = 0.5 * (ds * cos_m - lateral * sin_m);
        let motion = |dds: f64, ddtheta: f64, ddl: f64| -> [f64; 3] {
            [dx_ds * dds + dx_dtheta * ddtheta - sin_m * ddl, dy_ds * dds + dy_dtheta * ddtheta + cos_m * ddl, ddtheta]
        };
        // The Jacobian is the identity but for rows x, y, θ in columns θ, η_R, η_L, v_lat: that
        // 3×4 block (`coupling`) is all the propagation multiplies, an eighth of the dense 6×6
        // products (they cost a third of a lockstep cycle).
        let mut coupling = SMatrix::<f64, 3, 4>::zeros();
        coupling[(0, 0)] = -ds * sin_m - lateral * cos_m;
        coupling[(1, 0)] = ds * cos_m - lateral * sin_m;
        let columns = [
            (ETA_R, 0.5 * r * right_rad, 0.5 * r / d * right_rad),
            (ETA_L, 0.5 * r * left_rad, -0.5 * r / d * left_rad),
        ];
        for (column, dds, ddtheta) in columns {
            let [jx, jy, jt] = motion(dds, ddtheta, -b * ddtheta);
            coupling[(0, column - THETA)] = jx;
            coupling[(1, column - THETA)] = jy;
            coupling[(2, column - THETA)] = jt;
        }
        let [jx, jy, _] = motion(0.0, 0.0, dt_s);
        coupling[(0, V_LAT - THETA)] = jx;
        coupling[(1, V_LAT - THETA)] = jy;

        // The increments' noise enters through ∂f/∂(Δφ_R, Δφ_L), which is zero below θ; the
        // slips walk.
        let mut inputs = SMatrix::<f64, 3, 2>::zeros();
        for (column, eta, sign) in [(0, eta_r, 1.0), (1, eta_l, -1.0)] {
            let (dds, ddtheta) = (0.5 * r * eta, sign * 0.5 * r / d * eta);
            let [jx, jy, jt] = motion(dds, ddtheta, -b * ddtheta);
            inputs[(0, column)] = jx;
            inputs[(1, column)] = jy;
            inputs[(2, column)] = jt;
        }
        let increment_variance = self.noise.wheel_increment_rad.powi(2);

        // F P Fᵀ with F = I + [coupling in rows 0..3, columns 2..6]: first F P, then (F P) Fᵀ.
        let mut propagated = *covariance;
        let rows = coupling * covariance.fixed_rows::<4>(THETA);
        let mut top = propagated.fixed_rows_mut::<3>(X);
        top += rows;
        let columns = propagated.fixed_columns::<4>(THETA) * coupling.transpose();
        let mut left = propagated.fixed_columns_mut::<3>(X);
        left += columns;
        let mut pose_block = propagated.fixed_view_mut::<3, 3>(X, X);
        pose_block += inputs * inputs.transpose() * increment_variance;
        propagated[(ETA_R, ETA_R)] += self.noise.eta_per_sqrt_s.powi(2) * dt_s;
        propagated[(ETA_L, ETA_L)] += self.noise.eta_per_sqrt_s.powi(2) * dt_s;
        propagated[(V_LAT, V_LAT)] += self.noise.lateral_m_s_per_sqrt_s.powi(2) * dt_s;
        let covariance = propagated;
        (next, 0.5 * (covariance + covariance.transpose()))
    }

    /// The state and covariance corrected by a fix; the fix's Mahalanobis distance² if the gate
    /// (where `gated`) rejects it.
    fn corrected(
        &self,
        state: &Vector6<f64>,
        covariance: &Matrix6<f64>,
        fix: Pose,
        gated: bool,
    ) -> Result<(Vector6<f64>, Matrix6<f64>), f64> {
        let observe = SMatrix::<f64, 3, 6>::from_row_slice(&[
            1.0, 0.0, 0.0, 0.0, 0.0, 0.0, //
            0.0, 1.0, 0.0, 0.0, 0.0, 0.0, //
            0.0, 0.0, 1.0, 0.0, 0.0, 0.0,
        ]);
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
        // Joseph form: stays symmetric and positive with a 6-state, 1 kHz filter in f64.
        let keep = Matrix6::identity() - gain * observe;
        let corrected_covariance = keep * covariance * keep.transpose() + gain * measurement * gain.transpose();
        Ok((corrected, corrected_covariance))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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

    /// A robot driving with these true per-side slips and creep, its encoders at 1 kHz and its
    /// fixes at 20 Hz with 30 ms of latency, both noisy; the filter's estimate every second.
    fn drive(
        true_p: impl Fn(f64) -> (f64, f64),
        lateral_m_s: f64,
        wheel_rad_s: impl Fn(f64) -> (f64, f64),
        seconds: u64,
    ) -> (Vec<SlipEstimate>, Vec<(Duration, SlipFixOutcome)>) {
        let model = RobotModel::default();
        let mut filter = SlipFilter::new(model, SlipFilterNoise::default());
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
                let (p_r, p_l) = true_p(at.as_secs_f64());
                let (eta_r, eta_l) = (1.0 / p_r, 1.0 / p_l);
                let (right_rad, left_rad) = (right * step.as_secs_f64(), left * step.as_secs_f64());
                let ds = 0.5 * r * (eta_r * right_rad + eta_l * left_rad);
                let dtheta = 0.5 * r / d * (eta_r * right_rad - eta_l * left_rad);
                let lateral = lateral_m_s * step.as_secs_f64() - b * dtheta;
                let (sin_m, cos_m) = (truth.2 + 0.5 * dtheta).sin_cos();
                truth =
                    (truth.0 + ds * cos_m - lateral * sin_m, truth.1 + ds * sin_m + lateral * cos_m, truth.2 + dtheta);
                let measured = |rad: f64, noise: &mut Gaussian| rad + noise.sample(2e-4);
                filter.on_wheel_increments(measured(right_rad, &mut noise), measured(left_rad, &mut noise), at);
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
            if ms % 1000 == 0 && ms > 0 {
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
        let (estimates, refused) = drive(|_| (p_right, p_left), lateral, |_| (9.0, 7.0), 10);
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
        assert!((last.lateral_m_s - lateral).abs() < 3.0 * last.lateral_sigma_m_s, "{last:?}");
    }

    #[test]
    fn a_slip_that_changes_mid_run_is_followed() {
        // Equal slip on a straight line; at 5 s the right side reaches paint and its p jumps.
        let slips = |t: f64| if t < 5.0 { (1.05, 1.05) } else { (1.25, 1.05) };
        let (estimates, refused) = drive(slips, 0.0, |_| (8.0, 8.0), 10);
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
    fn an_outlying_fix_is_rejected_and_leaves_the_estimate_alone() {
        let mut filter = SlipFilter::new(RobotModel::default(), SlipFilterNoise::default());
        assert_eq!(filter.on_fix(Pose::new(0.0, 0.0, 0.0), Duration::ZERO), SlipFixOutcome::Started);
        for ms in 1..=100 {
            filter.on_wheel_increments(0.008, 0.008, Duration::from_millis(ms));
        }
        let before = filter.estimate().unwrap();
        let outcome = filter.on_fix(Pose::new(0.5, 0.3, 0.0), Duration::from_millis(100));
        assert!(matches!(outcome, SlipFixOutcome::Rejected { distance2 } if distance2 > 100.0), "{outcome:?}");
        assert_eq!(filter.estimate().unwrap(), before);
        let nan = filter.on_fix(Pose::new(f64::NAN, 0.0, 0.0), Duration::from_millis(100));
        assert!(matches!(nan, SlipFixOutcome::Rejected { .. }));
        let old = filter.on_fix(Pose::new(0.0, 0.0, 0.0), Duration::ZERO);
        assert_eq!(old, SlipFixOutcome::TooOld);
    }
}
