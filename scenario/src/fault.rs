//! The fault timeline of a scenario (`[[faults]]`): what goes wrong, where, from when to when.
//!
//! Each event has a `kind`, a `start_s`, an optional `end_s` (absent: to the end of the run)
//! and, for the plant's parameters and the pose latency, an optional `ramp_s`. Every kind is a
//! variant with its own keys: serde names a key the kind does not take, or a missing one it
//! needs, itself.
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
//! | | `gyro_stuck` | — (the gyro repeats its last rate) |
//! | | `gyro_bias_step` | `bias_rad_s` (added to the gyro's bias) |
//! | devices | `drive_fault` | `wheels`, `error_code` (CiA 301 EMCY, e.g. 0x2310 over-current) |
//! | | `drive_heartbeat_stop`, `drive_refuses_enable`, `force_node_silent` | `wheels` |
//! | robot bus | `frame_loss`, `frame_duplication`, `frame_reorder`, `frame_corruption` | `rate` (0–1 per frame) |
//! | | `frame_delay` | `delay_s` |
//! | | `bus_off` | `node` (its frames stop) |
//! | | `babbling_idiot` | `id`, `frames_per_cycle` |
//! | | `foreign_frames` | `frame` (cansend's `ID#DATA`, e.g. `"000#8000"`: another master's NMT enter pre-operational), optional `frames_per_cycle` (absent: sent once at `start_s`) |
//! | | `random_frames` | `frames_per_cycle` (identifiers, lengths and data drawn from the seed) |
//! | processes | `process_crash` | `program` (`controller` or `drive_emulator`: killed outright; no `end_s`) |
//!
//! Plant events become the physical plant's friction and adhesion timelines or the kinematic
//! plant's slip schedule (`plant_events.rs`); sensor and device events are the emulator's
//! [`NodeFault`]s; bus events the bus's [`BusFault`]s; process crashes the runner's.

use cmor_bus::{BusFault, BusFaultKind};
use cmor_drive_emulator::SlipSide;
use cmor_drive_emulator::WheelSet;
use cmor_drive_emulator::{NodeFault, NodeFaultKind};
use cmor_protocol::robot::Wheel;
use serde::{Deserialize, Serialize};

use cmor_config_file::ConfigError;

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
    /// The `controller` program.
    Controller,
    /// The `drive-emulator` program.
    DriveEmulator,
}

