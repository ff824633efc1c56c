//! The physical plant: a skid-steered rigid body on a steel plane tilted by α (0° horizontal,
//! 90° vertical, up to 180° on a ceiling), held on by permanent magnets, driven by four geared
//! DC motors with their drives' velocity loops, touching the steel through LuGre tyre contacts.
//! Slip, side-slip and traction loss are not inputs here: they emerge from gravity, friction,
//! adhesion and the motors' limits.
//!
//! State: the centre of mass's position and velocity in the plane's frame (x horizontal, y
//! uphill), heading and yaw rate, each wheel's speed and angle, each motor's integrator, each
//! contact's bristle deflection. The plant integrates with its own step (semi-implicit Euler,
//! the bristles exactly), chosen from the stiffest mode of its configuration, under whatever
//! step its caller asks for.

pub mod adhesion;
pub mod body;
pub mod friction;
pub mod motor;
pub mod schedule;

use cmor_config_file::ConfigError;
use cmor_protocol::robot::{MAGNET_GROUPS, Side, Wheel};
use serde::{Deserialize, Serialize};

use crate::plant::{BodyVelocity, PlanePose, WheelState};
use adhesion::{AdhesionConfig, Magnets};
use body::{BodyConfig, Incline};
use friction::{Contact, FrictionConfig};
use motor::{Motor, MotorConfig};
use schedule::{Change, Schedule};

/// `[plant] model = "physical"`: the plane, the body, the magnets, the tyres and the motors.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicalPlantConfig {
    /// α: 0 horizontal plane (HP), 50 and 60 the paper's inclined planes, 90 vertical (VP).
    pub tilt_deg: f64,
    /// The rigid body.
    pub body: BodyConfig,
    /// The magnets.
    pub adhesion: AdhesionConfig,
    /// The tyres on the steel.
    pub friction: FrictionConfig,
    /// The geared motors and the drives' velocity loops.
    pub motor: MotorConfig,
    /// Longest integration step; the plant picks a shorter one when its stiffness needs it.
    pub max_step_s: f64,
    /// The payload over time (a load picked up or put down), from `body.payload_kg`.
    pub payload_changes: Vec<PayloadChange>,
}

/// From `at_s`, over `ramp_s`, the payload becomes `payload_kg` (at the centre of mass).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PayloadChange {
    /// From when.
    pub at_s: f64,
    /// The new payload.
    pub payload_kg: f64,
    /// How long the change takes (0: a step).
    #[serde(default)]
    pub ramp_s: f64,
}

impl Default for PhysicalPlantConfig {
    fn default() -> Self {
        Self {
            tilt_deg: 0.0,
            body: BodyConfig::default(),
            adhesion: AdhesionConfig::default(),
            friction: FrictionConfig::default(),
            motor: MotorConfig::default(),
            max_step_s: 0.0005,
            payload_changes: Vec::new(),
        }
    }
}

/// What holds the robot on the plane right now: the ground truth of adhesion.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AdhesionTruth {
    /// `1 − needed/available`: the in-plane force needed to hold against gravity (`m·g·sin α`)
    /// against the friction available (`Σ μᵢ·Nᵢ`). 1 on a level floor, 0 at the limit,
    /// negative when the robot cannot hold and slides.
    pub holding_margin: f64,
    /// The least loaded wheel; 0 when it has lifted off.
    pub min_normal_load_n: f64,
}

fn config_payloads(config: &PhysicalPlantConfig) -> impl Iterator<Item = f64> + '_ {
    config.payload_changes.iter().map(|c| c.payload_kg)
}

/// Slip speed under which a wheel counts as standing, for the slip ratio.
const STANDING_M_S: f64 = 0.01;
/// Wheel speed scale of the rolling-resistance sign regularisation.
const ROLLING_SIGN_RAD_S: f64 = 0.05;

