//! The EtherCAT loop's phase against the distributed clock: the loop runs on its own clock,
//! the drives' SYNC0 on the segment's DC time, and the two differ by an offset nobody knows
//! in advance (over veth, ethercrab's DC time was measured 350 µs off CLOCK_MONOTONIC). Each
//! cycle the controller measures where its LRW met the DC period
//! ([`EthercatController::sync0_phase_error_ns`](crate::EthercatController::sync0_phase_error_ns));
//! the loop shifts its deadlines by a share of that error.

use std::time::Duration;

/// The shift of a loop's deadlines from `period × k`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CyclePhase {
    shift_ns: i64,
}

impl CyclePhase {
    /// The deadline `nominal` moved by the shift (never before zero).
    pub fn shifted(&self, nominal: Duration) -> Duration {
        let ns = nominal.as_nanos() as i64 + self.shift_ns;
        Duration::from_nanos(ns.max(0) as u64)
    }

    /// The last LRW was `error_ns` late: move the deadlines earlier by `error_ns / divisor`
    /// (1: at once, where the error is exact; more: filtered, where frames jitter), at most a
    /// quarter period per cycle so that cycles stay in order. The phase is one of a period:
    /// the shift stays within half a period either way (past it, a cycle is skipped or one
    /// comes early, rather than the loop drifting ever later). A loop that woke late measures
    /// its own lateness, not the clocks': it should not call this for that cycle.
    pub fn correct(&mut self, error_ns: i64, divisor: i64, period: Duration) {
        let period_ns = period.as_nanos() as i64;
        let limit = period_ns / 4;
        self.shift_ns -= (error_ns / divisor.max(1)).clamp(-limit, limit);
        if self.shift_ns <= -period_ns / 2 {
            self.shift_ns += period_ns;
        } else if self.shift_ns > period_ns / 2 {
            self.shift_ns -= period_ns;
        }
    }

    /// The shift so far, in ns.
    pub fn shift_ns(&self) -> i64 {
        self.shift_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_late_frame_moves_the_deadlines_earlier_by_a_bounded_share() {
        let period = Duration::from_millis(1);
        let mut phase = CyclePhase::default();
        phase.correct(100_000, 1, period);
        assert_eq!(phase.shifted(Duration::from_millis(5)), Duration::from_micros(4900));
        phase.correct(-40_000, 4, period);
        assert_eq!(phase.shift_ns(), -90_000);
        // Never more than a quarter period at a time, and never past half a period.
        phase.correct(900_000, 1, period);
        assert_eq!(phase.shift_ns(), -340_000);
        phase.correct(900_000, 1, period);
        assert_eq!(phase.shift_ns(), -590_000 + 1_000_000);
        assert_eq!(CyclePhase { shift_ns: -5 }.shifted(Duration::ZERO), Duration::ZERO);
    }
}