/// One event of the timeline, as written.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize, strum::IntoStaticStr)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
#[strum(serialize_all = "snake_case")]
#[allow(missing_docs)]
pub enum Fault {
    TractionLoss {
        start_s: f64,
        end_s: Option<f64>,
        ramp_s: Option<f64>,
        wheels: WheelSet,
        mu_factor: f64,
    },
    AdhesionLoss {
        start_s: f64,
        end_s: Option<f64>,
        ramp_s: Option<f64>,
        wheels: WheelSet,
        strength: f64,
        group: Option<usize>,
    },
    AirGap {
        start_s: f64,
        end_s: Option<f64>,
        ramp_s: Option<f64>,
        wheels: WheelSet,
        gap_m: f64,
    },
    PayloadChange {
        start_s: f64,
        end_s: Option<f64>,
        ramp_s: Option<f64>,
        payload_kg: f64,
    },
    SlipSurge {
        start_s: f64,
        end_s: Option<f64>,
        ramp_s: Option<f64>,
        side: SlipSide,
        ratio: f64,
    },
    PoseFreeze {
        start_s: f64,
        end_s: Option<f64>,
    },
    PoseDropout {
        start_s: f64,
        end_s: Option<f64>,
    },
    PoseJump {
        start_s: f64,
        end_s: Option<f64>,
        distance_m: f64,
        direction_deg: f64,
    },
    PoseNoiseBurst {
        start_s: f64,
        end_s: Option<f64>,
        sigma_m: f64,
    },
    PoseLatency {
        start_s: f64,
        end_s: Option<f64>,
        ramp_s: Option<f64>,
        latency_s: f64,
    },
    ForceStuck {
        start_s: f64,
        end_s: Option<f64>,
        wheels: WheelSet,
    },
    ForceOffset {
        start_s: f64,
        end_s: Option<f64>,
        wheels: WheelSet,
        offset_n: f64,
    },
    ForceOutOfRange {
        start_s: f64,
        end_s: Option<f64>,
        wheels: WheelSet,
    },
    EncoderStuck {
        start_s: f64,
        end_s: Option<f64>,
        wheels: WheelSet,
    },
    GyroStuck {
        start_s: f64,
        end_s: Option<f64>,
    },
    GyroBiasStep {
        start_s: f64,
        end_s: Option<f64>,
        bias_rad_s: f64,
    },
    DriveFault {
        start_s: f64,
        end_s: Option<f64>,
        wheels: WheelSet,
        error_code: u16,
    },
    DriveHeartbeatStop {
        start_s: f64,
        end_s: Option<f64>,
        wheels: WheelSet,
    },
    DriveRefusesEnable {
        start_s: f64,
        end_s: Option<f64>,
        wheels: WheelSet,
    },
    ForceNodeSilent {
        start_s: f64,
        end_s: Option<f64>,
        wheels: WheelSet,
    },
    FrameLoss {
        start_s: f64,
        end_s: Option<f64>,
        rate: f64,
    },
    FrameDelay {
        start_s: f64,
        end_s: Option<f64>,
        delay_s: f64,
    },
    FrameDuplication {
        start_s: f64,
        end_s: Option<f64>,
        rate: f64,
    },
    FrameReorder {
        start_s: f64,
        end_s: Option<f64>,
        rate: f64,
    },
    FrameCorruption {
        start_s: f64,
        end_s: Option<f64>,
        rate: f64,
    },
    BusOff {
        start_s: f64,
        end_s: Option<f64>,
        node: u8,
    },
    BabblingIdiot {
        start_s: f64,
        end_s: Option<f64>,
        id: u16,
        frames_per_cycle: u32,
    },
    ForeignFrames {
        start_s: f64,
        end_s: Option<f64>,
        frame: FrameText,
        frames_per_cycle: Option<u32>,
    },
    RandomFrames {
        start_s: f64,
        end_s: Option<f64>,
        frames_per_cycle: u32,
    },
    /// A crashed program does not come back: no `end_s`.
    ProcessCrash {
        start_s: f64,
        program: LoopProgram,
    },
}

/// A value's key, the value, the test it must pass and what it then is.
type RangeCheck = (&'static str, f64, fn(f64) -> bool, &'static str);