/// The physical plant, integrated in steps the stiffest mode allows.
#[derive(Debug, Clone)]
pub struct PhysicalPlant {
    config: PhysicalPlantConfig,
    incline: Incline,
    contact_points_m: [[f64; 2]; 4],
    mass_kg: f64,
    yaw_inertia: f64,
    wheel_inertia: f64,
    step_s: f64,
    magnets: Magnets,
    mu_factor: Schedule,
    payload: Schedule,
    // State.
    com_m: [f64; 2],
    com_velocity_m_s: [f64; 2],
    heading_rad: f64,
    /// sin and cos of `heading_rad`, kept with it: every output and sub-step needs them.
    heading_sin_cos: (f64, f64),
    yaw_rate_rad_s: f64,
    wheels: [WheelState; 4],
    motors: [Motor; 4],
    contacts: [Contact; 4],
    /// The contacts' total force on the robot in the body frame, from the last step.
    contact_force_n: [f64; 2],
    // Per call of `step`: parameters held over its sub-steps.
    mu: [f64; 4],
    magnet_forces_n: [[f64; MAGNET_GROUPS]; 4],
    magnet_pull_n: [f64; 4],
    normal_n: [f64; 4],
    longitudinal_contact_m_s: [f64; 4],
}

/// The smallest integration step the plant takes: parameters that need a finer one (a
/// stiffness or a mass off by orders of magnitude) are refused rather than run at millions of
/// substeps per control cycle.
const MIN_STEP_S: f64 = 1e-6;

impl PhysicalPlant {
    /// The plant `config` describes, at rest at `start`; the error names the key.
    pub fn new(config: PhysicalPlantConfig, start: PlanePose) -> Result<Self, ConfigError> {
        if !((0.0..=180.0).contains(&config.tilt_deg)) {
            return Err(ConfigError::new("tilt_deg", format!("{} is outside 0..=180", config.tilt_deg)));
        }
        if !(config.max_step_s > 0.0 && config.max_step_s <= 0.01) {
            return Err(ConfigError::new("max_step_s", format!("{} is outside (0, 0.01]", config.max_step_s)));
        }
        config.body.validate()?;
        config.friction.validate()?;
        config.motor.validate()?;
        let magnets = Magnets::new(&config.adhesion)?;
        let changes = config
            .friction
            .changes
            .iter()
            .enumerate()
            .map(|(i, c)| (i, Change { at_s: c.at_s, wheels: c.wheels, value: c.mu_factor, ramp_s: c.ramp_s }))
            .collect();
        let mu_factor = Schedule::new([1.0; 4], changes)
            .map_err(|e| ConfigError::new(format!("friction.changes[{}].{}", e.index, e.field), e.reason))?;
        if let Some((i, bad)) =
            config.payload_changes.iter().enumerate().find(|(_, c)| !(c.payload_kg >= 0.0 && c.payload_kg.is_finite()))
        {
            return Err(ConfigError::new(
                format!("payload_changes[{i}].payload_kg"),
                format!("{} is not a mass ≥ 0", bad.payload_kg),
            ));
        }
        let payload_changes = config
            .payload_changes
            .iter()
            .enumerate()
            .map(|(i, c)| {
                (i, Change { at_s: c.at_s, wheels: schedule::WheelSet::All, value: c.payload_kg, ramp_s: c.ramp_s })
            })
            .collect();
        let payload = Schedule::new([config.body.payload_kg; 4], payload_changes)
            .map_err(|e| ConfigError::new(format!("payload_changes[{}].{}", e.index, e.field), e.reason))?;
        let body = config.body;
        let (sin, cos) = start.heading_rad.sin_cos();
        let mut plant = Self {
            incline: Incline { tilt_rad: config.tilt_deg.to_radians() },
            contact_points_m: body.contact_points_m(),
            mass_kg: body.total_mass_kg(),
            yaw_inertia: body.yaw_inertia(),
            wheel_inertia: config.motor.inertia_at_wheel_kg_m2(),
            step_s: config.max_step_s,
            magnets,
            mu_factor,
            payload,
            com_m: [start.x_m + body.com_forward_m * cos, start.y_m + body.com_forward_m * sin],
            com_velocity_m_s: [0.0; 2],
            heading_rad: start.heading_rad,
            heading_sin_cos: (sin, cos),
            yaw_rate_rad_s: 0.0,
            wheels: [WheelState::default(); 4],
            motors: [Motor::default(); 4],
            contacts: [Contact::default(); 4],
            contact_force_n: [0.0; 2],
            mu: [0.0; 4],
            magnet_forces_n: [[0.0; MAGNET_GROUPS]; 4],
            magnet_pull_n: [0.0; 4],
            normal_n: [0.0; 4],
            longitudinal_contact_m_s: [0.0; 4],
            config,
        };
        // The lightest the robot gets is its stiffest.
        let lightest_payload_kg = config_payloads(&plant.config).fold(plant.config.body.payload_kg, f64::min);
        let (mass, inertia) = (plant.mass_kg, plant.yaw_inertia);
        plant.set_payload(lightest_payload_kg);
        plant.step_s = plant.stable_step_s();
        if !(plant.step_s >= MIN_STEP_S) {
            return Err(ConfigError::new(
                "friction.bristle_stiffness_per_m",
                format!(
                    "with bristle stiffness {} /m, damping {} s/m, velocity kp {} N·m·s/rad and {} kg the stiffest mode                      needs a step of {:.3e} s, below the {MIN_STEP_S:.0e} s the plant steps at most",
                    plant.config.friction.bristle_stiffness_per_m,
                    plant.config.friction.bristle_damping_s_per_m,
                    plant.config.motor.velocity_kp_nm_s_rad,
                    plant.mass_kg,
                    plant.step_s
                ),
            ));
        }
        (plant.mass_kg, plant.yaw_inertia) = (mass, inertia);
        plant.update_parameters(0.0);
        plant.update_normal_loads();
        Ok(plant)
    }

