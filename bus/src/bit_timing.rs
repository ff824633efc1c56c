//! How long frames take on a real CAN bus, and what a cycle's traffic costs it: frame length
//! with worst-case bit stuffing, arbitration by identifier, bus load.
//!
//! A classic data frame with an 11-bit identifier and n data bytes is 44 + 8n bits from SOF to
//! EOF (ISO 11898-1, §10.4) plus a 3-bit intermission; stuffing inserts a bit after every five
//! equal ones in the 34 + 8n bits from SOF to the CRC, at worst ⌊(33 + 8n)/4⌋ of them: in all
//! 55 + 10n bits. With a 29-bit identifier: 64 + 8n + 3 bits, 54 + 8n stuffable, 80 + 10n in all.
//! vcan carries any load instantly; this model says what a real bus at the configured bitrate
//! would have done with the same frames.

use std::time::Duration;

use cmor_protocol::{CanId, Frame};

/// Worst-case bits a frame occupies on the bus, intermission included.
#[inline]
pub fn worst_case_bits(frame: &Frame) -> u32 {
    let n = frame.data().len() as u32;
    match frame.id() {
        CanId::Standard(_) => 47 + 8 * n + (33 + 8 * n) / 4,
        CanId::Extended(_) => 67 + 8 * n + (53 + 8 * n) / 4,
    }
}

/// The arbitration priority of an identifier as one number: lower wins. The 11 base bits decide
/// first; on equal base bits a standard frame wins over an extended one (its RTR/IDE bits are
/// dominant); then the extended frame's 18 low bits.
#[inline]
pub fn arbitration_key(id: CanId) -> u32 {
    match id {
        CanId::Standard(raw) => u32::from(raw) << 19,
        CanId::Extended(raw) => ((raw >> 18) << 19) | (1 << 18) | (raw & 0x3_FFFF),
    }
}

/// A bus of a given bitrate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BitTiming {
    /// Bits per second (CANopen: 10 kbit/s – 1 Mbit/s).
    pub bitrate_bps: u32,
}

/// One frame's passage: when it was queued and when its last bit (and intermission) ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Passage {
    /// The frame that crossed.
    pub frame: Frame,
    /// When it was queued for the bus.
    pub queued_at: Duration,
    /// When its last bit and the intermission after it ended.
    pub done_at: Duration,
}

impl BitTiming {
    /// How long `frame` occupies the bus, worst-case bit stuffing and the intermission included.
    #[inline]
    pub fn frame_time(&self, frame: &Frame) -> Duration {
        let bits = u64::from(worst_case_bits(frame));
        let bitrate = u64::from(self.bitrate_bps.max(1));
        // The standard bitrates have whole-nanosecond bits: no division per frame for them.
        let nanos = if 1_000_000_000 % bitrate == 0 {
            bits * (1_000_000_000 / bitrate)
        } else {
            bits * 1_000_000_000 / bitrate
        };
        Duration::from_nanos(nanos)
    }

    /// The order and times a real bus carries `queued` (frame, time queued) in: whenever the
    /// bus falls idle, the queued frame of highest priority goes next (no frame is preempted).
    pub fn carry(&self, queued: &[(Frame, Duration)]) -> Vec<Passage> {
        let mut pending: Vec<(Frame, Duration)> = queued.to_vec();
        let mut carried = Vec::with_capacity(pending.len());
        let mut bus_free_at = Duration::ZERO;
        while !pending.is_empty() {
            let earliest = pending.iter().map(|(_, at)| *at).min().unwrap_or_default();
            let start = bus_free_at.max(earliest);
            let (index, _) = pending
                .iter()
                .enumerate()
                .filter(|(_, (_, at))| *at <= start)
                .min_by_key(|(_, (frame, at))| (arbitration_key(frame.id()), *at))
                .unwrap_or((0, &pending[0]));
            let (frame, queued_at) = pending.swap_remove(index);
            let done_at = start + self.frame_time(&frame);
            bus_free_at = done_at;
            carried.push(Passage { frame, queued_at, done_at });
        }
        carried
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn standard(id: u16, len: usize) -> Frame {
        Frame::new(CanId::standard(id).unwrap(), &vec![0; len]).unwrap()
    }

    #[test]
    fn worst_case_lengths_are_55_plus_10n_and_80_plus_10n() {
        for n in 0..=8 {
            assert_eq!(worst_case_bits(&standard(0x123, n)), 55 + 10 * n as u32, "{n} bytes");
            let extended = Frame::new(CanId::extended(0x1234_5678).unwrap(), &vec![0; n]).unwrap();
            assert_eq!(worst_case_bits(&extended), 80 + 10 * n as u32, "{n} bytes");
        }
    }

    #[test]
    fn an_eight_byte_frame_takes_135_us_at_1_mbit() {
        let timing = BitTiming { bitrate_bps: 1_000_000 };
        assert_eq!(timing.frame_time(&standard(0x181, 8)), Duration::from_micros(135));
        assert_eq!(BitTiming { bitrate_bps: 500_000 }.frame_time(&standard(0x181, 8)), Duration::from_micros(270));
    }

    #[test]
    fn lowest_identifier_wins_arbitration_among_queued_frames() {
        let timing = BitTiming { bitrate_bps: 1_000_000 };
        let queued = [
            (standard(0x282, 6), Duration::ZERO),
            (standard(0x181, 6), Duration::ZERO),
            (standard(0x080, 0), Duration::ZERO),
        ];
        let order: Vec<u32> = timing.carry(&queued).iter().map(|p| p.frame.id().raw()).collect();
        assert_eq!(order, [0x080, 0x181, 0x282]);
    }

    #[test]
    fn a_frame_in_transmission_is_not_preempted() {
        let timing = BitTiming { bitrate_bps: 1_000_000 };
        // 0x300 starts at 0; 0x100 queued 10 µs later waits for it to finish (115 µs).
        let queued = [(standard(0x300, 6), Duration::ZERO), (standard(0x100, 6), Duration::from_micros(10))];
        let carried = timing.carry(&queued);
        assert_eq!(carried[0].frame.id().raw(), 0x300);
        assert_eq!(carried[1].done_at, Duration::from_micros(230));
    }

    #[test]
    fn standard_frame_wins_over_extended_with_the_same_base_identifier() {
        let timing = BitTiming { bitrate_bps: 1_000_000 };
        let extended = Frame::new(CanId::extended(0x181 << 18).unwrap(), &[]).unwrap();
        let carried = timing.carry(&[(extended, Duration::ZERO), (standard(0x181, 0), Duration::ZERO)]);
        assert!(!carried[0].frame.id().is_extended());
    }

    #[test]
    fn an_extended_frame_with_lower_base_bits_wins_over_a_standard_one() {
        let extended = CanId::extended((0x100 << 18) | 0x3_FFFF).unwrap();
        assert!(arbitration_key(extended) < arbitration_key(CanId::Standard(0x101)));
        assert!(arbitration_key(CanId::Standard(0x100)) < arbitration_key(extended));
    }
}
