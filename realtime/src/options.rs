//! The command-line options every real-time program shares: how long to run, and where and how
//! its core thread is scheduled.

use std::time::Duration;

use crate::deadline::apply_thread_options;

/// How long a program runs, and where and how its core thread is scheduled.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct RealTimeOptions {
    /// Stop after this long (default: run until SIGINT/SIGTERM).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Pin the core thread to this CPU.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Run the core thread under SCHED_FIFO at this priority (1–99), where permitted.
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=99))]
    pub fifo: Option<u8>,
}

impl RealTimeOptions {
    /// The run's end, if it has one.
    pub fn until(&self) -> Option<Duration> {
        self.duration_s.map(Duration::from_secs_f64)
    }

    /// Pin and schedule the calling thread as asked (warnings where not permitted).
    pub fn apply_to_this_thread(&self) {
        apply_thread_options(self.cpu, self.fifo);
    }
}
