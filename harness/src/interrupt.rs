//! SIGINT/SIGTERM for the harness's commands: the handler sets one flag, and every loop that
//! can run long (cycles, variant expansion, campaigns, replay) looks at it, so a signal ends
//! any command within a cycle's or a variant's time, with its files finished.

use std::sync::atomic::{AtomicBool, Ordering};

/// Set by the signal handler.
pub static STOP: AtomicBool = AtomicBool::new(false);

/// Whether a stop was asked for.
pub fn requested() -> bool {
    STOP.load(Ordering::Relaxed)
}

/// Install the handler for SIGINT and SIGTERM.
pub fn install() -> Result<(), ctrlc::Error> {
    ctrlc::set_handler(|| STOP.store(true, Ordering::SeqCst))
}
