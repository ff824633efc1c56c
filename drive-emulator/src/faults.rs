//! The fault timeline of a scenario (`[[faults]]`): what goes wrong, where, from when to when.
//!
//! Each event has a `kind`, a `start_s`, an optional `end_s` (absent: to the end of the run)
//! and, for the plant's parameters, a `ramp_s`. Which other keys an event takes depends on its
//! kind; a key the kind does not use, or a missing one it needs, is an error naming both.
//!
//! | group | kind | keys |
//! |---|---|---|
//! | plant (physical) | `traction_loss` | `wheels`, `mu_factor` |
//! | | `adhesion_loss` | `wheels`, `strength`, optional `group` |
//! | | `air_gap` | `wheels`, `gap_m` |
//! | | `payload_change` | `payload_kg` (optional `ramp_s`) |
//! | plant (kinematic) | `slip_surge` | `side`, `ratio` |
//! | sensors | `pose_freeze`, `pose_dropout` | — |
//! | | `pose_jump` | `distance_m`, `direction_deg` |
//! | | `pose_noise_burst` | `sigma_m` |
//! | | `pose_latency` | `latency_s` (reached over `ramp_s`) |
//! | | `force_stuck`, `force_out_of_range` | `wheels` |
//! | | `force_offset` | `wheels`, `offset_n` |
//! | | `encoder_stuck` | `wheels` |
//! | devices | `drive_fault` | `wheels`, `error_code` (CiA 301 EMCY, e.g. 0x2310 over-current) |
//! | | `drive_heartbeat_stop`, `drive_refuses_enable`, `force_node_silent` | `wheels` |
//! | robot bus | `frame_loss`, `frame_duplication`, `frame_reorder`, `frame_corruption` | `rate` (0–1 per frame) |
//! | | `frame_delay` | `delay_s` |
//! | | `bus_off` | `node` (its frames stop) |
//! | | `babbling_idiot` | `id`, `frames_per_cycle` |
//! | | `foreign_frames` | `frame` (cansend's `ID#DATA`, e.g. `"000#8000"`: another master's NMT enter pre-operational), optional `frames_per_cycle` (absent: sent once at `start_s`) |
//! | | `random_frames` | `frames_per_cycle` (identifiers, lengths and data drawn from the seed) |
//! | processes | `process_crash` | `program` (`controller` or `drive_emulator`: killed outright) |
//!
//! Plant events become the physical plant's friction and adhesion timelines (or the kinematic
//! plant's slip schedule); sensor and device events act in the emulator while active; bus
//! events act on the bus between the two (the harness's, in lockstep).

use serde::{Deserialize, Serialize};

use crate::physics::PayloadChange;
use crate::physics::adhesion::AdhesionChange;
use crate::physics::friction::FrictionChange;
use crate::physics::schedule::WheelSet;
use crate::plant_model::PlantModel;
use crate::slip::{SlipChange, SlipSchedule, SlipSide};
use cmor_protocol::robot::{Side, Wheel};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    TractionLoss,
    AdhesionLoss,
    PayloadChange,
    AirGap,
    SlipSurge,
    PoseFreeze,
    PoseDropout,
    PoseJump,
    PoseNoiseBurst,
    PoseLatency,
    ForceStuck,
    ForceOffset,
    ForceOutOfRange,
    EncoderStuck,
    DriveFault,
    DriveHeartbeatStop,
    DriveRefusesEnable,
    ForceNodeSilent,
    FrameLoss,
    FrameDelay,
    FrameDuplication,
    FrameReorder,
    FrameCorruption,
    BusOff,
    BabblingIdiot,
    ForeignFrames,
    RandomFrames,
    ProcessCrash,
}

/// A frame as cansend takes it (`ID#DATA`), for `foreign_frames`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(try_from = "String", into = "String")]
pub struct FrameText(pub cmor_protocol::Frame);

impl TryFrom<String> for FrameText {
    type Error = cmor_protocol::FrameError;

    fn try_from(text: String) -> Result<Self, Self::Error> {
        text.parse().map(Self)
    }
}

impl From<FrameText> for String {
    fn from(frame: FrameText) -> Self {
        frame.0.to_string()
    }
}

