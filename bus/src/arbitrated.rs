//! The robot bus as a real CAN bus carries it, lockstep's default (`[bus] model = "arbitrated"`):
//! one frame at a time at the scenario's bitrate, the highest-priority queued frame next
//! whenever the bus falls idle (ISO 11898-1 §10.4 arbitration; a frame on the wire is not
//! preempted), each node's transmit queue bounded, a frame delivered when its last bit has
//! crossed. Frames that do not fit in a cycle wait for the next one; a node whose queue is full
//! loses the frame (as a SocketCAN `write` fails with ENOBUFS and a CANopen stack drops it).
//!
//! With `model = "instant"` lockstep delivers every frame within its cycle, as vcan does
//! ([`crate::InstantBus`]), and [`crate::load`] only reports what a real bus would have delayed.

use std::time::Duration;

use cmor_protocol::{CanId, Frame};
use serde::{Deserialize, Serialize};

use crate::FrameSource;
use crate::bit_timing::{BitTiming, arbitration_key};
use crate::medium::{Carried, Medium};

/// A frame waiting for the bus.
#[derive(Debug, Clone, Copy)]
struct Queued {
    key: u32,
    /// Arrival order: equal identifiers leave in the order they were queued.
    sequence: u64,
    queued_at: Duration,
    frame: Frame,
    source: FrameSource,
    /// The node's transmit queue it occupies.
    queue: usize,
}

/// What the arbitrated bus did over a run.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ArbitrationMetrics {
    /// Frames whose last bit crossed the bus.
    pub frames_carried: u64,
    /// Frames lost to a full transmit queue.
    pub frames_dropped: u64,
    /// Longest time a carried frame waited from its queueing to its last bit.
    pub max_latency_us: f64,
    /// Most frames waiting at once.
    pub max_queued: u64,
}

/// Transmit queues are kept per sending node: the controller is one node with one queue for
/// everything it sends; the emulator's and injected frames belong to the node id in the
/// identifier's low 7 bits. A queue is a FIFO, as a SocketCAN interface's is: only its oldest
/// frame takes part in arbitration, so a node's heartbeat or SDO request queued first delays its
/// own higher-priority frames queued after it.
#[derive(Debug, Clone)]
pub struct ArbitratedBus {
    timing: BitTiming,
    queue_limit: u32,
    queued: Vec<Queued>,
    /// (sender, node) of each transmit queue, and its length.
    queues: Vec<((FrameSource, u8), u32)>,
    /// The frame on the wire when the last cycle ended, and when its last bit crosses.
    in_flight: Option<Queued>,
    bus_free_at: Duration,
    sequence: u64,
    metrics: ArbitrationMetrics,
    max_latency: Duration,
    /// A frame was delivered in this batch: the next `deliver` ends it.
    batch_delivered: bool,
    /// Scratch: the sequence number of each queue's oldest frame.
    heads: Vec<u64>,
}

impl ArbitratedBus {
    /// An idle bus at `bitrate_bps` whose nodes' transmit queues hold `queue_limit` frames each.
    pub fn new(bitrate_bps: u32, queue_limit: u32) -> Self {
        Self {
            timing: BitTiming { bitrate_bps },
            queue_limit: queue_limit.max(1),
            queued: Vec::new(),
            queues: Vec::new(),
            in_flight: None,
            bus_free_at: Duration::ZERO,
            sequence: 0,
            metrics: ArbitrationMetrics::default(),
            max_latency: Duration::ZERO,
            batch_delivered: false,
            heads: Vec::new(),
        }
    }

    fn queue_of(&mut self, sender: FrameSource, frame: &Frame) -> usize {
        let node = match (sender, frame.id()) {
            (FrameSource::Controller, _) => 0,
            (_, CanId::Standard(id)) => (id & 0x7F) as u8,
            (_, CanId::Extended(id)) => (id & 0x7F) as u8,
        };
        match self.queues.iter().position(|(owner, _)| *owner == (sender, node)) {
            Some(index) => index,
            None => {
                self.queues.push(((sender, node), 0));
                self.queues.len() - 1
            }
        }
    }

