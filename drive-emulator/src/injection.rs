//! The sensor and device faults the emulator injects ([`NodeFault`], from a scenario's fault
//! timeline), and what the emulated nodes make of them at one instant: which pose, force,
//! encoder, gyro and drive misbehaviours are active, and how strongly.

use cmor_protocol::robot::Wheel;
use serde::{Deserialize, Serialize};

use crate::physics::schedule::WheelSet;

/// A sensor or device misbehaving from `start_s` until `end_s` (absent: to the end of the run).
///
/// In a file, the kind is a table of its own (`[faults.what]`, `kind = "pose_jump"` and the
/// kind's keys): serde cannot refuse unknown keys of a table flattened into another.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct NodeFault {
    /// From when.
    pub start_s: f64,
    /// Until when; `None`: to the end of the run.
    pub end_s: Option<f64>,
    /// What misbehaves.
    #[serde(rename = "what")]
    pub kind: NodeFaultKind,
}

/// What misbehaves, and how: `wheels` names the wheels whose nodes misbehave, the other
/// fields are the scenario keys of the same names.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
#[allow(missing_docs)]
pub enum NodeFaultKind {
    // Struct variants without keys, not unit variants: serde lets a unit variant of an
    // internally tagged enum take any keys.
    /// The pose source repeats its last fix.
    PoseFreeze {},
    /// The pose source sends nothing.
    PoseDropout {},
    /// The pose source's fixes are off by this far, in this direction of the plane.
    PoseJump { distance_m: f64, direction_deg: f64 },
    /// The pose source's noise grows to at least this.
    PoseNoiseBurst { sigma_m: f64 },
    /// The pose source's fixes are this much later, reached over `ramp_s`.
    PoseLatency { latency_s: f64, ramp_s: f64 },
    /// The force sensors repeat their last reading.
    ForceStuck { wheels: WheelSet },
    /// The force sensors read this much more.
    ForceOffset { wheels: WheelSet, offset_n: f64 },
    /// The force sensors read beyond any magnet's pull.
    ForceOutOfRange { wheels: WheelSet },
    /// The encoders report a fixed angle.
    EncoderStuck { wheels: WheelSet },
    /// The gyro repeats its last rate (and integrates it).
    GyroStuck {},
    /// The gyro's bias is this much more.
    GyroBiasStep { bias_rad_s: f64 },
    /// The drives raise this EMCY error code (once, at the event's start).
    DriveFault { wheels: WheelSet, error_code: u16 },
    /// The drives' heartbeats stop.
    DriveHeartbeatStop { wheels: WheelSet },
    /// The drives stay disabled when told to enable.
    DriveRefusesEnable { wheels: WheelSet },
    /// The force-sensor nodes send nothing.
    ForceNodeSilent { wheels: WheelSet },
}

impl NodeFault {
    /// Whether it is active at `t_s`.
    pub fn active(&self, t_s: f64) -> bool {
        t_s >= self.start_s && self.end_s.is_none_or(|end| t_s < end)
    }

    /// The wheels it acts on; none for the pose source's.
    fn wheels(&self) -> Option<WheelSet> {
        use NodeFaultKind::*;
        match self.kind {
            ForceStuck { wheels }
            | ForceOffset { wheels, .. }
            | ForceOutOfRange { wheels }
            | EncoderStuck { wheels }
            | DriveFault { wheels, .. }
            | DriveHeartbeatStop { wheels }
            | DriveRefusesEnable { wheels }
            | ForceNodeSilent { wheels } => Some(wheels),
            PoseFreeze {}
            | PoseDropout {}
            | PoseJump { .. }
            | PoseNoiseBurst { .. }
            | PoseLatency { .. }
            | GyroStuck {}
            | GyroBiasStep { .. } => None,
        }
    }
}

/// The pose source's faults at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PoseFaults {
    /// Repeat the last fix (AMCL stuck on its last estimate).
    pub freeze: bool,
    /// Send nothing.
    pub dropout: bool,
    /// Added to each fix, along the plane's x and y.
    pub offset_m: [f64; 2],
    /// Added noise (standard deviation).
    pub extra_noise_m: f64,
    /// Added latency.
    pub extra_latency_s: f64,
}

/// The gyro's faults at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GyroFaults {
    /// Repeat the last rate.
    pub stuck: bool,
    /// Added to the bias.
    pub extra_bias_rad_s: f64,
}

