//! Tyre–steel friction at each wheel's contact: the average lumped LuGre tyre model
//! (Canudas de Wit, Petersen & Shiriaev, "A new nonlinear observer for tire/road distributed
//! contact friction", CDC 2003; dynamic LuGre friction of Canudas de Wit et al., IEEE TAC
//! 40(3), 1995), applied to the contact's 2-D slip velocity as in Velenis, Tsiotras & Canudas
//! de Wit, "Extension of the LuGre dynamic tire friction model to 2D motion" (2002), with an
//! isotropic bristle.
//!
//! Per contact, with slip velocity `v_r` (the contact point's velocity over the ground minus the
//! wheel surface's, in the wheel frame), wheel surface speed `|rφ̇|` and normal load `N`:
//!
//! ```text
//! ż = v_r − (σ0·|v_r|/μ + κ·|rφ̇|)·z        (bristle deflection, m)
//! F = −N·(σ0·z + σ1(|v_r|)·ż + σ2·v_r)      (force of the ground on the robot)
//! ```
//!
//! Why this model: it saturates at `μ·N` on the friction circle in steady sliding (combined
//! slip), its steady state at small slip is a linear slip-ratio curve `F/N ≈ (σ0/κ)·s` (so
//! slip grows with the force a wheel must transmit, as a real tyre's does), and at standstill
//! it sticks (`κ·|rφ̇| = 0`, `ż → 0` below `μ·N`), so a parked robot holds on a wall instead of
//! creeping as a regularised-Coulomb contact would. `σ1` fades with slip speed
//! (`σ1·exp(−(|v_r|/v_d)²)`, the 1995 paper's suggestion) so that it damps presliding
//! without adding force beyond `μ·N` while sliding.

use cmor_config_file::ConfigError;
use serde::{Deserialize, Serialize};

/// Named steel surfaces a polyurethane-coated wheel rolls on, with their friction coefficient.
/// The values are typical of polyurethane on steel; a scenario may set `mu` instead.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Surface {
    /// Painted steel (μ 0.55).
    #[default]
    PaintedSteel,
    /// Bare steel (μ 0.7).
    BareSteel,
    /// Wet steel (μ 0.35).
    WetSteel,
    /// Oily steel (μ 0.12).
    OilySteel,
}

impl Surface {
    /// Its friction coefficient.
    pub fn mu(self) -> f64 {
        match self {
            Self::PaintedSteel => 0.55,
            Self::BareSteel => 0.7,
            Self::WetSteel => 0.35,
            Self::OilySteel => 0.12,
        }
    }
}

/// A rectangle of the plane with its own surface (an oil patch, a bare weld line).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SurfacePatch {
    /// Its surface; painted steel when neither this nor `mu` is given.
    pub surface: Option<Surface>,
    /// Friction coefficient; overrides `surface`.
    pub mu: Option<f64>,
    /// The rectangle's lower x bound.
    pub x_min_m: f64,
    /// The rectangle's upper x bound.
    pub x_max_m: f64,
    /// The rectangle's lower y bound.
    pub y_min_m: f64,
    /// The rectangle's upper y bound.
    pub y_max_m: f64,
}

impl SurfacePatch {
    /// Its friction coefficient.
    pub fn mu(&self) -> f64 {
        self.mu.unwrap_or_else(|| self.surface.unwrap_or_default().mu())
    }

    /// Whether the point lies on it.
    pub fn contains(&self, x_m: f64, y_m: f64) -> bool {
        (self.x_min_m..=self.x_max_m).contains(&x_m) && (self.y_min_m..=self.y_max_m).contains(&y_m)
    }
}

/// A time change of the friction at some wheels, as a factor on the surface's μ.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FrictionChange {
    /// From when.
    pub at_s: f64,
    /// The wheels whose friction changes.
    #[serde(default)]
    pub wheels: super::schedule::WheelSet,
    /// Factor on the surface's μ (0.2: a fifth of it).
    pub mu_factor: f64,
    /// How long the change takes (0: a step).
    #[serde(default)]
    pub ramp_s: f64,
}

