//! A broadcast CAN bus in memory: deterministic, allocation-free per frame once warmed up.

use std::collections::VecDeque;
use std::time::Duration;

use cmor_protocol::Frame;

/// A node's attachment to a [`MemoryBus`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct EndpointId(usize);

/// A frame with the bus time it was carried at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TimestampedFrame {
    pub at: Duration,
    pub frame: Frame,
    /// Who put it on the bus.
    pub sender: EndpointId,
}

/// A broadcast bus: each endpoint receives every frame the others send, in bus order.
/// Frames are also counted so a run can report bus traffic.
#[derive(Debug, Default)]
pub struct MemoryBus {
    inboxes: Vec<VecDeque<TimestampedFrame>>,
    frames_carried: u64,
    payload_bytes_carried: u64,
}

impl MemoryBus {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn attach(&mut self) -> EndpointId {
        self.inboxes.push(VecDeque::new());
        EndpointId(self.inboxes.len() - 1)
    }

    /// Put a frame on the bus at time `at`; every other endpoint will receive it.
    pub fn send(&mut self, sender: EndpointId, at: Duration, frame: Frame) {
        let carried = TimestampedFrame { at, frame, sender };
        for (index, inbox) in self.inboxes.iter_mut().enumerate() {
            if index != sender.0 {
                inbox.push_back(carried);
            }
        }
        self.frames_carried += 1;
        self.payload_bytes_carried += u64::from(frame.dlc());
    }

    /// The next frame for `endpoint`, oldest first.
    pub fn receive(&mut self, endpoint: EndpointId) -> Option<TimestampedFrame> {
        self.inboxes.get_mut(endpoint.0)?.pop_front()
    }

    /// Whether any endpoint still has frames to receive.
    pub fn is_idle(&self) -> bool {
        self.inboxes.iter().all(VecDeque::is_empty)
    }

    pub fn frames_carried(&self) -> u64 {
        self.frames_carried
    }

    pub fn payload_bytes_carried(&self) -> u64 {
        self.payload_bytes_carried
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmor_protocol::CanId;

    fn frame(id: u16) -> Frame {
        Frame::new(CanId::Standard(id), &[id as u8]).unwrap()
    }

    #[test]
    fn every_endpoint_but_the_sender_receives_in_bus_order() {
        let mut bus = MemoryBus::new();
        let a = bus.attach();
        let b = bus.attach();
        let tap = bus.attach();
        bus.send(a, Duration::ZERO, frame(0x80));
        bus.send(b, Duration::from_millis(1), frame(0x181));
        assert_eq!(bus.receive(a).map(|f| f.frame), Some(frame(0x181)));
        assert_eq!(bus.receive(a), None);
        assert_eq!(bus.receive(b).map(|f| f.frame), Some(frame(0x80)));
        let seen: Vec<_> = std::iter::from_fn(|| bus.receive(tap)).map(|f| (f.at, f.frame)).collect();
        assert_eq!(seen, [(Duration::ZERO, frame(0x80)), (Duration::from_millis(1), frame(0x181))]);
        assert!(bus.is_idle());
        assert_eq!(bus.frames_carried(), 2);
    }
}
