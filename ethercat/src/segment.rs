//! A segment: SubDevices in a chain. A frame passes each in turn, as on the wire, and the
//! first one marks the source address as locally administered, as a real ESC does (ethercrab
//! drops a returning frame whose source is still its own).

use crate::EthercatError;
use crate::frame::{self, ETHERNET_HEADER_LEN};
use crate::sub_device::SubDevice;

/// Frame time on a 100 Mbit/s link: 80 ns per byte, plus preamble, FCS and gap (24 bytes).
pub fn wire_time_ns(frame_len: usize) -> u64 {
    (frame_len.max(60) as u64 + 24) * 80
}

/// Forwarding delay of one ESC (port 0 in to port 1 out and back), as an ET1100 data sheet
/// gives it: about 1 µs per SubDevice and direction.
pub const FORWARDING_DELAY_NS: u64 = 1_000;

/// The SubDevices in the order a frame meets them.
#[derive(Debug, Default)]
pub struct Segment {
    sub_devices: Vec<SubDevice>,
    frames: u64,
}

impl Segment {
    /// A segment of `sub_devices`, in chain order.
    pub fn new(sub_devices: Vec<SubDevice>) -> Self {
        Self { sub_devices, frames: 0 }
    }

    /// The SubDevices.
    pub fn sub_devices(&self) -> &[SubDevice] {
        &self.sub_devices
    }

    /// (See [`Self::sub_devices`].)
    pub fn sub_devices_mut(&mut self) -> &mut [SubDevice] {
        &mut self.sub_devices
    }

    /// Frames processed.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Passes a frame round the segment in place; a malformed frame is refused and left as it
    /// was (a real segment would drop it).
    pub fn process(&mut self, frame: &mut [u8], now_ns: u64) -> Result<(), EthercatError> {
        let spans = frame::datagrams(frame)?;
        frame[6] |= 0x02;
        for sub_device in &mut self.sub_devices {
            sub_device.process(frame, &spans, now_ns);
        }
        debug_assert!(frame.len() > ETHERNET_HEADER_LEN);
        self.frames += 1;
        Ok(())
    }

    /// The time a frame of `frame_len` bytes spends on the segment: out and back on the wire
    /// and through every SubDevice.
    pub fn round_trip_ns(&self, frame_len: usize) -> u64 {
        wire_time_ns(frame_len) + 2 * FORWARDING_DELAY_NS * self.sub_devices.len() as u64
    }

    /// Advances every SubDevice's time without a frame.
    pub fn tick(&mut self, now_ns: u64) {
        for sub_device in &mut self.sub_devices {
            sub_device.tick(now_ns);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{build, datagrams, working_counter};
    use crate::robot::robot_sub_devices;

    #[test]
    fn position_addressing_reaches_the_sub_device_at_that_position_in_the_chain() {
        let mut segment = Segment::new(robot_sub_devices());
        // APWR station address 0x1003 to position 2 (ADP = −2), then read it back by FPRD.
        let mut frame = build([0x10; 6], &[(0x02, 0, 0x0010_FFFE, &[0x03, 0x10]), (0x04, 1, 0x0010_1003, &[0, 0])]);
        segment.process(&mut frame, 0).unwrap();
        let spans = datagrams(&frame).unwrap();
        assert_eq!(working_counter(&frame, &spans[0]), 1);
        assert_eq!(working_counter(&frame, &spans[1]), 1);
        assert_eq!(segment.sub_devices()[2].esc().register16(crate::registers::STATION_ADDRESS), 0x1003);
        assert_eq!(segment.sub_devices()[1].esc().register16(crate::registers::STATION_ADDRESS), 0);
        // The position word comes back counted up by every SubDevice.
        assert_eq!(spans[0].header.adp(), 0xFFFEu16.wrapping_add(9));
        assert_eq!(frame[6], 0x12, "source marked locally administered");
    }

    #[test]
    fn a_broadcast_read_counts_every_sub_device() {
        let mut segment = Segment::new(robot_sub_devices());
        let mut frame = build([0x10; 6], &[(0x07, 0, 0, &[0, 0])]);
        segment.process(&mut frame, 0).unwrap();
        let span = datagrams(&frame).unwrap()[0];
        assert_eq!(working_counter(&frame, &span), 9);
    }
}