impl Fault {
    /// The kind as written (`traction_loss`).
    pub fn name(&self) -> &'static str {
        self.into()
    }

    /// When it starts, in seconds of run time.
    pub fn start_s(&self) -> f64 {
        self.window().0
    }

    /// `None`: to the end of the run.
    pub fn end_s(&self) -> Option<f64> {
        self.window().1
    }

    /// When it starts and ends.
    fn window(&self) -> (f64, Option<f64>) {
        use Fault::*;
        match *self {
            TractionLoss { start_s, end_s, .. }
            | AdhesionLoss { start_s, end_s, .. }
            | AirGap { start_s, end_s, .. }
            | PayloadChange { start_s, end_s, .. }
            | SlipSurge { start_s, end_s, .. }
            | PoseFreeze { start_s, end_s }
            | PoseDropout { start_s, end_s }
            | PoseJump { start_s, end_s, .. }
            | PoseNoiseBurst { start_s, end_s, .. }
            | PoseLatency { start_s, end_s, .. }
            | ForceStuck { start_s, end_s, .. }
            | ForceOffset { start_s, end_s, .. }
            | ForceOutOfRange { start_s, end_s, .. }
            | EncoderStuck { start_s, end_s, .. }
            | GyroStuck { start_s, end_s }
            | GyroBiasStep { start_s, end_s, .. }
            | DriveFault { start_s, end_s, .. }
            | DriveHeartbeatStop { start_s, end_s, .. }
            | DriveRefusesEnable { start_s, end_s, .. }
            | ForceNodeSilent { start_s, end_s, .. }
            | FrameLoss { start_s, end_s, .. }
            | FrameDelay { start_s, end_s, .. }
            | FrameDuplication { start_s, end_s, .. }
            | FrameReorder { start_s, end_s, .. }
            | FrameCorruption { start_s, end_s, .. }
            | BusOff { start_s, end_s, .. }
            | BabblingIdiot { start_s, end_s, .. }
            | ForeignFrames { start_s, end_s, .. }
            | RandomFrames { start_s, end_s, .. } => (start_s, end_s),
            ProcessCrash { start_s, .. } => (start_s, None),
        }
    }

    /// How long a change takes to take full effect (0: at once).
    pub fn ramp_s(&self) -> f64 {
        self.ramp_given().unwrap_or(0.0)
    }

    /// The wheels it acts on, for the kinds that take `wheels`.
    pub fn wheels(&self) -> Option<WheelSet> {
        use Fault::*;
        match *self {
            TractionLoss { wheels, .. }
            | AdhesionLoss { wheels, .. }
            | AirGap { wheels, .. }
            | ForceStuck { wheels, .. }
            | ForceOffset { wheels, .. }
            | ForceOutOfRange { wheels, .. }
            | EncoderStuck { wheels, .. }
            | DriveFault { wheels, .. }
            | DriveHeartbeatStop { wheels, .. }
            | DriveRefusesEnable { wheels, .. }
            | ForceNodeSilent { wheels, .. } => Some(wheels),
            _ => None,
        }
    }

    /// Events of these kinds act on the robot bus, not on a node or the plant.
    pub fn is_bus(&self) -> bool {
        self.bus_fault().is_some()
    }

    /// Events of these kinds change the plant's parameters, not the emulator's nodes.
    pub fn is_plant(&self) -> bool {
        matches!(
            self,
            Self::TractionLoss { .. }
                | Self::AdhesionLoss { .. }
                | Self::AirGap { .. }
                | Self::PayloadChange { .. }
                | Self::SlipSurge { .. }
        )
    }

    /// The program it kills, for `process_crash`.
    pub fn crashed_program(&self) -> Option<LoopProgram> {
        match *self {
            Self::ProcessCrash { program, .. } => Some(program),
            _ => None,
        }
    }

    /// The bus's event, for robot-bus kinds.
    pub fn bus_fault(&self) -> Option<BusFault> {
        use BusFaultKind as Bus;
        let kind = match *self {
            Self::FrameLoss { rate, .. } => Bus::FrameLoss { rate },
            Self::FrameCorruption { rate, .. } => Bus::FrameCorruption { rate },
            Self::FrameDuplication { rate, .. } => Bus::FrameDuplication { rate },
            Self::FrameReorder { rate, .. } => Bus::FrameReorder { rate },
            Self::FrameDelay { delay_s, .. } => Bus::FrameDelay { delay_s },
            Self::BusOff { node, .. } => Bus::BusOff { node },
            Self::BabblingIdiot { id, frames_per_cycle, .. } => Bus::BabblingIdiot { id, frames_per_cycle },
            Self::ForeignFrames { frame, frames_per_cycle, .. } => {
                Bus::ForeignFrames { frame: frame.0, frames_per_cycle }
            }
            Self::RandomFrames { frames_per_cycle, .. } => Bus::RandomFrames { frames_per_cycle },
            _ => return None,
        };
        Some(BusFault { start_s: self.start_s(), end_s: self.end_s(), kind })
    }

    /// The emulator's event, for sensor and device kinds.
    pub fn node_fault(&self) -> Option<NodeFault> {
        use NodeFaultKind as Node;
        let kind = match *self {
            Self::PoseFreeze { .. } => Node::PoseFreeze {},
            Self::PoseDropout { .. } => Node::PoseDropout {},
            Self::PoseJump { distance_m, direction_deg, .. } => Node::PoseJump { distance_m, direction_deg },
            Self::PoseNoiseBurst { sigma_m, .. } => Node::PoseNoiseBurst { sigma_m },
            Self::PoseLatency { latency_s, .. } => Node::PoseLatency { latency_s, ramp_s: self.ramp_s() },
            Self::ForceStuck { wheels, .. } => Node::ForceStuck { wheels },
            Self::ForceOffset { wheels, offset_n, .. } => Node::ForceOffset { wheels, offset_n },
            Self::ForceOutOfRange { wheels, .. } => Node::ForceOutOfRange { wheels },
            Self::EncoderStuck { wheels, .. } => Node::EncoderStuck { wheels },
            Self::GyroStuck { .. } => Node::GyroStuck {},
            Self::GyroBiasStep { bias_rad_s, .. } => Node::GyroBiasStep { bias_rad_s },
            Self::DriveFault { wheels, error_code, .. } => Node::DriveFault { wheels, error_code },
            Self::DriveHeartbeatStop { wheels, .. } => Node::DriveHeartbeatStop { wheels },
            Self::DriveRefusesEnable { wheels, .. } => Node::DriveRefusesEnable { wheels },
            Self::ForceNodeSilent { wheels, .. } => Node::ForceNodeSilent { wheels },
            _ => return None,
        };
        Some(NodeFault { start_s: self.start_s(), end_s: self.end_s(), kind })
    }

    /// The values a file may get wrong, each with its key, the test it must pass and what it
    /// then is.
    fn values(&self) -> Vec<RangeCheck> {
        let at_least_zero: fn(f64) -> bool = |v| v >= 0.0;
        let unit: fn(f64) -> bool = |v| (0.0..=1.0).contains(&v);
        let any: fn(f64) -> bool = |_| true;
        let mut values = Vec::new();
        if let Some(ramp_s) = self.ramp_given() {
            values.push(("ramp_s", ramp_s, at_least_zero, "a duration ≥ 0"));
        }
        match *self {
            Self::TractionLoss { mu_factor, .. } => {
                values.push(("mu_factor", mu_factor, at_least_zero, "a factor ≥ 0"))
            }
            Self::AdhesionLoss { strength, .. } => values.push(("strength", strength, unit, "a strength in 0..=1")),
            Self::AirGap { gap_m, .. } => values.push(("gap_m", gap_m, at_least_zero, "a gap ≥ 0")),
            Self::PayloadChange { payload_kg, .. } => {
                values.push(("payload_kg", payload_kg, at_least_zero, "a mass ≥ 0"))
            }
            Self::SlipSurge { ratio, .. } => values.push((
                "ratio",
                ratio,
                |v| (0.0..=cmor_drive_emulator::MAX_SLIP_RATIO).contains(&v),
                "a slip ratio in 0..=0.95",
            )),
            Self::PoseJump { distance_m, direction_deg, .. } => {
                values.push(("distance_m", distance_m, at_least_zero, "a distance ≥ 0"));
                values.push(("direction_deg", direction_deg, any, "an angle"));
            }
            Self::PoseNoiseBurst { sigma_m, .. } => {
                values.push(("sigma_m", sigma_m, at_least_zero, "a standard deviation ≥ 0"))
            }
            Self::PoseLatency { latency_s, .. } => {
                values.push(("latency_s", latency_s, at_least_zero, "a latency ≥ 0"))
            }
            Self::ForceOffset { offset_n, .. } => values.push(("offset_n", offset_n, any, "a force")),
            Self::GyroBiasStep { bias_rad_s, .. } => values.push(("bias_rad_s", bias_rad_s, any, "a rate")),
            Self::FrameLoss { rate, .. }
            | Self::FrameDuplication { rate, .. }
            | Self::FrameReorder { rate, .. }
            | Self::FrameCorruption { rate, .. } => values.push(("rate", rate, unit, "a rate in 0..=1")),
            Self::FrameDelay { delay_s, .. } => values.push(("delay_s", delay_s, unit, "a delay in 0..=1 s")),
            _ => {}
        }
        values
    }

    fn ramp_given(&self) -> Option<f64> {
        use Fault::*;
        match *self {
            TractionLoss { ramp_s, .. }
            | AdhesionLoss { ramp_s, .. }
            | AirGap { ramp_s, .. }
            | PayloadChange { ramp_s, .. }
            | SlipSurge { ramp_s, .. }
            | PoseLatency { ramp_s, .. } => ramp_s,
            _ => None,
        }
    }

    fn check(&self, index: usize) -> Result<(), ConfigError> {
        let err = |key: &str, reason: String| ConfigError::new(format!("faults[{index}].{key}"), reason);
        let (kind, start_s) = (self.name(), self.start_s());
        if !(start_s >= 0.0 && start_s.is_finite()) {
            return Err(err("start_s", format!("{start_s} is not a time ≥ 0")));
        }
        if let Some(end) = self.end_s()
            && !(end > start_s && end.is_finite())
        {
            return Err(err("end_s", format!("{kind} ends at {end} s, not after its start at {start_s} s")));
        }
        for (key, value, ok, what) in self.values() {
            if !(value.is_finite() && ok(value)) {
                return Err(err(key, format!("{value} is not {what}")));
            }
        }
        match *self {
            Self::BusOff { node, .. } if !(1..=127).contains(&node) => {
                Err(err("node", format!("{node} is not a CANopen node id (1..=127)")))
            }
            Self::BabblingIdiot { id, .. } if id > 0x7FF => {
                Err(err("id", format!("0x{id:X} is not an 11-bit identifier")))
            }
            Self::BabblingIdiot { frames_per_cycle: 0, .. }
            | Self::RandomFrames { frames_per_cycle: 0, .. }
            | Self::ForeignFrames { frames_per_cycle: Some(0), .. } => {
                Err(err("frames_per_cycle", "must be ≥ 1".into()))
            }
            Self::AdhesionLoss { group: Some(group), .. } if group >= cmor_protocol::robot::MAGNET_GROUPS => {
                Err(err("group", format!("{group} is not a magnet group (0..3)")))
            }
            _ => Ok(()),
        }
    }

    /// The slip side it acts on, for `slip_surge`.
    fn side(&self) -> Option<SlipSide> {
        match *self {
            Self::SlipSurge { side, .. } => Some(side),
            _ => None,
        }
    }

    fn node(&self) -> Option<u8> {
        match *self {
            Self::BusOff { node, .. } => Some(node),
            _ => None,
        }
    }

    fn group(&self) -> Option<usize> {
        match *self {
            Self::AdhesionLoss { group, .. } => group,
            _ => None,
        }
    }

    /// Two events contradict when they are of one kind, overlap in time and act on a common
    /// wheel (or, for slip, side; for bus-off, node; for the pose source, always).
    fn contradicts(&self, other: &Fault) -> bool {
        // Frames of another node add up; they contradict nothing.
        if std::mem::discriminant(self) != std::mem::discriminant(other)
            || matches!(self, Self::ForeignFrames { .. } | Self::RandomFrames { .. })
        {
            return false;
        }
        let ends = |f: &Fault| f.end_s().unwrap_or(f64::INFINITY) + f.ramp_s();
        let overlap = self.start_s() < ends(other) && other.start_s() < ends(self);
        let shared = match (self.wheels(), other.wheels(), self.side(), other.side()) {
            _ if self.node().is_some() && other.node().is_some() => self.node() == other.node(),
            (Some(a), Some(b), _, _) => Wheel::ALL.iter().any(|w| a.includes(*w) && b.includes(*w)),
            (_, _, Some(a), Some(b)) => a == b || a == SlipSide::Both || b == SlipSide::Both,
            _ => true,
        };
        let same_group = self.group().is_none() || other.group().is_none() || self.group() == other.group();
        overlap && shared && same_group
    }
}

