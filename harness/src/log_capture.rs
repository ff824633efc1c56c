//! `tracing` events of the cores and the harness, into the run's recording as `foxglove.Log`.
//!
//! [`LogCapture`] is a `tracing_subscriber` layer the `harness` program installs beside its
//! stderr output; while a recording is open it queues every event at INFO or above, and the
//! recorder stamps them with the cycle they happened in (simulated time in lockstep).

use std::fmt::Write as _;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use cmor_recorder::topics::LogLevel;
use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::layer::Context;

/// One captured event.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CapturedEvent {
    pub level: LogLevel,
    pub message: String,
    pub target: String,
    pub file: String,
    pub line: u32,
}

static CAPTURING: AtomicBool = AtomicBool::new(false);
static QUEUE: Mutex<Vec<CapturedEvent>> = Mutex::new(Vec::new());

/// Start or stop queueing events (a recording opens or closes).
pub(crate) fn set_capturing(on: bool) {
    CAPTURING.store(on, Ordering::Relaxed);
    if !on && let Ok(mut queue) = QUEUE.lock() {
        queue.clear();
    }
}

/// The events queued since the last call.
pub(crate) fn take_captured() -> Vec<CapturedEvent> {
    if !CAPTURING.load(Ordering::Relaxed) {
        return Vec::new();
    }
    QUEUE.lock().map(|mut queue| std::mem::take(&mut *queue)).unwrap_or_default()
}

/// The layer to install: `tracing_subscriber::registry().with(LogCapture).with(fmt …)`.
#[derive(Debug, Clone, Copy, Default)]
pub struct LogCapture;

#[derive(Default)]
struct MessageVisitor(String);

impl Visit for MessageVisitor {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        } else {
            let _ = write!(self.0, " {}={value:?}", field.name());
        }
    }

    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.0.push_str(value);
        } else {
            let _ = write!(self.0, " {}={value}", field.name());
        }
    }
}

impl<S: Subscriber> tracing_subscriber::Layer<S> for LogCapture {
    fn on_event(&self, event: &Event<'_>, _context: Context<'_, S>) {
        let metadata = event.metadata();
        if !CAPTURING.load(Ordering::Relaxed) || *metadata.level() > Level::INFO {
            return;
        }
        let mut visitor = MessageVisitor::default();
        event.record(&mut visitor);
        let level = match *metadata.level() {
            Level::ERROR => LogLevel::Error,
            Level::WARN => LogLevel::Warning,
            _ => LogLevel::Info,
        };
        let captured = CapturedEvent {
            level,
            message: visitor.0.trim().to_string(),
            target: metadata.target().to_string(),
            file: metadata.file().unwrap_or_default().to_string(),
            line: metadata.line().unwrap_or(0),
        };
        if let Ok(mut queue) = QUEUE.lock() {
            queue.push(captured);
        }
    }
}
