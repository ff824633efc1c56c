//! The pose estimate: wheel odometry between pose fixes, using the slip estimate (eq. 9 with
//! p̂ on both sides), and latency-compensated fixes from the localisation.
//!
//! A fix measured at `t_fix` arrives later. The estimator keeps the odometry poses of the last
//! second; on a fix it replays the odometry motion since `t_fix` on top of it
//! (`estimate = fix ⊕ odom(t_fix)⁻¹ ⊕ odom(now)`), so latency does not pull the estimate back.

use std::collections::VecDeque;
use std::time::Duration;

use crate::config::RobotModel;
use crate::pose::{BodyTwist, Pose};

/// How far back fixes can be compensated.
const HISTORY: Duration = Duration::from_secs(1);

#[derive(Debug, Clone)]
pub struct PoseEstimator {
    model: RobotModel,
    pose: Option<Pose>,
    /// Time the estimate refers to: the sample time of the last wheel positions.
    at: Duration,
    last_positions_urad: Option<[i32; 4]>,
    history: VecDeque<(Duration, Pose)>,
    fixes_applied: u64,
    fixes_too_old: u64,
}

impl PoseEstimator {
    pub fn new(model: RobotModel) -> Self {
        Self {
            model,
            pose: None,
            at: Duration::ZERO,
            last_positions_urad: None,
            history: VecDeque::new(),
            fixes_applied: 0,
            fixes_too_old: 0,
        }
    }

    /// The estimate, once a first fix has arrived.
    pub fn pose(&self) -> Option<Pose> {
        self.pose
    }

    pub fn fixes_applied(&self) -> u64 {
        self.fixes_applied
    }

    pub fn fixes_too_old(&self) -> u64 {
        self.fixes_too_old
    }

    /// Wheel positions sampled at `sampled_at` (the SYNC that produced them), in the order of
    /// [`cmor_protocol::robot::Wheel::ALL`]. Differences wrap like the encoder counters.
    pub fn on_wheel_positions(&mut self, positions_urad: [i32; 4], sampled_at: Duration, p_hat: f64) {
        let previous = self.last_positions_urad.replace(positions_urad);
        let (Some(previous), Some(pose)) = (previous, self.pose) else {
            self.at = sampled_at;
            return;
        };
        let delta_rad: [f64; 4] =
            std::array::from_fn(|i| f64::from(positions_urad[i].wrapping_sub(previous[i])) * 1e-6);
        // Wheel::ALL order: front-left, front-right, rear-right, rear-left.
        let right_rad = 0.5 * (delta_rad[1] + delta_rad[2]) / p_hat;
        let left_rad = 0.5 * (delta_rad[0] + delta_rad[3]) / p_hat;
        let r = self.model.wheel_radius_m;
        let distance_m = r / 2.0 * (right_rad + left_rad);
        let turn_rad = r / (2.0 * self.model.half_track_m) * (right_rad - left_rad);
        // One step of constant twist over unit time carries exactly this distance and turn.
        let step = BodyTwist { speed_m_s: distance_m, yaw_rate_rad_s: turn_rad };
        let pose = pose.advanced(step, self.model.icr_offset_m, 1.0);
        self.set(pose, sampled_at);
    }

    /// A pose fix measured at `measured_at`.
    pub fn on_fix(&mut self, fix: Pose, measured_at: Duration) {
        let Some(current) = self.pose else {
            self.set(fix, measured_at.max(self.at));
            self.fixes_applied += 1;
            return;
        };
        if measured_at >= self.at {
            self.set(Pose { heading_rad: continuous(fix.heading_rad, current.heading_rad), ..fix }, self.at);
            self.fixes_applied += 1;
            return;
        }
        let Some(&(_, then)) = self.history.iter().rev().find(|(t, _)| *t <= measured_at) else {
            self.fixes_too_old += 1;
            return;
        };
        let motion_since = then.isometry().inverse() * current.isometry();
        let compensated = fix.isometry() * motion_since;
        let pose = Pose::from_isometry(&compensated, current.heading_rad);
        self.set(pose, self.at);
        self.fixes_applied += 1;
    }

    /// The estimate carried forward from its sample time to `now` with the measured twist.
    pub fn predicted(&self, twist: BodyTwist, now: Duration) -> Option<Pose> {
        let dt_s = now.saturating_sub(self.at).as_secs_f64();
        self.pose.map(|pose| pose.advanced(twist, self.model.icr_offset_m, dt_s))
    }

    fn set(&mut self, pose: Pose, at: Duration) {
        self.pose = Some(pose);
        self.at = at;
        if let Some(last) = self.history.back_mut()
            && last.0 == at
        {
            last.1 = pose;
        } else {
            self.history.push_back((at, pose));
        }
        while self.history.front().is_some_and(|(t, _)| *t + HISTORY < at) {
            self.history.pop_front();
        }
    }
}

/// `angle` shifted by whole turns to lie within π of `near`.
fn continuous(angle: f64, near: f64) -> f64 {
    near + crate::pose::wrap_angle(angle - near)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: fn(u64) -> Duration = Duration::from_millis;

    fn straight(estimator: &mut PoseEstimator, steps: u64, per_step_urad: i32) {
        let mut positions = [0i32; 4];
        for k in 0..=steps {
            estimator.on_wheel_positions(positions, MS(k), 1.0);
            for p in &mut positions {
                *p = p.wrapping_add(per_step_urad);
            }
        }
    }

    #[test]
    fn odometry_integrates_wheel_travel_and_survives_counter_wrap() {
        let mut estimator = PoseEstimator::new(RobotModel::default());
        estimator.on_fix(Pose::default(), MS(0));
        let mut positions = [i32::MAX - 5_000; 4];
        estimator.on_wheel_positions(positions, MS(0), 1.0);
        for p in &mut positions {
            *p = p.wrapping_add(10_000); // 0.01 rad across the wrap
        }
        estimator.on_wheel_positions(positions, MS(1), 1.0);
        let pose = estimator.pose().unwrap();
        assert!((pose.x_m - 0.001).abs() < 1e-12, "{pose:?}");
    }

    #[test]
    fn slip_estimate_shortens_the_odometry_distance() {
        let mut estimator = PoseEstimator::new(RobotModel::default());
        estimator.on_fix(Pose::default(), MS(0));
        estimator.on_wheel_positions([0; 4], MS(0), 2.0);
        estimator.on_wheel_positions([1_000_000; 4], MS(1), 2.0);
        assert!((estimator.pose().unwrap().x_m - 0.05).abs() < 1e-12);
    }

    #[test]
    fn a_late_fix_is_carried_forward_by_the_odometry_since_it_was_measured() {
        let mut estimator = PoseEstimator::new(RobotModel::default());
        estimator.on_fix(Pose::default(), MS(0));
        // 100 steps of 1 mm: the odometry says x = 0.1 m at 100 ms.
        straight(&mut estimator, 100, 10_000);
        // A fix measured at 50 ms says the robot was 2 cm further left than odometry thought.
        estimator.on_fix(Pose::new(0.05, 0.02, 0.0), MS(50));
        let pose = estimator.pose().unwrap();
        assert!((pose.x_m - 0.1).abs() < 1e-9 && (pose.y_m - 0.02).abs() < 1e-9, "{pose:?}");
    }
}