/// A program of the loop, for `process_crash`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LoopProgram {
    Controller,
    DriveEmulator,
}

impl FaultKind {
    pub fn name(self) -> &'static str {
        match self {
            Self::TractionLoss => "traction_loss",
            Self::AdhesionLoss => "adhesion_loss",
            Self::PayloadChange => "payload_change",
            Self::AirGap => "air_gap",
            Self::SlipSurge => "slip_surge",
            Self::PoseFreeze => "pose_freeze",
            Self::PoseDropout => "pose_dropout",
            Self::PoseJump => "pose_jump",
            Self::PoseNoiseBurst => "pose_noise_burst",
            Self::PoseLatency => "pose_latency",
            Self::ForceStuck => "force_stuck",
            Self::ForceOffset => "force_offset",
            Self::ForceOutOfRange => "force_out_of_range",
            Self::EncoderStuck => "encoder_stuck",
            Self::DriveFault => "drive_fault",
            Self::DriveHeartbeatStop => "drive_heartbeat_stop",
            Self::DriveRefusesEnable => "drive_refuses_enable",
            Self::ForceNodeSilent => "force_node_silent",
            Self::FrameLoss => "frame_loss",
            Self::FrameDelay => "frame_delay",
            Self::FrameDuplication => "frame_duplication",
            Self::FrameReorder => "frame_reorder",
            Self::FrameCorruption => "frame_corruption",
            Self::BusOff => "bus_off",
            Self::BabblingIdiot => "babbling_idiot",
            Self::ForeignFrames => "foreign_frames",
            Self::RandomFrames => "random_frames",
            Self::ProcessCrash => "process_crash",
        }
    }

    /// The keys this kind needs (all of them) and may take (`ramp_s`, `group`).
    fn keys(self) -> (&'static [&'static str], &'static [&'static str]) {
        match self {
            Self::TractionLoss => (&["wheels", "mu_factor"], &["ramp_s"]),
            Self::AdhesionLoss => (&["wheels", "strength"], &["ramp_s", "group"]),
            Self::AirGap => (&["wheels", "gap_m"], &["ramp_s"]),
            Self::PayloadChange => (&["payload_kg"], &["ramp_s"]),
            Self::SlipSurge => (&["side", "ratio"], &["ramp_s"]),
            Self::PoseFreeze | Self::PoseDropout => (&[], &[]),
            Self::PoseJump => (&["distance_m", "direction_deg"], &[]),
            Self::PoseNoiseBurst => (&["sigma_m"], &[]),
            Self::PoseLatency => (&["latency_s"], &["ramp_s"]),
            Self::ForceStuck | Self::ForceOutOfRange | Self::EncoderStuck => (&["wheels"], &[]),
            Self::ForceOffset => (&["wheels", "offset_n"], &[]),
            Self::DriveFault => (&["wheels", "error_code"], &[]),
            Self::DriveHeartbeatStop | Self::DriveRefusesEnable | Self::ForceNodeSilent => (&["wheels"], &[]),
            Self::FrameLoss | Self::FrameDuplication | Self::FrameReorder | Self::FrameCorruption => (&["rate"], &[]),
            Self::FrameDelay => (&["delay_s"], &[]),
            Self::BusOff => (&["node"], &[]),
            Self::BabblingIdiot => (&["id", "frames_per_cycle"], &[]),
            Self::ForeignFrames => (&["frame"], &["frames_per_cycle"]),
            Self::RandomFrames => (&["frames_per_cycle"], &[]),
            Self::ProcessCrash => (&["program"], &[]),
        }
    }

    /// Events of these kinds act on the robot bus, not on a node or the plant.
    pub fn is_bus(self) -> bool {
        matches!(
            self,
            Self::FrameLoss
                | Self::FrameDelay
                | Self::FrameDuplication
                | Self::FrameReorder
                | Self::FrameCorruption
                | Self::BusOff
                | Self::BabblingIdiot
                | Self::ForeignFrames
                | Self::RandomFrames
        )
    }

    /// Events of these kinds change the plant's parameters, not the emulator's nodes.
    pub fn is_plant(self) -> bool {
        matches!(self, Self::TractionLoss | Self::AdhesionLoss | Self::AirGap | Self::PayloadChange | Self::SlipSurge)
    }
}

