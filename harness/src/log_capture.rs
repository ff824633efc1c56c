//! `tracing` events of the cores and the harness, into the run's recording as `foxglove.Log`.
//!
//! [`LogCapture`] is a `tracing_subscriber` layer the `harness` program installs beside its
//! stderr output; while a recording is open it queues every event at INFO or above, and the
//! recorder stamps them with the cycle they happened in (simulated time in lockstep).
//!
//! Capture is per run: a recording registers a queue of its own and marks the thread that
//! runs it (and the threads it starts, by [`enter`]) as working for it, so under
//! `campaign --jobs N` each run's events land in its own recording, and a run that finishes
//! stops only its own capture.

use std::cell::Cell;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use cmor_recorder::messages::LogLevel;
use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::layer::Context;

/// One captured event.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CapturedEvent {
    /// Its level.
    pub level: LogLevel,
    /// Its message and fields.
    pub message: String,
    /// Its target (the module that logged it).
    pub target: String,
    /// Its source file.
    pub file: String,
    /// Its source line.
    pub line: u32,
}

/// A recording's capture: its id among the queues.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct RunCapture(u64);

static NEXT_RUN: AtomicU64 = AtomicU64::new(1);
static QUEUES: Mutex<BTreeMap<RunCapture, Vec<CapturedEvent>>> = Mutex::new(BTreeMap::new());

thread_local! {
    /// The run this thread works for, if any.
    static CURRENT: Cell<Option<RunCapture>> = const { Cell::new(None) };
}

/// Start capturing for a new run, on this thread.
pub(crate) fn start_capture() -> RunCapture {
    let run = RunCapture(NEXT_RUN.fetch_add(1, Ordering::Relaxed));
    if let Ok(mut queues) = QUEUES.lock() {
        queues.insert(run, Vec::new());
    }
    CURRENT.with(|current| current.set(Some(run)));
    run
}

/// Stop capturing for `run` (its recording closes); other runs capture on.
pub(crate) fn stop_capture(run: RunCapture) {
    if let Ok(mut queues) = QUEUES.lock() {
        queues.remove(&run);
    }
    CURRENT.with(|current| {
        if current.get() == Some(run) {
            current.set(None);
        }
    });
}

/// The run this thread captures for: hand it to the threads the run starts.
pub fn current_run() -> Option<RunCapture> {
    CURRENT.with(Cell::get)
}

/// Mark this thread as working for `run` (a core's thread in a real-time run).
pub fn enter(run: Option<RunCapture>) {
    CURRENT.with(|current| current.set(run));
}

/// The events of `run` queued since the last call.
pub(crate) fn take_captured(run: RunCapture) -> Vec<CapturedEvent> {
    QUEUES.lock().ok().and_then(|mut queues| queues.get_mut(&run).map(std::mem::take)).unwrap_or_default()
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
        let Some(run) = current_run() else { return };
        if *metadata.level() > Level::INFO {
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
        if let Ok(mut queues) = QUEUES.lock()
            && let Some(queue) = queues.get_mut(&run)
        {
            queue.push(captured);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tracing_subscriber::layer::SubscriberExt as _;

    fn messages(events: Vec<CapturedEvent>) -> Vec<String> {
        events.into_iter().map(|e| e.message).collect()
    }

    #[test]
    fn parallel_runs_capture_their_own_events_and_stop_only_their_own_capture() {
        let barrier = std::sync::Arc::new(std::sync::Barrier::new(2));
        let run = |name: &'static str, stop_early: bool, barrier: std::sync::Arc<std::sync::Barrier>| {
            std::thread::spawn(move || {
                let subscriber = tracing_subscriber::registry().with(LogCapture);
                tracing::subscriber::with_default(subscriber, || {
                    let capture = start_capture();
                    tracing::warn!("{name} 1");
                    // A thread the run starts works for it too.
                    let inherited = current_run();
                    std::thread::spawn(move || {
                        enter(inherited);
                        let subscriber = tracing_subscriber::registry().with(LogCapture);
                        tracing::subscriber::with_default(subscriber, || tracing::info!("{name} core"));
                    })
                    .join()
                    .unwrap();
                    barrier.wait();
                    let first = messages(take_captured(capture));
                    if stop_early {
                        stop_capture(capture);
                    }
                    barrier.wait();
                    tracing::warn!("{name} 2");
                    let second = messages(take_captured(capture));
                    stop_capture(capture);
                    (first, second)
                })
            })
        };
        let a = run("a", false, std::sync::Arc::clone(&barrier));
        let b = run("b", true, barrier);
        let (a, b) = (a.join().unwrap(), b.join().unwrap());
        assert_eq!(a, (vec!["a 1".to_string(), "a core".to_string()], vec!["a 2".to_string()]));
        assert_eq!(b, (vec!["b 1".to_string(), "b core".to_string()], Vec::<String>::new()));
    }
}