    /// The step that keeps the stiffest mode resolved: 0.3 rad of its oscillation per step and
    /// 0.3 of its damping time, with the largest normal load the configuration can produce.
    fn stable_step_s(&self) -> f64 {
        let c = &self.config;
        let strongest_magnets = MAGNET_GROUPS as f64 * c.adhesion.group_force_n * self.smallest_gap_factor();
        let load_n = self.mass_kg * body::GRAVITY_M_S2 + strongest_magnets;
        let r = c.body.wheel_radius_m;
        let k_n_m = c.friction.bristle_stiffness_per_m * load_n;
        let d_n_s_m = c.friction.bristle_damping_s_per_m * load_n;
        let wheel_mass = self.wheel_inertia / (r * r);
        let lever2 = self.contact_points_m.iter().map(|p| p[0] * p[0] + p[1] * p[1]).fold(0.0, f64::max);
        // The wheel against a quarter of the body, the body on four contacts, the yaw mode.
        let quarter = 0.25 * self.mass_kg;
        let reduced = wheel_mass * quarter / (wheel_mass + quarter);
        let frequencies = [
            (k_n_m / reduced).sqrt(),
            (4.0 * k_n_m / self.mass_kg).sqrt(),
            (4.0 * k_n_m * lever2 / self.yaw_inertia).sqrt(),
        ];
        let rates = [
            d_n_s_m / reduced + c.motor.velocity_kp_nm_s_rad / self.wheel_inertia,
            4.0 * d_n_s_m / self.mass_kg,
            4.0 * d_n_s_m * lever2 / self.yaw_inertia,
        ];
        let fastest = frequencies.into_iter().chain(rates).fold(0.0, f64::max);
        c.max_step_s.min(0.3 / fastest)
    }

    fn smallest_gap_factor(&self) -> f64 {
        let a = &self.config.adhesion;
        let gaps = a.gap_m.unwrap_or([a.nominal_gap_m; 4]);
        let smallest = a.changes.iter().filter_map(|c| c.gap_m).chain(gaps).fold(f64::INFINITY, f64::min);
        (-(smallest - a.nominal_gap_m) / a.decay_length_m).exp()
    }

    /// Its configuration.
    pub fn config(&self) -> &PhysicalPlantConfig {
        &self.config
    }

    /// The integration step in use.
    pub fn step_s(&self) -> f64 {
        self.step_s
    }

    /// The footprint centre's pose.
    pub fn pose(&self) -> PlanePose {
        let (sin, cos) = self.heading_sin_cos;
        let c = self.config.body.com_forward_m;
        PlanePose { x_m: self.com_m[0] - c * cos, y_m: self.com_m[1] - c * sin, heading_rad: self.heading_rad }
    }

    /// One wheel's speed and angle.
    pub fn wheel(&self, wheel: Wheel) -> WheelState {
        self.wheels[wheel.index()]
    }

    /// The wheel angle as the motor encoder counts it.
    pub fn encoder_angle_rad(&self, wheel: Wheel) -> f64 {
        let step = self.config.motor.wheel_angle_step_rad();
        (self.wheels[wheel.index()].angle_rad / step).floor() * step
    }

