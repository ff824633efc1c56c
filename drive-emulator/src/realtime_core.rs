//! The emulator core as a real-time driver runs it ([`cmor_realtime::PeriodicCore`]): bus 0 is
//! the robot bus, bus 1 the test bus. The `drive-emulator` program and the harness's real-time
//! runner both drive it.

use std::time::Duration;

use cmor_bus::BusKind;
use cmor_protocol::Frame;
use cmor_realtime::{Percentiles, PeriodicCore, RejectionLog};

use crate::{Emulator, LatencyStats};

/// The emulator, and the log of the frames it could not use.
#[derive(Debug)]
pub struct EmulatorCore(pub Emulator, pub RejectionLog);

impl EmulatorCore {
    /// `emulator`, nothing rejected yet.
    pub fn new(emulator: Emulator) -> Self {
        Self(emulator, RejectionLog::default())
    }
}

impl PeriodicCore for EmulatorCore {
    fn tick(&mut self, now: Duration) {
        self.0.tick(now);
    }

    fn handle(&mut self, bus: usize, frame: &Frame, now: Duration) {
        let kind = if bus == 1 { BusKind::Test } else { BusKind::Robot };
        if let Err(error) = self.0.handle(kind, frame, now) {
            self.1.reject(now, &error);
        }
    }

    fn poll_transmit(&mut self) -> Option<(usize, Frame)> {
        self.0.poll_transmit().map(|out| (usize::from(out.bus == BusKind::Test), out.frame))
    }
}

impl LatencyStats {
    /// As percentiles (bin edges of 10 µs), as the timing figures give them.
    pub fn percentiles(&self) -> Percentiles {
        let us = |q: f64| self.quantile(q).map_or(f64::NAN, |d| d.as_secs_f64() * 1e6);
        Percentiles { p50_us: us(0.5), p99_us: us(0.99), p999_us: us(0.999), max_us: self.max.as_secs_f64() * 1e6 }
    }
}