/// Check every event and that no two contradict.
pub fn validate(faults: &[Fault]) -> Result<(), ConfigError> {
    for (i, fault) in faults.iter().enumerate() {
        fault.check(i)?;
        if let Some(j) = faults[..i].iter().position(|earlier| earlier.contradicts(fault)) {
            return Err(ConfigError::new(
                format!("faults[{i}].start_s"),
                format!(
                    "overlaps faults[{j}]: both {} on the same target from {} s and {} s",
                    fault.name(),
                    faults[j].start_s(),
                    fault.start_s()
                ),
            ));
        }
    }
    Ok(())
}

/// The first start of any event: when a run's reaction is measured from.
pub fn first_start_s(faults: &[Fault]) -> Option<f64> {
    faults.iter().map(Fault::start_s).reduce(f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn traction(start_s: f64, end_s: f64, wheels: WheelSet) -> Fault {
        Fault::TractionLoss { start_s, end_s: Some(end_s), ramp_s: None, wheels, mu_factor: 0.2 }
    }

    fn parse(text: &str) -> Result<Fault, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    #[test]
    fn an_event_that_ends_before_it_starts_is_rejected() {
        let error = validate(&[traction(5.0, 4.0, WheelSet::Right)]).unwrap_err();
        assert_eq!(error.key, "faults[0].end_s");
    }

    #[test]
    fn serde_names_a_missing_or_foreign_key() {
        let missing = parse("kind = \"traction_loss\"\nstart_s = 1.0\nwheels = \"all\"\n").unwrap_err();
        assert!(missing.contains("missing field `mu_factor`"), "{missing}");
        let foreign = parse("kind = \"pose_freeze\"\nstart_s = 1.0\nsigma_m = 0.1\n").unwrap_err();
        assert!(foreign.contains("unknown field `sigma_m`"), "{foreign}");
        let crash_end = parse("kind = \"process_crash\"\nstart_s = 1.0\nend_s = 2.0\nprogram = \"controller\"\n");
        assert!(crash_end.unwrap_err().contains("unknown field `end_s`"));
        let bad_frame = parse("kind = \"foreign_frames\"\nstart_s = 1.0\nframe = \"000#8\"\n").unwrap_err();
        assert!(bad_frame.contains("even number of hex digits"), "{bad_frame}");
    }

    #[test]
    fn a_value_out_of_its_range_is_named_with_its_key() {
        let wrong = parse("kind = \"frame_loss\"\nstart_s = 1.0\nrate = 1.5\n").unwrap();
        let error = validate(&[wrong]).unwrap_err();
        assert_eq!(error.key, "faults[0].rate");
        assert!(error.reason.contains("not a rate in 0..=1"), "{error}");
        let off = parse("kind = \"bus_off\"\nstart_s = 1.0\nnode = 0\n").unwrap();
        assert_eq!(validate(&[off]).unwrap_err().key, "faults[0].node");
    }

    #[test]
    fn overlapping_events_of_one_kind_on_one_wheel_contradict_but_other_wheels_do_not() {
        let right = traction(5.0, 8.0, WheelSet::Right);
        assert!(validate(&[right, traction(6.0, 9.0, WheelSet::Left)]).is_ok());
        assert!(validate(&[right, traction(8.0, 9.0, WheelSet::Right)]).is_ok());
        let error = validate(&[right, traction(7.0, 9.0, WheelSet::FrontRight)]).unwrap_err();
        assert_eq!(error.key, "faults[1].start_s");
        assert!(error.reason.contains("overlaps faults[0]"), "{error}");
    }

    #[test]
    fn each_event_goes_to_the_one_part_that_applies_it() {
        let events = [
            traction(5.0, 7.0, WheelSet::Right),
            parse("kind = \"pose_freeze\"\nstart_s = 1.0\n").unwrap(),
            parse("kind = \"frame_loss\"\nstart_s = 1.0\nrate = 0.1\n").unwrap(),
            parse("kind = \"process_crash\"\nstart_s = 1.0\nprogram = \"drive_emulator\"\n").unwrap(),
        ];
        let parts: Vec<_> = events
            .iter()
            .map(|f| (f.is_plant(), f.node_fault().is_some(), f.bus_fault().is_some(), f.crashed_program().is_some()))
            .collect();
        assert_eq!(
            parts,
            [
                (true, false, false, false),
                (false, true, false, false),
                (false, false, true, false),
                (false, false, false, true)
            ]
        );
        assert_eq!(events[2].name(), "frame_loss");
    }

    #[test]
    fn an_open_ended_event_starts_the_reaction_clock_at_its_start() {
        let dropout = parse("kind = \"pose_dropout\"\nstart_s = 2.0\n").unwrap();
        assert_eq!(dropout.end_s(), None);
        let freeze = parse("kind = \"pose_freeze\"\nstart_s = 1.0\n").unwrap();
        assert_eq!(first_start_s(&[dropout, freeze]), Some(1.0));
    }
}