/// One event of the timeline, as written.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    pub kind: FaultKind,
    pub start_s: f64,
    pub end_s: Option<f64>,
    pub ramp_s: Option<f64>,
    pub wheels: Option<WheelSet>,
    pub side: Option<SlipSide>,
    pub mu_factor: Option<f64>,
    pub strength: Option<f64>,
    pub group: Option<usize>,
    pub gap_m: Option<f64>,
    pub ratio: Option<f64>,
    pub distance_m: Option<f64>,
    pub direction_deg: Option<f64>,
    pub sigma_m: Option<f64>,
    pub latency_s: Option<f64>,
    pub offset_n: Option<f64>,
    pub error_code: Option<u16>,
    pub rate: Option<f64>,
    pub delay_s: Option<f64>,
    pub node: Option<u8>,
    pub id: Option<u16>,
    pub frames_per_cycle: Option<u32>,
    pub frame: Option<FrameText>,
    pub program: Option<LoopProgram>,
    pub payload_kg: Option<f64>,
}

/// What is wrong with an event: its index and key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("faults[{index}].{key}: {reason}")]
pub struct FaultError {
    pub index: usize,
    pub key: &'static str,
    pub reason: String,
}

impl Fault {
    /// Every optional key and whether the event sets it.
    fn present(&self) -> [(&'static str, bool); 22] {
        [
            ("ramp_s", self.ramp_s.is_some()),
            ("wheels", self.wheels.is_some()),
            ("side", self.side.is_some()),
            ("mu_factor", self.mu_factor.is_some()),
            ("strength", self.strength.is_some()),
            ("group", self.group.is_some()),
            ("gap_m", self.gap_m.is_some()),
            ("ratio", self.ratio.is_some()),
            ("distance_m", self.distance_m.is_some()),
            ("direction_deg", self.direction_deg.is_some()),
            ("sigma_m", self.sigma_m.is_some()),
            ("latency_s", self.latency_s.is_some()),
            ("offset_n", self.offset_n.is_some()),
            ("error_code", self.error_code.is_some()),
            ("rate", self.rate.is_some()),
            ("delay_s", self.delay_s.is_some()),
            ("node", self.node.is_some()),
            ("id", self.id.is_some()),
            ("frames_per_cycle", self.frames_per_cycle.is_some()),
            ("frame", self.frame.is_some()),
            ("program", self.program.is_some()),
            ("payload_kg", self.payload_kg.is_some()),
        ]
    }

    /// Whether it is active at `t_s`.
    pub fn active(&self, t_s: f64) -> bool {
        t_s >= self.start_s && self.end_s.is_none_or(|end| t_s < end)
    }

    pub fn ramp(&self) -> f64 {
        self.ramp_s.unwrap_or(0.0)
    }

    pub fn includes(&self, wheel: Wheel) -> bool {
        self.wheels.unwrap_or_default().includes(wheel)
    }

    fn check(&self, index: usize) -> Result<(), FaultError> {
        let err = |key: &'static str, reason: String| FaultError { index, key, reason };
        let kind = self.kind.name();
        if !(self.start_s >= 0.0 && self.start_s.is_finite()) {
            return Err(err("start_s", format!("{} is not a time ≥ 0", self.start_s)));
        }
        if let Some(end) = self.end_s
            && !(end > self.start_s && end.is_finite())
        {
            return Err(err("end_s", format!("{kind} ends at {end} s, not after its start at {} s", self.start_s)));
        }
        if self.kind == FaultKind::ProcessCrash && self.end_s.is_some() {
            return Err(err("end_s", "a crashed program does not come back: process_crash takes no end_s".into()));
        }
        let (needed, optional) = self.kind.keys();
        for (key, present) in self.present() {
            if needed.contains(&key) && !present {
                return Err(err(key, format!("{kind} needs {key}")));
            }
            if present && !needed.contains(&key) && !optional.contains(&key) {
                return Err(err(key, format!("{kind} takes no {key}")));
            }
        }
        let in_range = |key: &'static str, value: Option<f64>, ok: &dyn Fn(f64) -> bool, what: &str| match value {
            Some(v) if !(v.is_finite() && ok(v)) => Err(err(key, format!("{v} is not {what}"))),
            _ => Ok(()),
        };
        in_range("ramp_s", self.ramp_s, &|v| v >= 0.0, "a duration ≥ 0")?;
        in_range("mu_factor", self.mu_factor, &|v| v >= 0.0, "a factor ≥ 0")?;
        in_range("strength", self.strength, &|v| (0.0..=1.0).contains(&v), "a strength in 0..=1")?;
        in_range("gap_m", self.gap_m, &|v| v >= 0.0, "a gap ≥ 0")?;
        in_range(
            "ratio",
            self.ratio,
            &|v| (0.0..=crate::slip::MAX_SLIP_RATIO).contains(&v),
            "a slip ratio in 0..=0.95",
        )?;
        in_range("distance_m", self.distance_m, &|v| v >= 0.0, "a distance ≥ 0")?;
        in_range("direction_deg", self.direction_deg, &|_| true, "an angle")?;
        in_range("sigma_m", self.sigma_m, &|v| v >= 0.0, "a standard deviation ≥ 0")?;
        in_range("latency_s", self.latency_s, &|v| v >= 0.0, "a latency ≥ 0")?;
        in_range("offset_n", self.offset_n, &|_| true, "a force")?;
        in_range("payload_kg", self.payload_kg, &|v| v >= 0.0, "a mass ≥ 0")?;
        in_range("rate", self.rate, &|v| (0.0..=1.0).contains(&v), "a rate in 0..=1")?;
        in_range("delay_s", self.delay_s, &|v| (0.0..=1.0).contains(&v), "a delay in 0..=1 s")?;
        if let Some(node) = self.node
            && !(1..=127).contains(&node)
        {
            return Err(err("node", format!("{node} is not a CANopen node id (1..=127)")));
        }
        if let Some(id) = self.id
            && id > 0x7FF
        {
            return Err(err("id", format!("0x{id:X} is not an 11-bit identifier")));
        }
        if self.frames_per_cycle == Some(0) {
            return Err(err("frames_per_cycle", "must be ≥ 1".into()));
        }
        if let Some(group) = self.group
            && group >= cmor_protocol::robot::MAGNET_GROUPS
        {
            return Err(err("group", format!("{group} is not a magnet group (0..3)")));
        }
        Ok(())
    }

