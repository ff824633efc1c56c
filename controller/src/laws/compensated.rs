//! The shifted-point law on the per-side slip filter (issue 17).
//!
//! The point `P = (x, y) + b (cosθ, sinθ)` of the robot moves, with the filter's lateral slip
//! `d` (the body's lateral velocity beyond the ICR offset's `−b·ω`), as a unicycle that drifts
//! sideways: `Ṗ = v t(θ) + d n(θ)`, `θ̇ = ω`, with `t`, `n` the heading's unit vector and its
//! left normal. Each side's slip `p_i` (eq. 9 with two parameters) is undone where the body
//! command becomes wheel set-points: `φ̇_R = p̂_R (v + d_t ω)/r`, `φ̇_L = p̂_L (v − d_t ω)/r`
//! (eq. 22 per side, `d_t` the half track). What remains is the drift.
//!
//! **The crabbing reference.** A unicycle that drifts cannot follow a path while pointing
//! along it. The reference the law tracks is a virtual robot drifting by the same `d̂`, on the
//! same path: its point is the path's `P_d`, its heading `θ_r = θ_d + δ` with `tan δ = −d̂/v_r`,
//! its speed `v_r = v_d cos δ`, so that `v_r t(θ_r) + d̂ n(θ_r) = v_d t(θ_d)`; its yaw rate is
//! `ω_r = ω_d + δ̇`. Near standstill no heading cancels a drift, so the crab fades out:
//! `δ = −atan(d̂ f(v_d)/v_d)` with `f(v) = 1 − exp(−v²/v_ε²)`, the same for `|v_d| ≫ v_ε`
//! (`f` = 0.94 at 0.5 m/s), which also turns the crab over when the robot reverses (a drift to
//! the left needs the nose to the right going forward and to the left going backward).
//!
//! **How wide the fade is** (`v_ε`, [`CompensatedGains::crab_speed_floor_m_s`]). The creep is
//! per metre, `d̂ ≈ λ|v|`, so `tan δ = −λ sign(v) f(v)`: at a reversal the crab turns over from
//! `+atan λ` to `−atan λ` while the speed passes through `±v_ε`, asking a yaw rate of up to
//! `|δ̇| ≤ √(2/e) |λ| a / v_ε` of a robot that is nearly standing, at the reference's
//! acceleration `a`. A skid-steered robot turning on the spot scrubs all four tyres; on a wall
//! that friction is taken from what holds it against its weight, and it slides downhill. The
//! first version faded out below 5 cm/s (a rational `v²/(v² + v_ε²)`): at the lines' reversals
//! it asked up to 3.5 rad/s of wheel-speed difference in 0.1 s, the wheels slipped 30–60 %, the
//! robot slid 11 mm downhill and the next leg began 30–45 mm off (the Monte-Carlo campaign's
//! worst runs). `v_ε` = 0.3 m/s keeps the crab's rate within 0.3 rad/s for the campaign's
//! worst creep (λ ≈ 0.1 while accelerating) at the trajectories' 1 m/s²; the Monte-Carlo p95
//! went from 19.3 to 8.0 mm (0.15 m/s: 9.4, 0.2 m/s: 8.5), and is 8.7 mm since the slip
//! filter's creep is trusted sooner (`slip_filter.rs`, for the circle's start).
//!
//! **The law.** With the errors `(Xe, Ye, θe)` of the reference's point and heading in the
//! robot's frame (eq. 11 between the shifted points), and the drift estimate
//! `d̂ = d̂_filter + c`:
//!
//! ```text
//! v = v_r cosθe − d̂ sinθe + k1 Xe
//! ω = ω_r + k2 v_r Ye + k3 sinθe − k2 d̂ Ye tan(θe/2)
//! ċ = −γ Ye
//! ```
//!
//! **Why it converges** (a Lyapunov argument, for a drift `d` that is constant over the
//! settling time and a filter estimate held). The error dynamics are
//! `Ẋe = ωYe − v + v_r cosθe − d̂ sinθe`, `Ẏe = −ωXe + v_r sinθe − d̃ + d̂ (cosθe − 1)`,
//! `θ̇e = ω_r − ω`, with `d̃ = d − d̂`. Take
//!
//! `V = ½Xe² + ½Ye² + (1 − cosθe)/k2 + d̃²/(2γ)`.
//!
//! Then `V̇ = Xe(ωYe − v + v_r cosθe − d̂ sinθe) + Ye(−ωXe + v_r sinθe − d̃ + d̂(cosθe − 1))
//! + sinθe(ω_r − ω)/k2 − d̃ ċ/γ`; the `ω` cross terms cancel, `v` removes all of the first
//! bracket but `−k1 Xe²`, `ω` removes `Ye v_r sinθe` and `Ye d̂ (cosθe − 1)` (as
//! `(cosθe − 1)/sinθe = −tan(θe/2)`) and leaves `−(k3/k2) sin²θe`, and `ċ` cancels `−Ye d̃`:
//!
//! `V̇ = −k1 Xe² − (k3/k2) sin²θe ≤ 0`.
//!
//! So for `k1, k2, k3, γ > 0` the errors and `d̃` stay bounded, and by Barbalat's lemma `Xe` and
//! `θe` tend to zero; while the reference keeps moving (`v_r` not tending to zero) the error
//! equations then force `Ye → 0` and `d̃ → 0` as in Kanayama's proof. The argument holds on
//! `|θe| < π` (the `tan(θe/2)` term and `V`'s heading potential are built for it); a heading
//! flip is outside it. A drift that changes, and the filter's own estimate moving, add
//! `d̃(ḋ − ḋ̂_filter)/γ` to `V̇`: a bounded perturbation, whose error it leaves is bounded in
//! proportion (input-to-state stability). The fading crab (`v_ε`) and the integral held near
//! standstill (it learns at the rate `f(v_d) γ`) depart from the derivation only where
//! `|v_d| ≲ v_ε`: at reversals and starts. The integral also holds
//! while `|Ye|` exceeds 1 cm (a start off the path, not a drift): there `ċ = 0` leaves
//! `−Ye d̃` in `V̇`, bounded by the integral's own bound, and the feedback brings `Ye` into the
//! band, where the derivation applies again.
//!
//! **The gains** are not tuned per scenario: [`CompensatedGains`] places the poles of the
//! linearisation about the path at the trajectory's cruise speed `V`. Near the path,
//! `Ẏe = v θe − d̃`, `θ̇e = −k2 v Ye − k3 θe`, `ḋ̃ = γ Ye`, whose characteristic polynomial is
//! `s³ + k3 s² + (k2 v² + γ) s + γ k3`. Matching `(s + a)(s² + 2ζω_n s + ω_n²)` gives
//! `k3 = a + 2ζω_n`, `γ = a ω_n²/k3`, `k2 = (ω_n² + 2ζω_n a − γ)/V²`, all positive for any
//! `ω_n, ζ, a > 0` (as `γ < ω_n²`): the Lyapunov conditions hold by construction. `k1`, the
//! longitudinal error's rate, is set apart (6/s by default): it answers the drives' lag when
//! the reference reverses, which the lateral placement does not see.
//!
//! The slips this law acts on are the filter's as far as it trusts them
//! ([`crate::slip_filter::SlipEstimate::trusted`]): by their σ, and by how well the recent
//! fixes agree with the filter's model.

