//! The CMo-R hardware-in-the-loop harness: the runners (lockstep, real time in one process,
//! the two programs over SocketCAN or over EtherCAT on veth), what they measure ([`metrics`]) and judge ([`verdict`]),
//! recordings, reports, replays and campaigns. It is the top of the stack: the scenario format
//! is `cmor-scenario`'s, the media `cmor-bus`'s, the cores the controller's and the emulator's;
//! nothing below it imports it.

#![warn(missing_docs)]

pub mod campaign;
pub mod dcf_record;
pub mod ethercat_process_run;
pub mod ethercat_run;
pub mod export;
pub mod files;
pub mod interrupt;
pub mod junit;
pub mod live;
pub mod lockstep;
pub mod log_capture;
pub mod measure;
pub mod metrics;
mod observer;
pub mod paper_table;
mod plot_series;
pub mod process_run;
pub mod realtime_run;
pub mod recording;
pub mod replay;
pub mod report;
pub mod report_html;
pub mod run;
pub mod scene;
pub mod terminal;
pub mod verdict;
