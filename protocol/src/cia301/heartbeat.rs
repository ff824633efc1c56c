//! Heartbeat (CiA 301 §7.2.8.3.2.2): each producer sends its NMT state every producer time
//! (object 0x1017); a consumer (object 0x1016) declares a producer lost when no heartbeat has
//! arrived within its consumer time.

use std::time::Duration;

use super::nmt::NmtState;
use super::{FunctionCode, NodeId};
use crate::error::DecodeError;
use crate::frame::Frame;

/// Object 0x1017: heartbeat producer time.
pub const PRODUCER_TIME_INDEX: u16 = 0x1017;
/// Object 0x1016: consumer heartbeat time entries (sub-indices 1..).
pub const CONSUMER_TIME_INDEX: u16 = 0x1016;

/// A heartbeat (or boot-up, state `Initialising`) message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HeartbeatFrame {
    /// The producer.
    pub node: NodeId,
    /// The state it reports.
    pub state: NmtState,
}

impl HeartbeatFrame {
    /// The frame on identifier 0x700 + node.
    pub fn encode(&self) -> Frame {
        Frame::standard(FunctionCode::Heartbeat(self.node).cob_id(), &[self.state.heartbeat_code()])
    }

    /// Decode a frame already classified as [`FunctionCode::Heartbeat`] of `node`.
    pub fn decode(node: NodeId, frame: &Frame) -> Result<Self, DecodeError> {
        DecodeError::check_len(frame.id(), "heartbeat", frame.data(), 1)?;
        Ok(Self { node, state: NmtState::from_heartbeat_code(frame.id(), frame.data()[0])? })
    }
}

/// One entry of object 0x1016: which producer to watch, and how long to wait (whole ms, 16 bit).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConsumerEntry {
    /// The node whose heartbeat is watched.
    pub producer: NodeId,
    /// Consumer time: how long without a heartbeat before it counts as lost.
    pub time_ms: u16,
}

impl ConsumerEntry {
    /// The UNSIGNED32 value of the entry: bits 16–23 node id, bits 0–15 time in ms.
    pub fn to_u32(self) -> u32 {
        (u32::from(self.producer.get()) << 16) | u32::from(self.time_ms)
    }

    /// `None` for a disabled entry (node id 0 or time 0) or a node id above 127.
    pub fn from_u32(value: u32) -> Option<Self> {
        let producer = NodeId::new(((value >> 16) & 0xFF) as u8)?;
        let time_ms = (value & 0xFFFF) as u16;
        (time_ms > 0).then_some(Self { producer, time_ms })
    }

    /// The consumer time as a duration.
    pub fn timeout(self) -> Duration {
        Duration::from_millis(u64::from(self.time_ms))
    }
}

/// A heartbeat consumer for one producer: fed with every heartbeat seen, asked whether the
/// producer has expired. Monitoring starts at the first heartbeat, as CiA 301 prescribes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HeartbeatMonitor {
    entry: ConsumerEntry,
    /// The last heartbeat's state and when the producer expires without another.
    last: Option<(NmtState, Duration)>,
    expired: bool,
}

/// What a consumer concluded at a point in time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeartbeatStatus {
    /// No heartbeat seen yet; monitoring has not started.
    Waiting,
    /// Heartbeats arrive; the last reported this state.
    Alive(NmtState),
    /// The consumer time passed without a heartbeat; `since` is when it expired.
    Expired {
        /// When the consumer time ran out.
        since: Duration,
    },
}

impl HeartbeatMonitor {
    /// A consumer for `entry`, before any heartbeat.
    pub fn new(entry: ConsumerEntry) -> Self {
        Self { entry, last: None, expired: false }
    }

    /// The node watched.
    pub fn producer(&self) -> NodeId {
        self.entry.producer
    }

    /// What is watched, and how long it may be silent.
    pub fn entry(&self) -> ConsumerEntry {
        self.entry
    }

    /// A heartbeat of the producer at `now`; others' are ignored.
    pub fn record(&mut self, heartbeat: HeartbeatFrame, now: Duration) {
        if heartbeat.node == self.entry.producer {
            self.last = Some((heartbeat.state, now + self.entry.timeout()));
            self.expired = false;
        }
    }

    /// Alive, expired, or still waiting for the first heartbeat, at `now`.
    pub fn status(&self, now: Duration) -> HeartbeatStatus {
        match self.last {
            Some((_, deadline)) if now > deadline => HeartbeatStatus::Expired { since: deadline },
            Some((state, _)) => HeartbeatStatus::Alive(state),
            None => HeartbeatStatus::Waiting,
        }
    }

    /// `true` exactly once per loss: at the first check after the consumer time passed.
    /// (Called every control cycle for every monitored node: one compare once alive.)
    #[inline]
    pub fn poll_expiry(&mut self, now: Duration) -> bool {
        let newly = !self.expired && self.last.is_some_and(|(_, deadline)| now > deadline);
        if newly {
            self.expired = true;
        }
        newly
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NODE: NodeId = NodeId::from_const(2);

    #[test]
    fn boot_up_is_state_zero_and_operational_is_five() {
        let boot = HeartbeatFrame { node: NODE, state: NmtState::Initialising };
        assert_eq!(boot.encode().to_string(), "702#00");
        let op = HeartbeatFrame { node: NODE, state: NmtState::Operational };
        assert_eq!(op.encode().to_string(), "702#05");
        assert_eq!(HeartbeatFrame::decode(NODE, &op.encode()), Ok(op));
    }

    #[test]
    fn consumer_entry_packs_node_and_time() {
        let entry = ConsumerEntry { producer: NODE, time_ms: 150 };
        assert_eq!(entry.to_u32(), 0x0002_0096);
        assert_eq!(ConsumerEntry::from_u32(0x0002_0096), Some(entry));
        assert_eq!(ConsumerEntry::from_u32(0x0002_0000), None);
    }

    #[test]
    fn monitor_expires_after_consumer_time_once() {
        let mut monitor = HeartbeatMonitor::new(ConsumerEntry { producer: NODE, time_ms: 100 });
        let ms = Duration::from_millis;
        assert_eq!(monitor.status(ms(500)), HeartbeatStatus::Waiting);
        monitor.record(HeartbeatFrame { node: NODE, state: NmtState::Operational }, ms(0));
        assert!(!monitor.poll_expiry(ms(100)));
        assert!(monitor.poll_expiry(ms(101)));
        assert!(!monitor.poll_expiry(ms(150)));
        assert_eq!(monitor.status(ms(150)), HeartbeatStatus::Expired { since: ms(100) });
        monitor.record(HeartbeatFrame { node: NODE, state: NmtState::Operational }, ms(160));
        assert_eq!(monitor.status(ms(170)), HeartbeatStatus::Alive(NmtState::Operational));
    }

    #[test]
    fn unknown_state_code_is_rejected() {
        let frame = Frame::standard(0x702, &[0x33]);
        assert!(HeartbeatFrame::decode(NODE, &frame).is_err());
    }
}