use super::{LawInput, LawOutput};
use crate::config::CompensatedGains;
use crate::pose::{TrackingError, wrap_angle};

/// The lateral error beyond which the drift integral holds.
const INTEGRATING_LATERAL_ERROR_M: f64 = 0.01;

/// The gains the procedure gives for one cruise speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DerivedGains {
    /// Longitudinal error gain (1/s).
    pub k1: f64,
    /// Lateral error gain (1/m²).
    pub k2: f64,
    /// Heading error gain (1/s).
    pub k3: f64,
    /// Drift integral gain γ (1/s²).
    pub gamma: f64,
}

impl DerivedGains {
    /// The poles of [`CompensatedGains`] placed for cruise speed `speed_m_s`.
    pub fn placed(gains: &CompensatedGains, speed_m_s: f64) -> Self {
        let w = gains.lateral_bandwidth_rad_s;
        let zeta = gains.lateral_damping;
        let a = gains.integral_pole_ratio * w;
        let k3 = a + 2.0 * zeta * w;
        let gamma = a * w * w / k3;
        let k2 = (w * w + 2.0 * zeta * w * a - gamma) / (speed_m_s * speed_m_s);
        Self { k1: gains.longitudinal_rate_per_s, k2, k3, gamma }
    }
}

/// The per-side compensated shifted-point law with its drift integral.
#[derive(Debug, Clone)]
pub struct CompensatedLaw {
    gains: DerivedGains,
    crab_speed_floor_m_s: f64,
    max_drift_integral_m_s: f64,
    icr_offset_m: f64,
    /// `c`: the integral of the lateral error, added to the filter's drift.
    drift_integral_m_s: f64,
    /// The reference speed of the last cycle, for the crab angle's rate.
    previous_speed_m_s: Option<f64>,
}

