//! Faults on the segment, on a timeline: what a cable, a frame or a SubDevice does wrong from
//! `start_s` until `end_s`, and what that makes of each frame (whether and where it ends) and
//! each SubDevice ([`Misbehaviour`]).
//!
//! The physics of each, as an ESC shows it to a MainDevice:
//!
//! - **Cable break** behind SubDevice `after`: its port 1 loses link and the ESC closes the
//!   loop there (DL status 0x0110 says so), so frames come back from it; the SubDevices behind
//!   see nothing, and the working counter is short by what they would have added.
//! - **Frame loss**: the frame vanishes at a random point of the ring, the SubDevices before
//!   that point having processed it; the MainDevice gets nothing back.
//! - **Frame corruption** behind SubDevice `after`: the next SubDevice sees a bad frame check
//!   sequence and counts it in its invalid-frame counter (0x0300), the ones behind it and, on the
//!   way back, the ones before it count a forwarded error (0x0308/0x0309); none of them act on
//!   it (an ESC commits a frame's writes only once its FCS checks), and the MainDevice's network
//!   card drops it.
//! - **Fall to SAFEOP**: the SubDevice leaves OP on its own with an AL status code (once, at
//!   `start_s`).
//! - **Refuse OP**: while it lasts, SAFEOP → OP is refused with the code.
//! - **Watchdog expiry**: the SubDevice's application stops taking its outputs (a hung PDI), so
//!   its SyncManager watchdog runs out and it falls to SAFEOP with 0x001B.
//! - **Mailbox silent**: the SubDevice takes mailbox requests and never answers.
//! - **Drive fault**: an error inside a drive (over-current, say), once: the drive's fault
//!   reaction, *fault* in its statusword, the code in 0x603F, and a CoE emergency where the
//!   segment sends them.

use cmor_noise::NoiseSource;
use serde::{Deserialize, Serialize};

use crate::al::AlStatusCode;

/// One fault from `start_s` until `end_s` (absent: to the end of the run).
///
/// ```toml
/// [[segment_faults]]
/// start_s = 2.0
/// end_s = 3.0
/// [segment_faults.what]
/// kind = "cable_break"
/// after = 3
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentFault {
    /// From when (s, the segment's time).
    pub start_s: f64,
    /// Until when; `None`: to the end.
    pub end_s: Option<f64>,
    /// What goes wrong.
    #[serde(rename = "what")]
    pub kind: SegmentFaultKind,
}

/// What goes wrong; positions are chain positions (0 = the SubDevice next to the MainDevice).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SegmentFaultKind {
    /// The cable behind the SubDevice at `after` is cut.
    CableBreak {
        /// The last SubDevice still reached.
        after: usize,
    },
    /// Each frame is lost with this probability.
    FrameLoss {
        /// In [0, 1].
        probability: f64,
    },
    /// Each frame is corrupted behind the SubDevice at `after` with this probability.
    FrameCorruption {
        /// The last SubDevice that gets it intact.
        after: usize,
        /// In [0, 1].
        probability: f64,
    },
    /// The SubDevice falls from OP to SAFEOP with `code`.
    FallToSafeOp {
        /// Which SubDevice.
        position: usize,
        /// Why, as its AL status code says.
        code: AlStatusCode,
    },
    /// The SubDevice refuses OP with `code`.
    RefuseOp {
        /// Which SubDevice.
        position: usize,
        /// Why, as its AL status code says.
        code: AlStatusCode,
    },
    /// The SubDevice's application stops taking its outputs; its watchdog expires.
    WatchdogExpiry {
        /// Which SubDevice.
        position: usize,
    },
    /// The SubDevice stops answering its mailbox.
    MailboxSilent {
        /// Which SubDevice.
        position: usize,
    },
    /// The drive faults (an error inside it), once at `start_s`: its fault reaction ramps the
    /// wheel down, its statusword says *fault*, 0x603F holds the code, and — on a segment with
    /// CoE emergencies on — it signals a CoE emergency.
    DriveFault {
        /// Which SubDevice (a drive).
        position: usize,
        /// The CiA 301/402 error code, e.g. 0x2310 (continuous over-current).
        error_code: u16,
    },
}

/// A once-only fault whose start has come: what the segment does to one SubDevice.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Onset {
    /// It falls from OP to SAFEOP with this code.
    FallToSafeOp(AlStatusCode),
    /// Its application faults with this error code.
    DriveFault(u16),
}

