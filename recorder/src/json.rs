//! JSON of the messages recorded every control cycle, written by hand: serde's generic path
//! (escaping every key, a call per field) costs several times the simulation it records. The
//! output is byte for byte what `serde_json` writes for the same message (tested per type),
//! so readers keep deserialising with serde.

use std::borrow::Cow;

use crate::digits::push_decimal;
use crate::topics::{
    AdhesionMarginMessage, ControllerStateMessage, CycleTimingMessage, MagnetForcesMessage, PoseInFrame, SlipMessage,
    Timestamp, TrackingErrorMessage, WheelsMessage,
};

/// A message that appends its own JSON to a buffer.
pub trait WriteJson {
    /// Append this message's JSON to `out`.
    fn write_json(&self, out: &mut Vec<u8>);
}

/// The fields of one JSON object being written. Keys are the code's own identifiers, which
/// need no escaping.
struct Object<'a> {
    out: &'a mut Vec<u8>,
    first: bool,
}

impl<'a> Object<'a> {
    fn new(out: &'a mut Vec<u8>) -> Self {
        out.push(b'{');
        Self { out, first: true }
    }

    fn key(&mut self, key: &str) -> &mut Vec<u8> {
        debug_assert!(!key.bytes().any(needs_escape), "{key}");
        if !self.first {
            self.out.push(b',');
        }
        self.first = false;
        self.out.push(b'"');
        self.out.extend_from_slice(key.as_bytes());
        self.out.extend_from_slice(b"\":");
        self.out
    }

    fn f64(&mut self, key: &str, value: f64) -> &mut Self {
        push_f64(self.key(key), value);
        self
    }

    fn opt_f64(&mut self, key: &str, value: Option<f64>) -> &mut Self {
        match value {
            Some(value) => push_f64(self.key(key), value),
            None => self.key(key).extend_from_slice(b"null"),
        }
        self
    }

    fn f64_array(&mut self, key: &str, values: &[f64]) -> &mut Self {
        let out = self.key(key);
        out.push(b'[');
        for (i, value) in values.iter().enumerate() {
            if i > 0 {
                out.push(b',');
            }
            push_f64(out, *value);
        }
        out.push(b']');
        self
    }

    fn u64(&mut self, key: &str, value: u64) -> &mut Self {
        push_decimal(self.key(key), value);
        self
    }

    fn bool(&mut self, key: &str, value: bool) -> &mut Self {
        self.key(key).extend_from_slice(if value { b"true" } else { b"false" });
        self
    }

    fn str(&mut self, key: &str, value: &str) -> &mut Self {
        push_str(self.key(key), value);
        self
    }

    fn opt_str(&mut self, key: &str, value: Option<&str>) -> &mut Self {
        match value {
            Some(value) => push_str(self.key(key), value),
            None => self.key(key).extend_from_slice(b"null"),
        }
        self
    }

    fn timestamp(&mut self, key: &str, stamp: Timestamp) -> &mut Self {
        let out = self.key(key);
        out.extend_from_slice(b"{\"sec\":");
        push_decimal(out, stamp.sec);
        out.extend_from_slice(b",\"nsec\":");
        push_decimal(out, u64::from(stamp.nsec));
        out.push(b'}');
        self
    }