    /// Queue a frame for transmission at `at`; `false` when its node's queue is full and the
    /// frame is lost.
    pub fn enqueue(&mut self, frame: Frame, source: FrameSource, at: Duration) -> bool {
        let queue = self.queue_of(source, &frame);
        if self.queues[queue].1 >= self.queue_limit {
            self.metrics.frames_dropped += 1;
            return false;
        }
        self.queues[queue].1 += 1;
        self.queued.push(Queued {
            key: arbitration_key(frame.id()),
            sequence: self.sequence,
            queued_at: at,
            frame,
            source,
            queue,
        });
        self.sequence += 1;
        self.metrics.max_queued = self.metrics.max_queued.max(self.queued.len() as u64);
        true
    }

    /// The next frame whose last bit crosses the bus no later than `end`, in the order the bus
    /// carries them; `None` when the rest do not fit before `end` (they wait; a frame already
    /// on the wire finishes first).
    pub fn next_until(&mut self, end: Duration) -> Option<Carried> {
        let frame = match self.in_flight {
            Some(on_wire) => on_wire,
            None => {
                let earliest = self.queued.iter().map(|q| q.queued_at).min()?;
                let start = self.bus_free_at.max(earliest);
                if start >= end {
                    return None;
                }
                self.heads.clear();
                self.heads.resize(self.queues.len(), u64::MAX);
                for queued in &self.queued {
                    self.heads[queued.queue] = self.heads[queued.queue].min(queued.sequence);
                }
                let heads = &self.heads;
                let (index, _) = self
                    .queued
                    .iter()
                    .enumerate()
                    .filter(|(_, q)| q.queued_at <= start && heads[q.queue] == q.sequence)
                    .min_by_key(|(_, q)| (q.key, q.sequence))?;
                let chosen = self.queued.swap_remove(index);
                self.queues[chosen.queue].1 -= 1;
                self.bus_free_at = start + self.timing.frame_time(&chosen.frame);
                self.in_flight = Some(chosen);
                chosen
            }
        };
        if self.bus_free_at > end {
            return None;
        }
        self.in_flight = None;
        let latency = self.bus_free_at.saturating_sub(frame.queued_at);
        self.max_latency = self.max_latency.max(latency);
        self.metrics.frames_carried += 1;
        Some(Carried { frame: frame.frame, source: frame.source, at: self.bus_free_at })
    }

    /// What the bus did so far.
    pub fn metrics(&self) -> ArbitrationMetrics {
        ArbitrationMetrics { max_latency_us: self.max_latency.as_secs_f64() * 1e6, ..self.metrics }
    }
}

/// Each batch is one frame: the nodes answer it at the time its last bit crossed.
impl Medium for ArbitratedBus {
    /// A full transmit queue loses the frame; the bus counts it.
    #[inline]
    fn send(&mut self, source: FrameSource, frame: Frame, at: Duration) {
        self.enqueue(frame, source, at);
    }

    fn deliver(&mut self, until: Duration) -> Option<Carried> {
        if self.batch_delivered {
            self.batch_delivered = false;
            return None;
        }
        let carried = self.next_until(until)?;
        self.batch_delivered = true;
        Some(carried)
    }

    fn delivers_in_rounds(&self) -> bool {
        false
    }