    /// Two events contradict when they are of one kind, overlap in time and act on a common
    /// wheel (or, for slip, side; for the pose source, always).
    fn contradicts(&self, other: &Fault) -> bool {
        // Frames of another node add up; they contradict nothing.
        if self.kind != other.kind || matches!(self.kind, FaultKind::ForeignFrames | FaultKind::RandomFrames) {
            return false;
        }
        let ends = |f: &Fault| f.end_s.unwrap_or(f64::INFINITY) + f.ramp();
        let overlap = self.start_s < ends(other) && other.start_s < ends(self);
        let shared = match (self.wheels, other.wheels, self.side, other.side) {
            _ if self.node.is_some() && other.node.is_some() => self.node == other.node,
            (Some(a), Some(b), _, _) => Wheel::ALL.iter().any(|w| a.includes(*w) && b.includes(*w)),
            (_, _, Some(a), Some(b)) => a == b || a == SlipSide::Both || b == SlipSide::Both,
            _ => true,
        };
        let same_group = self.group.is_none() || other.group.is_none() || self.group == other.group;
        overlap && shared && same_group
    }
}

/// Check every event and that no two contradict.
pub fn validate(faults: &[Fault]) -> Result<(), FaultError> {
    for (i, fault) in faults.iter().enumerate() {
        fault.check(i)?;
        if let Some(j) = faults[..i].iter().position(|earlier| earlier.contradicts(fault)) {
            return Err(FaultError {
                index: i,
                key: "start_s",
                reason: format!(
                    "overlaps faults[{j}]: both {} on the same target from {} s and {} s",
                    fault.kind.name(),
                    faults[j].start_s,
                    fault.start_s
                ),
            });
        }
    }
    Ok(())
}