    /// One wheel's torque actual, ‰ of rated (from the motor current).
    pub fn torque_permille(&self, wheel: Wheel) -> f64 {
        self.motors[wheel.index()].torque_permille(&self.config.motor)
    }

    /// Velocity along the heading and yaw rate.
    pub fn body_velocity(&self) -> BodyVelocity {
        let [forward, _] = self.body_frame_velocity();
        BodyVelocity { speed_m_s: forward, yaw_rate_rad_s: self.yaw_rate_rad_s }
    }

    /// Velocity across the heading (to the left): side-slip.
    pub fn lateral_speed_m_s(&self) -> f64 {
        // The footprint centre lies `c` behind the centre of mass.
        self.body_frame_velocity()[1] - self.yaw_rate_rad_s * self.config.body.com_forward_m
    }

    fn body_frame_velocity(&self) -> [f64; 2] {
        let (sin, cos) = self.heading_sin_cos;
        let [vx, vy] = self.com_velocity_m_s;
        [cos * vx + sin * vy, -sin * vx + cos * vy]
    }

    /// One wheel's three magnet groups' pull now.
    pub fn magnet_forces_n(&self, wheel: Wheel) -> [f64; MAGNET_GROUPS] {
        self.magnet_forces_n[wheel.index()]
    }

    /// One wheel's normal load now.
    pub fn normal_load_n(&self, wheel: Wheel) -> f64 {
        self.normal_n[wheel.index()]
    }

    /// The friction coefficient under one wheel now.
    pub fn mu(&self, wheel: Wheel) -> f64 {
        self.mu[wheel.index()]
    }

    /// Slip ratio of a side, eq. 2 of the paper: `(rφ̇ − v)/(rφ̇)` with the side's mean wheel
    /// surface speed and mean contact speed along the wheels; 0 while its wheels stand.
    pub fn slip_ratio(&self, side: Side) -> f64 {
        let r = self.config.body.wheel_radius_m;
        let (mut surface, mut contact) = (0.0, 0.0);
        for wheel in Wheel::ALL.into_iter().filter(|w| w.side() == side) {
            surface += 0.5 * r * self.wheels[wheel.index()].speed_rad_s;
            contact += 0.5 * self.longitudinal_contact_m_s[wheel.index()];
        }
        if surface.abs() < STANDING_M_S { 0.0 } else { ((surface - contact) / surface).clamp(-10.0, 1.0) }
    }

    /// The truth about its hold on the plane.
    pub fn adhesion(&self) -> AdhesionTruth {
        let available: f64 = self.mu.iter().zip(&self.normal_n).map(|(mu, n)| mu * n).sum();
        let needed = self.mass_kg * self.incline.downhill_m_s2().abs();
        let holding_margin = if available > 0.0 {
            1.0 - needed / available
        } else if needed > 0.0 {
            -1e3
        } else {
            1.0
        };
        AdhesionTruth { holding_margin, min_normal_load_n: self.normal_n.iter().copied().fold(f64::INFINITY, f64::min) }
    }

    /// Mass and yaw inertia with this payload at the centre of mass (the inertia scales with
    /// the mass: the payload is spread like the body).
    fn set_payload(&mut self, payload_kg: f64) {
        let body = BodyConfig { payload_kg, ..self.config.body };
        self.mass_kg = body.total_mass_kg();
        self.yaw_inertia = match self.config.body.yaw_inertia_kg_m2 {
            Some(inertia) => inertia * self.mass_kg / self.config.body.total_mass_kg(),
            None => body.yaw_inertia(),
        };
    }

    /// The mass now, payload included.
    pub fn mass_kg(&self) -> f64 {
        self.mass_kg
    }

    /// μ under each wheel (surface patches, then the timeline's factors), the magnets' pull and
    /// the payload at `t_s`, held over one call of `step`.
    fn update_parameters(&mut self, t_s: f64) {
        if !self.config.payload_changes.is_empty() {
            self.set_payload(self.payload.values(t_s)[0]);
        }
        let factors = self.mu_factor.values(t_s);
        let (sin, cos) = self.heading_sin_cos;
        for (i, point) in self.contact_points_m.iter().enumerate() {
            let x = self.com_m[0] + cos * point[0] - sin * point[1];
            let y = self.com_m[1] + sin * point[0] + cos * point[1];
            self.mu[i] = self.config.friction.mu_at(x, y) * factors[i];
        }
        self.magnet_forces_n = self.magnets.group_forces_n(t_s);
        self.magnet_pull_n = self.magnet_forces_n.map(|groups| groups.iter().sum());
    }

