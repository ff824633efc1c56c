//! Which plant stands behind the emulated drives: the paper's kinematic model (for checking
//! the controller against its own equations) or the physical plant (slip that emerges).

use cmor_config_file::ConfigError;
use cmor_protocol::robot::{MAGNET_GROUPS, Side, Wheel};
use cmor_protocol::test_bus::TestMessage;
use serde::{Deserialize, Serialize};

use crate::physics::{AdhesionTruth, PhysicalPlant, PhysicalPlantConfig};
use crate::plant::{BodyVelocity, KinematicPlant, PlanePose, PlantGeometry, WheelDynamics, WheelState};

/// The `[plant]` table of a scenario, selected by its `model` key.
#[derive(Debug, Clone, PartialEq, Default, Deserialize, Serialize)]
#[serde(tag = "model", rename_all = "snake_case")]
pub enum PlantModel {
    /// Kinematic, wheels at the demanded speed.
    #[default]
    Ideal,
    /// Kinematic, first-order wheel lag with an acceleration limit.
    Lagged {
        /// The wheels' time constant τ.
        time_constant_s: f64,
        /// The bound on their acceleration.
        accel_limit_rad_s2: f64,
    },
    /// Rigid body on inclined steel with magnets, tyre friction and motors.
    Physical(Box<PhysicalPlantConfig>),
}

impl PlantModel {
    /// Whether it is the physical plant.
    pub fn is_physical(&self) -> bool {
        matches!(self, Self::Physical(_))
    }

    /// The plane's tilt, where the plant has one.
    pub fn tilt_deg(&self) -> Option<f64> {
        match self {
            Self::Physical(config) => Some(config.tilt_deg),
            Self::Ideal | Self::Lagged { .. } => None,
        }
    }
}

/// What a drive reads from its wheel and motor at SYNC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelReading {
    /// Wheel speed.
    pub speed_rad_s: f64,
    /// As the encoder counts it.
    pub angle_rad: f64,
    /// Torque actual (CiA 402 0x6077), ‰ of rated.
    pub torque_permille: f64,
}

/// The plant a [`PlantModel`] describes, as it runs.
#[derive(Debug, Clone)]
pub enum Plant {
    /// A kinematic plant (ideal or lagged wheels).
    Kinematic(KinematicPlant),
    /// The physical plant.
    Physical(Box<PhysicalPlant>),
}

impl Plant {
    /// The ground truth as the test bus carries it: pose, speed, the slip ratios the plant
    /// runs on (`slip_ratio` per side) and, on the physical plant, adhesion and motion.
    pub fn truth_messages(&self, slip_ratio: impl Fn(Side) -> f64) -> Vec<TestMessage> {
        let pose = self.pose();
        let mut messages = vec![
            TestMessage::TruePoseXy { x_m: pose.x_m, y_m: pose.y_m },
            TestMessage::TrueHeadingSpeed { heading_rad: pose.heading_rad, speed_m_s: self.body_velocity().speed_m_s },
            TestMessage::TrueSlip { right_ratio: slip_ratio(Side::Right), left_ratio: slip_ratio(Side::Left) },
        ];
        if let Some(physical) = self.physical() {
            let adhesion = physical.adhesion();
            messages.push(TestMessage::TrueAdhesion {
                holding_margin: adhesion.holding_margin,
                min_normal_load_n: adhesion.min_normal_load_n,
            });
            messages.push(TestMessage::TrueMotion {
                lateral_speed_m_s: physical.lateral_speed_m_s(),
                yaw_rate_rad_s: physical.body_velocity().yaw_rate_rad_s,
            });
        }
        messages
    }

    /// The plant `model` describes, at rest at `start`; the error names the key.
    pub fn new(model: &PlantModel, geometry: PlantGeometry, start: PlanePose) -> Result<Self, ConfigError> {
        Ok(match model {
            PlantModel::Ideal => Self::Kinematic(KinematicPlant::new(geometry, WheelDynamics::Ideal, start)),
            &PlantModel::Lagged { time_constant_s, accel_limit_rad_s2 } => {
                for (key, value) in [("time_constant_s", time_constant_s), ("accel_limit_rad_s2", accel_limit_rad_s2)] {
                    if !(value > 0.0 && value.is_finite()) {
                        return Err(ConfigError::new(key, format!("{value} must be > 0")));
                    }
                }
                Self::Kinematic(KinematicPlant::new(
                    geometry,
                    WheelDynamics::Lagged { time_constant_s, accel_limit_rad_s2 },
                    start,
                ))
            }
            PlantModel::Physical(config) => Self::Physical(Box::new(PhysicalPlant::new((**config).clone(), start)?)),
        })
    }

    /// One step of `h_s` from `t_s` with the drives demanding `demand_rad_s`; `p_right` and
    /// `p_left` are the kinematic plant's slip parameters (the physical plant's slip emerges).
    pub fn step(&mut self, demand_rad_s: [f64; 4], p_right: f64, p_left: f64, t_s: f64, h_s: f64) {
        match self {
            Self::Kinematic(plant) => plant.step(demand_rad_s, p_right, p_left, h_s),
            Self::Physical(plant) => plant.step(demand_rad_s, t_s, h_s),
        }
    }

    /// Where the robot is.
    pub fn pose(&self) -> PlanePose {
        match self {
            Self::Kinematic(p) => p.pose(),
            Self::Physical(p) => p.pose(),
        }
    }

    /// One wheel's state.
    pub fn wheel(&self, wheel: Wheel) -> WheelState {
        match self {
            Self::Kinematic(p) => p.wheel(wheel),
            Self::Physical(p) => p.wheel(wheel),
        }
    }

    /// `rated_accel_rad_s2`: the kinematic plant has no torque; its drives report acceleration
    /// against this as the torque stand-in.
    pub fn reading(&self, wheel: Wheel, rated_accel_rad_s2: f64) -> WheelReading {
        match self {
            Self::Kinematic(p) => {
                let state = p.wheel(wheel);
                WheelReading {
                    speed_rad_s: state.speed_rad_s,
                    angle_rad: state.angle_rad,
                    torque_permille: 1000.0 * state.accel_rad_s2 / rated_accel_rad_s2,
                }
            }
            Self::Physical(p) => WheelReading {
                speed_rad_s: p.wheel(wheel).speed_rad_s,
                angle_rad: p.encoder_angle_rad(wheel),
                torque_permille: p.torque_permille(wheel),
            },
        }
    }

    /// How the robot moves.
    pub fn body_velocity(&self) -> BodyVelocity {
        match self {
            Self::Kinematic(p) => p.body_velocity(),
            Self::Physical(p) => p.body_velocity(),
        }
    }

    /// The physical plant, if it is one.
    pub fn physical(&self) -> Option<&PhysicalPlant> {
        match self {
            Self::Kinematic(_) => None,
            Self::Physical(p) => Some(p),
        }
    }

    /// The magnets' true pull on a wheel, where the plant models magnets.
    pub fn magnet_forces_n(&self, wheel: Wheel) -> Option<[f64; MAGNET_GROUPS]> {
        self.physical().map(|p| p.magnet_forces_n(wheel))
    }

    /// The physical plant's slip per side; the kinematic plant's comes from its schedule.
    pub fn emergent_slip_ratio(&self, side: Side) -> Option<f64> {
        self.physical().map(|p| p.slip_ratio(side))
    }

    /// The physical plant's hold on the plane; none behind a kinematic plant.
    pub fn adhesion(&self) -> Option<AdhesionTruth> {
        self.physical().map(PhysicalPlant::adhesion)
    }
}