/// Turn the timeline's plant events into the plant's own timelines (friction and adhesion
/// changes of the physical plant, slip changes of the kinematic one); returns the other events,
/// which the emulator applies itself. A plant event the plant cannot take is an error.
pub fn apply_to_plant(
    faults: &[Fault],
    plant: &mut PlantModel,
    slip: &mut SlipSchedule,
) -> Result<Vec<Fault>, FaultError> {
    validate(faults)?;
    let mut rest = Vec::new();
    for (index, fault) in faults.iter().enumerate() {
        if !fault.kind.is_plant() {
            rest.push(*fault);
            continue;
        }
        let wrong_plant = |needs: &str| FaultError {
            index,
            key: "kind",
            reason: format!("{} needs a {needs} plant ([plant] model)", fault.kind.name()),
        };
        let wheels = fault.wheels.unwrap_or_default();
        let ramp_s = fault.ramp();
        match (fault.kind, &mut *plant) {
            (FaultKind::TractionLoss, PlantModel::Physical(config)) => {
                let changes = &mut config.friction.changes;
                let at = |at_s, mu_factor| FrictionChange { at_s, wheels, mu_factor, ramp_s };
                changes.push(at(fault.start_s, fault.mu_factor.unwrap_or(1.0)));
                changes.extend(fault.end_s.map(|end| at(end, 1.0)));
            }
            (FaultKind::AdhesionLoss, PlantModel::Physical(config)) => {
                let changes = &mut config.adhesion.changes;
                let at = |at_s, strength| AdhesionChange {
                    at_s,
                    wheels,
                    gap_m: None,
                    strength: Some(strength),
                    group: fault.group,
                    ramp_s,
                };
                changes.push(at(fault.start_s, fault.strength.unwrap_or(1.0)));
                changes.extend(fault.end_s.map(|end| at(end, 1.0)));
            }
            (FaultKind::AirGap, PlantModel::Physical(config)) => {
                let initial = config.adhesion.gap_m.unwrap_or([config.adhesion.nominal_gap_m; 4]);
                let changes = &mut config.adhesion.changes;
                let at = |at_s, wheels, gap_m| AdhesionChange {
                    at_s,
                    wheels,
                    gap_m: Some(gap_m),
                    strength: None,
                    group: None,
                    ramp_s,
                };
                changes.push(at(fault.start_s, wheels, fault.gap_m.unwrap_or(0.0)));
                if let Some(end) = fault.end_s {
                    for wheel in Wheel::ALL.into_iter().filter(|w| wheels.includes(*w)) {
                        changes.push(at(end, WheelSet::of(wheel), initial[wheel.index()]));
                    }
                }
            }
            (FaultKind::PayloadChange, PlantModel::Physical(config)) => {
                let before = config.body.payload_kg;
                let at = |at_s, payload_kg| PayloadChange { at_s, payload_kg, ramp_s };
                config.payload_changes.push(at(fault.start_s, fault.payload_kg.unwrap_or(before)));
                config.payload_changes.extend(fault.end_s.map(|end| at(end, before)));
            }
            (FaultKind::SlipSurge, PlantModel::Ideal | PlantModel::Lagged { .. }) => {
                let side = fault.side.unwrap_or(SlipSide::Both);
                let before = |s: Side| slip.ratio(s, fault.start_s);
                let restore: Vec<SlipChange> = match (fault.end_s, side) {
                    (None, _) => Vec::new(),
                    (Some(end), SlipSide::Both) if before(Side::Right) == before(Side::Left) => {
                        vec![SlipChange { at_s: end, side, ratio: before(Side::Right), ramp_s }]
                    }
                    (Some(end), _) => [(Side::Right, SlipSide::Right), (Side::Left, SlipSide::Left)]
                        .into_iter()
                        .filter(|(_, s)| side == SlipSide::Both || side == *s)
                        .map(|(s, slip_side)| SlipChange { at_s: end, side: slip_side, ratio: before(s), ramp_s })
                        .collect(),
                };
                slip.changes.push(SlipChange { at_s: fault.start_s, side, ratio: fault.ratio.unwrap_or(0.0), ramp_s });
                slip.changes.extend(restore);
            }
            (FaultKind::SlipSurge, PlantModel::Physical(_)) => return Err(wrong_plant("kinematic")),
            _ => return Err(wrong_plant("physical")),
        }
    }
    // The plant's timelines take their changes in time order.
    if let PlantModel::Physical(config) = plant {
        config.friction.changes.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        config.adhesion.changes.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        config.payload_changes.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    }
    slip.changes.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    Ok(rest)
}

