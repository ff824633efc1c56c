//! A broadcast CAN bus in memory: deterministic, allocation-free per frame once warmed up.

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
///
/// The bus keeps one log of the frames carried and a read position per endpoint, rather than
/// a queue per endpoint: a frame is stored once however many listen, and the log empties
/// whenever every endpoint has read it all (in lockstep, at the end of every delivery round).
#[derive(Debug, Default)]
pub struct MemoryBus {
    log: Vec<TimestampedFrame>,
    endpoints: Vec<Reader>,
    frames_carried: u64,
    payload_bytes_carried: u64,
}

#[derive(Debug, Clone, Copy, Default)]
struct Reader {
    /// Index into the log of the next frame to look at.
    next: usize,
    /// Frames from other endpoints not yet received.
    pending: usize,
}

impl MemoryBus {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn attach(&mut self) -> EndpointId {
        // A late joiner hears only what is sent from now on, as on a real bus.
        self.endpoints.push(Reader { next: self.log.len(), pending: 0 });
        EndpointId(self.endpoints.len() - 1)
    }

    /// Put a frame on the bus at time `at`; every other endpoint will receive it.
    #[inline]
    pub fn send(&mut self, sender: EndpointId, at: Duration, frame: Frame) {
        self.log.push(TimestampedFrame { at, frame, sender });
        for reader in &mut self.endpoints {
            reader.pending += 1;
        }
        if let Some(own) = self.endpoints.get_mut(sender.0) {
            own.pending -= 1;
        }
        self.frames_carried += 1;
        self.payload_bytes_carried += u64::from(frame.dlc());
    }

    /// The next frame for `endpoint`, oldest first.
    #[inline]
    pub fn receive(&mut self, endpoint: EndpointId) -> Option<TimestampedFrame> {
        let reader = self.endpoints.get_mut(endpoint.0)?;
        if reader.pending == 0 {
            reader.next = self.log.len();
            self.compact();
            return None;
        }
        while let Some(carried) = self.log.get(reader.next) {
            reader.next += 1;
            if carried.sender != endpoint {
                reader.pending -= 1;
                return Some(*carried);
            }
        }
        None
    }

    /// Once every endpoint has read the whole log, start it afresh.
    #[inline]
    fn compact(&mut self) {
        if self.endpoints.iter().all(|reader| reader.pending == 0) {
            self.log.clear();
            for reader in &mut self.endpoints {
                reader.next = 0;
            }
        }
    }

    /// Whether any endpoint still has frames to receive.
    #[inline]
    pub fn is_idle(&self) -> bool {
        self.endpoints.iter().all(|reader| reader.pending == 0)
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

    #[test]
    fn frames_sent_while_others_still_read_keep_their_order() {
        let mut bus = MemoryBus::new();
        let a = bus.attach();
        let b = bus.attach();
        bus.send(a, Duration::ZERO, frame(1));
        bus.send(a, Duration::ZERO, frame(2));
        assert_eq!(bus.receive(b).map(|f| f.frame), Some(frame(1)));
        // b answers before it has read everything; a still hears it, after nothing it missed.
        bus.send(b, Duration::ZERO, frame(3));
        assert_eq!(bus.receive(a).map(|f| f.frame), Some(frame(3)));
        assert_eq!(bus.receive(b).map(|f| f.frame), Some(frame(2)));
        assert!(bus.is_idle());
        assert_eq!(bus.receive(a), None);
        assert_eq!(bus.receive(b), None);
        bus.send(b, Duration::ZERO, frame(4));
        assert_eq!(bus.receive(a).map(|f| f.frame), Some(frame(4)));
        assert_eq!(bus.receive(b), None);
    }

    #[test]
    fn an_endpoint_attached_late_hears_only_later_frames() {
        let mut bus = MemoryBus::new();
        let a = bus.attach();
        let b = bus.attach();
        bus.send(a, Duration::ZERO, frame(1));
        let late = bus.attach();
        bus.send(a, Duration::ZERO, frame(2));
        assert_eq!(bus.receive(late).map(|f| f.frame), Some(frame(2)));
        assert_eq!(bus.receive(late), None);
        assert_eq!(bus.receive(b).map(|f| f.frame), Some(frame(1)));
    }
}
