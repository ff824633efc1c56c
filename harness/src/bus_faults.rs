//! The robot bus's faults (`frame_loss`, `frame_delay`, `frame_duplication`, `frame_reorder`,
//! `frame_corruption`, `bus_off`, `babbling_idiot`), applied by the lockstep runner between
//! the two cores as a fault insertion unit would between an ECU and its plant.
//!
//! A corrupted frame is what a real bus makes of it: the receivers' CRC check fails, the frame
//! is lost and an error frame is counted (ISO 11898-1 §10.11). Randomness is seeded from the
//! scenario's seed, so a faulty run replays exactly.

use std::collections::VecDeque;
use std::time::Duration;

use cmor_drive_emulator::faults::{Fault, FaultKind};
use cmor_drive_emulator::noise::NoiseSource;
use cmor_protocol::Frame;
use cmor_protocol::frame::CanId;

/// Noise stream of the bus faults (the emulator's sensors use others).
const BUS_FAULT_STREAM: u64 = 0x100;

/// What the faults did to the traffic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct BusFaultCounts {
    pub lost: u64,
    pub corrupted: u64,
    pub duplicated: u64,
    pub delayed: u64,
    pub reordered: u64,
    pub babbled: u64,
}

impl BusFaultCounts {
    /// Both directions of a gateway together.
    pub fn plus(&self, other: &Self) -> Self {
        Self {
            lost: self.lost + other.lost,
            corrupted: self.corrupted + other.corrupted,
            duplicated: self.duplicated + other.duplicated,
            delayed: self.delayed + other.delayed,
            reordered: self.reordered + other.reordered,
            babbled: self.babbled + other.babbled,
        }
    }
}

#[derive(Debug)]
pub struct BusFaults {
    faults: Vec<Fault>,
    noise: NoiseSource,
    /// Frames held back, with when they go on the bus.
    delayed: VecDeque<(Duration, Frame)>,
    /// A frame held back to go out after the next one (reordering).
    held: Option<Frame>,
    pub counts: BusFaultCounts,
}

/// The node a CANopen frame comes from: the low 7 bits of its COB-ID for node-addressed
/// function codes (EMCY, PDOs, SDO responses, heartbeat); none for NMT and SYNC.
fn sender_node(frame: &Frame) -> Option<u8> {
    let CanId::Standard(id) = frame.id() else { return None };
    let node = (id & 0x7F) as u8;
    (id >= 0x81 && node != 0).then_some(node)
}

impl BusFaults {
    /// `None` when the timeline has no bus events.
    pub fn new(faults: &[Fault], seed: u64) -> Option<Self> {
        let faults: Vec<Fault> = faults.iter().copied().filter(|f| f.kind.is_bus()).collect();
        (!faults.is_empty()).then(|| Self {
            faults,
            noise: NoiseSource::new(seed, BUS_FAULT_STREAM),
            delayed: VecDeque::new(),
            held: None,
            counts: BusFaultCounts::default(),
        })
    }

    fn rate(&self, kind: FaultKind, t_s: f64) -> f64 {
        self.faults.iter().filter(|f| f.kind == kind && f.active(t_s)).filter_map(|f| f.rate).fold(0.0, f64::max)
    }

    fn draw(&mut self, rate: f64) -> bool {
        rate > 0.0 && self.noise.uniform() < rate
    }

    /// What goes on the bus now for a frame a core sent at `now`: nothing, the frame, or more.
    pub fn pass(&mut self, frame: Frame, now: Duration, out: &mut Vec<Frame>) {
        let t_s = now.as_secs_f64();
        let silenced =
            self.faults.iter().any(|f| f.kind == FaultKind::BusOff && f.active(t_s) && f.node == sender_node(&frame));
        if silenced {
            self.counts.lost += 1;
            return;
        }
        if self.draw(self.rate(FaultKind::FrameLoss, t_s)) {
            self.counts.lost += 1;
            return;
        }
        if self.draw(self.rate(FaultKind::FrameCorruption, t_s)) {
            self.counts.corrupted += 1;
            return;
        }
        let delay_s = self
            .faults
            .iter()
            .filter(|f| f.kind == FaultKind::FrameDelay && f.active(t_s))
            .filter_map(|f| f.delay_s)
            .fold(0.0, f64::max);
        if delay_s > 0.0 {
            self.counts.delayed += 1;
            self.delayed.push_back((now + Duration::from_secs_f64(delay_s), frame));
            return;
        }
        if self.held.is_none() && self.draw(self.rate(FaultKind::FrameReorder, t_s)) {
            self.counts.reordered += 1;
            self.held = Some(frame);
            return;
        }
        out.push(frame);
        if let Some(held) = self.held.take() {
            out.push(held);
        }
        if self.draw(self.rate(FaultKind::FrameDuplication, t_s)) {
            self.counts.duplicated += 1;
            out.push(frame);
        }
    }