    /// A nested object as the value of `key`.
    fn object(&mut self, key: &str, fill: impl FnOnce(&mut Object<'_>)) -> &mut Self {
        let mut inner = Object::new(self.key(key));
        fill(&mut inner);
        inner.end();
        self
    }

    fn end(self) {
        self.out.push(b'}');
    }
}

/// As `serde_json`: the shortest representation that reads back exactly; `null` for NaN and
/// infinities, which JSON lacks.
fn push_f64(out: &mut Vec<u8>, value: f64) {
    // Poses in the plane have z, roll and pitch of exactly zero: no need to format those.
    if value == 0.0 {
        out.extend_from_slice(if value.is_sign_negative() { b"-0.0" } else { b"0.0" });
    } else if value.is_finite() {
        let mut buffer = zmij::Buffer::new();
        out.extend_from_slice(buffer.format_finite(value).as_bytes());
    } else {
        out.extend_from_slice(b"null");
    }
}

fn needs_escape(byte: u8) -> bool {
    byte < 0x20 || byte == b'"' || byte == b'\\'
}

fn push_str(out: &mut Vec<u8>, value: &str) {
    if value.bytes().any(needs_escape) {
        // Rare (log text): serde's escaping, which cannot fail into a Vec.
        let _ = serde_json::to_writer(&mut *out, value);
    } else {
        out.push(b'"');
        out.extend_from_slice(value.as_bytes());
        out.push(b'"');
    }
}

impl WriteJson for PoseInFrame {
    fn write_json(&self, out: &mut Vec<u8>) {
        let mut object = Object::new(out);
        object.timestamp("timestamp", self.timestamp).str("frame_id", &self.frame_id).object("pose", |pose| {
            let (p, q) = (self.pose.position, self.pose.orientation);
            pose.object("position", |o| {
                o.f64("x", p.x).f64("y", p.y).f64("z", p.z);
            })
            .object("orientation", |o| {
                o.f64("x", q.x).f64("y", q.y).f64("z", q.z).f64("w", q.w);
            });
        });
        object.end();
    }
}

impl WriteJson for TrackingErrorMessage {
    fn write_json(&self, out: &mut Vec<u8>) {
        let mut object = Object::new(out);
        object
            .timestamp("timestamp", self.timestamp)
            .f64("law_x_e_m", self.law_x_e_m)
            .f64("law_y_e_m", self.law_y_e_m)
            .f64("law_theta_e_rad", self.law_theta_e_rad)
            .f64("true_x_error_m", self.true_x_error_m)
            .f64("true_y_error_m", self.true_y_error_m)
            .f64("true_position_error_m", self.true_position_error_m)
            .f64("true_heading_error_rad", self.true_heading_error_rad);
        object.end();
    }
}

impl WriteJson for SlipMessage {
    fn write_json(&self, out: &mut Vec<u8>) {
        let mut object = Object::new(out);
        object
            .timestamp("timestamp", self.timestamp)
            .f64("p_hat", self.p_hat)
            .f64("p_true", self.p_true)
            .f64("true_slip_ratio_right", self.true_slip_ratio_right)
            .f64("true_slip_ratio_left", self.true_slip_ratio_left);
        object.end();
    }
}

impl WriteJson for WheelsMessage {
    fn write_json(&self, out: &mut Vec<u8>) {
        let mut object = Object::new(out);
        object
            .timestamp("timestamp", self.timestamp)
            .f64("commanded_right_rad_s", self.commanded_right_rad_s)
            .f64("commanded_left_rad_s", self.commanded_left_rad_s)
            .f64_array("actual_rad_s", &self.actual_rad_s)
            .bool("speed_limited", self.speed_limited)
            .bool("acceleration_limited", self.acceleration_limited);
        object.end();
    }
}

impl WriteJson for MagnetForcesMessage {
    fn write_json(&self, out: &mut Vec<u8>) {
        let mut object = Object::new(out);
        object
            .timestamp("timestamp", self.timestamp)
            .str("wheel", &self.wheel)
            .f64_array("group_forces_n", &self.group_forces_n)
            .f64("total_n", self.total_n);
        object.end();
    }
}

impl WriteJson for AdhesionMarginMessage {
    fn write_json(&self, out: &mut Vec<u8>) {
        let mut object = Object::new(out);
        object
            .timestamp("timestamp", self.timestamp)
            .f64("holding_margin", self.holding_margin)
            .f64("min_normal_load_n", self.min_normal_load_n)
            .f64("lateral_speed_m_s", self.lateral_speed_m_s)
            .f64("yaw_rate_rad_s", self.yaw_rate_rad_s);
        object.end();
    }
}

impl WriteJson for ControllerStateMessage {
    fn write_json(&self, out: &mut Vec<u8>) {
        let mut object = Object::new(out);
        object
            .timestamp("timestamp", self.timestamp)
            .str("phase", &self.phase)
            .opt_str("stop_reason", self.stop_reason.as_deref())
            .opt_f64("trajectory_time_s", self.trajectory_time_s)
            .f64("command_speed_m_s", self.command_speed_m_s)
            .f64("command_yaw_rate_rad_s", self.command_yaw_rate_rad_s)
            .bool("guarded", self.guarded)
            .str("supervisor", &self.supervisor);
        object.end();
    }
}

impl WriteJson for CycleTimingMessage {
    fn write_json(&self, out: &mut Vec<u8>) {
        let mut object = Object::new(out);
        object
            .timestamp("timestamp", self.timestamp)
            .f64("compute_us", self.compute_us)
            .u64("robot_frames", u64::from(self.robot_frames))
            .u64("test_frames", u64::from(self.test_frames));
        object.end();
    }
}

/// Names that are usually the program's own constants, without an allocation per message.
pub type Name = Cow<'static, str>;

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;
    use crate::topics::PLANE_FRAME;

