//! The sensor and device faults of the timeline, as the emulated nodes see them at one
//! instant: which pose, force, encoder and drive misbehaviours are active, and how strongly.

use cmor_protocol::robot::Wheel;

use crate::faults::{Fault, FaultKind};

/// The pose source's faults at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PoseFaults {
    /// Repeat the last fix (AMCL stuck on its last estimate).
    pub freeze: bool,
    /// Send nothing.
    pub dropout: bool,
    pub offset_m: [f64; 2],
    pub extra_noise_m: f64,
    pub extra_latency_s: f64,
}

/// One wheel's sensor and drive faults at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelFaults {
    pub force_stuck: bool,
    pub force_offset_n: f64,
    pub force_out_of_range: bool,
    pub encoder_stuck: bool,
    /// An EMCY error code the drive is to raise (once, at the event's start).
    pub drive_fault: Option<u16>,
    pub drive_heartbeat_muted: bool,
    pub drive_refuses_enable: bool,
    pub force_node_silent: bool,
}

/// Every non-plant fault active at `t_s`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ActiveFaults {
    pub pose: PoseFaults,
    pub wheels: [WheelFaults; 4],
}

impl ActiveFaults {
    pub fn at(faults: &[Fault], t_s: f64) -> Self {
        let mut active = Self::default();
        for fault in faults.iter().filter(|f| f.active(t_s)) {
            let pose = &mut active.pose;
            match fault.kind {
                FaultKind::PoseFreeze => pose.freeze = true,
                FaultKind::PoseDropout => pose.dropout = true,
                FaultKind::PoseJump => {
                    let (sin, cos) = fault.direction_deg.unwrap_or(0.0).to_radians().sin_cos();
                    let distance = fault.distance_m.unwrap_or(0.0);
                    pose.offset_m = [pose.offset_m[0] + distance * cos, pose.offset_m[1] + distance * sin];
                }
                FaultKind::PoseNoiseBurst => pose.extra_noise_m = pose.extra_noise_m.max(fault.sigma_m.unwrap_or(0.0)),
                FaultKind::PoseLatency => {
                    let ramp = fault.ramp();
                    let done = if ramp > 0.0 { ((t_s - fault.start_s) / ramp).min(1.0) } else { 1.0 };
                    pose.extra_latency_s = pose.extra_latency_s.max(done * fault.latency_s.unwrap_or(0.0));
                }
                _ => {}
            }
            for wheel in Wheel::ALL.into_iter().filter(|w| fault.includes(*w)) {
                let w = &mut active.wheels[wheel.index()];
                match fault.kind {
                    FaultKind::ForceStuck => w.force_stuck = true,
                    FaultKind::ForceOffset => w.force_offset_n += fault.offset_n.unwrap_or(0.0),
                    FaultKind::ForceOutOfRange => w.force_out_of_range = true,
                    FaultKind::EncoderStuck => w.encoder_stuck = true,
                    FaultKind::DriveFault => w.drive_fault = fault.error_code,
                    FaultKind::DriveHeartbeatStop => w.drive_heartbeat_muted = true,
                    FaultKind::DriveRefusesEnable => w.drive_refuses_enable = true,
                    FaultKind::ForceNodeSilent => w.force_node_silent = true,
                    _ => {}
                }
            }
        }
        active
    }
}
