//! SYNC (CiA 301 §7.2.5): the producer's cycle tick, optionally with a counter.

use crate::error::DecodeError;
use crate::frame::Frame;

/// Default SYNC identifier (object 0x1005).
pub const SYNC_COB_ID: u16 = 0x080;

/// A SYNC frame. With a counter (object 0x1019 > 1) it carries one byte that runs 1..=overflow.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SyncFrame {
    /// The SYNC counter, when the producer sends one (CiA 301 object 0x1019).
    pub counter: Option<u8>,
}

impl SyncFrame {
    /// The frame on identifier 0x080.
    pub fn encode(&self) -> Frame {
        match self.counter {
            None => Frame::standard(SYNC_COB_ID, &[]),
            Some(counter) => Frame::standard(SYNC_COB_ID, &[counter]),
        }
    }

    /// The SYNC in `frame`.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        match frame.data() {
            [] => Ok(Self { counter: None }),
            [counter @ 1..=240] => Ok(Self { counter: Some(*counter) }),
            [other] => Err(DecodeError::InvalidValue {
                id: frame.id(),
                what: "SYNC counter (1..=240)",
                value: u32::from(*other),
            }),
            data => Err(DecodeError::Length { id: frame.id(), what: "SYNC", expected: 1, got: data.len() }),
        }
    }
}

/// The counter sequence of a SYNC producer with overflow value `overflow` (2..=240).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SyncCounter {
    next: u8,
    overflow: u8,
}

impl SyncCounter {
    /// `None` for an overflow outside 2..=240 (CiA 301 object 0x1019).
    pub fn new(overflow: u8) -> Option<Self> {
        (2..=240).contains(&overflow).then_some(Self { next: 1, overflow })
    }

    /// The next counter value (1 up to the overflow value, then 1 again).
    pub fn advance(&mut self) -> u8 {
        let value = self.next;
        self.next = if value >= self.overflow { 1 } else { value + 1 };
        value
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sync_with_and_without_counter_round_trips() {
        for sync in [SyncFrame { counter: None }, SyncFrame { counter: Some(7) }] {
            assert_eq!(SyncFrame::decode(&sync.encode()), Ok(sync));
        }
    }

    #[test]
    fn counter_wraps_at_overflow() {
        let mut counter = SyncCounter::new(3).unwrap();
        let values: Vec<u8> = (0..7).map(|_| counter.advance()).collect();
        assert_eq!(values, [1, 2, 3, 1, 2, 3, 1]);
        assert!(SyncCounter::new(241).is_none());
    }

    #[test]
    fn counter_zero_or_long_sync_is_rejected() {
        assert!(SyncFrame::decode(&Frame::standard(SYNC_COB_ID, &[0])).is_err());
        assert!(SyncFrame::decode(&Frame::standard(SYNC_COB_ID, &[1, 2])).is_err());
    }
}