    fn same_as_serde<T: WriteJson + serde::Serialize>(message: &T) {
        let mut out = b"".to_vec();
        message.write_json(&mut out);
        let expected = serde_json::to_string(message).unwrap();
        assert_eq!(String::from_utf8(out).unwrap(), expected);
    }

    const AWKWARD: [f64; 8] = [0.0, -0.0, 1.0, -1.5e-300, 20.618000000000002, 1e21, f64::NAN, f64::NEG_INFINITY];

    #[test]
    fn every_cycle_message_is_written_as_serde_writes_it() {
        let timestamp = Timestamp::from(Duration::new(12, 345_678_901));
        for (i, &value) in AWKWARD.iter().enumerate() {
            let other = AWKWARD[(i + 3) % AWKWARD.len()];
            let mut pose = PoseInFrame::planar(Duration::new(3, 7), value, other, 0.25);
            same_as_serde(&pose);
            pose.frame_id = "a \"quoted\" frame\n".into();
            same_as_serde(&pose);
            same_as_serde(&TrackingErrorMessage {
                timestamp,
                law_x_e_m: value,
                law_y_e_m: other,
                law_theta_e_rad: -value,
                true_x_error_m: 1.0,
                true_y_error_m: value,
                true_position_error_m: other,
                true_heading_error_rad: 0.1,
            });
            same_as_serde(&SlipMessage {
                timestamp,
                p_hat: value,
                p_true: f64::INFINITY,
                true_slip_ratio_right: other,
                true_slip_ratio_left: 0.1,
            });
            same_as_serde(&WheelsMessage {
                timestamp,
                commanded_right_rad_s: value,
                commanded_left_rad_s: other,
                actual_rad_s: [value, other, 1.0, -2.0],
                speed_limited: i % 2 == 0,
                acceleration_limited: i % 3 == 0,
            });
            same_as_serde(&MagnetForcesMessage {
                timestamp,
                wheel: "front_left".into(),
                group_forces_n: [value, other, 400.5],
                total_n: value,
            });
            same_as_serde(&AdhesionMarginMessage {
                timestamp,
                holding_margin: value,
                min_normal_load_n: other,
                lateral_speed_m_s: -value,
                yaw_rate_rad_s: f64::NAN,
            });
            same_as_serde(&ControllerStateMessage {
                timestamp,
                phase: "SafeStop".into(),
                stop_reason: (i % 2 == 0).then(|| "slip estimate p̂ = 1.5 \\ \"beyond\"".to_string()),
                trajectory_time_s: (i % 3 != 0).then_some(value),
                command_speed_m_s: other,
                command_yaw_rate_rad_s: value,
                guarded: i % 2 == 1,
                supervisor: "safe_stop".into(),
            });
            same_as_serde(&CycleTimingMessage { timestamp, compute_us: value, robot_frames: 60, test_frames: 0 });
        }
        assert_eq!(PoseInFrame::planar(Duration::ZERO, 0.0, 0.0, 0.0).frame_id, PLANE_FRAME);
    }
}
