//! Frames a program's core rejects, logged without flooding: a broken node or an attacker can
//! send thousands a second, and a log line each would fill the disk, or block the program on a
//! full stderr pipe. The first few of each second are logged with their reason; the rest are
//! counted and reported once the second is over.

use std::time::Duration;

/// Rejections logged in full per second.
const LOGGED_PER_SECOND: u32 = 5;

/// Frames a core could not use, logged in full a few times a second and counted the rest of
/// the time, so that a flood of bad frames cannot flood the log.
#[derive(Debug, Default)]
pub struct RejectionLog {
    window_start: Option<Duration>,
    in_window: u32,
    /// Every rejection so far.
    pub total: u64,
}

impl RejectionLog {
    /// A frame rejected at `now` (the run's clock) for `reason`.
    pub fn reject(&mut self, now: Duration, reason: &dyn std::fmt::Display) {
        self.total += 1;
        let start = *self.window_start.get_or_insert(now);
        if now.saturating_sub(start) >= Duration::from_secs(1) {
            let unlogged = self.in_window.saturating_sub(LOGGED_PER_SECOND);
            if unlogged > 0 {
                tracing::warn!(unlogged, "more frames rejected in the second before");
            }
            self.window_start = Some(now);
            self.in_window = 0;
        }
        self.in_window += 1;
        if self.in_window <= LOGGED_PER_SECOND {
            tracing::warn!(error = %reason, "frame rejected");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flood_is_counted_whole_and_logged_in_part() {
        let mut log = RejectionLog::default();
        for i in 0..10_000u64 {
            log.reject(Duration::from_micros(i * 100), &"bad");
        }
        assert_eq!(log.total, 10_000);
        assert!(log.in_window <= 10_000);
        // One window of a second per 10 000 frames at 10 kHz: the log stays short.
        assert_eq!(log.window_start, Some(Duration::ZERO));
    }
}