/// The first start of any event: when a run's reaction is measured from.
pub fn first_start_s(faults: &[Fault]) -> Option<f64> {
    faults.iter().map(|f| f.start_s).reduce(f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fault(kind: FaultKind, start_s: f64) -> Fault {
        Fault {
            kind,
            start_s,
            end_s: None,
            ramp_s: None,
            wheels: None,
            side: None,
            mu_factor: None,
            strength: None,
            group: None,
            gap_m: None,
            ratio: None,
            distance_m: None,
            direction_deg: None,
            sigma_m: None,
            latency_s: None,
            offset_n: None,
            error_code: None,
            rate: None,
            delay_s: None,
            node: None,
            id: None,
            frames_per_cycle: None,
            frame: None,
            program: None,
            payload_kg: None,
        }
    }

    fn traction(start_s: f64, end_s: f64, wheels: WheelSet) -> Fault {
        Fault {
            end_s: Some(end_s),
            wheels: Some(wheels),
            mu_factor: Some(0.2),
            ..fault(FaultKind::TractionLoss, start_s)
        }
    }

    #[test]
    fn an_event_that_ends_before_it_starts_is_rejected() {
        let error = validate(&[traction(5.0, 4.0, WheelSet::Right)]).unwrap_err();
        assert_eq!((error.index, error.key), (0, "end_s"));
    }

    #[test]
    fn a_missing_or_foreign_key_is_named() {
        let missing = Fault { wheels: Some(WheelSet::All), ..fault(FaultKind::TractionLoss, 1.0) };
        assert_eq!(validate(&[missing]).unwrap_err().key, "mu_factor");
        let foreign = Fault { sigma_m: Some(0.1), ..fault(FaultKind::PoseFreeze, 1.0) };
        let error = validate(&[foreign]).unwrap_err();
        assert_eq!(error.key, "sigma_m");
        assert!(error.reason.contains("pose_freeze takes no sigma_m"), "{error}");
    }

    #[test]
    fn overlapping_events_of_one_kind_on_one_wheel_contradict_but_other_wheels_do_not() {
        let right = traction(5.0, 8.0, WheelSet::Right);
        assert!(validate(&[right, traction(6.0, 9.0, WheelSet::Left)]).is_ok());
        assert!(validate(&[right, traction(8.0, 9.0, WheelSet::Right)]).is_ok());
        let error = validate(&[right, traction(7.0, 9.0, WheelSet::FrontRight)]).unwrap_err();
        assert_eq!((error.index, error.key), (1, "start_s"));
        assert!(error.reason.contains("overlaps faults[0]"), "{error}");
    }

    #[test]
    fn a_traction_loss_becomes_the_physical_plants_friction_changes_and_is_refused_by_the_kinematic_one() {
        let mut plant = PlantModel::Physical(Box::default());
        let mut slip = SlipSchedule::default();
        let rest = apply_to_plant(
            &[traction(5.0, 7.0, WheelSet::Right), fault(FaultKind::PoseFreeze, 1.0)],
            &mut plant,
            &mut slip,
        )
        .unwrap();
        assert_eq!(rest.len(), 1);
        let PlantModel::Physical(config) = &plant else { unreachable!() };
        let changes: Vec<(f64, f64)> = config.friction.changes.iter().map(|c| (c.at_s, c.mu_factor)).collect();
        assert_eq!(changes, [(5.0, 0.2), (7.0, 1.0)]);
        let error =
            apply_to_plant(&[traction(5.0, 7.0, WheelSet::Right)], &mut PlantModel::Ideal, &mut slip).unwrap_err();
        assert_eq!(error.key, "kind");
        assert!(error.reason.contains("physical"), "{error}");
    }

    #[test]
    fn an_open_ended_event_is_active_to_the_end() {
        let f = fault(FaultKind::PoseDropout, 2.0);
        assert!(!f.active(1.9) && f.active(2.0) && f.active(1e6));
        assert_eq!(first_start_s(&[f, fault(FaultKind::PoseFreeze, 1.0)]), Some(1.0));
    }
}
