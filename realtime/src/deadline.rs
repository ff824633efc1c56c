//! Absolute deadlines on `CLOCK_MONOTONIC`: a period is `start + k·T`, so a late wake-up does
//! not shift every deadline after it (as a relative sleep would).

use std::time::Duration;

use nix::sys::time::TimeSpec;
use nix::time::{ClockId, ClockNanosleepFlags, clock_gettime, clock_nanosleep};

/// Monotonic time since the clock was made, and sleeps until absolute points of it.
#[derive(Debug, Clone, Copy)]
pub struct AbsoluteClock {
    start: TimeSpec,
}

fn to_duration(spec: TimeSpec) -> Duration {
    Duration::new(spec.tv_sec().max(0) as u64, spec.tv_nsec().clamp(0, 999_999_999) as u32)
}

impl AbsoluteClock {
    /// A clock whose zero is now.
    pub fn start() -> Self {
        Self { start: clock_gettime(ClockId::CLOCK_MONOTONIC).unwrap_or_else(|_| TimeSpec::new(0, 0)) }
    }

    /// Time since [`AbsoluteClock::start`].
    pub fn now(&self) -> Duration {
        let now = clock_gettime(ClockId::CLOCK_MONOTONIC).unwrap_or(self.start);
        to_duration(now - self.start)
    }

    /// Sleep until `at` (time since start); returns at once if it has passed.
    pub fn sleep_until(&self, at: Duration) {
        let deadline = self.start + TimeSpec::from_duration(at);
        // EINTR (a signal) ends the sleep early; the caller's loop looks at the time again.
        let _ = clock_nanosleep(ClockId::CLOCK_MONOTONIC, ClockNanosleepFlags::TIMER_ABSTIME, &deadline);
    }
}

/// `CLOCK_MONOTONIC` now: the same clock in every process of the machine, so that one process's
/// timestamps can be compared with another's.
pub fn monotonic_now() -> Duration {
    clock_gettime(ClockId::CLOCK_MONOTONIC).map(to_duration).unwrap_or_default()
}

/// Run the calling thread under `SCHED_FIFO` at `priority` (1–99). Needs CAP_SYS_NICE or an
/// rtprio limit; returns why not where that is not allowed.
pub fn set_fifo_priority(priority: u8) -> Result<(), String> {
    use thread_priority::{
        RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
        set_thread_priority_and_policy, thread_native_id,
    };
    let value = ThreadPriorityValue::try_from(priority).map_err(|e| format!("priority {priority}: {e}"))?;
    set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| format!("SCHED_FIFO at priority {priority}: {e:?} (needs CAP_SYS_NICE or an rtprio limit)"))
}

/// Run the calling thread as background work (`SCHED_IDLE`: a CPU only when nothing else wants
/// one), so that files written beside a control loop never delay it. Needs no privilege.
pub fn run_in_background() -> Result<(), String> {
    use thread_priority::{
        NormalThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
        set_thread_priority_and_policy, thread_native_id,
    };
    // SCHED_IDLE runs at static priority 0 only.
    let zero = ThreadPriorityValue::try_from(0u8).map_err(|e| format!("priority 0: {e}"))?;
    set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(zero),
        ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Idle),
    )
    .map_err(|e| format!("SCHED_IDLE: {e:?}"))
}

/// Pin the calling thread to one CPU. Returns why not where that is not allowed.
pub fn pin_to_cpu(cpu: usize) -> Result<(), String> {
    let mut set = nix::sched::CpuSet::new();
    set.set(cpu).map_err(|e| format!("CPU {cpu}: {e}"))?;
    nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set).map_err(|e| format!("pinning to CPU {cpu}: {e}"))
}

/// Pin the calling thread and put it under `SCHED_FIFO` where asked; what is not permitted is
/// logged with the reason and the program goes on without it. Threads it starts afterwards
/// inherit both.
pub fn apply_thread_options(cpu: Option<usize>, fifo_priority: Option<u8>) {
    if let Some(cpu) = cpu
        && let Err(reason) = pin_to_cpu(cpu)
    {
        tracing::warn!("not pinned: {reason}");
    }
    if let Some(priority) = fifo_priority
        && let Err(reason) = set_fifo_priority(priority)
    {
        tracing::warn!("normal scheduling: {reason}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleeps_until_an_absolute_point_not_before_it() {
        let clock = AbsoluteClock::start();
        let target = clock.now() + Duration::from_millis(5);
        clock.sleep_until(target);
        assert!(clock.now() >= target);
    }

    #[test]
    fn a_past_deadline_returns_at_once() {
        let clock = AbsoluteClock::start();
        clock.sleep_until(Duration::ZERO);
        assert!(clock.now() < Duration::from_secs(1));
    }
}
