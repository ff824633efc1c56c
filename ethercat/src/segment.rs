//! A segment: SubDevices in a chain. A frame passes each in turn, as on the wire, and the
//! first one marks the source address as locally administered, as a real ESC does (ethercrab
//! drops a returning frame whose source is still its own).

use crate::EthercatError;
use crate::al::AlState;
use crate::frame::{self, ETHERNET_HEADER_LEN};
use crate::registers as reg;
use crate::segment_fault::{FrameFate, FrameLossCause, Onset, SegmentFault, SegmentFaultError, SegmentFaults};
use crate::sub_device::SubDevice;

/// Frame time on a 100 Mbit/s link: 80 ns per byte, plus preamble, FCS and gap (24 bytes).
pub fn wire_time_ns(frame_len: usize) -> u64 {
    (frame_len.max(60) as u64 + 24) * 80
}

/// Forwarding delay of one ESC (port 0 in to port 1 out and back), as an ET1100 data sheet
/// gives it: about 1 µs per SubDevice and direction.
pub const FORWARDING_DELAY_NS: u64 = 1_000;

/// What became of a frame sent round the segment.
#[must_use]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Passage {
    /// It came back, answered in place.
    Returned,
    /// It did not come back (a fault on the segment); the MainDevice gets nothing.
    Lost(FrameLossCause),
}

/// The SubDevices in the order a frame meets them, and the faults on the way.
#[derive(Debug, Default)]
pub struct Segment {
    sub_devices: Vec<SubDevice>,
    frames: u64,
    faults: SegmentFaults,
}

impl Segment {
    /// A segment of `sub_devices`, in chain order. Each one's local clock started at its own
    /// moment (a few milliseconds apart), as powered-up hardware's do, so that a MainDevice's
    /// distributed-clock offsets are not all zero.
    pub fn new(mut sub_devices: Vec<SubDevice>) -> Self {
        for (k, sub_device) in sub_devices.iter_mut().enumerate() {
            sub_device.set_clock_at_zero(1_000_000_000 + k as u64 * 3_217_003);
        }
        Self { sub_devices, frames: 0, faults: SegmentFaults::default() }
    }

    /// The segment with `timeline` of faults on it, its probabilities drawn from `seed`.
    pub fn with_faults(mut self, timeline: Vec<SegmentFault>, seed: u64) -> Result<Self, SegmentFaultError> {
        self.faults = SegmentFaults::new(timeline, self.sub_devices.len(), seed)?;
        if let Some((index, position)) =
            self.faults.drive_fault_positions().find(|(_, k)| !self.sub_devices[*k].can_raise_faults())
        {
            let name = &self.sub_devices[position].sii().name;
            let reason = format!("drive_fault at position {position}: {name} is not a drive, it cannot fault");
            return Err(SegmentFaultError { index, reason });
        }
        Ok(self)
    }

    /// The segment whose SubDevices signal CoE emergencies in their mailboxes (`on`), for a
    /// MainDevice that takes them (SOEM does; ethercrab 0.7.1 panics on one), or drop them.
    pub fn with_coe_emergencies(mut self, on: bool) -> Self {
        for sub_device in &mut self.sub_devices {
            sub_device.set_coe_emergencies(on);
        }
        self
    }

    /// The SubDevices.
    pub fn sub_devices(&self) -> &[SubDevice] {
        &self.sub_devices
    }

    /// (See [`Self::sub_devices`].)
    pub fn sub_devices_mut(&mut self) -> &mut [SubDevice] {
        &mut self.sub_devices
    }

    /// The segment time of the next SYNC0 of any SubDevice.
    pub fn next_sync0_ns(&self) -> Option<u64> {
        self.sub_devices.iter().filter_map(SubDevice::next_sync0_ns).min()
    }

    /// How the SubDevices' outputs met their SYNC0 events, all of them together.
    pub fn sync0_stats(&self) -> crate::sync0_stats::Sync0Stats {
        let mut all = crate::sync0_stats::Sync0Stats::default();
        for sub_device in &self.sub_devices {
            all.merge(sub_device.sync0_stats());
        }
        all
    }

