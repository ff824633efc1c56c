//! The robot bus's faults (`frame_loss`, `frame_delay`, `frame_duplication`, `frame_reorder`,
//! `frame_corruption`, `bus_off`, `babbling_idiot`, `foreign_frames`, `random_frames`): a
//! layer ([`Faulted`]) a medium is wrapped in between the two cores, as a fault insertion unit
//! sits between an ECU and its plant; the `fault-gateway` program applies the same
//! [`BusFaults`] between two SocketCAN buses.
//!
//! A corrupted frame is what a real bus makes of it: the receivers' CRC check fails, the frame
//! is lost and an error frame is counted (ISO 11898-1 §10.11). Randomness is seeded from the
//! scenario's seed, so a faulty run replays exactly.

use std::collections::VecDeque;
use std::time::Duration;

use cmor_noise::NoiseSource;
use cmor_protocol::Frame;
use cmor_protocol::frame::CanId;

use crate::FrameSource;
use crate::medium::{Carried, Medium};

/// Noise stream of the bus faults (the emulator's sensors use others).
const BUS_FAULT_STREAM: u64 = 0x100;

/// One bus event of a fault timeline: what it does, from `start_s` until `end_s` (absent: to
/// the end of the run).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusFault {
    /// From when, in seconds of run time.
    pub start_s: f64,
    /// Until when; `None`: to the end of the run.
    pub end_s: Option<f64>,
    /// What it does.
    pub kind: BusFaultKind,
}

/// What a bus event does to the traffic. (Each variant's doc says what its fields are.)
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(missing_docs)]
pub enum BusFaultKind {
    /// Each frame lost with this probability.
    FrameLoss { rate: f64 },
    /// Each frame corrupted (and so lost, with an error frame) with this probability.
    FrameCorruption { rate: f64 },
    /// Each frame sent twice with this probability.
    FrameDuplication { rate: f64 },
    /// Each frame held back behind the next one with this probability.
    FrameReorder { rate: f64 },
    /// Every frame late by this long.
    FrameDelay { delay_s: f64 },
    /// This node's frames stop.
    BusOff { node: u8 },
    /// A node floods this identifier (eight bytes 0xFF), so many frames a cycle.
    BabblingIdiot { id: u16, frames_per_cycle: u32 },
    /// Another node's frame: once at the event's start, or so many every cycle.
    ForeignFrames { frame: Frame, frames_per_cycle: Option<u32> },
    /// Frames of any identifier, length and data, drawn from the seed, so many a cycle.
    RandomFrames { frames_per_cycle: u32 },
}

impl BusFault {
    /// Whether it is active at `t_s`.
    pub fn active(&self, t_s: f64) -> bool {
        t_s >= self.start_s && self.end_s.is_none_or(|end| t_s < end)
    }
}