/// One wheel's sensor and drive faults at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelFaults {
    /// The sensor repeats its last reading.
    pub force_stuck: bool,
    /// Added to every reading.
    pub force_offset_n: f64,
    /// The sensor reads beyond any magnet's pull.
    pub force_out_of_range: bool,
    /// The encoder reports a fixed angle.
    pub encoder_stuck: bool,
    /// An EMCY error code the drive is to raise (once, at the event's start).
    pub drive_fault: Option<u16>,
    /// The drive's heartbeat stops.
    pub drive_heartbeat_muted: bool,
    /// The drive stays disabled when told to enable.
    pub drive_refuses_enable: bool,
    /// The force-sensor node sends nothing.
    pub force_node_silent: bool,
}

/// Every non-plant fault active at `t_s`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ActiveFaults {
    /// The pose source's.
    pub pose: PoseFaults,
    /// The gyro's.
    pub gyro: GyroFaults,
    /// Each wheel's (FL, FR, RR, RL).
    pub wheels: [WheelFaults; 4],
}

impl ActiveFaults {
    /// Which of `faults` act at `t_s`, and how strongly.
    pub fn at(faults: &[NodeFault], t_s: f64) -> Self {
        let mut active = Self::default();
        for fault in faults.iter().filter(|f| f.active(t_s)) {
            let pose = &mut active.pose;
            match fault.kind {
                NodeFaultKind::PoseFreeze {} => pose.freeze = true,
                NodeFaultKind::PoseDropout {} => pose.dropout = true,
                NodeFaultKind::PoseJump { distance_m, direction_deg } => {
                    let (sin, cos) = direction_deg.to_radians().sin_cos();
                    pose.offset_m = [pose.offset_m[0] + distance_m * cos, pose.offset_m[1] + distance_m * sin];
                }
                NodeFaultKind::PoseNoiseBurst { sigma_m } => pose.extra_noise_m = pose.extra_noise_m.max(sigma_m),
                NodeFaultKind::GyroStuck {} => active.gyro.stuck = true,
                NodeFaultKind::GyroBiasStep { bias_rad_s } => active.gyro.extra_bias_rad_s += bias_rad_s,
                NodeFaultKind::PoseLatency { latency_s, ramp_s } => {
                    let done = if ramp_s > 0.0 { ((t_s - fault.start_s) / ramp_s).min(1.0) } else { 1.0 };
                    pose.extra_latency_s = pose.extra_latency_s.max(done * latency_s);
                }
                _ => {}
            }
            let Some(wheels) = fault.wheels() else { continue };
            for wheel in Wheel::ALL.into_iter().filter(|w| wheels.includes(*w)) {
                let w = &mut active.wheels[wheel.index()];
                match fault.kind {
                    NodeFaultKind::ForceStuck { .. } => w.force_stuck = true,
                    NodeFaultKind::ForceOffset { offset_n, .. } => w.force_offset_n += offset_n,
                    NodeFaultKind::ForceOutOfRange { .. } => w.force_out_of_range = true,
                    NodeFaultKind::EncoderStuck { .. } => w.encoder_stuck = true,
                    NodeFaultKind::DriveFault { error_code, .. } => w.drive_fault = Some(error_code),
                    NodeFaultKind::DriveHeartbeatStop { .. } => w.drive_heartbeat_muted = true,
                    NodeFaultKind::DriveRefusesEnable { .. } => w.drive_refuses_enable = true,
                    NodeFaultKind::ForceNodeSilent { .. } => w.force_node_silent = true,
                    _ => {}
                }
            }
        }
        active
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wheel_fault_acts_on_its_wheels_only_while_active() {
        let stuck =
            NodeFault { start_s: 1.0, end_s: Some(2.0), kind: NodeFaultKind::EncoderStuck { wheels: WheelSet::Right } };
        let during = ActiveFaults::at(&[stuck], 1.5);
        let stuck_wheels: Vec<bool> = during.wheels.iter().map(|w| w.encoder_stuck).collect();
        assert_eq!(stuck_wheels, Wheel::ALL.map(|w| WheelSet::Right.includes(w)));
        assert_eq!(ActiveFaults::at(&[stuck], 2.0), ActiveFaults::default());
    }

    #[test]
    fn a_pose_latency_is_reached_over_its_ramp() {
        let late =
            NodeFault { start_s: 1.0, end_s: None, kind: NodeFaultKind::PoseLatency { latency_s: 0.2, ramp_s: 2.0 } };
        assert!((ActiveFaults::at(&[late], 2.0).pose.extra_latency_s - 0.1).abs() < 1e-12);
        assert!((ActiveFaults::at(&[late], 9.0).pose.extra_latency_s - 0.2).abs() < 1e-12);
    }
}
