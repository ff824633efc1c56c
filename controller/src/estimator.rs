//! The pose estimate: wheel odometry between pose fixes, using the slip estimate (eq. 9 with
//! p̂ on both sides), and latency-compensated fixes from the localisation.
//!
//! A fix measured at `t_fix` arrives later. The estimator keeps the odometry poses of the last
//! second; on a fix it replays the odometry motion since `t_fix` on top of it
//! (`estimate = fix ⊕ odom(t_fix)⁻¹ ⊕ odom(now)`), so latency does not pull the estimate back. A fix farther from the estimate than the
//! innovation gate is rejected as an outlier (an AMCL jump, a frozen localisation the robot has
//! driven away from); the supervisor stops a robot whose fixes stay rejected.

use std::collections::VecDeque;
use std::time::Duration;

use crate::config::RobotModel;
use crate::pose::{BodyTwist, Pose};

/// How far back fixes can be compensated.
const HISTORY: Duration = Duration::from_secs(1);

/// Odometry from the wheel encoders with the slip estimate, corrected by pose fixes at the
/// time they were measured (latency-compensated), with an innovation gate.
#[derive(Debug, Clone)]
pub struct PoseEstimator {
    model: RobotModel,
    pose: Option<Pose>,
    /// Time the estimate refers to: the sample time of the last wheel positions.
    at: Duration,
    last_positions: Option<[i32; 4]>,
    /// Dead reckoning alone (never corrected by fixes) and its poses of the last second: the
    /// motion since a fix was measured is taken from it, so corrections made by fixes still in
    /// flight are not counted twice when the latency exceeds the fix period.
    odometry: Pose,
    history: VecDeque<(Duration, Pose)>,
    innovation_gate_m: Option<f64>,
    /// The last fix, and the dead reckoning when it first came: a live localisation never
    /// sends the same pose twice while the wheels move.
    last_fix: Option<(Pose, Pose)>,
}

/// Dead-reckoned motion past which a repeated fix counts as frozen.
const FROZEN_AFTER_M: f64 = 0.01;

/// What became of a fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FixOutcome {
    /// Taken into the estimate.
    Applied,
    /// Older than the odometry history.
    TooOld,
    /// Beyond the innovation gate by this distance from the estimate.
    Rejected {
        /// How far the fix was from the estimate.
        innovation_m: f64,
    },
    /// The same pose as before bit for bit, though the wheels moved: a frozen localisation.
    Frozen,
}

impl PoseEstimator {
    /// No estimate yet, for a robot of this geometry.
    pub fn new(model: RobotModel) -> Self {
        Self {
            model,
            pose: None,
            at: Duration::ZERO,
            last_positions: None,
            odometry: Pose::new(0.0, 0.0, 0.0),
            history: VecDeque::new(),
            innovation_gate_m: None,
            last_fix: None,
        }
    }

    /// Reject fixes farther than `gate_m` from the estimate (none: accept every fix).
    pub fn with_innovation_gate(mut self, gate_m: Option<f64>) -> Self {
        self.innovation_gate_m = gate_m;
        self
    }

    /// The estimate, once a first fix has arrived.
    pub fn pose(&self) -> Option<Pose> {
        self.pose
    }

    /// Wheel positions sampled at `sampled_at` (the SYNC that produced them), in the order of
    /// [`cmor_protocol::robot::Wheel::ALL`]. Differences wrap like the encoder counters.
    pub fn on_wheel_positions(&mut self, positions: [i32; 4], counts_per_rad: f64, sampled_at: Duration, p: [f64; 2]) {
        let previous = self.last_positions.replace(positions);
        let (Some(previous), Some(pose)) = (previous, self.pose) else {
            self.at = sampled_at;
            return;
        };
        let rad_per_count = 1.0 / counts_per_rad;
        let delta_rad: [f64; 4] =
            std::array::from_fn(|i| f64::from(positions[i].wrapping_sub(previous[i])) * rad_per_count);
        // Wheel::ALL order: front-left, front-right, rear-right, rear-left.
        let right_rad = 0.5 * (delta_rad[1] + delta_rad[2]) / p[0];
        let left_rad = 0.5 * (delta_rad[0] + delta_rad[3]) / p[1];
        let r = self.model.wheel_radius_m;
        let distance_m = r / 2.0 * (right_rad + left_rad);
        let turn_rad = r / (2.0 * self.model.half_track_m) * (right_rad - left_rad);
        // One step of constant twist over unit time carries exactly this distance and turn.
        let step = BodyTwist { speed_m_s: distance_m, yaw_rate_rad_s: turn_rad };
        let pose = pose.advanced(step, self.model.icr_offset_m, 1.0);
        self.odometry = self.odometry.advanced(step, self.model.icr_offset_m, 1.0);
        self.set(pose, sampled_at);
    }

