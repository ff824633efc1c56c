//! The CMo-R hardware-in-the-loop harness: scenario files, the lockstep runner, metrics,
//! assertions and the tables that report them.

pub mod campaign;
pub mod files;
pub mod interrupt;
pub mod lockstep;
pub mod log_capture;
pub mod measure;
pub mod metrics;
mod observer;
pub mod paper_table;
pub mod process_run;
pub mod realtime_run;
pub mod recording;
pub mod replay;
pub mod report;
pub mod report_html;
pub mod run;
pub mod verdict;
