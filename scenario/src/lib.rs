//! Scenario files: what a run of the CMo-R harness is to do, and what it must show.
//!
//! The TOML format ([`Scenario`]), its validation with file, line and key ([`ScenarioError`]),
//! sweeps and Monte-Carlo variations ([`load`], [`ScenarioVariant`]), the fault timeline as one
//! typed event per kind ([`Fault`]) and the assertion set ([`Assertions`]). A scenario gives the
//! typed configurations of the parts below it — the controller's, the emulator's, the bus's —
//! and knows nothing of the runners above it, which run and judge it.

#![warn(missing_docs)]

pub mod assertions;
pub mod fault;
mod plant_events;
mod scenario;
mod variant;

pub use assertions::{Assertions, ExpectedReaction};
pub use cmor_config_file::ConfigError;
pub use fault::{Fault, FrameText, LoopProgram};
pub use scenario::{Hardware, MetricsConfig, MonteCarlo, Scenario, StartOffset};
pub use variant::{
    MAX_NAME_CHARS, MAX_VARIANTS, ScenarioError, ScenarioVariant, load, load_until, load_variant, parse, parse_until,
};