    /// A pose fix measured at `measured_at`.
    pub fn on_fix(&mut self, fix: Pose, measured_at: Duration) -> FixOutcome {
        match self.last_fix {
            Some((last, odometry_then)) if last == fix => {
                let moved_m = (self.odometry.x_m - odometry_then.x_m).hypot(self.odometry.y_m - odometry_then.y_m);
                if moved_m > FROZEN_AFTER_M {
                    return FixOutcome::Frozen;
                }
            }
            _ => self.last_fix = Some((fix, self.odometry)),
        }
        let Some(current) = self.pose else {
            self.set(fix, measured_at.max(self.at));
            return FixOutcome::Applied;
        };
        let pose = if measured_at >= self.at {
            Pose { heading_rad: continuous(fix.heading_rad, current.heading_rad), ..fix }
        } else {
            let Some(&(_, then)) = self.history.iter().rev().find(|(t, _)| *t <= measured_at) else {
                return FixOutcome::TooOld;
            };
            let motion_since = then.isometry().inverse() * self.odometry.isometry();
            let compensated = fix.isometry() * motion_since;
            Pose::from_isometry(&compensated, current.heading_rad)
        };
        let (dx, dy) = (pose.x_m - current.x_m, pose.y_m - current.y_m);
        // sqrt, not hypot: once per fix, and hypot's care for overflow costs here.
        let innovation_m = (dx * dx + dy * dy).sqrt();
        if self.innovation_gate_m.is_some_and(|gate| !(innovation_m <= gate)) {
            return FixOutcome::Rejected { innovation_m };
        }
        self.set(pose, self.at);
        FixOutcome::Applied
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
            last.1 = self.odometry;
        } else {
            self.history.push_back((at, self.odometry));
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
            estimator.on_wheel_positions(positions, 1e6, MS(k), [1.0; 2]);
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
        estimator.on_wheel_positions(positions, 1e6, MS(0), [1.0; 2]);
        for p in &mut positions {
            *p = p.wrapping_add(10_000); // 0.01 rad across the wrap
        }
        estimator.on_wheel_positions(positions, 1e6, MS(1), [1.0; 2]);
        let pose = estimator.pose().unwrap();
        assert!((pose.x_m - 0.001).abs() < 1e-12, "{pose:?}");
    }

    #[test]
    fn slip_estimate_shortens_the_odometry_distance() {
        let mut estimator = PoseEstimator::new(RobotModel::default());
        estimator.on_fix(Pose::default(), MS(0));
        estimator.on_wheel_positions([0; 4], 1e6, MS(0), [2.0; 2]);
        estimator.on_wheel_positions([1_000_000; 4], 1e6, MS(1), [2.0; 2]);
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

    #[test]
    fn fixes_in_flight_together_are_each_carried_forward_from_uncorrected_odometry() {
        let mut estimator = PoseEstimator::new(RobotModel::default());
        estimator.on_fix(Pose::default(), MS(0));
        straight(&mut estimator, 100, 10_000);
        // Two late fixes, both saying the robot runs 2 cm left of the odometry: applying the
        // first must not shift the second's reference.
        estimator.on_fix(Pose::new(0.03, 0.02, 0.0), MS(30));
        estimator.on_fix(Pose::new(0.06, 0.02, 0.0), MS(60));
        let pose = estimator.pose().unwrap();
        assert!((pose.x_m - 0.1).abs() < 1e-9 && (pose.y_m - 0.02).abs() < 1e-9, "{pose:?}");
    }

    #[test]
    fn a_fix_beyond_the_gate_is_rejected_and_leaves_the_estimate() {
        let mut estimator = PoseEstimator::new(RobotModel::default()).with_innovation_gate(Some(0.2));
        estimator.on_fix(Pose::default(), MS(0));
        straight(&mut estimator, 10, 10_000);
        let before = estimator.pose();
        let outcome = estimator.on_fix(Pose::new(0.01, 0.4, 0.0), MS(10));
        assert!(
            matches!(outcome, FixOutcome::Rejected { innovation_m } if (innovation_m - 0.4).abs() < 1e-9),
            "{outcome:?}"
        );
        assert_eq!(estimator.pose(), before);
    }

    #[test]
    fn a_fix_repeated_bit_for_bit_while_the_wheels_move_is_frozen() {
        let mut estimator = PoseEstimator::new(RobotModel::default());
        let fix = Pose::new(0.0, 0.0, 0.0);
        estimator.on_fix(fix, MS(0));
        straight(&mut estimator, 5, 10_000);
        // 5 mm of motion: a repeat may still be a slow localisation.
        assert_eq!(estimator.on_fix(fix, MS(5)), FixOutcome::Applied);
        let mut positions = [50_000i32; 4];
        for k in 6..=30 {
            positions = positions.map(|p| p + 10_000);
            estimator.on_wheel_positions(positions, 1e6, MS(k), [1.0; 2]);
        }
        assert_eq!(estimator.on_fix(fix, MS(30)), FixOutcome::Frozen);
    }
}