    /// Frames processed.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Passes a frame round the segment in place; a malformed frame is refused and left as it
    /// was (a real segment would drop it).
    pub fn process(&mut self, frame: &mut [u8], now_ns: u64) -> Result<Passage, EthercatError> {
        let spans = frame::datagrams(frame)?;
        frame[6] |= 0x02;
        let fate = self.apply_faults(now_ns);
        // The frame reaches SubDevice k after k forwarding delays, and comes back to its port 1
        // after passing the rest of the ring twice (out and back).
        let ring_last = fate.loop_closed_at.unwrap_or(self.sub_devices.len().saturating_sub(1)) as u64;
        for (k, sub_device) in self.sub_devices.iter_mut().enumerate().take(fate.processed_by) {
            let k = k as u64;
            let arrival = now_ns + k * FORWARDING_DELAY_NS;
            let back = arrival + 2 * ring_last.saturating_sub(k) * FORWARDING_DELAY_NS;
            sub_device.esc_mut().frame_arrives(arrival, back);
            sub_device.process(frame, &spans, arrival);
        }
        if let Some(after) = fate.corrupted_after {
            self.count_corruption(after, ring_last as usize);
        }
        debug_assert!(frame.len() > ETHERNET_HEADER_LEN);
        self.frames += 1;
        Ok(fate.lost.map_or(Passage::Returned, Passage::Lost))
    }

    /// The faults at `now_ns`: each SubDevice's misbehaviour and port 1 link, the falls to
    /// SAFEOP that start, and the fate of a frame sent now.
    fn apply_faults(&mut self, now_ns: u64) -> FrameFate {
        let n = self.sub_devices.len();
        let t_s = now_ns as f64 * 1e-9;
        if self.faults.is_empty() {
            return self.faults.frame_fate(t_s, n);
        }
        self.apply_state_faults(t_s);
        let fate = self.faults.frame_fate(t_s, n);
        for (k, sub_device) in self.sub_devices.iter_mut().enumerate() {
            sub_device.set_port1_link(fate.loop_closed_at != Some(k));
        }
        fate
    }

    fn apply_state_faults(&mut self, t_s: f64) {
        for (k, sub_device) in self.sub_devices.iter_mut().enumerate() {
            sub_device.set_misbehaviour(self.faults.misbehaviour(k, t_s));
        }
        for (position, onset) in self.faults.take_onsets(t_s) {
            let Some(sub_device) = self.sub_devices.get_mut(position) else { continue };
            match onset {
                Onset::FallToSafeOp(code) if sub_device.state() == AlState::Op => {
                    sub_device.force_error(AlState::SafeOp, code);
                }
                Onset::FallToSafeOp(_) => {}
                Onset::DriveFault(error_code) => {
                    sub_device.raise_fault(error_code);
                }
            }
        }
    }

    /// A frame corrupted behind SubDevice `after`: the next one counts an invalid frame on
    /// port 0, the rest of the ring a forwarded error on port 0, and on the way back the ones
    /// before it a forwarded error on port 1 (ETG.1000.4 registers 0x0300–0x030B).
    fn count_corruption(&mut self, after: usize, ring_last: usize) {
        for (k, sub_device) in self.sub_devices.iter_mut().enumerate().take(ring_last + 1) {
            let register = match k {
                k if k <= after => reg::FORWARDED_RX_ERROR_COUNTERS + 1,
                k if k == after + 1 => reg::RX_ERROR_COUNTERS,
                _ => reg::FORWARDED_RX_ERROR_COUNTERS,
            };
            sub_device.esc_mut().count_error(register);
        }
    }

    /// The time a frame of `frame_len` bytes spends on the segment: out and back on the wire
    /// and through every SubDevice.
    pub fn round_trip_ns(&self, frame_len: usize) -> u64 {
        wire_time_ns(frame_len) + 2 * FORWARDING_DELAY_NS * self.sub_devices.len() as u64
    }

