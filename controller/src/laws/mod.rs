//! The tracking laws, selectable by name ([`LawKind`]). Each maps the estimated pose and the
//! reference to a body command `u = (v, ω)` and, for the adaptive laws, the rate of the slip
//! estimate p̂. The controller integrates and projects p̂ and turns `u` into wheel set-points.

mod paper;
mod pid;
mod shifted;

use crate::config::{LawConfig, LawKind, RobotModel};
use crate::pose::{BodyTwist, Pose, TrackingError};
use crate::trajectory::ReferenceState;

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

/// One of the laws with its state.
#[derive(Debug, Clone)]
pub enum Law {
    /// `paper` or `paper-fixed-slip`.
    Paper(PaperLaw),
    /// `shifted`.
    Shifted(ShiftedLaw),
    /// `pid`.
    Pid(PidLaw),
}

impl Law {
    /// The law `config` names, with its gains, for a robot of `model`.
    pub fn new(config: &LawConfig, model: &RobotModel) -> Self {
        match config.law {
            LawKind::Paper => Self::Paper(PaperLaw::new(config.paper, model.icr_offset_m, true)),
            LawKind::PaperFixedSlip => Self::Paper(PaperLaw::new(config.paper, model.icr_offset_m, false)),
            LawKind::Shifted => Self::Shifted(ShiftedLaw::new(config.shifted, model.icr_offset_m)),
            LawKind::Pid => Self::Pid(PidLaw::new(config.pid)),
        }
    }

    /// One cycle's command.
    pub fn compute(&mut self, input: &LawInput) -> LawOutput {
        match self {
            Self::Paper(law) => law.compute(input),
            Self::Shifted(law) => law.compute(input),
            Self::Pid(law) => law.compute(input),
        }
    }
}