/// A fault that cannot apply to this segment.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("segment_faults[{index}]: {reason}")]
pub struct SegmentFaultError {
    /// Which fault of the timeline.
    pub index: usize,
    /// What is wrong with it.
    pub reason: String,
}

impl SegmentFault {
    /// Whether it is active at `t_s`.
    pub fn active(&self, t_s: f64) -> bool {
        t_s >= self.start_s && self.end_s.is_none_or(|end| t_s < end)
    }

    /// Checks it against a segment of `sub_devices`.
    fn check(&self, sub_devices: usize) -> Result<(), String> {
        use SegmentFaultKind::*;
        if !self.start_s.is_finite() || self.start_s < 0.0 {
            return Err(format!("start_s = {} is not a time ≥ 0", self.start_s));
        }
        if let Some(end) = self.end_s
            && !(end.is_finite() && end > self.start_s)
        {
            return Err(format!("end_s = {end} is not after start_s = {}", self.start_s));
        }
        let position = |name: &str, k: usize, last: usize| {
            if k <= last { Ok(()) } else { Err(format!("{name} = {k}: the segment's positions are 0..={last}")) }
        };
        let probability = |p: f64| {
            if (0.0..=1.0).contains(&p) { Ok(()) } else { Err(format!("probability = {p} is outside [0, 1]")) }
        };
        let last = sub_devices.saturating_sub(1);
        match self.kind {
            // A break behind the last SubDevice cuts nothing: there must be one behind it.
            CableBreak { after } => position("after", after, last.saturating_sub(1)),
            FrameLoss { probability: p } => probability(p),
            FrameCorruption { after, probability: p } => {
                position("after", after, last.saturating_sub(1))?;
                probability(p)
            }
            FallToSafeOp { position: k, .. }
            | RefuseOp { position: k, .. }
            | WatchdogExpiry { position: k }
            | MailboxSilent { position: k }
            | DriveFault { position: k, .. } => position("position", k, last),
        }
    }
}

/// What a fault does to one SubDevice's behaviour while it lasts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Misbehaviour {
    /// SAFEOP → OP is refused with this code.
    pub refuse_op: Option<AlStatusCode>,
    /// The application does not take its outputs (they do not refresh the watchdog).
    pub outputs_ignored: bool,
    /// Mailbox requests are taken and never answered.
    pub mailbox_silent: bool,
}

/// Why a frame did not come back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameLossCause {
    /// It vanished on the way.
    Lost,
    /// It came back with a bad frame check sequence and the network card dropped it.
    Corrupted,
}

/// What happens to one frame on its way round.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct FrameFate {
    /// The SubDevices 0..processed_by process it.
    pub processed_by: usize,
    /// Where the ring ends (a cable break behind this one), if not at the last SubDevice.
    pub loop_closed_at: Option<usize>,
    /// Corrupted behind this SubDevice: the one after counts an invalid frame, the others a
    /// forwarded error.
    pub corrupted_after: Option<usize>,
    /// It does not come back.
    pub lost: Option<FrameLossCause>,
}

/// The fault timeline of a segment, with the noise stream its probabilities draw on.
#[derive(Debug, Clone)]
pub struct SegmentFaults {
    timeline: Vec<SegmentFault>,
    noise: NoiseSource,
    /// Whether each fault's start has been acted on (for the once-only ones).
    started: Vec<bool>,
}

/// The noise stream of the segment's faults (see `cmor_noise`).
const SEGMENT_FAULT_STREAM: u64 = 0xEC47;

impl Default for SegmentFaults {
    fn default() -> Self {
        Self { timeline: Vec::new(), noise: NoiseSource::new(0, SEGMENT_FAULT_STREAM), started: Vec::new() }
    }
}

impl SegmentFaults {
    /// The `timeline` for a segment of `sub_devices`, its probabilities drawn from `seed`.
    pub fn new(timeline: Vec<SegmentFault>, sub_devices: usize, seed: u64) -> Result<Self, SegmentFaultError> {
        for (index, fault) in timeline.iter().enumerate() {
            fault.check(sub_devices).map_err(|reason| SegmentFaultError { index, reason })?;
        }
        let started = vec![false; timeline.len()];
        Ok(Self { timeline, noise: NoiseSource::new(seed, SEGMENT_FAULT_STREAM), started })
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.timeline.is_empty()
    }