/// What the faults did to the traffic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct BusFaultCounts {
    /// Frames dropped: by loss, or because their node was off the bus.
    pub lost: u64,
    /// Frames corrupted (lost to the receivers' CRC check).
    pub corrupted: u64,
    /// Frames sent a second time.
    pub duplicated: u64,
    /// Frames held back by a delay.
    pub delayed: u64,
    /// Frames held back behind the next one.
    pub reordered: u64,
    /// Frames of a babbling node.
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
    faults: Vec<BusFault>,
    noise: NoiseSource,
    /// Frames held back, with when they go on the bus.
    delayed: VecDeque<(Duration, Frame, O)>,
    /// A frame held back to go out after the next one (reordering).
    held: Option<(Frame, O)>,
    /// Per event: whether a once-only `foreign_frames` event has sent its frame.
    sent: Vec<bool>,
    /// What the faults did so far.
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
    pub fn new(faults: &[BusFault], seed: u64) -> Option<Self> {
        (!faults.is_empty()).then(|| Self {
            noise: NoiseSource::new(seed, BUS_FAULT_STREAM),
            delayed: VecDeque::new(),
            held: None,
            sent: vec![false; faults.len()],
            faults: faults.to_vec(),
            counts: BusFaultCounts::default(),
        })
    }

    /// The highest rate of the active events `rate_of` picks.
    fn rate(&self, t_s: f64, rate_of: fn(&BusFaultKind) -> Option<f64>) -> f64 {
        self.faults.iter().filter(|f| f.active(t_s)).filter_map(|f| rate_of(&f.kind)).fold(0.0, f64::max)
    }

    fn draw(&mut self, rate: f64) -> bool {
        rate > 0.0 && self.noise.uniform() < rate
    }

    /// What goes on the bus now for a frame a core sent at `now`: nothing, the frame, or more.
    pub fn pass(&mut self, frame: Frame, origin: O, now: Duration, out: &mut Vec<(Frame, O)>) {
        let t_s = now.as_secs_f64();
        let node = sender_node(&frame);
        let silenced = self
            .faults
            .iter()
            .any(|f| f.active(t_s) && matches!(f.kind, BusFaultKind::BusOff { node: off } if Some(off) == node));
        if silenced {
            self.counts.lost += 1;
            return;
        }
        let loss = self.rate(t_s, |k| if let BusFaultKind::FrameLoss { rate } = k { Some(*rate) } else { None });
        if self.draw(loss) {
            self.counts.lost += 1;
            return;
        }
        let corruption =
            self.rate(t_s, |k| if let BusFaultKind::FrameCorruption { rate } = k { Some(*rate) } else { None });
        if self.draw(corruption) {
            self.counts.corrupted += 1;
            return;
        }
        let delay_s =
            self.rate(t_s, |k| if let BusFaultKind::FrameDelay { delay_s } = k { Some(*delay_s) } else { None });
        if delay_s > 0.0 {
            self.counts.delayed += 1;
            self.delayed.push_back((now + Duration::from_secs_f64(delay_s), frame, origin));
            return;
        }
        if self.held.is_none() {
            let reorder =
                self.rate(t_s, |k| if let BusFaultKind::FrameReorder { rate } = k { Some(*rate) } else { None });
            if self.draw(reorder) {
                self.counts.reordered += 1;
                self.held = Some((frame, origin));
                return;
            }
        }
        out.push((frame, origin));
        if let Some(held) = self.held.take() {
            out.push(held);
        }
        let duplication =
            self.rate(t_s, |k| if let BusFaultKind::FrameDuplication { rate } = k { Some(*rate) } else { None });
        if self.draw(duplication) {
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

    /// One control cycle's frames of the babbling and foreign nodes active at `now`.
    pub fn babble(&mut self, now: Duration, injector: O, out: &mut Vec<(Frame, O)>) {
        let t_s = now.as_secs_f64();
        for fault in self.faults.iter().filter(|f| f.active(t_s)) {
            let BusFaultKind::BabblingIdiot { id, frames_per_cycle } = fault.kind else { continue };
            let Some(id) = CanId::standard(id).ok() else { continue };
            let Ok(frame) = Frame::new(id, &[0xFF; 8]) else { continue };
            out.extend(std::iter::repeat_n((frame, injector), frames_per_cycle as usize));
            self.counts.babbled += u64::from(frames_per_cycle);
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
            match fault.kind {
                BusFaultKind::ForeignFrames { frame, frames_per_cycle: Some(count) } => {
                    out.extend(std::iter::repeat_n((frame, injector), count as usize));
                    self.counts.injected += u64::from(count);
                }
                BusFaultKind::ForeignFrames { frame, frames_per_cycle: None } if !self.sent[i] => {
                    self.sent[i] = true;
                    out.push((frame, injector));
                    self.counts.injected += 1;
                }
                BusFaultKind::RandomFrames { frames_per_cycle } => {
                    for _ in 0..frames_per_cycle {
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

/// A medium with the bus faults between the nodes and it: what a node sends passes the faults
/// first; the frames they hold back, and the foreign nodes' ones, go out as time advances.
#[derive(Debug)]
pub struct Faulted<M> {
    inner: M,
    faults: Option<BusFaults<FrameSource>>,
    passed: Vec<(Frame, FrameSource)>,
}

impl<M: Medium> Faulted<M> {
    /// `faults` empty: the medium as it is.
    pub fn new(inner: M, faults: &[BusFault], seed: u64) -> Self {
        Self { inner, faults: BusFaults::new(faults, seed), passed: Vec::new() }
    }

    /// The medium inside the fault layer.
    pub fn inner(&self) -> &M {
        &self.inner
    }

    /// What the faults did so far; `None` without bus events.
    pub fn counts(&self) -> Option<BusFaultCounts> {
        self.faults.as_ref().map(|f| f.counts)
    }

    #[inline(never)]
    fn send_through_faults(&mut self, source: FrameSource, frame: Frame, at: Duration) {
        let Some(faults) = self.faults.as_mut() else { return };
        faults.pass(frame, source, at, &mut self.passed);
        // Each frame still from its sender: a held-back frame reaches only the others.
        for (frame, source) in self.passed.drain(..) {
            self.inner.send(source, frame, at);
        }
    }
}

impl<M: Medium> Medium for Faulted<M> {
    #[inline(always)]
    fn send(&mut self, source: FrameSource, frame: Frame, at: Duration) {
        if self.faults.is_some() {
            self.send_through_faults(source, frame, at);
        } else {
            self.inner.send(source, frame, at);
        }
    }

    fn advance_to(&mut self, now: Duration) {
        if let Some(faults) = self.faults.as_mut() {
            faults.due(now, FrameSource::Injected, &mut self.passed);
            for (frame, source) in self.passed.drain(..) {
                self.inner.send(source, frame, now);
            }
        }
        self.inner.advance_to(now);
    }

    #[inline(always)]
    fn deliver(&mut self, until: Duration) -> Option<Carried> {
        self.inner.deliver(until)
    }

    fn delivers_in_rounds(&self) -> bool {
        self.inner.delivers_in_rounds()
    }

    fn end_cycle(&mut self, tracking: bool) {
        self.inner.end_cycle(tracking);
    }

    fn frames_carried(&self) -> u64 {
        self.inner.frames_carried()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An event from 1 s to 2 s.
    fn fault(kind: BusFaultKind) -> BusFault {
        BusFault { start_s: 1.0, end_s: Some(2.0), kind }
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
        let mut faults = BusFaults::<()>::new(&[fault(BusFaultKind::FrameLoss { rate: 0.25 })], 1).unwrap();
        assert_eq!(pass_many(&mut faults, 0.5, 1000), 1000);
        let passed = pass_many(&mut faults, 1.5, 10_000);
        assert!((7200..7800).contains(&passed), "{passed} of 10 000 passed");
        assert_eq!(faults.counts.lost as usize, 10_000 - passed);
    }

    #[test]
    fn a_node_off_the_bus_sends_nothing_while_others_still_do() {
        let mut faults = BusFaults::<()>::new(&[fault(BusFaultKind::BusOff { node: 0x10 })], 1).unwrap();
        let mut out = Vec::new();
        faults.pass(heartbeat(0x10), (), Duration::from_millis(1500), &mut out);
        faults.pass(heartbeat(0x11), (), Duration::from_millis(1500), &mut out);
        assert_eq!(out, [(heartbeat(0x11), ())]);
    }

    #[test]
    fn a_delayed_frame_comes_out_when_its_delay_is_over() {
        let mut faults = BusFaults::<()>::new(&[fault(BusFaultKind::FrameDelay { delay_s: 0.005 })], 1).unwrap();
        let mut out = Vec::new();
        faults.pass(heartbeat(1), (), Duration::from_millis(1000), &mut out);
        faults.due(Duration::from_millis(1004), (), &mut out);
        assert!(out.is_empty());
        faults.due(Duration::from_millis(1005), (), &mut out);
        assert_eq!(out, [(heartbeat(1), ())]);
    }

    #[test]
    fn a_foreign_frame_is_sent_once_without_a_rate_and_every_cycle_with_one() {
        let foreign = |text: &str, frames_per_cycle| BusFault {
            start_s: 1.0,
            end_s: None,
            kind: BusFaultKind::ForeignFrames { frame: text.parse().unwrap(), frames_per_cycle },
        };
        let mut faults = BusFaults::<()>::new(&[foreign("000#8000", None), foreign("080#", Some(3))], 1).unwrap();
        let mut out = Vec::new();
        faults.due(Duration::from_millis(999), (), &mut out);
        assert!(out.is_empty());
        for ms in [1000, 1001] {
            faults.due(Duration::from_millis(ms), (), &mut out);
        }
        let sent: Vec<String> = out.iter().map(|(frame, ())| frame.to_string()).collect();
        assert_eq!(sent, ["000#8000", "080#", "080#", "080#", "080#", "080#", "080#"]);
        assert_eq!(faults.counts.injected, 7);
    }

    #[test]
    fn random_frames_are_drawn_from_the_seed() {
        let flood = BusFault { start_s: 0.0, end_s: None, kind: BusFaultKind::RandomFrames { frames_per_cycle: 50 } };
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
        let babble = fault(BusFaultKind::BabblingIdiot { id: 0x001, frames_per_cycle: 5 });
        let mut faults = BusFaults::<()>::new(&[babble], 1).unwrap();
        let mut out = Vec::new();
        faults.due(Duration::from_millis(1500), (), &mut out);
        assert_eq!(out.len(), 5);
        assert!(out.iter().all(|(f, ())| f.id() == CanId::standard(1).unwrap()));
    }

    #[test]
    fn the_fault_layer_sends_what_passes_and_releases_held_frames_as_time_advances() {
        let delay = BusFault { start_s: 0.0, end_s: None, kind: BusFaultKind::FrameDelay { delay_s: 0.002 } };
        let mut bus = Faulted::new(crate::InstantBus::new(), &[delay], 1);
        bus.send(FrameSource::Emulator, heartbeat(1), Duration::ZERO);
        assert_eq!(bus.deliver(Duration::MAX), None);
        bus.advance_to(Duration::from_millis(2));
        let carried = bus.deliver(Duration::MAX).unwrap();
        assert_eq!((carried.frame, carried.source), (heartbeat(1), FrameSource::Emulator));
        assert_eq!(bus.counts().unwrap().delayed, 1);
    }
}