impl CompensatedLaw {
    /// The law with `gains` placed for `cruise_speed_m_s`, on a robot whose ICR is
    /// `icr_offset_m` ahead.
    pub fn new(gains: &CompensatedGains, cruise_speed_m_s: f64, icr_offset_m: f64) -> Self {
        Self {
            gains: DerivedGains::placed(gains, cruise_speed_m_s.abs()),
            crab_speed_floor_m_s: gains.crab_speed_floor_m_s,
            max_drift_integral_m_s: gains.max_drift_integral_m_s,
            icr_offset_m,
            drift_integral_m_s: 0.0,
            previous_speed_m_s: None,
        }
    }

    /// The crab angle δ for drift `drift_m_s` at reference speed `speed_m_s`.
    fn crab_rad(&self, drift_m_s: f64, speed_m_s: f64) -> f64 {
        let floor = self.crab_speed_floor_m_s;
        // f(v)/v, which tends to v/v_ε² at standstill.
        let fade_per_speed = if (speed_m_s / floor).abs() < 1e-6 {
            speed_m_s / (floor * floor)
        } else {
            self.fade(speed_m_s) / speed_m_s
        };
        -(drift_m_s * fade_per_speed).atan()
    }

    /// `f(v) = 1 − exp(−v²/v_ε²)`: how far the crab and the drift integral act at reference
    /// speed `speed_m_s` (0 standing, 1 cruising).
    fn fade(&self, speed_m_s: f64) -> f64 {
        -(-(speed_m_s / self.crab_speed_floor_m_s).powi(2)).exp_m1()
    }

