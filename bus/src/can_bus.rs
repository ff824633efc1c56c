//! The robot bus as the lockstep runner carries it: a CAN medium (instant, or arbitrated at the
//! scenario's bitrate) inside the fault layer, inside the load accounting. The accounting sees
//! what crossed the bus, after the faults.

use std::time::Duration;

use cmor_protocol::Frame;

use crate::FrameSource;
use crate::arbitrated::ArbitratedBus;
use crate::bus_config::{BusConfig, BusModel};
use crate::faults::{BusFault, BusFaultCounts, Faulted};
use crate::instant::InstantBus;
use crate::load::{Accounted, BusLoadMetrics};
use crate::medium::{Carried, Medium};

/// How the frames cross.
#[derive(Debug)]
pub enum CanMedium {
    /// Every frame within its cycle, as vcan carries it.
    Instant(InstantBus),
    /// A frame at a time, by priority, at the bitrate (`[bus] model = "arbitrated"`, the default).
    Arbitrated(ArbitratedBus),
}

impl Medium for CanMedium {
    #[inline(always)]
    fn send(&mut self, source: FrameSource, frame: Frame, at: Duration) {
        match self {
            Self::Instant(bus) => bus.send(source, frame, at),
            Self::Arbitrated(bus) => bus.send(source, frame, at),
        }
    }

    #[inline(always)]
    fn deliver(&mut self, until: Duration) -> Option<Carried> {
        match self {
            Self::Instant(bus) => bus.deliver(until),
            Self::Arbitrated(bus) => bus.deliver(until),
        }
    }

    #[inline(always)]
    fn delivers_in_rounds(&self) -> bool {
        matches!(self, Self::Instant(_))
    }

    fn frames_carried(&self) -> u64 {
        match self {
            Self::Instant(bus) => bus.frames_carried(),
            Self::Arbitrated(bus) => bus.frames_carried(),
        }
    }
}

/// The robot bus of a lockstep run, faults and accounting included.
#[derive(Debug)]
pub struct CanBus(Accounted<Faulted<CanMedium>>);

impl CanBus {
    /// The bus `config` describes at a control period of `period`, with the timeline's bus
    /// events (seeded by `seed`).
    pub fn new(config: BusConfig, period: Duration, faults: &[BusFault], seed: u64) -> Self {
        let medium = match config.model {
            BusModel::Arbitrated => {
                CanMedium::Arbitrated(ArbitratedBus::new(config.bitrate_bps, config.tx_queue_frames))
            }
            BusModel::Instant => CanMedium::Instant(InstantBus::new()),
        };
        Self(Accounted::new(Faulted::new(medium, faults, seed), config, period))
    }

    fn medium(&self) -> &CanMedium {
        self.0.inner().inner()
    }

    /// Whether frames cross one at a time at the bitrate.
    pub fn is_arbitrated(&self) -> bool {
        matches!(self.medium(), CanMedium::Arbitrated(_))
    }

    /// What the traffic so far would cost a real bus, and what the arbitrated bus did to it.
    pub fn load(&self) -> BusLoadMetrics {
        let arbitration = match self.medium() {
            CanMedium::Arbitrated(bus) => Some(bus.metrics()),
            CanMedium::Instant(_) => None,
        };
        BusLoadMetrics { arbitration, ..self.0.metrics() }
    }

    /// What the faults did so far; `None` without bus events.
    pub fn fault_counts(&self) -> Option<BusFaultCounts> {
        self.0.inner().counts()
    }
}

impl Medium for CanBus {
    #[inline(always)]
    fn send(&mut self, source: FrameSource, frame: Frame, at: Duration) {
        self.0.send(source, frame, at);
    }

    fn advance_to(&mut self, now: Duration) {
        self.0.advance_to(now);
    }

    #[inline(always)]
    fn deliver(&mut self, until: Duration) -> Option<Carried> {
        self.0.deliver(until)
    }

    fn delivers_in_rounds(&self) -> bool {
        self.0.delivers_in_rounds()
    }

    fn end_cycle(&mut self, tracking: bool) {
        self.0.end_cycle(tracking);
    }

    fn frames_carried(&self) -> u64 {
        self.0.frames_carried()
    }
}