    fn frames_carried(&self) -> u64 {
        self.metrics.frames_carried
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(id: u16, len: usize) -> Frame {
        Frame::new(CanId::Standard(id), &[0; 8][..len]).unwrap()
    }

    /// Two distinct senders.
    fn endpoints() -> (FrameSource, FrameSource) {
        (FrameSource::Emulator, FrameSource::Injected)
    }

    const US: fn(u64) -> Duration = Duration::from_micros;

    fn carry_all(bus: &mut ArbitratedBus, end: Duration) -> Vec<(u32, Duration)> {
        std::iter::from_fn(|| bus.next_until(end)).map(|c| (c.frame.id().raw(), c.at)).collect()
    }

    #[test]
    fn queued_frames_cross_one_at_a_time_highest_priority_first() {
        let mut bus = ArbitratedBus::new(1_000_000, 8);
        let (a, _) = endpoints();
        for (id, len) in [(0x282, 6), (0x181, 6), (0x080, 0)] {
            assert!(bus.enqueue(frame(id, len), a, Duration::ZERO));
        }
        // SYNC 55 µs, then each 6-byte TPDO 115 µs.
        assert_eq!(carry_all(&mut bus, US(1000)), [(0x080, US(55)), (0x181, US(170)), (0x282, US(285))]);
    }

    #[test]
    fn what_does_not_fit_waits_and_a_frame_on_the_wire_is_not_preempted() {
        let mut bus = ArbitratedBus::new(1_000_000, 8);
        let (sender, _) = endpoints();
        for _ in 0..3 {
            bus.enqueue(frame(0x300, 8), sender, Duration::ZERO);
        }
        // 135 µs each: two fit in 300 µs; the third starts at 270 µs and ends at 405 µs.
        assert_eq!(carry_all(&mut bus, US(300)).len(), 2);
        // A higher-priority frame queued at 300 µs waits for the one on the wire.
        bus.enqueue(frame(0x001, 0), sender, US(300));
        assert_eq!(carry_all(&mut bus, US(1000)), [(0x300, US(405)), (0x001, US(460))]);
    }

    #[test]
    fn a_full_transmit_queue_loses_the_frame() {
        let mut bus = ArbitratedBus::new(1_000_000, 2);
        let (sender, _) = endpoints();
        let sent: Vec<bool> = (0..3).map(|_| bus.enqueue(frame(0x181, 6), sender, Duration::ZERO)).collect();
        assert_eq!(sent, [true, true, false]);
        // Another node's queue is its own.
        assert!(bus.enqueue(frame(0x182, 6), sender, Duration::ZERO));
        assert_eq!(bus.metrics().frames_dropped, 1);
        assert_eq!(carry_all(&mut bus, US(1000)).len(), 3);
        assert!((bus.metrics().max_latency_us - 345.0).abs() < 1e-9);
    }

    #[test]
    fn each_batch_is_one_frame_delivered_at_its_last_bit() {
        let mut bus = ArbitratedBus::new(1_000_000, 8);
        bus.send(FrameSource::Controller, frame(0x080, 0), Duration::ZERO);
        bus.send(FrameSource::Controller, frame(0x201, 6), Duration::ZERO);
        let sync = bus.deliver(US(1000)).unwrap();
        assert_eq!((sync.frame.id().raw(), sync.at, sync.source), (0x080, US(55), FrameSource::Controller));
        assert_eq!(bus.deliver(US(1000)), None);
        assert_eq!(bus.deliver(US(1000)).map(|c| c.at), Some(US(170)));
        assert_eq!(bus.deliver(US(1000)), None);
        assert_eq!(bus.deliver(US(1000)), None);
        assert_eq!(bus.frames_carried(), 2);
    }

    #[test]
    fn a_nodes_own_frames_leave_in_the_order_it_queued_them() {
        let mut bus = ArbitratedBus::new(1_000_000, 8);
        // The controller's heartbeat, queued before its SYNC, goes first: one FIFO per node.
        bus.enqueue(frame(0x77F, 1), FrameSource::Controller, Duration::ZERO);
        bus.enqueue(frame(0x080, 0), FrameSource::Controller, Duration::ZERO);
        // Another node's frame still wins against the controller's queue head by priority.
        bus.enqueue(frame(0x181, 6), FrameSource::Emulator, Duration::ZERO);
        assert_eq!(carry_all(&mut bus, US(1000)), [(0x181, US(115)), (0x77F, US(180)), (0x080, US(235))]);
    }

    #[test]
    fn the_controller_has_one_transmit_queue_whatever_node_it_addresses() {
        let mut bus = ArbitratedBus::new(1_000_000, 2);
        let sent: Vec<bool> =
            [0x601, 0x602, 0x603].map(|id| bus.enqueue(frame(id, 8), FrameSource::Controller, Duration::ZERO)).into();
        assert_eq!(sent, [true, true, false]);
    }

    #[test]
    fn a_high_priority_babbler_starves_everything_below_it() {
        let mut bus = ArbitratedBus::new(1_000_000, 64);
        let (node, babbler) = endpoints();
        bus.enqueue(frame(0x701, 1), node, Duration::ZERO);
        for _ in 0..20 {
            bus.enqueue(frame(0x001, 8), babbler, Duration::ZERO);
        }
        let carried = carry_all(&mut bus, US(1000));
        assert!(carried.iter().all(|(id, _)| *id == 0x001), "{carried:?}");
    }
}