    fn active(&self, t_s: f64) -> impl Iterator<Item = &SegmentFaultKind> {
        self.timeline.iter().filter(move |f| f.active(t_s)).map(|f| &f.kind)
    }

    /// The SubDevice at `position`'s misbehaviour at `t_s`.
    pub(crate) fn misbehaviour(&self, position: usize, t_s: f64) -> Misbehaviour {
        let mut m = Misbehaviour::default();
        for kind in self.active(t_s) {
            match *kind {
                SegmentFaultKind::RefuseOp { position: k, code } if k == position => m.refuse_op = Some(code),
                SegmentFaultKind::WatchdogExpiry { position: k } if k == position => m.outputs_ignored = true,
                SegmentFaultKind::MailboxSilent { position: k } if k == position => m.mailbox_silent = true,
                _ => {}
            }
        }
        m
    }

    /// The once-only faults that start by `t_s` and have not been acted on: (position, what).
    pub(crate) fn take_onsets(&mut self, t_s: f64) -> Vec<(usize, Onset)> {
        let mut onsets = Vec::new();
        for (fault, started) in self.timeline.iter().zip(&mut self.started) {
            let onset = match fault.kind {
                SegmentFaultKind::FallToSafeOp { position, code } => (position, Onset::FallToSafeOp(code)),
                SegmentFaultKind::DriveFault { position, error_code } => (position, Onset::DriveFault(error_code)),
                _ => continue,
            };
            if !*started && fault.active(t_s) {
                *started = true;
                onsets.push(onset);
            }
        }
        onsets
    }

    /// The positions the timeline makes fault as drives (`DriveFault`), with their index in it.
    pub(crate) fn drive_fault_positions(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.timeline.iter().enumerate().filter_map(|(index, fault)| match fault.kind {
            SegmentFaultKind::DriveFault { position, .. } => Some((index, position)),
            _ => None,
        })
    }

