//! The broadcast bus as vcan carries it: every frame crosses at once, in the order sent, and
//! every node but the sender hears it. Deterministic, and allocation-free per frame once warmed
//! up.

use std::time::Duration;

use cmor_protocol::Frame;

use crate::FrameSource;
use crate::medium::{Carried, Medium};

/// Frames sent since the last delivery round wait for the next one; a round delivers them all
/// in the order sent, then ends, so that the nodes answer what they heard in the next round.
#[derive(Debug, Default)]
pub struct InstantBus {
    /// Sent since the round being delivered began.
    queued: Vec<Carried>,
    /// The round being delivered, and the next of its frames.
    round: Vec<Carried>,
    next: usize,
    /// Whether a round is being delivered (a `deliver` after sends starts one).
    delivering: bool,
    frames_carried: u64,
}

impl InstantBus {
    /// An idle bus.
    pub fn new() -> Self {
        Self::default()
    }
}

impl Medium for InstantBus {
    #[inline]
    fn send(&mut self, source: FrameSource, frame: Frame, at: Duration) {
        self.queued.push(Carried { frame, source, at });
        self.frames_carried += 1;
    }

    #[inline]
    fn deliver(&mut self, _until: Duration) -> Option<Carried> {
        if !self.delivering {
            // What was sent since the last round is this one; what is sent now, the next.
            std::mem::swap(&mut self.round, &mut self.queued);
            self.next = 0;
            self.delivering = true;
        }
        if let Some(carried) = self.round.get(self.next) {
            self.next += 1;
            return Some(*carried);
        }
        self.round.clear();
        self.delivering = false;
        None
    }

    fn delivers_in_rounds(&self) -> bool {
        true
    }

    fn frames_carried(&self) -> u64 {
        self.frames_carried
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmor_protocol::CanId;

    fn frame(id: u16) -> Frame {
        Frame::new(CanId::Standard(id), &[id as u8]).unwrap()
    }

    fn round(bus: &mut InstantBus) -> Vec<(u32, FrameSource)> {
        std::iter::from_fn(|| bus.deliver(Duration::MAX)).map(|c| (c.frame.id().raw(), c.source)).collect()
    }

    #[test]
    fn a_round_delivers_what_was_sent_before_it_in_order_and_answers_wait_for_the_next() {
        let mut bus = InstantBus::new();
        bus.send(FrameSource::Controller, frame(0x80), Duration::ZERO);
        bus.send(FrameSource::Emulator, frame(0x181), Duration::ZERO);
        let first = bus.deliver(Duration::MAX).unwrap();
        assert_eq!((first.frame, first.source), (frame(0x80), FrameSource::Controller));
        // An answer sent mid-round is not in this round.
        bus.send(FrameSource::Emulator, frame(0x281), Duration::ZERO);
        assert_eq!(round(&mut bus), [(0x181, FrameSource::Emulator)]);
        assert_eq!(round(&mut bus), [(0x281, FrameSource::Emulator)]);
        assert_eq!(round(&mut bus), []);
        assert_eq!(bus.frames_carried(), 3);
    }
}