    /// Frames whose delay is over, a held frame no later one released, and the babbling
    /// node's frames, due at `now` (called once per control cycle).
    pub fn due(&mut self, now: Duration, out: &mut Vec<Frame>) {
        self.released(now, out);
        self.babble(now, out);
    }

    /// When the next held-back frame is due (`now` for a reordered one); none when none is held.
    pub fn next_due(&self, now: Duration) -> Option<Duration> {
        if self.held.is_some() {
            return Some(now);
        }
        self.delayed.front().map(|(at, _)| *at)
    }

    /// Frames whose delay is over and a held frame no later one released.
    pub fn released(&mut self, now: Duration, out: &mut Vec<Frame>) {
        while self.delayed.front().is_some_and(|(at, _)| *at <= now) {
            out.extend(self.delayed.pop_front().map(|(_, frame)| frame));
        }
        out.extend(self.held.take());
    }

    /// One control cycle's frames of the babbling node, if it babbles at `now`.
    pub fn babble(&mut self, now: Duration, out: &mut Vec<Frame>) {
        let t_s = now.as_secs_f64();
        for fault in self.faults.iter().filter(|f| f.kind == FaultKind::BabblingIdiot && f.active(t_s)) {
            let Some(id) = fault.id.and_then(|id| CanId::standard(id).ok()) else { continue };
            let Ok(frame) = Frame::new(id, &[0xFF; 8]) else { continue };
            let count = fault.frames_per_cycle.unwrap_or(1);
            out.extend(std::iter::repeat_n(frame, count as usize));
            self.counts.babbled += u64::from(count);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fault(kind: FaultKind) -> Fault {
        let text = format!("kind = \"{}\"\nstart_s = 1.0\nend_s = 2.0\n", kind.name());
        toml::from_str(&text).unwrap()
    }

    fn heartbeat(node: u16) -> Frame {
        Frame::new(CanId::standard(0x700 + node).unwrap(), &[5]).unwrap()
    }

    fn pass_many(faults: &mut BusFaults, at_s: f64, n: usize) -> usize {
        let mut out = Vec::new();
        for _ in 0..n {
            faults.pass(heartbeat(0x10), Duration::from_secs_f64(at_s), &mut out);
        }
        out.len()
    }

    #[test]
    fn frames_are_lost_at_about_the_rate_and_only_while_the_event_is_active() {
        let mut faults = BusFaults::new(&[Fault { rate: Some(0.25), ..fault(FaultKind::FrameLoss) }], 1).unwrap();
        assert_eq!(pass_many(&mut faults, 0.5, 1000), 1000);
        let passed = pass_many(&mut faults, 1.5, 10_000);
        assert!((7200..7800).contains(&passed), "{passed} of 10 000 passed");
        assert_eq!(faults.counts.lost as usize, 10_000 - passed);
    }

    #[test]
    fn a_node_off_the_bus_sends_nothing_while_others_still_do() {
        let mut faults = BusFaults::new(&[Fault { node: Some(0x10), ..fault(FaultKind::BusOff) }], 1).unwrap();
        let mut out = Vec::new();
        faults.pass(heartbeat(0x10), Duration::from_millis(1500), &mut out);
        faults.pass(heartbeat(0x11), Duration::from_millis(1500), &mut out);
        assert_eq!(out, [heartbeat(0x11)]);
    }

    #[test]
    fn a_delayed_frame_comes_out_when_its_delay_is_over() {
        let mut faults = BusFaults::new(&[Fault { delay_s: Some(0.005), ..fault(FaultKind::FrameDelay) }], 1).unwrap();
        let mut out = Vec::new();
        faults.pass(heartbeat(1), Duration::from_millis(1000), &mut out);
        faults.due(Duration::from_millis(1004), &mut out);
        assert!(out.is_empty());
        faults.due(Duration::from_millis(1005), &mut out);
        assert_eq!(out, [heartbeat(1)]);
    }

    #[test]
    fn the_babbling_idiot_floods_its_identifier_every_cycle() {
        let babble = Fault { id: Some(0x001), frames_per_cycle: Some(5), ..fault(FaultKind::BabblingIdiot) };
        let mut faults = BusFaults::new(&[babble], 1).unwrap();
        let mut out = Vec::new();
        faults.due(Duration::from_millis(1500), &mut out);
        assert_eq!(out.len(), 5);
        assert!(out.iter().all(|f| f.id() == CanId::standard(1).unwrap()));
    }
}
