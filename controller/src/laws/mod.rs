//! The tracking laws, selectable by name ([`LawKind`]). Each maps the estimated pose and the
//! reference to a body command `u = (v, ω)` and, for the adaptive laws, the rate of the slip
//! estimate p̂. The controller integrates and projects p̂ and turns `u` into wheel set-points;
//! for `compensated` (the default) the pose is the per-side slip filter's and each side's slip
//! from that filter goes into its own wheels' set-points.

mod compensated;
mod paper;
mod pid;
mod shifted;

use crate::config::{LawConfig, LawKind, RobotModel};
use crate::pose::{BodyTwist, Pose, TrackingError};
use crate::slip_filter::SlipEstimate;
use crate::trajectory::ReferenceState;

pub use compensated::CompensatedLaw;
pub use paper::PaperLaw;
pub use pid::PidLaw;
pub use shifted::ShiftedLaw;

/// What a law sees each cycle.
#[derive(Debug, Clone, Copy)]
pub struct LawInput {
    /// The estimated pose.
    pub estimate: Pose,
    /// The reference pose and twist.
    pub reference: ReferenceState,
    /// Time since the last cycle.
    pub dt_s: f64,
    /// The per-side slip filter's estimate, once it has one.
    pub slip: Option<SlipEstimate>,
}

/// What a law asks for.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LawOutput {
    /// The body velocity asked for.
    pub command: BodyTwist,
    /// dp̂/dt; 0 for laws that do not estimate slip.
    pub p_hat_rate_per_s: f64,
    /// The error the law acted on (eq. 11, of the shifted point for the shifted law).
    pub error: TrackingError,
    /// Whether the singularity guard replaced the law's command this cycle.
    pub guarded: bool,
}

impl LawOutput {
    /// A command of a law that neither adapts p̂ nor has a guard.
    fn plain(speed_m_s: f64, yaw_rate_rad_s: f64, error: TrackingError) -> Self {
        Self { command: BodyTwist { speed_m_s, yaw_rate_rad_s }, p_hat_rate_per_s: 0.0, error, guarded: false }
    }
}

/// One of the laws with its state.
#[derive(Debug, Clone)]
pub enum Law {
    /// `paper` or `paper-fixed-slip`.
    Paper(PaperLaw),
    /// `shifted`.
    Shifted(ShiftedLaw),
    /// `pid`.
    Pid(PidLaw),
    /// `compensated`.
    Compensated(CompensatedLaw),
}

impl Law {
    /// The law `config` names, with its gains, for a robot of `model` on a trajectory of
    /// `cruise_speed_m_s`.
    pub fn new(config: &LawConfig, model: &RobotModel, cruise_speed_m_s: f64) -> Self {
        match config.law {
            LawKind::Paper => Self::Paper(PaperLaw::new(config.paper, model.icr_offset_m, true)),
            LawKind::PaperFixedSlip => Self::Paper(PaperLaw::new(config.paper, model.icr_offset_m, false)),
            LawKind::Shifted => Self::Shifted(ShiftedLaw::new(config.shifted, model.icr_offset_m)),
            LawKind::Pid => Self::Pid(PidLaw::new(config.pid)),
            LawKind::Compensated => {
                Self::Compensated(CompensatedLaw::new(&config.compensated, cruise_speed_m_s, model.icr_offset_m))
            }
        }
    }

    /// One cycle's command.
    pub fn compute(&mut self, input: &LawInput) -> LawOutput {
        match self {
            Self::Paper(law) => law.compute(input),
            Self::Shifted(law) => law.compute(input),
            Self::Pid(law) => law.compute(input),
            Self::Compensated(law) => law.compute(input),
        }
    }
}
