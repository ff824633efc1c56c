//! The robot bus's faults (`frame_loss`, `frame_delay`, `frame_duplication`, `frame_reorder`,
//! `frame_corruption`, `bus_off`, `babbling_idiot`, `foreign_frames`, `random_frames`), applied by the lockstep runner between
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
    /// Frames of `foreign_frames` and `random_frames` events put on the bus.
    #[serde(default)]
    pub injected: u64,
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
            injected: self.injected + other.injected,
        }
    }
}

/// The faults of one bus. Each frame carries its origin `O` through (who sent it: a held-back
/// frame must still reach only the others), and the injected frames an origin of their own.
#[derive(Debug)]
pub struct BusFaults<O = ()> {
    faults: Vec<Fault>,
    noise: NoiseSource,
    /// Frames held back, with when they go on the bus.
    delayed: VecDeque<(Duration, Frame, O)>,
    /// A frame held back to go out after the next one (reordering).
    held: Option<(Frame, O)>,
    /// Per event: whether a once-only `foreign_frames` event has sent its frame.
    sent: Vec<bool>,
    pub counts: BusFaultCounts,
}

/// The node a CANopen frame comes from: the low 7 bits of its COB-ID for node-addressed
/// function codes (EMCY, PDOs, SDO responses, heartbeat); none for NMT and SYNC.
fn sender_node(frame: &Frame) -> Option<u8> {
    let CanId::Standard(id) = frame.id() else { return None };
    let node = (id & 0x7F) as u8;
    (id >= 0x81 && node != 0).then_some(node)
}