/// The tyres on the steel: the surface, the LuGre contact parameters, patches and changes.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrictionConfig {
    /// The plane's surface outside patches.
    pub surface: Surface,
    /// Friction coefficient of the plane outside patches; overrides `surface`.
    pub mu: Option<f64>,
    /// σ0: bristle stiffness per newton of normal load.
    pub bristle_stiffness_per_m: f64,
    /// σ1 at zero slip speed: bristle damping per newton of normal load.
    pub bristle_damping_s_per_m: f64,
    /// v_d: slip speed over which σ1 fades.
    pub damping_fade_m_s: f64,
    /// σ2: viscous friction per newton of normal load.
    pub viscous_s_per_m: f64,
    /// κ: how fast rolling renews the contact patch; `σ0/κ` is the slip stiffness `F/(N·s)`.
    pub rolling_relaxation_per_m: f64,
    /// Rolling-resistance force per newton of normal load, against the wheel's turning.
    pub rolling_resistance: f64,
    /// Rectangles with surfaces of their own.
    pub patches: Vec<SurfacePatch>,
    /// Friction changes over time.
    pub changes: Vec<FrictionChange>,
}

impl Default for FrictionConfig {
    fn default() -> Self {
        Self {
            surface: Surface::PaintedSteel,
            mu: None,
            bristle_stiffness_per_m: 300.0,
            bristle_damping_s_per_m: 1.5,
            damping_fade_m_s: 0.01,
            viscous_s_per_m: 0.0,
            rolling_relaxation_per_m: 15.0,
            rolling_resistance: 0.01,
            patches: Vec::new(),
            changes: Vec::new(),
        }
    }
}

impl FrictionConfig {
    /// The plane's μ outside patches.
    pub fn base_mu(&self) -> f64 {
        self.mu.unwrap_or_else(|| self.surface.mu())
    }

    /// μ under a contact at `(x_m, y_m)` of the plane: the last patch holding it, else the plane's.
    pub fn mu_at(&self, x_m: f64, y_m: f64) -> f64 {
        self.patches.iter().rev().find(|p| p.contains(x_m, y_m)).map_or_else(|| self.base_mu(), SurfacePatch::mu)
    }

    pub(crate) fn validate(&self) -> Result<(), ConfigError> {
        let positive = |key: &str, value: f64| {
            if value > 0.0 && value.is_finite() {
                Ok(())
            } else {
                Err(ConfigError::new(format!("friction.{key}"), format!("{value} must be > 0")))
            }
        };
        let non_negative = |key: &str, value: f64| {
            if value >= 0.0 && value.is_finite() {
                Ok(())
            } else {
                Err(ConfigError::new(format!("friction.{key}"), format!("{value} must be ≥ 0")))
            }
        };
        positive("mu", self.base_mu())?;
        positive("bristle_stiffness_per_m", self.bristle_stiffness_per_m)?;
        non_negative("bristle_damping_s_per_m", self.bristle_damping_s_per_m)?;
        positive("damping_fade_m_s", self.damping_fade_m_s)?;
        non_negative("viscous_s_per_m", self.viscous_s_per_m)?;
        positive("rolling_relaxation_per_m", self.rolling_relaxation_per_m)?;
        non_negative("rolling_resistance", self.rolling_resistance)?;
        for (i, patch) in self.patches.iter().enumerate() {
            positive(&format!("patches[{i}].mu"), patch.mu())?;
            if !(patch.x_min_m <= patch.x_max_m && patch.y_min_m <= patch.y_max_m) {
                return Err(ConfigError::new(
                    format!("friction.patches[{i}]"),
                    "x_min_m > x_max_m or y_min_m > y_max_m",
                ));
            }
        }
        for (i, change) in self.changes.iter().enumerate() {
            non_negative(&format!("changes[{i}].mu_factor"), change.mu_factor)?;
        }
        Ok(())
    }
}

/// The deflection of one contact's bristle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Contact {
    /// Along and across the wheel.
    pub deflection_m: [f64; 2],
}

/// Below this μ·N a contact transmits nothing (the wheel is off the wall or on ice).
const NO_GRIP_N: f64 = 1e-9;

