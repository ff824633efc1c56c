//! Real-time drivers around the sans-IO cores: each core on a thread of its own, woken at
//! absolute deadlines of `CLOCK_MONOTONIC` (not a tokio interval, whose timer jitter is in the
//! hundreds of µs), frames handled as they arrive, and the cycle's timing measured.
//!
//! The cores do not change between lockstep and real time: a [`PeriodicCore`] is what both
//! runners drive. It keeps deadlines, drivers and timing figures; the media are `cmor-bus`'s,
//! and the programs' command-line options and log set-up are behind the `cli` feature.

#![warn(missing_docs)]

pub mod deadline;
pub mod driver;
#[cfg(feature = "cli")]
mod options;
pub mod rejections;
pub mod timing;

pub use deadline::{
    AbsoluteClock, apply_thread_options, monotonic_now, pin_to_cpu, run_in_background, set_fifo_priority,
};
pub use driver::{BusPort, Incoming, PeriodicCore, run};
#[cfg(feature = "cli")]
pub use options::RealTimeOptions;
pub use rejections::RejectionLog;
pub use timing::{Histogram, Percentiles, TimingFigures, TimingRecorder};

/// Log lines on stderr, filtered by `RUST_LOG` (default `warn`): what every real-time program
/// sets up first.
#[cfg(feature = "cli")]
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()))
        .with_writer(std::io::stderr)
        .init();
}