impl<O: Copy> BusFaults<O> {
    /// `None` when the timeline has no bus events.
    pub fn new(faults: &[Fault], seed: u64) -> Option<Self> {
        let faults: Vec<Fault> = faults.iter().copied().filter(|f| f.kind.is_bus()).collect();
        (!faults.is_empty()).then(|| Self {
            noise: NoiseSource::new(seed, BUS_FAULT_STREAM),
            delayed: VecDeque::new(),
            held: None,
            sent: vec![false; faults.len()],
            faults,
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
    pub fn pass(&mut self, frame: Frame, origin: O, now: Duration, out: &mut Vec<(Frame, O)>) {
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
            self.delayed.push_back((now + Duration::from_secs_f64(delay_s), frame, origin));
            return;
        }
        if self.held.is_none() && self.draw(self.rate(FaultKind::FrameReorder, t_s)) {
            self.counts.reordered += 1;
            self.held = Some((frame, origin));
            return;
        }
        out.push((frame, origin));
        if let Some(held) = self.held.take() {
            out.push(held);
        }
        if self.draw(self.rate(FaultKind::FrameDuplication, t_s)) {
            self.counts.duplicated += 1;
            out.push((frame, origin));
        }
    }

    /// Frames whose delay is over, a held frame no later one released, and the babbling and
    /// foreign nodes' frames (as from `injector`), due at `now` (called once per control cycle).
    pub fn due(&mut self, now: Duration, injector: O, out: &mut Vec<(Frame, O)>) {
        self.released(now, out);
        self.babble(now, injector, out);
    }

    /// When the next held-back frame is due (`now` for a reordered one); none when none is held.
    pub fn next_due(&self, now: Duration) -> Option<Duration> {
        if self.held.is_some() {
            return Some(now);
        }
        self.delayed.front().map(|(at, ..)| *at)
    }

    /// Frames whose delay is over and a held frame no later one released.
    pub fn released(&mut self, now: Duration, out: &mut Vec<(Frame, O)>) {
        while self.delayed.front().is_some_and(|(at, ..)| *at <= now) {
            out.extend(self.delayed.pop_front().map(|(_, frame, origin)| (frame, origin)));
        }
        out.extend(self.held.take());
    }

    /// One control cycle's frames of the babbling node, if it babbles at `now`.
    pub fn babble(&mut self, now: Duration, injector: O, out: &mut Vec<(Frame, O)>) {
        let t_s = now.as_secs_f64();
        for fault in self.faults.iter().filter(|f| f.kind == FaultKind::BabblingIdiot && f.active(t_s)) {
            let Some(id) = fault.id.and_then(|id| CanId::standard(id).ok()) else { continue };
            let Ok(frame) = Frame::new(id, &[0xFF; 8]) else { continue };
            let count = fault.frames_per_cycle.unwrap_or(1);
            out.extend(std::iter::repeat_n((frame, injector), count as usize));
            self.counts.babbled += u64::from(count);
        }
        self.inject(t_s, injector, out);
    }

    /// Another node's frames: `foreign_frames` (once at its start, or every cycle) and
    /// `random_frames` (drawn from the seed: any identifier, length and data).
    fn inject(&mut self, t_s: f64, injector: O, out: &mut Vec<(Frame, O)>) {
        for (i, fault) in self.faults.iter().enumerate() {
            if !fault.active(t_s) {
                continue;
            }
            match (fault.kind, fault.frame, fault.frames_per_cycle) {
                (FaultKind::ForeignFrames, Some(frame), Some(count)) => {
                    out.extend(std::iter::repeat_n((frame.0, injector), count as usize));
                    self.counts.injected += u64::from(count);
                }
                (FaultKind::ForeignFrames, Some(frame), None) if !self.sent[i] => {
                    self.sent[i] = true;
                    out.push((frame.0, injector));
                    self.counts.injected += 1;
                }
                (FaultKind::RandomFrames, _, Some(count)) => {
                    for _ in 0..count {
                        let mut bytes = [0u8; 8];
                        for byte in &mut bytes {
                            *byte = (self.noise.uniform() * 256.0) as u8;
                        }
                        let id = (self.noise.uniform() * 2048.0) as u16;
                        let len = (self.noise.uniform() * 9.0) as usize;
                        let frame = CanId::standard(id.min(0x7FF)).and_then(|id| Frame::new(id, &bytes[..len.min(8)]));
                        out.extend(frame.ok().map(|frame| (frame, injector)));
                        self.counts.injected += 1;
                    }
                }
                _ => {}
            }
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

    fn pass_many(faults: &mut BusFaults<()>, at_s: f64, n: usize) -> usize {
        let mut out = Vec::new();
        for _ in 0..n {
            faults.pass(heartbeat(0x10), (), Duration::from_secs_f64(at_s), &mut out);
        }
        out.len()
    }

    #[test]
    fn frames_are_lost_at_about_the_rate_and_only_while_the_event_is_active() {
        let mut faults = BusFaults::<()>::new(&[Fault { rate: Some(0.25), ..fault(FaultKind::FrameLoss) }], 1).unwrap();
        assert_eq!(pass_many(&mut faults, 0.5, 1000), 1000);
        let passed = pass_many(&mut faults, 1.5, 10_000);
        assert!((7200..7800).contains(&passed), "{passed} of 10 000 passed");
        assert_eq!(faults.counts.lost as usize, 10_000 - passed);
    }

    #[test]
    fn a_node_off_the_bus_sends_nothing_while_others_still_do() {
        let mut faults = BusFaults::<()>::new(&[Fault { node: Some(0x10), ..fault(FaultKind::BusOff) }], 1).unwrap();
        let mut out = Vec::new();
        faults.pass(heartbeat(0x10), (), Duration::from_millis(1500), &mut out);
        faults.pass(heartbeat(0x11), (), Duration::from_millis(1500), &mut out);
        assert_eq!(out, [(heartbeat(0x11), ())]);
    }

    #[test]
    fn a_delayed_frame_comes_out_when_its_delay_is_over() {
        let mut faults =
            BusFaults::<()>::new(&[Fault { delay_s: Some(0.005), ..fault(FaultKind::FrameDelay) }], 1).unwrap();
        let mut out = Vec::new();
        faults.pass(heartbeat(1), (), Duration::from_millis(1000), &mut out);
        faults.due(Duration::from_millis(1004), (), &mut out);
        assert!(out.is_empty());
        faults.due(Duration::from_millis(1005), (), &mut out);
        assert_eq!(out, [(heartbeat(1), ())]);
    }

    #[test]
    fn a_foreign_frame_is_sent_once_without_a_rate_and_every_cycle_with_one() {
        let text = "kind = \"foreign_frames\"\nstart_s = 1.0\nframe = \"000#8000\"\n";
        let once: Fault = toml::from_str(text).unwrap();
        let storm = Fault {
            frame: Some(toml::from_str::<Fault>(&text.replace("000#8000", "080#")).unwrap().frame.unwrap()),
            frames_per_cycle: Some(3),
            ..once
        };
        let mut faults = BusFaults::<()>::new(&[once, storm], 1).unwrap();
        let mut out = Vec::new();
        faults.due(Duration::from_millis(999), (), &mut out);
        assert!(out.is_empty());
        for ms in [1000, 1001] {
            faults.due(Duration::from_millis(ms), (), &mut out);
        }
        let sent: Vec<String> = out.iter().map(|(frame, ())| frame.to_string()).collect();
        assert_eq!(sent, ["000#8000", "080#", "080#", "080#", "080#", "080#", "080#"]);
        assert_eq!(faults.counts.injected, 7);
        let bad = toml::from_str::<Fault>(&text.replace("000#8000", "000#8")).unwrap_err().to_string();
        assert!(bad.contains("even number of hex digits"), "{bad}");
    }

    #[test]
    fn random_frames_are_drawn_from_the_seed() {
        let flood: Fault = toml::from_str("kind = \"random_frames\"\nstart_s = 0.0\nframes_per_cycle = 50\n").unwrap();
        let draw = |seed| {
            let mut faults = BusFaults::<()>::new(&[flood], seed).unwrap();
            let mut out = Vec::new();
            faults.due(Duration::from_millis(1), (), &mut out);
            out.into_iter().map(|(frame, ())| frame).collect::<Vec<_>>()
        };
        let frames = draw(7);
        assert_eq!(frames.len(), 50);
        assert_eq!(frames, draw(7));
        assert_ne!(frames, draw(8));
        let lengths: std::collections::BTreeSet<u8> = frames.iter().map(Frame::dlc).collect();
        assert!(lengths.len() > 4, "{lengths:?}");
    }

    #[test]
    fn the_babbling_idiot_floods_its_identifier_every_cycle() {
        let babble = Fault { id: Some(0x001), frames_per_cycle: Some(5), ..fault(FaultKind::BabblingIdiot) };
        let mut faults = BusFaults::<()>::new(&[babble], 1).unwrap();
        let mut out = Vec::new();
        faults.due(Duration::from_millis(1500), (), &mut out);
        assert_eq!(out.len(), 5);
        assert!(out.iter().all(|(f, ())| f.id() == CanId::standard(1).unwrap()));
    }
}