    fn update_normal_loads(&mut self) {
        let weight_normal_n = self.mass_kg * self.incline.normal_m_s2();
        let resisted = [-self.contact_force_n[0], -self.contact_force_n[1]];
        let shares = self.config.body.normal_loads_n(weight_normal_n, resisted);
        for ((normal, share), pull) in self.normal_n.iter_mut().zip(shares).zip(self.magnet_pull_n) {
            // A wheel pulled off the steel carries nothing; it cannot pull the plane.
            *normal = (share + pull).max(0.0);
        }
    }

    /// Advance by `dt_s` at time `t_s` (the start of the interval) with the drives' demanded
    /// wheel speeds held.
    pub fn step(&mut self, demand_rad_s: [f64; 4], t_s: f64, dt_s: f64) {
        if !(dt_s > 0.0) {
            return;
        }
        self.update_parameters(t_s);
        let substeps = (dt_s / self.step_s).ceil().max(1.0);
        let h = dt_s / substeps;
        // Non-finite demands (a corrupted command) are held at zero rather than poisoning the state.
        let demand = demand_rad_s.map(|d| if d.is_finite() { d } else { 0.0 });
        // Bounded: `step_s` ≥ MIN_STEP_S and a step is one control cycle (≤ 0.1 s).
        for _ in 0..substeps as u64 {
            self.substep(&demand, h);
        }
    }

    fn substep(&mut self, demand_rad_s: &[f64; 4], h: f64) {
        self.update_normal_loads();
        let config = &self.config;
        let r = config.body.wheel_radius_m;
        let (sin, cos) = self.heading_sin_cos;
        let [vx, vy] = self.com_velocity_m_s;
        let (forward, lateral) = (cos * vx + sin * vy, -sin * vx + cos * vy);
        let omega = self.yaw_rate_rad_s;
        let mut force = [0.0; 2];
        let mut moment = 0.0;
        for (i, demand) in demand_rad_s.iter().copied().enumerate() {
            let [px, py] = self.contact_points_m[i];
            let contact_velocity = [forward - omega * py, lateral + omega * px];
            let wheel = &mut self.wheels[i];
            let surface = r * wheel.speed_rad_s;
            let slip = [contact_velocity[0] - surface, contact_velocity[1]];
            let f = self.contacts[i].step(&config.friction, slip, surface, self.mu[i], self.normal_n[i], h);
            let drive = self.motors[i].torque_nm(&config.motor, demand, wheel.speed_rad_s, h);
            let speed = wheel.speed_rad_s;
            let sign = speed / (speed * speed + ROLLING_SIGN_RAD_S * ROLLING_SIGN_RAD_S).sqrt();
            let resist = config.motor.viscous_nm_s_rad * wheel.speed_rad_s
                + r * config.friction.rolling_resistance * self.normal_n[i] * sign;
            let accel = (drive - r * f[0] - resist) / self.wheel_inertia;
            wheel.accel_rad_s2 = accel;
            wheel.speed_rad_s += accel * h;
            wheel.angle_rad += wheel.speed_rad_s * h;
            self.longitudinal_contact_m_s[i] = contact_velocity[0];
            force[0] += f[0];
            force[1] += f[1];
            moment += px * f[1] - py * f[0];
        }
        self.contact_force_n = force;
        let ax = (cos * force[0] - sin * force[1]) / self.mass_kg;
        let ay = (sin * force[0] + cos * force[1]) / self.mass_kg - self.incline.downhill_m_s2();
        self.com_velocity_m_s[0] += ax * h;
        self.com_velocity_m_s[1] += ay * h;
        self.yaw_rate_rad_s += moment / self.yaw_inertia * h;
        self.com_m[0] += self.com_velocity_m_s[0] * h;
        self.com_m[1] += self.com_velocity_m_s[1] * h;
        self.heading_rad += self.yaw_rate_rad_s * h;
        self.heading_sin_cos = self.heading_rad.sin_cos();
    }
}