    /// Advances every SubDevice's time without a frame.
    pub fn tick(&mut self, now_ns: u64) {
        if !self.faults.is_empty() {
            self.apply_state_faults(now_ns as f64 * 1e-9);
        }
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
        assert_eq!(segment.process(&mut frame, 0).unwrap(), Passage::Returned);
        let spans = datagrams(&frame).unwrap();
        assert_eq!(working_counter(&frame, &spans[0]), 1);
        assert_eq!(working_counter(&frame, &spans[1]), 1);
        assert_eq!(segment.sub_devices()[2].esc().register16(crate::registers::STATION_ADDRESS), 0x1003);
        assert_eq!(segment.sub_devices()[1].esc().register16(crate::registers::STATION_ADDRESS), 0);
        // The position word comes back counted up by every SubDevice.
        assert_eq!(spans[0].header.adp(), 0xFFFEu16.wrapping_add(9));
        assert_eq!(frame[6], 0x12, "source marked locally administered");
    }

    fn read(segment: &mut Segment, now_ns: u64, station: u16, register: u16, len: usize) -> Vec<u8> {
        let mut frame = build([0x10; 6], &[(0x04, 0, u32::from(station) | u32::from(register) << 16, &vec![0; len])]);
        assert_eq!(segment.process(&mut frame, now_ns).unwrap(), Passage::Returned);
        let span = datagrams(&frame).unwrap()[0];
        frame[span.data()].to_vec()
    }