    /// One cycle's command; the filter's lateral slip is the drift (none without an estimate).
    pub fn compute(&mut self, input: &LawInput) -> LawOutput {
        // The filter's creep is per metre: at the reference's speed it is the drift to steer
        // against (the measured speed would bring the drives' ripple into the crab).
        let speed = input.reference.twist.speed_m_s.abs();
        let filter_drift_m_s = input.slip.map_or(0.0, |slip| slip.lateral_per_m * speed);
        // The creep turns with the heading (the weight's component across it): the crab must
        // turn as the robot does, a feed-forward of the yaw rate.
        let drift_per_rad = input.slip.map_or(0.0, |slip| slip.lateral_per_m_per_rad * speed);
        let DerivedGains { k1, k2, k3, gamma } = self.gains;
        let b = self.icr_offset_m;
        let (v_d, w_d) = (input.reference.twist.speed_m_s, input.reference.twist.yaw_rate_rad_s);
        let drift = filter_drift_m_s + self.drift_integral_m_s;
        let crab = self.crab_rad(drift, v_d);
        // δ̇ from the reference's change of speed and from the turn of the creep with the
        // heading; the drift estimate's own change is the perturbation of the stability
        // argument (differencing it would pass the fixes' steps).
        let crab_rate = match self.previous_speed_m_s.replace(v_d) {
            Some(previous) if input.dt_s > 0.0 => {
                let drift_before = drift - drift_per_rad * w_d * input.dt_s;
                (crab - self.crab_rad(drift_before, previous)) / input.dt_s
            }
            _ => 0.0,
        };
        let (v_r, w_r) = (v_d * crab.cos(), w_d + crab_rate);

        let reference_point = input.reference.pose.shifted(b);
        let point = input.estimate.shifted(b);
        let (sin_t, cos_t) = input.estimate.heading_rad.sin_cos();
        let (dx, dy) = (reference_point.x - point.x, reference_point.y - point.y);
        let error = TrackingError {
            longitudinal_m: cos_t * dx + sin_t * dy,
            lateral_m: -sin_t * dx + cos_t * dy,
            heading_rad: wrap_angle(input.reference.pose.heading_rad + crab - input.estimate.heading_rad),
        };
        let (xe, ye) = (error.longitudinal_m, error.lateral_m);
        let (sin_e, cos_e) = error.heading_rad.sin_cos();
        let v = v_r * cos_e - drift * sin_e + k1 * xe;
        let w = w_r + k2 * v_r * ye + k3 * sin_e - k2 * drift * ye * (0.5 * error.heading_rad).tan();

        // The integral holds where the crab fades (near standstill a drift is not steered
        // against, and integrating there would only wind up), and while the lateral error is
        // beyond what a drift makes (a start off the path is the feedback's to steer out; learnt
        // as a drift it would be unlearnt slowly, past the path); it stays within its bound.
        let moving = self.fade(v_d);
        let within = if ye.abs() <= INTEGRATING_LATERAL_ERROR_M { 1.0 } else { 0.0 };
        let integral = self.drift_integral_m_s - gamma * ye * moving * within * input.dt_s;
        if integral.is_finite() {
            self.drift_integral_m_s = integral.clamp(-self.max_drift_integral_m_s, self.max_drift_integral_m_s);
        }
        LawOutput::plain(v, w, error)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::{BodyTwist, Pose};
    use crate::slip_filter::SlipEstimate;
    use crate::trajectory::ReferenceState;

    #[test]
    fn the_placed_gains_give_the_chosen_closed_loop_poles() {
        let config = CompensatedGains::default();
        let speed = 0.5;
        let DerivedGains { k2, k3, gamma, .. } = DerivedGains::placed(&config, speed);
        // s³ + k3 s² + (k2 v² + γ) s + γ k3 at s = −a and at the complex pair's polynomial.
        let w = config.lateral_bandwidth_rad_s;
        let a = config.integral_pole_ratio * w;
        let characteristic = |s: f64| s.powi(3) + k3 * s * s + (k2 * speed * speed + gamma) * s + gamma * k3;
        assert!(characteristic(-a).abs() < 1e-9, "{}", characteristic(-a));
        // Critically damped: a double root at −ω_n.
        assert!(characteristic(-w).abs() < 1e-9, "{}", characteristic(-w));
        assert!(k2 > 0.0 && k3 > 0.0 && gamma > 0.0);
    }

    fn cruising(estimate: Pose, drift_m_s: f64) -> LawInput {
        LawInput {
            slip: Some(SlipEstimate {
                pose: estimate,
                p_right: 1.0,
                p_left: 1.0,
                lateral_per_m: drift_m_s / 0.5,
                lateral_per_m_per_rad: 0.0,
                lateral_m_s: drift_m_s,
                p_right_sigma: 0.0,
                p_left_sigma: 0.0,
                lateral_per_m_sigma: 0.0,
                recent_fix_distance2: 3.0,
                gyro_bias_rad_s: None,
            }),
            estimate,
            reference: ReferenceState {
                pose: Pose::new(0.0, 0.0, 0.0),
                twist: BodyTwist { speed_m_s: 0.5, yaw_rate_rad_s: 0.0 },
            },
            dt_s: 0.001,
        }
    }

    #[test]
    fn the_crab_turns_over_at_a_reversal_no_faster_than_its_bound_and_is_whole_at_cruise() {
        let gains = CompensatedGains::default();
        let law = CompensatedLaw::new(&gains, 0.5, 0.0107);
        // A creep of 0.1 per metre (the Monte-Carlo campaign's worst), the speed going from
        // −0.5 to 0.5 m/s at 1 m/s², the crab following the reference's speed.
        let (creep_per_m, accel_m_s2, dt_s) = (0.1, 1.0, 1e-3);
        let crab_at = |speed: f64| law.crab_rad(creep_per_m * speed.abs(), speed);
        let bound_rad_s = (2.0 / std::f64::consts::E).sqrt() * creep_per_m * accel_m_s2 / gains.crab_speed_floor_m_s;
        let mut fastest_rad_s = 0.0_f64;
        for k in 0..1000 {
            let speed = -0.5 + accel_m_s2 * dt_s * k as f64;
            let rate = (crab_at(speed + accel_m_s2 * dt_s) - crab_at(speed)) / dt_s;
            fastest_rad_s = fastest_rad_s.max(rate.abs());
        }
        // tan δ = λ f(v), so the bound is on tan δ's rate: δ's is within it.
        assert!(fastest_rad_s <= bound_rad_s, "{fastest_rad_s} > {bound_rad_s}");
        assert!(fastest_rad_s > 0.9 * bound_rad_s, "the bound is loose: {fastest_rad_s} against {bound_rad_s}");
        // The default v_ε keeps it within what the wall's robots turn without sliding.
        assert!(fastest_rad_s <= 0.3, "{fastest_rad_s} rad/s");
        // Going forward a drift to the left (creep > 0) is met with the nose to the right.
        let cruise = crab_at(0.5);
        assert!(cruise < 0.0 && cruise.abs() >= 0.93 * creep_per_m.atan(), "{cruise}");
        assert!((crab_at(-0.5) + cruise).abs() < 1e-12);
        assert_eq!(crab_at(0.0), 0.0);
    }

    #[test]
    fn a_drift_to_the_left_is_met_with_the_nose_to_the_right_forward_and_to_the_left_in_reverse() {
        let mut law = CompensatedLaw::new(&CompensatedGains::default(), 0.5, 0.0107);
        let forward = law.compute(&cruising(Pose::default(), 0.01));
        assert!(forward.error.heading_rad < 0.0 && forward.command.yaw_rate_rad_s < 0.0, "{forward:?}");
        let mut law = CompensatedLaw::new(&CompensatedGains::default(), 0.5, 0.0107);
        let mut reverse = cruising(Pose::default(), 0.01);
        reverse.reference.twist.speed_m_s = -0.5;
        let backward = law.compute(&reverse);
        assert!(backward.error.heading_rad > 0.0 && backward.command.yaw_rate_rad_s > 0.0, "{backward:?}");
    }

    #[test]
    fn a_robot_left_of_the_path_learns_a_drift_to_the_left_up_to_its_bound_but_not_from_far_off() {
        // The reference is to the robot's right: Ye < 0, so the robot has drifted left of
        // where it should be; the integral learns a drift to the left (c > 0).
        let mut law = CompensatedLaw::new(&CompensatedGains::default(), 0.5, 0.0107);
        for _ in 0..100 {
            law.compute(&cruising(Pose::new(0.0, 0.005, 0.0), 0.0));
        }
        let learnt = law.drift_integral_m_s;
        assert!(learnt > 0.0);
        // Half a metre off is a start off the path, not a drift: the integral holds.
        for _ in 0..100 {
            law.compute(&cruising(Pose::new(0.0, 0.5, 0.0), 0.0));
        }
        assert_eq!(law.drift_integral_m_s, learnt);
        for _ in 0..20_000 {
            law.compute(&cruising(Pose::new(0.0, 0.009, 0.0), 0.0));
        }
        assert!((law.drift_integral_m_s - CompensatedGains::default().max_drift_integral_m_s).abs() < 1e-12);
    }

    #[test]
    fn on_the_path_without_drift_the_command_is_the_reference() {
        let mut law = CompensatedLaw::new(&CompensatedGains::default(), 0.5, 0.0107);
        let out = law.compute(&cruising(Pose::default(), 0.0));
        assert_eq!(out.command, BodyTwist { speed_m_s: 0.5, yaw_rate_rad_s: 0.0 });
    }
}