impl Contact {
    /// Advance the bristle over `h_s` with the slip velocity and loads held, and return the
    /// ground's force on the robot at this contact (along, across the wheel).
    /// The deflection follows its linear ODE exactly over the step, so the update is stable
    /// however fast the bristle relaxes at high slip speed.
    pub fn step(
        &mut self,
        config: &FrictionConfig,
        slip_m_s: [f64; 2],
        surface_speed_m_s: f64,
        mu: f64,
        normal_n: f64,
        h_s: f64,
    ) -> [f64; 2] {
        if mu * normal_n <= NO_GRIP_N {
            self.deflection_m = [0.0; 2];
            return [0.0; 2];
        }
        let slip_speed = (slip_m_s[0] * slip_m_s[0] + slip_m_s[1] * slip_m_s[1]).sqrt();
        let sigma0 = config.bristle_stiffness_per_m;
        let rate_per_s = sigma0 * slip_speed / mu + config.rolling_relaxation_per_m * surface_speed_m_s.abs();
        let fade = slip_speed / config.damping_fade_m_s;
        // exp(−36) is below any damping that matters: skip the exponential while sliding.
        let sigma1 = if fade < 6.0 { config.bristle_damping_s_per_m * (-fade * fade).exp() } else { 0.0 };
        let (decay, gain_s) = if rate_per_s * h_s > 1e-9 {
            let decay = (-rate_per_s * h_s).exp();
            (decay, (1.0 - decay) / rate_per_s)
        } else {
            (1.0 - rate_per_s * h_s, h_s)
        };
        let mut force = [0.0; 2];
        for axis in 0..2 {
            let z0 = self.deflection_m[axis];
            // z(h) = z0·e^(−λh) + v_r·(1 − e^(−λh))/λ
            let z1 = z0 * decay + slip_m_s[axis] * gain_s;
            let z_rate = (z1 - z0) / h_s;
            self.deflection_m[axis] = z1;
            force[axis] = -normal_n * (sigma0 * z1 + sigma1 * z_rate + config.viscous_s_per_m * slip_m_s[axis]);
        }
        force
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settle(config: &FrictionConfig, slip: [f64; 2], surface_speed: f64, mu: f64) -> [f64; 2] {
        let mut contact = Contact::default();
        let mut force = [0.0; 2];
        for _ in 0..20_000 {
            force = contact.step(config, slip, surface_speed, mu, 1000.0, 1e-4);
        }
        force
    }

    #[test]
    fn steady_sliding_saturates_on_the_friction_circle_against_the_slip() {
        let config = FrictionConfig::default();
        let force = settle(&config, [0.3, -0.4], 0.0, 0.5);
        let magnitude = force[0].hypot(force[1]);
        assert!((magnitude - 500.0).abs() < 1.0, "{force:?}");
        // Opposite to the slip direction (0.6, −0.8).
        assert!((force[0] / magnitude + 0.6).abs() < 1e-3 && (force[1] / magnitude - 0.8).abs() < 1e-3);
    }

    #[test]
    fn small_rolling_slip_gives_force_proportional_to_slip_ratio() {
        let config = FrictionConfig::default();
        let stiffness = config.bristle_stiffness_per_m / config.rolling_relaxation_per_m;
        // 1 % slip at 1 m/s: the wheel surface runs 0.01 m/s faster than the contact moves.
        let force = settle(&config, [-0.01, 0.0], 1.0, 0.6);
        let expected = 1000.0 * stiffness * 0.01 / (1.0 + config.bristle_stiffness_per_m * 0.01 / (0.6 * 15.0));
        assert!((force[0] - expected).abs() < 1.0, "{force:?} vs {expected}");
        assert!(force[0] > 0.0 && force[1].abs() < 1e-9);
    }

    #[test]
    fn a_contact_without_normal_load_transmits_nothing() {
        let mut contact = Contact { deflection_m: [0.001, 0.0] };
        let force = contact.step(&FrictionConfig::default(), [0.1, 0.1], 1.0, 0.5, 0.0, 1e-3);
        assert_eq!(force, [0.0; 2]);
    }

    #[test]
    fn the_last_patch_holding_a_point_sets_its_mu() {
        let config = FrictionConfig {
            patches: vec![
                SurfacePatch {
                    surface: Some(Surface::WetSteel),
                    mu: None,
                    x_min_m: 0.0,
                    x_max_m: 2.0,
                    y_min_m: 0.0,
                    y_max_m: 2.0,
                },
                SurfacePatch { surface: None, mu: Some(0.05), x_min_m: 1.0, x_max_m: 1.5, y_min_m: 1.0, y_max_m: 1.5 },
            ],
            ..FrictionConfig::default()
        };
        assert_eq!(config.mu_at(-1.0, 0.0), Surface::PaintedSteel.mu());
        assert_eq!(config.mu_at(0.5, 0.5), Surface::WetSteel.mu());
        assert_eq!(config.mu_at(1.2, 1.2), 0.05);
    }
}