    fn u32_at(bytes: &[u8], at: usize) -> u32 {
        u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap())
    }

    #[test]
    fn a_receive_time_latch_records_when_the_frame_passed_each_port() {
        let mut segment = Segment::new(robot_sub_devices());
        for position in 0..9u16 {
            let adp = 0u16.wrapping_sub(position);
            let mut frame =
                build([0x10; 6], &[(0x02, 0, u32::from(adp) | 0x0010 << 16, &(0x1001 + position).to_le_bytes())]);
            assert_eq!(segment.process(&mut frame, 0).unwrap(), Passage::Returned);
        }
        let mut latch = build([0x10; 6], &[(0x08, 0, 0x0900 << 16, &[0; 4])]);
        assert_eq!(segment.process(&mut latch, 5_000_000).unwrap(), Passage::Returned);
        let first = read(&mut segment, 6_000_000, 0x1001, 0x0900, 16);
        let last = read(&mut segment, 6_000_000, 0x1009, 0x0900, 16);
        // Port 1 of the first SubDevice sees the frame back after it crossed the eight others
        // twice; each local clock runs from its own power-up.
        assert_eq!(u32_at(&first, 4) - u32_at(&first, 0), 2 * 8 * FORWARDING_DELAY_NS as u32);
        let first_local = segment.sub_devices()[0].esc().local_time_ns(5_000_000);
        assert_eq!(u64::from(u32_at(&first, 0)), first_local & 0xFFFF_FFFF);
        let ecat = read(&mut segment, 6_000_000, 0x1009, 0x0918, 8);
        let last_local = segment.sub_devices()[8].esc().local_time_ns(5_000_000 + 8 * FORWARDING_DELAY_NS);
        assert_eq!(u64::from_le_bytes(ecat.try_into().unwrap()), last_local);
        assert_eq!(u32_at(&last, 0), last_local as u32);
    }

    #[test]
    fn the_system_time_is_the_local_clock_plus_the_offset_written() {
        let mut segment = Segment::new(robot_sub_devices());
        let mut frame = build([0x10; 6], &[(0x02, 0, 0x0010 << 16, &0x1001u16.to_le_bytes())]);
        assert_eq!(segment.process(&mut frame, 0).unwrap(), Passage::Returned);
        let local = segment.sub_devices()[0].esc().local_time_ns(7_000);
        let offset = 1_000_000u64.wrapping_sub(local);
        let mut frame = build([0x10; 6], &[(0x05, 0, 0x1001 | 0x0920 << 16, &offset.to_le_bytes())]);
        assert_eq!(segment.process(&mut frame, 0).unwrap(), Passage::Returned);
        let time = read(&mut segment, 7_000, 0x1001, 0x0910, 8);
        assert_eq!(u64::from_le_bytes(time.try_into().unwrap()), 1_000_000);
    }

    fn broadcast_read(segment: &mut Segment, now_ns: u64) -> (Passage, u16) {
        let mut frame = build([0x10; 6], &[(0x07, 0, 0, &[0, 0])]);
        let passage = segment.process(&mut frame, now_ns).unwrap();
        let span = datagrams(&frame).unwrap()[0];
        (passage, working_counter(&frame, &span))
    }

    fn faulty(kind: crate::segment_fault::SegmentFaultKind) -> Segment {
        let fault = SegmentFault { start_s: 1.0, end_s: Some(2.0), kind };
        Segment::new(robot_sub_devices()).with_faults(vec![fault], 0).unwrap()
    }

    #[test]
    fn a_cable_break_returns_frames_from_the_sub_device_before_it_with_its_loop_closed() {
        use crate::segment_fault::SegmentFaultKind::CableBreak;
        let mut segment = faulty(CableBreak { after: 3 });
        assert_eq!(broadcast_read(&mut segment, 500_000_000), (Passage::Returned, 9));
        assert_eq!(broadcast_read(&mut segment, 1_500_000_000), (Passage::Returned, 4));
        let dl_status = |segment: &Segment, k: usize| segment.sub_devices()[k].esc().register16(reg::DL_STATUS);
        // Port 1: no link, loop closed (b5 clear, b10 set).
        assert_eq!(dl_status(&segment, 3) & 0x0420, 0x0400);
        assert_eq!(dl_status(&segment, 2) & 0x0420, 0x0020);
        assert_eq!(broadcast_read(&mut segment, 2_000_000_000), (Passage::Returned, 9), "repaired");
        assert_eq!(dl_status(&segment, 3) & 0x0420, 0x0020);
    }

    #[test]
    fn a_corrupted_frame_is_lost_counted_where_it_was_seen_and_acted_on_only_before() {
        use crate::segment_fault::SegmentFaultKind::FrameCorruption;
        let mut segment = faulty(FrameCorruption { after: 4, probability: 1.0 });
        // BWR of the event mask (0x0200): a write every SubDevice takes when the frame is good.
        let mut frame = build([0x10; 6], &[(0x08, 0, 0x0200 << 16, &[0xAB, 0x00])]);
        assert_eq!(segment.process(&mut frame, 1_500_000_000).unwrap(), Passage::Lost(FrameLossCause::Corrupted));
        let esc = |k: usize| segment.sub_devices()[k].esc();
        let mask: Vec<u16> = (0..9).map(|k| esc(k).register16(0x0200)).collect();
        assert_eq!(mask, [0xAB, 0xAB, 0xAB, 0xAB, 0xAB, 0, 0, 0, 0]);
        let counters = |k: usize| {
            let memory = esc(k).memory();
            (memory[0x0300], memory[0x0308], memory[0x0309])
        };
        assert_eq!(counters(4), (0, 0, 1), "forwarded error on port 1, on the way back");
        assert_eq!(counters(5), (1, 0, 0), "invalid frame on port 0");
        assert_eq!(counters(8), (0, 1, 0), "forwarded error on port 0");
    }

    #[test]
    fn a_lost_frame_gets_no_answer() {
        use crate::segment_fault::SegmentFaultKind::FrameLoss;
        let mut segment = faulty(FrameLoss { probability: 1.0 });
        assert_eq!(broadcast_read(&mut segment, 1_500_000_000).0, Passage::Lost(FrameLossCause::Lost));
        assert_eq!(broadcast_read(&mut segment, 2_500_000_000).0, Passage::Returned);
    }

    #[test]
    fn a_broadcast_read_counts_every_sub_device() {
        let mut segment = Segment::new(robot_sub_devices());
        let mut frame = build([0x10; 6], &[(0x07, 0, 0, &[0, 0])]);
        assert_eq!(segment.process(&mut frame, 0).unwrap(), Passage::Returned);
        let span = datagrams(&frame).unwrap()[0];
        assert_eq!(working_counter(&frame, &span), 9);
    }
}