    /// The fate of a frame sent round `sub_devices` at `t_s`.
    pub(crate) fn frame_fate(&mut self, t_s: f64, sub_devices: usize) -> FrameFate {
        let mut fate = FrameFate { processed_by: sub_devices, loop_closed_at: None, corrupted_after: None, lost: None };
        if self.timeline.is_empty() {
            return fate;
        }
        let kinds: Vec<SegmentFaultKind> = self.active(t_s).copied().collect();
        for kind in &kinds {
            if let SegmentFaultKind::CableBreak { after } = *kind
                && after + 1 < fate.processed_by
            {
                fate.processed_by = after + 1;
                fate.loop_closed_at = Some(after);
            }
        }
        // Draw for every active probability in timeline order, whether or not it hits, so
        // that one fault's draws do not depend on another's outcome.
        for kind in &kinds {
            match *kind {
                SegmentFaultKind::FrameCorruption { after, probability } => {
                    let hit = self.noise.uniform() < probability;
                    if hit && fate.lost.is_none() && after + 1 < fate.processed_by {
                        fate.processed_by = after + 1;
                        fate.corrupted_after = Some(after);
                        fate.lost = Some(FrameLossCause::Corrupted);
                    }
                }
                SegmentFaultKind::FrameLoss { probability } => {
                    let hit = self.noise.uniform() < probability;
                    let at = self.noise.next_u64();
                    if hit && fate.lost.is_none() {
                        // Lost before SubDevice k (k = processed_by: on the way back).
                        fate.processed_by = (at % (fate.processed_by as u64 + 1)) as usize;
                        fate.lost = Some(FrameLossCause::Lost);
                    }
                }
                _ => {}
            }
        }
        fate
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fault(kind: SegmentFaultKind) -> SegmentFault {
        SegmentFault { start_s: 1.0, end_s: Some(2.0), kind }
    }

    #[test]
    fn a_fault_outside_the_segment_is_refused_with_its_index_and_key() {
        let ok = fault(SegmentFaultKind::CableBreak { after: 7 });
        let behind_the_last = fault(SegmentFaultKind::CableBreak { after: 8 });
        let error = SegmentFaults::new(vec![ok, behind_the_last], 9, 0).unwrap_err();
        assert_eq!(error.index, 1);
        assert!(error.to_string().contains("segment_faults[1]: after = 8"), "{error}");
        let p = fault(SegmentFaultKind::FrameLoss { probability: 1.5 });
        assert!(SegmentFaults::new(vec![p], 9, 0).unwrap_err().reason.contains("probability"));
        let backwards = SegmentFault { start_s: 2.0, end_s: Some(1.0), ..ok };
        assert!(SegmentFaults::new(vec![backwards], 9, 0).unwrap_err().reason.contains("end_s"));
        let nan = SegmentFault { start_s: f64::NAN, ..ok };
        assert!(SegmentFaults::new(vec![nan], 9, 0).is_err());
    }

    #[test]
    fn a_cable_break_ends_the_ring_at_its_sub_device_while_it_lasts() {
        let mut faults = SegmentFaults::new(vec![fault(SegmentFaultKind::CableBreak { after: 3 })], 9, 0).unwrap();
        assert_eq!(faults.frame_fate(0.5, 9).processed_by, 9);
        let broken = faults.frame_fate(1.5, 9);
        assert_eq!((broken.processed_by, broken.loop_closed_at, broken.lost), (4, Some(3), None));
        assert_eq!(faults.frame_fate(2.0, 9).processed_by, 9, "repaired at end_s");
    }

    #[test]
    fn frame_loss_loses_about_the_share_it_is_given_and_the_same_frames_for_the_same_seed() {
        let timeline = vec![fault(SegmentFaultKind::FrameLoss { probability: 0.2 })];
        let fates = |seed| {
            let mut faults = SegmentFaults::new(timeline.clone(), 9, seed).unwrap();
            (0..10_000).map(|_| faults.frame_fate(1.5, 9)).collect::<Vec<_>>()
        };
        let lost = fates(1).iter().filter(|f| f.lost.is_some()).count();
        assert!((1_800..2_200).contains(&lost), "{lost} of 10 000");
        assert_eq!(fates(1), fates(1));
        assert_ne!(fates(1), fates(2));
        // Lost anywhere on the ring: before the first SubDevice as well as on the way back.
        let points: std::collections::BTreeSet<usize> =
            fates(1).iter().filter(|f| f.lost.is_some()).map(|f| f.processed_by).collect();
        assert_eq!(points, (0..=9).collect());
    }

    #[test]
    fn a_corrupted_frame_is_lost_and_stops_at_the_sub_device_after_the_corruption() {
        let timeline = vec![fault(SegmentFaultKind::FrameCorruption { after: 2, probability: 1.0 })];
        let mut faults = SegmentFaults::new(timeline, 9, 0).unwrap();
        let fate = faults.frame_fate(1.5, 9);
        assert_eq!((fate.processed_by, fate.corrupted_after), (3, Some(2)));
        assert_eq!(fate.lost, Some(FrameLossCause::Corrupted));
    }

    #[test]
    fn a_fall_to_safeop_happens_once_and_the_other_faults_while_they_last() {
        let timeline = vec![
            fault(SegmentFaultKind::FallToSafeOp { position: 2, code: AlStatusCode::SynchronizationError }),
            fault(SegmentFaultKind::RefuseOp { position: 2, code: AlStatusCode::InvalidOutputConfiguration }),
            fault(SegmentFaultKind::MailboxSilent { position: 0 }),
        ];
        let mut faults = SegmentFaults::new(timeline, 9, 0).unwrap();
        assert!(faults.take_onsets(0.5).is_empty());
        assert_eq!(faults.take_onsets(1.2), vec![(2, Onset::FallToSafeOp(AlStatusCode::SynchronizationError))]);
        assert!(faults.take_onsets(1.3).is_empty());
        assert_eq!(faults.misbehaviour(2, 1.5).refuse_op, Some(AlStatusCode::InvalidOutputConfiguration));
        assert!(faults.misbehaviour(0, 1.5).mailbox_silent);
        assert_eq!(faults.misbehaviour(2, 2.5), Misbehaviour::default());
    }

    #[test]
    fn a_fault_reads_from_toml_by_kind_and_code_name() {
        let text = "start_s = 1.0\n[what]\nkind = \"refuse_op\"\nposition = 4\ncode = \"synchronization_error\"\n";
        let fault: SegmentFault = toml::from_str(text).unwrap();
        assert_eq!(fault.kind, SegmentFaultKind::RefuseOp { position: 4, code: AlStatusCode::SynchronizationError });
        let unknown = "start_s = 1.0\n[what]\nkind = \"cable_break\"\nafter = 1\nport = 2\n";
        assert!(toml::from_str::<SegmentFault>(unknown).unwrap_err().to_string().contains("port"));
    }
}
